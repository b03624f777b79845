//! End to end over loopback UDP: `px4-cas run` (the daemon, as deployed) against the bench
//! vehicle and the injector, each its own process (`bench::rig`), in real time.
//!
//! Five flights run at once in threads (each ≈ 40 s): the opposite and a random encounter
//! flown by the L/R/N flight policy (`config/px4-cas-flight.toml`), a crossing by the
//! informed policy, and the opposite and a crossing by the shipped configuration
//! (`config/px4-cas.toml`, the 3-D policy). The faults (OFFBOARD refused, pilot take-over, telemetry loss, the
//! injector dying, and the rest) are tests/suite/faults.rs. Every child is killed and reaped by
//! the rig's guards whatever happens; every wait has a deadline.
//!
//! Every decision the daemon recorded is replayed through the simulator's executor (the
//! walk must be the same, tick for tick: [`walked_as_the_simulator_walks`]), and the
//! metrics are compared with the simulator's multicopter flight of the same encounter
//! (`sim campaign --encounters 1`, same seed), with the tolerances explained at
//! [`near_the_simulator`].

use crate::common::flight;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use flight::{
    check, engagements, fly, no_flip_back, offboard_entered_and_left, reached, root, spec, Flight,
    EXE,
};
use std::sync::Arc;

use px4_cas::bench::rig::{quantile, RigSpec};
use px4_cas::cas::executor::McviExecutor;
use px4_cas::cas::Avoidance;
use px4_cas::encounter::geometry::Observation;
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::sim::scenario::Scenario;
use serde_json::Value;

/// The simulator's multicopter flight of encounter 0 for `seed`: (actNum, minDis,
/// maxDvtDis, incFltDis).
fn simulated(scenario: Scenario, seed: u64) -> [f64; 4] {
    let o = Command::new(EXE)
        .current_dir(root())
        .args([
            "sim",
            "campaign",
            "--controller",
            "mcvi",
            "--encounters",
            "1",
        ])
        .args([
            "--vehicle",
            "multicopter",
            "--json",
            "--scenario",
            scenario.name(),
        ])
        .args([
            "--policy",
            "policies/flight.json",
            "--model",
            "config/model-flight.toml",
        ])
        .args(["--seed", &seed.to_string()])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    ["actNum", "minDis", "maxDvtDis", "incFltDis"]
        .map(|k| v["metrics"][k]["mean"].as_f64().unwrap())
}

/// Replays the recorded observations through the executor the simulator flies
/// (`McviExecutor` on policies/flight.json): at every tick where the daemon decided (a
/// classification and not passive) it must stand on the same node and command the same
/// bank; elsewhere the daemon resets its walk, and so does the replay.
fn walked_as_the_simulator_walks(f: &Flight) -> Result<(), String> {
    let policy = EncounterPolicy::load(&root().join("policies/flight.json")).unwrap();
    let mut executor = McviExecutor::new(Arc::new(policy));
    let log = std::fs::read_to_string(&f.finished.log).map_err(|e| e.to_string())?;
    let mut decided = 0;
    for (i, line) in log.lines().enumerate() {
        let r: Value = serde_json::from_str(line).map_err(|e| format!("line {}: {e}", i + 1))?;
        let observation = r["observation"].as_str().and_then(|o| match o {
            "N" => Some(Observation::None),
            "L" => Some(Observation::Left),
            "R" => Some(Observation::Right),
            _ => None,
        });
        let Some(o) = observation.filter(|_| r["passive"].is_null()) else {
            executor.reset();
            continue;
        };
        let command = executor.decide(o.index());
        decided += 1;
        let action = Value::from(command.name());
        let node = executor.node().map_or(Value::Null, Value::from);
        check(
            r["node"] == node && r["action"] == action,
            format!(
                "line {}: the daemon stood on node {} and commanded {}; the executor, fed the \
                 same observations, on node {node} commanding {action}",
                i + 1,
                r["node"],
                r["action"]
            ),
        )?;
    }
    check(decided > 0, "no decision recorded")
}

fn near_the_simulator(f: &Flight, scenario: Scenario, seed: u64) -> Result<(), String> {
    let sim = simulated(scenario, seed);
    let m = &f.analysis["metrics"];
    let bench = ["act_num", "min_dis_m", "max_dvt_dis_m", "inc_flt_dis_m"]
        .map(|k| m[k].as_f64().unwrap_or(f64::NAN));
    // actNum ±3: the bench decides on its own clock, so a bank more or less is one
    // observation's timing. minDis ±2 m: each engagement on the bench first flies ≥ 0.5 s
    // of the mission while setpoints prestream before OFFBOARD, then catches up with the
    // chained reference (`Guidance::step_origin`), which the simulator, having no
    // handshake, does not; and the walk follows N for up to `max_unseen_steps`, so one
    // observation seen a tick earlier or later takes another branch (measured, opposite:
    // minDis 5.72 m on the bench vs 4.10 m simulated). The deviation and the added
    // distance are not compared — another branch is another path (maxDvtDis 6.13 vs 3.91 m
    // with the previous flight policy) — and which branch the daemon took is checked
    // exactly, by the replay.
    let tolerance = [3.0, 2.0];
    for i in 0..2 {
        check(
            (bench[i] - sim[i]).abs() <= tolerance[i],
            format!("metric {i}: bench {bench:?} vs simulator {sim:?} (tolerance {tolerance:?})"),
        )?;
    }
    Ok(())
}

fn normal(scenario: Scenario, seed: u64) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let config = root().join("config/px4-cas-flight.toml");
    let f = flown_with(config, "flight.json", dir.path(), scenario, seed)?;
    no_flip_back(&f)?;
    eprintln!(
        "{scenario:?} seed {seed}: {} engagement(s)",
        engagements(&f)
    );
    walked_as_the_simulator_walks(&f)?;
    near_the_simulator(&f, scenario, seed)?;
    let intervals: Vec<f64> = f.finished.vehicle["stream"]["intervals_s"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    let median = quantile(&intervals, 0.5).unwrap_or(f64::INFINITY);
    check(
        median <= 0.105,
        format!("setpoints every {median:.3} s (median), not at 10 Hz"),
    )
}

/// The daemon flying the informed policy (`policies/informed.json`, its own sensor model):
/// no NMAC, OFFBOARD entered and left, the release reported, the mission completed.
fn informed(scenario: Scenario, seed: u64) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let flight = std::fs::read_to_string(root().join("config/px4-cas-flight.toml")).unwrap();
    let config = dir.path().join("informed.toml");
    let policy = root().join("policies/informed.json");
    let model = root().join("config/model-informed.toml");
    std::fs::write(
        &config,
        flight
            .replace(
                "file = \"policies/flight.json\"",
                &format!("file = {:?}", policy.display().to_string()),
            )
            .replace(
                "model = \"config/model-flight.toml\"",
                &format!("model = {:?}", model.display().to_string()),
            ),
    )
    .unwrap();
    let f = flown_with(config, "informed.json", dir.path(), scenario, seed)?;
    // Not held to `no_flip_back`: this policy releases and re-engages within the hold-off,
    // which the daemon allows when the threat is nearer than at the hand-back (docs/daemon.md,
    // "No flapping"); docs/experiments.md reports its engagements.
    eprintln!(
        "{scenario:?} seed {seed}, informed policy: {} engagement(s)",
        engagements(&f)
    );
    Ok(())
}

/// Flies `scenario` for `seed` with the daemon on `config` and checks what a flight of any
/// policy must show: the mission completed, no NMAC (by the configuration's model), the
/// daemon flying `policy`, OFFBOARD entered and left, the release reported.
fn flown_with(
    config: PathBuf,
    policy: &str,
    dir: &Path,
    scenario: Scenario,
    seed: u64,
) -> Result<Flight, String> {
    let f = fly(
        &RigSpec {
            config,
            ..spec(dir, scenario, seed, &[])
        },
        |_| {},
    )?;
    reached(&f)?;
    check(
        f.analysis["metrics"]["nmac"] == false,
        format!("NMAC: {}", f.analysis["metrics"]),
    )?;
    check(
        f.daemon_log.contains(policy),
        format!("the daemon did not load {policy}"),
    )?;
    offboard_entered_and_left(&f)?;
    check(
        f.daemon_log.contains("back to mission"),
        "the release was not reported",
    )?;
    Ok(f)
}

/// The shipped configuration (`config/px4-cas.toml`, `policies/3d.json`): no NMAC
/// (by the model's cylinder), a vertical manoeuvre said, OFFBOARD entered and left, handed
/// back on the mission's altitude (the model's tolerance, a quarter metre more for the
/// second PX4 takes to confirm) and the mission completed.
fn three_d(scenario: Scenario, seed: u64) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let config = root().join("config/px4-cas.toml");
    let f = flown_with(config, "3d.json", dir.path(), scenario, seed)?;
    check(
        ["CAS: climbing", "CAS: descending", "CAS: holding"]
            .iter()
            .any(|t| f.daemon_log.contains(t)),
        "no vertical manoeuvre said",
    )?;
    let off_m = f.analysis["hand_back_off_altitude_m"]
        .as_f64()
        .ok_or(format!("no hand-back altitude: {}", f.analysis))?;
    check(
        off_m <= 0.5 + 0.25,
        format!("handed back {off_m:.2} m off the mission's altitude"),
    )?;
    eprintln!(
        "{scenario:?} seed {seed}, 3-D policy: {} engagement(s), altitude change {} m, handed back {off_m:.2} m off",
        engagements(&f),
        f.analysis["metrics"]["altitude_change_m"]
    );
    Ok(())
}

#[test]
fn bench_flights_end_to_end() {
    let _flying = flight::one_flying_test_at_a_time();
    type Case = (&'static str, fn() -> Result<(), String>);
    let cases: [Case; 5] = [
        ("opposite", || normal(Scenario::Opposite, 2026)),
        ("random (seed 2026)", || normal(Scenario::Random, 2026)),
        ("crossing, informed policy", || {
            informed(Scenario::Crossing, 2026)
        }),
        ("opposite, 3-D policy", || three_d(Scenario::Opposite, 2026)),
        ("crossing, 3-D policy", || three_d(Scenario::Crossing, 2026)),
    ];
    let start = Instant::now();
    let handles: Vec<_> = cases
        .into_iter()
        .map(|(name, case)| (name, std::thread::spawn(case)))
        .collect();
    let failures: Vec<String> = handles
        .into_iter()
        .filter_map(|(name, h)| match h.join() {
            Ok(Ok(())) => None,
            Ok(Err(e)) => Some(format!("{name}: {e}")),
            Err(_) => Some(format!("{name}: panicked")),
        })
        .collect();
    eprintln!("5 flights in {:.1} s", start.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
