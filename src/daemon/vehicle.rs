//! What the autopilot tells us about own vehicle, validated where it enters.
//!
//! Only messages from the autopilot's system and component are believed (a ground station's
//! HEARTBEAT says nothing about the vehicle's mode). NaN, infinite or out-of-range fields
//! are dropped, so a bad sample is as if it had not arrived and the watchdog sees the
//! telemetry go stale instead of the classifier seeing garbage.
//!
//! Local position and yaw come from ODOMETRY when PX4 sends it (position and attitude of one
//! estimator sample in one message) or else from LOCAL_POSITION_NED + ATTITUDE; both are fed
//! by the same EKF in PX4, so they are interchangeable sample by sample. The classifier's
//! horizontal position comes from GLOBAL_POSITION_INT projected about the reference point,
//! the same projection the ADS-B traffic gets, so that the relative geometry (what the
//! sensor model sees) carries no offset between PX4's local and global frames.
//!
//! A reboot of the autopilot shows as its `time_boot_ms` going backwards
//! ([`Vehicle::rebooted_by`]): what was believed about the vehicle before (origin, mode,
//! positions) belongs to a flight controller that no longer holds it.

use mavlink::dialects::common::{MavFrame, MavLandedState, MavMessage, MavModeFlag};

use super::frames::{heading_from_yaw, project, reproject, yaw_from_quaternion, LatLon, Px4Mode};
use crate::encounter::geometry::Pose;

/// A value with the time it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamped<T> {
    pub value: T,
    pub at_s: f64,
}

/// PX4's LOCAL_NED position, metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Ned {
    pub north_m: f64,
    pub east_m: f64,
    pub down_m: f64,
}

/// Where PX4 is taking the vehicle: the position, and its altitude above mean sea level when
/// the message's frame gives one (absolute, or relative to a home already heard).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub at: LatLon,
    pub alt_m: Option<f64>,
}

/// A target's altitude above mean sea level from its frame: absolute, or relative to home
/// (`home_alt_m`, when heard); `None` for any other frame. PX4 sends MAV_FRAME_GLOBAL_INT,
/// which MAVLink has since deprecated for its synonym MAV_FRAME_GLOBAL.
#[allow(deprecated)]
fn target_alt_m(frame: MavFrame, alt_m: f64, home_alt_m: Option<f64>) -> Option<f64> {
    match frame {
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => Some(alt_m),
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
            home_alt_m.map(|home| home + alt_m)
        }
        _ => None,
    }
    .filter(|a| a.is_finite())
}

/// A geodetic position with altitude above mean sea level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geodetic {
    pub at: LatLon,
    pub alt_m: f64,
}

/// Where the reference point of the paper frame came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum OriginSource {
    /// GPS_GLOBAL_ORIGIN: PX4's local frame origin.
    GlobalOrigin,
    /// HOME_POSITION, used until (or unless) GPS_GLOBAL_ORIGIN arrives.
    Home,
    /// PX4's local origin worked out from GLOBAL_POSITION_INT and LOCAL_POSITION_NED (or
    /// ODOMETRY) that arrived together: the first telemetry gives it, so traffic counts
    /// from the first report after a (re)start instead of waiting seconds for
    /// HOME_POSITION. GPS_GLOBAL_ORIGIN, the same point from PX4 itself, replaces it;
    /// HOME_POSITION (which may be elsewhere) does not.
    Derived,
}

/// GLOBAL_POSITION_INT and the local position arriving at most this far apart describe the
/// same moment closely enough to give the local origin (10 cm at 1 m/s).
const ORIGIN_PAIR_S: f64 = 0.1;

fn at<T>(value: T, at_s: f64) -> Option<Stamped<T>> {
    Some(Stamped { value, at_s })
}

/// The vehicle as last reported.
#[derive(Clone, Debug, Default)]
pub struct Vehicle {
    pub heartbeat_s: Option<f64>,
    pub armed: bool,
    pub mode: Option<Px4Mode>,
    /// When the mode was last reported (HEARTBEAT or CURRENT_MODE).
    pub mode_s: Option<f64>,
    /// From EXTENDED_SYS_STATE, when PX4 sends it.
    pub on_ground: Option<bool>,
    pub local: Option<Stamped<Ned>>,
    pub yaw: Option<Stamped<f64>>,
    pub global: Option<Stamped<Geodetic>>,
    /// Ground velocity (east, north) from GLOBAL_POSITION_INT, m/s.
    pub velocity_mps: Option<(f64, f64)>,
    pub origin: Option<(Geodetic, OriginSource)>,
    /// Home's altitude (HOME_POSITION), AMSL, m: what the floor is measured from.
    pub home_alt_m: Option<f64>,
    /// Where PX4's flight mode is taking the vehicle (POSITION_TARGET_GLOBAL_INT, 1 Hz): in
    /// AUTO.MISSION, the current waypoint.
    pub target: Option<Stamped<Target>>,
    /// MISSION_CURRENT.seq.
    pub mission_item: Option<u16>,
    /// The latest `time_boot_ms` the autopilot stamped a message with.
    pub boot_ms: Option<u32>,
}

/// A `time_boot_ms` this far behind the latest one is a reboot, not two samples out of order
/// (PX4 stamps each stream with its own sample's time, tens of milliseconds apart at most).
pub const REBOOT_BACKWARDS_MS: u32 = 1000;

/// The autopilot's clock as a message carries it (the messages that carry `time_boot_ms`).
fn time_boot_ms(message: &MavMessage) -> Option<u32> {
    match message {
        MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
        MavMessage::GLOBAL_POSITION_INT(g) => Some(g.time_boot_ms),
        MavMessage::LOCAL_POSITION_NED(p) => Some(p.time_boot_ms),
        _ => None,
    }
}

fn finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl Vehicle {
    /// The autopilot's clock in `message` and the latest one before it, if `message` says
    /// the autopilot rebooted since (its clock went back by more than
    /// [`REBOOT_BACKWARDS_MS`]). A `time_boot_ms` wrapping after 49.7 days reads as one too.
    pub fn rebooted_by(&self, message: &MavMessage) -> Option<(u32, u32)> {
        let (before, now) = (self.boot_ms?, time_boot_ms(message)?);
        (u64::from(now) + u64::from(REBOOT_BACKWARDS_MS) < u64::from(before))
            .then_some((before, now))
    }

    /// Takes in one message from the autopilot; returns whether it was one of ours.
    pub fn update(&mut self, now_s: f64, message: &MavMessage) -> bool {
        if let Some(t) = time_boot_ms(message) {
            self.boot_ms = Some(self.boot_ms.map_or(t, |b| b.max(t)));
        }
        match message {
            MavMessage::HEARTBEAT(h) => {
                self.heartbeat_s = Some(now_s);
                self.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                self.mode = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                    .then(|| Px4Mode::from_custom_mode(h.custom_mode));
                self.mode_s = Some(now_s);
            }
            // The same custom-mode word as the HEARTBEAT's (docs/daemon.md: the daemon asks
            // for it at 10 Hz); 0 is "unknown".
            MavMessage::CURRENT_MODE(m) if m.custom_mode != 0 => {
                self.mode = Some(Px4Mode::from_custom_mode(m.custom_mode));
                self.mode_s = Some(now_s);
            }
            MavMessage::ODOMETRY(o) => {
                if finite(&[o.x, o.y, o.z]) {
                    self.local = at(
                        Ned {
                            north_m: o.x.into(),
                            east_m: o.y.into(),
                            down_m: o.z.into(),
                        },
                        now_s,
                    );
                }
                if finite(&o.q) && o.q.iter().any(|c| *c != 0.0) {
                    self.yaw = at(yaw_from_quaternion(o.q), now_s);
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) if finite(&[p.x, p.y, p.z]) => {
                self.local = at(
                    Ned {
                        north_m: p.x.into(),
                        east_m: p.y.into(),
                        down_m: p.z.into(),
                    },
                    now_s,
                );
            }
            MavMessage::ATTITUDE(a) if a.yaw.is_finite() => {
                self.yaw = at(f64::from(a.yaw), now_s);
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                if let Some(p) = LatLon::from_e7(g.lat, g.lon) {
                    self.global = at(
                        Geodetic {
                            at: p,
                            alt_m: f64::from(g.alt) / 1000.0,
                        },
                        now_s,
                    );
                    self.velocity_mps = Some((f64::from(g.vy) / 100.0, f64::from(g.vx) / 100.0));
                }
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                if let Some(p) = LatLon::from_e7(o.latitude, o.longitude) {
                    let alt_m = f64::from(o.altitude) / 1000.0;
                    self.origin = Some((Geodetic { at: p, alt_m }, OriginSource::GlobalOrigin));
                }
            }
            MavMessage::HOME_POSITION(h) => {
                self.home_alt_m = Some(f64::from(h.altitude) / 1000.0);
                let from_origin = matches!(
                    self.origin,
                    Some((_, OriginSource::GlobalOrigin | OriginSource::Derived))
                );
                if let (Some(p), false) = (LatLon::from_e7(h.latitude, h.longitude), from_origin) {
                    let alt_m = f64::from(h.altitude) / 1000.0;
                    self.origin = Some((Geodetic { at: p, alt_m }, OriginSource::Home));
                }
            }
            MavMessage::EXTENDED_SYS_STATE(s) => {
                self.on_ground = match s.landed_state {
                    MavLandedState::MAV_LANDED_STATE_UNDEFINED => None,
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND => Some(true),
                    _ => Some(false),
                };
            }
            MavMessage::MISSION_CURRENT(m) => self.mission_item = Some(m.seq),
            MavMessage::POSITION_TARGET_GLOBAL_INT(p) => {
                if let Some(to) = LatLon::from_e7(p.lat_int, p.lon_int) {
                    let alt_m = target_alt_m(p.coordinate_frame, f64::from(p.alt), self.home_alt_m);
                    self.target = at(Target { at: to, alt_m }, now_s);
                }
            }
            _ => return false,
        }
        self.derive_origin();
        true
    }

    /// With no reference point yet, PX4's local origin from a global and a local position
    /// of the same moment: the global position moved back by the local offset.
    fn derive_origin(&mut self) {
        let (None, Some(global), Some(local)) = (self.origin, self.global, self.local) else {
            return;
        };
        if (global.at_s - local.at_s).abs() > ORIGIN_PAIR_S {
            return;
        }
        let (north_m, east_m) = (local.value.north_m, local.value.east_m);
        let at = reproject(global.value.at, -east_m, -north_m);
        let alt_m = global.value.alt_m + local.value.down_m;
        self.origin = Some((Geodetic { at, alt_m }, OriginSource::Derived));
    }

    /// Own pose in the paper frame (metres from the reference point), if everything it
    /// needs has arrived.
    pub fn pose(&self) -> Option<Pose> {
        let (origin, _) = self.origin?;
        let global = self.global?;
        let (x_m, y_m) = project(origin.at, global.value.at);
        Some(Pose::new(x_m, y_m, heading_from_yaw(self.yaw?.value)))
    }

    /// Height above the reference point, metres.
    pub fn up_m(&self) -> Option<f64> {
        Some(self.global?.value.alt_m - self.origin?.0.alt_m)
    }

    /// Height above home (PX4's local origin until HOME_POSITION is heard), m.
    pub fn height_above_home_m(&self) -> Option<f64> {
        let home_alt_m = self.home_alt_m.or(self.origin.map(|(o, _)| o.alt_m))?;
        Some(self.global?.value.alt_m - home_alt_m)
    }

    /// Age of the oldest of the samples the daemon flies on (local and global position,
    /// yaw); `None` until all have arrived once.
    pub fn telemetry_age_s(&self, now_s: f64) -> Option<f64> {
        let oldest = [self.local?.at_s, self.global?.at_s, self.yaw?.at_s]
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        Some(now_s - oldest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{ATTITUDE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA};

    #[test]
    #[allow(deprecated)]
    fn a_targets_altitude_is_read_from_absolute_and_home_relative_frames_only() {
        let home = Some(480.0);
        assert_eq!(
            target_alt_m(MavFrame::MAV_FRAME_GLOBAL_INT, 490.0, home),
            Some(490.0)
        );
        assert_eq!(
            target_alt_m(MavFrame::MAV_FRAME_GLOBAL, 490.0, None),
            Some(490.0)
        );
        assert_eq!(
            target_alt_m(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 10.0, home),
            Some(490.0)
        );
        assert_eq!(
            target_alt_m(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT, 10.0, None),
            None
        );
        assert_eq!(
            target_alt_m(MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT, 10.0, home),
            None
        );
        assert_eq!(
            target_alt_m(MavFrame::MAV_FRAME_GLOBAL, f64::NAN, home),
            None
        );
    }

    #[test]
    fn nan_samples_are_dropped() {
        let mut v = Vehicle::default();
        let good = MavMessage::ATTITUDE(ATTITUDE_DATA {
            yaw: 0.5,
            ..Default::default()
        });
        v.update(1.0, &good);
        let bad = MavMessage::ATTITUDE(ATTITUDE_DATA {
            yaw: f32::NAN,
            ..Default::default()
        });
        v.update(2.0, &bad);
        assert_eq!(
            v.yaw,
            Some(Stamped {
                value: 0.5,
                at_s: 1.0
            })
        );
        let bad = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x: f32::INFINITY,
            ..Default::default()
        });
        v.update(2.0, &bad);
        assert_eq!(v.local, None);
    }

    #[test]
    fn a_clock_going_back_more_than_a_second_is_a_reboot() {
        let attitude = |time_boot_ms| {
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                yaw: 0.5,
                ..Default::default()
            })
        };
        let mut v = Vehicle::default();
        assert_eq!(v.rebooted_by(&attitude(5)), None, "nothing to compare with");
        v.update(0.0, &attitude(20_000));
        v.update(0.0, &attitude(19_970));
        assert_eq!(
            v.boot_ms,
            Some(20_000),
            "out of order by 30 ms: the latest stays"
        );
        assert_eq!(v.rebooted_by(&attitude(19_001)), None);
        assert_eq!(v.rebooted_by(&attitude(120)), Some((20_000, 120)));
        assert_eq!(
            v.rebooted_by(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
            None
        );
    }

    #[test]
    fn the_first_telemetry_gives_the_local_origin_and_px4s_own_replaces_it() {
        use mavlink::dialects::common::{
            GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA, HOME_POSITION_DATA,
        };
        let origin = LatLon {
            lat_deg: 47.397_744_6,
            lon_deg: 8.545_593_7,
        };
        // 20 m North, 5 m East of the origin, 10 m above it (489.1 m AMSL).
        let here = reproject(origin, 5.0, 20.0);
        let (lat, lon) = here.to_e7();
        let global = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            lat,
            lon,
            alt: 499_100,
            ..Default::default()
        });
        let local = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x: 20.0,
            y: 5.0,
            z: -10.0,
            ..Default::default()
        });
        let mut v = Vehicle::default();
        v.update(1.0, &global);
        v.update(1.5, &local);
        assert_eq!(v.origin, None, "0.5 s apart: not the same moment");
        v.update(1.52, &global);
        let (o, source) = v.origin.expect("derived");
        assert_eq!(source, OriginSource::Derived);
        let (e, n) = project(origin, o.at);
        assert!(e.abs() < 0.02 && n.abs() < 0.02, "{e} {n}");
        assert!((o.alt_m - 489.1).abs() < 1e-6);
        let (hl, hn) = reproject(origin, 30.0, 0.0).to_e7();
        v.update(
            2.0,
            &MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: hl,
                longitude: hn,
                ..Default::default()
            }),
        );
        assert_eq!(
            v.origin.unwrap().1,
            OriginSource::Derived,
            "home is not the origin"
        );
        let (ol, on) = origin.to_e7();
        v.update(
            3.0,
            &MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude: ol,
                longitude: on,
                altitude: 489_100,
                ..Default::default()
            }),
        );
        assert_eq!(v.origin.unwrap().1, OriginSource::GlobalOrigin);
    }

    #[test]
    fn heartbeat_gives_armed_and_mode() {
        let mut v = Vehicle::default();
        v.update(
            0.0,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0x0404_0000,
                base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                    | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                ..Default::default()
            }),
        );
        assert!(v.armed);
        assert_eq!(v.mode, Some(Px4Mode::MISSION));
    }
}
