//! Solving a Tiger variant with MCVI and measuring the result against the exact optimum:
//! one function shared by the example (`main.rs`, which stops solves on a clock) and the
//! family test (`tests/suite/tiger_family.rs`, which stops them on the trial count only, so that
//! it is deterministic). The caller chooses the parameters and the observer; the
//! evaluation protocol is fixed here so that both report the same numbers.

use std::time::Instant;

use px4_cas::pomdp::evaluate::evaluate;
use px4_cas::pomdp::mcvi::{solve, Observer, SolverParams};
use serde::Serialize;

use super::exact::TOLERANCE;
use super::model::Tiger;

/// Episodes of the independent evaluation of a solved graph.
pub const EVAL_RUNS: usize = 100_000;
/// Seed of the evaluation's streams (the solver never uses it).
pub const EVAL_SEED: u64 = 2026;
/// Steps per evaluated episode; γ^400 makes the truncated tail negligible for γ ≤ 0.98.
pub const EVAL_STEPS: usize = 400;

/// What one solve gave; serialised as the example's `--json` output.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The variant's name in `model::family()` (absent for a single solve).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// MCVI's bounds at b0 when it stopped: the returned graph's value by the solver's
    /// own independent simulation (with its 95% half-width), and the upper bound.
    pub lower_bound: f64,
    pub lower_ci95: f64,
    pub upper_bound: f64,
    /// The solved graph's value by independent simulation, with its 95% half-width.
    pub value: f64,
    pub ci95: f64,
    pub runs: usize,
    /// Reachable nodes of the solved graph.
    pub nodes: usize,
    pub iterations: usize,
    /// Wall-clock seconds of the solve (not of the evaluation).
    pub seconds: f64,
    /// The optimum at b0, from the exact solver.
    pub exact: f64,
    /// value / exact.
    pub ratio: f64,
}

/// Solves `tiger` with MCVI under `params` and `observer`, evaluates the graph from b0
/// and compares it with the exact optimum there.
pub fn solve_and_compare(
    tiger: &Tiger,
    params: &SolverParams,
    observer: &mut dyn Observer,
) -> Report {
    let started = Instant::now();
    let solution = solve(tiger, params, observer);
    let seconds = started.elapsed().as_secs_f64();
    let exact = tiger
        .as_finite()
        .solve(TOLERANCE)
        .expect("Tiger is a valid two-state POMDP")
        .value(0.5);
    let eval = evaluate(tiger, &solution.graph, EVAL_RUNS, EVAL_SEED, EVAL_STEPS);
    Report {
        name: None,
        lower_bound: solution.progress.lower_bound,
        lower_ci95: solution.progress.lower_ci95,
        upper_bound: solution.progress.upper_bound,
        value: eval.value.mean,
        ci95: eval.value.ci95,
        runs: eval.runs,
        nodes: solution.graph.len(),
        iterations: solution.progress.iteration,
        seconds,
        exact,
        ratio: eval.value.mean / exact,
    }
}

impl Report {
    /// The header of [`Report::row`]'s table.
    pub fn header() -> String {
        format!(
            "{:<18} {:>9} {:>8} {:>9} {:>9} {:>7} {:>7} {:>6} {:>6} {:>8}",
            "variant",
            "value",
            "±ci95",
            "exact",
            "ratio",
            "lower",
            "upper",
            "nodes",
            "iters",
            "seconds"
        )
    }
    /// One line of a human-readable table.
    pub fn row(&self) -> String {
        format!(
            "{:<18} {:>9.3} {:>8.3} {:>9.3} {:>9.4} {:>7.2} {:>7.2} {:>6} {:>6} {:>8.1}",
            self.name.as_deref().unwrap_or("-"),
            self.value,
            self.ci95,
            self.exact,
            self.ratio,
            self.lower_bound,
            self.upper_bound,
            self.nodes,
            self.iterations,
            self.seconds
        )
    }
}
