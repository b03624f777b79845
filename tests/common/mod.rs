//! What the integration tests share: running the `px4-cas` binary from the repository root.

use std::process::{Command, Output};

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
