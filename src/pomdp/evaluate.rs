//! Simulating policies: the rollouts that estimate α-functions inside the solver, and the
//! independent Monte Carlo evaluation that `policy eval` reports.
//!
//! A value printed for a policy always comes from [`evaluate`]: fresh initial states and
//! random streams that the solver never used, so it is an unbiased estimate with a
//! confidence interval — not the solver's own, selection-biased bound.

use rayon::prelude::*;

use super::graph::{Cursor, PolicyGraph};
use super::{Pomdp, Rng};
use rand::Rng as _;

use crate::rng::{step_stream, stream, Purpose};

/// Anything that picks actions from observations: a policy graph, or a baseline
/// controller written by hand. `Memory` is what it remembers between steps.
pub trait Controller<P: Pomdp>: Sync {
    type Memory: Copy;
    /// The memory at the start of an episode in `initial` (which may carry an observation).
    fn begin(&self, pomdp: &P, initial: &P::State) -> Self::Memory;
    /// The action to take now. Only the known part of `state` may be used.
    fn act(&self, pomdp: &P, memory: Self::Memory, state: &P::State) -> usize;
    /// The memory after seeing `observation`.
    fn observe(&self, pomdp: &P, memory: Self::Memory, observation: usize) -> Self::Memory;
}

impl<P: Pomdp> Controller<P> for PolicyGraph {
    type Memory = Cursor;
    fn begin(&self, pomdp: &P, initial: &P::State) -> Cursor {
        self.enter(pomdp.initial_observation(initial))
    }
    fn act(&self, pomdp: &P, memory: Cursor, state: &P::State) -> usize {
        self.action(pomdp, memory, state)
    }
    fn observe(&self, pomdp: &P, memory: Cursor, observation: usize) -> Cursor {
        self.advance(pomdp, memory, observation)
    }
}

/// What one simulated episode gave.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Discounted return Σ γ^t r_t.
    pub value: f64,
    /// Whether any visited state was a failure (NMAC).
    pub failure: bool,
    /// How many steps ended in a failure state (what a per-step failure penalty prices).
    pub failure_steps: usize,
    /// Steps taken.
    pub steps: usize,
}

/// Runs `controller` from `state` with memory `memory` for at most `max_steps` steps.
/// Step t draws from its own sub-stream of `rng` (see [`crate::rng::step_stream`]).
pub fn run<P: Pomdp, C: Controller<P>>(
    pomdp: &P,
    controller: &C,
    state: &P::State,
    memory: C::Memory,
    rng: &mut Rng,
    max_steps: usize,
) -> Outcome {
    let gamma = pomdp.discount();
    let mut out = Outcome {
        failure: pomdp.is_failure(state),
        ..Outcome::default()
    };
    let mut s = state.clone();
    let mut m = memory;
    let mut weight = 1.0;
    let base: u64 = rng.gen();
    while out.steps < max_steps && !pomdp.is_terminal(&s) {
        let a = controller.act(pomdp, m, &s);
        let step = pomdp.step(&s, a, &mut step_stream(base, out.steps as u64));
        out.value += weight * step.reward;
        if pomdp.is_failure(&step.state) {
            out.failure = true;
            out.failure_steps += 1;
        }
        weight *= gamma;
        m = controller.observe(pomdp, m, step.observation);
        s = step.state;
        out.steps += 1;
    }
    out
}

/// A mean with the half-width of its 95% confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: f64,
}

impl Estimate {
    /// Mean and normal-approximation 95% half-width of `xs`.
    pub fn of(xs: &[f64]) -> Estimate {
        let n = xs.len() as f64;
        if xs.is_empty() {
            return Estimate {
                mean: f64::NAN,
                ci95: f64::NAN,
            };
        }
        let mean = xs.iter().sum::<f64>() / n;
        if xs.len() < 2 {
            return Estimate {
                mean,
                ci95: f64::INFINITY,
            };
        }
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        Estimate {
            mean,
            ci95: 1.96 * (var / n).sqrt(),
        }
    }
}

/// Per-episode outcomes of one controller over `runs` episodes. Episode `i` draws its
/// initial state and its transitions from streams keyed by `(seed, i)` only, so every
/// controller evaluated with the same seed meets the same encounters (paired runs).
pub fn outcomes<P: Pomdp, C: Controller<P>>(
    pomdp: &P,
    controller: &C,
    runs: usize,
    seed: u64,
    max_steps: usize,
) -> Vec<Outcome> {
    outcomes_on(
        pomdp,
        controller,
        0..runs,
        (seed, Purpose::Evaluation),
        max_steps,
    )
}

/// [`outcomes`] on the streams of `purpose`: the solver checks its graph on streams of its
/// own, so that a `policy eval` with the solver's seed is still independent of the check.
pub fn outcomes_on<P: Pomdp, C: Controller<P>>(
    pomdp: &P,
    controller: &C,
    episodes: std::ops::Range<usize>,
    key: (u64, Purpose),
    max_steps: usize,
) -> Vec<Outcome> {
    (episodes.start as u64..episodes.end as u64)
        .into_par_iter()
        .map(|i| Episode::draw(pomdp, key, i).fly(pomdp, controller, max_steps))
        .collect()
}

/// One episode of [`outcomes_on`]: its initial state and the stream its steps derive
/// from. Drawing b0 can cost more than flying it (the encounter model simulates an
/// approach until the first detection), so a caller that flies the same episodes again
/// and again (the solver's checks) keeps them.
#[derive(Clone, Debug)]
pub struct Episode<S> {
    pub initial: S,
    rng: Rng,
}

impl<S: Clone> Episode<S> {
    /// Episode `i` of the streams `(seed, purpose)`.
    pub fn draw<P: Pomdp<State = S>>(pomdp: &P, (seed, purpose): (u64, Purpose), i: u64) -> Self {
        Episode {
            initial: pomdp.sample_initial_state(&mut stream(seed, purpose, &[i, 0])),
            rng: stream(seed, purpose, &[i, 1]),
        }
    }

    /// The base of the per-step streams ([`crate::rng::step_stream`]) [`run`] draws from.
    pub fn step_base(&self) -> u64 {
        self.rng.clone().gen()
    }

    /// `controller` flown on this episode for at most `max_steps` steps.
    pub fn fly<P: Pomdp<State = S>, C: Controller<P>>(
        &self,
        pomdp: &P,
        controller: &C,
        max_steps: usize,
    ) -> Outcome {
        let memory = controller.begin(pomdp, &self.initial);
        run(
            pomdp,
            controller,
            &self.initial,
            memory,
            &mut self.rng.clone(),
            max_steps,
        )
    }
}

/// Summary of an evaluation.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Summary {
    pub value: Estimate,
    pub runs: usize,
    pub failures: usize,
    pub failure_rate: f64,
    /// Mean failure steps per episode.
    pub failure_steps: f64,
}

impl Summary {
    pub fn of(outcomes: &[Outcome]) -> Summary {
        let values: Vec<f64> = outcomes.iter().map(|o| o.value).collect();
        let failures = outcomes.iter().filter(|o| o.failure).count();
        Summary {
            value: Estimate::of(&values),
            runs: outcomes.len(),
            failures,
            failure_rate: failures as f64 / outcomes.len().max(1) as f64,
            failure_steps: outcomes.iter().map(|o| o.failure_steps).sum::<usize>() as f64
                / outcomes.len().max(1) as f64,
        }
    }
}

/// The paired difference `a − b` of two controllers' values over the same episodes.
pub fn paired_difference(a: &[Outcome], b: &[Outcome]) -> Estimate {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x.value - y.value).collect();
    Estimate::of(&d)
}

/// Evaluates `controller` from b0 by independent simulation.
pub fn evaluate<P: Pomdp, C: Controller<P>>(
    pomdp: &P,
    controller: &C,
    runs: usize,
    seed: u64,
    max_steps: usize,
) -> Summary {
    Summary::of(&outcomes(pomdp, controller, runs, seed, max_steps))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_of_constant_has_zero_width_and_of_spread_has_the_normal_width() {
        let e = Estimate::of(&[2.0; 10]);
        assert_eq!((e.mean, e.ci95), (2.0, 0.0));
        let e = Estimate::of(&[0.0, 2.0, 0.0, 2.0]);
        assert!((e.mean - 1.0).abs() < 1e-12);
        let sd = (4.0f64 / 3.0).sqrt();
        assert!((e.ci95 - 1.96 * sd / 2.0).abs() < 1e-12);
    }
}
