//! The hindsight upper bound: what an agent that knew every random draw in advance would
//! earn, on the same episodes the evaluation simulates.
//!
//! An episode is its initial state and one random stream per step (the streams
//! [`super::evaluate::run`] draws from). Any policy, however it uses its observations,
//! takes one particular action sequence on an episode, and the episode's streams make
//! that sequence's return the policy's return there. So the best return of *any* action
//! sequence on the episode is at least every policy's return on it, and its mean over
//! episodes drawn like the evaluation's is at least the optimal value at b0 (an
//! information relaxation: Brown, Smith & Sun, "Information relaxations and duality in
//! stochastic dynamic programs", 2010). The bound is statistical: an estimate with a 95%
//! interval, as the lower bound is.
//!
//! The best sequence is found by depth-first branch and bound over the actions (and the
//! default policy's action, which a graph hands control to): a branch is cut when what it
//! has earned plus the problem's [`Pomdp::upper_bound`] of where it stands cannot beat the
//! best sequence found. A search that reaches its expansion budget counts every branch it
//! did not finish at that bound, so the result still bounds the best sequence from above.
//! All of it relies on [`Pomdp::upper_bound`] bounding every run's return, also one cut
//! short (the encounter model's: only arrival pays, every other reward is ≤ 0).

use rayon::prelude::*;

use super::evaluate::{Episode, Estimate};
use super::Pomdp;
use crate::rng::{step_stream, Purpose};

/// The deepest step the search descends to (its recursion stays well inside a thread's
/// stack); a longer episode is bounded there like a branch the budget cut.
const MAX_DEPTH: usize = 1_000;

/// The clairvoyant's best return on one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hindsight {
    /// At least the return of every action sequence on the episode: the best one's when
    /// `exact` and the episode ends within `max_steps`, otherwise plus the problem's bound
    /// on what it would earn after the cut.
    pub value: f64,
    /// Whether the search finished within its budget.
    pub exact: bool,
    /// States expanded.
    pub expansions: u64,
}

/// What the search carries down a branch.
struct Search<'a, P: Pomdp> {
    pomdp: &'a P,
    base: u64,
    max_steps: usize,
    budget: u64,
    expansions: u64,
    /// The best complete sequence's return so far.
    best: f64,
    /// The highest bound of a branch left unfinished when the budget ran out.
    open: f64,
}

impl<P: Pomdp> Search<'_, P> {
    /// Searches on from `state` at step `t`, having earned `earned` with discount `weight`.
    fn descend(&mut self, state: &P::State, t: usize, earned: f64, weight: f64) {
        if self.pomdp.is_terminal(state) {
            self.best = self.best.max(earned);
            return;
        }
        if t >= self.max_steps {
            // The evaluation stops here; whatever comes after is bounded by the heuristic.
            self.best = self
                .best
                .max(earned + weight * self.pomdp.upper_bound(state).max(0.0));
            return;
        }
        if self.expansions >= self.budget || t >= MAX_DEPTH {
            self.open = self
                .open
                .max(earned + weight * self.pomdp.upper_bound(state));
            return;
        }
        self.expansions += 1;
        let gamma = self.pomdp.discount();
        let na = self.pomdp.num_actions();
        let default = self.pomdp.default_action(state);
        let mut children: Vec<(f64, f64, P::State)> = (0..na)
            .chain((default >= na).then_some(default))
            .map(|a| {
                let step = self
                    .pomdp
                    .step(state, a, &mut step_stream(self.base, t as u64));
                let earned = earned + weight * step.reward;
                let bound = earned + weight * gamma * self.pomdp.upper_bound(&step.state);
                (bound, earned, step.state)
            })
            .collect();
        // Most promising first, so that a good sequence is found early and cuts the rest.
        children.sort_by(|x, y| y.0.total_cmp(&x.0));
        for (bound, earned, next) in children {
            if bound <= self.best {
                break;
            }
            self.descend(&next, t + 1, earned, weight * gamma);
        }
    }
}

/// The best return of any action sequence from `initial` on the episode whose step t
/// draws from `step_stream(base, t)`, within `max_steps` steps (the remainder bounded by
/// [`Pomdp::upper_bound`]), searching at most `budget` states.
pub fn best_return<P: Pomdp>(
    pomdp: &P,
    initial: &P::State,
    base: u64,
    max_steps: usize,
    budget: u64,
) -> Hindsight {
    let mut search = Search {
        pomdp,
        base,
        max_steps,
        budget,
        expansions: 0,
        best: f64::NEG_INFINITY,
        open: f64::NEG_INFINITY,
    };
    search.descend(initial, 0, 0.0, 1.0);
    Hindsight {
        value: search.best.max(search.open),
        exact: search.open == f64::NEG_INFINITY,
        expansions: search.expansions,
    }
}

/// [`best_return`] on the evaluation's episodes `episodes` of `(seed, purpose)`: episode
/// i is the one [`super::evaluate::outcomes_on`] simulates with the same key, so on each
/// of them the result is at least every controller's return.
pub fn on_episodes<P: Pomdp>(
    pomdp: &P,
    episodes: std::ops::Range<usize>,
    key: (u64, Purpose),
    max_steps: usize,
    budget: u64,
) -> Vec<Hindsight> {
    (episodes.start as u64..episodes.end as u64)
        .into_par_iter()
        .map(|i| {
            let e = Episode::draw(pomdp, key, i);
            best_return(pomdp, &e.initial, e.step_base(), max_steps, budget)
        })
        .collect()
}

/// The bound at b0 from `results`: their mean with its 95% interval.
pub fn estimate(results: &[Hindsight]) -> Estimate {
    Estimate::of(&results.iter().map(|h| h.value).collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encounter::params::ModelParams;
    use crate::encounter::EncounterModel;
    use crate::pomdp::evaluate::{outcomes_on, Controller};
    use crate::rng::stream;
    use rand::Rng as _;

    fn model() -> EncounterModel {
        EncounterModel::new(ModelParams::default()).unwrap()
    }

    /// The best return over every action sequence of at most `steps` steps, by enumeration
    /// (the search's definition, without its cuts).
    fn enumerate(
        m: &EncounterModel,
        s: &<EncounterModel as Pomdp>::State,
        base: u64,
        t: usize,
        steps: usize,
    ) -> f64 {
        if m.is_terminal(s) {
            return 0.0;
        }
        if t >= steps {
            return m.upper_bound(s).max(0.0);
        }
        let na = m.num_actions();
        let default = m.default_action(s);
        (0..na)
            .chain((default >= na).then_some(default))
            .map(|a| {
                let step = m.step(s, a, &mut step_stream(base, t as u64));
                step.reward + m.discount() * enumerate(m, &step.state, base, t + 1, steps)
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    #[test]
    fn the_search_finds_the_best_sequence_that_enumeration_finds() {
        let m = model();
        for i in 0..40u64 {
            let s0 = m.sample_initial_state(&mut stream(3, Purpose::Evaluation, &[i, 0]));
            let base: u64 = stream(3, Purpose::Evaluation, &[i, 1]).gen();
            let found = best_return(&m, &s0, base, 6, u64::MAX);
            let best = enumerate(&m, &s0, base, 0, 6);
            assert!(found.exact, "episode {i}");
            assert!(
                (found.value - best).abs() < 1e-9,
                "episode {i}: {} vs {best}",
                found.value
            );
        }
    }

    #[test]
    fn a_search_cut_by_its_budget_still_bounds_the_best_sequence() {
        let m = model();
        let mut cut = 0;
        for i in 0..40u64 {
            let s0 = m.sample_initial_state(&mut stream(4, Purpose::Evaluation, &[i, 0]));
            let base: u64 = stream(4, Purpose::Evaluation, &[i, 1]).gen();
            let exact = best_return(&m, &s0, base, 60, u64::MAX);
            let short = best_return(&m, &s0, base, 60, 5);
            assert!(exact.exact);
            assert!(
                short.value >= exact.value - 1e-9,
                "episode {i}: {} < {}",
                short.value,
                exact.value
            );
            cut += usize::from(!short.exact);
        }
        assert!(
            cut > 0,
            "a budget of 5 states cut no search: the test tests nothing"
        );
    }

    /// A controller that banks left, flies straight and banks right in turn, whatever it sees.
    struct Weave;
    impl Controller<EncounterModel> for Weave {
        type Memory = usize;
        fn begin(&self, _: &EncounterModel, _: &<EncounterModel as Pomdp>::State) -> usize {
            0
        }
        fn act(&self, _: &EncounterModel, t: usize, _: &<EncounterModel as Pomdp>::State) -> usize {
            t % 3
        }
        fn observe(&self, _: &EncounterModel, t: usize, _: usize) -> usize {
            t + 1
        }
    }

    #[test]
    fn no_controller_beats_the_clairvoyant_on_its_own_episode() {
        let m = model();
        let key = (9, Purpose::Evaluation);
        let bounds = on_episodes(&m, 0..300, key, 61, 200_000);
        let weave = outcomes_on(&m, &Weave, 0..300, key, 61);
        for (i, (h, o)) in bounds.iter().zip(&weave).enumerate() {
            assert!(
                h.value >= o.value - 1e-9,
                "episode {i}: {} < {}",
                h.value,
                o.value
            );
        }
        // The weave collides on some of them, the clairvoyant (almost) never: the bound is
        // not the controller's return again.
        let total = |xs: &[f64]| xs.iter().sum::<f64>();
        let weave_total = total(&weave.iter().map(|o| o.value).collect::<Vec<_>>());
        assert!(estimate(&bounds).mean * 300.0 > weave_total + 300.0);
    }
}
