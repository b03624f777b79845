//! From a command to where own aircraft should be after the step: the next heading and the
//! position setpoint, with the model's step (bank, then fly one step length).
//!
//! "Release" flies towards the destination with the same discrete turn the model's default
//! policy uses (`Pose::turn_towards`), so the simulated unequipped aircraft is the modelled
//! one. The daemon streams the returned pose as a position + yaw setpoint.

use super::Command;
use crate::encounter::geometry::{Pose, Turn};
use crate::encounter::params::ModelParams;

/// The model's step geometry and the destination.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guidance {
    pub bank_rad: f64,
    pub step_m: f64,
    pub destination: (f64, f64),
}

impl Guidance {
    /// Guidance for the encounter model's parameters (destination `mission.length_m` North
    /// of home).
    pub fn new(params: &ModelParams) -> Guidance {
        Guidance {
            bank_rad: params.dynamics.bank_angle_rad,
            step_m: params.step_length_m(),
            destination: (0.0, params.mission.length_m),
        }
    }

    /// The turn a command means from `own`.
    pub fn turn(&self, own: &Pose, command: Command) -> Turn {
        match command {
            Command::Bank(t) => t,
            Command::Release => {
                own.turn_towards(self.destination.0, self.destination.1, self.bank_rad)
            }
        }
    }

    /// The pose one step ahead: the next heading and the position setpoint.
    pub fn setpoint(&self, own: &Pose, command: Command) -> Pose {
        own.advance(self.turn(own, command).sign() * self.bank_rad, self.step_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_6};

    #[test]
    fn banking_turns_then_flies_one_step() {
        let g = Guidance::new(&ModelParams::default());
        let own = Pose::new(0.0, 10.0, FRAC_PI_2);
        let sp = g.setpoint(&own, Command::Bank(Turn::Right));
        assert!((sp.heading_rad - (FRAC_PI_2 - FRAC_PI_6)).abs() < 1e-12);
        assert!(
            (sp.x_m - 0.5).abs() < 1e-12 && (sp.y_m - (10.0 + 3f64.sqrt() / 2.0)).abs() < 1e-12
        );
    }

    #[test]
    fn release_heads_for_the_destination() {
        let g = Guidance::new(&ModelParams::default());
        assert_eq!(
            g.turn(&Pose::new(0.0, 10.0, FRAC_PI_2), Command::Release),
            Turn::Straight
        );
        let (east_of_path, slightly_east) = (
            Pose::new(10.0, 10.0, FRAC_PI_2),
            Pose::new(5.0, 10.0, FRAC_PI_2),
        );
        assert_eq!(
            g.turn(&east_of_path, Command::Release),
            Turn::Left,
            "destination 27° to the left"
        );
        assert_eq!(
            g.turn(&slightly_east, Command::Release),
            Turn::Straight,
            "14° is closer than 30° − 14°"
        );
    }
}
