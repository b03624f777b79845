//! One module per subcommand, plus what they share: loading the model and solver
//! configuration (embedded defaults when no file is given) and printing results.

pub mod analyze;
pub mod config;
pub mod demo;
pub mod inject;
pub mod key;
pub mod policy;
pub mod run;
pub mod sim;
pub mod solve;
pub mod vehicle;

use std::path::{Path, PathBuf};

use std::io::IsTerminal as _;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use px4_cas::config::{ConfigError, Source};
use px4_cas::encounter::params::ModelParams;
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::pomdp::mcvi::SolverParams;
use px4_cas::sim::params::SimParams;

/// The shipped `config/model.toml`, used when no `--model` is given.
const DEFAULT_MODEL: &str = include_str!("../../config/model.toml");
/// The shipped `config/solver.toml`, used when no `--solver` is given.
const DEFAULT_SOLVER: &str = include_str!("../../config/solver.toml");
/// The shipped `config/sim.toml`, used when no `--sim` is given.
const DEFAULT_SIM: &str = include_str!("../../config/sim.toml");
/// The shipped `policies/default.json`, used when no `--policy` is given.
const DEFAULT_POLICY: &[u8] = include_bytes!("../../policies/default.json");

/// How the embedded `config/model.toml` is named in messages.
const EMBEDDED_MODEL_LABEL: &str = "<embedded config/model.toml>";

fn embedded(name: &str, text: &str) -> Source {
    Source {
        path: PathBuf::from(format!("<embedded {name}>")),
        text: text.to_string(),
    }
}

/// The model parameters from `path`, or the embedded `config/model.toml`.
pub fn model_params(path: Option<&Path>) -> Result<ModelParams, ConfigError> {
    let source = match path {
        Some(p) => Source::read(p)?,
        None => embedded("config/model.toml", DEFAULT_MODEL),
    };
    let params: ModelParams = source.parse()?;
    params.validate().map_err(|e| e.locate(&source))?;
    Ok(params)
}

/// The solver parameters from `path`, or the embedded `config/solver.toml`.
pub fn solver_params(path: Option<&Path>) -> Result<SolverParams, ConfigError> {
    let source = match path {
        Some(p) => Source::read(p)?,
        None => embedded("config/solver.toml", DEFAULT_SOLVER),
    };
    let params: SolverParams = source.parse()?;
    params
        .validate()
        .map_err(|(key, message)| source.invalid("", key, message))?;
    Ok(params)
}

/// The simulator parameters from `path`, or the embedded `config/sim.toml`, checked
/// against the model's decision period.
pub fn sim_params(path: Option<&Path>, decision_period_s: f64) -> Result<SimParams, ConfigError> {
    let source = match path {
        Some(p) => Source::read(p)?,
        None => embedded("config/sim.toml", DEFAULT_SIM),
    };
    let params: SimParams = source.parse()?;
    params
        .validate(decision_period_s)
        .map_err(|e| e.locate(&source))?;
    Ok(params)
}

/// The policy at `path`, or the embedded `policies/default.json`, checked against the model
/// `params` (read from `model_path`, or the embedded model when `None`). A mismatch is an
/// error naming the policy file and the model.
pub fn load_policy(
    path: Option<&Path>,
    params: &ModelParams,
    model_path: Option<&Path>,
) -> Result<EncounterPolicy> {
    let embedded = Path::new("<embedded policies/default.json>");
    let policy = match path {
        Some(p) => EncounterPolicy::load(p)?,
        None => EncounterPolicy::parse(embedded, DEFAULT_POLICY)?,
    };
    policy
        .check_model(params, &model_label(model_path))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.unwrap_or(embedded).display()))?;
    Ok(policy)
}

/// How a model is named in messages: its file, or the embedded `config/model.toml`.
pub fn model_label(model_path: Option<&Path>) -> PathBuf {
    model_path.map_or_else(|| PathBuf::from(EMBEDDED_MODEL_LABEL), Path::to_path_buf)
}

/// A progress bar on stderr counting `len` `unit`s; hidden when stderr is not a terminal.
pub fn progress_bar(len: u64, unit: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed:>4}} [{{bar:30}}] {{pos}}/{{len}} {unit} ({{per_sec}}, eta {{eta}})"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// This process's peak resident memory (Linux's VmHWM), MiB; `None` where /proc is not.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Prints a JSON value on stdout.
pub fn print_json(value: &serde_json::Value) -> Result<()> {
    use std::io::Write;
    let text = serde_json::to_string_pretty(value).context("serialising the summary")?;
    match writeln!(std::io::stdout().lock(), "{text}") {
        // The reader went away (`px4-cas … --json | head`): nothing is left to tell it.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.context("writing the summary to stdout"),
    }
}

/// Sizes rayon's global pool; `None` keeps one thread per core.
pub fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        anyhow::ensure!(n >= 1, "--threads must be at least 1 (got {n})");
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("configuring the thread pool")?;
    }
    Ok(())
}
