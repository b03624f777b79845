//! End to end over loopback UDP: `px4-cas run` (the daemon, as deployed) against the bench
//! vehicle and the injector, each its own process (`bench::rig`), in real time.
//!
//! Two flights run at once in threads (each ≈ 40 s): the opposite and a random encounter
//! flown normally. The faults (OFFBOARD refused, pilot take-over, telemetry loss, the
//! injector dying, and the rest) are tests/faults.rs. Every child is killed and reaped by
//! the rig's guards whatever happens; every wait has a deadline.
//!
//! Metrics are compared with the simulator's multicopter flight of the same encounter
//! (`sim campaign --encounters 1`, same seed), with the tolerances explained at
//! [`near_the_simulator`].

#[path = "common/flight.rs"]
mod flight;

use std::process::Command;
use std::time::Instant;

use flight::{check, fly, offboard_entered_and_left, reached, root, spec, Flight, EXE};
use px4_cas::bench::rig::quantile;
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

fn near_the_simulator(f: &Flight, scenario: Scenario, seed: u64) -> Result<(), String> {
    let sim = simulated(scenario, seed);
    let m = &f.analysis["metrics"];
    let bench = ["act_num", "min_dis_m", "max_dvt_dis_m", "inc_flt_dis_m"]
        .map(|k| m[k].as_f64().unwrap_or(f64::NAN));
    // actNum ±3: the bench decides on its own clock, so a bank more or less is one
    // observation's timing. Distances ±1.5 m / ±2 m / ±1.2 m: each engagement on the bench
    // first flies ≥ 0.5 s of the mission while setpoints prestream before OFFBOARD, then
    // catches up with the chained reference (`Guidance::step_origin`), which the simulator,
    // having no handshake, does not; measured: opposite minDis 3.71 (bench) vs 2.37 m
    // (simulator), maxDvtDis 4.14 vs 2.57 m, incFltDis 2.94 vs 1.93 m.
    let tolerance = [3.0, 1.5, 2.0, 1.2];
    for i in 0..4 {
        check(
            (bench[i] - sim[i]).abs() <= tolerance[i],
            format!("metric {i}: bench {bench:?} vs simulator {sim:?} (tolerance {tolerance:?})"),
        )?;
    }
    Ok(())
}

fn normal(scenario: Scenario, seed: u64) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let f = fly(&spec(dir.path(), scenario, seed, &[]), |_| {})?;
    reached(&f)?;
    check(
        f.analysis["metrics"]["nmac"] == false,
        format!("NMAC: {}", f.analysis["metrics"]),
    )?;
    offboard_entered_and_left(&f)?;
    check(
        f.daemon_log.contains("back to mission"),
        "the release was not reported",
    )?;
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

#[test]
fn bench_flights_end_to_end() {
    type Case = (&'static str, fn() -> Result<(), String>);
    let cases: [Case; 2] = [
        ("opposite", || normal(Scenario::Opposite, 2026)),
        ("random (seed 2026)", || normal(Scenario::Random, 2026)),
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
    eprintln!("2 flights in {:.1} s", start.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
