//! The Tiger problem (Kaelbling, Littman, Cassandra 1998) as a parametric family,
//! implemented against px4-cas's *public* `Pomdp` trait only — the proof that another crate
//! can plug a problem into the solver without changing it.
//!
//! A tiger is behind the left or the right door. Listening costs `listen_cost` and reports
//! the tiger's side correctly with probability `accuracy`; opening the tiger's door costs
//! `tiger_penalty`, the other door pays `treasure_reward`, and either opening puts the tiger
//! behind a uniformly drawn door and emits an uninformative (uniform) observation. b0 is
//! uniform. [`Tiger::classic`] is the published instance; [`family`] varies every parameter
//! so that a solver is not tuned to one set of numbers. [`Tiger::as_finite`] gives the same
//! problem as explicit matrices for the exact solver (`exact.rs`).

use px4_cas::pomdp::{Pomdp, Rng, Step};
use rand::Rng as _;

use super::exact::FinitePomdp;

pub const LISTEN: usize = 0;
pub const OPEN_LEFT: usize = 1;
pub const OPEN_RIGHT: usize = 2;
pub const HEAR_LEFT: usize = 0;
pub const HEAR_RIGHT: usize = 1;

/// One Tiger problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tiger {
    /// P(listening reports the tiger's side correctly).
    pub accuracy: f64,
    /// γ.
    pub discount: f64,
    /// What one listen costs (a positive number; the reward is its negative).
    pub listen_cost: f64,
    /// What opening the tiger's door costs (positive; the reward is its negative).
    pub tiger_penalty: f64,
    /// What opening the other door pays.
    pub treasure_reward: f64,
}

/// Where the tiger is. In [`Tiger::as_finite`], `Left` is state 0, so a belief p there is
/// P(tiger left).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Tiger {
    /// The published instance: accuracy 0.85, γ 0.95, listen −1, tiger −100, treasure +10.
    pub fn classic() -> Tiger {
        Tiger {
            accuracy: 0.85,
            discount: 0.95,
            listen_cost: 1.0,
            tiger_penalty: 100.0,
            treasure_reward: 10.0,
        }
    }

    /// The same problem as explicit matrices. States: 0 = tiger left, 1 = tiger right.
    /// After an opening the next state is uniform and so is the observation, exactly as
    /// [`Pomdp::step`] draws them.
    pub fn as_finite(&self) -> FinitePomdp {
        let (hit, miss) = (self.accuracy, 1.0 - self.accuracy);
        let (penalty, treasure) = (-self.tiger_penalty, self.treasure_reward);
        let uniform = vec![vec![0.5, 0.5], vec![0.5, 0.5]];
        FinitePomdp {
            num_states: 2,
            num_actions: 3,
            num_observations: 2,
            transition: vec![
                vec![vec![1.0, 0.0], vec![0.0, 1.0]],
                uniform.clone(),
                uniform.clone(),
            ],
            observation: vec![
                vec![vec![hit, miss], vec![miss, hit]],
                uniform.clone(),
                uniform,
            ],
            reward: vec![
                vec![-self.listen_cost, -self.listen_cost],
                vec![penalty, treasure],
                vec![treasure, penalty],
            ],
            discount: self.discount,
        }
    }
}

/// The variants MCVI is checked on, by name: the classic instance and ones that vary the
/// listening accuracy (0.65–0.9), γ (0.9–0.98), the listening cost (0.5–5) and the doors
/// (penalty 50–200, treasure 5–20). In every one the optimum at b0 is positive and starts
/// by listening, and the optimal policy listens at least twice on a consistent streak
/// before opening (`tests/suite/tiger_family.rs` checks both), so no variant is solved by a
/// trivial policy. The optima are large enough that 2% of one is at least 3.5 standard
/// errors of a 100,000-run evaluation, so a 98% threshold is not decided by noise.
pub fn family() -> Vec<(String, Tiger)> {
    let classic = Tiger::classic();
    let variant = |name: &str, accuracy, discount, listen_cost, tiger_penalty, treasure_reward| {
        (
            name.to_string(),
            Tiger {
                accuracy,
                discount,
                listen_cost,
                tiger_penalty,
                treasure_reward,
            },
        )
    };
    vec![
        ("classic".to_string(), classic),
        variant("patient", 0.8, 0.97, 1.0, 100.0, 10.0),
        variant("noisy", 0.65, 0.98, 0.5, 50.0, 20.0),
        variant("noisy-deadly", 0.65, 0.98, 0.5, 100.0, 20.0),
        variant("murky", 0.7, 0.97, 0.5, 100.0, 20.0),
        variant("wary", 0.75, 0.96, 0.5, 150.0, 20.0),
        variant("myopic", 0.9, 0.9, 2.0, 200.0, 20.0),
        variant("costly-ears", 0.9, 0.95, 5.0, 100.0, 20.0),
        variant("deadly", 0.85, 0.95, 1.0, 200.0, 10.0),
        variant("small-prize", 0.8, 0.98, 0.5, 50.0, 5.0),
    ]
}

impl Pomdp for Tiger {
    type State = Side;
    fn num_actions(&self) -> usize {
        3
    }
    fn num_observations(&self) -> usize {
        2
    }
    fn action_name(&self, action: usize) -> String {
        ["listen", "open-left", "open-right"][action].to_string()
    }
    fn observation_name(&self, observation: usize) -> String {
        ["hear-left", "hear-right"][observation].to_string()
    }
    fn discount(&self) -> f64 {
        self.discount
    }
    fn max_abs_reward(&self) -> f64 {
        self.listen_cost
            .abs()
            .max(self.tiger_penalty.abs())
            .max(self.treasure_reward.abs())
    }
    fn sample_initial_state(&self, rng: &mut Rng) -> Side {
        if rng.gen_bool(0.5) {
            Side::Left
        } else {
            Side::Right
        }
    }
    fn step(&self, state: &Side, action: usize, rng: &mut Rng) -> Step<Side> {
        // One draw per step whatever the action, so that simulations of different policies
        // stay on common random numbers.
        let bits: u64 = rng.gen();
        let uniform = (bits >> 11) as f64 / (1u64 << 53) as f64;
        if action == LISTEN {
            let heard_left = (*state == Side::Left) == (uniform < self.accuracy);
            return Step {
                state: *state,
                observation: if heard_left { HEAR_LEFT } else { HEAR_RIGHT },
                reward: -self.listen_cost,
            };
        }
        debug_assert!(
            action == OPEN_LEFT || action == OPEN_RIGHT,
            "action {action}"
        );
        let opened_tiger = (action == OPEN_LEFT) == (*state == Side::Left);
        let next = if bits & 1 == 0 {
            Side::Left
        } else {
            Side::Right
        };
        let observation = if bits & 2 == 0 { HEAR_LEFT } else { HEAR_RIGHT };
        Step {
            state: next,
            observation,
            reward: if opened_tiger {
                -self.tiger_penalty
            } else {
                self.treasure_reward
            },
        }
    }
    fn is_terminal(&self, _: &Side) -> bool {
        false
    }
    fn upper_bound(&self, _: &Side) -> f64 {
        // Knowing the tiger's side, open the other door every step.
        self.treasure_reward / (1.0 - self.discount)
    }
    fn default_action(&self, _: &Side) -> usize {
        LISTEN
    }
    fn restarts(&self) -> bool {
        // Opening a door puts the tiger behind a random door again: the problem is back at
        // b0, and so is a released graph.
        true
    }
    fn num_states(&self) -> Option<usize> {
        Some(2)
    }
    fn state_index(&self, state: &Side) -> usize {
        match state {
            Side::Left => 0,
            Side::Right => 1,
        }
    }
}
