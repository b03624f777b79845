//! The generic POMDP interface and everything built only on it.
//!
//! A problem implements [`Pomdp`] as a *generative* model: it can sample an initial state
//! and step a state with an action and a random stream. Nothing here knows about aircraft;
//! the encounter model (`crate::encounter`) is one implementor and the Tiger problem
//! (`examples/tiger/`) another, written outside this crate to prove that the trait is
//! enough. The solver ([`mcvi`]), the policy graph ([`graph`]), its file format
//! ([`policy_file`]) and the independent evaluation ([`evaluate`]) only use the trait.

pub mod belief;
pub mod evaluate;
pub mod graph;
pub mod grid_bound;
pub mod hindsight;
pub mod mcvi;
pub mod policy_file;

pub use crate::rng::Rng;

/// One transition of a generative model.
#[derive(Clone, Debug)]
pub struct Step<S> {
    /// The state after the action.
    pub state: S,
    /// The observation emitted by the new state (index below `num_observations`).
    pub observation: usize,
    /// The reward of taking the action (may depend on both states).
    pub reward: f64,
}

/// A POMDP with finitely many actions and observations and any state type, given as a
/// simulator. Actions and observations are indices `0..num_actions()` and
/// `0..num_observations()` (the default policy may have one more action of its own, see
/// [`Pomdp::default_action`]).
///
/// The optional methods describe how a policy graph hands control to and takes it back from
/// the problem's *default policy* (`default_action`): a graph node marked terminal, or a
/// streak of one observation longer than [`Pomdp::max_run`] allows, hands control to it;
/// while it runs, an observation for which the graph has an entry node (see
/// [`Pomdp::initial_observation`]) gives control back to the graph.
pub trait Pomdp: Sync {
    /// The hidden state. Cloned once per particle per step, so keep it small.
    type State: Clone + Send + Sync;

    fn num_actions(&self) -> usize;
    fn num_observations(&self) -> usize;
    /// A short name for an action, used in policy files and graphs.
    fn action_name(&self, action: usize) -> String;
    /// A short name for an observation, used in policy files and graphs.
    fn observation_name(&self, observation: usize) -> String;
    /// The discount factor γ, in [0, 1).
    fn discount(&self) -> f64;
    /// The largest |reward| of any transition; bounds how deep rollouts need to go.
    fn max_abs_reward(&self) -> f64;

    /// Draws a state from the initial belief b0.
    fn sample_initial_state(&self, rng: &mut Rng) -> Self::State;
    /// Steps `state` with `action`, drawing all randomness from `rng`.
    fn step(&self, state: &Self::State, action: usize, rng: &mut Rng) -> Step<Self::State>;
    /// A terminal state ends the episode: no further reward.
    fn is_terminal(&self, state: &Self::State) -> bool;
    /// An upper bound on the return of *every* run from `state`, whatever the actions and the
    /// random draws (e.g. the arrival reward discounted by the fewest steps to it): it bounds
    /// the optimal value at any belief, so the solver's upper bound is valid.
    fn upper_bound(&self, state: &Self::State) -> f64;
    /// The default policy: what to do when no policy graph node is in charge. It must only
    /// use the part of the state the agent knows (e.g. its own pose), never hidden parts.
    /// It may return an action at or beyond `num_actions()` that only the default policy
    /// takes (the encounter model's `DIRECT`): `step` must accept it, and no graph node
    /// ever carries it.
    fn default_action(&self, state: &Self::State) -> usize;

    /// The observation the agent has already made in an initial state, if the problem's b0
    /// starts at an observation (the encounter model's b0 is the moment of first detection,
    /// so the side, L or R, is known). The solver then finds one entry node per initial
    /// observation. `None` (the default) means b0 carries no observation.
    fn initial_observation(&self, _state: &Self::State) -> Option<usize> {
        None
    }
    /// The most edges of `observation` in a row a policy graph may follow; one more hands
    /// control to the default policy. `Some(0)`: `observation` always releases (the paper's
    /// protocol for N); `None` (the default): no limit.
    fn max_run(&self, _observation: usize) -> Option<usize> {
        None
    }
    /// Whether a policy graph may hand control to the default policy on `observation` (an
    /// edge to the release node). `false` keeps a node in charge there (the encounter model
    /// with `protocol.release_while_closing = false`: never while an intruder closes); the
    /// true default releases anywhere. [`Pomdp::max_run`]'s release overrides it.
    fn may_release(&self, _observation: usize) -> bool {
        true
    }
    /// Whether a policy graph with a single start node starts over there when it releases
    /// control, instead of handing it to the default policy: the graph is then a cyclic
    /// controller. For problems that never end and return to b0 (Tiger, after a door
    /// opens), where a finite acyclic graph would end every walk in the default policy.
    /// `false` (the default): release hands control to the default policy.
    fn restarts(&self) -> bool {
        false
    }
    /// A safety-relevant failure that evaluation counts (the encounter model: NMAC).
    fn is_failure(&self, _state: &Self::State) -> bool {
        false
    }
    /// For a problem with finitely many states: how many. The solver then samples its
    /// one-step model, reads each particle belief as a distribution over the states and
    /// bounds it by value iteration over a grid of beliefs (`grid_bound`), which is what
    /// makes the bound tight on problems that never terminate (Tiger). `None` (the
    /// default): states are not enumerable (the encounter model).
    fn num_states(&self) -> Option<usize> {
        None
    }
    /// The index of `state` below [`Pomdp::num_states`]; only called when that is `Some`.
    fn state_index(&self, _state: &Self::State) -> usize {
        0
    }
}

/// How many steps a rollout needs before the remaining discounted reward is below
/// `tolerance`: the smallest d with γ^d · max|r| / (1 − γ) ≤ tolerance, capped at `cap`.
pub fn effective_horizon(discount: f64, max_abs_reward: f64, tolerance: f64, cap: usize) -> usize {
    if discount <= 0.0 || max_abs_reward <= 0.0 {
        return 1;
    }
    let tail = max_abs_reward / (1.0 - discount);
    if tail <= tolerance {
        return 1;
    }
    let d = ((tolerance / tail).ln() / discount.ln()).ceil();
    (d as usize).clamp(1, cap)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizon_is_where_the_discounted_tail_falls_below_tolerance() {
        let d = effective_horizon(0.95, 100.0, 0.01, 10_000);
        let tail = |d: usize| 0.95f64.powi(d as i32) * 100.0 / 0.05;
        assert!(tail(d) <= 0.01 && tail(d - 1) > 0.01, "d = {d}");
        assert_eq!(effective_horizon(0.95, 100.0, 0.01, 50), 50);
        assert_eq!(effective_horizon(0.0, 100.0, 0.01, 50), 1);
    }
}
