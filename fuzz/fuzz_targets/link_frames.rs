//! Frames arriving on the daemon's links — well-formed or not, signed with our key, another
//! key or not at all, replayed, corrupted, or any bytes — through the mavlink crate's frame
//! decoder (as `recv_raw` hands them over) into the links' gate: a `require` link, a `sign`
//! link and an unsigned one. The gate never panics, counts every frame exactly once, and
//! lets no frame without a valid signature through the `require` link.
//!
//! Input: records of [op, time step ms, system id, component id, message kind, length,
//! bytes]. `op` picks the link (bits 0–1), signing with our key (bit 2) or another (bit 3),
//! sending the bytes as they are (bit 4), flipping one byte (bit 5, at bytes[0]) and sending
//! the previous datagram again (bit 6). Otherwise the bytes are the payload of the kind.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion, Message as _};
use px4_cas::daemon::config::{Link, Signing};
use px4_cas::daemon::gate::Gate;
use px4_cas::daemon::signing::{frame, timestamp_10us, Check, Key, Signer, Verifier};
use px4_cas::daemon::DaemonConfig;

/// HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT, COMMAND_LONG, COMMAND_ACK, ADSB_VEHICLE.
const KINDS: [u32; 6] = [0, 30, 33, 76, 77, 246];
const KEY: [u8; 32] = [42; 32];
/// 2026-01-01 00:00 UTC.
const T0: Duration = Duration::from_secs(1_767_225_600);

fn config() -> DaemonConfig {
    let mut config = DaemonConfig::default();
    config.links.autopilot.signing = Signing::Require;
    config.links.autopilot.key = Some(Key::new(KEY));
    config.links.extra = vec![
        Link {
            address: "udpin:127.0.0.1:14541".into(),
            signing: Signing::Sign,
            key: Some(Key::new(KEY)),
            ..Link::default()
        },
        Link {
            address: "udpin:127.0.0.1:14542".into(),
            ..Link::default()
        },
    ];
    config
}

fuzz_target!(|data: &[u8]| {
    let mut gate = Gate::new(&config()).expect("keys given");
    let (mut ours, mut theirs) = (
        Signer::new(Key::new(KEY), 0),
        Signer::new(Key::new([7; 32]), 0),
    );
    // What the require link's verifier would say, kept beside the gate's.
    let mut oracle = Verifier::new(Key::new(KEY));
    let mut now = T0;
    let mut previous: Vec<u8> = vec![];
    let mut frames = [0u64; 3];
    let mut rest = data;
    while rest.len() >= 6 {
        let (head, tail) = rest.split_at(6);
        let len = usize::from(head[5]).min(tail.len());
        let (bytes, tail) = tail.split_at(len);
        rest = tail;
        let (op, link) = (head[0], usize::from(head[0] & 3) % 3);
        now += Duration::from_millis(u64::from(head[1]));
        let mut datagram = if op & 0x40 != 0 {
            previous.clone()
        } else if op & 0x10 != 0 {
            bytes.to_vec()
        } else {
            let id = KINDS[usize::from(head[4]) % KINDS.len()];
            let Ok(message) = MavMessage::parse(MavlinkVersion::V2, id, bytes) else {
                continue;
            };
            let header = MavHeader {
                system_id: head[2].into(),
                component_id: head[3],
                sequence: 0,
            };
            let signer = match op & 0x0c {
                0 => None,
                0x04 => Some(&mut ours),
                _ => Some(&mut theirs),
            };
            let signer = signer.map(|s| (s, timestamp_10us(now)));
            frame(header, &message, signer).raw_bytes().to_vec()
        };
        if op & 0x20 != 0 {
            if let Some(&at) = bytes.first() {
                let i = usize::from(at) % datagram.len().max(1);
                if let Some(b) = datagram.get_mut(i) {
                    *b ^= 0x01;
                }
            }
        }
        let mut reader = MavlinkReader::new(&datagram[..]);
        while let Ok(raw) = reader.read_raw_message::<MavMessage>(MavlinkVersion::V2) {
            frames[link] += 1;
            let admitted = gate.admit(link, now, &raw).is_ok();
            if link == 0 {
                let valid = match &raw {
                    MAVLinkMessageRaw::V1(_) => false,
                    MAVLinkMessageRaw::V2(f) => {
                        oracle.check(timestamp_10us(now), f) == Check::Accepted
                    }
                };
                assert!(
                    !admitted || valid,
                    "a frame through require without a valid signature"
                );
            }
        }
        previous = std::mem::take(&mut datagram);
    }
    for (link, c) in gate.counters().iter().enumerate() {
        assert_eq!(c.received, frames[link]);
        let drops = c.bad_signature
            + c.replayed
            + c.streams_full
            + c.undecodable
            + c.ignored_telemetry
            + c.ignored_commands
            + c.ignored_traffic
            + if link == 0 { c.unsigned } else { 0 };
        assert_eq!(c.received, c.accepted + drops, "link {link}: {c:?}");
    }
});
