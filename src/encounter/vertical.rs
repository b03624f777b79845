//! The third dimension (`[vertical]` in the model file): what a multicopter can do that the
//! paper's aircraft cannot — climb, descend, stop in a hover — and the NMAC cylinder that
//! makes a vertical escape count.
//!
//! A 3-D model has six actions: the paper's three turns (indices 0–2, flown level) and
//! [`Manoeuvre::Climb`], [`Manoeuvre::Descend`] (straight on, at `climb_rate_mps` /
//! `descent_rate_mps`) and [`Manoeuvre::Hold`] (no horizontal motion for the step, altitude
//! kept), indices 3–5. Altitudes are relative to the mission's, up positive; the released
//! aircraft flies back to it ([`towards_altitude`]). The solver's model, the simulator and the
//! guidance all call these functions, so a 3-D policy flies the vertical model it was solved for.

use super::geometry::Pose;
use super::params::Vertical;

/// One of the 3-D model's actions beyond the paper's three turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Manoeuvre {
    /// Straight on, climbing at `vertical.climb_rate_mps`.
    Climb,
    /// Straight on, descending at `vertical.descent_rate_mps`.
    Descend,
    /// Stop in a hover for the step, keeping the altitude.
    Hold,
}

/// The index of the first manoeuvre: the paper's three turns come first.
const FIRST_INDEX: usize = 3;

impl Manoeuvre {
    pub const ALL: [Manoeuvre; 3] = [Manoeuvre::Climb, Manoeuvre::Descend, Manoeuvre::Hold];

    /// The action index in a 3-D model.
    pub fn index(self) -> usize {
        FIRST_INDEX + self as usize
    }

    /// The manoeuvre with action index `index` (`None` for the turns and beyond).
    pub fn from_index(index: usize) -> Option<Manoeuvre> {
        index
            .checked_sub(FIRST_INDEX)
            .and_then(|i| Manoeuvre::ALL.get(i).copied())
    }

    /// The action's name in policy files and logs.
    pub fn name(self) -> &'static str {
        match self {
            Manoeuvre::Climb => "climb",
            Manoeuvre::Descend => "descend",
            Manoeuvre::Hold => "hold",
        }
    }

    /// Own vertical speed while flying it, up positive, m/s.
    pub fn vertical_rate_mps(self, climb_mps: f64, descent_mps: f64) -> f64 {
        match self {
            Manoeuvre::Climb => climb_mps,
            Manoeuvre::Descend => -descent_mps,
            Manoeuvre::Hold => 0.0,
        }
    }
}

impl Vertical {
    /// Own altitude after `dt_s` of one step: a manoeuvre climbs or descends at its rate (a
    /// hold keeps the altitude, and so do the turns, flown level: `None`); the released
    /// aircraft (`returning`) flies back towards the mission's altitude instead; a descent
    /// stops at `floor_below_m`.
    pub fn altitude_after(
        &self,
        z_m: f64,
        manoeuvre: Option<Manoeuvre>,
        returning: bool,
        dt_s: f64,
    ) -> f64 {
        let (up, down) = (self.climb_rate_mps, self.descent_rate_mps);
        let z = match manoeuvre {
            Some(m) => z_m + m.vertical_rate_mps(up, down) * dt_s,
            None if returning => towards_altitude(z_m, 0.0, up, down, dt_s),
            None => z_m,
        };
        // A descent stops at the floor; an aircraft already below it goes no lower.
        self.floor_below_m
            .map_or(z, |floor| z.max((-floor).min(z_m)))
    }
}

/// Own pose after one step of `manoeuvre`: straight on `step_m` (climb, descend), or where
/// it is (hold).
pub fn horizontal_after(manoeuvre: Manoeuvre, own: &Pose, step_m: f64) -> Pose {
    match manoeuvre {
        Manoeuvre::Hold => *own,
        Manoeuvre::Climb | Manoeuvre::Descend => own.advance(0.0, step_m),
    }
}

/// The altitude after `dt_s` of flying towards `target_m` at no more than `climb_mps` up and
/// `descent_mps` down (onto it when it is closer).
pub fn towards_altitude(
    z_m: f64,
    target_m: f64,
    climb_mps: f64,
    descent_mps: f64,
    dt_s: f64,
) -> f64 {
    let error = target_m - z_m;
    z_m + error.clamp(-descent_mps * dt_s, climb_mps * dt_s)
}

/// Whether two aircraft moving linearly over one interval come within the NMAC cylinder:
/// horizontally within `radius_m` and vertically within `half_height_m` *at the same time*.
/// `r0` is the intruder's horizontal position relative to own at the start and `dr` its
/// change over the interval (East, North m); `z0_m` and `dz_m` the same for the altitude
/// difference. Exact: each condition holds on one sub-interval (a quadratic and a linear
/// inequality in the time), and an NMAC is their overlap.
pub fn cylinder_intrusion(
    r0: (f64, f64),
    dr: (f64, f64),
    z0_m: f64,
    dz_m: f64,
    radius_m: f64,
    half_height_m: f64,
) -> bool {
    let Some((h0, h1)) = horizontal_window(r0, dr, radius_m) else {
        return false;
    };
    let Some((v0, v1)) = vertical_window(z0_m, dz_m, half_height_m) else {
        return false;
    };
    h0.max(v0) <= h1.min(v1)
}

/// The part of [0, 1] where |r0 + t·dr| ≤ radius, if any.
fn horizontal_window(r0: (f64, f64), dr: (f64, f64), radius_m: f64) -> Option<(f64, f64)> {
    let a = dr.0 * dr.0 + dr.1 * dr.1;
    let b = r0.0 * dr.0 + r0.1 * dr.1;
    let c = r0.0 * r0.0 + r0.1 * r0.1 - radius_m * radius_m;
    if a == 0.0 {
        return (c <= 0.0).then_some((0.0, 1.0));
    }
    // a·t² + 2b·t + c ≤ 0 between its roots.
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let root = disc.sqrt();
    clip((-b - root) / a, (-b + root) / a)
}

/// The part of [0, 1] where |z0 + t·dz| ≤ half_height, if any.
fn vertical_window(z0_m: f64, dz_m: f64, half_height_m: f64) -> Option<(f64, f64)> {
    if dz_m == 0.0 {
        return (z0_m.abs() <= half_height_m).then_some((0.0, 1.0));
    }
    let (t0, t1) = (
        (-half_height_m - z0_m) / dz_m,
        (half_height_m - z0_m) / dz_m,
    );
    clip(t0.min(t1), t0.max(t1))
}

/// [t0, t1] ∩ [0, 1], if not empty.
fn clip(t0: f64, t1: f64) -> Option<(f64, f64)> {
    let (lo, hi) = (t0.max(0.0), t1.min(1.0));
    (lo <= hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manoeuvres_follow_the_three_turns() {
        for m in Manoeuvre::ALL {
            assert_eq!(Manoeuvre::from_index(m.index()), Some(m));
        }
        assert_eq!(Manoeuvre::Climb.index(), 3);
        assert_eq!(Manoeuvre::Hold.index(), 5);
        assert_eq!(Manoeuvre::from_index(2), None, "a turn");
        assert_eq!(Manoeuvre::from_index(6), None);
        assert_eq!(Manoeuvre::Descend.vertical_rate_mps(1.5, 1.0), -1.0);
    }

    #[test]
    fn the_altitude_returns_at_the_rate_and_stops_on_the_target() {
        assert_eq!(towards_altitude(3.0, 0.0, 1.5, 1.0, 1.0), 2.0);
        assert_eq!(towards_altitude(-3.0, 0.0, 1.5, 1.0, 1.0), -1.5);
        assert_eq!(towards_altitude(0.4, 0.0, 1.5, 1.0, 1.0), 0.0);
        assert_eq!(towards_altitude(0.0, 0.0, 1.5, 1.0, 1.0), 0.0);
    }

    #[test]
    fn a_descent_stops_at_the_models_floor() {
        use crate::encounter::params::Vertical;
        let v = Vertical {
            floor_below_m: Some(10.0),
            ..Vertical::default()
        };
        let descend = Some(Manoeuvre::Descend);
        assert_eq!(v.altitude_after(-5.0, descend, false, 1.0), -6.0);
        assert_eq!(v.altitude_after(-9.5, descend, false, 1.0), -10.0);
        assert_eq!(v.altitude_after(-10.0, descend, false, 1.0), -10.0);
        assert_eq!(
            v.altitude_after(-10.0, Some(Manoeuvre::Climb), false, 1.0),
            -8.5
        );
        assert_eq!(
            Vertical::default().altitude_after(-10.0, descend, false, 1.0),
            -11.0,
            "no floor unless one is set"
        );
    }

    #[test]
    fn hand_worked_cylinder_intrusions() {
        // Head-on 4 m ahead closing 8 m over the step (horizontally within 2 m for
        // t ∈ [0.25, 0.75]), at the intruder's altitude above own z0 changing by dz.
        let head_on =
            |z0: f64, dz: f64| cylinder_intrusion((0.0, 4.0), (0.0, -8.0), z0, dz, 2.0, 1.5);
        assert!(!head_on(3.0, 0.0), "3 m above throughout: clear of ±1.5 m");
        assert!(head_on(1.0, 0.0), "1 m above throughout");
        // Descending from 3 m to −1 m: within ±1.5 m for t ∈ [0.375, 1], overlapping.
        assert!(head_on(3.0, -4.0));
        // Descending only from 3 m to 2 m: still above the cylinder when they pass.
        assert!(!head_on(3.0, -1.0));
        // Level but passing 2.5 m abeam: horizontally never within 2 m.
        assert!(!cylinder_intrusion(
            (2.5, 4.0),
            (0.0, -8.0),
            0.0,
            0.0,
            2.0,
            1.5
        ));
        // At rest inside: an intrusion throughout.
        assert!(cylinder_intrusion(
            (1.0, 1.0),
            (0.0, 0.0),
            0.5,
            0.0,
            2.0,
            1.5
        ));
        // The windows do not overlap: horizontally inside only early, vertically only late.
        assert!(!cylinder_intrusion(
            (0.0, 1.0),
            (0.0, 8.0),
            6.0,
            -6.0,
            2.0,
            1.5
        ));
    }
}
