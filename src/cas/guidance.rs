//! From a command to where own aircraft should be after the step: the next heading and the
//! position setpoint, with the model's step (bank, then fly one step length).
//!
//! "Release" flies towards the destination as the model's default policy does
//! (`protocol.release_flight`): with the model's discrete turn (`Pose::turn_towards`, the
//! paper's), or straight at it (`Pose::step_towards`, PX4's mission mode), so the simulated
//! unequipped aircraft is the modelled one. The daemon streams the returned pose as a
//! position + yaw setpoint.
//!
//! A 3-D model's manoeuvres (`encounter::vertical`) add the altitude: climb and descend fly
//! straight on at their rates, a hold stays where it is, turns are flown level, and the
//! released aircraft returns to the mission's altitude ([`Guidance::altitude`]).

use super::Command;
use crate::encounter::geometry::{Pose, Turn};
use crate::encounter::params::{ModelParams, Nearest, ReleaseFlight, Vertical};
use crate::encounter::vertical::horizontal_after;

/// The model's step geometry and the destination.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guidance {
    pub bank_rad: f64,
    pub step_m: f64,
    /// Δt_f, the time one step takes, s.
    pub step_s: f64,
    pub destination: (f64, f64),
    /// How a released aircraft flies to the destination.
    pub release: ReleaseFlight,
    /// A 3-D model's vertical rates (`None`: the plane).
    pub vertical: Option<Vertical>,
}

impl Guidance {
    /// Guidance for the encounter model's parameters (destination `mission.length_m` North
    /// of home).
    pub fn new(params: &ModelParams) -> Guidance {
        Guidance {
            bank_rad: params.dynamics.bank_angle_rad,
            step_m: params.step_length_m(),
            step_s: params.dynamics.flight_time_s,
            destination: (0.0, params.mission.length_m),
            release: params.protocol.release_flight(),
            vertical: params.vertical,
        }
    }

    /// The turn a command means from `own`: on release, the model's discrete turn towards
    /// the destination (a `"direct"` release heads straight for it instead: [`Guidance::setpoint`]).
    pub fn turn(&self, own: &Pose, command: Command) -> Turn {
        match command {
            Command::Bank(t) => t,
            Command::Manoeuvre(_) => Turn::Straight,
            Command::Release => {
                own.turn_towards(self.destination.0, self.destination.1, self.bank_rad)
            }
        }
    }

    /// The pose one step ahead: the next heading and the position setpoint.
    pub fn setpoint(&self, own: &Pose, command: Command) -> Pose {
        match (command, self.release) {
            (Command::Release, ReleaseFlight::Direct) => self.direct(own),
            (Command::Manoeuvre(m), _) => horizontal_after(m, own, self.step_m),
            _ => own.advance(self.turn(own, command).sign() * self.bank_rad, self.step_m),
        }
    }

    /// The altitude one step ahead from `z_m` (above the mission's, m): a climb or descent
    /// at its rate; on release, back towards the mission's altitude unless the nearest
    /// detected intruder, `nearest`, keeps it ([`Vertical::keeps_altitude`]); level otherwise,
    /// and always in the plane.
    pub fn altitude(&self, z_m: f64, command: Command, nearest: Option<Nearest>) -> f64 {
        let manoeuvre = match command {
            Command::Manoeuvre(m) => Some(m),
            _ => None,
        };
        self.vertical.map_or(z_m, |v| {
            let returning = command == Command::Release && !v.keeps_altitude(nearest);
            v.altitude_after(z_m, manoeuvre, returning, self.step_s)
        })
    }

    /// One step straight at the destination (or onto it), as PX4's mission mode flies.
    pub fn direct(&self, own: &Pose) -> Pose {
        own.step_towards(self.destination.0, self.destination.1, self.step_m)
    }

    /// Where a real vehicle's next step starts. While avoiding, steps chain: the next one
    /// starts at the end of the previous one, so the reference is one continuous path as the
    /// model's aircraft flies one, instead of restarting each period from a vehicle that
    /// lags its turns (which flattens every manoeuvre). Only while the vehicle is within
    /// [`MAX_LAG_STEPS`] step lengths of that end; otherwise, and when no step is being
    /// flown, from where the vehicle is.
    pub fn step_origin(&self, actual: &Pose, previous_end: Option<&Pose>) -> Pose {
        match previous_end {
            Some(end) if actual.distance_to(end.x_m, end.y_m) <= MAX_LAG_STEPS * self.step_m => {
                *end
            }
            _ => *actual,
        }
    }
}

/// How far (in step lengths) a vehicle may lag the end of its last step for the next step
/// to continue from there.
pub const MAX_LAG_STEPS: f64 = 2.0;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encounter::vertical::Manoeuvre;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_6};

    /// The nearest intruder `distance_m` away, closing.
    fn closing_at(distance_m: f64) -> Option<Nearest> {
        Some(Nearest {
            distance_m,
            closing: true,
        })
    }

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
    fn a_direct_release_heads_straight_for_the_destination_and_stops_on_it() {
        let mut params = ModelParams::default();
        params.protocol.release_flight = Some(ReleaseFlight::Direct);
        let g = Guidance::new(&params);
        let sp = g.setpoint(&Pose::new(10.0, 10.0, FRAC_PI_2), Command::Release);
        let bearing = (20.0f64).atan2(-10.0);
        assert!((sp.heading_rad - bearing).abs() < 1e-12);
        assert!(((sp.x_m - 10.0).hypot(sp.y_m - 10.0) - 1.0).abs() < 1e-12);
        let close = g.setpoint(&Pose::new(0.0, 29.5, 0.0), Command::Release);
        assert!(
            close.x_m.abs() < 1e-12 && (close.y_m - 30.0).abs() < 1e-12,
            "{close:?}"
        );
        // A bank is the same step whatever the release.
        let own = Pose::new(0.0, 10.0, FRAC_PI_2);
        let bank = Command::Bank(Turn::Left);
        assert_eq!(
            g.setpoint(&own, bank),
            Guidance::new(&ModelParams::default()).setpoint(&own, bank)
        );
    }

    #[test]
    fn steps_chain_while_the_vehicle_keeps_up_and_restart_when_it_does_not() {
        let g = Guidance::new(&ModelParams::default());
        let end = Pose::new(1.0, 11.0, 1.2);
        let lagging = Pose::new(0.4, 10.2, 1.5);
        assert_eq!(
            g.step_origin(&lagging, Some(&end)),
            end,
            "1 m behind: continue"
        );
        let lost = Pose::new(-2.0, 9.0, 1.5);
        assert_eq!(g.step_origin(&lost, Some(&end)), lost, "3.6 m off: restart");
        assert_eq!(g.step_origin(&lagging, None), lagging, "nothing flown yet");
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

    #[test]
    fn three_d_manoeuvres_climb_descend_and_hold_and_release_returns_to_altitude() {
        let mut params = ModelParams::default();
        params.protocol.release_flight = Some(ReleaseFlight::Direct);
        params.vertical = Some(Vertical::default());
        let g = Guidance::new(&params);
        let own = Pose::new(0.0, 10.0, FRAC_PI_2);
        let (climb, descend, hold) = (
            Command::Manoeuvre(Manoeuvre::Climb),
            Command::Manoeuvre(Manoeuvre::Descend),
            Command::Manoeuvre(Manoeuvre::Hold),
        );
        assert_eq!(
            g.setpoint(&own, climb),
            own.advance(0.0, 1.0),
            "straight on"
        );
        assert_eq!(g.altitude(0.0, climb, closing_at(8.0)), 1.5);
        assert_eq!(g.altitude(0.0, descend, closing_at(8.0)), -1.0);
        assert_eq!(
            (
                g.setpoint(&own, hold),
                g.altitude(2.0, hold, closing_at(8.0))
            ),
            (own, 2.0)
        );
        assert_eq!(
            g.altitude(2.0, Command::Bank(Turn::Left), None),
            2.0,
            "turns are level"
        );
        assert_eq!(
            g.altitude(2.0, Command::Release, None),
            1.0,
            "back down at 1 m/s"
        );
        assert_eq!(
            g.altitude(-1.0, Command::Release, None),
            0.0,
            "up and onto it"
        );
        assert_eq!(
            g.altitude(2.0, Command::Release, closing_at(8.0)),
            2.0,
            "kept while one is seen"
        );
        // With hold_altitude_within_m, only while one is that close.
        let mut within = params.clone();
        within.vertical = Some(Vertical {
            hold_altitude_within_m: Some(5.0),
            ..Vertical::default()
        });
        let g = Guidance::new(&within);
        assert_eq!(g.altitude(2.0, Command::Release, closing_at(4.9)), 2.0);
        assert_eq!(g.altitude(2.0, Command::Release, closing_at(8.0)), 1.0);
        let opening_at = |distance_m| {
            Some(Nearest {
                distance_m,
                closing: false,
            })
        };
        assert_eq!(g.altitude(2.0, Command::Release, opening_at(4.9)), 2.0);
        // With hold_altitude_while_closing, an opening one no longer keeps it.
        within
            .vertical
            .as_mut()
            .unwrap()
            .hold_altitude_while_closing = Some(true);
        let g = Guidance::new(&within);
        assert_eq!(g.altitude(2.0, Command::Release, closing_at(4.9)), 2.0);
        assert_eq!(g.altitude(2.0, Command::Release, opening_at(4.9)), 1.0);
        // With hold_altitude_closing_within_m, a closing one keeps it from farther away.
        within
            .vertical
            .as_mut()
            .unwrap()
            .hold_altitude_closing_within_m = Some(10.0);
        let g = Guidance::new(&within);
        assert_eq!(g.altitude(2.0, Command::Release, closing_at(8.0)), 2.0);
        assert_eq!(g.altitude(2.0, Command::Release, opening_at(8.0)), 1.0);
        // In the plane the altitude never changes.
        assert_eq!(
            Guidance::new(&ModelParams::default()).altitude(2.0, climb, closing_at(8.0)),
            2.0
        );
    }
}
