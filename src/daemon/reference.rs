//! The moving reference PX4 is given for one decision period: from where the step starts
//! (where the vehicle was, or the end of the previous step while avoiding) to the end of
//! the guidance's step, travelled at the step's speed, with that speed as velocity
//! feed-forward; a 3-D policy's climb or descent moves the altitude the same way.
//!
//! A fixed position setpoint one step ahead would make PX4's position controller slow down
//! towards it (it covers about 60% of a 1 m step in the 1 s period with PX4's default gains),
//! so the vehicle would not fly the step the policy was solved for. Streaming the moving
//! point with its velocity is what the simulator's multicopter model tracks (`sim::flight`),
//! so the daemon flies what the campaigns measured.

use super::messages::Setpoint;
use crate::encounter::geometry::Pose;

/// One step as a reference moving in time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReference {
    /// Where the step starts (LOCAL_NED north, east, down).
    pub from_m: (f64, f64, f64),
    /// The step's end in the paper frame, where a following step continues from
    /// (`Guidance::step_origin`).
    pub end_pose: Pose,
    /// The end of the step: position, altitude and yaw to hold.
    pub to: Setpoint,
    pub start_s: f64,
    pub period_s: f64,
}

impl StepReference {
    /// A step from `from_m` to `to` (`end_pose` in the paper frame) over `period_s`
    /// starting at `start_s`.
    pub fn new(
        from_m: (f64, f64, f64),
        to: Setpoint,
        end_pose: Pose,
        start_s: f64,
        period_s: f64,
    ) -> StepReference {
        StepReference {
            from_m,
            end_pose,
            to,
            start_s,
            period_s,
        }
    }

    /// The setpoint at `now_s`: the moving point with its velocity during the step, the
    /// step's end with zero velocity after it (if the next decision is late).
    pub fn at(&self, now_s: f64) -> Setpoint {
        let f = ((now_s - self.start_s) / self.period_s).clamp(0.0, 1.0);
        let (dn, de, dd) = (
            self.to.north_m - self.from_m.0,
            self.to.east_m - self.from_m.1,
            self.to.down_m - self.from_m.2,
        );
        let moving = if f < 1.0 { 1.0 / self.period_s } else { 0.0 };
        Setpoint {
            north_m: self.from_m.0 + f * dn,
            east_m: self.from_m.1 + f * de,
            down_m: self.from_m.2 + f * dd,
            north_mps: dn * moving,
            east_mps: de * moving,
            down_mps: dd * moving,
            ..self.to
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1 s step from (10, 5) m at 10 m up, starting at 100 s, to (11, 5) m at `to_down_m`.
    fn step_to(to_down_m: f64) -> StepReference {
        StepReference::new(
            (10.0, 5.0, -10.0),
            Setpoint::hold((11.0, 5.0, to_down_m), 0.3),
            Pose::new(5.0, 11.0, 1.3),
            100.0,
            1.0,
        )
    }

    #[test]
    fn the_reference_moves_at_the_steps_speed_then_holds_the_end() {
        let r = step_to(-10.0);
        let start = r.at(100.0);
        assert_eq!((start.north_m, start.east_m), (10.0, 5.0));
        assert_eq!(
            (start.north_mps, start.east_mps, start.down_mps),
            (1.0, 0.0, 0.0)
        );
        let mid = r.at(100.5);
        assert_eq!((mid.north_m, mid.down_m, mid.yaw_rad), (10.5, -10.0, 0.3));
        let late = r.at(101.7);
        assert_eq!((late.north_m, late.east_m), (11.0, 5.0));
        assert_eq!((late.north_mps, late.east_mps), (0.0, 0.0), "holds the end");
        assert_eq!(r.at(99.0).north_m, 10.0, "never before the start");
    }

    #[test]
    fn a_climb_moves_the_altitude_with_its_rate_as_feed_forward() {
        let r = step_to(-11.5);
        let mid = r.at(100.5);
        assert_eq!((mid.down_m, mid.down_mps), (-10.75, -1.5), "up at 1.5 m/s");
        let late = r.at(101.2);
        assert_eq!((late.down_m, late.down_mps), (-11.5, 0.0), "holds the end");
    }
}
