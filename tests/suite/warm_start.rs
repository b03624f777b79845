//! `solve_from`: a solve that starts from a graph solved before returns that graph or one
//! better on the problem, starts from a graph with cycles, and refuses a graph that does not
//! fit the problem. Checked on Tiger (the example's own model file) with the default
//! parameters, stopped by the trial count, so the test is deterministic.

use crate::tiger::model;

use px4_cas::pomdp::evaluate::{outcomes, paired_difference, Summary};
use px4_cas::pomdp::graph::{Node, NodeId, PolicyGraph, Start, RELEASE};
use px4_cas::pomdp::mcvi::{solve, solve_from, Control, Progress, Solution, SolverParams};

use model::{family, Tiger, LISTEN, OPEN_LEFT, OPEN_RIGHT};

const EVAL_RUNS: usize = 20_000;
const EVAL_SEED: u64 = 2026;
const EVAL_STEPS: usize = 400;

fn trials(n: usize) -> SolverParams {
    SolverParams {
        max_iterations: n,
        ..SolverParams::default()
    }
}

/// A Tiger variant that one trial solves poorly (about half its optimum), so a warm start
/// has room to improve.
fn patient() -> Tiger {
    family()
        .into_iter()
        .find(|(name, _)| name == "patient")
        .expect("the family has a patient variant")
        .1
}

fn go_on(_: &Progress) -> Control {
    Control::Continue
}

fn warm(tiger: &Tiger, from: &PolicyGraph, n: usize) -> Solution {
    solve_from(tiger, &trials(n), from, &mut go_on).expect("the graph fits the problem")
}

#[test]
fn a_warm_solve_returns_its_start_or_a_better_graph() {
    let tiger = patient();
    let weak = solve(&tiger, &trials(1), &mut go_on).graph;

    // No trials: the warm start itself, node for node.
    let same = warm(&tiger, &weak, 0);
    assert_eq!(same.graph, weak);

    // Trials from it: at least as good on independent episodes, and here clearly better.
    let better = warm(&tiger, &weak, 40);
    let on = |g: &PolicyGraph| outcomes(&tiger, g, EVAL_RUNS, EVAL_SEED, EVAL_STEPS);
    let (w, b) = (on(&weak), on(&better.graph));
    let d = paired_difference(&b, &w);
    assert!(
        d.mean - d.ci95 > 0.0,
        "warm-started graph − its start: {:.3} ± {:.3} (start {:.3}, after {:.3})",
        d.mean,
        d.ci95,
        Summary::of(&w).value.mean,
        Summary::of(&b).value.mean
    );

    // Deterministic: the same start, parameters and seed give the same graph.
    assert_eq!(warm(&tiger, &weak, 40).graph, better.graph);
}

#[test]
fn a_warm_start_that_does_not_fit_is_refused_with_the_reason() {
    let tiger = Tiger::classic();
    let listen = |observations: usize| Node {
        action: LISTEN,
        next: vec![RELEASE; observations],
    };
    let refused = |g: PolicyGraph| match solve_from(&tiger, &trials(1), &g, &mut go_on) {
        Ok(_) => panic!("a graph that does not fit was accepted"),
        Err(e) => e,
    };

    let three_observations =
        PolicyGraph::from_parts(3, vec![None, Some(listen(3))], Start::Node(1));
    assert!(refused(three_observations).contains("3 observations, the problem 2"));

    let dangling = PolicyGraph::from_parts(
        2,
        vec![
            None,
            Some(Node {
                action: LISTEN,
                next: vec![RELEASE, 7],
            }),
        ],
        Start::Node(1),
    );
    assert!(refused(dangling).contains("not a valid graph"));

    let by_observation = PolicyGraph::from_parts(
        2,
        vec![None, Some(listen(2))],
        Start::ByObservation(vec![Some(1), None]),
    );
    assert!(refused(by_observation).contains("one start node"));
}

#[test]
fn a_warm_start_with_cycles_is_evaluated_and_improved() {
    // "Listen until one side has been heard twice more than the other, open the other
    // door, start over", written with its cycles: worth about 3.6 on patient Tiger.
    let tiger = patient();
    let node = |action, next: [NodeId; 2]| {
        Some(Node {
            action,
            next: next.to_vec(),
        })
    };
    let count_two = PolicyGraph::from_parts(
        2,
        vec![
            None,
            node(LISTEN, [2, 3]),
            node(LISTEN, [4, 1]),
            node(LISTEN, [1, 5]),
            node(OPEN_RIGHT, [1, 1]),
            node(OPEN_LEFT, [1, 1]),
        ],
        Start::Node(1),
    );
    let on = |g: &PolicyGraph| outcomes(&tiger, g, EVAL_RUNS, EVAL_SEED, EVAL_STEPS);
    let start = Summary::of(&on(&count_two)).value;

    let same = warm(&tiger, &count_two, 0);
    assert_eq!(same.graph, count_two);
    let reported = same.progress.lower_bound;
    assert!(
        (reported - start.mean).abs() <= same.progress.lower_ci95 + start.ci95,
        "count-two reported at {reported}, simulated {} ± {}",
        start.mean,
        start.ci95
    );
    let better = Summary::of(&on(&warm(&tiger, &count_two, 40).graph)).value;
    assert!(
        better.mean - better.ci95 > start.mean + start.ci95,
        "40 trials from count-two: {} ± {} (count-two {} ± {})",
        better.mean,
        better.ci95,
        start.mean,
        start.ci95
    );
}
