//! The MAVLink messages the daemon sends, built in one place so that the traps of the
//! mavlink crate's defaults (a bitflag's or enum's `Default` is its *first* value, not zero)
//! are handled once: every frame, mask and flag field is set explicitly.

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavCollisionAction, MavCollisionSrc, MavCollisionThreatLevel, MavFrame,
    MavMessage, MavModeFlag, MavSeverity, MavState, MavType, PositionTargetTypemask,
    COLLISION_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
    STATUSTEXT_DATA,
};

use super::config::Ids;
use super::frames::Px4Mode;

/// SET_POSITION_TARGET_LOCAL_NED type_mask for position + yaw (velocity, acceleration and
/// yaw rate ignored): 0x09F8.
pub const POSITION_YAW_MASK: u16 = 0x09F8;

/// A position + yaw target in PX4's LOCAL_NED.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Setpoint {
    pub north_m: f64,
    pub east_m: f64,
    pub down_m: f64,
    pub yaw_rad: f64,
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

/// A position + yaw setpoint in MAV_FRAME_LOCAL_NED.
pub fn setpoint(vehicle: Ids, time_boot_ms: u32, sp: &Setpoint) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: sp.north_m as f32,
        y: sp.east_m as f32,
        z: sp.down_m as f32,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: sp.yaw_rad as f32,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(POSITION_YAW_MASK),
        target_system: vehicle.system_id,
        target_component: vehicle.component_id,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// STATUSTEXT, cut to the 50 characters one message holds.
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut cut = String::new();
    for c in text.chars() {
        if cut.len() + c.len_utf8() > 50 {
            break;
        }
        cut.push(c);
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: cut.as_str().into(),
        id: 0,
        chunk_seq: 0,
    })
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
            },
        ) else {
            unreachable!()
        };
        assert_eq!(s.type_mask.bits(), 0x09F8);
        assert_eq!(s.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        let MavMessage::COMMAND_LONG(c) = set_mode(ids, Px4Mode::OFFBOARD, 0) else {
            unreachable!()
        };
        assert_eq!((c.param1, c.param2, c.param3), (1.0, 6.0, 0.0));
        let MavMessage::HEARTBEAT(h) = heartbeat(false) else {
            unreachable!()
        };
        assert!(h.base_mode.is_empty());
        let MavMessage::STATUSTEXT(t) = statustext(MavSeverity::MAV_SEVERITY_INFO, &"x".repeat(80))
        else {
            unreachable!()
        };
        assert_eq!(t.text.to_str().map(str::len), Ok(50));
    }
}
