//! `px4-cas analyze` on PX4's own flight logs (ULog) of the opposite-flight encounter on
//! real PX4 SITL (tests/fixtures/README.md): the closest approach, the OFFBOARD span and who
//! asked for it, the same story as the daemon's recorder log of the same flight, and bad
//! input refused with a clear error, never a panic.

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;

use crate::common;
use common::px4_cas;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// `px4-cas analyze LOG --json`, the SVG into `dir`; requires success.
fn analyze_json(log: &Path, dir: &Path) -> Value {
    let svg = dir.join("flight.svg");
    let o = px4_cas(&[
        "analyze",
        log.to_str().unwrap(),
        "--json",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "analyze {}: {err}", log.display());
    assert!(
        std::fs::read_to_string(&svg).unwrap().starts_with("<svg"),
        "no plot"
    );
    serde_json::from_slice(&o.stdout).expect("stdout is one JSON document")
}

fn f64_at(v: &Value, pointer: &str) -> f64 {
    v.pointer(pointer)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{pointer} is not a number in {v:#}"))
}

fn assert_near(what: &str, got: f64, want: f64, tolerance: f64) {
    assert!(
        (got - want).abs() <= tolerance,
        "{what}: {got} is not {want} ± {tolerance}"
    );
}

/// The avoided flight's ULog decompressed.
fn avoided_ulog() -> Vec<u8> {
    let xz = std::fs::read(fixture("px4-sitl-opposite-avoided.ulg.xz")).unwrap();
    let mut ulog = vec![];
    lzma_rs::xz_decompress(&mut xz.as_slice(), &mut ulog).unwrap();
    ulog
}

#[test]
fn the_avoided_flight_keeps_4_5_m_and_the_daemon_commands_offboard_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let a = analyze_json(&fixture("px4-sitl-opposite-avoided.ulg.xz"), dir.path());
    assert_eq!(a["format"], "ulog");
    assert_near(
        "closest approach (m)",
        f64_at(&a, "/metrics/min_dis_m"),
        4.54,
        0.05,
    );
    assert_eq!(a["metrics"]["nmac"], false);
    let encounters = a["encounters"].as_array().unwrap();
    assert_eq!(encounters.len(), 1, "one intruder: {encounters:#?}");
    assert_eq!(encounters[0]["icao_hex"], "4840D6");
    assert_near(
        "its time (s)",
        f64_at(&a, "/encounters/0/closest_t_s"),
        34.74,
        0.05,
    );

    let spans = a["offboard"].as_array().unwrap();
    assert_eq!(spans.len(), 1, "one OFFBOARD span: {spans:#?}");
    assert_near(
        "OFFBOARD from (s)",
        f64_at(&a, "/offboard/0/start_t_s"),
        30.90,
        0.05,
    );
    assert_near(
        "OFFBOARD to (s)",
        f64_at(&a, "/offboard/0/end_t_s"),
        38.34,
        0.05,
    );
    assert_eq!(spans[0]["entered_by"], "px4-cas (1:191)");
    assert_eq!(spans[0]["left_to"], "AUTO.MISSION");
    assert_eq!(spans[0]["left_by"], "px4-cas (1:191)");
    // Both switches, in the mode list, with the commands behind them.
    let modes = a["modes"].as_array().unwrap();
    let offboard = modes.iter().position(|m| m["mode"] == "OFFBOARD").unwrap();
    for m in &modes[offboard..=offboard + 1] {
        assert_eq!(m["command"]["command"], "DO_SET_MODE", "{m:#}");
        assert_eq!(m["command"]["source_component"], 191, "{m:#}");
        assert_eq!(m["command"]["result"], "ACCEPTED", "{m:#}");
    }
    assert_eq!(modes[offboard + 1]["mode"], "AUTO.MISSION");

    // The setpoints PX4 received in OFFBOARD, and how closely it flew them.
    assert_eq!(a["metrics"]["act_num"], 6);
    let tracking = &spans[0]["tracking"];
    assert!(
        tracking["setpoints"].as_u64().unwrap() >= 30,
        "{tracking:#}"
    );
    let (mean, max) = (f64_at(tracking, "/mean_m"), f64_at(tracking, "/max_m"));
    assert!(0.0 < mean && mean <= max && max < 3.0, "{tracking:#}");
    assert_eq!(a["reached"], true);
}

#[test]
fn the_unequipped_flight_collides() {
    let dir = tempfile::tempdir().unwrap();
    let a = analyze_json(&fixture("px4-sitl-opposite-unequipped.ulg.xz"), dir.path());
    assert_near(
        "closest approach (m)",
        f64_at(&a, "/metrics/min_dis_m"),
        0.07,
        0.05,
    );
    assert_eq!(a["metrics"]["nmac"], true);
    assert_eq!(a["encounters"][0]["nmac"], true);
    assert_eq!(a["offboard"].as_array().unwrap().len(), 0);
    assert_eq!(a["metrics"]["act_num"], 0);
    let mission = a["modes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["mode"] == "AUTO.MISSION")
        .unwrap();
    assert_near("AUTO.MISSION (s)", f64_at(mission, "/t_s"), 18.18, 0.05);
    assert_eq!(mission["commanded_by"], "ground station (255:190)");
}

/// The first timeline event `what` = `value` of a recorder analysis, s.
fn recorder_event(r: &Value, what: &str, value: &str) -> f64 {
    let events = r["timeline"].as_array().unwrap();
    let e = events
        .iter()
        .find(|e| e["what"] == what && e["value"] == value)
        .unwrap_or_else(|| panic!("no {what} {value} in {events:#?}"));
    f64_at(e, "/t_s")
}

/// The daemon's recorder and PX4's ULog of the same flight tell the same story. The
/// recorder's clock starts with the daemon, and its mode column is PX4's HEARTBEAT read at
/// 1 Hz decision ticks (up to about two seconds late at each end), so the two are aligned
/// by what both time exactly: the daemon's release. Its "releasing" tick is when it sent
/// DO_SET_MODE AUTO.MISSION; PX4 logged that command (`vehicle_command`) on receipt. The
/// daemon's OFFBOARD request left `prestream_s` after its "engaging" tick (0.5 s in the
/// configuration the fixture was flown with), so its commanded OFFBOARD span is
/// releasing − (engaging + 0.5 s).
#[test]
fn the_ulog_and_the_recorder_log_of_the_avoided_flight_agree() {
    const PRESTREAM_S: f64 = 0.5;
    let dir = tempfile::tempdir().unwrap();
    let u = analyze_json(&fixture("px4-sitl-opposite-avoided.ulg.xz"), dir.path());
    let r = analyze_json(
        &fixture("px4-sitl-opposite-avoided.recorder.jsonl"),
        dir.path(),
    );
    assert_eq!(r["format"], "recorder");

    // One engagement in each.
    let engagements = r["timeline"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["what"] == "control" && e["value"] == "engaging")
        .count();
    assert_eq!(engagements, 1);
    assert_eq!(u["offboard"].as_array().unwrap().len(), 1);
    // The same closest approach, and the same banks.
    let (u_min, r_min) = (
        f64_at(&u, "/metrics/min_dis_m"),
        f64_at(&r, "/metrics/min_dis_m"),
    );
    assert_near("recorder's minDis against the ULog's", r_min, u_min, 0.2);
    assert_eq!(u["metrics"]["act_num"], r["metrics"]["act_num"]);

    // Aligned by the release command.
    let release = u["modes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["mode"] == "AUTO.MISSION" && m["commanded_by"] == "px4-cas (1:191)")
        .expect("the daemon's release in the ULog");
    let offset_s = f64_at(release, "/command/t_s") - recorder_event(&r, "control", "releasing");
    let engaging_s = recorder_event(&r, "control", "engaging");
    let recorder_span_s = recorder_event(&r, "control", "releasing") - (engaging_s + PRESTREAM_S);
    assert_near(
        "the recorder's commanded OFFBOARD span against the ULog's (s)",
        recorder_span_s,
        f64_at(&u, "/offboard/0/duration_s"),
        0.2,
    );
    // On the common clock the recorder sees OFFBOARD come and go after PX4 did, by at most
    // a HEARTBEAT period and a decision period.
    for (mode, ulog_s) in [
        ("OFFBOARD", f64_at(&u, "/offboard/0/start_t_s")),
        ("AUTO.MISSION", f64_at(&u, "/offboard/0/end_t_s")),
    ] {
        let seen_s = r["timeline"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["what"] == "mode" && e["value"] == mode)
            .map(|e| f64_at(e, "/t_s") + offset_s)
            .find(|&t| t >= engaging_s + offset_s)
            .unwrap();
        assert!(
            (0.0..=2.0).contains(&(seen_s - ulog_s)),
            "{mode}: PX4 at {ulog_s:.2} s, the recorder at {seen_s:.2} s"
        );
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `px4-cas analyze FILE` fails with one `error:` line naming the file, containing every
/// `needle`, without a panic.
fn assert_refused(file: &Path, needles: &[&str]) {
    let svg = file.with_extension("svg");
    let o = px4_cas(&[
        "analyze",
        file.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "exit code; stderr: {err}");
    assert!(!err.contains("panicked"), "panicked: {err}");
    assert!(
        err.starts_with("error: ") && err.trim_end().lines().count() == 1,
        "expected one `error: ` line: {err}"
    );
    assert!(
        err.contains(file.to_str().unwrap()),
        "names the file: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
    assert!(!svg.exists(), "no plot of a refused file");
}

#[test]
fn a_ulog_cut_at_half_is_refused_as_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let ulog = avoided_ulog();
    let cut = dir.path().join("cut.ulg");
    std::fs::write(&cut, &ulog[..ulog.len() / 2]).unwrap();
    assert_refused(&cut, &["truncated", "expected a complete ULog"]);
    // The same cut through the compressed file.
    let xz = std::fs::read(fixture("px4-sitl-opposite-avoided.ulg.xz")).unwrap();
    let cut_xz = dir.path().join("cut.ulg.xz");
    std::fs::write(&cut_xz, &xz[..xz.len() / 2]).unwrap();
    assert_refused(&cut_xz, &["xz", "truncated or corrupt"]);
}

#[test]
fn a_file_that_is_neither_ulog_nor_json_lines_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("flight.png");
    std::fs::write(&png, b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR").unwrap();
    assert_refused(&png, &["neither a ULog", "nor JSON lines", "expected"]);
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "flew the opposite encounter, all fine\n").unwrap();
    assert_refused(&text, &["neither a ULog", "(ULog, .ulg"]);
    // JSON, but not the recorder's lines.
    let json = dir.path().join("other.jsonl");
    std::fs::write(&json, "{\"hello\": 1}\n").unwrap();
    assert_refused(&json, &["not a flight recorder log", "line 1"]);
}

#[test]
fn an_empty_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.ulg");
    std::fs::write(&empty, b"").unwrap();
    assert_refused(&empty, &["empty", "expected PX4's flight log (ULog"]);
}

/// A ULog header, then one format definition whose array size overflows `usize`: the
/// parser unwraps on it, `analyze` still answers with an error.
#[test]
fn a_ulog_the_parser_chokes_on_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mut ulog = b"ULog\x01\x12\x35\x01".to_vec();
    ulog.extend(0u64.to_le_bytes());
    let format = b"t:uint64_t timestamp;float[99999999999999999999999] x;";
    ulog.extend(u16::try_from(format.len()).unwrap().to_le_bytes());
    ulog.push(b'F');
    ulog.extend(format);
    let bad = dir.path().join("bad.ulg");
    std::fs::write(&bad, &ulog).unwrap();
    assert_refused(&bad, &["not a readable ULog"]);
}
