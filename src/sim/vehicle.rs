//! A multicopter point mass that tracks position setpoints the way PX4's multicopter
//! position controller does, for flights closer to the paper's jMAVSim runs than the ideal
//! discrete step — and for the bench vehicle, which tracks the daemon's setpoints with the
//! very same code.
//!
//! The controller is PX4's cascade (MulticopterPositionControl): a velocity command from
//! the position error plus the setpoint's velocity feed-forward (gain `MPC_XY_P`), clamped
//! to the maximum speed; an acceleration from the velocity error (gain `MPC_XY_VEL_P_ACC`),
//! clamped to the maximum acceleration. Yaw slews to the setpoint's yaw at a limited rate
//! (`MPC_YAWRAUTO_MAX`). Positions and headings are in the paper's frame (x East, y North,
//! heading from East counter-clockwise).

use serde::{Deserialize, Serialize};

use crate::encounter::geometry::wrap_angle;

/// Limits and gains of the point mass (defaults: PX4's multicopter parameters).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointMassParams {
    /// Horizontal speed limit, m/s (`MPC_XY_VEL_MAX` is 12; 3 suits a 1 m/s mission).
    pub max_speed_mps: f64,
    /// Horizontal acceleration limit, m/s² (`MPC_ACC_HOR`).
    pub max_accel_mps2: f64,
    /// Yaw rate limit, rad/s (`MPC_YAWRAUTO_MAX`, 45°/s).
    pub max_yaw_rate_rad_s: f64,
    /// Position error → velocity, 1/s (`MPC_XY_P`).
    pub position_gain_per_s: f64,
    /// Velocity error → acceleration, 1/s (`MPC_XY_VEL_P_ACC`).
    pub velocity_gain_per_s: f64,
}

impl Default for PointMassParams {
    fn default() -> Self {
        PointMassParams {
            max_speed_mps: 3.0,
            max_accel_mps2: 3.0,
            max_yaw_rate_rad_s: std::f64::consts::FRAC_PI_4,
            position_gain_per_s: 0.95,
            velocity_gain_per_s: 1.8,
        }
    }
}

/// PX4's vertical position loop (MulticopterPositionControl, defaults PX4's): a climb rate
/// from the altitude error plus the setpoint's feed-forward (`MPC_Z_P`), clamped to
/// `MPC_Z_VEL_MAX_UP` / `MPC_Z_VEL_MAX_DN`; an acceleration from the rate error
/// (`MPC_Z_VEL_P_ACC`), clamped to `MPC_ACC_UP_MAX` / `MPC_ACC_DOWN_MAX`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VerticalLoopParams {
    /// Altitude error → climb rate, 1/s (`MPC_Z_P`).
    pub position_gain_per_s: f64,
    /// Climb-rate error → acceleration, 1/s (`MPC_Z_VEL_P_ACC`).
    pub velocity_gain_per_s: f64,
    /// Fastest climb, m/s (`MPC_Z_VEL_MAX_UP`).
    pub max_up_mps: f64,
    /// Fastest descent, m/s (`MPC_Z_VEL_MAX_DN`).
    pub max_down_mps: f64,
    /// Largest upward acceleration, m/s² (`MPC_ACC_UP_MAX`).
    pub max_accel_up_mps2: f64,
    /// Largest downward acceleration, m/s² (`MPC_ACC_DOWN_MAX`).
    pub max_accel_down_mps2: f64,
}

impl Default for VerticalLoopParams {
    fn default() -> Self {
        VerticalLoopParams {
            position_gain_per_s: 1.0,
            velocity_gain_per_s: 4.0,
            max_up_mps: 3.0,
            max_down_mps: 1.5,
            max_accel_up_mps2: 4.0,
            max_accel_down_mps2: 3.0,
        }
    }
}

/// The vehicle's vertical state: altitude above the mission's and climb rate, up positive.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VerticalAxis {
    pub z_m: f64,
    pub vz_mps: f64,
}

impl VerticalAxis {
    /// Advances `dt_s` towards altitude `z_sp_m` moving at `vz_ff_mps` (semi-implicit Euler,
    /// as the horizontal loop).
    pub fn step(&mut self, p: &VerticalLoopParams, z_sp_m: f64, vz_ff_mps: f64, dt_s: f64) {
        let vz_cmd = (vz_ff_mps + p.position_gain_per_s * (z_sp_m - self.z_m))
            .clamp(-p.max_down_mps, p.max_up_mps);
        let az = (p.velocity_gain_per_s * (vz_cmd - self.vz_mps))
            .clamp(-p.max_accel_down_mps2, p.max_accel_up_mps2);
        self.vz_mps = (self.vz_mps + az * dt_s).clamp(-p.max_down_mps, p.max_up_mps);
        self.z_m += self.vz_mps * dt_s;
    }
}

/// Where the vehicle should be, how fast it should be going there, and where to point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    pub x_m: f64,
    pub y_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    pub heading_rad: f64,
}

/// The vehicle's horizontal state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMass {
    pub x_m: f64,
    pub y_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    /// Yaw, the heading the sensor looks along.
    pub heading_rad: f64,
}

/// Scales `(x, y)` down to length `max` if it is longer.
fn clamp_norm(x: f64, y: f64, max: f64) -> (f64, f64) {
    let n = x.hypot(y);
    if n > max && n > 0.0 {
        (x * max / n, y * max / n)
    } else {
        (x, y)
    }
}

impl PointMass {
    /// A vehicle at (x, y) flying along `heading_rad` at `speed_mps`.
    pub fn cruising(x_m: f64, y_m: f64, heading_rad: f64, speed_mps: f64) -> PointMass {
        PointMass {
            x_m,
            y_m,
            vx_mps: speed_mps * heading_rad.cos(),
            vy_mps: speed_mps * heading_rad.sin(),
            heading_rad,
        }
    }

    /// Advances `dt_s` towards `sp` (semi-implicit Euler: velocity first, then position).
    pub fn step(&mut self, p: &PointMassParams, sp: &Setpoint, dt_s: f64) {
        let (vx_cmd, vy_cmd) = clamp_norm(
            sp.vx_mps + p.position_gain_per_s * (sp.x_m - self.x_m),
            sp.vy_mps + p.position_gain_per_s * (sp.y_m - self.y_m),
            p.max_speed_mps,
        );
        let (ax, ay) = clamp_norm(
            p.velocity_gain_per_s * (vx_cmd - self.vx_mps),
            p.velocity_gain_per_s * (vy_cmd - self.vy_mps),
            p.max_accel_mps2,
        );
        (self.vx_mps, self.vy_mps) = clamp_norm(
            self.vx_mps + ax * dt_s,
            self.vy_mps + ay * dt_s,
            p.max_speed_mps,
        );
        self.x_m += self.vx_mps * dt_s;
        self.y_m += self.vy_mps * dt_s;
        let max_turn = p.max_yaw_rate_rad_s * dt_s;
        let error = wrap_angle(sp.heading_rad - self.heading_rad);
        self.heading_rad = wrap_angle(self.heading_rad + error.clamp(-max_turn, max_turn));
    }

    pub fn speed_mps(&self) -> f64 {
        self.vx_mps.hypot(self.vy_mps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn it_holds_a_cruise_along_a_moving_setpoint() {
        let p = PointMassParams::default();
        let mut v = PointMass::cruising(0.0, 0.0, FRAC_PI_2, 1.0);
        for i in 0..100 {
            // The reference at the start of the tick, as the simulator and daemon give it.
            let t = f64::from(i) * 0.05;
            let sp = Setpoint {
                x_m: 0.0,
                y_m: t,
                vx_mps: 0.0,
                vy_mps: 1.0,
                heading_rad: FRAC_PI_2,
            };
            v.step(&p, &sp, 0.05);
        }
        assert!(v.x_m.abs() < 1e-12 && (v.y_m - 5.0).abs() < 1e-9, "{v:?}");
    }

    #[test]
    fn it_respects_its_speed_acceleration_and_yaw_rate_limits() {
        let p = PointMassParams::default();
        let mut v = PointMass::cruising(0.0, 0.0, 0.0, 0.0);
        let far = Setpoint {
            x_m: 0.0,
            y_m: 100.0,
            vx_mps: 0.0,
            vy_mps: 0.0,
            heading_rad: FRAC_PI_2,
        };
        let dt = 0.05;
        let mut last_speed = 0.0;
        for i in 1..=400 {
            v.step(&p, &far, dt);
            assert!(v.speed_mps() <= p.max_speed_mps + 1e-12);
            assert!(v.speed_mps() - last_speed <= p.max_accel_mps2 * dt + 1e-12);
            last_speed = v.speed_mps();
            if i == 20 {
                // One second at 45°/s covers half of the 90° to turn.
                assert!((v.heading_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
            }
        }
        assert!((v.heading_rad - FRAC_PI_2).abs() < 1e-12);
        assert!(
            (v.speed_mps() - p.max_speed_mps).abs() < 1e-9,
            "at the limit"
        );
    }

    #[test]
    fn it_settles_on_a_fixed_setpoint() {
        let p = PointMassParams::default();
        let mut v = PointMass::cruising(0.0, 0.0, FRAC_PI_2, 1.0);
        let hold = Setpoint {
            x_m: 2.0,
            y_m: 3.0,
            vx_mps: 0.0,
            vy_mps: 0.0,
            heading_rad: FRAC_PI_2,
        };
        for _ in 0..2000 {
            v.step(&p, &hold, 0.01);
        }
        assert!((v.x_m - 2.0).abs() < 1e-3 && (v.y_m - 3.0).abs() < 1e-3 && v.speed_mps() < 1e-3);
    }

    #[test]
    fn the_vertical_loop_climbs_at_its_limits_and_settles_on_the_altitude() {
        let p = VerticalLoopParams::default();
        let mut v = VerticalAxis::default();
        let dt = 0.02;
        let mut last = v;
        for i in 1..=500 {
            v.step(&p, 20.0, 0.0, dt);
            assert!(v.vz_mps <= p.max_up_mps + 1e-12);
            assert!(v.vz_mps - last.vz_mps <= p.max_accel_up_mps2 * dt + 1e-12);
            if i == 250 {
                // 5 s: at MPC_Z_VEL_MAX_UP (the rate loop settles in about a second).
                assert!((v.vz_mps - p.max_up_mps).abs() < 1e-6, "{v:?}");
            }
            last = v;
        }
        let mut down = VerticalAxis::default();
        for _ in 0..500 {
            down.step(&p, -20.0, 0.0, dt);
            assert!(down.vz_mps >= -p.max_down_mps - 1e-12);
        }
        assert!(
            (down.vz_mps + p.max_down_mps).abs() < 1e-9,
            "descends at MPC_Z_VEL_MAX_DN"
        );
        let mut hold = VerticalAxis {
            z_m: 0.0,
            vz_mps: 1.5,
        };
        for _ in 0..1000 {
            hold.step(&p, 2.0, 0.0, dt);
        }
        assert!(
            (hold.z_m - 2.0).abs() < 1e-3 && hold.vz_mps.abs() < 1e-3,
            "{hold:?}"
        );
    }

    #[test]
    fn the_vertical_loop_tracks_a_moving_altitude_setpoint_with_its_feed_forward() {
        let p = VerticalLoopParams::default();
        let mut v = VerticalAxis {
            z_m: 0.0,
            vz_mps: 1.0,
        };
        for i in 0..100 {
            let t = f64::from(i) * 0.05;
            v.step(&p, t, 1.0, 0.05);
        }
        assert!(
            (v.z_m - 5.0).abs() < 1e-9 && (v.vz_mps - 1.0).abs() < 1e-12,
            "{v:?}"
        );
    }
}
