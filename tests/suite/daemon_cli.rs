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

fn config(name: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(name)).unwrap()
}

/// The shipped configuration (the 3-D policy).
fn shipped() -> String {
    config("config/px4-cas.toml")
}

/// The shipped configuration flying the L/R/N flight policy.
fn flight() -> String {
    config("config/px4-cas-flight.toml")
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
            "px4-cas.toml:56: key `traffic.stale`",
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
        &shipped().replace("policies/3d.json", policy.to_str().unwrap()),
        &[policy.to_str().unwrap()],
    );
}

/// The settings of a configuration file: its lines without comments or blanks.
fn settings(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| l.split(" #").next().unwrap().trim().to_string())
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect()
}

#[test]
fn a_3d_policy_flies_with_its_model_and_is_refused_with_a_plane_one() {
    // The shipped configuration flies the 3-D policy; the flight one is the same file but
    // for its policy and model.
    let expected = shipped()
        .replace("policies/3d.json", "policies/flight.json")
        .replace("config/model-3d.toml", "config/model-flight.toml");
    assert_eq!(settings(&flight()), settings(&expected));
    for file in ["config/px4-cas.toml", "config/px4-cas-flight.toml"] {
        let o = px4_cas(&["config", "check", file, "--json"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    for (policy, model, theirs, ours) in [
        (
            "policies/3d.json",
            "config/model-informed.toml",
            "3-D ([vertical]: climb, descend, hold)",
            "plane (no [vertical])",
        ),
        (
            "policies/informed.json",
            "config/model-3d.toml",
            "plane (no [vertical])",
            "3-D ([vertical]: climb, descend, hold)",
        ),
    ] {
        let text = flight()
            .replace("policies/flight.json", policy)
            .replace("config/model-flight.toml", model)
            .replace(
                "allow_model_mismatch = false",
                "allow_model_mismatch = true",
            );
        refused(
            &text,
            &[&format!(
                "{policy}: the policy was solved for a {theirs} model, {model} is a {ours} model"
            )],
        );
    }
}

#[test]
fn a_negative_floor_is_refused() {
    let text = shipped().replace("min_height_m = 5.0", "min_height_m = -2.0");
    refused(
        &text,
        &[
            "key `floor.min_height_m`",
            "-2 must be between 0.5 and 1000",
        ],
    );
}

#[test]
fn a_policy_for_another_sensor_is_refused_even_when_overridden() {
    let text = flight()
        .replace("policies/flight.json", "policies/informed.json")
        .replace(
            "allow_model_mismatch = false",
            "allow_model_mismatch = true",
        );
    refused(
        &text,
        &[
            "policies/informed.json: the policy observes \"informed\" ([sensor] observations), \
             config/model-flight.toml says \"lrn\"",
            "allow_model_mismatch does not cover the sensor",
        ],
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
    let text = flight().replace("config/model-flight.toml", model.to_str().unwrap());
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

/// The shipped configuration with the autopilot link requiring signatures keyed by `key`.
fn signed(key: &Path) -> String {
    shipped()
        .replace("signing = \"off\"", "signing = \"require\"")
        .replace(
            "key_file = \"\"",
            &format!("key_file = {:?}", key.to_str().unwrap()),
        )
}

#[test]
fn key_files_are_refused_unless_private_present_and_of_a_key_length() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("mavlink-key");
    let shown = key.to_str().unwrap();
    let line = "px4-cas.toml:19: key `links.autopilot.key_file`";
    refused(
        &signed(&key),
        &[line, shown, "No such file", "head -c 32 /dev/urandom"],
    );
    std::fs::write(&key, [7u8; 32]).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    refused(
        &signed(&key),
        &[
            line,
            "group or others may access it (mode 0644)",
            &format!("run `chmod 600 {shown}`"),
        ],
    );
    std::fs::write(&key, [7u8; 31]).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    refused(
        &signed(&key),
        &[line, "31 bytes; expected 32 raw bytes", "64 hexadecimal"],
    );
    let generated = dir.path().join("generated-key");
    let o = px4_cas(&["key", "generate", "--out", generated.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let config = write(dir.path(), "generated.toml", &signed(&generated));
    let o = px4_cas(&["config", "check", config.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = px4_cas(&["key", "generate", "--out", generated.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "never over an existing key");
    std::fs::write(&key, format!("{}\n", "ab".repeat(32))).unwrap();
    let config = write(dir.path(), "px4-cas.toml", &signed(&key));
    let o = px4_cas(&["config", "check", config.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["links"][0]["signing"], "require");
    for output in [&o.stdout, &o.stderr] {
        let text = String::from_utf8_lossy(output);
        assert!(
            !text.contains("abababab"),
            "the key is never printed: {text}"
        );
    }
}

#[test]
fn listening_on_every_interface_needs_signatures() {
    let wildcard = shipped().replace("udpin:127.0.0.1:14540", "udpin:0.0.0.0:14540");
    refused(
        &wildcard,
        &[
            "px4-cas.toml:14: key `links.autopilot.address`",
            "listens on every interface",
            "signing = \"require\"",
        ],
    );
    let dir = tempfile::tempdir().unwrap();
    let one = write(
        dir.path(),
        "px4-cas.toml",
        &shipped().replace("udpin:127.0.0.1:14540", "udpin:10.41.10.1:14540"),
    );
    let o = px4_cas(&["config", "check", one.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        v["warnings"][0]
            .as_str()
            .unwrap()
            .contains("listens beyond this machine"),
        "{v}"
    );
}
