//! The Tiger family as a test oracle for MCVI: the exact two-state solver
//! (`examples/tiger/exact.rs`) is checked against the literature, a closed form and
//! simulated hand-written policies; then MCVI with its *default* parameters must, on every
//! variant of `examples/tiger/model.rs`, report an upper bound above the exact optimum and a
//! lower bound that an independent simulation confirms, and reach 98% of the optimum. The
//! modules are the example's own files, so the test checks exactly what the example runs.

use crate::tiger::compare;
use crate::tiger::exact;
use crate::tiger::model;

use px4_cas::pomdp::evaluate::{evaluate, Controller};
use px4_cas::pomdp::mcvi::{solve, Control, Progress, SolverParams};

use compare::{solve_and_compare, Report, EVAL_RUNS, EVAL_SEED, EVAL_STEPS};
use exact::{ExactError, ExactSolution, FinitePomdp, TOLERANCE};
use model::{family, Tiger, HEAR_LEFT, LISTEN, OPEN_LEFT, OPEN_RIGHT};

/// "Listen until one side has been heard twice more than the other, then open the other
/// door": memory is that difference (hear-left minus hear-right) since the last opening.
struct CountTwo;

impl CountTwo {
    fn act(difference: i32) -> usize {
        match difference {
            2.. => OPEN_RIGHT,
            ..=-2 => OPEN_LEFT,
            _ => LISTEN,
        }
    }
    fn next(difference: i32, observation: usize) -> i32 {
        if Self::act(difference) != LISTEN {
            0 // an opening resets the problem and its observation says nothing
        } else if observation == HEAR_LEFT {
            difference + 1
        } else {
            difference - 1
        }
    }
    /// The policy's exact value at b0 on the explicit matrices: policy evaluation over
    /// (memory, state) pairs, iterated until it is within 1e-9 of its fixed point.
    fn exact_value(pomdp: &FinitePomdp) -> f64 {
        let index = |d: i32| (d + 2) as usize;
        let gamma = pomdp.discount;
        let mut w = [[0.0f64; 2]; 5];
        loop {
            let mut next = [[0.0f64; 2]; 5];
            for d in -2..=2 {
                let a = Self::act(d);
                for (s, v) in next[index(d)].iter_mut().enumerate() {
                    let future: f64 = (0..2)
                        .flat_map(|s2| (0..2).map(move |o| (s2, o)))
                        .map(|(s2, o)| {
                            pomdp.transition[a][s][s2]
                                * pomdp.observation[a][s2][o]
                                * w[index(Self::next(d, o))][s2]
                        })
                        .sum();
                    *v = pomdp.reward[a][s] + gamma * future;
                }
            }
            let change = (0..5)
                .flat_map(|i| (0..2).map(move |s| (i, s)))
                .map(|(i, s)| (next[i][s] - w[i][s]).abs())
                .fold(0.0, f64::max);
            w = next;
            if change * gamma / (1.0 - gamma) <= 1e-9 {
                break;
            }
        }
        0.5 * (w[index(0)][0] + w[index(0)][1])
    }
}

impl Controller<Tiger> for CountTwo {
    type Memory = i32;
    fn begin(&self, _: &Tiger, _: &model::Side) -> i32 {
        0
    }
    fn act(&self, _: &Tiger, difference: i32, _: &model::Side) -> usize {
        Self::act(difference)
    }
    fn observe(&self, _: &Tiger, difference: i32, observation: usize) -> i32 {
        Self::next(difference, observation)
    }
}

/// The exact optimal policy as a controller: memory is the belief P(tiger left), updated
/// by Bayes' rule on the explicit matrices.
struct Optimal {
    pomdp: FinitePomdp,
    solution: ExactSolution,
}

impl Controller<Tiger> for Optimal {
    type Memory = f64;
    fn begin(&self, _: &Tiger, _: &model::Side) -> f64 {
        0.5
    }
    fn act(&self, _: &Tiger, p: f64, _: &model::Side) -> usize {
        self.solution.action(p)
    }
    fn observe(&self, _: &Tiger, p: f64, observation: usize) -> f64 {
        self.pomdp.update(p, self.solution.action(p), observation)
    }
}

fn optimum(tiger: &Tiger) -> ExactSolution {
    let solution = tiger
        .as_finite()
        .solve(TOLERANCE)
        .expect("Tiger is two-state");
    assert!(solution.error_bound <= TOLERANCE, "{solution:?}");
    solution
}

#[test]
fn exact_classic_tiger_is_the_published_19_37() {
    let solution = optimum(&Tiger::classic());
    let v = solution.value(0.5);
    println!(
        "classic Tiger: V*(0.5) = {v:.6} ({} vectors, {} sweeps, error ≤ {:e})",
        solution.alphas.len(),
        solution.sweeps,
        solution.error_bound
    );
    assert!((v - 19.37).abs() < 0.005, "V*(0.5) = {v}");
    assert_eq!(solution.action(0.5), LISTEN);
    // Certain of the tiger's side, open the other door: +10, then back to b0.
    for p in [0.0, 1.0] {
        let known = 10.0 + 0.95 * v;
        assert!((solution.value(p) - known).abs() < 1e-5, "V*({p})");
    }
    assert_eq!(solution.action(1.0), OPEN_RIGHT);
    assert_eq!(solution.action(0.0), OPEN_LEFT);
}

#[test]
fn exact_perfect_hearing_is_listen_once_then_open() {
    // With accuracy 1 one listen reveals the side: V(½) = −c + γ(T + γ V(½)).
    for tiger in family()
        .into_iter()
        .map(|(_, t)| Tiger { accuracy: 1.0, ..t })
    {
        let (c, g, t) = (tiger.listen_cost, tiger.discount, tiger.treasure_reward);
        let closed = (-c + g * t) / (1.0 - g * g);
        let solution = optimum(&tiger);
        assert!(
            (solution.value(0.5) - closed).abs() <= 1e-6,
            "{tiger:?}: {} vs {closed}",
            solution.value(0.5)
        );
        assert!((solution.value(1.0) - (t + g * closed)).abs() <= 1e-6);
        assert_eq!(solution.action(0.5), LISTEN);
    }
}

#[test]
fn exact_without_a_future_is_the_best_immediate_reward() {
    let solution = optimum(&Tiger {
        discount: 0.0,
        ..Tiger::classic()
    });
    assert_eq!(solution.value(0.5), -1.0);
    assert_eq!(solution.value(1.0), 10.0);
    // Opening right pays 10p − 100(1 − p), which beats listening from p = 99/110 on.
    assert!((solution.value(0.95) - (10.0 * 0.95 - 100.0 * 0.05)).abs() < 1e-12);
    assert_eq!(solution.alphas.len(), 3);
}

#[test]
fn exact_solver_refuses_anything_but_two_states() {
    let mut three = Tiger::classic().as_finite();
    three.num_states = 3;
    assert_eq!(three.solve(TOLERANCE), Err(ExactError::NotTwoStates(3)));
    let mut skewed = Tiger::classic().as_finite();
    skewed.observation[0][0] = vec![0.85, 0.2];
    assert!(matches!(
        skewed.solve(TOLERANCE),
        Err(ExactError::NotADistribution(_))
    ));
}

/// V_depth(p) by expectimax over the belief tree, from V_0 = 0: a brute-force check of the
/// envelope arithmetic, within γ^depth·max|r|/(1−γ) of V*.
fn expectimax(pomdp: &FinitePomdp, p: f64, depth: usize) -> f64 {
    if depth == 0 {
        return 0.0;
    }
    let b = [p, 1.0 - p];
    (0..pomdp.num_actions)
        .map(|a| {
            let reward: f64 = (0..2).map(|s| b[s] * pomdp.reward[a][s]).sum();
            let future: f64 = (0..pomdp.num_observations)
                .map(|o| {
                    let likelihood: f64 = (0..2)
                        .flat_map(|s| (0..2).map(move |s2| (s, s2)))
                        .map(|(s, s2)| {
                            b[s] * pomdp.transition[a][s][s2] * pomdp.observation[a][s2][o]
                        })
                        .sum();
                    if likelihood == 0.0 {
                        0.0
                    } else {
                        likelihood * expectimax(pomdp, pomdp.update(p, a, o), depth - 1)
                    }
                })
                .sum();
            reward + pomdp.discount * future
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn exact_matches_brute_force_expectimax_on_random_two_state_problems() {
    use px4_cas::pomdp::Rng;
    use rand::{Rng as _, SeedableRng as _};
    fn distribution(rng: &mut Rng, n: usize) -> Vec<f64> {
        let w: Vec<f64> = (0..n).map(|_| rng.gen_range(0.05..1.0)).collect();
        let total: f64 = w.iter().sum();
        w.into_iter().map(|x| x / total).collect()
    }
    let mut rng = Rng::seed_from_u64(7);
    // (actions, observations, γ, depth): γ^depth/(1−γ) stays near the tolerance while the
    // tree, (actions·observations)^depth, stays small.
    for (actions, observations, gamma, depth) in [
        (2, 2, 0.2, 9),
        (2, 2, 0.3, 11),
        (3, 3, 0.1, 6),
        (3, 2, 0.2, 8),
        (2, 3, 0.15, 7),
    ] {
        let matrix = |rng: &mut Rng, n: usize| vec![distribution(rng, n), distribution(rng, n)];
        let pomdp = FinitePomdp {
            num_states: 2,
            num_actions: actions,
            num_observations: observations,
            transition: (0..actions).map(|_| matrix(&mut rng, 2)).collect(),
            observation: (0..actions)
                .map(|_| matrix(&mut rng, observations))
                .collect(),
            reward: (0..actions)
                .map(|_| vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)])
                .collect(),
            discount: gamma,
        };
        let solution = pomdp.solve(TOLERANCE).expect("a valid problem");
        let truncation = gamma.powi(depth as i32) / (1.0 - gamma);
        for p in [0.0, 0.1, 0.37, 0.5, 0.81, 1.0] {
            let brute = expectimax(&pomdp, p, depth);
            assert!(
                (solution.value(p) - brute).abs() <= TOLERANCE + truncation,
                "{pomdp:?} at {p}: {} vs {brute}",
                solution.value(p)
            );
        }
        println!(
            "{actions} actions, {observations} observations, γ {gamma}: {} vectors",
            solution.alphas.len()
        );
    }
}

#[test]
fn every_variant_is_positive_and_listens_twice_before_opening() {
    let mut optima = Vec::new();
    for (name, tiger) in family() {
        let solution = optimum(&tiger);
        let v = solution.value(0.5);
        // Along a streak of hear-left from b0, how many listens before the first opening.
        let finite = tiger.as_finite();
        let mut p = 0.5;
        let mut listens = 0;
        while solution.action(p) == LISTEN && listens < 100 {
            p = finite.update(p, LISTEN, HEAR_LEFT);
            listens += 1;
        }
        println!(
            "{name:<13} {tiger:?}: V*(0.5) = {v:.6}, {listens} listens, {} vectors, {} sweeps",
            solution.alphas.len(),
            solution.sweeps
        );
        assert!(v > 5.0, "{name}: V*(0.5) = {v}");
        assert!((2..100).contains(&listens), "{name}: {listens} listens");
        assert_eq!(solution.action(p), OPEN_RIGHT, "{name}");
        optima.push(v);
    }
    assert!((8..=10).contains(&optima.len()));
    assert!(family().iter().any(|(_, t)| *t == Tiger::classic()));
    assert!(family().iter().any(|(_, t)| *t
        == Tiger {
            accuracy: 0.8,
            discount: 0.97,
            ..Tiger::classic()
        }));
}

#[test]
fn optimal_policy_simulates_to_the_exact_value() {
    // The same policy on both descriptions of the problem: the simulation runs the
    // generative model, the value comes from the matrices, so this checks `as_finite`
    // against `step`. It also checks that 2% of every optimum is well above the noise of
    // the evaluation the MCVI test uses.
    for (name, tiger) in family() {
        let solution = optimum(&tiger);
        let best = solution.value(0.5);
        let policy = Optimal {
            pomdp: tiger.as_finite(),
            solution,
        };
        let sim = evaluate(&tiger, &policy, EVAL_RUNS, EVAL_SEED, EVAL_STEPS).value;
        let sigma = sim.ci95 / 1.96;
        println!(
            "{name:<13} optimal policy simulated {:.3} ± {:.3}; exact {best:.3}; 2% = {:.1} σ",
            sim.mean,
            sim.ci95,
            0.02 * best / sigma
        );
        assert!(
            (sim.mean - best).abs() <= 4.0 * sigma,
            "{name}: {sim:?} vs {best}"
        );
        assert!(
            0.02 * best >= 3.5 * sigma,
            "{name}: 2% of {best} is within the noise"
        );
    }
}

#[test]
fn hand_written_policy_simulates_to_its_exact_value_and_never_beats_the_optimum() {
    for (name, tiger) in family() {
        let sim = evaluate(&tiger, &CountTwo, EVAL_RUNS, EVAL_SEED, EVAL_STEPS).value;
        let policy = CountTwo::exact_value(&tiger.as_finite());
        let best = optimum(&tiger).value(0.5);
        println!(
            "{name:<13} count-two simulated {:.3} ± {:.3}, exact {policy:.3}; optimum {best:.3}",
            sim.mean, sim.ci95
        );
        assert!(
            (sim.mean - policy).abs() <= 4.0 * sim.ci95 / 1.96,
            "{name}: simulated {sim:?} vs exact {policy}"
        );
        assert!(sim.mean - sim.ci95 <= best, "{name}: {sim:?} beats {best}");
        assert!(policy <= best + TOLERANCE, "{name}: {policy} beats {best}");
        if name == "classic" {
            // The classic optimum is known to be exactly this policy.
            assert!((policy - best).abs() <= TOLERANCE, "{policy} vs {best}");
        }
    }
}

/// Solves every variant with the defaults, stopped by the trial count only (no clock, so the
/// result is the same on any machine), and prints the table.
fn family_with_defaults() -> Vec<Report> {
    let params = SolverParams::default();
    let mut never_stop = |_: &Progress| Control::Continue;
    let reports: Vec<Report> = family()
        .into_iter()
        .map(|(name, tiger)| Report {
            name: Some(name),
            ..solve_and_compare(&tiger, &params, &mut never_stop)
        })
        .collect();
    println!("{}", Report::header());
    for r in &reports {
        println!("{}", r.row());
    }
    reports
}

/// The reported lower bound is an unbiased estimate with a 95% interval, so it lies above
/// the optimum by more than that half-width with probability 2.5% per variant, on one of
/// ten variants one time in five by chance alone; 2.576 standard errors (one-sided 99.5%
/// per variant) keep the family-wide chance of a false alarm at 5%.
const FAMILY_WIDE: f64 = 2.576 / 1.96;

#[test]
fn mcvi_with_defaults_bounds_every_tiger_optimum_reports_its_own_value_and_nears_it() {
    for r in family_with_defaults() {
        let name = r.name.as_deref().unwrap_or("?");
        // The upper bound is valid (up to its particles' sampling error, 1% here).
        assert!(
            r.upper_bound >= r.exact - 0.01 * r.exact.abs(),
            "{name}: upper bound {} below the optimum {}",
            r.upper_bound,
            r.exact
        );
        // The reported lower bound is the graph's value: it agrees with an independent
        // evaluation within their intervals, and does not exceed the optimum beyond them.
        assert!(
            (r.lower_bound - r.value).abs() <= r.lower_ci95 + r.ci95,
            "{name}: reported {} ± {} against simulated {} ± {}",
            r.lower_bound,
            r.lower_ci95,
            r.value,
            r.ci95
        );
        assert!(
            r.lower_bound <= r.exact + FAMILY_WIDE * r.lower_ci95,
            "{name}: reported {} ± {} above the optimum {}",
            r.lower_bound,
            r.lower_ci95,
            r.exact
        );
        assert!(
            r.ratio >= 0.98,
            "{name}: {:.4} of the optimum, expected at least 0.98",
            r.ratio
        );
        // The grid bound on the sampled model is within about 1% of the optimum: the final
        // gap is far inside the 25% of the value asked for, on every variant.
        let gap = r.upper_bound - r.lower_bound;
        assert!(
            gap <= 0.25 * r.value && r.upper_bound <= 1.02 * r.exact,
            "{name}: bounds [{}, {}] at value {}, optimum {}",
            r.lower_bound,
            r.upper_bound,
            r.value,
            r.exact
        );
    }
}

#[test]
fn a_noisy_tigers_solved_graph_listens_in_cycles_the_same_on_one_and_two_threads() {
    // The optimum listens until one side has been heard five times more than the other: an
    // acyclic graph can only unroll that count, a merged one returns to the node that
    // stands for it however the walk got there. Merges, Gauss–Seidel evaluation and exact
    // checks give the same graph whatever the thread count.
    let (_, tiger) = family()
        .into_iter()
        .find(|(name, _)| name == "noisy-deadly")
        .expect("the family has noisy-deadly");
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool")
            .install(|| {
                solve(&tiger, &SolverParams::default(), &mut |_: &Progress| {
                    Control::Continue
                })
            })
    };
    let (one, two) = (on(1), on(2));
    assert!(
        two.graph.oldest_first().is_none(),
        "no cycle: {:?}",
        two.graph
    );
    assert!(two.graph.validate(3).is_ok());
    assert_eq!(one.graph, two.graph);
    assert_eq!(one.progress, two.progress);
}

/// The fixed-grid bound (`px4_cas::pomdp::grid_bound`) on the explicit matrices: above the
/// exact optimum at every belief tried, and within 0.1% of it (the solver's bound differs
/// from it only by the sampled model's error).
#[test]
fn the_grid_bound_on_the_exact_model_is_above_and_near_every_optimum() {
    use px4_cas::pomdp::grid_bound::{GridBound, Row, Transition, MAX_SWEEPS};
    for (name, tiger) in family() {
        let finite = tiger.as_finite();
        let transitions: Vec<Vec<Transition>> = (0..2)
            .map(|s| {
                (0..3)
                    .map(|a| Transition {
                        reward: finite.reward[a][s],
                        next: (0..2)
                            .flat_map(|s2| (0..2).map(move |o| (s2, o)))
                            .map(|(s2, o)| {
                                (
                                    s2,
                                    o,
                                    finite.transition[a][s][s2] * finite.observation[a][s2][o],
                                )
                            })
                            .collect(),
                    })
                    .collect()
            })
            .collect();
        let rows: Vec<Row> = transitions
            .iter()
            .map(|t| Row::Live(t.iter().collect()))
            .collect();
        let grid = GridBound::new(&rows, 2, tiger.discount).expect("two states");
        println!("{name:<13} grid: {} sweeps", grid.sweeps);
        assert!(
            grid.sweeps < MAX_SWEEPS,
            "{name}: the sweeps did not converge"
        );
        let solution = optimum(&tiger);
        for p in [0.0, 0.1, 0.3, 0.5, 0.8, 0.97, 1.0] {
            let (upper, exact) = (grid.at(&[p, 1.0 - p]), solution.value(p));
            println!("{name:<13} at {p}: grid {upper:.4}, exact {exact:.4}");
            assert!(
                upper >= exact - 1e-6,
                "{name} at {p}: {upper} below {exact}"
            );
            assert!(
                upper <= exact + 1e-3 * exact.abs(),
                "{name} at {p}: {upper} above {exact}"
            );
        }
    }
}

/// Tiger whose walks may follow at most four edges of one observation in a row: its streaks
/// matter, so the solver keeps its rollouts instead of exact α-values — and its upper bound
/// is still the grid's, which the streak rule cannot change (it restricts graphs, not the
/// optimum).
struct Streaky(Tiger);

impl px4_cas::pomdp::Pomdp for Streaky {
    type State = model::Side;
    fn num_actions(&self) -> usize {
        self.0.num_actions()
    }
    fn num_observations(&self) -> usize {
        self.0.num_observations()
    }
    fn action_name(&self, a: usize) -> String {
        self.0.action_name(a)
    }
    fn observation_name(&self, o: usize) -> String {
        self.0.observation_name(o)
    }
    fn discount(&self) -> f64 {
        self.0.discount()
    }
    fn max_abs_reward(&self) -> f64 {
        self.0.max_abs_reward()
    }
    fn sample_initial_state(&self, rng: &mut px4_cas::pomdp::Rng) -> model::Side {
        self.0.sample_initial_state(rng)
    }
    fn step(
        &self,
        s: &model::Side,
        a: usize,
        rng: &mut px4_cas::pomdp::Rng,
    ) -> px4_cas::pomdp::Step<model::Side> {
        self.0.step(s, a, rng)
    }
    fn is_terminal(&self, s: &model::Side) -> bool {
        self.0.is_terminal(s)
    }
    fn upper_bound(&self, s: &model::Side) -> f64 {
        self.0.upper_bound(s)
    }
    fn default_action(&self, s: &model::Side) -> usize {
        self.0.default_action(s)
    }
    fn max_run(&self, _: usize) -> Option<usize> {
        Some(4)
    }
    fn num_states(&self) -> Option<usize> {
        self.0.num_states()
    }
    fn state_index(&self, s: &model::Side) -> usize {
        self.0.state_index(s)
    }
}

#[test]
fn a_finite_state_problem_off_the_alpha_path_is_bounded_by_the_grid_too() {
    use px4_cas::pomdp::Pomdp as _;
    let tiger = Tiger::classic();
    let exact = optimum(&tiger).value(0.5);
    let params = SolverParams {
        max_iterations: 2,
        initial_particles: 512,
        particles: 128,
        check_runs: 8_000,
        ..SolverParams::default()
    };
    let solution = solve(&Streaky(tiger), &params, &mut |_: &Progress| {
        Control::Continue
    });
    let upper = solution.progress.upper_bound;
    assert!(Streaky(tiger).max_run(0).is_some());
    // Without the grid this problem's bound is the per-state one, 10/(1 − 0.95) = 200.
    assert!(
        upper >= 0.99 * exact && upper <= 1.05 * exact,
        "upper bound {upper} against the optimum {exact}"
    );
}
