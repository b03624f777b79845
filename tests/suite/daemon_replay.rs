//! Replay of real PX4 output through the daemon's core in advisory mode, on the log's own
//! clock: `tests/fixtures/px4-sitl-opposite-unequipped.tlog` (75 s of PX4 SITL's onboard
//! link during an unavoided opposite-flight encounter; see tests/fixtures/README.md).
//!
//! The core must track the vehicle and the intruder from PX4's real rates, fields and
//! frames, skip the messages it does not use (ids 8, 380, 410, 411, 436 among them), and see the intruder on the
//! RIGHT at the fixture's t = 27.73 s within one decision tick, saying what it would have
//! commanded — while sending no command at all.

use std::path::Path;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavlinkVersion, Message};
use px4_cas::daemon::config::Mode;
use px4_cas::daemon::record::TickRecord;
use px4_cas::daemon::traffic::Rejections;
use px4_cas::daemon::{Daemon, DaemonConfig, Outputs, Sender};
use px4_cas::encounter::policy::EncounterPolicy;

const INTRUDER: u32 = 0x4840D6;

/// One tlog record: time (µs since the epoch), sender, message id and payload.
struct Frame<'a> {
    t_us: u64,
    sender: Sender,
    message_id: u32,
    payload: &'a [u8],
}

/// Splits a tlog (8-byte big-endian µs timestamp, then one raw MAVLink frame) into frames.
fn frames(bytes: &[u8]) -> Vec<Frame<'_>> {
    let mut out = vec![];
    let mut i = 0;
    while i + 8 + 12 <= bytes.len() {
        let t_us = u64::from_be_bytes(bytes[i..i + 8].try_into().unwrap());
        let f = &bytes[i + 8..];
        assert_eq!(f[0], 0xFD, "MAVLink 2 frame at byte {}", i + 8);
        let len = usize::from(f[1]);
        let signed = f[2] & 1 != 0;
        let total = 10 + len + 2 + if signed { 13 } else { 0 };
        out.push(Frame {
            t_us,
            sender: Sender {
                system_id: f[5],
                component_id: f[6],
            },
            message_id: u32::from_le_bytes([f[7], f[8], f[9], 0]),
            payload: &f[10..10 + len],
        });
        i += 8 + total;
    }
    assert_eq!(i, bytes.len(), "the log ends on a frame boundary");
    out
}

struct Replay {
    records: Vec<TickRecord>,
    notices: Vec<(f64, String)>,
    commands: usize,
    collisions: usize,
    decoded: usize,
    /// Frames the mavlink crate cannot decode: skipped, as `recv()` skips them.
    unknown: usize,
    /// Frames of the ids pymavlink 2.4.50 does not know (fixture README), fed to the core.
    newer: usize,
}

/// Message ids in the log that the fixture's README calls unknown to pymavlink's common
/// dialect; mavlink 0.21's common dialect knows them, and the core must ignore them.
const NEWER_THAN_PYMAVLINK: [u32; 5] = [8, 380, 410, 411, 436];

fn replay() -> Replay {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(root.join("tests/fixtures/px4-sitl-opposite-unequipped.tlog"))
        .expect("the fixture is in the repository");
    let policy = EncounterPolicy::load(&root.join("policies/default.json")).unwrap();
    let config = DaemonConfig {
        mode: Mode::Advisory,
        ..DaemonConfig::default()
    };
    let mut daemon = Daemon::new(&config, std::sync::Arc::new(policy));
    let frames = frames(&bytes);
    let t0_us = frames[0].t_us;
    let mut out = Outputs::default();
    let mut r = Replay {
        records: vec![],
        notices: vec![],
        commands: 0,
        collisions: 0,
        decoded: 0,
        unknown: 0,
        newer: 0,
    };
    for f in &frames {
        let now = Duration::from_micros(f.t_us - t0_us);
        match MavMessage::parse(MavlinkVersion::V2, f.message_id, f.payload) {
            Ok(message) => {
                r.decoded += 1;
                r.newer += usize::from(NEWER_THAN_PYMAVLINK.contains(&f.message_id));
                daemon.handle(now, f.sender, &message, &mut out);
            }
            Err(_) => r.unknown += 1,
        }
        daemon.poll(now, &mut out);
        for o in out.messages.drain(..) {
            match o.message {
                MavMessage::COMMAND_LONG(_) | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_) => {
                    r.commands += 1
                }
                MavMessage::COLLISION(_) => r.collisions += 1,
                _ => {}
            }
        }
        r.records.append(&mut out.records);
        r.notices
            .extend(out.notices.drain(..).map(|n| (now.as_secs_f64(), n.text)));
    }
    r
}

#[test]
fn replay_of_real_px4_output_sees_the_intruder_on_the_right_at_27_7_s() {
    let r = replay();
    assert_eq!(r.decoded + r.unknown, 31_197);
    assert!(
        r.newer > 0,
        "messages the daemon does not use reached it and were skipped"
    );

    // The vehicle is tracked: pose from about the first second, the mission from 15.9 s.
    let tracked = r.records.iter().filter(|x| x.own.is_some()).count();
    assert!(tracked >= 70, "{tracked} ticks with own pose");
    let mission = r
        .records
        .iter()
        .find(|x| x.mode.as_deref() == Some("AUTO.MISSION"))
        .unwrap();
    assert!((15.9..17.0).contains(&mission.t_s), "{}", mission.t_s);
    assert!(
        r.records.iter().any(|x| x.mission_item.is_some()),
        "mission progress"
    );

    // The intruder is tracked from its second report (16.91 s; the first is at 16.41 s),
    // first seen far beyond `traffic.first_sight_min_m` and never refused.
    let first_track = r
        .records
        .iter()
        .find(|x| x.tracks.iter().any(|t| t.icao == INTRUDER))
        .unwrap();
    assert!(
        (16.9..17.95).contains(&first_track.t_s),
        "{}",
        first_track.t_s
    );
    let (own, track) = (first_track.own.unwrap(), &first_track.tracks[0]);
    let first_m = (track.x_m - own.x_m).hypot(track.y_m - own.y_m);
    eprintln!(
        "intruder first in a record at t = {:.2} s, {first_m:.1} m away",
        first_track.t_s
    );
    let first_sight_min_m = DaemonConfig::default().traffic.first_sight_min_m;
    assert!(first_m > first_sight_min_m + 5.0, "{first_m} m");
    let rejected = r.records.last().unwrap().rejected;
    // PX4 SITL sends its own Remote ID (OPEN_DRONE_ID_LOCATION, id_or_mac all 0) at 1 Hz
    // for a transmitter: counted as ours, not traffic, and nothing else refused.
    assert_eq!(
        rejected,
        Rejections {
            own_remote_id: rejected.own_remote_id,
            ..Default::default()
        },
        "nothing refused: {rejected:?}"
    );
    assert!(rejected.own_remote_id >= 70, "{rejected:?}");

    // Detected on the right at 27.73 s: at once, since a first detection does not wait for
    // the decision clock (27.63 s here: the track is propagated between 2 Hz reports).
    let detection = r
        .records
        .iter()
        .find(|x| x.observation.as_deref().is_some_and(|o| o != "N"))
        .unwrap();
    assert_eq!(detection.observation.as_deref(), Some("R"));
    assert_eq!(detection.threat.as_ref().map(|t| t.icao), Some(INTRUDER));
    assert!(
        (27.73 - 0.2..=27.73 + 0.2).contains(&detection.t_s),
        "detected at {}",
        detection.t_s
    );
    let distance_m = detection.threat.as_ref().unwrap().distance_m;
    assert!((8.0..=10.0).contains(&distance_m), "{distance_m} m");

    // What it would have commanded: the policy's turn and a setpoint one step ahead.
    let setpoint = detection
        .setpoint
        .expect("a setpoint it would have streamed");
    let own = detection.own_local.unwrap();
    let step_m = (setpoint.north_m - own.north_m).hypot(setpoint.east_m - own.east_m);
    assert!((step_m - 1.0).abs() < 1e-6, "one model step: {step_m} m");
    eprintln!(
        "detected at t = {:.2} s: {:?} at {:.2} m; would turn {} to N {:.2} E {:.2} yaw {:.3} rad",
        detection.t_s,
        detection.observation.as_deref().unwrap(),
        distance_m,
        detection.action.unwrap(),
        setpoint.north_m,
        setpoint.east_m,
        setpoint.yaw_rad
    );
    assert!(
        r.notices
            .iter()
            .any(|(t, n)| *t == detection.t_s
                && n.starts_with("CAS advisory: ICAO 4840D6 RIGHT, would")),
        "{:?}",
        r.notices
    );
    assert!(r.collisions > 0, "COLLISION reported");
    assert_eq!(r.commands, 0, "advisory: nothing commanded");
    assert!(
        r.records
            .iter()
            .all(|x| x.watchdog.tripped.is_none() || x.t_s < 1.0),
        "real PX4 rates keep the watchdog quiet: {:?}",
        r.records
            .iter()
            .find(|x| x.watchdog.tripped.is_some() && x.t_s >= 1.0)
            .map(|x| (x.t_s, x.watchdog.tripped))
    );
}
