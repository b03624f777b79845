//! Properties of the decision core that must hold for every input, checked on random
//! cases (proptest, fixed seed so a run is reproducible): the classifier depends only on
//! where the aircraft are relative to each other, and the executor never leaves the graph.

use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use px4_cas::cas::classifier::{classify, Intruder};
use px4_cas::cas::executor::McviExecutor;
use px4_cas::cas::{Avoidance, Command};
use px4_cas::encounter::geometry::{Observation, Pose, Turn};
use px4_cas::encounter::policy::EncounterPolicy;

const RANGE_M: f64 = 10.0;

/// A runner with a fixed seed: the same cases on every run and machine.
fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    )
}

/// Moves a point by rotating the whole plane by `phi` about the origin, then translating.
fn moved(x: f64, y: f64, phi: f64, dx: f64, dy: f64) -> (f64, f64) {
    let (s, c) = phi.sin_cos();
    (c * x - s * y + dx, s * x + c * y + dy)
}

/// Whether an intruder lies within `eps` of a boundary of the sensor (y′ = 0, x′ = 0,
/// d = r), where rounding may legitimately flip the answer.
fn near_boundary(own: &Pose, i: &Intruder, eps: f64) -> bool {
    let (xr, yr) = own.body_frame(i.x_m, i.y_m);
    yr.abs() < eps || xr.abs() < eps || (xr.hypot(yr) - RANGE_M).abs() < eps
}

#[test]
fn classification_is_invariant_under_moving_both_aircraft_together() {
    let coordinate = -50.0..50.0f64;
    let intruder = (-15.0..15.0f64, -15.0..15.0f64);
    let strategy = (
        (coordinate.clone(), coordinate.clone(), -PI..PI),
        proptest::collection::vec(intruder, 1..4),
        (-PI..PI, coordinate.clone(), coordinate),
    );
    runner(4000)
        .run(&strategy, |((x, y, h), offsets, (phi, dx, dy))| {
            let own = Pose::new(x, y, h);
            let intruders: Vec<Intruder> = offsets
                .iter()
                .zip(1u32..)
                .map(|((ox, oy), id)| Intruder {
                    id,
                    x_m: x + ox,
                    y_m: y + oy,
                })
                .collect();
            prop_assume!(!intruders.iter().any(|i| near_boundary(&own, i, 1e-6)));
            let (mx, my) = moved(x, y, phi, dx, dy);
            let own2 = Pose::new(mx, my, h + phi);
            let intruders2: Vec<Intruder> = intruders
                .iter()
                .map(|i| {
                    let (ix, iy) = moved(i.x_m, i.y_m, phi, dx, dy);
                    Intruder {
                        x_m: ix,
                        y_m: iy,
                        ..*i
                    }
                })
                .collect();
            let a = classify(&own, &intruders, RANGE_M);
            let b = classify(&own2, &intruders2, RANGE_M);
            prop_assert_eq!(a.observation, b.observation);
            prop_assert_eq!(a.threat.map(|t| t.id), b.threat.map(|t| t.id));
            if let (Some(da), Some(db)) = (a.distance_m, b.distance_m) {
                prop_assert!((da - db).abs() < 1e-9);
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn the_executor_never_leaves_a_valid_node() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for file in ["policies/default.json", "policies/flight.json"] {
        let policy = Arc::new(EncounterPolicy::load(&root.join(file)).unwrap());
        let observations = proptest::collection::vec(0..3usize, 1..300);
        runner(500)
            .run(&observations, |seq| {
                let mut x = McviExecutor::new(policy.clone());
                for o in seq {
                    let command = x.decide(Observation::from_index(o).unwrap());
                    match x.node() {
                        None => prop_assert_eq!(command, Command::Release),
                        Some(id) => {
                            let node = policy.graph.node(id);
                            prop_assert!(node.is_some(), "{file}: node {id} is not in the graph");
                            let action = Turn::from_index(node.unwrap().action);
                            prop_assert_eq!(Some(command), action.map(Command::Bank));
                        }
                    }
                    if o == Observation::None.index() {
                        prop_assert_eq!(x.node(), None, "N releases");
                    }
                }
                Ok(())
            })
            .unwrap();
    }
}
