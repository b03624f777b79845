//! `solve_from`: a solve that starts from a graph solved before returns that graph or one
//! better on the problem, and refuses a graph that does not fit the problem. Checked on the
//! classic Tiger problem (the example's own model file) with the default parameters,
//! stopped by the trial count, so the test is deterministic.

#[path = "../examples/tiger/exact.rs"]
#[allow(dead_code)]
mod exact;
#[path = "../examples/tiger/model.rs"]
#[allow(dead_code)]
mod model;

use px4_cas::pomdp::evaluate::{outcomes, paired_difference, Summary};
use px4_cas::pomdp::graph::{Node, PolicyGraph, Start, RELEASE};
use px4_cas::pomdp::mcvi::{solve, solve_from, Control, Progress, Solution, SolverParams};

use model::{Tiger, LISTEN};

const EVAL_RUNS: usize = 20_000;
const EVAL_SEED: u64 = 2026;
const EVAL_STEPS: usize = 400;

fn trials(n: usize) -> SolverParams {
    SolverParams {
        max_iterations: n,
        ..SolverParams::default()
    }
}

fn go_on(_: &Progress) -> Control {
    Control::Continue
}

fn warm(tiger: &Tiger, from: &PolicyGraph, n: usize) -> Solution {
    solve_from(tiger, &trials(n), from, &mut go_on).expect("the graph fits the problem")
}

#[test]
fn a_warm_solve_returns_its_start_or_a_better_graph() {
    let tiger = Tiger::classic();
    let weak = solve(&tiger, &trials(2), &mut go_on).graph;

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

    // Tiger's α-values need an acyclic graph: a listening loop is refused.
    let cycle = PolicyGraph::from_parts(
        2,
        vec![
            None,
            Some(Node {
                action: LISTEN,
                next: vec![1, 1],
            }),
        ],
        Start::Node(1),
    );
    assert!(refused(cycle).contains("cycle"));
}
