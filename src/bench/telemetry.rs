//! What the bench vehicle tells its links, and how often: the messages the daemon and the
//! injector read, at the rates PX4 SITL was recorded sending them (`../shared/fixtures`,
//! onboard link) or PX4's `normal` mode defaults (ground-station link).
//!
//! Every frame, mask and flag is set explicitly (the mavlink crate's `Default` of an enum
//! or bitflag is its first value). Positions go out through PX4's own projection
//! ([`crate::daemon::frames::reproject`]) so that the daemon's projection gets back the
//! vehicle's metres.

use mavlink::dialects::common::{
    MavAutopilot, MavFrame, MavLandedState, MavMessage, MavModeFlag, MavStandardMode, MavState,
    MavSysStatusSensor, MavType, MavVtolState, MissionState, PositionTargetTypemask, ATTITUDE_DATA,
    CURRENT_MODE_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA,
    HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MISSION_CURRENT_DATA, ODOMETRY_DATA,
    POSITION_TARGET_GLOBAL_INT_DATA, SYS_STATUS_DATA,
};

use super::vehicle::{Link, Out};
use crate::daemon::frames::{reproject, yaw_from_heading, LatLon, Px4Mode};
use crate::sim::vehicle::PointMass;

/// A snapshot of what the telemetry describes.
#[derive(Clone, Copy, Debug)]
pub struct State {
    pub time_boot_ms: u32,
    pub mode: Px4Mode,
    pub armed: bool,
    pub body: PointMass,
    /// Height above home and climb rate (up positive), m, m/s.
    pub up_m: f64,
    pub up_mps: f64,
    pub home: LatLon,
    pub home_alt_m: f64,
    /// Where the flight mode is taking the vehicle (paper frame from home, height above
    /// home, m): the mission's waypoint in AUTO.MISSION, PX4's POSITION_TARGET_GLOBAL_INT.
    pub target: (f64, f64, f64),
    pub mission_item: u16,
    /// An RC transmitter is connected.
    pub rc: bool,
}

/// The messages the vehicle streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Heartbeat,
    Attitude,
    GlobalPosition,
    LocalPosition,
    Odometry,
    ExtendedSysState,
    HomePosition,
    MissionCurrent,
    SysStatus,
    CurrentMode,
    PositionTarget,
}

/// PX4 SITL sent CURRENT_MODE every 2 s on both links (../shared/fixtures), not on a change.
pub const CURRENT_MODE_DEFAULT_S: f64 = 2.0;

impl Kind {
    /// Position and attitude: what stops when the telemetry-loss fault fires.
    fn is_position(self) -> bool {
        matches!(
            self,
            Kind::Attitude | Kind::GlobalPosition | Kind::LocalPosition | Kind::Odometry
        )
    }
}

struct Stream {
    kind: Kind,
    link: Link,
    period_s: f64,
    next_s: f64,
}

/// The schedule of every stream on every link.
pub struct Streams(Vec<Stream>);

impl Streams {
    /// PX4 SITL's rates: the onboard link as recorded (ATTITUDE 99 Hz, GLOBAL_POSITION_INT
    /// 49.5 Hz, LOCAL_POSITION_NED and ODOMETRY 29.7 Hz, EXTENDED_SYS_STATE and SYS_STATUS
    /// 4.9 Hz, HEARTBEAT and MISSION_CURRENT 1 Hz, HOME_POSITION 0.5 Hz); the GCS link at PX4's
    /// `normal` mode defaults for what a ground station needs.
    pub fn px4() -> Streams {
        use Kind::*;
        let onboard = [
            (Heartbeat, 1.0),
            (Attitude, 100.0),
            (GlobalPosition, 50.0),
            (LocalPosition, 30.0),
            (Odometry, 30.0),
            (ExtendedSysState, 5.0),
            (SysStatus, 5.0),
            (HomePosition, 0.5),
            (MissionCurrent, 1.0),
            (CurrentMode, 1.0 / CURRENT_MODE_DEFAULT_S),
            // 1 Hz, as PX4 SITL sent it on the onboard link (../shared/fixtures pcap).
            (PositionTarget, 1.0),
        ];
        let gcs = [
            (Heartbeat, 1.0),
            (Attitude, 20.0),
            (GlobalPosition, 5.0),
            (ExtendedSysState, 1.0),
            (SysStatus, 1.0),
            (CurrentMode, 1.0 / CURRENT_MODE_DEFAULT_S),
            (HomePosition, 0.5),
            (MissionCurrent, 1.0),
        ];
        let streams = onboard
            .iter()
            .map(|(k, hz)| (Link::Onboard, *k, *hz))
            .chain(gcs.iter().map(|(k, hz)| (Link::Gcs, *k, *hz)))
            .map(|(link, kind, hz)| Stream {
                kind,
                link,
                period_s: 1.0 / hz,
                next_s: 0.0,
            })
            .collect();
        Streams(streams)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for `kind` on `link`: every `period_s` from `now_s`,
    /// or never (`None`).
    pub fn set_period(&mut self, kind: Kind, link: Link, period_s: Option<f64>, now_s: f64) {
        for s in self
            .0
            .iter_mut()
            .filter(|s| s.kind == kind && s.link == link)
        {
            s.period_s = period_s.unwrap_or(f64::INFINITY);
            s.next_s = if period_s.is_some() {
                now_s
            } else {
                f64::INFINITY
            };
        }
    }

    /// Appends the messages due at `now_s`; a late poll sends each due stream once.
    /// `position_lost` silences position and attitude on the onboard link.
    pub fn due(&mut self, now_s: f64, state: &State, position_lost: bool, out: &mut Vec<Out>) {
        for s in &mut self.0 {
            if now_s < s.next_s {
                continue;
            }
            s.next_s = (s.next_s + s.period_s).max(now_s);
            if position_lost && s.link == Link::Onboard && s.kind.is_position() {
                continue;
            }
            out.push((s.link, message(s.kind, state)));
        }
    }
}

fn yaw(state: &State) -> f64 {
    yaw_from_heading(state.body.heading_rad)
}

/// One message of `kind` describing `state`.
pub fn message(kind: Kind, state: &State) -> MavMessage {
    let b = &state.body;
    // PX4's LOCAL_NED: x North, y East, z Down.
    let (north_m, east_m, down_m) = (b.y_m, b.x_m, -state.up_m);
    let (v_north, v_east) = (b.vy_mps, b.vx_mps);
    let time_boot_ms = state.time_boot_ms;
    match kind {
        Kind::Heartbeat => {
            let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if state.armed {
                base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: state.mode.custom_mode(),
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode,
                system_status: if state.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            })
        }
        Kind::CurrentMode => MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
            custom_mode: state.mode.custom_mode(),
            intended_custom_mode: state.mode.custom_mode(),
            standard_mode: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
        }),
        Kind::SysStatus => {
            // The sensor words PX4 SITL sent (../shared/fixtures: its RC receiver enabled,
            // neither present nor healthy); with an RC, present and healthy too.
            let rc = if state.rc {
                MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER.bits()
            } else {
                0
            };
            let word = |bits: u32| MavSysStatusSensor::from_bits_retain(bits | rc);
            MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: word(0x0300_402f),
                onboard_control_sensors_enabled: word(0x0301_402f),
                onboard_control_sensors_health: word(0x0320_883f),
                ..SYS_STATUS_DATA::default()
            })
        }
        Kind::Attitude => MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms,
            roll: 0.0,
            pitch: 0.0,
            yaw: yaw(state) as f32,
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
        }),
        Kind::GlobalPosition => {
            let (lat, lon) = reproject(state.home, east_m, north_m).to_e7();
            let hdg_cdeg = (yaw(state).to_degrees().rem_euclid(360.0) * 100.0).round() as u16;
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat,
                lon,
                alt: ((state.home_alt_m + state.up_m) * 1000.0).round() as i32,
                relative_alt: (state.up_m * 1000.0).round() as i32,
                vx: (v_north * 100.0).round() as i16,
                vy: (v_east * 100.0).round() as i16,
                vz: (-state.up_mps * 100.0).round() as i16,
                hdg: hdg_cdeg % 36_000,
            })
        }
        Kind::LocalPosition => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms,
            x: north_m as f32,
            y: east_m as f32,
            z: down_m as f32,
            vx: v_north as f32,
            vy: v_east as f32,
            vz: -state.up_mps as f32,
        }),
        Kind::Odometry => {
            let psi = yaw(state);
            let (s, c) = psi.sin_cos();
            let (half_s, half_c) = (psi / 2.0).sin_cos();
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: u64::from(time_boot_ms) * 1000,
                x: north_m as f32,
                y: east_m as f32,
                z: down_m as f32,
                q: [half_c as f32, 0.0, 0.0, half_s as f32],
                // PX4 sends ODOMETRY's velocity in the body frame (child frame BODY_FRD).
                vx: (v_north * c + v_east * s) as f32,
                vy: (-v_north * s + v_east * c) as f32,
                vz: -state.up_mps as f32,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
                pose_covariance: [f32::NAN; 21],
                velocity_covariance: [f32::NAN; 21],
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: 0,
                ..Default::default()
            })
        }
        Kind::ExtendedSysState => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
            landed_state: if state.up_m > 0.0 {
                MavLandedState::MAV_LANDED_STATE_IN_AIR
            } else {
                MavLandedState::MAV_LANDED_STATE_ON_GROUND
            },
        }),
        Kind::HomePosition => MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: state.home.to_e7().0,
            longitude: state.home.to_e7().1,
            altitude: (state.home_alt_m * 1000.0).round() as i32,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            q: [1.0, 0.0, 0.0, 0.0],
            approach_x: 0.0,
            approach_y: 0.0,
            approach_z: 0.0,
            time_usec: u64::from(time_boot_ms) * 1000,
        }),
        Kind::PositionTarget => {
            let (x_m, y_m, up_m) = state.target;
            let (lat_int, lon_int) = reproject(state.home, x_m, y_m).to_e7();
            MavMessage::POSITION_TARGET_GLOBAL_INT(POSITION_TARGET_GLOBAL_INT_DATA {
                time_boot_ms,
                lat_int,
                lon_int,
                alt: (state.home_alt_m + up_m) as f32,
                coordinate_frame: MavFrame::MAV_FRAME_GLOBAL,
                type_mask: PositionTargetTypemask::empty(),
                ..Default::default()
            })
        }
        Kind::MissionCurrent => MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: state.mission_item,
            total: 1,
            mission_state: if state.mission_item >= 1 {
                MissionState::MISSION_STATE_COMPLETE
            } else {
                MissionState::MISSION_STATE_ACTIVE
            },
            ..Default::default()
        }),
    }
}
