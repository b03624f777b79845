//! The shipped policies are what `config/` says they are: `policies/default.json` solved for
//! the paper's model (`config/model.toml`), `policies/flight.json` for the flight model
//! (`config/model-flight.toml`), `policies/informed.json` for the informed sensor's model
//! (`config/model-informed.toml`), `policies/3d.json` for the 3-D model
//! (`config/model-3d.toml`), all with `config/solver.toml` (each with its own seed).
//! `policies/default.json` and `policies/3d.json` are this solver's solves of their models
//! started from the policies shipped before them (`policies/default-start.json`,
//! `policies/3d-start.json`, `solve --warm-start`), and re-solving them so reproduces them
//! bit for bit (the 3-D one takes two minutes: ignored by default). The flight and informed
//! policies were solved by the solver before its trials went on from the checked graph
//! (docs/solver.md, "The shipped policies"): this solver, started from each of them,
//! returns graphs worth more on their models that collide more in the scenarios, so they
//! are shipped as solved then and this solver does not reproduce them.

use std::path::Path;
use std::process::Command;

use px4_cas::encounter::params::ModelParams;
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::pomdp::mcvi::SolverParams;

/// (policy, the model it was solved for).
const SHIPPED: [(&str, &str); 4] = [
    ("policies/default.json", "config/model.toml"),
    ("policies/flight.json", "config/model-flight.toml"),
    ("policies/informed.json", "config/model-informed.toml"),
    ("policies/3d.json", "config/model-3d.toml"),
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn shipped_policies_match_their_models() {
    for (policy, model) in SHIPPED {
        let p = EncounterPolicy::load(&root().join(policy)).expect("shipped policy loads");
        let params = ModelParams::load(&root().join(model)).expect("shipped model loads");
        p.check_model(&params, Path::new(model))
            .unwrap_or_else(|e| panic!("{policy}: {e}"));
    }
}

#[test]
fn shipped_policies_were_solved_with_the_shipped_solver_settings() {
    let text = std::fs::read_to_string(root().join("config/solver.toml")).unwrap();
    let shipped: SolverParams = toml::from_str(&text).unwrap();
    for (policy, _) in SHIPPED {
        let p = EncounterPolicy::load(&root().join(policy)).unwrap();
        // The seed is each policy's own (`solve --seed`); everything else is the file's.
        let settings = SolverParams {
            seed: shipped.seed,
            ..p.file.solver.clone()
        };
        assert_eq!(settings, shipped, "{policy}");
    }
}

/// The policy each shipped policy was solved from (`solve --warm-start`), if any.
const WARM_STARTS: [(&str, &str); 2] = [
    ("policies/default.json", "policies/default-start.json"),
    ("policies/3d.json", "policies/3d-start.json"),
];

fn warm_start_of(policy: &str) -> Option<&'static str> {
    WARM_STARTS
        .iter()
        .find(|(p, _)| *p == policy)
        .map(|(_, start)| *start)
}

#[test]
fn a_warm_started_policy_records_the_digest_of_the_file_it_started_from() {
    for (policy, _) in SHIPPED {
        let recorded = EncounterPolicy::load(&root().join(policy))
            .unwrap()
            .file
            .warm_start;
        let start = warm_start_of(policy).map(|start| {
            EncounterPolicy::load(&root().join(start))
                .unwrap_or_else(|e| panic!("{start}: {e}"))
                .file
                .digest
                .expect("the start has a digest")
        });
        assert_eq!(recorded, start, "{policy}");
    }
}

/// Re-solves `model` with the shipped solver settings, the policy's recorded seed and its
/// warm start, and compares with `policy`'s bytes.
fn resolving_reproduces(policy: &str, model: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("again.json");
    let seed = EncounterPolicy::load(&root().join(policy))
        .unwrap()
        .file
        .solver
        .seed
        .to_string();
    let status = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args([
            "solve",
            "--model",
            model,
            "--solver",
            "config/solver.toml",
            "--seed",
            &seed,
            "--out",
            out.to_str().unwrap(),
        ])
        .args(
            warm_start_of(policy)
                .map(|start| ["--warm-start", start])
                .into_iter()
                .flatten(),
        )
        .current_dir(root())
        .status()
        .unwrap();
    assert!(status.success());
    let shipped = std::fs::read(root().join(policy)).unwrap();
    assert!(
        std::fs::read(&out).unwrap() == shipped,
        "re-solved policy differs from {policy}"
    );
}

#[test]
fn resolving_with_the_recorded_seed_reproduces_the_default_policy() {
    resolving_reproduces("policies/default.json", "config/model.toml");
}

/// `cargo test --release --test suite default_policy:: -- --ignored` (two minutes on 2 cores).
#[test]
#[ignore = "a 140-trial 3-D solve: two minutes"]
fn resolving_with_the_recorded_seed_and_start_reproduces_the_3d_policy() {
    resolving_reproduces("policies/3d.json", "config/model-3d.toml");
}

#[test]
fn policy_info_reports_the_walk_each_shipped_policy_was_solved_for() {
    for ((policy, _), unseen) in SHIPPED.into_iter().zip([3, 4, 1, 1]) {
        let o = Command::new(env!("CARGO_BIN_EXE_px4-cas"))
            .current_dir(root())
            .args(["policy", "info", policy, "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let p = EncounterPolicy::load(&root().join(policy)).unwrap();
        assert_eq!(info["version"], 2, "{policy}");
        assert_eq!(info["max_unseen_steps"], unseen, "{policy}");
        assert_eq!(info["nodes"], p.graph.len(), "{policy}");
        assert_eq!(
            info["warm_start"],
            serde_json::json!(p.file.warm_start),
            "{policy}"
        );
    }
}

/// The policies the shipped daemon configurations fly avoid a head-on intruder first seen
/// close ahead, on either side: the L/R/N flight policy banks away from it, the 3-D policy
/// (the shipped `config/px4-cas.toml`) banks away, climbs or descends — never flies on
/// straight or hovers in its path. The daemon re-enters the graph so after a telemetry gap
/// (`tests/suite/faults.rs`, "telemetry gap"); a policy whose entry flies straight collides there
/// (docs/experiments.md, "The informed policy").
#[test]
fn the_daemons_policies_avoid_a_close_head_on_intruder_at_first_sight() {
    use px4_cas::cas::classifier::{classify, Intruder, Own};
    use px4_cas::cas::executor::McviExecutor;
    use px4_cas::cas::{Avoidance, Command};
    use px4_cas::encounter::geometry::{Pose, Turn};
    use px4_cas::encounter::vertical::Manoeuvre;
    use std::f64::consts::FRAC_PI_2;

    for (config_file, vertical) in [
        ("config/px4-cas.toml", true),
        ("config/px4-cas-flight.toml", false),
    ] {
        let text = std::fs::read_to_string(root().join(config_file)).unwrap();
        let config: toml::Value = toml::from_str(&text).unwrap();
        let file = config["policy"]["file"].as_str().expect("[policy] file");
        let policy = std::sync::Arc::new(EncounterPolicy::load(&root().join(file)).unwrap());
        assert_eq!(policy.model.is_3d(), vertical, "{config_file}: {file}");
        let own = Own::flying(Pose::new(0.0, 0.0, FRAC_PI_2), 1.0);
        // 4 m ahead, 0.5 m to the East (right) or West (left), flying South at our speed.
        for (x_m, away) in [(0.5, Turn::Left), (-0.5, Turn::Right)] {
            let intruder = Intruder::flying(7, &Pose::new(x_m, 4.0, -FRAC_PI_2), 1.0);
            let mut executor = McviExecutor::new(policy.clone());
            let sensor = executor
                .sensor()
                .expect("a policy brings its sensor")
                .clone();
            let seen = classify(&sensor, &own, &[intruder]).observation;
            let command = executor.decide(seen);
            let avoids = command == Command::Bank(away)
                || (vertical
                    && matches!(
                        command,
                        Command::Manoeuvre(Manoeuvre::Climb | Manoeuvre::Descend)
                    ));
            assert!(
                avoids,
                "{file}: intruder 4 m ahead, {x_m} m East, seen as {}: {command:?}",
                sensor.name(seen)
            );
        }
    }
}
