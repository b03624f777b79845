//! The links' gate: what a frame must pass before the state machine sees it, and the
//! signing of what goes out — sans-IO, so the tests drive it with a simulated clock.
//!
//! Per link (`[links.autopilot]`, `[[links.extra]]`): the signature check ([`Verifier`],
//! unless `signing = "off"`), then the sender against the allow-list of the message's
//! class ([`Class`]). Every frame is counted, once, as accepted or under the reason it was
//! dropped ([`LinkCounters`]); the counters go into `run --json` and a log line when they
//! change ([`Gate::report`], at most every [`REPORT_PERIOD_S`]). Outgoing messages get the
//! link's sequence number and, unless signing is off, its signature ([`Gate::encode`]).

use std::time::Duration;

use mavlink::dialects::common::{
    MavMessage, ADSB_VEHICLE_DATA, OPEN_DRONE_ID_BASIC_ID_DATA, OPEN_DRONE_ID_LOCATION_DATA,
};
use mavlink::{MAVLinkMessageRaw, MavHeader, Message as _, MessageData as _};

use super::config::{Allow, DaemonConfig, Link, Links, Signing};
use super::machine::Sender;
use super::signing::{frame, timestamp_10us, Check, Signer, Verifier};

/// The log line about dropped frames comes at most this often.
pub const REPORT_PERIOD_S: f64 = 10.0;

/// Which allow-list a message is checked against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Class {
    /// Everything believed about the vehicle: every message not in the other two classes.
    Telemetry,
    /// COMMAND_ACK (the answers to our mode requests), COMMAND_LONG, COMMAND_INT.
    Commands,
    /// ADSB_VEHICLE, and Remote ID heard from other aircraft: OPEN_DRONE_ID_LOCATION and
    /// OPEN_DRONE_ID_BASIC_ID ([`TRAFFIC_MESSAGE_IDS`]).
    Traffic,
}

/// The message ids of [`Class::Traffic`], for those who judge a frame before decoding it
/// (the shell sheds traffic first under a flood).
pub const TRAFFIC_MESSAGE_IDS: [u32; 3] = [
    ADSB_VEHICLE_DATA::ID,
    OPEN_DRONE_ID_LOCATION_DATA::ID,
    OPEN_DRONE_ID_BASIC_ID_DATA::ID,
];

impl Class {
    pub fn of(message: &MavMessage) -> Class {
        match message {
            MavMessage::COMMAND_ACK(_)
            | MavMessage::COMMAND_LONG(_)
            | MavMessage::COMMAND_INT(_) => Class::Commands,
            MavMessage::ADSB_VEHICLE(_)
            | MavMessage::OPEN_DRONE_ID_LOCATION(_)
            | MavMessage::OPEN_DRONE_ID_BASIC_ID(_) => Class::Traffic,
            _ => Class::Telemetry,
        }
    }
}

/// Why a frame was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// No signature on a `require` link (MAVLink 1 frames included).
    Unsigned,
    BadSignature,
    Replayed,
    /// A new signed stream while the verifier's table is full.
    StreamsFull,
    /// The payload does not parse, or the system id needs 32 bits.
    Undecodable,
    /// The sender is not on the class's allow-list.
    NotAllowed(Class),
}

/// What one link saw, for `run --json` and the logs. `received` = `accepted` + every drop
/// counter; `unsigned` counts unsigned frames also when they are accepted (`signing = "sign"`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LinkCounters {
    pub address: String,
    pub signing: Signing,
    pub received: u64,
    pub accepted: u64,
    pub unsigned: u64,
    pub bad_signature: u64,
    pub replayed: u64,
    pub streams_full: u64,
    pub undecodable: u64,
    pub ignored_telemetry: u64,
    pub ignored_commands: u64,
    pub ignored_traffic: u64,
}

impl LinkCounters {
    /// Every counter but `received` and `accepted`, named as in the JSON.
    fn reasons(&self) -> [(&'static str, u64); 8] {
        [
            ("unsigned", self.unsigned),
            ("bad_signature", self.bad_signature),
            ("replayed", self.replayed),
            ("streams_full", self.streams_full),
            ("undecodable", self.undecodable),
            ("ignored_telemetry", self.ignored_telemetry),
            ("ignored_commands", self.ignored_commands),
            ("ignored_traffic", self.ignored_traffic),
        ]
    }

    fn count(&mut self, rejection: Rejection) {
        *match rejection {
            Rejection::Unsigned => &mut self.unsigned,
            Rejection::BadSignature => &mut self.bad_signature,
            Rejection::Replayed => &mut self.replayed,
            Rejection::StreamsFull => &mut self.streams_full,
            Rejection::Undecodable => &mut self.undecodable,
            Rejection::NotAllowed(Class::Telemetry) => &mut self.ignored_telemetry,
            Rejection::NotAllowed(Class::Commands) => &mut self.ignored_commands,
            Rejection::NotAllowed(Class::Traffic) => &mut self.ignored_traffic,
        } += 1;
    }
}

/// One link's side of the gate.
#[derive(Debug)]
struct Endpoint {
    settings: Link,
    verifier: Option<Verifier>,
    signer: Option<Signer>,
    sequence: u8,
    counters: LinkCounters,
}

impl Endpoint {
    fn allowed(&self, class: Class) -> &[Allow] {
        match class {
            Class::Telemetry => &self.settings.telemetry_from,
            Class::Commands => &self.settings.commands_from,
            Class::Traffic => &self.settings.traffic_from,
        }
    }

    fn admit(
        &mut self,
        now_10us: u64,
        raw: &MAVLinkMessageRaw,
    ) -> Result<(Sender, MavMessage), Rejection> {
        match (raw, self.verifier.as_mut()) {
            (_, None) => {}
            (MAVLinkMessageRaw::V1(_), Some(_)) => self.check(Check::Unsigned)?,
            (MAVLinkMessageRaw::V2(frame), Some(verifier)) => {
                let check = verifier.check(now_10us, frame);
                self.check(check)?;
            }
        }
        let system_id = u8::try_from(raw.system_id()).map_err(|_| Rejection::Undecodable)?;
        let message = MavMessage::parse(raw.version(), raw.message_id(), raw.payload())
            .map_err(|_| Rejection::Undecodable)?;
        let class = Class::of(&message);
        let component_id = raw.component_id();
        if !self
            .allowed(class)
            .iter()
            .any(|a| a.admits(system_id, component_id))
        {
            return Err(Rejection::NotAllowed(class));
        }
        Ok((
            Sender {
                system_id,
                component_id,
            },
            message,
        ))
    }

    /// The signature verdict under this link's setting.
    fn check(&mut self, check: Check) -> Result<(), Rejection> {
        match check {
            Check::Accepted => Ok(()),
            Check::Unsigned if self.settings.signing == Signing::Sign => {
                self.counters.unsigned += 1;
                Ok(())
            }
            Check::Unsigned => Err(Rejection::Unsigned),
            Check::BadSignature => Err(Rejection::BadSignature),
            Check::Replayed => Err(Rejection::Replayed),
            Check::StreamsFull => Err(Rejection::StreamsFull),
        }
    }
}

/// Every link's gate, indexed like the shell's links (0: the autopilot).
#[derive(Debug)]
pub struct Gate {
    identity: MavHeader,
    links: Vec<Endpoint>,
    /// When the last report went out, and what it reported.
    reported: Option<(f64, Vec<LinkCounters>)>,
}

impl Gate {
    /// The gate for `config`'s links; signing links need their key loaded
    /// ([`DaemonConfig::load`] does it).
    pub fn new(config: &DaemonConfig) -> Result<Gate, String> {
        let links = config
            .links
            .all()
            .enumerate()
            .map(|(index, link)| {
                let key = match (link.signing, &link.key) {
                    (Signing::Off, _) => None,
                    (_, Some(key)) => Some(key.clone()),
                    (signing, None) => {
                        return Err(format!(
                            "{}: signing = {signing:?} but no key was loaded from {}",
                            Links::section(index),
                            link.key_file.display()
                        ))
                    }
                };
                // The link id in our signatures is the link's index.
                let link_id = u8::try_from(index).map_err(|_| "more than 256 links".to_string())?;
                Ok(Endpoint {
                    verifier: key.clone().map(Verifier::new),
                    signer: key.map(|k| Signer::new(k, link_id)),
                    sequence: 0,
                    counters: LinkCounters {
                        address: link.address.clone(),
                        signing: link.signing,
                        ..LinkCounters::default()
                    },
                    settings: link.clone(),
                })
            })
            .collect::<Result<_, String>>()?;
        Ok(Gate {
            identity: MavHeader {
                system_id: config.identity.system_id.into(),
                component_id: config.identity.component_id,
                sequence: 0,
            },
            links,
            reported: None,
        })
    }

    /// Lets a frame received on `link` at wall time `unix` (since the Unix epoch) through to
    /// the state machine, or says why not; counts it either way.
    pub fn admit(
        &mut self,
        link: usize,
        unix: Duration,
        raw: &MAVLinkMessageRaw,
    ) -> Result<(Sender, MavMessage), Rejection> {
        let endpoint = &mut self.links[link];
        endpoint.counters.received += 1;
        let verdict = endpoint.admit(timestamp_10us(unix), raw);
        match verdict {
            Ok(_) => endpoint.counters.accepted += 1,
            Err(rejection) => endpoint.counters.count(rejection),
        }
        verdict
    }

    /// `message` as the frame to send on `link` at wall time `unix`: our ids, the link's next
    /// sequence number, signed unless the link's signing is off.
    pub fn encode(
        &mut self,
        link: usize,
        unix: Duration,
        message: &MavMessage,
    ) -> MAVLinkMessageRaw {
        let endpoint = &mut self.links[link];
        let header = MavHeader {
            sequence: endpoint.sequence,
            ..self.identity
        };
        endpoint.sequence = endpoint.sequence.wrapping_add(1);
        // After every timestamp accepted on this link too: a peer whose clock is ahead of
        // ours must not see our stream as a replay.
        let newest = endpoint.verifier.as_ref().map_or(0, Verifier::newest_10us);
        let now_10us = timestamp_10us(unix).max(newest);
        let signer = endpoint.signer.as_mut().map(|s| (s, now_10us));
        MAVLinkMessageRaw::V2(frame(header, message, signer))
    }

    /// Each link's counters.
    pub fn counters(&self) -> Vec<LinkCounters> {
        self.links.iter().map(|l| l.counters.clone()).collect()
    }

    /// A log line about dropped (or accepted unsigned) frames if any counter of a reason
    /// changed since the last line and that was at least [`REPORT_PERIOD_S`] before `now_s`.
    pub fn report(&mut self, now_s: f64) -> Option<String> {
        let counters = self.counters();
        let changed = |old: &[LinkCounters]| {
            old.iter()
                .zip(&counters)
                .any(|(a, b)| a.reasons() != b.reasons())
        };
        match &self.reported {
            Some((at_s, old)) if now_s - at_s < REPORT_PERIOD_S || !changed(old) => return None,
            None if !changed(&vec![LinkCounters::default(); counters.len()]) => return None,
            _ => {}
        }
        let line = counters
            .iter()
            .enumerate()
            .filter(|(_, c)| c.reasons().iter().any(|(_, n)| *n > 0))
            .map(|(index, c)| {
                let reasons: Vec<String> = c
                    .reasons()
                    .iter()
                    .filter(|(_, n)| *n > 0)
                    .map(|(name, n)| format!("{name} {n}"))
                    .collect();
                format!(
                    "link {index} {}: received {}, accepted {}, {}",
                    c.address,
                    c.received,
                    c.accepted,
                    reasons.join(", ")
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
        self.reported = Some((now_s, counters));
        Some(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::config::Ids;
    use crate::daemon::signing::Key;
    use mavlink::dialects::common::{COMMAND_ACK_DATA, HEARTBEAT_DATA};

    const KEY: [u8; 32] = [9; 32];
    const T0: Duration = Duration::from_secs(1_767_225_600);

    fn config(signing: Signing) -> DaemonConfig {
        let mut config = DaemonConfig::default();
        config.links.autopilot.signing = signing;
        config.links.autopilot.key = Some(Key::new(KEY));
        config
    }

    /// `message` from `system_id`/`component_id`, signed by `signer` at `T0` if given.
    fn from(
        system_id: u32,
        component_id: u8,
        message: &MavMessage,
        signer: Option<&mut Signer>,
    ) -> MAVLinkMessageRaw {
        let header = MavHeader {
            system_id,
            component_id,
            sequence: 0,
        };
        let signer = signer.map(|s| (s, timestamp_10us(T0)));
        MAVLinkMessageRaw::V2(frame(header, message, signer))
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    #[test]
    fn require_drops_every_unauthenticated_frame_and_counts_why() {
        let mut gate = Gate::new(&config(Signing::Require)).unwrap();
        let mut px4 = Signer::new(Key::new(KEY), 0);
        let mut forger = Signer::new(Key::new([1; 32]), 0);
        let good = from(1, 1, &heartbeat(), Some(&mut px4));
        assert!(gate.admit(0, T0, &good).is_ok());
        assert_eq!(gate.admit(0, T0, &good).unwrap_err(), Rejection::Replayed);
        let unsigned = from(1, 1, &heartbeat(), None);
        assert_eq!(
            gate.admit(0, T0, &unsigned).unwrap_err(),
            Rejection::Unsigned
        );
        let forged = from(1, 1, &heartbeat(), Some(&mut forger));
        assert_eq!(
            gate.admit(0, T0, &forged).unwrap_err(),
            Rejection::BadSignature
        );
        let c = &gate.counters()[0];
        assert_eq!(
            (
                c.received,
                c.accepted,
                c.unsigned,
                c.bad_signature,
                c.replayed
            ),
            (4, 1, 1, 1, 1)
        );
    }

    #[test]
    fn sign_accepts_unsigned_frames_and_counts_them() {
        let mut gate = Gate::new(&config(Signing::Sign)).unwrap();
        let mut forger = Signer::new(Key::new([1; 32]), 0);
        assert!(gate.admit(0, T0, &from(1, 1, &heartbeat(), None)).is_ok());
        let forged = from(1, 1, &heartbeat(), Some(&mut forger));
        assert_eq!(
            gate.admit(0, T0, &forged).unwrap_err(),
            Rejection::BadSignature
        );
        let c = &gate.counters()[0];
        assert_eq!(
            (c.received, c.accepted, c.unsigned, c.bad_signature),
            (2, 1, 1, 1)
        );
    }

    #[test]
    fn off_checks_nothing_and_signs_nothing() {
        let mut gate = Gate::new(&DaemonConfig::default()).unwrap();
        let mut forger = Signer::new(Key::new([1; 32]), 0);
        assert!(gate
            .admit(0, T0, &from(1, 1, &heartbeat(), Some(&mut forger)))
            .is_ok());
        let MAVLinkMessageRaw::V2(out) = gate.encode(0, T0, &heartbeat()) else {
            panic!("v2")
        };
        assert_eq!(out.incompatibility_flags(), 0);
    }

    #[test]
    fn senders_are_checked_per_class() {
        let mut config = DaemonConfig::default();
        config.links.autopilot.traffic_from = vec![Allow::exactly(Ids {
            system_id: 1,
            component_id: 1,
        })];
        let mut gate = Gate::new(&config).unwrap();
        let adsb = MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA::default());
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA::default());
        assert_eq!(
            gate.admit(0, T0, &from(2, 1, &heartbeat(), None))
                .unwrap_err(),
            Rejection::NotAllowed(Class::Telemetry)
        );
        assert_eq!(
            gate.admit(0, T0, &from(1, 2, &ack, None)).unwrap_err(),
            Rejection::NotAllowed(Class::Commands)
        );
        assert_eq!(
            gate.admit(0, T0, &from(255, 190, &adsb, None)).unwrap_err(),
            Rejection::NotAllowed(Class::Traffic)
        );
        let (sender, _) = gate.admit(0, T0, &from(1, 1, &ack, None)).unwrap();
        assert_eq!((sender.system_id, sender.component_id), (1, 1));
        let c = &gate.counters()[0];
        assert_eq!(
            (
                c.ignored_telemetry,
                c.ignored_commands,
                c.ignored_traffic,
                c.accepted
            ),
            (1, 1, 1, 1)
        );
    }

    #[test]
    fn remote_id_is_traffic_like_adsb() {
        let traffic = [
            MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA::default()),
            MavMessage::OPEN_DRONE_ID_LOCATION(OPEN_DRONE_ID_LOCATION_DATA::default()),
            MavMessage::OPEN_DRONE_ID_BASIC_ID(OPEN_DRONE_ID_BASIC_ID_DATA::default()),
        ];
        for (message, id) in traffic.iter().zip(TRAFFIC_MESSAGE_IDS) {
            assert_eq!(Class::of(message), Class::Traffic);
            assert_eq!(message.message_id(), id);
        }
        // Only from the traffic_from senders, counted as ignored_traffic otherwise.
        let mut config = DaemonConfig::default();
        config.links.autopilot.traffic_from = vec![Allow::exactly(Ids {
            system_id: 1,
            component_id: 1,
        })];
        let mut gate = Gate::new(&config).unwrap();
        for message in &traffic {
            assert_eq!(
                gate.admit(0, T0, &from(255, 190, message, None))
                    .unwrap_err(),
                Rejection::NotAllowed(Class::Traffic)
            );
            assert!(gate.admit(0, T0, &from(1, 1, message, None)).is_ok());
        }
        // A status outside MAV_ODID_STATUS (byte 52 of the payload) does not decode: the
        // gate's `undecodable`, before the traffic table sees it.
        let mut payload = [0u8; OPEN_DRONE_ID_LOCATION_DATA::ENCODED_LEN];
        payload[52] = 9;
        let id = OPEN_DRONE_ID_LOCATION_DATA::ID;
        assert!(MavMessage::parse(mavlink::MavlinkVersion::V2, id, &payload).is_err());
        payload[52] = 2; // airborne
        assert!(MavMessage::parse(mavlink::MavlinkVersion::V2, id, &payload).is_ok());
        let c = &gate.counters()[0];
        assert_eq!((c.ignored_traffic, c.accepted), (3, 3));
    }

    #[test]
    fn outgoing_frames_are_signed_in_sequence_and_verify() {
        let mut gate = Gate::new(&config(Signing::Require)).unwrap();
        let mut px4 = Verifier::new(Key::new(KEY));
        for sequence in 0..3u8 {
            let MAVLinkMessageRaw::V2(out) = gate.encode(0, T0, &heartbeat()) else {
                panic!("v2")
            };
            assert_eq!(out.sequence(), sequence);
            assert_eq!((out.system_id(), out.component_id()), (1, 191));
            assert_eq!(px4.check(timestamp_10us(T0), &out), Check::Accepted);
        }
    }

    #[test]
    fn reports_come_on_changes_at_most_every_10_s() {
        let mut gate = Gate::new(&config(Signing::Require)).unwrap();
        let unsigned = from(1, 1, &heartbeat(), None);
        assert_eq!(gate.report(0.0), None, "nothing dropped yet");
        gate.admit(0, T0, &unsigned).unwrap_err();
        let line = gate.report(1.0).unwrap();
        assert_eq!(
            line,
            "link 0 udpin:127.0.0.1:14540: received 1, accepted 0, unsigned 1"
        );
        gate.admit(0, T0, &unsigned).unwrap_err();
        assert_eq!(gate.report(10.9), None, "rate limited");
        assert!(gate.report(11.0).unwrap().contains("unsigned 2"));
        assert_eq!(gate.report(30.0), None, "no change");
    }

    #[test]
    fn a_signing_link_without_its_key_is_refused() {
        let mut config = config(Signing::Require);
        config.links.autopilot.key = None;
        let e = Gate::new(&config).unwrap_err();
        assert!(e.contains("links.autopilot"), "{e}");
    }
}
