//! `px4-cas config check F`: everything `run` checks at start-up, without flying.
//!
//! Parses the daemon configuration (unknown keys and bad values rejected with file:line),
//! reads the links' key files, loads the policy it names and compares it with its model, so
//! a configuration can be validated on the ground (or in CI) before it is installed. What is
//! allowed but probably not meant (e.g. listening beyond this machine without requiring
//! signatures) is printed as a warning.

use std::path::PathBuf;

use anyhow::Result;
use px4_cas::daemon::DaemonConfig;
use serde_json::json;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Check a daemon configuration and the policy it names.
    Check {
        /// The configuration file, e.g. config/px4-cas.toml.
        file: PathBuf,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> Result<()> {
    let Command::Check { file, json } = command;
    let config = DaemonConfig::load(&file)?;
    let (policy, mismatch) = config.load_policy()?;
    let warnings = config.warnings();
    if json {
        return super::print_json(&json!({
            "ok": true,
            "file": file,
            "mode": config.mode,
            "links": config.links.all().collect::<Vec<_>>(),
            "warnings": warnings,
            "policy": config.policy.file,
            "nodes": policy.graph.len(),
            "fingerprint": policy.file.model.fingerprint,
            "model_checked": !config.policy.model.as_os_str().is_empty(),
            "model_mismatch": mismatch,
        }));
    }
    for w in &warnings {
        eprintln!("{}: warning: {w}", file.display());
    }
    eprintln!(
        "{}: ok — {:?} mode, autopilot {} (signing {:?}), {} extra link(s); policy {} ({} nodes) {}",
        file.display(),
        config.mode,
        config.links.autopilot.address,
        config.links.autopilot.signing,
        config.links.extra.len(),
        config.policy.file.display(),
        policy.graph.len(),
        match (&mismatch, config.policy.model.as_os_str().is_empty()) {
            (Some(m), _) => format!("MISMATCH allowed by allow_model_mismatch: {m}"),
            (None, true) => "not compared with a model".to_string(),
            (None, false) => format!("matches {}", config.policy.model.display()),
        }
    );
    Ok(())
}
