//! Properties of the decision core that must hold for every input, checked on random
//! cases (proptest, fixed seed so a run is reproducible): PX4's frames convert to the
//! paper's and back without loss, the classifier depends only on where the aircraft are
//! relative to each other, and the executor never leaves the graph.

use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use px4_cas::cas::classifier::{classify, Intruder, Own};
use px4_cas::cas::executor::McviExecutor;
use px4_cas::cas::{Avoidance, Command};
use px4_cas::daemon::frames::{
    heading_from_course_cdeg, heading_from_yaw, project, reproject, yaw_from_heading,
    yaw_from_quaternion, LatLon, Px4Mode,
};
use px4_cas::encounter::geometry::{wrap_angle, Observation, Pose, Turn};
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::encounter::sensor::SensorModel;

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

/// The smallest difference between two angles, in radians.
fn angle_between(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

#[test]
fn headings_and_yaws_convert_back_and_forth() {
    runner(4000)
        .run(&(-20.0 * PI..20.0 * PI), |heading| {
            let back = heading_from_yaw(yaw_from_heading(heading));
            prop_assert!(angle_between(back, heading) < 1e-9);
            prop_assert!(back > -PI && back <= PI, "wrapped into (-pi, pi]");
            Ok(())
        })
        .unwrap();
    runner(4000)
        .run(&(0u16..36_000), |course_cdeg| {
            // An ADS-B course is a yaw in centidegrees: both roads give the same heading.
            let yaw = (f64::from(course_cdeg) / 100.0).to_radians();
            let via_course = heading_from_course_cdeg(course_cdeg);
            prop_assert!(angle_between(via_course, heading_from_yaw(yaw)) < 1e-12);
            Ok(())
        })
        .unwrap();
}

#[test]
fn the_yaw_of_an_attitude_quaternion_is_its_euler_yaw() {
    let tilt = -1.0..1.0f64; // up to 57 degrees of roll and pitch
    runner(4000)
        .run(&(tilt.clone(), tilt, -PI..PI), |(roll, pitch, yaw)| {
            // ZYX (yaw, pitch, roll) as PX4 composes its attitude.
            let (sr, cr) = (roll / 2.0).sin_cos();
            let (sp, cp) = (pitch / 2.0).sin_cos();
            let (sy, cy) = (yaw / 2.0).sin_cos();
            let q = [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ]
            .map(|c| c as f32);
            // f32 components: the yaw survives to about 1e-6 rad.
            prop_assert!(angle_between(yaw_from_quaternion(q), yaw) < 1e-5);
            Ok(())
        })
        .unwrap();
}

#[test]
fn local_metres_project_back_to_themselves() {
    let metres = -10_000.0..10_000.0f64;
    // Anywhere, and often next to the antimeridian, where longitudes wrap.
    let longitude = prop_oneof![-180.0..180.0f64, 179.8..180.0f64, -180.0..-179.8f64];
    let strategy = ((-80.0..80.0f64, longitude), metres.clone(), metres);
    runner(4000)
        .run(&strategy, |((lat_deg, lon_deg), east_m, north_m)| {
            let reference = LatLon { lat_deg, lon_deg };
            let point = reproject(reference, east_m, north_m);
            let (e, n) = project(reference, point);
            prop_assert!(
                (e - east_m).abs() < 1e-3 && (n - north_m).abs() < 1e-3,
                "({east_m}, {north_m}) came back as ({e}, {n})"
            );
            // MAVLink carries 1e-7 degree integers: a centimetre at most survives that.
            let (lat_e7, lon_e7) = point.to_e7();
            let wire = LatLon::from_e7(lat_e7, lon_e7);
            prop_assert!(wire.is_some(), "a reprojected point is a valid coordinate");
            let (e, n) = project(reference, wire.unwrap());
            prop_assert!((e - east_m).abs() < 0.02 && (n - north_m).abs() < 0.02);
            Ok(())
        })
        .unwrap();
}

#[test]
fn px4_custom_modes_encode_and_decode() {
    runner(2000)
        .run(&(0u8..=255, 0u8..=255), |(main, sub)| {
            let mode = Px4Mode::from_custom_mode(Px4Mode { main, sub }.custom_mode());
            prop_assert_eq!(mode.main, main);
            // The sub mode only exists in AUTO.
            prop_assert_eq!(mode.sub, if main == 4 { sub } else { 0 });
            prop_assert_eq!(Px4Mode::from_custom_mode(mode.custom_mode()), mode);
            Ok(())
        })
        .unwrap();
}

/// The informed sensor of the tests: eight sectors, bins [0, 4), [4, 7), [7, 10].
fn informed() -> SensorModel {
    informed_closing_within(f64::INFINITY, 0.0)
}

/// [`informed`] whose "closing" needs TCAS's modified tau within [`TAU_S`] (DMOD [`DMOD_M`]).
fn informed_tau() -> SensorModel {
    informed_closing_within(TAU_S, DMOD_M)
}
const TAU_S: f64 = 8.0;
const DMOD_M: f64 = 5.0;

fn informed_closing_within(closing_within_s: f64, closing_dmod_m: f64) -> SensorModel {
    SensorModel::Informed {
        range_m: RANGE_M,
        sectors: 8,
        bin_edges_m: vec![4.0, 7.0],
        altitude_edges_m: vec![],
        rate_edges_mps: vec![],
        closing_within_s,
        closing_dmod_m,
    }
}

/// Whether an intruder lies within `eps` of a boundary of the informed sensor (a sector's
/// edge, a bin edge, the range, a range rate of 0, or the edge of [`informed_tau`]'s tau).
fn near_informed_boundary(own: &Own, i: &Intruder, eps: f64) -> bool {
    let (xr, yr) = own.pose.body_frame(i.x_m, i.y_m);
    let d = xr.hypot(yr);
    let bearing = xr.atan2(yr).rem_euclid(2.0 * PI);
    let width = PI / 4.0;
    let to_edge = (bearing % width).min(width - bearing % width);
    let (dx, dy) = (i.x_m - own.pose.x_m, i.y_m - own.pose.y_m);
    let rate = dx * (i.vx_mps - own.vx_mps) + dy * (i.vy_mps - own.vy_mps);
    let tau_edge = d * d - DMOD_M * DMOD_M + TAU_S * rate;
    d * to_edge < eps
        || [4.0, 7.0, RANGE_M].iter().any(|e| (d - e).abs() < eps)
        || rate.abs() < eps
        || tau_edge.abs() < eps
}

#[test]
fn classification_is_invariant_under_moving_both_aircraft_together() {
    let coordinate = -50.0..50.0f64;
    let intruder = (-15.0..15.0f64, -15.0..15.0f64, -3.0..3.0f64, -3.0..3.0f64);
    let strategy = (
        (coordinate.clone(), coordinate.clone(), -PI..PI, 0.0..3.0f64),
        proptest::collection::vec(intruder, 1..4),
        (-PI..PI, coordinate.clone(), coordinate),
    );
    let sensors = [SensorModel::lrn(RANGE_M), informed(), informed_tau()];
    runner(4000)
        .run(&strategy, |((x, y, h, speed), offsets, (phi, dx, dy))| {
            let own = Own::flying(Pose::new(x, y, h), speed);
            let intruders: Vec<Intruder> = offsets
                .iter()
                .zip(1u32..)
                .map(|((ox, oy, vx_mps, vy_mps), id)| Intruder {
                    id,
                    x_m: x + ox,
                    y_m: y + oy,
                    vx_mps: *vx_mps,
                    vy_mps: *vy_mps,
                    z_m: 0.0,
                    vz_mps: 0.0,
                })
                .collect();
            prop_assume!(!intruders.iter().any(
                |i| near_boundary(&own.pose, i, 1e-6) || near_informed_boundary(&own, i, 1e-6)
            ));
            let (mx, my) = moved(x, y, phi, dx, dy);
            let own2 = Own::flying(Pose::new(mx, my, h + phi), speed);
            let intruders2: Vec<Intruder> = intruders
                .iter()
                .map(|i| {
                    let (ix, iy) = moved(i.x_m, i.y_m, phi, dx, dy);
                    let (vx, vy) = moved(i.vx_mps, i.vy_mps, phi, 0.0, 0.0);
                    Intruder {
                        x_m: ix,
                        y_m: iy,
                        vx_mps: vx,
                        vy_mps: vy,
                        ..*i
                    }
                })
                .collect();
            for sensor in &sensors {
                let a = classify(sensor, &own, &intruders);
                let b = classify(sensor, &own2, &intruders2);
                prop_assert_eq!(a.observation, b.observation);
                prop_assert_eq!(a.side, b.side);
                prop_assert_eq!(a.threat.map(|t| t.id), b.threat.map(|t| t.id));
                if let (Some(da), Some(db)) = (a.distance_m, b.distance_m) {
                    prop_assert!((da - db).abs() < 1e-9);
                }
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
        let max_unseen = policy.model.params().protocol.max_unseen_steps as usize;
        let observations = proptest::collection::vec(0..3usize, 1..300);
        runner(500)
            .run(&observations, |seq| {
                let mut x = McviExecutor::new(policy.clone());
                let mut unseen = 0;
                for o in seq {
                    let command = x.decide(o);
                    match x.node() {
                        None => prop_assert_eq!(command, Command::Release),
                        Some(id) => {
                            let node = policy.graph.node(id);
                            prop_assert!(node.is_some(), "{file}: node {id} is not in the graph");
                            let action = Turn::from_index(node.unwrap().action);
                            prop_assert_eq!(Some(command), action.map(Command::Bank));
                        }
                    }
                    unseen = if o == Observation::None.index() {
                        unseen + 1
                    } else {
                        0
                    };
                    if unseen > max_unseen {
                        prop_assert_eq!(x.node(), None, "{} N in a row release", unseen);
                    }
                }
                Ok(())
            })
            .unwrap();
    }
}
