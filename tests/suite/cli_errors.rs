//! Bad input gets a clear error and a non-zero exit, never a panic: the CLI contract for
//! config files and policy files.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common;
use common::{px4_cas, words};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Fails with a message (not a panic) that contains every `needle`.
fn assert_fails_with(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert!(
        !o.status.success(),
        "expected failure, got success; stderr: {err}"
    );
    assert_eq!(o.status.code(), Some(1), "exit code; stderr: {err}");
    assert!(!err.contains("panicked"), "panicked: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

/// Fails as [`assert_fails_with`] does, with the whole message on one `error: ` line.
fn assert_fails_on_one_line(o: &Output, needles: &[&str]) {
    assert_fails_with(o, needles);
    let err = stderr(o);
    assert!(
        err.starts_with("error: ") && err.trim_end().lines().count() == 1,
        "expected one `error: ` line: {err}"
    );
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn shipped_model() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/model.toml"))
        .unwrap()
}

/// The shipped default policy without its digest, so that the edits below reach the checks
/// behind it (an edited file with its digest is refused for that first: tests/suite/faults.rs and
/// `pomdp::policy_file`'s tests).
fn default_policy() -> String {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/default.json"),
    )
    .unwrap();
    let (body, _) = text
        .rsplit_once(",\n  \"digest\"")
        .expect("the shipped policy has a digest");
    format!("{body}\n}}\n")
}

/// `px4-cas policy check policies/default.json --model M`, M being the shipped model with
/// `from` replaced by `to`.
fn check_default_policy_against_model_with(from: &str, to: &str) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let m = write(dir.path(), "model.toml", &shipped_model().replace(from, to));
    px4_cas(&words(&format!(
        "policy check policies/default.json --model {}",
        m.display()
    )))
}

#[test]
fn unknown_model_key_names_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let text = shipped_model().replace(
        "detection_range_m = 10.0",
        "detection_range_m = 10.0\ndetection_radius = 3.0",
    );
    let line = text
        .lines()
        .position(|l| l.starts_with("detection_radius"))
        .unwrap()
        + 1;
    let m = write(dir.path(), "model.toml", &text);
    let o = px4_cas(&words(&format!(
        "solve --model {} --out {}",
        m.display(),
        dir.path().join("p.json").display()
    )));
    assert_fails_with(
        &o,
        &[
            &format!("model.toml:{line}"),
            "sensor.detection_radius",
            "unknown field",
        ],
    );
}

#[test]
fn wrong_type_names_the_key_and_the_expected_type() {
    let o = check_default_policy_against_model_with("discount = 0.95", "discount = \"high\"");
    assert_fails_with(&o, &["model.toml:", "reward.discount", "expected f64"]);
}

#[test]
fn out_of_range_parameters_are_refused_with_the_expected_range() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.json");
    let cases = [
        (
            "discount = 0.95",
            "discount = 1.0",
            "reward.discount",
            "0 ≤ discount < 1",
        ),
        (
            "discount = 0.95",
            "discount = -0.1",
            "reward.discount",
            "0 ≤ discount < 1",
        ),
        (
            "detection_range_m = 10.0",
            "detection_range_m = 0.0",
            "sensor.detection_range_m",
            "positive",
        ),
        (
            "nmac_radius_m = 2.0",
            "nmac_radius_m = -2.0",
            "reward.nmac_radius_m",
            "positive",
        ),
        (
            "late_fraction = 0.0",
            "late_fraction = 1.5",
            "initial_belief.late_fraction",
            "between 0 and 1",
        ),
        (
            "max_unseen_steps = 3",
            "max_unseen_steps = 61",
            "protocol.max_unseen_steps",
            "at most mission.max_steps = 60",
        ),
        (
            "bank_reward = -1.0",
            "bank_reward = 1.0",
            "reward.bank_reward",
            "≤ 0 (banking must not pay)",
        ),
        (
            "behaviour = \"random\"",
            "behaviour = \"pursuing\"",
            "intruder.behaviour",
            "needs a 3-D model ([vertical]); in the plane use intercepting",
        ),
        (
            "kind = \"sector\"",
            "kind = \"scenarios\"\nscenarios = { head-on = 1, two-intruders = 1 }",
            "initial_belief.scenarios",
            "two-intruders has 2 intruders; the model has one",
        ),
    ];
    for (from, to, key, expected) in cases {
        let m = write(dir.path(), "model.toml", &shipped_model().replace(from, to));
        let o = px4_cas(&words(&format!(
            "solve --model {} --out {}",
            m.display(),
            out.display()
        )));
        assert_fails_on_one_line(&o, &["model.toml:", key, expected]);
    }
    let s = write(
        dir.path(),
        "solver.toml",
        &std::fs::read_to_string("config/solver.toml")
            .unwrap()
            .replace("\nparticles = ", "\nparticles = 0 #"),
    );
    let o = px4_cas(&words(&format!(
        "solve --solver {} --out {}",
        s.display(),
        out.display()
    )));
    assert_fails_on_one_line(&o, &["solver.toml:", "key `particles`", "at least 1"]);
    assert!(!out.exists(), "nothing written on bad input");
}

/// `solve` refuses each (model, from, to, key, expected): the model with `from` replaced by
/// `to` is refused naming the file, the key and what was expected, and nothing is written.
fn solve_refuses(cases: &[(&String, &str, &str, &str, &str)]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.json");
    for (model, from, to, key, expected) in cases {
        assert!(model.contains(from), "{from:?} is in the model");
        let m = write(dir.path(), "model.toml", &model.replace(from, to));
        let o = px4_cas(&words(&format!(
            "solve --model {} --out {}",
            m.display(),
            out.display()
        )));
        assert_fails_with(&o, &["model.toml:", key, expected]);
    }
    assert!(!out.exists(), "nothing written on bad input");
}

fn informed_model() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/model-informed.toml"),
    )
    .unwrap()
}

#[test]
fn bad_informed_sensor_speed_and_release_settings_are_refused_naming_the_key() {
    let (informed, paper) = (informed_model(), shipped_model());
    // (model, from, to, key, expected)
    let cases = [
        (
            &informed,
            "observations = \"informed\"",
            "observations = \"radar\"",
            "sensor.observations",
            "unknown variant `radar`, expected `lrn` or `informed`",
        ),
        (
            &informed,
            "bearing_sectors = 2",
            "bearing_sectors = 0",
            "sensor.bearing_sectors",
            "expected 1 to 36",
        ),
        (
            &informed,
            "range_bins_m = []",
            "range_bins_m = [8.0, 4.0]",
            "sensor.range_bins_m",
            "ascending",
        ),
        (
            &informed,
            "range_bins_m = []",
            "range_bins_m = [4.0, 15.0]",
            "sensor.range_bins_m",
            "below detection_range_m = 15",
        ),
        (
            &informed,
            "position_sigma_m = 1.0",
            "position_sigma_m = -1.0",
            "sensor.position_sigma_m",
            "≥ 0",
        ),
        (
            &informed,
            "position_sigma_m = 1.0",
            "position_sigma_m = 1.0\nclosing_within_s = 0.0",
            "sensor.closing_within_s",
            "seconds above 0",
        ),
        (
            &informed,
            "position_sigma_m = 1.0",
            "position_sigma_m = 1.0\nclosing_dmod_m = 5.0",
            "sensor.closing_dmod_m",
            "set closing_within_s too",
        ),
        (
            &informed,
            "position_sigma_m = 1.0",
            "position_sigma_m = 1.0\nclosing_within_s = 8.0\nclosing_dmod_m = 16.0",
            "sensor.closing_dmod_m",
            "expected 0 to detection_range_m = 15",
        ),
        (
            &paper,
            "detection_range_m = 10.0",
            "detection_range_m = 10.0\nclosing_within_s = 8.0",
            "sensor.closing_within_s",
            "applies only to observations = \"informed\"",
        ),
        (
            &informed,
            "max_unseen_steps = 1",
            "max_unseen_steps = 1\nclear_range_m = 5.0",
            "protocol.clear_range_m",
            "one of sensor.range_bins_m",
        ),
        (
            &informed,
            "release_flight = \"direct\"",
            "release_flight = \"straight\"",
            "protocol.release_flight",
            "unknown variant `straight`, expected `turn` or `direct`",
        ),
        (
            &informed,
            "behaviour = \"random\"",
            "behaviour = \"random\"\nspeed_range_mps = [3.0, 0.5]",
            "intruder.speed_range_mps",
            "0 < low ≤ high ≤ 10",
        ),
        (
            &paper,
            "detection_range_m = 10.0",
            "detection_range_m = 10.0\nbearing_sectors = 8",
            "sensor.bearing_sectors",
            "applies only to observations = \"informed\"",
        ),
    ];
    solve_refuses(&cases);
}

fn model_3d() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/model-3d.toml"))
        .unwrap()
}

#[test]
fn bad_3d_settings_are_refused_naming_the_key() {
    let (three_d, informed) = (model_3d(), informed_model());
    // (model, from, to, key, expected)
    let cases = [
        (
            &three_d,
            "climb_rate_mps = 1.5",
            "climb_rate_mps = -1.5",
            "vertical.climb_rate_mps",
            "above 0 and at most 8 m/s",
        ),
        (
            &three_d,
            "descent_rate_mps = 1.0",
            "descent_rate_mps = 0.0",
            "vertical.descent_rate_mps",
            "above 0 and at most 8 m/s",
        ),
        (
            &three_d,
            "nmac_half_height_m = 1.5",
            "nmac_half_height_m = -1.0",
            "vertical.nmac_half_height_m",
            "positive, finite",
        ),
        (
            &three_d,
            "hold_reward = -1.0",
            "hold_reward = 2.0",
            "vertical.hold_reward",
            "≤ 0",
        ),
        (
            &three_d,
            "intruder_altitude_m = [-4.0, 4.0]",
            "intruder_altitude_m = [4.0, -4.0]",
            "vertical.intruder_altitude_m",
            "low ≤ high",
        ),
        (
            &three_d,
            "altitude_bins_m = [-2.5, 0.0, 2.5]",
            "altitude_bins_m = [2.5, 0.0]",
            "sensor.altitude_bins_m",
            "ascending",
        ),
        (
            &three_d,
            "release_flight = \"direct\"",
            "release_flight = \"turn\"",
            "protocol.release_flight",
            "needs release_flight = \"direct\"",
        ),
        (
            &informed,
            "range_bins_m = []",
            "range_bins_m = []\naltitude_bins_m = [0.0]",
            "sensor.altitude_bins_m",
            "needs a 3-D model",
        ),
        (
            &informed,
            "range_bins_m = []",
            "range_bins_m = []\nvertical_rate_bins_mps = [0.0]",
            "sensor.vertical_rate_bins_mps",
            "needs a 3-D model",
        ),
        (
            &three_d,
            "altitude_bins_m = [-2.5, 0.0, 2.5]",
            "altitude_bins_m = [-2.5, 0.0, 2.5]\nvertical_rate_bins_mps = [0.5, -0.5]",
            "sensor.vertical_rate_bins_mps",
            "ascending, finite edges (the intruder's vertical rate",
        ),
    ];
    solve_refuses(&cases);
    // The simulator's vertical loop is checked too.
    let dir = tempfile::tempdir().unwrap();
    let sim =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml"))
            .unwrap();
    let s = write(
        dir.path(),
        "sim.toml",
        &format!("{sim}\n[vertical_loop]\nmax_up_mps = -3.0\n"),
    );
    let o = px4_cas(&words(&format!(
        "sim campaign --model config/model-3d.toml --sim {} --scenario random --controller unequipped --encounters 10",
        s.display()
    )));
    assert_fails_with(&o, &["sim.toml", "vertical_loop", "max_up_mps"]);
}

#[test]
fn a_plane_policy_and_a_3d_model_are_refused_for_each_other_naming_both() {
    // A 3-D model file given with a plane policy: the actions differ, named in one line.
    let o = px4_cas(&words(
        "policy check policies/informed.json --model config/model-3d.toml",
    ));
    assert_fails_on_one_line(&o, &["policies/informed.json", "config/model-3d.toml"]);
    let o = px4_cas(&words(
        "sim campaign --policy policies/informed.json --model config/model-3d.toml --scenario random --controller mcvi --encounters 10",
    ));
    assert_fails_on_one_line(&o, &["policies/informed.json", "--across-models"]);
}

#[test]
fn a_warm_start_with_other_actions_or_a_missing_file_is_refused_on_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.json");
    let out = out.display().to_string();
    let solve = |rest: &str| {
        let mut args = words(rest);
        args.extend(["--out", &out]);
        px4_cas(&args)
    };
    // The 3-D policy climbs and descends; the plane model cannot.
    let o = solve("solve --warm-start policies/3d.json --model config/model-informed.toml");
    assert_fails_on_one_line(
        &o,
        &[
            "policies/3d.json: cannot start from it: actions are",
            "climb",
        ],
    );
    let o = solve("solve --warm-start policies/none.json");
    assert_fails_on_one_line(&o, &["policies/none.json"]);
    assert!(!Path::new(&out).exists(), "nothing written on bad input");
}

#[test]
fn a_reader_that_goes_away_ends_the_json_quietly_not_with_a_panic() {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args(words(
            "sim trace --scenario random --controller mcvi --first-nmac --search 2000 --json",
        ))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // as `| head -0` would
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.status.success(), "{err}");
}

#[test]
fn unknown_solver_key_names_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.json");
    let text = std::fs::read_to_string("config/solver.toml")
        .unwrap()
        .replace("\nparticles = ", "\nparticle_count = 64\nparticles = ");
    let line = text
        .lines()
        .position(|l| l.starts_with("particle_count"))
        .unwrap()
        + 1;
    let s = write(dir.path(), "solver.toml", &text);
    let o = px4_cas(&words(&format!(
        "solve --solver {} --out {}",
        s.display(),
        out.display()
    )));
    assert_fails_on_one_line(
        &o,
        &[
            &format!("solver.toml:{line}"),
            "key `particle_count`",
            "unknown field",
            "expected one of",
        ],
    );
    assert!(!out.exists(), "nothing written on bad input");
}

#[test]
fn truncated_policy_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = default_policy();
    let p = write(dir.path(), "p.json", &text[..text.len() / 2]);
    assert_fails_with(
        &px4_cas(&["policy", "check", p.to_str().unwrap()]),
        &["p.json", "truncated"],
    );
}

#[test]
fn corrupted_policy_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "p.json",
        &default_policy().replacen("\"nodes\"", "\"nodez\"", 1),
    );
    assert_fails_with(
        &px4_cas(&["policy", "info", p.to_str().unwrap()]),
        &["p.json", "not a valid policy file", "line"],
    );
    let p = write(
        dir.path(),
        "q.json",
        &default_policy().replacen(
            "\"detection_range_m\": 10.0",
            "\"detection_range_m\": 12.0",
            1,
        ),
    );
    assert_fails_with(
        &px4_cas(&["policy", "eval", p.to_str().unwrap()]),
        &["q.json", "do not match model.fingerprint"],
    );
}

#[test]
fn policy_for_another_model_is_refused() {
    let o = check_default_policy_against_model_with(
        "detection_range_m = 10.0",
        "detection_range_m = 15.0",
    );
    assert_fails_with(
        &o,
        &[
            "solved for another model",
            "sensor.detection_range_m (10.0 vs 15.0)",
        ],
    );
}

#[test]
fn dangling_edge_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&default_policy()).unwrap();
    let n = v["nodes"].as_array().unwrap().len();
    v["nodes"][1]["next"][1] = serde_json::json!(n + 7);
    let p = write(dir.path(), "p.json", &serde_json::to_string(&v).unwrap());
    assert_fails_with(
        &px4_cas(&["policy", "check", p.to_str().unwrap()]),
        &["node 1, observation 1", "does not exist"],
    );
    v["nodes"][1]["next"] = serde_json::json!([0, 0]);
    let p = write(dir.path(), "q.json", &serde_json::to_string(&v).unwrap());
    assert_fails_with(
        &px4_cas(&["policy", "check", p.to_str().unwrap()]),
        &["one successor each"],
    );
}

/// `policy check` of the shipped default policy with its `version` set to `version`.
fn check_default_policy_as_version(version: u32) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let text = default_policy().replacen("\"version\": 2", &format!("\"version\": {version}"), 1);
    let p = write(dir.path(), "p.json", &text);
    px4_cas(&["policy", "check", p.to_str().unwrap()])
}

#[test]
fn newer_format_version_is_refused() {
    assert_fails_with(
        &check_default_policy_as_version(3),
        &["version 3 is not supported"],
    );
}

#[test]
fn version_1_policy_is_refused_with_the_command_that_re_solves_it() {
    assert_fails_with(
        &check_default_policy_as_version(1),
        &[
            "version 1 is no longer read",
            "N always hands control back",
            // The seed policies/default.json records.
            "px4-cas solve --model M --seed 6 --out F",
            "max_unseen_steps = 0",
        ],
    );
}

#[test]
fn compare_refuses_a_policy_for_another_model_naming_it_on_one_line() {
    // policies/flight.json was solved for config/model-flight.toml.
    let o = px4_cas(&words(
        "policy compare policies/default.json policies/flight.json --model config/model.toml --runs 100",
    ));
    assert_fails_on_one_line(
        &o,
        &[
            "error: policies/flight.json: ",
            "solved for another model than config/model.toml",
            "(policy) and sha256:",
            "(model) differ in",
        ],
    );
    assert!(o.stdout.is_empty(), "nothing flown on bad input");
    // Without --model the encounters come from the embedded config/model.toml.
    assert_fails_on_one_line(
        &px4_cas(&words("policy compare policies/flight.json --runs 100")),
        &[
            "policies/flight.json: ",
            "another model than <embedded config/model.toml>",
            "Re-solve with `px4-cas solve` or",
        ],
    );
}

#[test]
fn hindsight_refuses_a_policy_with_actions_the_model_lacks() {
    let o = px4_cas(&words(
        "policy compare policies/3d.json --model config/model.toml --across-models --hindsight --runs 100",
    ));
    assert_fails_on_one_line(
        &o,
        &[
            "error: policies/3d.json: --hindsight bounds config/model.toml's 3 actions",
            "(left, straight, right, climb, descend, hold)",
        ],
    );
    assert!(o.stdout.is_empty(), "nothing flown on bad input");
}

#[test]
fn compare_refuses_a_missing_policy_and_too_few_runs() {
    assert_fails_on_one_line(
        &px4_cas(&words(
            "policy compare policies/default.json policies/missing.json --runs 100",
        )),
        &["policies/missing.json", "cannot read the file"],
    );
    assert_fails_on_one_line(
        &px4_cas(&words("policy compare policies/default.json --runs 1")),
        &["--runs must be at least 2", "got 1"],
    );
}

#[test]
fn an_offboard_loss_action_the_bench_does_not_model_is_refused_with_those_it_does() {
    let o = px4_cas(&words("vehicle --com-obl-rc-act 3 --max-s 1"));
    assert_fails_on_one_line(
        &o,
        &[
            "--com-obl-rc-act 3",
            "0 (Position), 1 (Altitude), 4 (Land) and 5 (Hold)",
        ],
    );
}
