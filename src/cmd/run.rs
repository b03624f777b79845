//! `px4-cas run --config F`: the flight daemon, until SIGTERM/SIGINT.
//!
//! Start-up refuses a bad configuration or a policy that fails its checks (or was solved
//! for another model than `[policy] model`, unless `allow_model_mismatch`), each with the
//! file, the place and what was expected. Then the tokio shell (`daemon::shell`) runs on
//! one thread: the work is a few messages per millisecond, and one thread keeps the
//! companion computer's other core free.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use px4_cas::daemon::config::LogFormat;
use px4_cas::daemon::{shell, DaemonConfig};
use tracing_subscriber::EnvFilter;

#[derive(clap::Args)]
pub struct Args {
    /// The daemon's configuration (docs/daemon.md); the installed service uses
    /// /etc/px4-cas/px4-cas.toml.
    #[arg(long)]
    config: PathBuf,
    /// Print a JSON summary (messages, ticks, whether control was handed back) at exit.
    #[arg(long)]
    json: bool,
}

fn init_logs(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    match format {
        LogFormat::Text => logs.init(),
        LogFormat::Json => logs.json().init(),
    }
}

pub fn run(args: Args) -> Result<()> {
    let config = DaemonConfig::load(&args.config)?;
    let (policy, mismatch) = config.load_policy()?;
    init_logs(config.log.format);
    for warning in config.warnings() {
        tracing::warn!("{}: {warning}", args.config.display());
    }
    if let Some(warning) = mismatch {
        tracing::warn!("{warning}; flying it anyway because allow_model_mismatch = true");
    }
    tracing::info!(
        policy = %config.policy.file.display(),
        nodes = policy.graph.len(),
        fingerprint = %policy.file.model.fingerprint,
        "policy loaded"
    );
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = runtime.block_on(shell::run(config, Arc::new(policy)))?;
    if args.json {
        super::print_json(&serde_json::to_value(summary)?)?;
    }
    Ok(())
}
