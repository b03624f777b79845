//! `px4-cas policy {check|info|dot|eval|compare}`: what a policy file is and what it is worth.
//!
//! `eval` never reports the solver's own bound: it simulates the policy from fresh draws
//! of b0 on streams the solver never used, next to the paper's rule-based controller and
//! the unequipped aircraft on the very same encounters (paired runs). `compare` does the
//! same for several policies at once and tests every pair of rows for a difference.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Result};
use px4_cas::cas::{RuleBased, Unequipped};
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::encounter::EncounterModel;
use px4_cas::pomdp::evaluate::{
    outcomes, paired_difference, Controller, Estimate, Outcome, Summary,
};
use px4_cas::pomdp::graph::Start;
use px4_cas::pomdp::hindsight;
use px4_cas::pomdp::Pomdp;
use px4_cas::rng::Purpose;
use px4_cas::sim::stats::Proportion;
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
        #[command(flatten)]
        sampling: Sampling,
        #[arg(long)]
        json: bool,
    },
    /// Fly several policies, the rule-based and the unequipped controller on the same
    /// encounters from b0 and test every pair of them for a difference in value and NMAC rate.
    Compare {
        /// Policy files, each solved for the model.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Model file the encounters are drawn from; every policy must match it
        /// (default: the shipped config/model.toml, embedded).
        #[arg(long)]
        model: Option<PathBuf>,
        #[command(flatten)]
        sampling: Sampling,
        /// Also judge policies solved for another model on this one (their walk then
        /// follows this model's protocol): how a policy does on an objective it was not
        /// solved for. Without it such a policy is refused.
        #[arg(long = "across-models")]
        across_models: bool,
        /// Also bound the optimal value from above on the same encounters: on each, the best
        /// return of any action sequence, knowing every random draw in advance (the hindsight
        /// bound, docs/solver.md), and every row's paired distance below it.
        #[arg(long)]
        hindsight: bool,
        /// Print rows, pairs and the best row as JSON on stdout (the table goes to stderr).
        #[arg(long)]
        json: bool,
    },
}

/// Which encounters `eval` and `compare` fly, and on how many threads.
#[derive(clap::Args)]
pub struct Sampling {
    /// Simulated encounters per controller (the same ones for every controller).
    #[arg(long, default_value_t = 10_000)]
    runs: usize,
    /// Seed of the evaluation streams (independent of the solver's streams).
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Worker threads (default: one per core). Does not change the result.
    #[arg(long)]
    threads: Option<usize>,
}

impl Sampling {
    /// Checks the run count and sizes the thread pool; gives (runs, seed).
    fn start(self) -> Result<(usize, u64)> {
        check_runs(self.runs)?;
        super::set_threads(self.threads)?;
        Ok((self.runs, self.seed))
    }
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Check { file, model, json } => check(file, model, json),
        Command::Info { file, json } => info(file, json),
        Command::Dot { file, json } => dot(file, json),
        Command::Eval {
            file,
            model,
            sampling,
            json,
        } => eval(file, model, sampling, json),
        Command::Compare {
            files,
            model,
            sampling,
            across_models,
            hindsight,
            json,
        } => compare(&files, model, sampling, (across_models, hindsight), json),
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
        "warm_start": f.warm_start,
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
        "  solver: seed {}, {} particles, {} trials ({:?}), {}",
        f.solver.seed,
        f.solver.particles,
        f.bounds.iterations,
        f.bounds.stop,
        f.warm_start
            .as_ref()
            .map_or("from scratch".to_string(), |d| format!(
                "warm-started from the policy {d}"
            ))
    );
    match f.bounds.lower_ci95 {
        Some(ci) => eprintln!(
            "  bounds at b0: value {:.3} ± {ci:.3} (the solver's independent simulation), upper bound {:.3}",
            f.bounds.lower_bound, f.bounds.upper_bound
        ),
        None => eprintln!(
            "  bounds at b0 (the solver's own, selection-biased estimate): lower {:.3}, upper {:.3}",
            f.bounds.lower_bound, f.bounds.upper_bound
        ),
    }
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

fn eval(file: PathBuf, model: Option<PathBuf>, sampling: Sampling, json: bool) -> Result<()> {
    let (runs, seed) = sampling.start()?;
    let policy = load(&file, model.as_deref())?;
    let m = &policy.model;
    let mcvi = fly(m, &policy.graph, runs, seed);
    let s = Summary::of(&mcvi);
    let baselines: Vec<(&str, Summary, Estimate)> = baselines(m, runs, seed)
        .into_iter()
        .map(|(name, o)| (name, Summary::of(&o), paired_difference(&mcvi, &o)))
        .collect();
    if json {
        let mut out = summary_json(&s);
        out["runs"] = json!(s.runs);
        out["seed"] = json!(seed);
        out["baselines"] = baselines
            .iter()
            .map(|(name, b, d)| {
                let mut r = summary_json(b);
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
    const WIDTH: usize = 10;
    eprintln!("{}", table_header(WIDTH));
    eprintln!("{}", table_row("policy", WIDTH, &s));
    for (name, b, d) in &baselines {
        eprintln!(
            "{}   policy − {name}: {:+.3} ± {:.3}",
            table_row(name, WIDTH, b),
            d.mean,
            d.ci95
        );
    }
    Ok(())
}

/// Refuses fewer than 2 runs, which give no confidence interval.
fn check_runs(runs: usize) -> Result<()> {
    anyhow::ensure!(
        runs >= 2,
        "--runs must be at least 2 to give a confidence interval (got {runs})"
    );
    Ok(())
}

/// `controller`'s outcomes on encounters `0..runs` of `seed` drawn from the model's b0, each
/// cut after the mission's `max_steps` (+1 so that the last step's failure counts).
fn fly<C: Controller<EncounterModel>>(
    model: &EncounterModel,
    controller: &C,
    runs: usize,
    seed: u64,
) -> Vec<Outcome> {
    outcomes(model, controller, runs, seed, episode_steps(model))
}

/// The most steps an encounter of `eval` and `compare` is flown.
fn episode_steps(model: &EncounterModel) -> usize {
    model.params().mission.max_steps as usize + 1
}

/// States one encounter's hindsight search may expand before it bounds what it has not
/// finished (`--hindsight`).
const HINDSIGHT_BUDGET: u64 = 200_000;

/// The hindsight bound on `compare`'s encounters, and how far below it each row is.
struct Bound {
    value: Estimate,
    /// Encounters whose search finished within the budget.
    exact: usize,
    expansions_per_run: f64,
    /// Per row, the paired difference bound − row on the same encounters.
    below: Vec<Estimate>,
    /// The smallest per-encounter bound − row over every row and encounter: never negative,
    /// since no controller's return beats the best action sequence on its encounter.
    min_margin: f64,
}

impl Bound {
    fn of(
        model: &EncounterModel,
        rows: &[(String, Vec<Outcome>)],
        runs: usize,
        seed: u64,
    ) -> Bound {
        let h = hindsight::on_episodes(
            model,
            0..runs,
            (seed, Purpose::Evaluation),
            episode_steps(model),
            HINDSIGHT_BUDGET,
        );
        // Per row, bound − row on every encounter.
        let margins: Vec<Vec<f64>> = rows
            .iter()
            .map(|(_, o)| h.iter().zip(o).map(|(h, o)| h.value - o.value).collect())
            .collect();
        Bound {
            value: hindsight::estimate(&h),
            exact: h.iter().filter(|h| h.exact).count(),
            expansions_per_run: h.iter().map(|h| h.expansions as f64).sum::<f64>() / runs as f64,
            below: margins.iter().map(|m| Estimate::of(m)).collect(),
            min_margin: margins
                .iter()
                .flatten()
                .copied()
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// `"hindsight"` of `compare --json`.
    fn json(&self, names: &[String], runs: usize) -> serde_json::Value {
        json!({
            "value": self.value.mean,
            "ci95": self.value.ci95,
            "exact_fraction": self.exact as f64 / runs as f64,
            "expansions_per_run": self.expansions_per_run,
            "min_margin": self.min_margin,
            "below": names.iter().zip(&self.below).map(|(name, e)| json!({
                "name": name, "mean": e.mean, "ci95": e.ci95,
            })).collect::<Vec<_>>(),
        })
    }

    /// The bound's lines of `compare`'s table.
    fn print(&self, names: &[String], runs: usize) {
        eprintln!(
            "hindsight upper bound on the optimal value: {:.3} ± {:.3} (exact on {} of {runs} encounters)",
            self.value.mean, self.value.ci95, self.exact
        );
        for (name, e) in names.iter().zip(&self.below) {
            eprintln!("  {name}: {:.3} ± {:.3} below it", e.mean, e.ci95);
        }
    }
}

/// The reference controllers flown on the same encounters: the paper's rule-based
/// controller and the unequipped aircraft, with the names `--json` gives them.
fn baselines(model: &EncounterModel, runs: usize, seed: u64) -> [(&'static str, Vec<Outcome>); 2] {
    [
        ("rule_based", fly(model, &RuleBased, runs, seed)),
        ("unequipped", fly(model, &Unequipped, runs, seed)),
    ]
}

/// The exact (Clopper–Pearson) 95% interval of the NMAC rate in `s`.
fn nmac_interval(s: &Summary) -> Proportion {
    Proportion::clopper_pearson(s.failures as u64, s.runs as u64)
}

/// One controller's figures as `eval --json` and `compare --json` print them.
fn summary_json(s: &Summary) -> serde_json::Value {
    json!({
        "value": s.value.mean,
        "ci95": s.value.ci95,
        "nmac_rate": s.failure_rate,
        "nmac_ci95": nmac_interval(s).ci95,
        "nmacs": s.failures,
        "nmac_steps_per_run": s.failure_steps,
    })
}

/// The header of the table whose rows [`table_row`] formats, names `width` wide.
fn table_header(width: usize) -> String {
    format!(
        "  {:<width$}  {:>18}  {:>7}  {:<24}  NMAC steps/run",
        "controller", "value ± 95% CI", "NMACs", "NMAC rate [95% CI]"
    )
}

/// One controller's row of `eval`'s and `compare`'s tables: value with its 95% interval,
/// NMAC count, NMAC rate with its exact 95% interval, NMAC steps per run.
fn table_row(name: &str, width: usize, s: &Summary) -> String {
    let [lo, hi] = nmac_interval(s).ci95;
    let value = format!("{:.3} ± {:.3}", s.value.mean, s.value.ci95);
    let rate = format!("{:.4} [{lo:.4}, {hi:.4}]", s.failure_rate);
    format!(
        "  {name:<width$}  {value:>18}  {:>7}  {rate:<24}  {:>14.3}",
        s.failures, s.failure_steps
    )
}

/// The paired comparison of rows `i` < `j` of `policy compare`: row i − row j.
struct Pair {
    i: usize,
    j: usize,
    value: Estimate,
    nmac_rate: Estimate,
}

/// The paired difference `a − b` of two controllers' NMAC rates on the same encounters: the
/// mean of the per-encounter differences of the NMAC indicators (each +1, 0 or −1), with its
/// normal-approximation 95% half-width.
fn paired_nmac_difference(a: &[Outcome], b: &[Outcome]) -> Estimate {
    let nmac = |o: &Outcome| f64::from(u8::from(o.failure));
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| nmac(x) - nmac(y)).collect();
    Estimate::of(&d)
}

/// Whether the 95% interval `mean ± ci95` excludes 0.
fn significant(e: &Estimate) -> bool {
    e.mean.abs() > e.ci95
}

impl Pair {
    /// `(better, worse)` when one row's value is significantly higher than the other's.
    fn value_order(&self) -> Option<(usize, usize)> {
        match (significant(&self.value), self.value.mean > 0.0) {
            (false, _) => None,
            (true, true) => Some((self.i, self.j)),
            (true, false) => Some((self.j, self.i)),
        }
    }

    /// The pair as `compare --json` prints it, rows named by `names`.
    fn json(&self, names: &[String]) -> serde_json::Value {
        let difference =
            |e: &Estimate| json!({ "mean": e.mean, "ci95": e.ci95, "significant": significant(e) });
        json!({
            "i": self.i,
            "j": self.j,
            "a": names[self.i],
            "b": names[self.j],
            "value_difference": difference(&self.value),
            "nmac_rate_difference": difference(&self.nmac_rate),
        })
    }
}

/// What `policy compare` found: per row its summary and the rows significantly better on
/// value, every pair's differences, and the row with the highest mean value.
struct Comparison {
    names: Vec<String>,
    summaries: Vec<Summary>,
    beaten_by: Vec<Vec<usize>>,
    pairs: Vec<Pair>,
    best: usize,
}

impl Comparison {
    /// Compares `rows` (name, outcomes on the same encounters) pairwise.
    fn of(rows: &[(String, Vec<Outcome>)]) -> Comparison {
        let summaries: Vec<Summary> = rows.iter().map(|(_, o)| Summary::of(o)).collect();
        let n = rows.len();
        let pairs: Vec<Pair> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| Pair {
                i,
                j,
                value: paired_difference(&rows[i].1, &rows[j].1),
                nmac_rate: paired_nmac_difference(&rows[i].1, &rows[j].1),
            })
            .collect();
        let mut beaten_by = vec![Vec::new(); n];
        for (better, worse) in pairs.iter().filter_map(Pair::value_order) {
            beaten_by[worse].push(better);
        }
        let best = (1..n).fold(0, |best, k| {
            if summaries[k].value.mean > summaries[best].value.mean {
                k
            } else {
                best
            }
        });
        Comparison {
            names: rows.iter().map(|(name, _)| name.clone()).collect(),
            summaries,
            beaten_by,
            pairs,
            best,
        }
    }

    /// The names of the rows significantly better on value than row `k`.
    fn beaten_by_names(&self, k: usize) -> Vec<&str> {
        self.beaten_by[k]
            .iter()
            .map(|&b| self.names[b].as_str())
            .collect()
    }

    /// `{"rows", "pairs", "best"}` of `compare --json`.
    fn json(&self) -> serde_json::Value {
        let rows: Vec<serde_json::Value> = (0..self.names.len())
            .map(|k| {
                let mut r = summary_json(&self.summaries[k]);
                r["name"] = json!(self.names[k]);
                r["beaten_by"] = json!(self.beaten_by_names(k));
                r
            })
            .collect();
        json!({
            "rows": rows,
            "pairs": self.pairs.iter().map(|p| p.json(&self.names)).collect::<Vec<_>>(),
            "best": {
                "index": self.best,
                "name": self.names[self.best],
                "value": self.summaries[self.best].value.mean,
            },
        })
    }

    /// The human tables on stderr: the rows, the pairs, the best row and, for each of the
    /// first `policies` rows, whether another row beats it.
    fn print(&self, policies: usize) {
        let width = self
            .names
            .iter()
            .map(|n| n.chars().count())
            .max()
            .unwrap_or(0);
        eprintln!("{}", table_header(width));
        for (name, s) in self.names.iter().zip(&self.summaries) {
            eprintln!("{}", table_row(name, width, s));
        }
        eprintln!("paired differences on the same encounters, first − second (* = the 95% interval excludes 0):");
        let label = |p: &Pair| format!("{} − {}", self.names[p.i], self.names[p.j]);
        let width = self
            .pairs
            .iter()
            .map(|p| label(p).chars().count())
            .max()
            .unwrap_or(0);
        let star = |e: &Estimate| if significant(e) { " *" } else { "  " };
        for p in &self.pairs {
            let line = format!(
                "  {:<width$}  value {:>16}{}  NMAC rate {:>17}{}",
                label(p),
                format!("{:+.3} ± {:.3}", p.value.mean, p.value.ci95),
                star(&p.value),
                format!("{:+.4} ± {:.4}", p.nmac_rate.mean, p.nmac_rate.ci95),
                star(&p.nmac_rate),
            );
            eprintln!("{}", line.trim_end());
        }
        eprintln!(
            "best by value: {} ({:.3})",
            self.names[self.best], self.summaries[self.best].value.mean
        );
        for k in 0..policies {
            let by = self.beaten_by_names(k);
            if by.is_empty() {
                eprintln!(
                    "  {}: no other row is significantly better on value",
                    self.names[k]
                );
            } else {
                eprintln!(
                    "  {}: significantly worse on value than {}",
                    self.names[k],
                    by.join(", ")
                );
            }
        }
    }
}

/// `policy compare`: every policy in `files`, then the rule-based and unequipped
/// controllers, flown on the same `runs` encounters from b0 of `model` (common random
/// numbers), and compared pairwise. All policies are checked against the model before
/// anything is flown.
fn compare(
    files: &[PathBuf],
    model: Option<PathBuf>,
    sampling: Sampling,
    (across_models, hindsight): (bool, bool),
    json: bool,
) -> Result<()> {
    let (runs, seed) = sampling.start()?;
    let params = super::model_params(model.as_deref())?;
    let policies = files
        .iter()
        .map(|f| match across_models {
            true => Ok(EncounterPolicy::load(f)?),
            false => super::load_policy(Some(f), &params, model.as_deref()),
        })
        .collect::<Result<Vec<_>>>()?;
    let label = super::model_label(model.as_deref());
    let fingerprint = params.fingerprint();
    let m = EncounterModel::new(params).map_err(|e| anyhow!("{}: {e}", label.display()))?;
    if hindsight {
        // The search tries the model's actions and its mission flight: a graph solved for
        // other actions (a 3-D policy on a plane model) flies moves it never tries.
        let actions = m.num_actions();
        if let Some((f, p)) = files.iter().zip(&policies).find(|(_, p)| {
            p.graph
                .nodes()
                .iter()
                .flatten()
                .any(|n| n.action >= actions)
        }) {
            bail!(
                "{}: --hindsight bounds {}'s {actions} actions, and this policy commands others ({}); compare it without --hindsight",
                f.display(),
                label.display(),
                p.file.actions.join(", ")
            );
        }
    }
    let mut rows: Vec<(String, Vec<Outcome>)> = files
        .iter()
        .zip(&policies)
        .map(|(f, p)| (f.display().to_string(), fly(&m, &p.graph, runs, seed)))
        .collect();
    rows.extend(baselines(&m, runs, seed).map(|(name, o)| (name.to_string(), o)));
    let comparison = Comparison::of(&rows);
    let bound = hindsight.then(|| Bound::of(&m, &rows, runs, seed));
    if json {
        let mut out = comparison.json();
        if let Some(b) = &bound {
            out["hindsight"] = b.json(&comparison.names, runs);
        }
        out["model"] = json!(label);
        out["fingerprint"] = json!(fingerprint);
        out["runs"] = json!(runs);
        out["seed"] = json!(seed);
        return super::print_json(&out);
    }
    let count = match files.len() {
        1 => "1 policy".to_string(),
        n => format!("{n} policies"),
    };
    eprintln!(
        "{count}, the rule-based and the unequipped controller on the same {runs} encounters from b0 of {} (seed {seed}):",
        label.display()
    );
    comparison.print(files.len());
    if let Some(b) = &bound {
        b.print(&comparison.names, runs);
    }
    Ok(())
}
