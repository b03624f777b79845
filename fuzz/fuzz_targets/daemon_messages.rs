//! Any sequence of decoded MAVLink messages — any sender, any field values (NaN, ±inf,
//! extremes), any spacing in time — fed to the daemon's core: it never panics and never
//! streams a setpoint whose position or yaw is not a finite number.
//!
//! Input: records of [time step ms, system id, component id, message kind, payload length,
//! payload]; the kind picks one of the messages the daemon reads, the payload is parsed as
//! MAVLink 2 (zero-extended, as on the wire).
#![no_main]

use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use mavlink::dialects::common::MavMessage;
use mavlink::{MavlinkVersion, Message};
use px4_cas::daemon::{Daemon, DaemonConfig, Outputs, Sender};
use px4_cas::encounter::policy::EncounterPolicy;

/// HEARTBEAT, SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
/// MISSION_CURRENT, GPS_GLOBAL_ORIGIN, COMMAND_ACK, HOME_POSITION, EXTENDED_SYS_STATE,
/// ADSB_VEHICLE, ODOMETRY.
const KINDS: [u32; 12] = [0, 1, 30, 32, 33, 42, 49, 77, 242, 245, 246, 331];

const POLICY: &[u8] = include_bytes!("../../policies/flight.json");

/// Parsed once: every run starts a fresh daemon on the same policy.
static PARSED: OnceLock<Arc<EncounterPolicy>> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let policy = PARSED.get_or_init(|| {
        Arc::new(
            EncounterPolicy::parse(Path::new("policies/flight.json"), POLICY)
                .expect("shipped policy"),
        )
    });
    let mut daemon = Daemon::new(&DaemonConfig::default(), policy.clone());
    let mut out = Outputs::default();
    let mut now = Duration::ZERO;
    let mut rest = data;
    while rest.len() >= 5 {
        let (head, tail) = rest.split_at(5);
        let len = usize::from(head[4]).min(tail.len());
        let (payload, tail) = tail.split_at(len);
        rest = tail;
        now += Duration::from_millis(u64::from(head[0]));
        let from = Sender {
            system_id: head[1],
            component_id: head[2],
        };
        let id = KINDS[usize::from(head[3]) % KINDS.len()];
        if let Ok(message) = MavMessage::parse(MavlinkVersion::V2, id, payload) {
            daemon.handle(now, from, &message, &mut out);
        }
        daemon.poll(now, &mut out);
        for m in &out.messages {
            if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = &m.message {
                assert!(
                    [sp.x, sp.y, sp.z, sp.yaw]
                        .iter()
                        .all(|v| v.is_finite()),
                    "non-finite setpoint {sp:?}"
                );
            }
        }
        out.clear();
    }
});
