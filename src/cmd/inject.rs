//! `px4-cas inject --scenario S`: the ground station's synthetic intruder (docs/bench.md).
//!
//! It listens where a ground station listens (PX4 SITL's GCS link sends to 14550), follows
//! the vehicle's telemetry, and flies encounter 0 of the simulator's campaign for the
//! scenario and seed, reporting each intruder as ADSB_VEHICLE (or, with `--as remote-id`, as
//! Remote ID: OPEN_DRONE_ID_LOCATION and OPEN_DRONE_ID_BASIC_ID) to the vehicle (which
//! re-sends it to the daemon, as PX4 does) or, with `--direct`, straight to a daemon link.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use px4_cas::bench::injector::{Broadcast, Injector, InjectorParams};
use px4_cas::bench::udp::{self, LinkSpec};
use px4_cas::daemon::Sender;
use px4_cas::sim::scenario::Scenario;

#[derive(clap::Args)]
pub struct Args {
    /// opposite, random, head-on, crossing, overtaking, circling, intercepting,
    /// two-intruders, fast-crossing, overtaken, three-intruders; 3-D (reported at their
    /// altitude above own and vertical rate): altitude-offset, climbing-through, pursuing-3d
    #[arg(long)]
    scenario: Scenario,
    /// The campaign seed: the injector flies encounter 0 of `sim campaign --seed K`.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Model file (default: the shipped config/model.toml): mission, speeds, bank angle.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// Listen for the vehicle's ground-station link here (PX4 SITL sends to 14550).
    #[arg(long, default_value_t = 14550)]
    gcs_port: u16,
    /// Send the reports straight to this daemon link (HOST:PORT, a `[links] extra`
    /// udpin address) instead of through the vehicle.
    #[arg(long)]
    direct: Option<SocketAddr>,
    /// How the intruders are heard: adsb (ADSB_VEHICLE) or remote-id (OPEN_DRONE_ID_LOCATION,
    /// and each intruder's OPEN_DRONE_ID_BASIC_ID once a second).
    #[arg(long = "as", default_value = "adsb", value_name = "SOURCE")]
    broadcast: Broadcast,
    /// Reports per second and intruder.
    #[arg(long, default_value_t = 2.0)]
    rate_hz: f64,
    /// Also flood: this many reports a second (as `--as` says), each from a new ICAO
    /// address or Remote ID transmitter, spread over 2 km around the vehicle
    /// (docs/safety.md, "Bounded resources / flood").
    #[arg(long, default_value_t = 0.0)]
    flood_per_s: f64,
    /// Stop this long after the encounter began, s.
    #[arg(long, default_value_t = 120.0)]
    duration_s: f64,
    /// Print a summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.rate_hz.is_finite() && (1.0..=50.0).contains(&args.rate_hz),
        "--rate-hz {}: expected 1 to 50 reports per second",
        args.rate_hz
    );
    anyhow::ensure!(
        args.duration_s.is_finite() && args.duration_s > 0.0,
        "--duration-s {}: expected a positive number of seconds",
        args.duration_s
    );
    anyhow::ensure!(
        args.flood_per_s.is_finite() && (0.0..=100_000.0).contains(&args.flood_per_s),
        "--flood-per-s {}: expected 0 to 100000 reports per second",
        args.flood_per_s
    );
    let model = super::model_params(args.model.as_deref())?;
    let mut links = vec![LinkSpec {
        name: "ground-station",
        bind: SocketAddr::new(args.host, args.gcs_port),
        remote: None,
    }];
    if let Some(daemon) = args.direct {
        links.push(LinkSpec {
            name: "direct",
            bind: SocketAddr::new(args.host, 0),
            remote: Some(daemon),
        });
    }
    let mut injector = Injector::new(InjectorParams {
        scenario: args.scenario,
        seed: args.seed,
        model,
        rate_hz: args.rate_hz,
        duration_s: args.duration_s,
        report_link: links.len() - 1,
        flood_per_s: args.flood_per_s,
        broadcast: args.broadcast,
    });
    for (j, i) in injector.encounter().intruders.iter().enumerate() {
        eprintln!(
            "px4-cas inject: {} seed {}: intruder {} ({}) starts at ({:.2}, {:.2}) m from home, \
             heading {:.1}° (from East, CCW), {:?}",
            args.scenario,
            args.seed,
            j + 1,
            args.broadcast.name(),
            i.pose.x_m,
            i.pose.y_m,
            i.pose.heading_rad.to_degrees(),
            i.behaviour
        );
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    // A ground station's id (QGroundControl uses 255/190).
    let ids = Sender {
        system_id: 255,
        component_id: 190,
    };
    let ended = runtime.block_on(udp::run(
        &mut injector,
        &links,
        ids,
        Duration::from_millis(10),
        None,
    ))?;
    let report = injector.report();
    eprintln!(
        "px4-cas inject: {} reports sent ({} of the flood, {} Basic IDs); encounter started at {}",
        report.reports + report.flood_reports + report.basic_ids,
        report.flood_reports,
        report.basic_ids,
        report.encounter_start_s.map_or(
            "never (no vehicle in AUTO.MISSION seen)".into(),
            |t| format!("{t:.2} s")
        )
    );
    if args.json {
        let mut value = serde_json::to_value(&report)?;
        value["ended"] = serde_json::to_value(ended)?;
        super::print_json(&value)?;
    }
    Ok(())
}
