//! Start-up refuses bad configuration and bad policies with clear errors (file, line, key,
//! what was expected) and exit code 1, never a panic; `config check` says what `run` would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn px4_cas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("px4-cas runs")
}

fn shipped() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/px4-cas.toml"))
        .unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `run` and `config check` on `text` both fail with every needle in stderr.
fn refused(text: &str, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "px4-cas.toml", text);
    for args in [
        vec!["run", "--config", f.to_str().unwrap()],
        vec!["config", "check", f.to_str().unwrap()],
    ] {
        let o = px4_cas(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: stderr lacks {n:?}: {err}");
        }
    }
}

#[test]
fn the_shipped_configuration_checks() {
    let o = px4_cas(&["config", "check", "config/px4-cas.toml", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["links"][0]["address"], "udpin:127.0.0.1:14540");
    assert_eq!(v["links"][0]["signing"], "off");
    assert_eq!(v["links"][0]["telemetry_from"][0], "1:1");
    assert_eq!(v["warnings"], serde_json::json!([]));
    assert_eq!(v["model_checked"], true);
    assert!(v["model_mismatch"].is_null());
}

#[test]
fn unknown_keys_and_bad_values_are_located() {
    refused(
        &shipped().replace("stale_s = 3.0", "stale = 3.0"),
        &[
            "px4-cas.toml:54: key `traffic.stale`",
            "unknown field `stale`",
        ],
    );
    refused(
        &shipped().replace("telemetry_stale_s = 0.5", "telemetry_stale_s = -0.5"),
        &["key `watchdog.telemetry_stale_s`", "must be a positive"],
    );
    refused(
        &shipped().replace("fallback_mode = \"mission\"", "fallback_mode = \"land\""),
        &["key `offboard.fallback_mode`", "unknown variant `land`"],
    );
    refused(
        &shipped().replace("udpin:127.0.0.1:14540", "udp:14540"),
        &["key `links.autopilot.address`", "expected udpin:HOST:PORT"],
    );
    refused(
        &shipped().replace("setpoint_rate_hz = 10.0", "setpoint_rate_hz = 2.0"),
        &["key `offboard.setpoint_rate_hz`", "between 10 and 100"],
    );
}

#[test]
fn a_missing_file_is_named() {
    let o = px4_cas(&["run", "--config", "no/such/px4-cas.toml"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err.contains("no/such/px4-cas.toml: cannot read the file"),
        "{err}"
    );
}

#[test]
fn a_bad_policy_stops_start_up() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "broken.json", "{\"format\": \"px4-cas-policy\"");
    refused(
        &shipped().replace("policies/flight.json", policy.to_str().unwrap()),
        &[policy.to_str().unwrap()],
    );
}

#[test]
fn a_policy_for_another_model_is_refused_unless_overridden() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = std::fs::read_to_string(root.join("config/model-flight.toml"))
        .unwrap()
        .replace("detection_range_m = 10.0", "detection_range_m = 12.0");
    let model = write(dir.path(), "model.toml", &model);
    let text = shipped().replace("config/model-flight.toml", model.to_str().unwrap());
    refused(
        &text,
        &[
            "policies/flight.json",
            "sensor.detection_range_m",
            "allow_model_mismatch = true",
        ],
    );
    let allowed = write(
        dir.path(),
        "allowed.toml",
        &text.replace(
            "allow_model_mismatch = false",
            "allow_model_mismatch = true",
        ),
    );
    let o = px4_cas(&["config", "check", allowed.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["model_mismatch"]
        .as_str()
        .unwrap()
        .contains("sensor.detection_range_m"));
}
