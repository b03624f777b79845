//! One module per subcommand, plus what they share: loading the model and solver
//! configuration (embedded defaults when no file is given) and printing results.

pub mod config;
pub mod policy;
pub mod run;
pub mod solve;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use px4_cas::config::{ConfigError, Source};
use px4_cas::encounter::params::ModelParams;
use px4_cas::pomdp::mcvi::SolverParams;

/// The shipped `config/model.toml`, used when no `--model` is given.
const DEFAULT_MODEL: &str = include_str!("../../config/model.toml");
/// The shipped `config/solver.toml`, used when no `--solver` is given.
const DEFAULT_SOLVER: &str = include_str!("../../config/solver.toml");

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

/// Prints a JSON value on stdout.
pub fn print_json(value: &serde_json::Value) -> Result<()> {
    println!(
        "{}",
        serde_json::to_string_pretty(value).context("serialising the summary")?
    );
    Ok(())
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
