//! What the real-time flight tests share (`e2e`, `faults`): flying one rig
//! (`bench::rig`: daemon, vehicle, injector as processes on free 127.0.0.1 ports), and
//! reading back what each process says happened, on the vehicle's clock.
//!
//! Every wait has a deadline and every child is killed and reaped by the rig's guards,
//! whatever happens.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use px4_cas::bench::rig::{Finished, Ports, Rig, RigSpec};
use px4_cas::sim::scenario::Scenario;
use serde_json::Value;

pub const EXE: &str = env!("CARGO_BIN_EXE_px4-cas");
/// A fixed phase of the daemon's decision clock, so that the flights repeat (every phase
/// keeps beyond 3 m in the opposite encounter: tests/suite/bench_cosim.rs).
pub const PHASE_S: f64 = 0.3;
/// No flight runs longer than this, whatever its processes do.
const FLIGHT_DEADLINE: Duration = Duration::from_secs(90);

/// Taken by each test that flies rigs (`e2e`, `faults`, `flood`) for as long as its flights
/// run: each already flies five or six at once, as much real time as two cores keep on
/// schedule (twelve at once once starved a daemon into never engaging), so two such tests
/// in the suite's binary never overlap. A test that failed holding it does not fail the next.
pub fn one_flying_test_at_a_time() -> MutexGuard<'static, ()> {
    static FLYING: Mutex<()> = Mutex::new(());
    FLYING.lock().unwrap_or_else(PoisonError::into_inner)
}

pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

pub struct Flight {
    pub finished: Finished,
    /// `px4-cas analyze --json` of the recorder log (null when the log is not a file).
    pub analysis: Value,
    pub daemon_log: String,
}

pub fn spec(dir: &Path, scenario: Scenario, seed: u64, vehicle_args: &[&str]) -> RigSpec {
    RigSpec {
        exe: PathBuf::from(EXE),
        config: root().join("config/px4-cas.toml"),
        out_dir: dir.to_path_buf(),
        scenario,
        seed,
        ports: Ports::choose(None).unwrap(),
        phase_s: PHASE_S,
        vehicle_args: vehicle_args.iter().map(|s| s.to_string()).collect(),
        injector_args: vec![],
        max_s: 75.0,
        recorder: None,
    }
}

/// `px4-cas analyze --json LOG --model M`, M the model of the daemon's configuration
/// `config` (a 3-D model judges NMACs by its cylinder).
pub fn analyze(log: &Path, config: &Path) -> Result<Value, String> {
    let model = px4_cas::daemon::DaemonConfig::load(config)
        .map_err(|e| e.to_string())?
        .policy
        .model;
    let mut command = Command::new(EXE);
    command
        .current_dir(root())
        .args(["analyze", "--json"])
        .arg(log);
    if !model.as_os_str().is_empty() {
        command.arg("--model").arg(model);
    }
    let o = command.output().map_err(|e| e.to_string())?;
    serde_json::from_slice(&o.stdout)
        .map_err(|e| format!("analyze: {e}: {}", String::from_utf8_lossy(&o.stderr)))
}

/// Flies `spec`; `during` runs every 20 ms while the vehicle flies (fault injection).
pub fn fly(spec: &RigSpec, mut during: impl FnMut(&mut Rig)) -> Result<Flight, String> {
    let mut rig = Rig::start(spec).map_err(|e| format!("{e:#}"))?;
    let deadline = Instant::now() + FLIGHT_DEADLINE;
    while !rig.vehicle.exited() && Instant::now() < deadline {
        during(&mut rig);
        std::thread::sleep(Duration::from_millis(20));
    }
    let finished = rig.finish();
    // Only a regular file: /dev/full reads as endless zeros.
    let analysis = if finished.log.is_file() {
        analyze(&finished.log, &spec.config)?
    } else {
        Value::Null
    };
    let daemon_log = std::fs::read_to_string(spec.out_dir.join("daemon.log")).unwrap_or_default();
    Ok(Flight {
        finished,
        analysis,
        daemon_log,
    })
}

/// The vehicle's mode changes: (s since its boot, mode, cause).
pub fn modes(f: &Flight) -> Vec<(f64, String, String)> {
    f.finished.vehicle["modes"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|m| {
                    (
                        m["t_s"].as_f64().unwrap_or(f64::NAN),
                        m["mode"].as_str().unwrap_or("").to_string(),
                        m["cause"].as_str().unwrap_or("").to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

pub fn check(ok: bool, what: impl Into<String>) -> Result<(), String> {
    if ok {
        Ok(())
    } else {
        Err(what.into())
    }
}

pub fn reached(f: &Flight) -> Result<(), String> {
    check(
        f.finished.vehicle["reached_s"].is_number() && f.analysis["reached"] == true,
        format!("destination not reached: {:?}", modes(f)),
    )
}

/// OFFBOARD entered, and left for AUTO.MISSION afterwards.
pub fn offboard_entered_and_left(f: &Flight) -> Result<(), String> {
    let m = modes(f);
    let first = m.iter().position(|(_, mode, _)| mode == "OFFBOARD");
    check(
        first.is_some_and(|i| m[i..].iter().any(|(_, mode, _)| mode == "AUTO.MISSION")),
        format!("OFFBOARD not entered and left: {m:?}"),
    )
}

/// When the STATUSTEXTs containing `needle` reached the vehicle.
pub fn told_at(f: &Flight, needle: &str) -> Vec<f64> {
    f.finished.vehicle["statustexts"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter(|t| t[1].as_str().is_some_and(|t| t.contains(needle)))
                .filter_map(|t| t[0].as_f64())
                .collect()
        })
        .unwrap_or_default()
}

/// How many times the daemon took PX4 into OFFBOARD.
pub fn engagements(f: &Flight) -> usize {
    modes(f)
        .iter()
        .filter(|(_, m, c)| m == "OFFBOARD" && c == "command")
        .count()
}

/// No flip back: after the daemon handed back to the mission ("clear of …"), PX4 is not in
/// OFFBOARD again within `offboard.reengage_holdoff_s` (2 s).
pub fn no_flip_back(f: &Flight) -> Result<(), String> {
    for back_s in told_at(f, "clear of") {
        let again = modes(f)
            .into_iter()
            .find(|(t, m, c)| *t > back_s && m == "OFFBOARD" && c == "command");
        if let Some((again_s, _, _)) = again {
            check(
                again_s - back_s >= 2.0,
                format!(
                    "OFFBOARD again {:.2} s after the hand-back at {back_s:.2} s: {:?}",
                    again_s - back_s,
                    modes(f)
                ),
            )?;
        }
    }
    Ok(())
}
