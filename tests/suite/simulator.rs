//! The simulator's contract: it flies the model the policy was solved on, pairs its
//! controllers on the same intruders, reports the paper's experiments beside the paper's
//! numbers, and gives the same campaign results on any number of threads.

use std::path::Path;
use std::process::Output;
use std::sync::Arc;

use px4_cas::encounter::params::IntruderBehaviour;
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::sim::flight::{ControllerKind, Simulator, VehicleModel};
use px4_cas::sim::params::SimParams;
use px4_cas::sim::scenario::Scenario;

use crate::common;
use common::{px4_cas, words};

fn repo(path: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn simulator(vehicle: VehicleModel) -> Simulator {
    let policy = Arc::new(EncounterPolicy::load(&repo("policies/default.json")).unwrap());
    let text = std::fs::read_to_string(repo("config/sim.toml")).unwrap();
    let params: SimParams = toml::from_str(&text).unwrap();
    Simulator::new(policy.model.clone(), params, vehicle, Some(policy))
}

fn json(o: &Output) -> serde_json::Value {
    assert!(
        o.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("stdout is one JSON document")
}

#[test]
fn unequipped_opposite_flight_is_the_hand_worked_head_on_collision() {
    let sim = simulator(VehicleModel::Ideal);
    let f = sim
        .encounter(Scenario::Opposite, 1, 0, ControllerKind::Unequipped, true)
        .unwrap();
    let m = f.metrics;
    // Both fly 1 m/s along x = 0 from 30 m apart: they meet at y = 15 after 15 s.
    assert_eq!(m.min_dis_m, 0.0);
    assert!(m.nmac);
    assert_eq!(m.act_num, 0);
    assert!(m.max_dvt_dis_m < 1e-9, "cos(π/2) is not quite 0");
    assert!(m.inc_flt_dis_m.abs() < 1e-9);
    assert_eq!(
        m.time_s,
        Some(28.0),
        "28 steps reach the 2 m arrival radius"
    );
    let trace = f.trace.unwrap();
    assert_eq!(trace.own.len(), 29);
    let (x, y) = trace.intruders[0][15];
    assert!(x.abs() < 1e-9 && (y - 15.0).abs() < 1e-9);
}

#[test]
fn every_controller_meets_the_same_random_intruder() {
    for vehicle in VehicleModel::ALL {
        let sim = simulator(vehicle);
        for i in 0..20 {
            let tracks: Vec<Vec<(f64, f64)>> = ControllerKind::ALL
                .iter()
                .map(|c| {
                    let f = sim.encounter(Scenario::Random, 7, i, *c, true).unwrap();
                    f.trace.unwrap().intruders[0].clone()
                })
                .collect();
            let shortest = tracks.iter().map(Vec::len).min().unwrap();
            assert!(shortest > 10);
            for t in &tracks[1..] {
                assert_eq!(
                    &t[..shortest],
                    &tracks[0][..shortest],
                    "{vehicle} encounter {i}"
                );
            }
        }
    }
}

#[test]
fn the_multicopter_flies_the_mission_close_to_the_ideal_step() {
    let ideal = simulator(VehicleModel::Ideal);
    let mc = simulator(VehicleModel::Multicopter);
    let far_away = |sim: &Simulator| {
        sim.encounter(
            Scenario::Overtaking,
            3,
            0,
            ControllerKind::Unequipped,
            false,
        )
        .unwrap()
        .metrics
    };
    let (a, b) = (far_away(&ideal), far_away(&mc));
    // Cruising North at 1 m/s from the start, the point mass needs no correction.
    assert!(b.max_dvt_dis_m < 1e-9 && b.inc_flt_dis_m.abs() < 1e-9);
    let (ta, tb) = (a.time_s.unwrap(), b.time_s.unwrap());
    assert!((ta - tb).abs() <= 1.0, "ideal {ta} s, multicopter {tb} s");
    // Avoiding the opposite intruder, the rule-based controller still keeps clear of it on
    // the multicopter, with a smaller detour: the point mass cuts the discrete path's corners.
    let avoid = |sim: &Simulator| {
        sim.encounter(Scenario::Opposite, 1, 0, ControllerKind::RuleBased, false)
            .unwrap()
            .metrics
    };
    let (a, b) = (avoid(&ideal), avoid(&mc));
    assert!(!a.nmac && !b.nmac, "{a:?} vs {b:?}");
    assert!(
        b.act_num >= 1 && b.max_dvt_dis_m > 1.0,
        "it did avoid: {b:?}"
    );
    assert!(b.max_dvt_dis_m < a.max_dvt_dis_m, "{a:?} vs {b:?}");
}

#[test]
fn the_executor_follows_the_graph_and_restarts_after_a_terminal_node() {
    use px4_cas::cas::executor::McviExecutor;
    use px4_cas::cas::{Avoidance, Command as Cmd};
    use px4_cas::encounter::geometry::{Observation, Turn};
    use px4_cas::pomdp::graph::Start;
    let policy = Arc::new(EncounterPolicy::load(&repo("policies/default.json")).unwrap());
    let g = &policy.graph;
    let Start::ByObservation(entries) = g.start() else {
        panic!("encounter policies start by observation")
    };
    let entry = entries[Observation::Left.index()].unwrap();
    // Depth-first from the L entry, along detections only, to an edge into the terminal.
    let mut path = vec![(entry, Vec::<Observation>::new())];
    let mut to_terminal = None;
    while let Some((id, seen)) = path.pop() {
        let node = g.node(id).unwrap();
        if let Some(o) = [Observation::Left, Observation::Right]
            .into_iter()
            .find(|o| node.next[o.index()] == 0)
        {
            to_terminal = Some([seen.clone(), vec![o]].concat());
            break;
        }
        if seen.len() < 12 {
            for o in [Observation::Left, Observation::Right] {
                path.push((node.next[o.index()], [seen.clone(), vec![o]].concat()));
            }
        }
    }
    let to_terminal = to_terminal.expect("the graph ends somewhere along detections");
    let mut x = McviExecutor::new(policy.clone());
    let mut expected = entry;
    let bank = |id| Cmd::Bank(Turn::from_index(g.node(id).unwrap().action).unwrap());
    assert_eq!(
        x.decide(Observation::Left.index()),
        bank(entry),
        "starts at the entry"
    );
    for (k, o) in to_terminal.iter().enumerate() {
        let command = x.decide(o.index());
        if k + 1 == to_terminal.len() {
            assert_eq!(command, Cmd::Release, "the terminal node releases");
            assert_eq!(x.node(), None);
        } else {
            expected = g.node(expected).unwrap().next[o.index()];
            assert_eq!(
                (x.node(), command),
                (Some(expected), bank(expected)),
                "follows the edge"
            );
        }
    }
    assert_eq!(
        x.decide(Observation::Left.index()),
        bank(entry),
        "a detection after release restarts at the entry"
    );
    assert_eq!(x.node(), Some(entry));
}

#[test]
fn sim_paper_reports_both_experiments_beside_the_papers_tables() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let r = json(&px4_cas(&["sim", "paper", "--out", out, "--json"]));
    let experiments = r["experiments"].as_array().unwrap();
    assert_eq!(experiments.len(), 2);
    for (e, runs) in experiments.iter().zip([1, 50]) {
        let controllers = e["controllers"].as_array().unwrap();
        let names: Vec<&str> = controllers
            .iter()
            .map(|c| c["controller"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["rule-based", "mcvi"]);
        for c in controllers {
            assert_eq!(c["runs"], runs);
            assert!(c["nmac"].as_u64().is_some());
            let metrics: Vec<&str> = c["metrics"]
                .as_array()
                .unwrap()
                .iter()
                .map(|m| m["metric"].as_str().unwrap())
                .collect();
            assert_eq!(metrics, ["actNum", "minDis", "maxDvtDis", "incFltDis"]);
            for m in c["metrics"].as_array().unwrap() {
                assert!(m["mean"].is_f64() && m["median"].is_f64() && m["paper_mean"].is_f64());
            }
        }
    }
    assert_eq!(
        experiments[0]["controllers"][0]["metrics"][3]["paper_mean"],
        14.83
    );
    assert_eq!(
        experiments[1]["controllers"][1]["metrics"][0]["paper_median"],
        4.0
    );
    for f in [
        "paper.md",
        "paper.csv",
        "paper.json",
        "opposite.svg",
        "random.svg",
    ] {
        let text = std::fs::read_to_string(dir.path().join(f)).unwrap();
        assert!(!text.is_empty(), "{f}");
    }
    let csv = std::fs::read_to_string(dir.path().join("paper.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 2 + 100,
        "header, 2 opposite, 2 × 50 random"
    );
}

#[test]
fn a_campaign_is_the_same_on_one_thread_and_two() {
    let run = |threads: u32| {
        let line = format!(
            "sim campaign --scenario random --controller mcvi --encounters 5000 --seed 9 --threads {threads} --json"
        );
        let mut r = json(&px4_cas(&words(&line)));
        let o = r.as_object_mut().unwrap();
        for run_member in ["seconds", "encounters_per_s", "peak_rss_mib", "flown"] {
            assert!(o.remove(run_member).is_some(), "{run_member}");
        }
        r
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one["encounters"], 5000);
    let (p, lo, hi) = (
        one["nmac"]["rate"].as_f64().unwrap(),
        one["nmac"]["ci95"][0].as_f64().unwrap(),
        one["nmac"]["ci95"][1].as_f64().unwrap(),
    );
    assert!(lo < p && p < hi, "the interval brackets the estimate");
    assert!(
        one["risk_ratio"]["value"].as_f64().unwrap() < 1.0,
        "avoiding helps"
    );
    for m in [
        "actNum",
        "engagements",
        "minDis",
        "maxDvtDis",
        "incFltDis",
        "time_s",
    ] {
        let d = &one["metrics"][m];
        assert!(
            d["mean"].is_f64() && d["median"].is_f64() && d["p95"].is_f64(),
            "{m}"
        );
    }
}

/// The shipped informed policy's simulator, with the reports' error set to `sigma_m`.
fn informed(sigma_m: f64) -> Simulator {
    let policy = Arc::new(EncounterPolicy::load(&repo("policies/informed.json")).unwrap());
    let text = std::fs::read_to_string(repo("config/sim.toml")).unwrap();
    let params: SimParams = toml::from_str(&text).unwrap();
    let mut model = policy.model.params().clone();
    model.sensor.position_sigma_m = Some(sigma_m);
    let model = px4_cas::encounter::EncounterModel::new(model).unwrap();
    Simulator::new(model, params, VehicleModel::Ideal, Some(policy))
}

#[test]
fn intruders_are_reported_with_the_models_position_error_the_same_for_every_run() {
    let (exact, noisy) = (informed(0.0), informed(1.0));
    let fly = |sim: &Simulator, c, i| sim.encounter(Scenario::Crossing, 5, i, c, true).unwrap();
    let mut differ = 0;
    for i in 0..20 {
        // The errors move what the controllers see, never the aircraft themselves.
        let unequipped = ControllerKind::Unequipped;
        assert_eq!(fly(&exact, unequipped, i), fly(&noisy, unequipped, i));
        for c in [ControllerKind::RuleBased, ControllerKind::Mcvi] {
            let a = fly(&noisy, c, i);
            assert_eq!(a, fly(&noisy, c, i), "the same errors on every run");
            differ += usize::from(a != fly(&exact, c, i));
        }
    }
    assert!(
        differ >= 10,
        "reports with a 1 m error changed {differ} of 40 flights"
    );
}

#[test]
fn every_scenario_flies_with_every_controller_and_vehicle() {
    for vehicle in VehicleModel::ALL {
        let sim = simulator(vehicle);
        for s in Scenario::ALL {
            for c in ControllerKind::ALL {
                for i in 0..3 {
                    let m = sim.encounter(s, 11, i, c, false).unwrap().metrics;
                    assert!(m.min_dis_m.is_finite() && m.min_dis_m >= 0.0);
                    assert!(m.inc_flt_dis_m >= -1e-9, "{s} {c} {vehicle}: {m:?}");
                    if c == ControllerKind::Unequipped {
                        assert_eq!((m.act_num, m.engagements), (0, 0));
                    }
                    if m.act_num > 0 {
                        assert!(m.engagements >= 1, "banks only when engaged: {m:?}");
                    }
                }
            }
        }
    }
}

#[test]
fn a_sweep_covers_every_angle_and_controller() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let line = format!("sim sweep --encounters 200 --step-deg 45 --out {out} --json");
    let r = json(&px4_cas(&words(&line)));
    let points = r["points"].as_array().unwrap();
    assert_eq!(
        points.len(),
        5 * 3,
        "0, 45, 90, 135, 180 × three controllers"
    );
    let head_on_unequipped = points
        .iter()
        .find(|p| p["angle_deg"] == 180.0 && p["controller"] == "unequipped")
        .unwrap();
    assert!(
        head_on_unequipped["nmac"]["rate"].as_f64().unwrap() > 0.9,
        "head-on without avoidance collides"
    );
    assert!(dir.path().join("sweep.svg").exists());
}

#[test]
fn bad_simulator_input_is_refused_with_a_reason() {
    let o = px4_cas(&words(
        "sim campaign --scenario hover --controller mcvi --encounters 10",
    ));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("unknown scenario \"hover\""),
        "{err}"
    );
    assert!(err.contains("two-intruders"), "lists the choices: {err}");
    let o = px4_cas(&words(
        "sim campaign --scenario random --controller mcvi --encounters 0",
    ));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--encounters must be at least 1"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.toml");
    let shipped = std::fs::read_to_string(repo("config/model.toml")).unwrap();
    std::fs::write(
        &model,
        shipped.replace("detection_range_m = 10.0", "detection_range_m = 12.0"),
    )
    .unwrap();
    let o = px4_cas(&words(&format!(
        "sim paper --model {} --out {}",
        model.display(),
        dir.path().display()
    )));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("solved for another model") && err.contains("sensor.detection_range_m"),
        "{err}"
    );
    let sim = dir.path().join("sim.toml");
    let shipped = std::fs::read_to_string(repo("config/sim.toml")).unwrap();
    std::fs::write(&sim, shipped.replace("rate_hz = 20.0", "rate_hz = 7.0")).unwrap();
    let o = px4_cas(&words(&format!(
        "sim campaign --scenario random --controller rule-based --encounters 10 --sim {}",
        sim.display()
    )));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("sim.toml:") && err.contains("multicopter.rate_hz"),
        "{err}"
    );
}

/// The 3-D model (`config/model-3d.toml`) on `vehicle`, without a policy.
fn three_d(vehicle: VehicleModel) -> Simulator {
    let params = px4_cas::encounter::params::ModelParams::load(&repo("config/model-3d.toml"))
        .expect("the shipped 3-D model loads");
    let model = px4_cas::encounter::EncounterModel::new(params).unwrap();
    let text = std::fs::read_to_string(repo("config/sim.toml")).unwrap();
    Simulator::new(model, toml::from_str(&text).unwrap(), vehicle, None)
}

/// Climbs whenever anything is detected, otherwise flies the mission.
struct ClimbWhenSeen;

impl px4_cas::cas::Avoidance for ClimbWhenSeen {
    fn decide(&mut self, observation: usize) -> px4_cas::cas::Command {
        use px4_cas::encounter::vertical::Manoeuvre;
        match observation {
            0 => px4_cas::cas::Command::Release,
            _ => px4_cas::cas::Command::Manoeuvre(Manoeuvre::Climb),
        }
    }
}

#[test]
fn in_3d_climbing_over_an_equal_speed_pursuer_escapes_it_and_the_flight_returns_to_altitude() {
    use px4_cas::sim::campaign::{campaign_encounter, intruder_stream};
    for vehicle in VehicleModel::ALL {
        let sim = three_d(vehicle);
        let (mut escaped, mut caught, mut completed) = (0, 0, 0);
        for i in 0..40 {
            let encounter = campaign_encounter(sim.model.params(), Scenario::Intercepting, 1, i);
            let fly = |c: &mut dyn px4_cas::cas::Avoidance| {
                let streams =
                    |j, purpose| intruder_stream(Scenario::Intercepting, 1, i, j, purpose);
                sim.fly(&encounter, streams, c, false).metrics
            };
            let unequipped = fly(&mut px4_cas::cas::Unequipped);
            let climbing = fly(&mut ClimbWhenSeen);
            caught += usize::from(unequipped.nmac);
            escaped += usize::from(unequipped.nmac && !climbing.nmac);
            completed += usize::from(climbing.completed());
            assert!(climbing.altitude_change_m > 0.0);
            assert_eq!(
                unequipped.altitude_change_m, 0.0,
                "the mission keeps its altitude"
            );
        }
        // The pursuer stays at the mission's altitude: climbing clear of the ±1.5 m
        // cylinder is an escape no turn at equal speed gives.
        assert!(
            caught >= 30,
            "{vehicle}: the pursuer caught the unequipped {caught} of 40"
        );
        // Not always: this blind rule climbs while the pursuer is seen and descends into it
        // on release when it is still near.
        assert!(
            escaped >= caught * 3 / 4,
            "{vehicle}: escaped {escaped} of {caught}"
        );
        // Back at the mission's altitude and on to the destination, unless the pursuer kept
        // it climbing until the time limit.
        assert!(completed >= 36, "{vehicle}: {completed} of 40 completed");
    }
}

#[test]
fn three_d_scenarios_place_their_intruders_off_the_missions_altitude() {
    use px4_cas::sim::campaign::campaign_encounter;
    let sim = three_d(VehicleModel::Ideal);
    let p = sim.model.params();
    for i in 0..200 {
        let offset = &campaign_encounter(p, Scenario::AltitudeOffset, 1, i).intruders[0];
        assert!(offset.z_m.abs() <= 10.0 && offset.vz_mps == 0.0);
        let through = &campaign_encounter(p, Scenario::ClimbingThrough, 1, i).intruders[0];
        // Climbing or descending at 0.5–1.5 m/s, level with own track when it reaches the
        // crossing point (after 10–20 s).
        assert!((0.5..=1.5).contains(&through.vz_mps.abs()));
        let crossing_s = -through.z_m / through.vz_mps;
        assert!(
            (10.0 - 1e-9..=20.0 + 1e-9).contains(&crossing_s),
            "{crossing_s}"
        );
        let pursuer = &campaign_encounter(p, Scenario::Pursuing3d, 1, i).intruders[0];
        assert!(pursuer.behaviour == IntruderBehaviour::Pursuing && pursuer.z_m.abs() <= 5.0);
    }
    for s in Scenario::ALL {
        let level = campaign_encounter(p, s, 1, 0)
            .intruders
            .iter()
            .all(|i| i.z_m == 0.0 && i.vz_mps == 0.0);
        assert_eq!(level, !s.is_3d(), "{s}");
    }
}

#[test]
fn a_3d_pursuer_follows_own_altitude_at_its_own_vertical_speed() {
    use px4_cas::encounter::geometry::Pose;
    use px4_cas::rng::{stream, Purpose};
    use px4_cas::sim::campaign::campaign_encounter;
    use px4_cas::sim::flight::Flying;
    let sim = three_d(VehicleModel::Ideal);
    let start = px4_cas::sim::scenario::IntruderStart {
        z_m: 5.0,
        ..campaign_encounter(sim.model.params(), Scenario::Pursuing3d, 1, 0).intruders[0]
    };
    let mut pursuer = Flying::new(start, stream(1, Purpose::Intruder, &[0]));
    let own = Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    // Own at the mission's altitude: down at its 1 m/s.
    pursuer.decide(&own, 0.0, std::f64::consts::FRAC_PI_6, 1.0);
    assert_eq!(pursuer.next_altitude(), (4.0, -1.0));
    // Own climbs to 4.5 m: up at 0.5 m/s, onto it.
    pursuer.decide(&own, 4.5, std::f64::consts::FRAC_PI_6, 1.0);
    assert_eq!(pursuer.next_altitude(), (4.5, 0.5));
    assert_eq!(pursuer.altitude_at(0.5), 4.25);
    // A level intruder, even one pursuing in the plane, keeps its altitude whatever own does.
    let level = px4_cas::sim::scenario::IntruderStart {
        behaviour: IntruderBehaviour::Intercepting,
        vz_mps: 0.0,
        ..start
    };
    let mut level = Flying::new(level, stream(1, Purpose::Intruder, &[0]));
    level.decide(&own, 0.0, std::f64::consts::FRAC_PI_6, 1.0);
    assert_eq!(level.next_altitude(), (5.0, 0.0));
}

#[test]
fn a_trace_is_the_campaigns_encounter_decision_by_decision() {
    use px4_cas::sim::trace::{first_nmac, trace};
    for vehicle in [VehicleModel::Ideal, VehicleModel::Multicopter] {
        let sim = simulator(vehicle);
        let (scenario, seed) = (Scenario::Random, 2026);
        let nmac = first_nmac(&sim, scenario, seed, 0, 2_000, ControllerKind::Mcvi)
            .expect("the default policy collides somewhere in 2,000 random encounters");
        for i in 0..nmac {
            let f = sim.encounter(scenario, seed, i, ControllerKind::Mcvi, false);
            assert!(
                !f.unwrap().metrics.nmac,
                "{vehicle:?}: encounter {i} before {nmac}"
            );
        }
        for i in [0, nmac] {
            let t = trace(&sim, scenario, seed, i, ControllerKind::Mcvi).unwrap();
            let flown = sim.encounter(scenario, seed, i, ControllerKind::Mcvi, false);
            assert_eq!(
                t.metrics,
                flown.unwrap().metrics,
                "{vehicle:?}: encounter {i}"
            );
            // One decision a second from home until the flight ends, each named by the
            // policy's sensor; a command other than release comes from a graph node.
            assert_eq!(t.decisions[0].own_m, [0.0, 0.0, 0.0]);
            for (k, d) in t.decisions.iter().enumerate() {
                assert_eq!(d.t_s, k as f64);
                assert!(["N", "L", "R"].contains(&d.observation.as_str()));
                assert_eq!(d.command == "release", d.node.is_none(), "{d:?}");
                assert_eq!(d.intruders_m.len(), 1);
            }
            assert_eq!(t.metrics.nmac, i == nmac);
        }
    }
}

#[test]
fn sim_trace_finds_and_prints_an_nmac_or_says_where_it_looked() {
    let o = px4_cas(&words(
        "sim trace --scenario random --controller mcvi --first-nmac --search 2000 --json",
    ));
    let t = json(&o);
    assert_eq!(t["metrics"]["nmac"], true);
    assert!(!t["decisions"].as_array().unwrap().is_empty());
    let table = String::from_utf8_lossy(&o.stderr);
    assert!(
        table.contains("| t (s) | observation | command | node |"),
        "{table}"
    );
    // Encounter 0 of the opposite flight is the hand-worked head-on collision only when
    // unequipped; the rule-based controller avoids it.
    let o = px4_cas(&words(
        "sim trace --scenario opposite --controller rule-based --first-nmac --search 3",
    ));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no NMAC in encounters 0–2 of opposite") && err.contains("--search"),
        "{err}"
    );
}
