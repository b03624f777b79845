//! The decision core flies exactly what was evaluated: episodes driven through the shared
//! classifier → controller → guidance chain, one observation per step as the simulator and
//! the daemon will run it, give the same returns, bit for bit, as `policy eval`'s
//! simulation of the same controller on the same encounters.

use std::path::Path;
use std::sync::Arc;

use px4_cas::cas::classifier::{classify, Intruder, Own};
use px4_cas::cas::executor::McviExecutor;
use px4_cas::cas::guidance::Guidance;
use px4_cas::cas::{Avoidance, RuleBased};
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::encounter::{EncounterModel, EncounterState};
use px4_cas::pomdp::evaluate::{outcomes, Controller};
use px4_cas::pomdp::Pomdp;
use px4_cas::rng::{step_stream, stream, Purpose};
use rand::Rng as _;

const SEED: u64 = 77;

fn encounter(model: &EncounterModel, i: u64) -> (EncounterState, u64) {
    let s0 = model.sample_initial_state(&mut stream(SEED, Purpose::Evaluation, &[i, 0]));
    (s0, stream(SEED, Purpose::Evaluation, &[i, 1]).gen())
}

/// Flies one encounter through the decision core; returns the discounted return.
fn fly(
    model: &EncounterModel,
    controller: &mut dyn Avoidance,
    s0: EncounterState,
    base: u64,
) -> f64 {
    let guidance = Guidance::new(model.params());
    let sense = |s: &EncounterState| {
        classify(
            model.sensor(),
            &Own::flying(s.own, s.speed_mps),
            &[Intruder::flying(1, &s.intruder, s.speed_mps)],
        )
        .observation
    };
    let (mut s, mut observation, mut value, mut weight) = (s0, sense(&s0), 0.0, 1.0);
    for t in 0..=model.params().mission.max_steps as u64 {
        if model.is_terminal(&s) {
            break;
        }
        let turn = guidance.turn(&s.own, controller.decide(observation));
        let step = model.step(&s, turn.index(), &mut step_stream(base, t));
        assert_eq!(
            sense(&step.state),
            step.observation,
            "classifier and model agree"
        );
        let expected_own = guidance.setpoint(&s.own, px4_cas::cas::Command::Bank(turn));
        assert_eq!(
            step.state.own, expected_own,
            "guidance's setpoint is where the model flies"
        );
        value += weight * step.reward;
        weight *= model.discount();
        observation = sense(&step.state);
        s = step.state;
    }
    value
}

/// The returns `policy eval` simulates for `controller` on the first `n` encounters.
fn evaluated<C: Controller<EncounterModel>>(
    model: &EncounterModel,
    controller: &C,
    n: usize,
) -> Vec<f64> {
    outcomes(
        model,
        controller,
        n,
        SEED,
        model.params().mission.max_steps as usize + 1,
    )
    .iter()
    .map(|o| o.value)
    .collect()
}

#[test]
fn the_executor_flies_the_policy_exactly_as_it_was_evaluated() {
    let policy = Arc::new(
        EncounterPolicy::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/default.json"))
            .unwrap(),
    );
    let model = policy.model.clone();
    let expected = evaluated(&model, &policy.graph, 300);
    let mut engaged = 0;
    for i in 0..300 {
        let (s0, base) = encounter(&model, i);
        let mut executor = McviExecutor::new(policy.clone());
        let flown = fly(&model, &mut executor, s0, base);
        assert_eq!(flown, expected[i as usize], "encounter {i}");
        engaged += usize::from(executor.node().is_some());
    }
    assert!(engaged < 300, "some encounters end released");
}

#[test]
fn the_rule_based_controller_is_the_evaluated_one() {
    let model = EncounterModel::new(Default::default()).unwrap();
    let expected = evaluated(&model, &RuleBased, 300);
    for i in 0..300 {
        let (s0, base) = encounter(&model, i);
        assert_eq!(
            fly(&model, &mut RuleBased, s0, base),
            expected[i as usize],
            "encounter {i}"
        );
    }
}

#[test]
fn the_executor_enters_on_detection_follows_n_to_the_release_node_and_re_enters() {
    use px4_cas::encounter::geometry::Observation::{Left, None, Right};
    let policy = Arc::new(
        EncounterPolicy::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/default.json"))
            .unwrap(),
    );
    let entry = |o| match policy.graph.start() {
        px4_cas::pomdp::graph::Start::ByObservation(e) => {
            e[px4_cas::encounter::geometry::Observation::index(o)]
        }
        _ => panic!("encounter policies start by observation"),
    };
    let mut x = McviExecutor::new(policy.clone());
    assert_eq!(x.decide(None.index()), px4_cas::cas::Command::Release);
    assert_eq!(x.node(), Option::None);
    x.decide(Left.index());
    assert_eq!(x.node(), entry(Left));
    // N follows the node's N edge for at most max_unseen_steps; the next N releases.
    let max_unseen = policy.model.params().protocol.max_unseen_steps as usize;
    let mut unseen = 0;
    while let Some(id) = x.node() {
        let n_edge = policy.graph.node(id).unwrap().next[None.index()];
        let command = x.decide(None.index());
        unseen += 1;
        match x.node() {
            Some(next) => {
                assert!(unseen <= max_unseen, "{unseen} steps without a detection");
                assert_eq!(next, n_edge, "N follows the node's N edge");
            }
            Option::None => {
                assert!(n_edge == 0 || unseen == max_unseen + 1, "released early");
                assert_eq!(command, px4_cas::cas::Command::Release);
            }
        }
    }
    x.decide(Right.index());
    assert_eq!(
        x.node(),
        entry(Right),
        "re-detection re-enters at the entry"
    );
    x.reset();
    assert_eq!(x.node(), Option::None);
}
