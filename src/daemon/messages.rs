//! The MAVLink messages the daemon sends, built in one place so that the traps of the
//! mavlink crate's defaults (a bitflag's or enum's `Default` is its *first* value, not zero)
//! are handled once: every frame, mask and flag field is set explicitly.

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavCollisionAction, MavCollisionSrc, MavCollisionThreatLevel,
    MavDoRepositionFlags, MavFrame, MavMessage, MavModeFlag, MavSeverity, MavState, MavType,
    PositionTargetTypemask, COLLISION_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, STATUSTEXT_DATA,
};

use super::config::Ids;
use super::frames::{LatLon, Px4Mode};

/// SET_POSITION_TARGET_LOCAL_NED type_mask for position + velocity feed-forward + yaw
/// (acceleration and yaw rate ignored): 0x09C0.
pub const POSITION_VELOCITY_YAW_MASK: u16 = 0x09C0;

/// A position + velocity + yaw target in PX4's LOCAL_NED. The velocity is the feed-forward
/// of a moving reference (PX4 adds its position correction to it), zero for a fixed point.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Setpoint {
    pub north_m: f64,
    pub east_m: f64,
    pub down_m: f64,
    pub yaw_rad: f64,
    pub north_mps: f64,
    pub east_mps: f64,
    /// Down positive, as LOCAL_NED's z (a climb is negative).
    pub down_mps: f64,
}

impl Setpoint {
    /// Holding `at` (LOCAL_NED) facing `yaw_rad`: no velocity feed-forward.
    pub fn hold(at: (f64, f64, f64), yaw_rad: f64) -> Setpoint {
        Setpoint {
            north_m: at.0,
            east_m: at.1,
            down_m: at.2,
            yaw_rad,
            north_mps: 0.0,
            east_mps: 0.0,
            down_mps: 0.0,
        }
    }
}

/// Our 1 Hz HEARTBEAT: an onboard controller, not an autopilot.
pub fn heartbeat(active: bool) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: if active {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// MAV_CMD_DO_SET_MODE with PX4's main and sub mode as small floats (not the packed word).
pub fn set_mode(vehicle: Ids, mode: Px4Mode, confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
        param2: f32::from(mode.main),
        param3: f32::from(mode.sub),
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: vehicle.system_id,
        target_component: vehicle.component_id,
        confirmation,
    })
}

/// MAV_CMD_DO_REPOSITION as COMMAND_INT (lat/lon in 1e-7 degrees, altitude AMSL, m): PX4
/// switches to AUTO.LOITER (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) and flies there at its
/// default speed, keeping its yaw.
pub fn reposition(vehicle: Ids, to: LatLon, alt_m: f64) -> MavMessage {
    let (x, y) = to.to_e7();
    MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: -1.0,
        param2: MavDoRepositionFlags::MAV_DO_REPOSITION_FLAGS_CHANGE_MODE.bits() as f32,
        param3: 0.0,
        param4: f32::NAN,
        x,
        y,
        z: alt_m as f32,
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: vehicle.system_id,
        target_component: vehicle.component_id,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        current: 0,
        autocontinue: 0,
    })
}

/// MAV_CMD_SET_MESSAGE_INTERVAL: PX4 streams `message_id` every `interval_us` on this link.
pub fn message_interval(
    vehicle: Ids,
    message_id: u32,
    interval_us: f32,
    confirmation: u8,
) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: message_id as f32,
        param2: interval_us,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: vehicle.system_id,
        target_component: vehicle.component_id,
        confirmation,
    })
}

/// A position + velocity + yaw setpoint in MAV_FRAME_LOCAL_NED.
pub fn setpoint(vehicle: Ids, time_boot_ms: u32, sp: &Setpoint) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: sp.north_m as f32,
        y: sp.east_m as f32,
        z: sp.down_m as f32,
        vx: sp.north_mps as f32,
        vy: sp.east_mps as f32,
        vz: sp.down_mps as f32,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: sp.yaw_rad as f32,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(POSITION_VELOCITY_YAW_MASK),
        target_system: vehicle.system_id,
        target_component: vehicle.component_id,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// Bytes of text in one STATUSTEXT.
pub const STATUSTEXT_LEN: usize = 50;

/// STATUSTEXT as MAVLink 2 sends a text of any length: up to 50 bytes in one message with
/// `id` 0; longer, in chunks of 50 bytes (cut at character boundaries) sharing a nonzero
/// `id`, `chunk_seq` from 0, the last one shorter than 50 bytes (an empty one follows a
/// text that fills its last chunk), so a ground station shows the whole text. One per
/// sender: it numbers the chunked texts it sends.
#[derive(Clone, Debug, Default)]
pub struct StatusTexts {
    last_id: u16,
}

impl StatusTexts {
    /// The messages that carry `text` (at most 255 chunks, 12,750 bytes; beyond is cut).
    pub fn encode(&mut self, severity: MavSeverity, text: &str) -> Vec<MavMessage> {
        let message = |piece: &str, id: u16, chunk_seq: u8| {
            MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: piece.into(),
                id,
                chunk_seq,
            })
        };
        if text.len() <= STATUSTEXT_LEN {
            return vec![message(text, 0, 0)];
        }
        let max_chunks = usize::from(u8::MAX);
        let mut pieces: Vec<&str> = Vec::new();
        let mut rest = text;
        while !rest.is_empty() && pieces.len() < max_chunks {
            let mut cut = rest.len().min(STATUSTEXT_LEN);
            while !rest.is_char_boundary(cut) {
                cut -= 1;
            }
            let (piece, tail) = rest.split_at(cut);
            pieces.push(piece);
            rest = tail;
        }
        if pieces.last().is_some_and(|p| p.len() == STATUSTEXT_LEN) && pieces.len() < max_chunks {
            pieces.push("");
        }
        self.last_id = self.last_id.checked_add(1).unwrap_or(1);
        let id = self.last_id;
        pieces
            .iter()
            .zip(0u8..)
            .map(|(piece, seq)| message(piece, id, seq))
            .collect()
    }
}

/// Puts chunked STATUSTEXTs back together, per sender and `id`; a chunk out of sequence
/// (one was lost) drops the text it belonged to. Holds at most [`Reassembly::MAX_OPEN`]
/// texts at once, forgetting the oldest.
#[derive(Clone, Debug, Default)]
pub struct Reassembly {
    /// (sender system, component, id), the next chunk_seq expected, the text so far.
    open: Vec<((u8, u8, u16), u8, String)>,
}

impl Reassembly {
    pub const MAX_OPEN: usize = 16;

    /// One STATUSTEXT from `(system, component)`: the whole text once it is complete.
    pub fn feed(&mut self, from: (u8, u8), t: &STATUSTEXT_DATA) -> Option<String> {
        let bytes: &[u8] = &t.text[..];
        let end = bytes.iter().position(|&b| b == 0);
        let piece = String::from_utf8_lossy(&bytes[..end.unwrap_or(bytes.len())]).into_owned();
        if t.id == 0 {
            return Some(piece);
        }
        let key = (from.0, from.1, t.id);
        let mut text = match (
            self.open.iter().position(|(k, _, _)| *k == key),
            t.chunk_seq,
        ) {
            (Some(i), seq) if self.open[i].1 == seq => self.open.remove(i).2,
            (Some(i), _) => {
                self.open.remove(i);
                return None;
            }
            (None, 0) => String::new(),
            (None, _) => return None,
        };
        text.push_str(&piece);
        if end.is_some() {
            return Some(text);
        }
        if self.open.len() == Self::MAX_OPEN {
            self.open.remove(0);
        }
        self.open.push((key, t.chunk_seq.wrapping_add(1), text));
        None
    }
}

/// What the COLLISION message reports about the threat.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Threat {
    pub icao: u32,
    pub time_to_closest_s: f64,
    pub closest_m: f64,
    pub altitude_delta_m: f64,
    /// Whether we are acting on it (MOVE_HORIZONTALLY) or only reporting it.
    pub acting: bool,
}

/// The MAVLink COLLISION message for a threat seen through ADS-B.
pub fn collision(threat: &Threat) -> MavMessage {
    MavMessage::COLLISION(COLLISION_DATA {
        id: threat.icao,
        time_to_minimum_delta: threat.time_to_closest_s as f32,
        altitude_minimum_delta: threat.altitude_delta_m as f32,
        horizontal_minimum_delta: threat.closest_m as f32,
        src: MavCollisionSrc::MAV_COLLISION_SRC_ADSB,
        action: if threat.acting {
            MavCollisionAction::MAV_COLLISION_ACTION_MOVE_HORIZONTALLY
        } else {
            MavCollisionAction::MAV_COLLISION_ACTION_REPORT
        },
        threat_level: MavCollisionThreatLevel::MAV_COLLISION_THREAT_LEVEL_HIGH,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explicit_fields_not_the_crates_defaults() {
        let ids = Ids {
            system_id: 1,
            component_id: 1,
        };
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) = setpoint(
            ids,
            5,
            &Setpoint {
                north_m: 1.0,
                east_m: 2.0,
                down_m: -10.0,
                yaw_rad: 0.5,
                north_mps: 0.8,
                east_mps: -0.6,
                down_mps: -1.5,
            },
        ) else {
            unreachable!()
        };
        assert_eq!(s.type_mask.bits(), 0x09C0);
        assert_eq!(
            (s.vx, s.vy, s.vz),
            (0.8, -0.6, -1.5),
            "a climb is up: negative z"
        );
        assert_eq!(s.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        let MavMessage::COMMAND_LONG(c) = set_mode(ids, Px4Mode::OFFBOARD, 0) else {
            unreachable!()
        };
        assert_eq!((c.param1, c.param2, c.param3), (1.0, 6.0, 0.0));
        let MavMessage::HEARTBEAT(h) = heartbeat(false) else {
            unreachable!()
        };
        assert!(h.base_mode.is_empty());
    }

    fn texts(messages: &[MavMessage]) -> Vec<(u16, u8, String)> {
        messages
            .iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(t) => {
                    (t.id, t.chunk_seq, t.text.to_str().unwrap().to_string())
                }
                _ => unreachable!(),
            })
            .collect()
    }

    /// The whole texts `asm` puts together from `messages`, sent by 1/191.
    fn heard(asm: &mut Reassembly, messages: &[MavMessage]) -> Vec<String> {
        messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => asm.feed((1, 191), t),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_long_statustext_goes_in_chunks_that_reassemble() {
        let mut out = StatusTexts::default();
        let short = out.encode(MavSeverity::MAV_SEVERITY_INFO, "CAS: monitoring");
        assert_eq!(texts(&short), vec![(0, 0, "CAS: monitoring".to_string())]);
        let long = format!("CAS: advisory: would turn {}", "é".repeat(47));
        assert_eq!(long.len(), 120);
        let chunks = out.encode(MavSeverity::MAV_SEVERITY_INFO, &long);
        let got = texts(&chunks);
        assert_eq!(
            got.iter().map(|c| (c.0, c.1)).collect::<Vec<_>>(),
            vec![(1, 0), (1, 1), (1, 2)]
        );
        assert!(
            got.iter().all(|c| c.2.len() <= STATUSTEXT_LEN),
            "cut at char boundaries"
        );
        let mut asm = Reassembly::default();
        assert_eq!(heard(&mut asm, &chunks), vec![long]);
        // Exactly 100 bytes: two full chunks and an empty one to end it; the next id.
        let full = out.encode(MavSeverity::MAV_SEVERITY_INFO, &"x".repeat(100));
        assert_eq!(
            texts(&full)
                .iter()
                .map(|c| (c.0, c.1, c.2.len()))
                .collect::<Vec<_>>(),
            vec![(2, 0, 50), (2, 1, 50), (2, 2, 0)]
        );
        assert_eq!(heard(&mut asm, &full), vec!["x".repeat(100)]);
    }

    #[test]
    fn a_lost_chunk_drops_its_text() {
        let mut out = StatusTexts::default();
        let chunks = out.encode(MavSeverity::MAV_SEVERITY_INFO, &"y".repeat(120));
        let mut asm = Reassembly::default();
        let MavMessage::STATUSTEXT(first) = &chunks[0] else {
            unreachable!()
        };
        let MavMessage::STATUSTEXT(third) = &chunks[2] else {
            unreachable!()
        };
        assert_eq!(asm.feed((1, 191), first), None);
        assert_eq!(asm.feed((1, 191), third), None, "chunk 1 was lost");
        assert!(asm.open.is_empty());
    }
}
