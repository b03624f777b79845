//! `px4-cas vehicle`: the bench's stand-in PX4 on PX4 SITL's UDP ports (docs/bench.md).
//!
//! It boots hovering over home in AUTO.LOITER, starts its one-waypoint mission after
//! `--start-after-s`, and runs until SIGTERM/SIGINT, `--max-s`, or (with
//! `--exit-when-done`) the end of the mission; then it prints what happened (modes,
//! arrival, the setpoint stream it saw) on stdout with `--json`, or a summary on stderr.

use std::net::{IpAddr, SocketAddr};
use std::time::Duration;

use anyhow::{Context, Result};
use px4_cas::bench::udp::{self, LinkSpec};
use px4_cas::bench::vehicle::{
    BenchVehicle, Faults, LinkFlap, OffboardLossAction, VehicleParams, COMPONENT_ID, SYSTEM_ID,
};
use px4_cas::daemon::Sender;

#[derive(clap::Args)]
pub struct Args {
    /// Address of every link (loopback unless you mean it).
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// The onboard link listens here (PX4 SITL: 14580)...
    #[arg(long, default_value_t = 14580)]
    onboard_port: u16,
    /// ...and sends here until a peer talks to it (PX4 SITL: 14540, the daemon's port).
    #[arg(long, default_value_t = 14540)]
    onboard_remote: u16,
    /// The ground-station link listens here (PX4 SITL: 18570)...
    #[arg(long, default_value_t = 18570)]
    gcs_port: u16,
    /// ...and sends here until a peer talks to it (PX4 SITL: 14550, QGroundControl's port).
    #[arg(long, default_value_t = 14550)]
    gcs_remote: u16,
    /// Mission speed, m/s (the model's 1 m/s).
    #[arg(long, default_value_t = 1.0)]
    speed_mps: f64,
    /// The waypoint is this far North of home, m (the paper's 30 m).
    #[arg(long, default_value_t = 30.0)]
    mission_m: f64,
    /// Start the mission this long after boot, s.
    #[arg(long, default_value_t = 3.0)]
    start_after_s: f64,
    /// PX4's COM_OBL_RC_ACT, what the offboard-loss failsafe does: 0 Position (PX4's own
    /// default; without an RC it descends and lands), 1 Altitude (likewise), 4 Land, 5 Hold
    /// (the bench's default: the setting docs/operations.md asks for). The vehicle answers
    /// PARAM_REQUEST_READ with it.
    #[arg(long, default_value_t = 5)]
    com_obl_rc_act: u8,
    /// An RC transmitter is connected (POSCTL and ALTCTL then hold instead of descending).
    #[arg(long)]
    rc: bool,
    /// Fault: answer every OFFBOARD request with TEMPORARILY_REJECTED.
    #[arg(long)]
    refuse_offboard: bool,
    /// Fault: this long after entering OFFBOARD the pilot switches to POSCTL, s.
    #[arg(long)]
    pilot_takeover_after_s: Option<f64>,
    /// Fault: this long after first entering OFFBOARD the onboard link's position and
    /// attitude telemetry stop (for good, unless --telemetry-gap-s), s.
    #[arg(long)]
    telemetry_loss_after_s: Option<f64>,
    /// Fault: the telemetry loss lasts this long, then position and attitude resume, s.
    #[arg(long, requires = "telemetry_loss_after_s")]
    telemetry_gap_s: Option<f64>,
    /// Fault: this long after first entering OFFBOARD the onboard link starts flapping:
    /// down both ways for --link-flap-silent-s, every --link-flap-every-s, --link-flaps
    /// times, s.
    #[arg(long)]
    link_flap_after_s: Option<f64>,
    /// Each link outage lasts this long, s.
    #[arg(long, default_value_t = 2.0)]
    link_flap_silent_s: f64,
    /// Link outages start this far apart, s (more than --link-flap-silent-s).
    #[arg(long, default_value_t = 4.0)]
    link_flap_every_s: f64,
    /// How many link outages.
    #[arg(long, default_value_t = 3)]
    link_flaps: u32,
    /// Fault: this long after first entering OFFBOARD the autopilot reboots: silent for
    /// 2 s, then back disarmed in AUTO.LOITER with time_boot_ms from 0, s.
    #[arg(long)]
    reboot_after_s: Option<f64>,
    /// Exit once the mission is complete and the vehicle has settled over the waypoint.
    #[arg(long)]
    exit_when_done: bool,
    /// Exit after this long whatever happens, s.
    #[arg(long, default_value_t = 300.0)]
    max_s: f64,
    /// Print the flight's summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

fn check_s(name: &str, v: f64) -> Result<()> {
    anyhow::ensure!(
        v.is_finite() && v >= 0.0,
        "--{name} {v}: expected a finite, non-negative number of seconds"
    );
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.speed_mps.is_finite() && args.speed_mps > 0.0 && args.speed_mps <= 12.0,
        "--speed-mps {}: expected a speed in (0, 12] m/s (MPC_XY_VEL_MAX)",
        args.speed_mps
    );
    anyhow::ensure!(
        args.mission_m.is_finite() && args.mission_m > 0.0,
        "--mission-m {}: expected a positive distance in metres",
        args.mission_m
    );
    check_s("start-after-s", args.start_after_s)?;
    check_s("max-s", args.max_s)?;
    for (name, v) in [
        ("pilot-takeover-after-s", args.pilot_takeover_after_s),
        ("telemetry-loss-after-s", args.telemetry_loss_after_s),
        ("telemetry-gap-s", args.telemetry_gap_s),
        ("link-flap-after-s", args.link_flap_after_s),
        ("reboot-after-s", args.reboot_after_s),
    ] {
        if let Some(v) = v {
            check_s(name, v)?;
        }
    }
    let link_flap = args
        .link_flap_after_s
        .map(|after_s| {
            anyhow::ensure!(
                args.link_flap_silent_s.is_finite()
                    && args.link_flap_silent_s > 0.0
                    && args.link_flap_every_s.is_finite()
                    && args.link_flap_every_s > args.link_flap_silent_s,
                "--link-flap-silent-s {} --link-flap-every-s {}: expected 0 < silent < every \
                 (seconds), so that the link comes back between outages",
                args.link_flap_silent_s,
                args.link_flap_every_s
            );
            Ok(LinkFlap {
                after_s,
                silent_s: args.link_flap_silent_s,
                every_s: args.link_flap_every_s,
                count: args.link_flaps,
            })
        })
        .transpose()?;
    let offboard_loss_action = OffboardLossAction::from_param(args.com_obl_rc_act).ok_or_else(|| {
        anyhow::anyhow!(
            "--com-obl-rc-act {}: the bench models 0 (Position), 1 (Altitude), 4 (Land) and 5 (Hold); 2 (Manual), 3 (Return), 6 (Terminate) and 7 (Disarm) it does not",
            args.com_obl_rc_act
        )
    })?;
    let mut point_mass = VehicleParams::default().point_mass;
    // Room to catch up with a moving setpoint, as in config/sim.toml (3 m/s at 1 m/s).
    point_mass.max_speed_mps = point_mass.max_speed_mps.max(3.0 * args.speed_mps);
    let params = VehicleParams {
        mission_length_m: args.mission_m,
        speed_mps: args.speed_mps,
        mission_start_s: Some(args.start_after_s),
        point_mass,
        offboard_loss_action,
        rc: args.rc,
        faults: Faults {
            refuse_offboard: args.refuse_offboard,
            pilot_takeover_after_s: args.pilot_takeover_after_s,
            telemetry_loss_after_s: args.telemetry_loss_after_s,
            telemetry_gap_s: args.telemetry_gap_s,
            link_flap,
            reboot_after_s: args.reboot_after_s,
        },
        exit_when_done: args.exit_when_done,
        ..VehicleParams::default()
    };
    let at = |port| SocketAddr::new(args.host, port);
    let links = [
        LinkSpec {
            name: "onboard",
            bind: at(args.onboard_port),
            remote: Some(at(args.onboard_remote)),
        },
        LinkSpec {
            name: "ground-station",
            bind: at(args.gcs_port),
            remote: Some(at(args.gcs_remote)),
        },
    ];
    let mut vehicle = BenchVehicle::new(params);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    eprintln!(
        "px4-cas vehicle: onboard {} → {}, ground station {} → {}",
        links[0].bind,
        at(args.onboard_remote),
        links[1].bind,
        at(args.gcs_remote)
    );
    // The vehicle's clock starts with the shell, within a millisecond of this: the tests
    // put the daemon's log timestamps on the vehicle's clock with it.
    let boot_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let ended = runtime.block_on(udp::run(
        &mut vehicle,
        &links,
        Sender {
            system_id: SYSTEM_ID,
            component_id: COMPONENT_ID,
        },
        Duration::from_millis(5),
        Some(Duration::from_secs_f64(args.max_s)),
    ))?;
    let report = vehicle.report();
    for m in &report.modes {
        eprintln!("  {:7.2} s  {:<13} ({})", m.t_s, m.mode, m.cause);
    }
    match report.reached_s {
        Some(t) => eprintln!("  waypoint reached at {t:.2} s"),
        None => eprintln!("  waypoint not reached"),
    }
    if args.json {
        let mut value = serde_json::to_value(&report)?;
        value["ended"] = serde_json::to_value(ended)?;
        value["boot_unix_s"] = boot_unix_s.into();
        super::print_json(&value)?;
    }
    Ok(())
}
