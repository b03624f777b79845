//! Criterion benchmarks of the daemon's core (figures in docs/daemon.md):
//!
//! - `message → setpoint`: one telemetry message handled and the poll that streams the
//!   resulting setpoint, while avoiding with 100 ADS-B tracks; then the same through a
//!   decision tick (the worst case, a new setpoint computed);
//! - `decision tick`: the poll that classifies 100 tracks, steps the executor, runs the
//!   guidance and builds the recorder line;
//! - `flood report`: one ADS-B report from a new address into a full track table (the
//!   eviction's pass over the table), at the default 128 tracks and at the 4096 maximum.
//!
//! Criterion reports means; the p50/p99 of the latency are measured on 100 000 single
//! samples and printed, since the target (≤ 1 ms p99) is about the tail.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use mavlink::dialects::common::*;
use px4_cas::bench::flood::Flood;
use px4_cas::bench::injector::adsb_report;
use px4_cas::daemon::frames::{LatLon, EARTH_RADIUS_M};
use px4_cas::daemon::machine::Control;
use px4_cas::daemon::traffic::TrafficTable;
use px4_cas::daemon::vehicle::Geodetic;
use px4_cas::daemon::{Daemon, DaemonConfig, Outputs, Sender};
use px4_cas::encounter::policy::EncounterPolicy;

const PX4: Sender = Sender {
    system_id: 1,
    component_id: 1,
};
const LAT0_DEG: f64 = 47.3977446;
const LON0_DEG: f64 = 8.5455937;

fn geodetic(north_m: f64, east_m: f64) -> (i32, i32) {
    let lat = LAT0_DEG + (north_m / EARTH_RADIUS_M).to_degrees();
    let lon = LON0_DEG + (east_m / (EARTH_RADIUS_M * LAT0_DEG.to_radians().cos())).to_degrees();
    ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
}

fn telemetry(north_m: f64) -> [MavMessage; 3] {
    let (lat, lon) = geodetic(north_m, 0.0);
    [
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            lat,
            lon,
            alt: 499_000,
            ..Default::default()
        }),
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x: north_m as f32,
            z: -10.0,
            ..Default::default()
        }),
        MavMessage::ATTITUDE(ATTITUDE_DATA::default()),
    ]
}

fn heartbeat(custom_mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn adsb(icao: u32, north_m: f64, east_m: f64) -> MavMessage {
    // Southbound at 1 m/s.
    MavMessage::ADSB_VEHICLE(adsb_report(
        icao,
        geodetic(north_m, east_m),
        499_000,
        18_000,
        1.0,
    ))
}

/// A daemon in OFFBOARD avoiding one near intruder, with 99 more tracks around; the time.
fn avoiding() -> (Daemon, f64) {
    let policy =
        EncounterPolicy::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/default.json"))
            .expect("the shipped policy");
    let mut d = Daemon::new(&DaemonConfig::default(), Arc::new(policy));
    let mut out = Outputs::default();
    let at = |t: f64| Duration::from_secs_f64(t);
    let home = MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude: (LAT0_DEG * 1e7) as i32,
        longitude: (LON0_DEG * 1e7) as i32,
        altitude: 489_000,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    });
    let mut t = 0.0;
    d.handle(at(t), PX4, &home, &mut out);
    d.handle(at(t), PX4, &heartbeat(0x0404_0000), &mut out);
    while d.control() != Control::Engaging {
        t += 0.02;
        for m in telemetry(0.0) {
            d.handle(at(t), PX4, &m, &mut out);
        }
        for i in 0..100u32 {
            let (n, e) = if i == 0 {
                (8.0, 1.0)
            } else {
                (200.0 + f64::from(i), 50.0)
            };
            d.handle(at(t), PX4, &adsb(i + 1, n, e), &mut out);
        }
        d.poll(at(t), &mut out);
        out.clear();
        assert!(t < 5.0, "engages");
    }
    d.handle(at(t), PX4, &heartbeat(0x0006_0000), &mut out);
    assert_eq!(d.control(), Control::Avoiding, "{:?}", out.notices);
    assert_eq!(d.traffic.len(), 100);
    (d, t)
}

/// Feeds fresh telemetry at `t` and polls; returns whether a setpoint left the core.
fn step(d: &mut Daemon, t: f64, out: &mut Outputs) -> bool {
    out.clear();
    let now = Duration::from_secs_f64(t);
    d.handle(now, PX4, &telemetry(0.0)[1], out);
    d.poll(now, out);
    out.messages
        .iter()
        .any(|o| matches!(o.message, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)))
}

/// Keeps the other samples and tracks fresh so the watchdog stays quiet.
fn refresh(d: &mut Daemon, t: f64, out: &mut Outputs) {
    let now = Duration::from_secs_f64(t);
    for m in telemetry(0.0) {
        d.handle(now, PX4, &m, out);
    }
    for i in 0..100u32 {
        let (n, e) = if i == 0 {
            (8.0, 1.0)
        } else {
            (200.0 + f64::from(i), 50.0)
        };
        d.handle(now, PX4, &adsb(i + 1, n, e), out);
    }
    d.handle(now, PX4, &heartbeat(0x0006_0000), out);
}

fn percentiles(name: &str, mut samples: Vec<Duration>) {
    samples.sort();
    let p = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize];
    eprintln!(
        "{name}: p50 {:.2} µs, p99 {:.2} µs, max {:.2} µs over {} samples",
        p(0.5).as_secs_f64() * 1e6,
        p(0.99).as_secs_f64() * 1e6,
        p(1.0).as_secs_f64() * 1e6,
        samples.len()
    );
}

/// p50/p99 of single message → setpoint samples, streaming polls and decision polls
/// apart.
fn tail_latencies(period: f64, out: &mut Outputs) {
    let (mut d, mut t) = avoiding();
    // When the policy releases (the intruder never moves in this set-up), start again,
    // untimed.
    let (mut streamed, mut decided) = (vec![], vec![]);
    while streamed.len() + decided.len() < 100_000 {
        t += period;
        refresh(&mut d, t, out);
        let start = Instant::now();
        let sent = step(&mut d, t, out);
        let took = start.elapsed();
        if !sent || d.control() != Control::Avoiding {
            (d, t) = avoiding();
            continue;
        }
        if out.records.is_empty() {
            streamed.push(took);
        } else {
            decided.push(took);
        }
    }
    percentiles("message → setpoint (streaming poll)", streamed);
    percentiles("message → setpoint (through a decision tick)", decided);
}

fn message_to_setpoint(c: &mut Criterion) {
    let mut out = Outputs::default();
    let period = 0.105; // a setpoint due at every step (0.1 s would hit float ties)
                        // `cargo test --all-targets` runs each benchmark once; the tail needs a real run.
    if std::env::args().any(|a| a == "--bench") {
        tail_latencies(period, &mut out);
    }
    let (mut d, mut t) = avoiding();
    c.bench_function("message → setpoint (streaming poll, 100 tracks)", |b| {
        b.iter_custom(|iterations| {
            let mut total = Duration::ZERO;
            for _ in 0..iterations {
                t += period;
                refresh(&mut d, t, &mut out);
                if d.control() != Control::Avoiding {
                    (d, t) = avoiding();
                }
                let start = Instant::now();
                black_box(step(&mut d, t, &mut out));
                total += start.elapsed();
            }
            total
        })
    });
}

/// The second up to the next tick as the shell lives it: fresh inputs and a poll every
/// 0.2 s (untimed), so that the watchdog stays quiet and the poll at the new `t` is a
/// decision tick, not a fallback.
fn quiet_second(d: &mut Daemon, t: &mut f64, out: &mut Outputs) {
    for k in (1..=4).rev() {
        let between = *t + 1.0 - 0.2 * f64::from(k);
        refresh(d, between, out);
        d.poll(Duration::from_secs_f64(between), out);
    }
    *t += 1.0;
    refresh(d, *t, out);
}

fn decision_tick(c: &mut Criterion) {
    let (mut d, mut t) = avoiding();
    let mut out = Outputs::default();
    c.bench_function("decision tick (100 tracks, avoiding)", |b| {
        b.iter_custom(|iterations| {
            let mut total = Duration::ZERO;
            for _ in 0..iterations {
                quiet_second(&mut d, &mut t, &mut out);
                if d.control() != Control::Avoiding {
                    (d, t) = avoiding();
                    quiet_second(&mut d, &mut t, &mut out);
                }
                out.clear();
                let start = Instant::now();
                d.poll(Duration::from_secs_f64(t), &mut out);
                total += start.elapsed();
                debug_assert_eq!(out.records.len(), 1, "one decision per poll, 1 s apart");
                debug_assert!(out.notices.is_empty(), "a quiet tick: {:?}", out.notices);
            }
            total
        })
    });
}

/// A full table of `max_tracks` one-off tracks within 2 km, and 10 s of a 10 000/s flood to
/// feed it.
fn flooded_table(max_tracks: usize) -> (TrafficTable, Vec<ADSB_VEHICLE_DATA>) {
    let config = DaemonConfig::default();
    let mut table = TrafficTable::new(&px4_cas::daemon::config::Traffic {
        max_tracks,
        ..config.traffic
    });
    let mut flood = Flood::new(10_000.0, 2_000.0, 1);
    let mut reports = vec![];
    flood.due(0.0, home().at, 499_000, &mut reports);
    flood.due(10.0, home().at, 499_000, &mut reports);
    for r in &reports[..max_tracks] {
        let _ = table.update(0.0, Some(home()), Some((0.0, 0.0)), r);
    }
    assert_eq!(table.len(), max_tracks);
    (table, reports[max_tracks..].to_vec())
}

fn home() -> Geodetic {
    Geodetic {
        at: LatLon {
            lat_deg: LAT0_DEG,
            lon_deg: LON0_DEG,
        },
        alt_m: 489.0,
    }
}

fn flood_report(c: &mut Criterion) {
    for max_tracks in [128, 4096] {
        let (mut table, reports) = flooded_table(max_tracks);
        let mut next = reports.iter().cycle();
        c.bench_function(
            &format!("flood report into a full table ({max_tracks} tracks)"),
            |b| {
                b.iter(|| {
                    let r = next.next().expect("cycles");
                    black_box(table.update(0.5, Some(home()), Some((0.0, 0.0)), r))
                })
            },
        );
    }
}

criterion_group!(benches, message_to_setpoint, decision_tick, flood_report);
criterion_main!(benches);
