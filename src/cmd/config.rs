//! `px4-cas config check F`: everything `run` checks at start-up, without flying.
//!
//! Parses the daemon configuration (unknown keys and bad values rejected with file:line),
//! loads the policy it names and compares it with its model, so a configuration can be
//! validated on the ground (or in CI) before it is installed.

use std::path::PathBuf;

use anyhow::Result;
use px4_cas::daemon::DaemonConfig;
use serde_json::json;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Check a daemon configuration and the policy it names.
    Check {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> Result<()> {
    let Command::Check { file, json } = command;
    let config = DaemonConfig::load(&file)?;
    let (policy, mismatch) = config.load_policy()?;
    if json {
        return super::print_json(&json!({
            "ok": true,
            "file": file,
            "mode": config.mode,
            "links": std::iter::once(&config.links.autopilot).chain(&config.links.extra).collect::<Vec<_>>(),
            "policy": config.policy.file,
            "nodes": policy.graph.len(),
            "fingerprint": policy.file.model.fingerprint,
            "model_checked": !config.policy.model.as_os_str().is_empty(),
            "model_mismatch": mismatch,
        }));
    }
    eprintln!(
        "{}: ok — {:?} mode, autopilot {}, {} extra link(s); policy {} ({} nodes) {}",
        file.display(),
        config.mode,
        config.links.autopilot,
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
