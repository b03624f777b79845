//! Plane geometry in the paper's frame: x East, y North, heading θ from East,
//! counter-clockwise, in radians; positions in metres.
//!
//! This is the only place that implements eq. (6) (bank, then fly straight) and eqs.
//! (7)–(9) (the intruder's position in own body frame and the L/R/N observation). The
//! solver, the simulator and the flight daemon all call these functions, so the sensor the
//! policy was solved for is the sensor it flies with.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

/// `x.sin_cos()`, bit for bit, from a small per-thread table of the latest angles.
///
/// The simulator's hot path: every step of every rollout turns both aircraft and looks
/// through own body frame, and an aircraft that banks by the model's fixed angle flies a
/// handful of headings per encounter, so most calls repeat an angle seen moments before
/// (the solver's candidates replay one particle's intruder on the same stream). A hit
/// costs a multiply and a compare instead of libm's sine and cosine; a miss computes and
/// stores. The answer never depends on what is in the table, so results are the same with
/// or without it, on any thread.
pub fn sin_cos(x: f64) -> (f64, f64) {
    const SLOTS: usize = 256;
    thread_local! {
        static TABLE: std::cell::RefCell<[(u64, f64, f64); SLOTS]> =
            // Empty slots hold the exact sine and cosine of 0.
            const { std::cell::RefCell::new([(0, 0.0, 1.0); SLOTS]) };
    }
    let bits = x.to_bits();
    // Fibonacci hashing: headings differ in their low mantissa bits as much as the high.
    let slot = (bits.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 56) as usize % SLOTS;
    TABLE.with(|t| {
        let mut t = t.borrow_mut();
        let (key, s, c) = t[slot];
        if key == bits {
            return (s, c);
        }
        let (s, c) = x.sin_cos();
        t[slot] = (bits, s, c);
        (s, c)
    })
}

/// Position and heading of one aircraft.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub x_m: f64,
    pub y_m: f64,
    /// Heading from East, counter-clockwise.
    pub heading_rad: f64,
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    // Hot path: headings are always within one turn of the interval.
    if a > -PI && a <= PI {
        return a;
    }
    if a > PI && a <= 3.0 * PI {
        return a - 2.0 * PI;
    }
    if a > -3.0 * PI && a <= -PI {
        return a + 2.0 * PI;
    }
    let w = a.rem_euclid(2.0 * PI);
    if w > PI {
        w - 2.0 * PI
    } else {
        w
    }
}

impl Pose {
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Pose {
        Pose {
            x_m,
            y_m,
            heading_rad,
        }
    }

    /// Eq. (6): change heading by `turn_rad` (ω·Δt_h), then fly `distance_m` (u·Δt_f).
    pub fn advance(&self, turn_rad: f64, distance_m: f64) -> Pose {
        let heading_rad = wrap_angle(self.heading_rad + turn_rad);
        let (s, c) = sin_cos(heading_rad);
        Pose {
            x_m: self.x_m + distance_m * c,
            y_m: self.y_m + distance_m * s,
            heading_rad,
        }
    }

    /// (sin, cos) of the heading, memoised ([`sin_cos`]).
    pub fn heading_sin_cos(&self) -> (f64, f64) {
        sin_cos(self.heading_rad)
    }

    pub fn distance_to(&self, x_m: f64, y_m: f64) -> f64 {
        self.distance_squared_to(x_m, y_m).sqrt()
    }

    /// Squared distance: for comparisons against a radius without a square root.
    pub fn distance_squared_to(&self, x_m: f64, y_m: f64) -> f64 {
        let (dx, dy) = (x_m - self.x_m, y_m - self.y_m);
        dx * dx + dy * dy
    }

    /// Direction from this pose to a point, from East counter-clockwise.
    pub fn bearing_to(&self, x_m: f64, y_m: f64) -> f64 {
        (y_m - self.y_m).atan2(x_m - self.x_m)
    }

    /// Eq. (7): a point in this aircraft's body frame, as (x′ to the right, y′ ahead).
    pub fn body_frame(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (dx, dy) = (x_m - self.x_m, y_m - self.y_m);
        let (s, c) = self.heading_sin_cos();
        (dx * s - dy * c, dx * c + dy * s)
    }

    /// Straight at the point (x, y): heading for it and `distance_m` along that heading, or
    /// onto the point when it is closer (PX4's mission mode flying to its waypoint).
    pub fn step_towards(&self, x_m: f64, y_m: f64, distance_m: f64) -> Pose {
        let heading_rad = self.bearing_to(x_m, y_m);
        let step_m = distance_m.min(self.distance_to(x_m, y_m));
        Pose {
            x_m: self.x_m + step_m * heading_rad.cos(),
            y_m: self.y_m + step_m * heading_rad.sin(),
            heading_rad,
        }
    }

    /// Of the three turns `{+bank, 0, −bank}`, the one that leaves the heading closest to the
    /// bearing of the point (straight on ties): "fly towards" with the paper's discrete turns.
    /// With the heading error e in (−π, π], that is left when e > bank/2 and right when
    /// e < −bank/2 (for bank < π).
    pub fn turn_towards(&self, x_m: f64, y_m: f64, bank_rad: f64) -> Turn {
        let error = wrap_angle(self.bearing_to(x_m, y_m) - self.heading_rad);
        if error > bank_rad / 2.0 {
            Turn::Left
        } else if error < -bank_rad / 2.0 {
            Turn::Right
        } else {
            Turn::Straight
        }
    }
}

/// One of the paper's three actions ω ∈ {+ω_m, 0, −ω_m}: left is counter-clockwise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Turn {
    Left = 0,
    Straight = 1,
    Right = 2,
}

impl Turn {
    pub const ALL: [Turn; 3] = [Turn::Left, Turn::Straight, Turn::Right];

    /// +1 for left (counter-clockwise), 0, −1 for right.
    pub fn sign(self) -> f64 {
        match self {
            Turn::Left => 1.0,
            Turn::Straight => 0.0,
            Turn::Right => -1.0,
        }
    }
    pub fn index(self) -> usize {
        self as usize
    }
    pub fn from_index(i: usize) -> Option<Turn> {
        Turn::ALL.get(i).copied()
    }
    pub fn name(self) -> &'static str {
        match self {
            Turn::Left => "left",
            Turn::Straight => "straight",
            Turn::Right => "right",
        }
    }
    /// The turn away from an intruder seen on `side` (the paper's rule-based reaction).
    pub fn away_from(side: Observation) -> Option<Turn> {
        match side {
            Observation::Left => Some(Turn::Right),
            Observation::Right => Some(Turn::Left),
            Observation::None => None,
        }
    }
}

/// The sensor's output, eq. (9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Observation {
    /// Not detected: behind, or farther than the detection range.
    #[serde(rename = "N")]
    None = 0,
    #[serde(rename = "L")]
    Left = 1,
    #[serde(rename = "R")]
    Right = 2,
}

impl Observation {
    pub const ALL: [Observation; 3] = [Observation::None, Observation::Left, Observation::Right];
    pub fn index(self) -> usize {
        self as usize
    }
    pub fn from_index(i: usize) -> Option<Observation> {
        Observation::ALL.get(i).copied()
    }
    pub fn name(self) -> &'static str {
        match self {
            Observation::None => "N",
            Observation::Left => "L",
            Observation::Right => "R",
        }
    }
    pub fn is_detection(self) -> bool {
        self != Observation::None
    }
}

/// Relative margin on the squared range beyond which [`observe`] skips the body frame.
const OUT_OF_RANGE_MARGIN: f64 = 1e-9;

/// Eqs. (7)–(9): what own aircraft at `own` observes of an intruder at (x, y) with
/// detection range `range_m`.
pub fn observe(own: &Pose, x_m: f64, y_m: f64, range_m: f64) -> Observation {
    // Hot path (every simulated step): an intruder clearly out of range needs no rotation.
    // The rotation keeps the squared distance to within a few ulps, far inside this
    // margin, so the answer is the one the rotated test below gives.
    if own.distance_squared_to(x_m, y_m) > range_m * range_m * (1.0 + OUT_OF_RANGE_MARGIN) {
        return Observation::None;
    }
    let (xr, yr) = own.body_frame(x_m, y_m);
    if yr < 0.0 || xr * xr + yr * yr > range_m * range_m {
        Observation::None
    } else if xr < 0.0 {
        Observation::Left
    } else {
        Observation::Right
    }
}

/// The closest distance between two points moving linearly from `a0`→`a1` and `b0`→`b1`
/// (East, North m) over the same interval, and when it happens: (distance, fraction of the
/// interval, 0–1). The model judges an NMAC along a step with it, the simulator's metrics
/// every flight, `analyze` of a ULog times the closest approach.
pub fn closest_approach_at(
    a0: (f64, f64),
    a1: (f64, f64),
    b0: (f64, f64),
    b1: (f64, f64),
) -> (f64, f64) {
    let r0 = (b0.0 - a0.0, b0.1 - a0.1);
    let dr = (b1.0 - a1.0 - r0.0, b1.1 - a1.1 - r0.1);
    let dd = dr.0 * dr.0 + dr.1 * dr.1;
    let t = if dd == 0.0 {
        0.0
    } else {
        (-(r0.0 * dr.0 + r0.1 * dr.1) / dd).clamp(0.0, 1.0)
    };
    ((r0.0 + t * dr.0).hypot(r0.1 + t * dr.1), t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    const NORTH: f64 = FRAC_PI_2;

    #[test]
    fn the_memoised_sine_and_cosine_are_libms_bit_for_bit() {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        // Far more angles than slots, each asked for twice in a row and again later, so
        // that hits, misses and evictions all happen; the headings a bank of π/6 reaches.
        let mut angles: Vec<f64> = (0..5_000).map(|_| rng.gen_range(-PI..=PI)).collect();
        angles.extend((0..24).map(|k| wrap_angle(0.3 + f64::from(k) * PI / 6.0)));
        angles.extend([0.0, -0.0, PI, -PI, f64::NAN, f64::INFINITY, 1e300]);
        angles.push(f64::from_bits(u64::MAX));
        for round in 0..2 {
            for &x in &angles {
                for _ in 0..2 {
                    let (s, c) = sin_cos(x);
                    let (s0, c0) = x.sin_cos();
                    assert_eq!(
                        (s.to_bits(), c.to_bits()),
                        (s0.to_bits(), c0.to_bits()),
                        "{x} (round {round})"
                    );
                }
            }
        }
    }

    #[test]
    fn the_out_of_range_shortcut_gives_the_rotated_answer_at_the_edge() {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let range_m = 10.0;
        for _ in 0..100_000 {
            let own = Pose::new(
                rng.gen_range(-50.0..50.0),
                rng.gen_range(-50.0..50.0),
                rng.gen_range(-PI..=PI),
            );
            // On the detection circle to within a few ulps, on either side of it, or where
            // the shortcut starts to apply.
            let bearing: f64 = rng.gen_range(-PI..=PI);
            let edge = if rng.gen_bool(0.5) {
                1.0
            } else {
                (1.0 + OUT_OF_RANGE_MARGIN).sqrt()
            };
            let r = range_m * edge * (1.0 + rng.gen_range(-4.0..4.0) * f64::EPSILON);
            let (x, y) = (own.x_m + r * bearing.cos(), own.y_m + r * bearing.sin());
            let (xr, yr) = own.body_frame(x, y);
            let rotated = if yr < 0.0 || xr * xr + yr * yr > range_m * range_m {
                Observation::None
            } else if xr < 0.0 {
                Observation::Left
            } else {
                Observation::Right
            };
            assert_eq!(
                observe(&own, x, y, range_m),
                rotated,
                "{own:?} → ({x}, {y})"
            );
        }
    }

    #[test]
    fn body_frame_puts_east_on_the_right_when_flying_north() {
        let own = Pose::new(0.0, 0.0, NORTH);
        let (x, y) = own.body_frame(3.0, 4.0);
        assert!((x - 3.0).abs() < 1e-12 && (y - 4.0).abs() < 1e-12);
    }

    #[test]
    fn observation_follows_equation_nine() {
        let own = Pose::new(0.0, 0.0, NORTH);
        assert_eq!(observe(&own, -1.0, 5.0, 10.0), Observation::Left);
        assert_eq!(observe(&own, 1.0, 5.0, 10.0), Observation::Right);
        assert_eq!(
            observe(&own, 1.0, -0.01, 10.0),
            Observation::None,
            "behind is not detected"
        );
        assert_eq!(
            observe(&own, 0.0, 10.01, 10.0),
            Observation::None,
            "beyond the range"
        );
        // Heading East: sin θ = 0 and cos θ = 1 exactly, so the boundaries are exact.
        let east = Pose::new(0.0, 0.0, 0.0);
        assert_eq!(
            observe(&east, 5.0, 0.0, 10.0),
            Observation::Right,
            "x' = 0 counts as right"
        );
        assert_eq!(
            observe(&east, 10.0, 0.0, 10.0),
            Observation::Right,
            "d = r is detected"
        );
        assert_eq!(
            observe(&east, 0.0, 3.0, 10.0),
            Observation::Left,
            "y' = 0 is in front, North is left"
        );
    }

    #[test]
    fn advance_banks_first_then_flies() {
        let p = Pose::new(0.0, 0.0, NORTH).advance(PI / 6.0, 1.0);
        assert!((p.heading_rad - (NORTH + PI / 6.0)).abs() < 1e-12);
        assert!((p.x_m - (NORTH + PI / 6.0).cos()).abs() < 1e-12);
        assert!(p.x_m < 0.0, "a left turn from North goes West");
    }

    #[test]
    fn turn_towards_picks_the_closer_heading() {
        let own = Pose::new(0.0, 0.0, NORTH);
        assert_eq!(own.turn_towards(0.0, 10.0, PI / 6.0), Turn::Straight);
        assert_eq!(own.turn_towards(-10.0, 1.0, PI / 6.0), Turn::Left);
        assert_eq!(own.turn_towards(10.0, 1.0, PI / 6.0), Turn::Right);
        assert_eq!(own.turn_towards(0.5, 10.0, PI / 6.0), Turn::Straight);
        assert_eq!(
            own.turn_towards(0.1, -10.0, PI / 6.0),
            Turn::Right,
            "behind, slightly right"
        );
        assert_eq!(
            own.turn_towards(-0.1, -10.0, PI / 6.0),
            Turn::Left,
            "behind, slightly left"
        );
    }

    #[test]
    fn wrap_keeps_angles_in_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
    }
}
