//! `px4-cas policy {check|info|dot|eval}`: what a policy file is and what it is worth.
//!
//! `eval` never reports the solver's own bound: it simulates the policy from fresh draws
//! of b0 on streams the solver never used, next to the paper's rule-based controller and
//! the unequipped aircraft on the very same encounters (paired runs).

use std::path::PathBuf;

use anyhow::{anyhow, Result};
use px4_cas::cas::{RuleBased, Unequipped};
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::pomdp::evaluate::{outcomes, paired_difference, Estimate, Summary};
use px4_cas::pomdp::graph::Start;
use px4_cas::pomdp::Pomdp;
use serde_json::json;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Check a policy: format, every edge valid, every observation covered, and (with
    /// --model) that it was solved for that model.
    Check {
        file: PathBuf,
        /// Model file the policy must match (fingerprint).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Summarise a policy: model, solver settings, bounds, size.
    Info {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Print the policy graph in Graphviz dot.
    Dot {
        file: PathBuf,
        /// Print {"nodes", "edges", "dot"} as JSON instead of plain dot.
        #[arg(long)]
        json: bool,
    },
    /// Value at b0 by independent Monte Carlo simulation, with a 95% confidence interval,
    /// beside the rule-based and unequipped controllers on the same encounters.
    Eval {
        file: PathBuf,
        /// Model file the policy must match (fingerprint).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Simulated encounters.
        #[arg(long, default_value_t = 10_000)]
        runs: usize,
        /// Seed of the evaluation streams (independent of the solver's streams).
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// Worker threads (default: one per core). Does not change the result.
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Check { file, model, json } => check(file, model, json),
        Command::Info { file, json } => info(file, json),
        Command::Dot { file, json } => dot(file, json),
        Command::Eval {
            file,
            model,
            runs,
            seed,
            threads,
            json,
        } => eval(file, model, runs, seed, threads, json),
    }
}

fn load(file: &std::path::Path, model: Option<&std::path::Path>) -> Result<EncounterPolicy> {
    let policy = EncounterPolicy::load(file)?;
    if let Some(path) = model {
        let params = super::model_params(Some(path))?;
        policy
            .check_model(&params, path)
            .map_err(|e| anyhow!("{}: {e}", file.display()))?;
    }
    Ok(policy)
}

fn check(file: PathBuf, model: Option<PathBuf>, json: bool) -> Result<()> {
    let policy = load(&file, model.as_deref())?;
    if json {
        super::print_json(&json!({
            "ok": true,
            "file": file,
            "nodes": policy.graph.len(),
            "fingerprint": policy.file.model.fingerprint,
            "model_checked": model.is_some(),
        }))
    } else {
        let against = model.map_or(
            "not compared with a model file (pass --model)".to_string(),
            |m| format!("matches {}", m.display()),
        );
        eprintln!("{}: ok — {} nodes, every edge valid and every observation covered; model fingerprint {against}", file.display(), policy.graph.len());
        Ok(())
    }
}

fn info(file: PathBuf, json: bool) -> Result<()> {
    let policy = load(&file, None)?;
    let f = &policy.file;
    let mut actions = vec![0usize; f.actions.len()];
    for n in policy.graph.nodes().iter().flatten() {
        actions[n.action] += 1;
    }
    let start = match policy.graph.start() {
        Start::Node(id) => json!({ "node": id }),
        Start::ByObservation(e) => json!(e
            .iter()
            .enumerate()
            .filter_map(|(o, id)| id.map(|id| (f.observations[o].clone(), json!(id))))
            .collect::<serde_json::Map<_, _>>()),
    };
    let summary = json!({
        "file": file,
        "format": f.format,
        "version": f.version,
        "model": { "name": f.model.name, "fingerprint": f.model.fingerprint },
        "solver": f.solver,
        "bounds": f.bounds,
        "nodes": policy.graph.len(),
        "nodes_by_action": f.actions.iter().cloned().zip(actions.iter().map(|&c| json!(c))).collect::<serde_json::Map<_, _>>(),
        "start": start,
        "max_unseen_steps": policy.model.params().protocol.max_unseen_steps,
    });
    if json {
        return super::print_json(&summary);
    }
    eprintln!(
        "{}: {} v{}, model {:?} {}",
        file.display(),
        f.format,
        f.version,
        f.model.name,
        f.model.fingerprint
    );
    eprintln!(
        "  solver: seed {}, {} particles, {} trials ({:?})",
        f.solver.seed, f.solver.particles, f.bounds.iterations, f.bounds.stop
    );
    eprintln!(
        "  bounds at b0 (solver's estimate): lower {:.3}, upper {:.3}",
        f.bounds.lower_bound, f.bounds.upper_bound
    );
    eprintln!(
        "  {} nodes (node 0 = release to the default policy); start {start}",
        policy.graph.len()
    );
    for (name, count) in f.actions.iter().zip(&actions) {
        eprintln!("    {name:>9}: {count} nodes");
    }
    eprintln!(
        "  walk: N edges followed for at most {} steps in a row (protocol.max_unseen_steps)",
        policy.model.params().protocol.max_unseen_steps
    );
    Ok(())
}

fn dot(file: PathBuf, json: bool) -> Result<()> {
    let policy = load(&file, None)?;
    let m = &policy.model;
    let text = policy
        .graph
        .to_dot(|a| m.action_name(a), |o| m.observation_name(o));
    if json {
        let edges: usize = policy
            .graph
            .nodes()
            .iter()
            .flatten()
            .map(|n| n.next.len())
            .sum();
        super::print_json(&json!({ "nodes": policy.graph.len(), "edges": edges, "dot": text }))
    } else {
        print!("{text}");
        Ok(())
    }
}

fn eval(
    file: PathBuf,
    model: Option<PathBuf>,
    runs: usize,
    seed: u64,
    threads: Option<usize>,
    json: bool,
) -> Result<()> {
    anyhow::ensure!(
        runs >= 2,
        "--runs must be at least 2 to give a confidence interval (got {runs})"
    );
    super::set_threads(threads)?;
    let policy = load(&file, model.as_deref())?;
    let m = &policy.model;
    let max_steps = m.params().mission.max_steps as usize + 1;
    let mcvi = outcomes(m, &policy.graph, runs, seed, max_steps);
    let s = Summary::of(&mcvi);
    let baselines: Vec<(&str, Summary, Estimate)> = [
        ("rule_based", outcomes(m, &RuleBased, runs, seed, max_steps)),
        (
            "unequipped",
            outcomes(m, &Unequipped, runs, seed, max_steps),
        ),
    ]
    .into_iter()
    .map(|(name, o)| (name, Summary::of(&o), paired_difference(&mcvi, &o)))
    .collect();
    if json {
        let row = |b: &Summary| json!({ "value": b.value.mean, "ci95": b.value.ci95, "nmac_rate": b.failure_rate, "nmacs": b.failures, "nmac_steps_per_run": b.failure_steps });
        let mut out = row(&s);
        out["runs"] = json!(s.runs);
        out["seed"] = json!(seed);
        out["baselines"] = baselines
            .iter()
            .map(|(name, b, d)| {
                let mut r = row(b);
                r["policy_minus_this"] = json!({ "mean": d.mean, "ci95": d.ci95 });
                (name.to_string(), r)
            })
            .collect::<serde_json::Map<_, _>>()
            .into();
        return super::print_json(&out);
    }
    eprintln!(
        "{} over {runs} encounters from b0 (seed {seed}):",
        file.display()
    );
    let line = |name: &str, b: &Summary| {
        format!(
            "  {name:<12} value {:>8.3} ± {:.3}   NMAC rate {:.4}   NMAC steps/run {:.3}",
            b.value.mean, b.value.ci95, b.failure_rate, b.failure_steps
        )
    };
    eprintln!("{}", line("policy", &s));
    for (name, b, d) in &baselines {
        eprintln!(
            "{}   policy − {name}: {:+.3} ± {:.3}",
            line(name, b),
            d.mean,
            d.ci95
        );
    }
    Ok(())
}
