//! `px4-cas solve`: MCVI on the encounter model, written as a policy file.
//!
//! The solve is deterministic for a seed and any thread count; the time limit and Ctrl-C
//! are the only non-deterministic stops, and both still write the policy found so far.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use px4_cas::encounter::policy::model_record;
use px4_cas::encounter::EncounterModel;
use px4_cas::pomdp::graph::PolicyGraph;
use px4_cas::pomdp::mcvi::{solve, solve_from, Control, Progress};
use px4_cas::pomdp::policy_file::PolicyFile;
use serde_json::json;

#[derive(clap::Args)]
pub struct Args {
    /// Model parameters (default: the shipped config/model.toml, embedded).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Solver parameters (default: the shipped config/solver.toml, embedded).
    #[arg(long)]
    solver: Option<PathBuf>,
    /// Overrides the solver's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: one per core). Does not change the result.
    #[arg(long)]
    threads: Option<usize>,
    /// Overrides the solver's time limit, in seconds.
    #[arg(long = "time-limit")]
    time_limit_s: Option<f64>,
    /// Start from this policy file's graph (solved before, for this model or one with the
    /// same actions and observations): the solve returns it or a graph better on this model.
    #[arg(long = "warm-start")]
    warm_start: Option<PathBuf>,
    /// Where to write the policy.
    #[arg(long)]
    out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// One sample of the bounds over time.
#[derive(serde::Serialize)]
struct Sample {
    seconds: f64,
    iteration: usize,
    lower_bound: f64,
    lower_ci95: f64,
    upper_bound: f64,
    tree_lower_bound: f64,
    nodes: usize,
}

impl Sample {
    fn of(seconds: f64, p: &Progress) -> Sample {
        Sample {
            seconds,
            iteration: p.iteration,
            lower_bound: p.lower_bound,
            lower_ci95: p.lower_ci95,
            upper_bound: p.upper_bound,
            tree_lower_bound: p.tree_lower_bound,
            nodes: p.nodes,
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let params = super::model_params(args.model.as_deref())?;
    let mut solver = super::solver_params(args.solver.as_deref())?;
    if let Some(seed) = args.seed {
        solver.seed = seed;
    }
    if let Some(t) = args.time_limit_s {
        anyhow::ensure!(
            t.is_finite() && t > 0.0,
            "--time-limit must be a positive number of seconds (got {t})"
        );
        solver.time_limit_s = t;
    }
    super::set_threads(args.threads)?;
    let model = EncounterModel::new(params.clone()).map_err(|e| anyhow::anyhow!("model: {e}"))?;
    let warm = args
        .warm_start
        .as_deref()
        .map(|path| warm_start(path, &model))
        .transpose()?;

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        // A second handler cannot be installed in the same process; ignoring that is fine.
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let bar = if std::io::stderr().is_terminal() && !args.json {
        let bar = ProgressBar::new(solver.max_iterations as u64);
        bar.set_style(
            ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} trials  {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Some(bar)
    } else {
        None
    };
    let started = Instant::now();
    let mut history: Vec<Sample> = Vec::new();
    let mut next_report_s = 0.0;
    let time_limit_s = solver.time_limit_s;
    let quiet = args.json;
    let mut observer = |p: &Progress| {
        let seconds = started.elapsed().as_secs_f64();
        if seconds >= next_report_s {
            history.push(Sample::of(seconds, p));
            next_report_s = seconds + 1.0;
            if bar.is_none() && !quiet {
                eprintln!(
                    "{seconds:>6.1} s  trial {:>5}  lower {:>9.3} ± {:.3}  upper {:>9.3}  nodes {}",
                    p.iteration, p.lower_bound, p.lower_ci95, p.upper_bound, p.nodes
                );
            }
        }
        if let Some(bar) = &bar {
            bar.set_position(p.iteration as u64);
            bar.set_message(format!(
                "lower {:.2} ± {:.2}  upper {:.2}  nodes {}",
                p.lower_bound, p.lower_ci95, p.upper_bound, p.nodes
            ));
        }
        if interrupted.load(Ordering::SeqCst) || seconds >= time_limit_s {
            Control::Stop
        } else {
            Control::Continue
        }
    };
    let solution = match &warm {
        Some((graph, _)) => solve_from(&model, &solver, graph, &mut observer)
            .map_err(|e| anyhow::anyhow!("--warm-start: {e}"))?,
        None => solve(&model, &solver, &mut observer),
    };
    let seconds = started.elapsed().as_secs_f64();
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let p = &solution.progress;
    history.push(Sample {
        nodes: solution.graph.len(),
        ..Sample::of(seconds, p)
    });

    let file = PolicyFile {
        warm_start: warm.map(|(_, digest)| digest),
        ..PolicyFile::new(&model, model_record(&params), solver.clone(), &solution)
    };
    file.write(&args.out)
        .with_context(|| format!("writing the policy to {}", args.out.display()))?;
    if args.json {
        super::print_json(&json!({
            "lower_bound": p.lower_bound,
            "lower_ci95": p.lower_ci95,
            "lower_runs": p.lower_runs,
            "upper_bound": p.upper_bound,
            "gap": p.upper_bound - p.lower_bound,
            "tree_lower_bound": p.tree_lower_bound,
            "nodes": solution.graph.len(),
            "iterations": p.iteration,
            "backups": p.backups,
            "seconds": seconds,
            "seed": solver.seed,
            "warm_start": file.warm_start,
            "stop": solution.stop,
            "out": args.out,
            "history": history,
        }))?;
    } else {
        eprintln!(
            "wrote {}: {} nodes, value at b0 {:.3} ± {:.3} ({} independent episodes), upper bound {:.3}, after {} trials in {:.1} s (stopped: {:?}); `px4-cas policy eval {}` simulates it again",
            args.out.display(),
            solution.graph.len(),
            p.lower_bound,
            p.lower_ci95,
            p.lower_runs,
            p.upper_bound,
            p.iteration,
            seconds,
            solution.stop,
            args.out.display()
        );
    }
    Ok(())
}

/// The graph of the policy file at `path` and its digest, if it has `model`'s actions and
/// observations (it may have been solved for another model).
fn warm_start(path: &std::path::Path, model: &EncounterModel) -> Result<(PolicyGraph, String)> {
    let file = PolicyFile::read(path)?;
    let fail = |what: String| anyhow::anyhow!("{}: cannot start from it: {what}", path.display());
    file.check_names(model).map_err(fail)?;
    let graph = file.graph().map_err(fail)?;
    Ok((graph, file.canonical_digest()))
}
