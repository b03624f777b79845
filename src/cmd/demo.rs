//! `px4-cas demo`: the whole system in one command (README's first). The daemon, the bench
//! vehicle and the injector fly the opposite-flight encounter in real time on free
//! 127.0.0.1 ports (`bench::rig`); then the recorder log is analysed with the simulator's
//! metric code, the flown trajectories are drawn, every process is stopped and reaped, and
//! the exit status says whether the vehicle reached its destination without an NMAC.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use px4_cas::bench::injector::Broadcast;
use px4_cas::bench::rig::{quantile, Ports, Rig, RigSpec};
use px4_cas::daemon::DaemonConfig;
use px4_cas::sim::scenario::Scenario;

#[derive(clap::Args)]
pub struct Args {
    /// The encounter (a simulator scenario; the injector flies its encounter 0 for --seed).
    #[arg(long, default_value = "opposite")]
    scenario: Scenario,
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Where the recorder log, the SVG, the processes' logs and configuration go.
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    /// The daemon's configuration to start from (its links and recorder path are replaced).
    #[arg(long, default_value = "config/px4-cas.toml")]
    config: PathBuf,
    /// Use UDP ports BASE..BASE+3 on 127.0.0.1 (default: free ports).
    #[arg(long)]
    base_port: Option<u16>,
    /// Where in the daemon's one-second decision period the mission starts, s
    /// (docs/bench.md, "decision phase").
    #[arg(long, default_value_t = DEFAULT_PHASE_S)]
    phase_s: f64,
    /// How the injector's intruder is heard: adsb or remote-id (`px4-cas inject --as`).
    #[arg(long = "as", default_value = "adsb", value_name = "SOURCE")]
    broadcast: Broadcast,
    /// Also flood the daemon with this many reports a second (as `--as` says), each from a
    /// new ICAO address or Remote ID transmitter spread over 2 km (through the vehicle, as
    /// PX4 relays traffic).
    #[arg(long, default_value_t = 0.0)]
    flood_per_s: f64,
    /// Give up after this long, s.
    #[arg(long, default_value_t = 90.0)]
    timeout_s: f64,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// How far beyond the model's `altitude_tolerance_m` a hand-back may be from the mission's
/// altitude: the vehicle moves on during the second PX4 takes to confirm the mode, m.
const HAND_BACK_SLACK_M: f64 = 0.25;

/// A fixed phase, so that the demo's figures repeat. Every phase now keeps the intruder
/// beyond 3 m (docs/bench.md, "decision phase": the sweep before and after the daemon's fixes).
pub const DEFAULT_PHASE_S: f64 = 0.3;

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.phase_s.is_finite() && (0.0..1.0).contains(&args.phase_s),
        "--phase-s {}: expected a fraction of the 1 s decision period, 0 ≤ phase < 1",
        args.phase_s
    );
    anyhow::ensure!(
        args.timeout_s.is_finite() && args.timeout_s > 0.0,
        "--timeout-s {}: expected a positive number of seconds",
        args.timeout_s
    );
    let cancelled = Arc::new(AtomicBool::new(false));
    {
        let c = cancelled.clone();
        ctrlc::set_handler(move || c.store(true, Ordering::SeqCst))
            .context("installing the ctrl-c handler")?;
    }
    // The metrics of the model the daemon will fly (a 3-D one judges NMACs by its
    // cylinder), read before flying so that a bad file stops the demo at once.
    let model = DaemonConfig::load(&args.config)?.policy.model;
    let params = super::model_params((!model.as_os_str().is_empty()).then_some(model.as_path()))?;
    let ports = Ports::choose(args.base_port)?;
    let spec = RigSpec {
        exe: std::env::current_exe().context("locating the px4-cas binary")?,
        config: args.config.clone(),
        out_dir: args.out.clone(),
        scenario: args.scenario,
        seed: args.seed,
        ports,
        phase_s: args.phase_s,
        vehicle_args: vec![],
        injector_args: vec![
            "--flood-per-s".into(),
            args.flood_per_s.to_string(),
            "--as".into(),
            args.broadcast.name().into(),
        ],
        max_s: args.timeout_s,
        recorder: None,
    };
    eprintln!(
        "px4-cas demo: {} encounter (seed {}), daemon on 127.0.0.1:{}, vehicle {}/{}, \
         injector {}; flying in real time (≤ {:.0} s)…",
        args.scenario,
        args.seed,
        ports.daemon,
        ports.onboard,
        ports.vehicle_gcs,
        ports.gcs,
        args.timeout_s
    );
    let mut rig = Rig::start(&spec)?;
    let done = rig.wait_vehicle(Duration::from_secs_f64(args.timeout_s + 5.0), &|| {
        cancelled.load(Ordering::SeqCst)
    });
    let finished = rig.finish();
    anyhow::ensure!(
        !cancelled.load(Ordering::SeqCst),
        "interrupted (SIGINT/SIGTERM); every process was stopped (logs in {})",
        args.out.display()
    );
    let svg = args.out.join("flight.svg");
    let analysis = super::analyze::analyze_file(&finished.log, &params, &svg)?;
    super::analyze::print_human(&analysis, &svg);
    let v = &finished.vehicle;
    let seconds = |key: &str| -> Vec<f64> {
        v["stream"][key]
            .as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
            .unwrap_or_default()
    };
    let intervals = seconds("intervals_s");
    let latency = seconds("adsb_to_setpoint_s");
    // The median interval: a stream that stops and starts again within the offboard-loss
    // timeout leaves one long interval that is not a rate.
    let median_interval = quantile(&intervals, 0.5);
    let reached = done && v["reached_s"].is_number() && analysis.reached;
    let nmac = analysis.metrics.nmac;
    // Handed back to the mission (on its altitude, for a 3-D policy) before the destination.
    let reached_s = v["reached_s"].as_f64().unwrap_or(f64::INFINITY);
    let on_mission = v["modes"].as_array().is_some_and(|modes| {
        modes
            .iter()
            .rfind(|m| m["t_s"].as_f64().is_some_and(|t| t <= reached_s))
            .is_some_and(|m| m["mode"] == "AUTO.MISSION")
    });
    let tolerance_m = params
        .vertical
        .map_or(f64::INFINITY, |v| v.altitude_tolerance_m);
    let on_altitude = analysis
        .hand_back_off_altitude_m
        .is_none_or(|off_m| off_m <= tolerance_m + HAND_BACK_SLACK_M);
    let ok = reached && !nmac && on_mission && on_altitude;
    eprintln!(
        "setpoints seen by the vehicle: {} at {:.1} Hz (interval p99 {:.3} s); ADS-B → first \
         setpoint of an engagement p50 {:.3} s, p99 {:.3} s; wall time {:.1} s",
        v["stream"]["setpoints"],
        median_interval.map_or(0.0, |m| 1.0 / m),
        quantile(&intervals, 0.99).unwrap_or(0.0),
        quantile(&latency, 0.5).unwrap_or(f64::NAN),
        quantile(&latency, 0.99).unwrap_or(f64::NAN),
        finished.wall_s
    );
    if let Some(kib) = finished.daemon_peak_rss_kib {
        eprintln!(
            "daemon: peak RSS {:.1} MiB; {} traffic reports shed by the shell",
            kib as f64 / 1024.0,
            finished.daemon["traffic_shed"]
        );
    }
    if args.json {
        super::print_json(&serde_json::json!({
            "ok": ok,
            "scenario": args.scenario.name(),
            "seed": args.seed,
            "reached": reached,
            "nmac": nmac,
            "on_mission": on_mission,
            "hand_back_off_altitude_m": analysis.hand_back_off_altitude_m,
            "metrics": analysis.metrics,
            "timeline": analysis.timeline,
            "truncated": analysis.truncated,
            "wall_s": finished.wall_s,
            "flood_per_s": args.flood_per_s,
            "daemon_peak_rss_kib": finished.daemon_peak_rss_kib,
            "tick_late": analysis.tick_late,
            "rejected": analysis.rejected,
            "log": finished.log,
            "svg": svg,
            "ports": ports,
            "vehicle": {
                "modes": v["modes"],
                "reached_s": v["reached_s"],
                "offboard_requests": v["offboard_requests"],
                "setpoints": v["stream"]["setpoints"],
                "setpoint_rate_hz": median_interval.map(|m| 1.0 / m),
                "setpoint_interval_p50_s": median_interval,
                "setpoint_interval_p99_s": quantile(&intervals, 0.99),
                "setpoint_interval_max_s": quantile(&intervals, 1.0),
                "adsb_to_setpoint_p50_s": quantile(&latency, 0.5),
                "adsb_to_setpoint_p99_s": quantile(&latency, 0.99),
                "adsb_to_setpoint_s": latency,
            },
            "injector": finished.injector,
            "daemon": finished.daemon,
        }))?;
    }
    anyhow::ensure!(
        ok,
        "the demo failed: {}",
        if !reached {
            "the vehicle did not reach its destination".to_string()
        } else if nmac {
            format!(
                "NMAC (closest approach {:.2} m)",
                analysis.metrics.min_dis_m
            )
        } else if !on_mission {
            "the vehicle was not back on its mission when it reached the destination".to_string()
        } else {
            format!(
                "handed back {:.2} m off the mission's altitude",
                analysis.hand_back_off_altitude_m.unwrap_or(0.0)
            )
        }
    );
    Ok(())
}
