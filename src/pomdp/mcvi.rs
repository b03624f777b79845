//! Monte Carlo Value Iteration (Bai, Hsu, Lee, Ngo, WAFR 2010) for any [`Pomdp`].
//!
//! The solver grows a policy graph by Monte Carlo backups at beliefs sampled from b0. It
//! keeps a belief tree with an upper bound per belief (the problem's heuristic, tightened by
//! Bellman backups) and a lower bound (the value of the best graph node there), and runs
//! HSVI-style trials that descend where the bound gap is largest and back up on the way
//! out. Compared with the reference C++ implementation (see `docs/solver.md`):
//!
//! * every random number comes from a stream keyed by (seed, purpose, indices), so the
//!   written policy is the same for any thread count;
//! * candidate successor nodes are compared on *common random numbers*, and the chosen node
//!   is scored on an independent stream, so the lower bound is not the maximum of noise;
//! * every node gets a successor for every observation, and only nodes reachable from the
//!   start are returned;
//! * for a finite-state problem, α-values are evaluated exactly on a sampled model, every
//!   node is a candidate, and dominated nodes are merged into the nodes that dominate them,
//!   so its graph may have cycles.
//!
//! Time and stopping are the caller's: [`solve`] reports after every trial to an
//! [`Observer`], which may stop it (time limit, Ctrl-C). Nothing here reads a clock.

use std::collections::HashMap;
use std::sync::{Mutex, RwLock};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::belief::{split, BeliefId, BeliefTree, Branch, Expansion};
use super::evaluate::{outcomes_on, paired_difference, run, Episode, Estimate, Outcome, Summary};
use super::graph::{Cursor, Node, NodeId, PolicyGraph, Start, Streak, RELEASE};
use super::grid_bound::{self, GridBound, Row, Transition};
use super::{effective_horizon, Pomdp, Step};
use crate::rng::{stream, Purpose};

/// The solver's parameters (`config/solver.toml`; each is explained in `docs/solver.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverParams {
    /// Root of every random stream.
    pub seed: u64,
    /// Particles drawn from b0 (split among the entry beliefs). More here buys accuracy
    /// where it matters most: the first decisions after detection.
    pub initial_particles: usize,
    /// Particles per belief below b0 (children are refilled or truncated to this).
    pub particles: usize,
    /// Stop after this many trials.
    pub max_iterations: usize,
    /// Stop after this many seconds (enforced by the caller's clock).
    pub time_limit_s: f64,
    /// Stop when the gap between the bounds at b0 is at most this fraction of the larger
    /// bound's magnitude (0.01: the policy is within 1% of optimal).
    pub target_gap: f64,
    /// Deepest belief a trial descends to.
    pub max_belief_depth: usize,
    /// Rollouts stop once the discounted tail γ^d·max|r|/(1−γ) is below this.
    pub rollout_tolerance: f64,
    /// Hard cap on rollout length, in steps.
    pub max_rollout_steps: usize,
    /// Refill draws per missing particle when building a rare child belief.
    pub refill_factor: usize,
    /// Recently created nodes offered to every backup as successors, besides the
    /// children's and the entries' best nodes (a finite-state problem offers every node).
    pub candidate_pool: usize,
    /// Episodes of the independent simulation that gives the reported lower bound of the
    /// graph returned. While solving, every new graph is simulated on an eighth as many
    /// episodes of other streams (a finite-state problem's is valued exactly instead), and
    /// the best of them is the one returned.
    #[serde(default = "default_check_runs")]
    pub check_runs: usize,
}

fn default_check_runs() -> usize {
    SolverParams::default().check_runs
}

/// The defaults are the shipped `config/solver.toml` (a test holds them equal): one set of
/// parameters for every problem, the encounter models and the Tiger family alike.
impl Default for SolverParams {
    fn default() -> Self {
        SolverParams {
            seed: 1,
            initial_particles: 4096,
            particles: 768,
            max_iterations: 140,
            time_limit_s: 1800.0,
            target_gap: 0.01,
            max_belief_depth: 10,
            rollout_tolerance: 1.0,
            max_rollout_steps: 400,
            refill_factor: 4,
            candidate_pool: 6,
            check_runs: 200_000,
        }
    }
}

impl SolverParams {
    /// Checks ranges; the error names the parameter and what was expected.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let check = |ok: bool, key: &'static str, expected: &str, value: String| {
            if ok {
                Ok(())
            } else {
                Err((
                    key,
                    format!("{key} = {value} is out of range: expected {expected}"),
                ))
            }
        };
        check(
            self.initial_particles >= 1,
            "initial_particles",
            "at least 1 particle",
            self.initial_particles.to_string(),
        )?;
        check(
            self.particles >= 1,
            "particles",
            "at least 1 particle per belief",
            self.particles.to_string(),
        )?;
        check(
            self.max_iterations >= 1,
            "max_iterations",
            "at least 1",
            self.max_iterations.to_string(),
        )?;
        check(
            self.time_limit_s > 0.0 && self.time_limit_s.is_finite(),
            "time_limit_s",
            "a positive number of seconds",
            self.time_limit_s.to_string(),
        )?;
        check(
            self.target_gap >= 0.0 && self.target_gap.is_finite(),
            "target_gap",
            "a finite number ≥ 0",
            self.target_gap.to_string(),
        )?;
        check(
            self.max_belief_depth >= 1,
            "max_belief_depth",
            "at least 1",
            self.max_belief_depth.to_string(),
        )?;
        check(
            self.rollout_tolerance > 0.0 && self.rollout_tolerance.is_finite(),
            "rollout_tolerance",
            "a positive number",
            self.rollout_tolerance.to_string(),
        )?;
        check(
            self.max_rollout_steps >= 1,
            "max_rollout_steps",
            "at least 1",
            self.max_rollout_steps.to_string(),
        )?;
        check(
            self.refill_factor >= 1,
            "refill_factor",
            "at least 1",
            self.refill_factor.to_string(),
        )?;
        check(
            self.check_runs >= 16,
            "check_runs",
            "at least 16 episodes (an eighth of them checks each graph while solving)",
            self.check_runs.to_string(),
        )
    }
}

/// The solver's state after a trial.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Progress {
    pub iteration: usize,
    /// The value at b0 of the best graph so far: while solving, by the check's simulation
    /// (for a finite-state problem, exactly on the sampled model); at the end, by
    /// simulation on streams no choice of the solver used (an unbiased estimate; the
    /// graph's value is a lower bound on the optimum).
    pub lower_bound: f64,
    /// Half-width of its 95% confidence interval (0 for an exact check).
    pub lower_ci95: f64,
    /// Episodes behind it (an eighth to a half of `check_runs` while solving, 0 for an exact
    /// check, all of them at the end).
    pub lower_runs: usize,
    /// Upper bound on the optimal value at b0: the problem's per-state bound tightened by
    /// Bellman updates over the belief tree (and by interpolation for finite-state problems).
    pub upper_bound: f64,
    /// The belief tree's own estimate of the graph's value at b0, measured on the particles
    /// the backups optimised against: biased upwards, shown only to expose that bias.
    pub tree_lower_bound: f64,
    /// Nodes in the graph (before pruning).
    pub nodes: usize,
    pub beliefs: usize,
    pub backups: u64,
}

impl Progress {
    /// Whether the gap between the bounds is at most `target` of the larger one's magnitude.
    pub fn reached(&self, target: f64) -> bool {
        let scale = self.upper_bound.abs().max(self.lower_bound.abs());
        self.upper_bound - self.lower_bound <= target * scale
    }
}

/// What the observer wants after a trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Continue,
    Stop,
}

/// Sees every trial's [`Progress`]; may stop the solve.
pub trait Observer {
    fn trial(&mut self, progress: &Progress) -> Control;
}

impl<F: FnMut(&Progress) -> Control> Observer for F {
    fn trial(&mut self, progress: &Progress) -> Control {
        self(progress)
    }
}

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The gap at b0 reached `target_gap`.
    TargetGap,
    /// `max_iterations` trials ran.
    Iterations,
    /// The caller stopped it (time limit or interrupt).
    Interrupted,
}

/// A solved policy.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The graph, pruned to nodes reachable from the start.
    pub graph: PolicyGraph,
    pub progress: Progress,
    pub stop: StopReason,
}

/// An entry into the belief tree: b0 itself, or b0 given one initial observation.
struct Entry {
    observation: Option<usize>,
    weight: f64,
    belief: BeliefId,
}

/// The solver's state: graph, belief tree and entries. [`solve`] drives it; it is public
/// so benchmarks and tools can run single trials and backups.
pub struct Mcvi<'a, P: Pomdp> {
    pomdp: &'a P,
    params: &'a SolverParams,
    horizon: usize,
    graph: PolicyGraph,
    tree: BeliefTree<P::State>,
    entries: Vec<Entry>,
    backups: u64,
    trials: u64,
    /// The best graph found so far, as its start (nodes never change once made, but for a
    /// finite-state problem's merges, which only raise values), with its value on the check
    /// streams and the episodes behind it.
    best: (Start, Estimate, usize),
    /// The best graph's outcome on every check episode, for paired comparisons.
    best_outcomes: Vec<Outcome>,
    /// The checks' episodes drawn so far: every check flies the same ones.
    check_episodes: Vec<Episode<P::State>>,
    /// The start most recently checked.
    checked: Start,
    /// A finite-state problem whose walk never re-enters the graph by an initial observation
    /// and whose streaks do not matter ([`Pomdp::max_run`] is never set; other problems keep
    /// their rollouts): α-values, the value of continuing at a node from a state on the
    /// sampled model, cached and re-evaluated whenever the graph's start or edges change.
    alpha: Option<Alpha<P::State>>,
    /// Nodes merged into a node that dominates them: nothing refers to them any more, and
    /// they are neither candidates nor merged again.
    retired: Vec<bool>,
}

/// Solves `pomdp` with `params`, reporting to `observer` after every trial.
pub fn solve<P: Pomdp>(pomdp: &P, params: &SolverParams, observer: &mut dyn Observer) -> Solution {
    run_trials(Mcvi::new(pomdp, params), params, observer)
}

/// [`solve`] starting from `warm`, a graph for the same actions and observations (a policy
/// solved before, perhaps for a neighbouring model): its nodes are in the graph from the
/// start, each entry belief starts at the node `warm` enters there, and the check keeps
/// `warm` until a graph beats it by more than chance — the solve returns `warm` or a graph
/// better than it on this problem. Refused (with the reason) when `warm` does not fit.
pub fn solve_from<P: Pomdp>(
    pomdp: &P,
    params: &SolverParams,
    warm: &PolicyGraph,
    observer: &mut dyn Observer,
) -> Result<Solution, String> {
    Ok(run_trials(
        Mcvi::warm(pomdp, params, warm)?,
        params,
        observer,
    ))
}

/// Runs trials until the gap, the trial count or the observer stops them.
fn run_trials<P: Pomdp>(
    mut solver: Mcvi<'_, P>,
    params: &SolverParams,
    observer: &mut dyn Observer,
) -> Solution {
    let stop = loop {
        let progress = solver.progress();
        if progress.reached(params.target_gap) {
            break StopReason::TargetGap;
        }
        if progress.iteration >= params.max_iterations {
            break StopReason::Iterations;
        }
        if progress.iteration > 0 && observer.trial(&progress) == Control::Stop {
            break StopReason::Interrupted;
        }
        solver.trial();
    };
    solver.report();
    let progress = solver.progress();
    observer.trial(&progress);
    Solution {
        graph: solver.graph(),
        progress,
        stop,
    }
}

impl<'a, P: Pomdp> Mcvi<'a, P> {
    /// Samples b0, splits it into entry beliefs and gives them first bounds.
    pub fn new(pomdp: &'a P, params: &'a SolverParams) -> Self {
        Self::starting(pomdp, params, None).expect("without a warm start nothing is refused")
    }

    /// [`Mcvi::new`] with `warm`'s nodes in the graph and its entry nodes as the entry
    /// beliefs' first best nodes (see [`solve_from`]).
    pub fn warm(
        pomdp: &'a P,
        params: &'a SolverParams,
        warm: &PolicyGraph,
    ) -> Result<Self, String> {
        if warm.num_observations() != pomdp.num_observations() {
            return Err(format!(
                "the warm start has {} observations, the problem {}",
                warm.num_observations(),
                pomdp.num_observations()
            ));
        }
        warm.validate(pomdp.num_actions())
            .map_err(|e| format!("the warm start is not a valid graph: {e}"))?;
        let ordered = warm.oldest_first();
        Self::starting(pomdp, params, Some(ordered.as_ref().unwrap_or(warm)))
    }

    /// The solver's first state, from `warm` if given; refuses a warm start of the other
    /// kind than b0's (one start node against one per initial observation) before any
    /// rollout.
    fn starting(
        pomdp: &'a P,
        params: &'a SolverParams,
        warm: Option<&PolicyGraph>,
    ) -> Result<Self, String> {
        let no = pomdp.num_observations();
        let particles: Vec<P::State> = (0..params.initial_particles as u64)
            .into_par_iter()
            .map(|i| {
                pomdp.sample_initial_state(&mut stream(params.seed, Purpose::InitialBelief, &[i]))
            })
            .collect();
        let by_observation = particles
            .iter()
            .any(|s| pomdp.initial_observation(s).is_some());
        let streaks_matter = (0..no).any(|o| pomdp.max_run(o).is_some());
        let start = if by_observation {
            Start::ByObservation(vec![None; no])
        } else {
            Start::Node(RELEASE)
        };
        match (warm.map(PolicyGraph::start), &start) {
            (Some(Start::Node(_)), Start::ByObservation(_)) => {
                return Err(
                    "the warm start has one start node; this problem's walks start by \
                            their first observation"
                        .into(),
                )
            }
            (Some(Start::ByObservation(_)), Start::Node(_)) => {
                return Err(
                    "the warm start starts by the first observation; this problem has \
                            one start node"
                        .into(),
                )
            }
            _ => {}
        }
        let horizon = effective_horizon(
            pomdp.discount(),
            pomdp.max_abs_reward(),
            params.rollout_tolerance,
            params.max_rollout_steps,
        );
        let mut solver = Mcvi {
            pomdp,
            params,
            horizon,
            graph: match warm {
                Some(w) => PolicyGraph::from_parts(no, w.nodes().to_vec(), start),
                None => PolicyGraph::new(no, start),
            },
            tree: BeliefTree::new(),
            entries: Vec::new(),
            backups: 0,
            trials: 0,
            // Nothing checked yet: no real start has zero entries, and any value beats −∞.
            best: (
                Start::ByObservation(Vec::new()),
                Estimate {
                    mean: f64::NEG_INFINITY,
                    ci95: f64::INFINITY,
                },
                0,
            ),
            best_outcomes: Vec::new(),
            checked: Start::ByObservation(Vec::new()),
            alpha: (pomdp.num_states().is_some() && !by_observation && !streaks_matter)
                .then(Alpha::default),
            retired: Vec::new(),
            check_episodes: Vec::new(),
        };

        if pomdp.num_states().is_some() {
            // A finite-state problem's sampled model starts from b0's states: it bounds every
            // belief (the grid) and, on the α path, values every node; a warm graph's nodes
            // are evaluated (they may form cycles) before any belief asks for one.
            let scratch;
            let model = match &solver.alpha {
                Some(alpha) => alpha,
                None => {
                    scratch = Alpha::default();
                    &scratch
                }
            };
            let mut states = model.states.lock().expect("α states");
            for s in &particles {
                let i = pomdp.state_index(s);
                if states.len() <= i {
                    states.resize(i + 1, None);
                }
                states[i].get_or_insert_with(|| s.clone());
            }
            drop(states);
            if let Some(grid) = solver.grid_bound(model) {
                solver.tree.set_grid(grid);
            }
            if warm.is_some() {
                solver.evaluate_alpha();
            }
        }
        let total = particles.len() as f64;
        let mut groups: Vec<(Option<usize>, Vec<P::State>)> = Vec::new();
        for s in particles {
            let o = pomdp.initial_observation(&s);
            match groups.iter_mut().find(|(g, _)| *g == o) {
                Some((_, g)) => g.push(s),
                None => groups.push((o, vec![s])),
            }
        }
        groups.sort_by_key(|(o, _)| *o);
        for (observation, group) in groups {
            let weight = group.len() as f64 / total;
            let streak = observation.map_or(Streak::NONE, |o| Streak::NONE.then(o));
            let mut seeds = vec![RELEASE];
            if let Some(w) = warm {
                seeds.extend(w.enter(observation).node());
            }
            let belief = solver.add_belief(group, 0, streak, &seeds);
            solver.entries.push(Entry {
                observation,
                weight,
                belief,
            });
        }
        solver.update_start();
        solver.check();
        Ok(solver)
    }

    /// The graph from `start` simulated from b0 on `episodes` of `purpose`.
    fn simulate(
        &mut self,
        start: &Start,
        episodes: std::ops::Range<usize>,
        purpose: Purpose,
    ) -> Vec<Outcome> {
        let key = (self.params.seed, purpose);
        if purpose == Purpose::SolverCheck && self.check_episodes.len() < episodes.end {
            let drawn = self.check_episodes.len() as u64..episodes.end as u64;
            let more: Vec<_> = drawn
                .into_par_iter()
                .map(|i| Episode::draw(self.pomdp, key, i))
                .collect();
            self.check_episodes.extend(more);
        }
        let current = self.graph.start().clone();
        self.graph.set_start(start.clone());
        let outcomes = if purpose == Purpose::SolverCheck {
            self.check_episodes[episodes]
                .par_iter()
                .map(|e| e.fly(self.pomdp, &self.graph, self.horizon))
                .collect()
        } else {
            outcomes_on(self.pomdp, &self.graph, episodes, key, self.horizon)
        };
        self.graph.set_start(current);
        outcomes
    }

    /// Checks the graph if its start changed since the last check (its value changes only
    /// then, or when dominated nodes are merged) and keeps it as the best if it beats the best so far by more than the 95%
    /// interval of their paired difference. All checks run on the same episodes (common
    /// random numbers), and the margin keeps a graph that is no better from winning by the
    /// luck of those episodes: the graph returned improves with solve time, not with noise.
    /// A graph kept out sends the trials back to the best one ([`Mcvi::follow_best`]).
    /// A graph better on average but within chance is judged again on twice the episodes
    /// (both graphs), up to half of `check_runs`: a small real gain is not lost to the
    /// check's width, and a clear verdict costs only the first `check_runs`/8.
    fn check(&mut self) {
        if self.checked == *self.graph.start() {
            return;
        }
        let checked = self.graph.start().clone();
        self.checked = checked.clone();
        if self.alpha.is_some() {
            return self.check_exactly(checked);
        }
        let most = self.params.check_runs / 2;
        let mut outcomes = self.simulate(
            &checked,
            0..self.params.check_runs / 8,
            Purpose::SolverCheck,
        );
        loop {
            let best = &self.best_outcomes[..outcomes.len().min(self.best_outcomes.len())];
            let n = outcomes.len();
            let more = match verdict(&outcomes, best, most) {
                Verdict::Replace => {
                    self.best = (checked, Summary::of(&outcomes).value, n);
                    self.best_outcomes = outcomes;
                    return;
                }
                Verdict::Keep => return self.follow_best(),
                Verdict::Extend(more) => more,
            };
            outcomes.extend(self.simulate(&checked, n..more, Purpose::SolverCheck));
            let have = self.best_outcomes.len();
            if have < more {
                let best_start = self.best.0.clone();
                let extra = self.simulate(&best_start, have..more, Purpose::SolverCheck);
                self.best_outcomes.extend(extra);
            }
        }
    }

    /// After a check kept the best graph: the entry beliefs take the best graph's start
    /// nodes back (with their values measured afresh there), so the trials that follow
    /// improve the graph the solve would return, not one the check found no better.
    fn follow_best(&mut self) {
        let best = self.best.0.clone();
        // A key no backup uses: backups score on [number, 0] and [number, 1].
        let key = self.backups;
        self.backups += 1;
        for i in 0..self.entries.len() {
            let node = best.entry(self.entries[i].observation).unwrap_or(RELEASE);
            let id = self.entries[i].belief;
            if node != self.tree.get(id).best {
                let lower = self.mean_value(id, node, &[key, 2 + i as u64]);
                self.tree.set_best(id, node, lower);
            }
        }
        self.update_start();
        self.checked = self.graph.start().clone();
    }

    /// [`Mcvi::check`] for a finite-state problem: the graph's value at b0 on the sampled
    /// model ([`Mcvi::exact_value`]) is exact and free of the check streams' noise, and
    /// merging dominated nodes changes the values of graphs already checked, which
    /// re-simulating would make costly. `checked` replaces the best graph when it is worth
    /// more.
    fn check_exactly(&mut self, checked: Start) {
        let value = self.exact_value(&checked);
        if value <= self.best.1.mean + EVALUATION_TOLERANCE {
            return self.follow_best();
        }
        self.best = (
            checked,
            Estimate {
                mean: value,
                ci95: 0.0,
            },
            0,
        );
    }

    /// A finite-state problem's graph, started at `start`, valued at b0 on the sampled
    /// model: its start's α-values over b0's particles.
    fn exact_value(&self, start: &Start) -> f64 {
        let (Some(alpha), &Start::Node(node)) = (&self.alpha, start) else {
            return f64::NEG_INFINITY;
        };
        let b0 = &self.tree.get(self.entries[0].belief).particles;
        let v = self.alpha_of(alpha, start);
        b0.iter()
            .map(|s| v[node as usize][self.pomdp.state_index(s)])
            .sum::<f64>()
            / b0.len() as f64
    }

    /// Simulates the best graph on `check_runs` episodes of streams that took no part in
    /// choosing it: an unbiased estimate of the returned graph's value.
    fn report(&mut self) {
        let best = self.best.0.clone();
        let outcomes = self.simulate(&best, 0..self.params.check_runs, Purpose::SolverReport);
        self.best.1 = Summary::of(&outcomes).value;
        self.best.2 = self.params.check_runs;
    }

    /// The value of continuing at `cursor` from `state`: one simulation on stream
    /// `purpose`/`key`, or the cached α-value of a finite-state problem.
    fn rollout(&self, cursor: Cursor, state: &P::State, purpose: Purpose, key: &[u64]) -> f64 {
        let cursor = self.graph.resolve(self.pomdp, cursor);
        if let Some(cache) = &self.alpha {
            return self.alpha_value(cache, cursor, state);
        }
        run(
            self.pomdp,
            &self.graph,
            state,
            cursor,
            &mut stream(self.params.seed, purpose, key),
            self.horizon,
        )
        .value
    }

    /// [`Mcvi::rollout`], remembering a finite-state problem's α-values in `memo` by slot
    /// and state index: a backup asks for the same few (node, state) pairs for every one of
    /// its particles, and the shared α cache is behind a lock. The caller gives each cursor
    /// its own `slot` (a backup's cursor depends only on the observation); the value is the
    /// same either way.
    fn rollout_memo(
        &self,
        memo: &mut Vec<Option<f64>>,
        slot: usize,
        cursor: Cursor,
        state: &P::State,
        purpose: Purpose,
        key: &[u64],
    ) -> f64 {
        let Some(states) = self.pomdp.num_states().filter(|_| self.alpha.is_some()) else {
            return self.rollout(cursor, state, purpose, key);
        };
        let i = slot * states + self.pomdp.state_index(state);
        if memo.len() <= i {
            memo.resize(i + 1, None);
        }
        *memo[i].get_or_insert_with(|| self.rollout(cursor, state, purpose, key))
    }

    /// α at (`cursor`, `state`) of a finite-state problem, by the one-step recursion of
    /// policy evaluation on the sampled model: a node's α is its action's mean reward plus
    /// γ times its successors' α-values weighted by the sampled (next state, observation)
    /// frequencies; the release node's α is the default policy's value, simulated, or for
    /// a problem that restarts the start's α-values. Streaks never matter here (such
    /// problems keep their rollouts). [`Mcvi::evaluate_alpha`] caches every node whenever
    /// the graph's start or edges change; nodes made since then are evaluated here, and
    /// their successors are older nodes or other new ones, so the recursion ends on cached
    /// values (a node whose edge points at itself, which only a problem that may not
    /// release makes on its first backup, would not).
    fn alpha_value(&self, alpha: &Alpha<P::State>, cursor: Cursor, state: &P::State) -> f64 {
        let s = self.pomdp.state_index(state);
        let cursor = match cursor {
            Cursor::Node(id, _) => Cursor::Node(id, Streak::NONE),
            Cursor::Default => Cursor::Default,
        };
        if cursor == Cursor::Default {
            if let Some(&v) = alpha.restart.read().expect("α restart").get(s) {
                return v;
            }
        }
        if let Some(&v) = alpha.values.lock().expect("α cache").get(&(cursor, s)) {
            return v;
        }
        let v = if self.pomdp.is_terminal(state) {
            0.0
        } else {
            match cursor.node().and_then(|id| self.graph.node(id)) {
                None => return self.default_alpha(alpha, s, state),
                Some(node) => {
                    let t = self.transition(alpha, state, s, node.action);
                    let future: f64 = t
                        .next
                        .iter()
                        .map(|&(next, o, p)| {
                            let after = Cursor::at(node.next[o], Streak::NONE);
                            let rep = alpha.states.lock().expect("α states")[next]
                                .clone()
                                .expect("a sampled state has a representative");
                            p * self.alpha_value(alpha, after, &rep)
                        })
                        .sum();
                    t.reward + self.pomdp.discount() * future
                }
            }
        };
        alpha.values.lock().expect("α cache").insert((cursor, s), v);
        v
    }

    /// The default policy's value from `state` (index `s`), simulated once and cached.
    fn default_alpha(&self, alpha: &Alpha<P::State>, s: usize, state: &P::State) -> f64 {
        let key = (Cursor::Default, s);
        if let Some(&v) = alpha.values.lock().expect("α cache").get(&key) {
            return v;
        }
        let n = DEFAULT_POLICY_RUNS;
        let v = (0..n as u64)
            .map(|j| {
                let rng = &mut stream(self.params.seed, Purpose::Alpha, &[s as u64, j]);
                run(
                    self.pomdp,
                    &self.graph,
                    state,
                    Cursor::Default,
                    rng,
                    self.horizon,
                )
                .value
            })
            .sum::<f64>()
            / n as f64;
        alpha.values.lock().expect("α cache").insert(key, v);
        v
    }

    /// Samples of each (state, action) of the sampled model ([`MODEL_SAMPLES`] shared).
    fn pair_samples(&self) -> usize {
        let pairs = self.pomdp.num_states().unwrap_or(1) * self.pomdp.num_actions();
        (MODEL_SAMPLES / pairs.max(1)).clamp(MIN_PAIR_SAMPLES, MAX_PAIR_SAMPLES)
    }

    /// The sampled one-step model of (`state` = index `s`, `action`), sampled on first use.
    fn transition(
        &self,
        alpha: &Alpha<P::State>,
        state: &P::State,
        s: usize,
        action: usize,
    ) -> std::sync::Arc<Transition> {
        if let Some(t) = alpha.model.lock().expect("α model").get(&(s, action)) {
            return t.clone();
        }
        let mut counts: HashMap<(usize, usize), usize> = HashMap::new();
        let mut representatives: HashMap<usize, P::State> = HashMap::new();
        let mut reward = 0.0;
        let samples = self.pair_samples();
        for j in 0..samples as u64 {
            let rng = &mut stream(
                self.params.seed,
                Purpose::Alpha,
                &[s as u64, action as u64, j],
            );
            let step = self.pomdp.step(state, action, rng);
            reward += step.reward;
            let next = self.pomdp.state_index(&step.state);
            *counts.entry((next, step.observation)).or_default() += 1;
            representatives.entry(next).or_insert(step.state);
        }
        {
            let mut states = alpha.states.lock().expect("α states");
            for (next, state) in representatives {
                if states.len() <= next {
                    states.resize(next + 1, None);
                }
                states[next].get_or_insert(state);
            }
        }
        let mut next: Vec<(usize, usize, f64)> = counts
            .into_iter()
            .map(|((sn, o), c)| (sn, o, c as f64 / samples as f64))
            .collect();
        next.sort_by_key(|&(s, o, _)| (s, o));
        let t = std::sync::Arc::new(Transition {
            reward: reward / samples as f64,
            next,
        });
        alpha
            .model
            .lock()
            .expect("α model")
            .insert((s, action), t.clone());
        t
    }

    /// Adds a belief whose first lower bound is the best of `seeds` there (the node the
    /// walk would already be at, the entries' best nodes, the release node): so a belief
    /// the graph already handles well starts with a small gap and trials do not descend
    /// into it.
    fn add_belief(
        &mut self,
        particles: Vec<P::State>,
        depth: usize,
        streak: Streak,
        seeds: &[NodeId],
    ) -> BeliefId {
        let id = self.tree.len() as u64;
        let (lower, best) = seeds
            .iter()
            .map(|&node| {
                let values: Vec<f64> = particles
                    .par_iter()
                    .enumerate()
                    .map(|(i, s)| {
                        self.rollout(
                            Cursor::following(node, streak, self.pomdp),
                            s,
                            Purpose::BeliefLowerBound,
                            &[id, i as u64],
                        )
                    })
                    .collect();
                (
                    values.iter().sum::<f64>() / values.len().max(1) as f64,
                    node,
                )
            })
            .fold(
                (f64::NEG_INFINITY, RELEASE),
                |b, x| if x.0 > b.0 { x } else { b },
            );
        self.tree
            .add(self.pomdp, particles, depth, streak, (lower, best))
    }

    /// The nodes a new child of `parent` (by `action`, then `observation`) starts from: the
    /// successor the parent's best node takes there, the entries' best nodes, release.
    fn seeds(&self, parent: BeliefId, action: usize, observation: usize) -> Vec<NodeId> {
        let mut seeds = vec![RELEASE];
        if let Some(node) = self.graph.node(self.tree.get(parent).best) {
            if node.action == action {
                seeds.push(node.next[observation]);
            }
        }
        seeds.extend(self.entries.iter().map(|e| self.tree.get(e.belief).best));
        seeds.sort_unstable();
        seeds.dedup();
        seeds
    }

    /// The tree's (lower, upper) at b0: the entries' bounds weighted by their probability.
    fn root_bounds(&self) -> (f64, f64) {
        self.entries.iter().fold((0.0, 0.0), |(l, u), e| {
            let lower = self.tree.get(e.belief).lower;
            (
                l + e.weight * lower,
                u + e.weight * self.tree.upper(e.belief),
            )
        })
    }

    /// Bounds and sizes after the trials run so far.
    pub fn progress(&self) -> Progress {
        let (tree_lower_bound, upper_bound) = self.root_bounds();
        let (_, check, runs) = &self.best;
        let (check, runs) = (*check, *runs);
        Progress {
            iteration: self.trials as usize,
            lower_bound: check.mean,
            lower_ci95: check.ci95,
            lower_runs: runs,
            upper_bound,
            tree_lower_bound,
            nodes: self.graph.len(),
            beliefs: self.tree.len(),
            backups: self.backups,
        }
    }

    fn expand(&mut self, id: BeliefId) {
        if self.tree.get(id).branches.is_some() {
            return;
        }
        let how = Expansion {
            seed: self.params.seed,
            particles: self.params.particles,
            refill_factor: self.params.refill_factor,
        };
        let depth = self.tree.get(id).depth + 1;
        let streak = self.tree.get(id).streak;
        let mut branches = Vec::with_capacity(self.pomdp.num_actions());
        for a in 0..self.pomdp.num_actions() {
            let (reward, probability, groups) =
                split(self.pomdp, &self.tree.get(id).particles, id, a, &how);
            let child = groups
                .into_iter()
                .enumerate()
                .map(|(o, g)| {
                    (!g.is_empty()).then(|| {
                        let seeds = self.seeds(id, a, o);
                        self.add_belief(g, depth, streak.then(o), &seeds)
                    })
                })
                .collect();
            branches.push(Branch {
                reward,
                probability,
                child,
            });
        }
        self.tree.get_mut(id).branches = Some(branches);
        self.tree
            .update_upper(id, self.pomdp.discount(), self.pomdp.num_actions());
    }

    /// One trial: descend from the entry with the largest weighted gap, then back up.
    pub fn trial(&mut self) {
        let gamma = self.pomdp.discount();
        let Some(entry) = self
            .entries
            .iter()
            .enumerate()
            .max_by(|(_, a), (_, b)| {
                let ga = a.weight * self.tree.gap(a.belief);
                let gb = b.weight * self.tree.gap(b.belief);
                ga.total_cmp(&gb)
            })
            .map(|(i, _)| i)
        else {
            return;
        };
        let mut path = vec![self.entries[entry].belief];
        let (tree_lower, tree_upper) = self.root_bounds();
        let mut threshold = self.params.target_gap * tree_upper.abs().max(tree_lower.abs());
        loop {
            let b = *path.last().expect("path starts at an entry");
            if self.tree.get(b).depth >= self.params.max_belief_depth {
                break;
            }
            self.expand(b);
            let na = self.pomdp.num_actions();
            let optimistic = (0..na)
                .map(|a| (a, self.tree.upper_q(b, a, gamma)))
                .max_by(|x, y| x.1.total_cmp(&y.1).then(y.0.cmp(&x.0)))
                .map(|(a, _)| a)
                .expect("at least one action");
            // Every other trial follows the policy's own action instead of the optimistic
            // one: with a loose upper bound, the beliefs the policy actually visits (e.g.
            // after an avoidance turn) would otherwise be backed up too rarely.
            let best = self.tree.get(b).best;
            let action = match self.graph.node(best) {
                Some(node) if self.trials % 2 == 1 => node.action,
                _ => optimistic,
            };
            threshold /= gamma;
            let branch = &self.tree.get(b).branches.as_ref().expect("just expanded")[action];
            let next = branch
                .child
                .iter()
                .zip(&branch.probability)
                // A child the walk never reaches with a node in charge (the streak that
                // leads there releases control) has nothing to back up.
                .filter_map(|(c, p)| c.map(|c| (c, p * self.tree.gap(c))))
                .filter(|&(c, _)| !self.tree.get(c).streak.releases(self.pomdp))
                .max_by(|x, y| x.1.total_cmp(&y.1).then(y.0.cmp(&x.0)));
            // Descend while the child's own gap exceeds the depth-scaled target (HSVI's
            // ε·γ^−t), and skip children so improbable that even their whole gap, weighted
            // by their probability, is a thousandth of it.
            match next {
                Some((c, weighted_gap))
                    if weighted_gap > threshold * 1e-3 && self.tree.gap(c) > threshold =>
                {
                    path.push(c)
                }
                _ => break,
            }
        }
        for &b in path.iter().rev() {
            self.backup(b);
            self.tree.update_upper(b, gamma, self.pomdp.num_actions());
        }
        self.merge_dominated();
        self.update_start();
        self.check();
        self.trials += 1;
    }

    fn update_start(&mut self) {
        let start = match self.graph.start() {
            Start::Node(_) => Start::Node(self.tree.get(self.entries[0].belief).best),
            Start::ByObservation(_) => {
                let mut e = vec![None; self.pomdp.num_observations()];
                for entry in &self.entries {
                    if let Some(o) = entry.observation {
                        e[o] = Some(self.tree.get(entry.belief).best);
                    }
                }
                Start::ByObservation(e)
            }
        };
        if *self.graph.start() != start {
            self.graph.set_start(start);
            if self.pomdp.restarts() {
                self.evaluate_alpha();
            }
        }
    }

    /// Hansen's pruning, for a finite-state problem: a node whose α-vector another node's
    /// dominates (at least as good from every state, better from one) is never needed.
    /// Every edge into it, the start and every belief's best node are pointed at the node
    /// that dominates it with the largest total α instead, which can only raise every
    /// node's value (policy evaluation is monotone). The graph may then have cycles, and a
    /// node made for one belief serves every walk that reaches an equivalent one — Tiger's
    /// "heard left twice more than right", however the walk got there — which an acyclic
    /// graph can only unroll up to its depth. A no-op for other problems.
    fn merge_dominated(&mut self) {
        let Some(alpha) = &self.alpha else {
            return;
        };
        let n = self.graph.len();
        self.retired.resize(n, false);
        // Judged as the graph stands and, if the best graph restarts elsewhere, as it would
        // stand from the best graph's start too: neither graph's value may fall.
        let current = self.graph.start().clone();
        let mut evaluations = vec![self.alpha_of(alpha, &current)];
        if self.restart_node(&self.best.0) != self.restart_node(&current) {
            evaluations.push(self.alpha_of(alpha, &self.best.0));
        }
        let total = |e: &[Vec<f64>], w: usize| e[w].iter().sum::<f64>();
        let dominates = |w: usize, u: usize| {
            evaluations.iter().all(|e| {
                e[w].iter()
                    .zip(&e[u])
                    .all(|(a, b)| *a >= b - DOMINANCE_SLACK)
                    && total(e, w) > total(e, u) + DOMINANCE_SLACK
            })
        };
        let live = |id: usize| !self.retired[id];
        let map: Vec<NodeId> = (0..n)
            .map(|u| {
                if u == RELEASE as usize || !live(u) {
                    return u as NodeId;
                }
                (1..n)
                    .filter(|&w| w != u && live(w) && dominates(w, u))
                    .max_by(|&a, &b| {
                        let e = &evaluations[0];
                        total(e, a).total_cmp(&total(e, b)).then(b.cmp(&a))
                    })
                    .map_or(u as NodeId, |w| w as NodeId)
            })
            .collect();
        if map.iter().enumerate().all(|(u, &w)| u as NodeId == w) {
            return;
        }
        for (u, &w) in map.iter().enumerate() {
            if u as NodeId != w {
                self.retired[u] = true;
            }
        }
        self.graph.redirect(|id| map[id as usize]);
        for b in 0..self.tree.len() {
            let belief = self.tree.get_mut(b as BeliefId);
            belief.best = map[belief.best as usize];
        }
        self.evaluate_alpha();
        // The values of the best graph and of the current one have moved: check again.
        self.best.0 = self.best.0.map(|id| map[id as usize]);
        self.best.1.mean = self.exact_value(&self.best.0);
        self.checked = Start::ByObservation(Vec::new());
    }

    /// Every node's α-values on the sampled model for the graph as it is, into the α cache
    /// ([`Mcvi::alpha_of`]); with a restart, the start's α-values become the restart vector.
    /// A no-op for problems without α-values.
    fn evaluate_alpha(&self) {
        let Some(alpha) = &self.alpha else {
            return;
        };
        let start = self.graph.start().clone();
        let restart = self.restart_node(&start);
        if restart.is_none() {
            alpha.restart.write().expect("α restart").clear();
        }
        let v = self.alpha_of(alpha, &start);
        let sampled: Vec<bool> = alpha
            .states
            .lock()
            .expect("α states")
            .iter()
            .map(Option::is_some)
            .collect();
        let mut cache = alpha.values.lock().expect("α cache");
        cache.retain(|(cursor, _), _| *cursor == Cursor::Default);
        for (id, row) in v.iter().enumerate().skip(1) {
            for (s, &x) in row.iter().enumerate().filter(|&(s, _)| sampled[s]) {
                cache.insert((Cursor::Node(id as NodeId, Streak::NONE), s), x);
            }
        }
        if let Some(start) = restart {
            *alpha.restart.write().expect("α restart") = v[start as usize].clone();
        }
    }

    /// The node a released walk continues at when the graph starts at `start`: the start
    /// node of a problem that restarts ([`Pomdp::restarts`]), otherwise none (the default
    /// policy runs).
    fn restart_node(&self, start: &Start) -> Option<NodeId> {
        match *start {
            Start::Node(id) if self.pomdp.restarts() && id != RELEASE => Some(id),
            _ => None,
        }
    }

    /// Samples every (state, action) from the states known until no new state appears, so
    /// that any state a node's action reaches has its one-step model already; returns one
    /// representative per state index (`None`: never reached).
    fn close_model(&self, alpha: &Alpha<P::State>) -> Vec<Option<P::State>> {
        let mut known = 0;
        loop {
            let states: Vec<Option<P::State>> = alpha.states.lock().expect("α states").clone();
            if states.iter().flatten().count() == known {
                return states;
            }
            known = states.iter().flatten().count();
            for (s, state) in states.iter().enumerate() {
                if let Some(state) = state {
                    for action in 0..self.pomdp.num_actions() {
                        self.transition(alpha, state, s, action);
                    }
                }
            }
        }
    }

    /// The fixed-grid upper bound (`grid_bound`) on the sampled model closed over b0's
    /// states: `None` for a problem too large for it.
    fn grid_bound(&self, alpha: &Alpha<P::State>) -> Option<GridBound> {
        // More states than grid points: no grid, and no model to sample for one.
        if self.pomdp.num_states()? > grid_bound::MAX_POINTS {
            return None;
        }
        let states = self.close_model(alpha);
        let transitions: Vec<Option<Vec<std::sync::Arc<Transition>>>> = states
            .iter()
            .enumerate()
            .map(|(s, state)| {
                let state = state.as_ref()?;
                (!self.pomdp.is_terminal(state)).then(|| {
                    (0..self.pomdp.num_actions())
                        .map(|a| self.transition(alpha, state, s, a))
                        .collect()
                })
            })
            .collect();
        let rows: Vec<Row<'_>> = states
            .iter()
            .zip(&transitions)
            .map(|(state, t)| match (state, t) {
                (_, Some(t)) => Row::Live(t.iter().map(|x| x.as_ref()).collect()),
                (Some(_), None) => Row::Terminal,
                (None, _) => Row::Unknown,
            })
            .collect();
        GridBound::new(&rows, self.pomdp.num_observations(), self.pomdp.discount())
    }

    /// Every node's α-values (by node id, then state index) on the sampled model if the
    /// graph started at `start`, by Gauss–Seidel policy evaluation: the graph may have
    /// cycles once dominated nodes are merged. A released walk continues at
    /// [`Mcvi::restart_node`] or, without one, with the default policy's simulated value,
    /// which is the release node's row.
    fn alpha_of(&self, alpha: &Alpha<P::State>, start: &Start) -> Vec<Vec<f64>> {
        let restart = self.restart_node(start);
        let n = self.graph.len();
        let states = self.close_model(alpha);
        let width = states.len();
        let default: Vec<f64> = states
            .iter()
            .enumerate()
            .map(|(i, s)| match (s, restart) {
                (Some(s), None) if !self.pomdp.is_terminal(s) => self.default_alpha(alpha, i, s),
                _ => 0.0,
            })
            .collect();
        let models: Vec<Vec<Option<std::sync::Arc<Transition>>>> = (0..n as NodeId)
            .map(|id| {
                states
                    .iter()
                    .enumerate()
                    .map(|(s, state)| match (self.graph.node(id), state) {
                        (Some(node), Some(state)) if !self.pomdp.is_terminal(state) => {
                            Some(self.transition(alpha, state, s, node.action))
                        }
                        _ => None,
                    })
                    .collect()
            })
            .collect();
        let gamma = self.pomdp.discount();
        // Gauss–Seidel sweeps from the values cached so far (merging only raises them, and
        // the fixed point does not depend on where the sweeps start).
        let mut v: Vec<Vec<f64>> = {
            let cache = alpha.values.lock().expect("α cache");
            (0..n as NodeId)
                .map(|id| {
                    (0..width)
                        .map(|s| {
                            let key = (Cursor::Node(id, Streak::NONE), s);
                            cache.get(&key).copied().unwrap_or(0.0)
                        })
                        .collect()
                })
                .collect()
        };
        for _ in 0..MAX_EVALUATION_SWEEPS {
            let mut change: f64 = 0.0;
            for id in 1..n as NodeId {
                let Some(node) = self.graph.node(id) else {
                    continue;
                };
                for s in 0..width {
                    let Some(t) = &models[id as usize][s] else {
                        continue;
                    };
                    let future: f64 = t
                        .next
                        .iter()
                        .map(|&(sn, o, p)| {
                            p * match (node.next[o], restart) {
                                (RELEASE, Some(start)) => v[start as usize][sn],
                                (RELEASE, None) => default[sn],
                                (next, _) => v[next as usize][sn],
                            }
                        })
                        .sum();
                    let x = t.reward + gamma * future;
                    change = change.max((x - v[id as usize][s]).abs());
                    v[id as usize][s] = x;
                }
            }
            // A sweep that moves nothing by more than δ leaves an error of at most δ·γ/(1 − γ).
            if change <= EVALUATION_TOLERANCE * (1.0 - gamma) {
                break;
            }
        }
        v[RELEASE as usize] = match restart {
            Some(start) => v[start as usize].clone(),
            None => default,
        };
        v
    }

    /// The nodes a backup at `id` may choose as successors: the release node, the best nodes
    /// of its children and of the entry beliefs, and the `candidate_pool` most recently
    /// created nodes (every node, for a finite-state problem). Bounding the set keeps a
    /// backup's cost constant as the graph grows; the children's best nodes are the ones
    /// the trial has just improved.
    fn candidates(&self, id: BeliefId) -> Vec<NodeId> {
        let mut c: Vec<NodeId> = vec![RELEASE];
        if let Some(branches) = &self.tree.get(id).branches {
            c.extend(
                branches
                    .iter()
                    .flat_map(|b| b.child.iter().flatten())
                    .map(|&ch| self.tree.get(ch).best),
            );
        }
        c.extend(self.entries.iter().map(|e| self.tree.get(e.belief).best));
        let newest = self.graph.len() as NodeId;
        // A finite-state problem's candidate costs an α lookup per observation and state
        // (`rollout_memo`), not rollouts: every node is one.
        let pool = match self.alpha {
            Some(_) => newest,
            None => self.params.candidate_pool as NodeId,
        };
        c.extend(
            (newest.saturating_sub(pool).max(1)..newest)
                .filter(|&id| !self.retired.get(id as usize).copied().unwrap_or(false)),
        );
        c.sort_unstable();
        c.dedup();
        c
    }

    /// Backs up the belief of entry `i` (0-based, in observation order).
    pub fn backup_entry(&mut self, i: usize) {
        let b = self.entries[i % self.entries.len()].belief;
        self.backup(b);
    }

    /// The best graph found so far (by the checks), pruned to nodes reachable from its
    /// start.
    pub fn graph(&self) -> PolicyGraph {
        let mut g = self.graph.clone();
        g.set_start(self.best.0.clone());
        g.pruned()
    }

    /// The Monte Carlo backup at belief `id`: a new node (action + successor per
    /// observation), kept if it beats the best node known there.
    fn backup(&mut self, id: BeliefId) {
        let key = self.backups;
        self.backups += 1;
        let na = self.pomdp.num_actions();
        let particles = &self.tree.get(id).particles;
        let streak = self.tree.get(id).streak;
        let k = particles.len();
        let steps: Vec<Vec<Step<P::State>>> = (0..na)
            .map(|a| {
                particles
                    .par_iter()
                    .enumerate()
                    .map(|(i, s)| {
                        self.pomdp.step(
                            s,
                            a,
                            &mut stream(self.params.seed, Purpose::BackupStep, &[key, i as u64]),
                        )
                    })
                    .collect()
            })
            .collect();
        let candidates = self.candidates(id);
        // values[a * |C| + c][i]: value of continuing at candidate c after action a from
        // particle i. Every candidate uses particle i's stream (common random numbers), so
        // differences between candidates are not sampling noise. Particles are used in
        // batches that double until the best action beats every other one by more than its
        // paired 95% interval (or all are used): a clear choice is made on few particles,
        // an ambiguous one on all of them.
        let tasks: Vec<(usize, NodeId)> = (0..na)
            .flat_map(|a| candidates.iter().map(move |&c| (a, c)))
            .collect();
        let mut values: Vec<Vec<f64>> = vec![Vec::new(); tasks.len()];
        let mut used = 0;
        let mut batch = (k / 16).max(32).min(k);
        // The value of continuing at candidate c after action a from particle i.
        let value = |memo: &mut Vec<Option<f64>>, (a, c): (usize, NodeId), i: usize| {
            let step = &steps[a][i];
            if self.pomdp.is_terminal(&step.state) {
                return 0.0;
            }
            // Where the walk stands after this observation with c next.
            let after = streak.then(step.observation);
            self.rollout_memo(
                memo,
                step.observation,
                Cursor::following(c, after, self.pomdp),
                &step.state,
                Purpose::BackupSelect,
                &[key, i as u64],
            )
        };
        let node = loop {
            let upto = (used + batch).min(k);
            // One task per (action, candidate); a finite-state problem's α lookups are
            // memoised within it.
            let more: Vec<Vec<f64>> = tasks
                .par_iter()
                .map(|&t| {
                    let mut memo = Vec::new();
                    (used..upto).map(|i| value(&mut memo, t, i)).collect()
                })
                .collect();
            for (v, m) in values.iter_mut().zip(more) {
                v.extend(m);
            }
            used = upto;
            batch *= 2;
            let choice = self.choose(&steps, &candidates, &values, streak);
            if used == k || choice.clear {
                break choice.node;
            }
        };

        let before = self.graph.len();
        // An edge to the node itself: the id it gets (nothing refers to it yet, so it is new).
        let itself = before as NodeId;
        let node = Node {
            next: node
                .next
                .into_iter()
                .map(|n| if n == ITSELF { itself } else { n })
                .collect(),
            ..node
        };
        let node_id = self.graph.insert(node);
        let created = self.graph.len() > before;
        // A retired node the backup made again is in use again.
        if let Some(retired) = self.retired.get_mut(node_id as usize) {
            *retired = false;
        }
        // Keep the new node only if it beats the belief's best node on common random numbers;
        // then report the winner's value on a stream that took no part in any choice, so the
        // lower bound is an unbiased estimate and not the maximum of noisy ones.
        let incumbent = self.tree.get(id).best;
        let [challenger, defender] =
            [node_id, incumbent].map(|n| self.mean_value(id, n, &[key, 0]));
        let winner = if challenger > defender {
            node_id
        } else {
            incumbent
        };
        if winner != node_id && created {
            self.graph.pop_last();
            // The next node made takes this id: forget the α-values of the one dropped.
            if let Some(alpha) = &self.alpha {
                let mut values = alpha.values.lock().expect("α cache");
                values.retain(|(cursor, _), _| cursor.node() != Some(node_id));
            }
        }
        let lower = self.mean_value(id, winner, &[key, 1]);
        self.tree.set_best(id, winner, lower);
    }

    /// The best node a backup can make from the first `values[_].len()` particles: per
    /// action, the best candidate for each observation, and the action with the largest
    /// Q-value; `clear` when that action beats every other by more than the 95% interval
    /// of their paired per-particle difference.
    fn choose(
        &self,
        steps: &[Vec<Step<P::State>>],
        candidates: &[NodeId],
        values: &[Vec<f64>],
        streak: Streak,
    ) -> Choice {
        let (na, no) = (self.pomdp.num_actions(), self.pomdp.num_observations());
        let n = values[0].len();
        let gamma = self.pomdp.discount();
        let live = |s: &Step<P::State>| !self.pomdp.is_terminal(&s.state);
        let mut per_particle: Vec<Vec<f64>> = Vec::with_capacity(na);
        let mut nodes: Vec<Node> = Vec::with_capacity(na);
        for (a, steps) in steps.iter().enumerate() {
            let rows = &values[a * candidates.len()..(a + 1) * candidates.len()];
            // sums[c][o]: summed value of continuing at candidate c over the particles that
            // saw o.
            let sums: Vec<Vec<f64>> = rows
                .iter()
                .map(|row| {
                    let mut sum = vec![0.0; no];
                    for (step, v) in steps.iter().zip(row).filter(|(s, _)| live(s)) {
                        sum[step.observation] += v;
                    }
                    sum
                })
                .collect();
            let seen: Vec<bool> = (0..no)
                .map(|o| steps[..n].iter().any(|s| s.observation == o && live(s)))
                .collect();
            // An observation no particle produced still gets the candidate that is best
            // over all of this action's particles; one the problem may not release on gets
            // the best other than the release node (candidate 0), or, when there is none
            // yet (the first backup), the new node itself (valued as the release).
            let totals: Vec<f64> = sums.iter().map(|s| s.iter().sum::<f64>()).collect();
            let chosen: Vec<Option<usize>> = (0..no)
                .map(|o| {
                    if streak.then(o).releases(self.pomdp) {
                        return Some(0);
                    }
                    let keep = !self.pomdp.may_release(o);
                    if keep && candidates.len() == 1 {
                        return None;
                    }
                    Some(argmax(sums.iter().zip(&totals).enumerate().map(
                        |(c, (s, total))| match (keep && c == 0, seen[o]) {
                            (true, _) => f64::NEG_INFINITY,
                            (false, true) => s[o],
                            (false, false) => *total,
                        },
                    )))
                })
                .collect();
            per_particle.push(
                steps[..n]
                    .iter()
                    .enumerate()
                    .map(|(i, s)| {
                        let future = if live(s) {
                            rows[chosen[s.observation].unwrap_or(0)][i]
                        } else {
                            0.0
                        };
                        s.reward + gamma * future
                    })
                    .collect(),
            );
            nodes.push(Node {
                action: a,
                next: chosen
                    .iter()
                    .map(|c| c.map_or(ITSELF, |c| candidates[c]))
                    .collect(),
            });
        }
        let q: Vec<f64> = per_particle
            .iter()
            .map(|v| v.iter().sum::<f64>() / n as f64)
            .collect();
        let best = argmax(q.iter().copied());
        let clear = (0..na).filter(|&a| a != best).all(|a| {
            let d: Vec<f64> = per_particle[best]
                .iter()
                .zip(&per_particle[a])
                .map(|(x, y)| x - y)
                .collect();
            let e = Estimate::of(&d);
            e.mean > e.ci95
        });
        Choice {
            node: nodes.swap_remove(best),
            clear,
        }
    }

    /// Mean value of running the graph from `node` over the particles of belief `id`.
    fn mean_value(&self, id: BeliefId, node: NodeId, key: &[u64]) -> f64 {
        let belief = self.tree.get(id);
        let (particles, streak) = (&belief.particles, belief.streak);
        let value = |memo: &mut Vec<_>, (i, s): (usize, &P::State)| {
            let k: Vec<u64> = key.iter().copied().chain([i as u64]).collect();
            self.rollout_memo(
                memo,
                0,
                Cursor::at(node, streak),
                s,
                Purpose::BackupScore,
                &k,
            )
        };
        let values: Vec<f64> = if self.alpha.is_some() {
            let mut memo = Vec::new();
            particles
                .iter()
                .enumerate()
                .map(|p| value(&mut memo, p))
                .collect()
        } else {
            particles
                .par_iter()
                .enumerate()
                .map(|p| value(&mut Vec::new(), p))
                .collect()
        };
        values.iter().sum::<f64>() / values.len().max(1) as f64
    }
}

/// Samples of a finite-state problem's one-step model, shared among its (state, action)
/// pairs, and the most and fewest one pair gets. The sampled model's errors make
/// uninformative observations slightly informative, and information is worth something, so
/// values on it are biased upwards, by about 1/samples: with 2^17 samples a pair, Tiger's
/// optimum on the sampled model was 3% above the exact one, with 2^21 0.4%.
const MODEL_SAMPLES: usize = 1 << 24;
/// Simulations of the default policy behind a finite-state problem's release α-values.
const DEFAULT_POLICY_RUNS: usize = 1 << 11;
const MAX_PAIR_SAMPLES: usize = 1 << 21;
const MIN_PAIR_SAMPLES: usize = 1 << 14;

/// Policy evaluation of a finite-state problem's graph stops when its α-values are within
/// this of the fixed point, or after this many sweeps (γ^20000 is negligible for any
/// γ < 0.999).
const EVALUATION_TOLERANCE: f64 = 1e-10;
const MAX_EVALUATION_SWEEPS: usize = 20_000;

/// α-values closer than this count as equal when one node is judged to dominate another:
/// ten times what the evaluation leaves unconverged.
const DOMINANCE_SLACK: f64 = 10.0 * EVALUATION_TOLERANCE;

/// A finite-state problem's sampled one-step model and the α-values evaluated on it.
struct Alpha<S> {
    values: Mutex<HashMap<(Cursor, usize), f64>>,
    /// For a problem that restarts: the start node's α per state index, which a released
    /// walk continues with (empty: release runs the default policy).
    restart: RwLock<Vec<f64>>,
    model: Mutex<HashMap<(usize, usize), std::sync::Arc<Transition>>>,
    /// One state object per index, to step from.
    states: Mutex<Vec<Option<S>>>,
}

impl<S> Default for Alpha<S> {
    fn default() -> Self {
        Alpha {
            values: Mutex::new(HashMap::new()),
            restart: RwLock::new(Vec::new()),
            model: Mutex::new(HashMap::new()),
            states: Mutex::new(Vec::new()),
        }
    }
}

/// What [`Mcvi::choose`] found.
struct Choice {
    node: Node,
    /// Whether the node's action is better than every other by more than chance.
    clear: bool,
}

/// What a check decides about a graph from its outcomes and the best graph's on the same
/// episodes.
#[derive(Debug, PartialEq)]
enum Verdict {
    /// Better by more than the 95% interval of the paired per-episode difference (or there
    /// is no best graph yet).
    Replace,
    /// No better, or no more episodes to look at.
    Keep,
    /// Better on average but within chance: look again on this many episodes.
    Extend(usize),
}

/// The verdict on `candidate` against `best` (same episodes), looking at no more than
/// `most` episodes in all.
fn verdict(candidate: &[Outcome], best: &[Outcome], most: usize) -> Verdict {
    if best.is_empty() {
        return Verdict::Replace;
    }
    let d = paired_difference(candidate, best);
    let more = (candidate.len() * 2).min(most);
    if d.mean > d.ci95 {
        Verdict::Replace
    } else if d.mean > 0.0 && more > candidate.len() {
        Verdict::Extend(more)
    } else {
        Verdict::Keep
    }
}

/// In a node [`Mcvi::choose`] makes: an edge back to that node, resolved on insertion.
const ITSELF: NodeId = NodeId::MAX;

/// Index of the largest value (the first one on ties, so results are deterministic).
fn argmax(values: impl Iterator<Item = f64>) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, v) in values.enumerate() {
        if v > best.1 {
            best = (i, v);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_the_shipped_solver_file() {
        let text = include_str!("../../config/solver.toml");
        let shipped: SolverParams = toml::from_str(text).expect("config/solver.toml parses");
        assert_eq!(shipped, SolverParams::default());
        assert!(shipped.validate().is_ok());
    }

    /// Outcomes with these values (no failures).
    fn outcomes(values: impl IntoIterator<Item = f64>) -> Vec<Outcome> {
        values
            .into_iter()
            .map(|value| Outcome {
                value,
                failure: false,
                failure_steps: 0,
                steps: 1,
            })
            .collect()
    }

    #[test]
    fn a_graph_replaces_the_best_only_when_better_by_more_than_chance() {
        // Episode i is worth ±10 to both graphs; the candidate adds `gain` with noise ±1.
        let best = outcomes((0..400).map(|i| if i % 2 == 0 { 10.0 } else { -10.0 }));
        let candidate = |gain: f64| {
            outcomes(best.iter().enumerate().map(|(i, o)| {
                let noise = if i % 4 < 2 { 1.0 } else { -1.0 };
                o.value + gain + noise
            }))
        };
        // Paired interval ≈ 1.96 · 1 / √400 ≈ 0.1.
        let most = 1000;
        assert_eq!(
            verdict(&candidate(0.5), &best, most),
            Verdict::Replace,
            "clearly better"
        );
        assert_eq!(
            verdict(&candidate(0.05), &best, most),
            Verdict::Extend(800),
            "better on these episodes, but within chance: look at twice as many"
        );
        assert_eq!(
            verdict(&candidate(0.05), &best, 400),
            Verdict::Keep,
            "within chance, and no more episodes allowed"
        );
        assert_eq!(
            verdict(&candidate(0.0), &best, most),
            Verdict::Keep,
            "no better"
        );
        assert_eq!(
            verdict(&candidate(-0.5), &best, most),
            Verdict::Keep,
            "worse"
        );
        assert_eq!(
            verdict(&candidate(-0.5), &[], most),
            Verdict::Replace,
            "the first graph checked is kept"
        );
    }

    #[test]
    fn trials_go_on_from_the_graph_the_check_kept() {
        // A small encounter solve, whose checks are simulated.
        let model =
            crate::encounter::EncounterModel::new(crate::encounter::params::ModelParams::default())
                .expect("default model");
        let params = SolverParams {
            initial_particles: 256,
            particles: 96,
            check_runs: 4000,
            ..SolverParams::default()
        };
        let mut solver = Mcvi::new(&model, &params);
        for _ in 0..4 {
            solver.trial();
            assert_eq!(solver.graph.start(), &solver.best.0);
        }
        let best = solver.best.0.clone();
        let Start::ByObservation(nodes) = &best else {
            panic!("the encounter enters by observation")
        };
        let entry = &solver.entries[0];
        let (id, node) = (
            entry.belief,
            nodes[entry.observation.expect("by observation")],
        );
        assert_ne!(
            node,
            Some(RELEASE),
            "the solve has a node in charge at first sight"
        );
        assert_ne!(node, None, "the entry's observation starts a walk");
        // As if a backup had given the entry the release node (flying on at first sight),
        // which the check finds no better than the best graph.
        solver.tree.get_mut(id).best = RELEASE;
        solver.update_start();
        assert_ne!(solver.graph.start(), &best);
        solver.check();
        assert_eq!(solver.best.0, best, "the check keeps the best graph");
        // The next trial starts from the graph the solve would return.
        assert_eq!(solver.graph.start(), &best);
        assert_eq!(Some(solver.tree.get(id).best), node);
    }

    #[test]
    fn the_gap_is_relative_to_the_larger_bound() {
        let p = |lower_bound, upper_bound| Progress {
            iteration: 1,
            lower_bound,
            lower_ci95: 0.1,
            lower_runs: 100,
            upper_bound,
            tree_lower_bound: lower_bound,
            nodes: 1,
            beliefs: 1,
            backups: 1,
        };
        assert!(p(19.0, 19.1).reached(0.01));
        assert!(!p(19.0, 19.5).reached(0.01));
        assert!(p(-10.0, -9.95).reached(0.01));
    }
}
