//! What the integration tests share: running the `px4-cas` binary from the repository root,
//! and flying a rig of processes ([`flight`]).

use std::process::{Command, Output};

pub mod flight;

/// Runs `px4-cas` with `args` in the repository root and waits for it.
pub fn px4_cas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_px4-cas"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("px4-cas runs")
}

/// A command line written as one string, split at spaces.
pub fn words(line: &str) -> Vec<&str> {
    line.split_whitespace().collect()
}

/// Runs `px4-cas LINE --json`, requires success and parses its stdout.
pub fn json_of(line: &str) -> serde_json::Value {
    let mut args = words(line);
    args.push("--json");
    let o = px4_cas(&args);
    assert!(
        o.status.success(),
        "{line}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("stdout is one JSON document")
}
