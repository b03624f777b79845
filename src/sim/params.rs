//! The simulator's own parameters (`config/sim.toml`): the flight time limit and the
//! multicopter vehicle model. Everything about the encounter itself (speeds, bank angle,
//! sensor, NMAC radius, destination) comes from the model file, so the simulator flies the
//! aircraft the policy was solved for.

use serde::{Deserialize, Serialize};

use super::vehicle::{PointMassParams, VerticalLoopParams};
use crate::encounter::params::{positive, require, Invalid};

/// How long a flight may take.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// A flight that has not reached the destination after this long is cut, s.
    pub max_time_s: f64,
}

/// The multicopter vehicle model's loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Multicopter {
    /// Physics and setpoint rate, Hz; at least 10 (the rate PX4 needs offboard setpoints).
    pub rate_hz: f64,
}

/// `config/sim.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    pub run: Run,
    pub multicopter: Multicopter,
    pub point_mass: PointMassParams,
    /// The multicopter's vertical loop, for 3-D models (PX4's defaults when absent).
    #[serde(default)]
    pub vertical_loop: VerticalLoopParams,
}

impl SimParams {
    /// Checks every value against its range and against the decision period
    /// `decision_period_s` (the physics rate must divide it into whole ticks).
    pub fn validate(&self, decision_period_s: f64) -> Result<(), Invalid> {
        positive("run", "max_time_s", self.run.max_time_s)?;
        require(self.run.max_time_s <= 3600.0, "run", "max_time_s", || {
            format!(
                "max_time_s = {} must be at most 3600 s",
                self.run.max_time_s
            )
        })?;
        let rate = self.multicopter.rate_hz;
        require(
            rate.is_finite() && (10.0..=1000.0).contains(&rate),
            "multicopter",
            "rate_hz",
            || format!("rate_hz = {rate} must be between 10 and 1000 Hz"),
        )?;
        let ticks = rate * decision_period_s;
        require(
            (ticks - ticks.round()).abs() < 1e-9,
            "multicopter",
            "rate_hz",
            || {
                format!(
                    "rate_hz = {rate} must give a whole number of ticks per decision period \
                     ({decision_period_s} s in the model); it gives {ticks}"
                )
            },
        )?;
        let p = &self.point_mass;
        positive("point_mass", "max_speed_mps", p.max_speed_mps)?;
        positive("point_mass", "max_accel_mps2", p.max_accel_mps2)?;
        positive("point_mass", "max_yaw_rate_rad_s", p.max_yaw_rate_rad_s)?;
        positive("point_mass", "position_gain_per_s", p.position_gain_per_s)?;
        positive("point_mass", "velocity_gain_per_s", p.velocity_gain_per_s)?;
        let z = &self.vertical_loop;
        for (key, v) in [
            ("position_gain_per_s", z.position_gain_per_s),
            ("velocity_gain_per_s", z.velocity_gain_per_s),
            ("max_up_mps", z.max_up_mps),
            ("max_down_mps", z.max_down_mps),
            ("max_accel_up_mps2", z.max_accel_up_mps2),
            ("max_accel_down_mps2", z.max_accel_down_mps2),
        ] {
            positive("vertical_loop", key, v)?;
        }
        Ok(())
    }

    /// Physics ticks per decision period.
    pub fn ticks_per_decision(&self, decision_period_s: f64) -> u32 {
        (self.multicopter.rate_hz * decision_period_s).round() as u32
    }
}
