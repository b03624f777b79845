//! The classic Tiger problem (Kaelbling, Littman, Cassandra 1998), implemented *outside*
//! px4-cas against its public `Pomdp` trait and solved with its MCVI — the proof that
//! another crate can plug a problem into the solver without changing it.
//!
//! A tiger is behind the left or the right door. Listening costs 1 and reports the tiger's
//! side correctly with probability 0.85; opening the tiger's door costs 100, the other door
//! pays 10, and either opening resets the problem. γ = 0.95, b0 uniform.
//!
//! `cargo run --release --example tiger -- --json` prints the bounds and the independently
//! simulated value of the solved graph (the exact optimum is about 19.37).

use std::time::Instant;

use px4_cas::pomdp::evaluate::evaluate;
use px4_cas::pomdp::mcvi::{solve, Control, Progress, SolverParams};
use px4_cas::pomdp::{Pomdp, Rng, Step};
use rand::Rng as _;

const LISTEN: usize = 0;
const OPEN_LEFT: usize = 1;
const HEAR_LEFT: usize = 0;

struct Tiger {
    accuracy: f64,
}

/// Where the tiger is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Left,
    Right,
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
        // Action 2 is open-right.
        ["listen", "open-left", "open-right"][action].to_string()
    }
    fn observation_name(&self, observation: usize) -> String {
        ["hear-left", "hear-right"][observation].to_string()
    }
    fn discount(&self) -> f64 {
        0.95
    }
    fn max_abs_reward(&self) -> f64 {
        100.0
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
                observation: if heard_left { HEAR_LEFT } else { 1 },
                reward: -1.0,
            };
        }
        let opened_tiger = (action == OPEN_LEFT) == (*state == Side::Left);
        let next = if bits & 1 == 0 {
            Side::Left
        } else {
            Side::Right
        };
        let observation = if bits & 2 == 0 { HEAR_LEFT } else { 1 };
        Step {
            state: next,
            observation,
            reward: if opened_tiger { -100.0 } else { 10.0 },
        }
    }
    fn is_terminal(&self, _: &Side) -> bool {
        false
    }
    fn upper_bound(&self, _: &Side) -> f64 {
        // Knowing the tiger's side, open the other door every step.
        10.0 / (1.0 - self.discount())
    }
    fn default_action(&self, _: &Side) -> usize {
        LISTEN
    }
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    let tiger = Tiger { accuracy: 0.85 };
    let params = SolverParams {
        initial_particles: 1024,
        particles: 1500,
        max_iterations: 60,
        max_belief_depth: 6,
        rollout_tolerance: 5.0,
        candidate_pool: 4,
        ..SolverParams::default()
    };
    let started = Instant::now();
    let mut trace = |p: &Progress| {
        if !json && p.iteration.is_multiple_of(10) {
            eprintln!("{:.1}s iteration {:>4}  lower {:>8.3}  upper {:>8.3}  nodes {} beliefs {} backups {}", started.elapsed().as_secs_f64(), p.iteration, p.lower_bound, p.upper_bound, p.nodes, p.beliefs, p.backups);
        }
        if started.elapsed().as_secs_f64() > params.time_limit_s {
            Control::Stop
        } else {
            Control::Continue
        }
    };
    let solution = solve(&tiger, &params, &mut trace);
    let seconds = started.elapsed().as_secs_f64();
    let eval = evaluate(&tiger, &solution.graph, 100_000, 2026, 300);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "lower_bound": solution.progress.lower_bound,
                "upper_bound": solution.progress.upper_bound,
                "value": eval.value.mean,
                "ci95": eval.value.ci95,
                "runs": eval.runs,
                "nodes": solution.graph.len(),
                "iterations": solution.progress.iteration,
                "seconds": seconds,
            })
        );
    } else {
        eprintln!(
            "solved in {seconds:.2} s: bounds [{:.3}, {:.3}], {} nodes; simulated value {:.3} ± {:.3} ({} runs)",
            solution.progress.lower_bound,
            solution.progress.upper_bound,
            solution.graph.len(),
            eval.value.mean,
            eval.value.ci95,
            eval.runs
        );
    }
}
