//! The daemon, the bench vehicle and the injector wired together in memory, all three
//! sans-IO cores on one simulated clock: a whole flight in a fraction of a second,
//! deterministic, with every message delayed by a fixed link latency. It pins timings the
//! real-time tests can only hit by chance: where the vehicle's HEARTBEAT falls against the
//! daemon's decision tick, and where the encounter falls in the daemon's decision period.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use px4_cas::bench::analysis::analyze;
use px4_cas::bench::injector::{Injector, InjectorParams};
use px4_cas::bench::vehicle::{BenchVehicle, Faults, Link, VehicleParams};
use px4_cas::daemon::frames::Px4Mode;
use px4_cas::daemon::{Daemon, DaemonConfig, Dest, Outputs, Sender};
use px4_cas::encounter::params::ModelParams;
use px4_cas::sim::campaign::campaign_encounter;
use px4_cas::sim::scenario::Scenario;

const STEP_S: f64 = 0.0005;
const LATENCY_S: f64 = 0.001;
const PX4: Sender = Sender {
    system_id: 1,
    component_id: 1,
};
const DAEMON: Sender = Sender {
    system_id: 1,
    component_id: 191,
};
const GCS: Sender = Sender {
    system_id: 255,
    component_id: 190,
};

#[derive(Clone, Copy, PartialEq)]
enum To {
    Daemon,
    VehicleOnboard,
    VehicleGcs,
    Injector,
}

struct Flight {
    notices: Vec<String>,
    modes: Vec<String>,
    reached: bool,
    /// The daemon's recorder log, as the file would hold it.
    log: String,
    /// Every setpoint's LOCAL_NED z (down), as the vehicle received them.
    setpoint_down_m: Vec<f64>,
    /// The vehicle's height above home at the end, m.
    final_up_m: f64,
}

/// One in-memory flight: the daemon's configuration (a file under config/), the
/// injector's encounter, the vehicle's parameters, and when it boots after the daemon.
struct Spec {
    config: &'static str,
    scenario: Scenario,
    seed: u64,
    vehicle: VehicleParams,
    vehicle_boot_s: f64,
}

/// Flies the opposite encounter with the L/R/N flight policy's configuration (whose
/// horizontal-only avoidance the decision phase moves most); the vehicle boots
/// `vehicle_boot_s` after the daemon and starts its mission `mission_start_s` after boot.
fn fly(vehicle_boot_s: f64, mission_start_s: f64) -> Flight {
    fly_spec(&Spec {
        config: "config/px4-cas-flight.toml",
        scenario: Scenario::Opposite,
        seed: 2026,
        vehicle: VehicleParams {
            mission_start_s: Some(mission_start_s),
            ..VehicleParams::default()
        },
        vehicle_boot_s,
    })
}

fn fly_spec(spec: &Spec) -> Flight {
    let vehicle_boot_s = spec.vehicle_boot_s;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = DaemonConfig::load(&root.join(spec.config)).unwrap();
    let config = DaemonConfig {
        policy: px4_cas::daemon::config::Policy {
            file: root.join(&config.policy.file),
            model: root.join(&config.policy.model),
            ..config.policy.clone()
        },
        ..config
    };
    let (policy, _) = config.load_policy().unwrap();
    let mut daemon = Daemon::new(&config, Arc::new(policy));
    let mut vehicle = BenchVehicle::new(spec.vehicle.clone());
    let mut injector = Injector::new(InjectorParams {
        scenario: spec.scenario,
        seed: spec.seed,
        model: ModelParams::default(),
        rate_hz: 2.0,
        duration_s: 60.0,
        report_link: 0,
        flood_per_s: 0.0,
        broadcast: Default::default(),
    });
    let mut queue: VecDeque<(f64, To, Sender, MavMessage)> = VecDeque::new();
    let mut out = Outputs::default();
    let mut notices = vec![];
    let mut setpoint_down_m = vec![];
    let mut log = String::new();
    let (mut vehicle_out, mut injector_out) = (vec![], vec![]);
    let since = |t: f64, t0: f64| Duration::from_secs_f64((t - t0).max(0.0));
    let mut k = 0u64;
    loop {
        let t = k as f64 * STEP_S;
        if t > 60.0 || vehicle.done() {
            break;
        }
        while queue.front().is_some_and(|(at, ..)| *at <= t) {
            let (_, to, from, m) = queue.pop_front().unwrap();
            match to {
                To::Daemon => daemon.handle(since(t, 0.0), from, &m, &mut out),
                To::VehicleOnboard | To::VehicleGcs if t >= vehicle_boot_s => {
                    let link = if to == To::VehicleGcs {
                        Link::Gcs
                    } else {
                        Link::Onboard
                    };
                    vehicle.handle(since(t, vehicle_boot_s), link, from, &m, &mut vehicle_out)
                }
                To::Injector => injector.handle(since(t, vehicle_boot_s), from, &m),
                _ => {}
            }
        }
        // The shells' poll periods: daemon 20 ms, vehicle 5 ms, injector 10 ms.
        if k.is_multiple_of(40) {
            daemon.poll(since(t, 0.0), &mut out);
        }
        if t >= vehicle_boot_s && k.is_multiple_of(10) {
            vehicle.poll(since(t, vehicle_boot_s), &mut vehicle_out);
        }
        if k.is_multiple_of(20) {
            injector.poll(since(t, vehicle_boot_s), &mut injector_out);
        }
        let at = t + LATENCY_S;
        for o in out.messages.drain(..) {
            if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) = &o.message {
                setpoint_down_m.push(f64::from(s.z));
            }
            if o.to == Dest::Autopilot || o.to == Dest::All {
                queue.push_back((at, To::VehicleOnboard, DAEMON, o.message));
            }
        }
        notices.extend(out.notices.drain(..).map(|n| n.text));
        for r in out.records.drain(..) {
            log += &serde_json::to_string(&r).unwrap();
            log.push('\n');
        }
        for (link, m) in vehicle_out.drain(..) {
            let to = if link == Link::Gcs {
                To::Injector
            } else {
                To::Daemon
            };
            queue.push_back((at, to, PX4, m));
        }
        for (_, m) in injector_out.drain(..) {
            queue.push_back((at, To::VehicleGcs, GCS, m));
        }
        k += 1;
    }
    let report = vehicle.report();
    Flight {
        notices,
        modes: report.modes.iter().map(|m| m.mode.clone()).collect(),
        reached: report.reached_s.is_some(),
        log,
        setpoint_down_m,
        final_up_m: report.final_up_m,
    }
}

#[test]
fn a_commanded_release_is_not_taken_for_a_pilot_when_the_heartbeat_comes_late() {
    // The vehicle's HEARTBEAT leaves 0.5 ms after each daemon tick: the one after a release
    // still shows OFFBOARD, the next one (showing AUTO.MISSION) reaches the daemon just
    // after the tick at which the intruder is seen again.
    for mission_start_s in [3.4, 3.3, 3.5] {
        let f = fly(0.0005, mission_start_s);
        assert!(
            !f.notices.iter().any(|n| n.contains("pilot took over")),
            "mission start {mission_start_s}: {:#?}",
            f.notices
        );
        assert!(f.reached, "{:?}", f.modes);
        assert!(f.modes.iter().any(|m| m == "OFFBOARD"), "{:?}", f.modes);
        assert_eq!(
            f.modes.last().map(String::as_str),
            Some(Px4Mode::MISSION.name().as_str())
        );
    }
}

/// The demo's phase (`px4-cas demo --phase-s`): where in the daemon's decision period the
/// mission starts. Here the vehicle boots half a period after the daemon.
fn demo_phase(mission_start_s: f64) -> f64 {
    (mission_start_s + 0.5).rem_euclid(1.0)
}

#[test]
fn the_opposite_encounter_over_the_decision_phase() {
    let mut table = String::new();
    let mut too_close = vec![];
    for i in 0..20 {
        let mission_start_s = 3.0 + f64::from(i) * 0.05;
        let phase = demo_phase(mission_start_s);
        let f = fly(0.5, mission_start_s);
        let a = analyze(&f.log, &ModelParams::default()).unwrap();
        let m = a.metrics;
        table += &format!(
            "| {phase:.2} | {:.2} | {} | {} | {:.2} | {:.2} |\n",
            m.min_dis_m,
            if m.nmac { "yes" } else { "no" },
            m.act_num,
            m.max_dvt_dis_m,
            m.inc_flt_dis_m
        );
        assert!(f.reached && a.reached, "phase {phase:.2}: {:?}", f.modes);
        assert!(
            !f.notices.iter().any(|n| n.contains("hands off")),
            "phase {phase:.2}: {:#?}",
            f.notices
        );
        // Clear at every phase: a first detection does not wait for the decision clock and
        // the steps chain into one path (docs/bench.md, "decision phase").
        if m.nmac || m.min_dis_m < 3.0 {
            too_close.push(phase);
        }
    }
    eprintln!(
        "| phase (s) | minDis (m) | NMAC | actNum | maxDvtDis (m) | incFltDis (m) |\n{table}"
    );
    assert!(
        too_close.is_empty(),
        "closer than 3 m at phases {too_close:?}\n{table}"
    );
}

/// The shipped 3-D model: its cylinder judges the flights' NMACs.
fn model_3d() -> ModelParams {
    ModelParams::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config/model-3d.toml")).unwrap()
}

/// The shipped configuration (the 3-D policy) flying `scenario` for `seed` on the default
/// bench vehicle.
fn fly_3d(scenario: Scenario, seed: u64, vehicle: VehicleParams) -> Flight {
    fly_spec(&Spec {
        config: "config/px4-cas.toml",
        scenario,
        seed,
        vehicle,
        vehicle_boot_s: 0.5,
    })
}

#[test]
fn the_3d_policy_flies_the_bench_encounters_and_hands_back_on_the_missions_altitude() {
    let model = model_3d();
    let tolerance_m = model.vertical.unwrap().altitude_tolerance_m;
    let mut table = String::new();
    let mut failures = vec![];
    for (scenario, seed) in [
        (Scenario::Opposite, 2026),
        (Scenario::HeadOn, 2026),
        (Scenario::Crossing, 2026),
        (Scenario::Random, 2026),
        (Scenario::AltitudeOffset, 2026),
    ] {
        let f = fly_3d(scenario, seed, VehicleParams::default());
        let a = analyze(&f.log, &model).unwrap();
        let m = &a.metrics;
        let off_m = a.hand_back_off_altitude_m.unwrap_or(0.0);
        table += &format!(
            "| {} | {:.2} | {} | {} | {:.1} | {off_m:.2} |\n",
            scenario.name(),
            m.min_dis_m,
            if m.nmac { "yes" } else { "no" },
            m.engagements,
            m.altitude_change_m,
        );
        // Handed back within the model's tolerance (a quarter metre more: PX4 confirms the
        // mode up to a second later, the vehicle still moving).
        let back = f.modes.last().map(String::as_str) == Some(Px4Mode::MISSION.name().as_str());
        if m.nmac || !f.reached || !a.reached || !back || off_m > tolerance_m + 0.25 {
            failures.push(format!("{}: {:?}", scenario.name(), f.modes));
        }
    }
    eprintln!("| scenario | minDis (m) | NMAC | engagements | altChange (m) | hand-back off (m) |\n{table}");
    assert!(failures.is_empty(), "{failures:#?}\n{table}");
}

#[test]
fn at_the_floor_an_intruder_descending_from_above_is_not_escaped_below_it() {
    // The mission flown at the floor (5 m above home, [floor] min_height_m): against
    // climbing-through intruders that start above and descend through our altitude (the
    // first three such encounters among seeds 1–40), the daemon never commands a descent.
    let model = model_3d();
    let seeds: Vec<u64> = (1..=40)
        .filter(|&seed| {
            let start = campaign_encounter(&model, Scenario::ClimbingThrough, seed, 0).intruders[0];
            start.z_m > 1.0 && start.vz_mps < -0.3
        })
        .take(3)
        .collect();
    assert_eq!(seeds.len(), 3, "{seeds:?}");
    for seed in seeds {
        let f = fly_3d(
            Scenario::ClimbingThrough,
            seed,
            VehicleParams {
                flight_up_m: 5.0,
                ..VehicleParams::default()
            },
        );
        let lowest_up_m = f
            .setpoint_down_m
            .iter()
            .map(|z| -z)
            .fold(f64::INFINITY, f64::min);
        assert!(
            lowest_up_m >= 5.0 - 1e-3,
            "seed {seed}: commanded {lowest_up_m:.3} m above home, under the floor"
        );
        let a = analyze(&f.log, &model).unwrap();
        eprintln!(
            "seed {seed}: lowest setpoint {lowest_up_m:.2} m, minDis {:.2} m, NMAC {}, said {:?}",
            a.metrics.min_dis_m,
            a.metrics.nmac,
            f.notices
                .iter()
                .filter(|n| n.contains("floor") || n.contains("climbing"))
                .collect::<Vec<_>>()
        );
        assert!(f.reached, "seed {seed}: {:?}", f.modes);
    }
}

#[test]
fn faults_mid_manoeuvre_with_the_3d_policy_end_safely() {
    // The opposite encounter, each fault 1 s after the vehicle first enters OFFBOARD (the
    // 3-D policy then climbing or descending): what the daemon says, the mode the vehicle
    // ends in, where it ends (reached, or its height above home), never a setpoint under
    // the floor, and no NMAC (by the model's cylinder) — but where the pilot took over: the
    // daemon then keeps its hands off, and the pilot hovering in the intruder's path (the
    // bench's POSCTL holds still) is met 1 m under its altitude, an NMAC the daemon may not
    // prevent.
    let model = model_3d();
    let cases: [(&str, Faults, &str, &str); 4] = [
        (
            "telemetry stops",
            Faults {
                telemetry_loss_after_s: Some(1.0),
                ..Faults::default()
            },
            "watchdog: telemetry stale",
            "AUTO.MISSION",
        ),
        (
            "pilot takes over",
            Faults {
                pilot_takeover_after_s: Some(1.0),
                ..Faults::default()
            },
            "pilot took over",
            "POSCTL",
        ),
        (
            "OFFBOARD refused",
            Faults {
                refuse_offboard: true,
                ..Faults::default()
            },
            "OFFBOARD refused: holding in AUTO.LOITER",
            "AUTO.MISSION",
        ),
        (
            "telemetry gap of 2 s",
            Faults {
                telemetry_loss_after_s: Some(1.0),
                telemetry_gap_s: Some(2.0),
                ..Faults::default()
            },
            "watchdog: telemetry stale",
            "AUTO.MISSION",
        ),
    ];
    let mut failures = vec![];
    for (name, faults, said, ends_in) in cases {
        let vehicle = VehicleParams {
            faults,
            ..VehicleParams::default()
        };
        let f = fly_3d(Scenario::Opposite, 2026, vehicle);
        let a = analyze(&f.log, &model).unwrap();
        let lowest_up_m = f
            .setpoint_down_m
            .iter()
            .map(|z| -z)
            .fold(f64::INFINITY, f64::min);
        let ended = f.modes.last().cloned().unwrap_or_default();
        eprintln!(
            "{name}: ended {ended}, reached {}, final {:.2} m above home, lowest setpoint {lowest_up_m:.2} m, minDis {:.2} m, NMAC {}",
            f.reached, f.final_up_m, a.metrics.min_dis_m, a.metrics.nmac
        );
        let ok = f.notices.iter().any(|n| n.contains(said))
            && ended == ends_in
            && lowest_up_m >= 5.0 - 1e-3
            && (!a.metrics.nmac || ends_in == "POSCTL")
            && (ends_in != "AUTO.MISSION" || (f.reached && (f.final_up_m - 10.0).abs() < 0.1))
            // A pilot's POSCTL holds its altitude: the vehicle does not come down.
            && f.final_up_m > 4.0;
        if !ok {
            failures.push(format!("{name}: {:?} {:#?}", f.modes, f.notices));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
