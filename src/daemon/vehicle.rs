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

use mavlink::dialects::common::{MavLandedState, MavMessage, MavModeFlag};

use super::frames::{heading_from_yaw, project, yaw_from_quaternion, LatLon, Px4Mode};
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
}

fn at<T>(value: T, at_s: f64) -> Option<Stamped<T>> {
    Some(Stamped { value, at_s })
}

/// The vehicle as last reported.
#[derive(Clone, Debug, Default)]
pub struct Vehicle {
    pub heartbeat_s: Option<f64>,
    pub armed: bool,
    pub mode: Option<Px4Mode>,
    /// From EXTENDED_SYS_STATE, when PX4 sends it.
    pub on_ground: Option<bool>,
    pub local: Option<Stamped<Ned>>,
    pub yaw: Option<Stamped<f64>>,
    pub global: Option<Stamped<Geodetic>>,
    /// Ground velocity (east, north) from GLOBAL_POSITION_INT, m/s.
    pub velocity_mps: Option<(f64, f64)>,
    pub origin: Option<(Geodetic, OriginSource)>,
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
                let from_origin = matches!(self.origin, Some((_, OriginSource::GlobalOrigin)));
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
            _ => return false,
        }
        true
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
