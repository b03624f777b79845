//! Encounter scenarios: where the intruders start and how they fly.
//!
//! Every scenario is the paper's mission — own aircraft leaves home (the origin) heading
//! North for the destination `mission.length_m` North — with intruders placed around it.
//! The paper's two experiments (§4.2 opposite, §4.3 random) are here as written; the others
//! are the geometries and behaviours it leaves as future work. A scenario's random choices
//! (offsets, angles, phases) come from the stream the caller passes, so encounter `i` of a
//! campaign is the same encounter for every controller.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::fmt;
use std::str::FromStr;

use rand::Rng as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::encounter::geometry::{Pose, Turn};
use crate::encounter::params::{IntruderBehaviour, ModelParams};
use crate::rng::Rng;

/// One intruder at the start of a flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntruderStart {
    pub pose: Pose,
    pub behaviour: IntruderBehaviour,
    pub speed_mps: f64,
    /// The direction a circling intruder keeps turning.
    pub circling: Turn,
    /// Altitude above the mission's at the start, m (0: co-altitude).
    pub z_m: f64,
    /// Vertical rate, up positive, m/s, kept throughout; for a pursuer
    /// ([`IntruderBehaviour::Pursuing`]), the fastest it climbs or descends towards own
    /// altitude.
    pub vz_mps: f64,
}

/// The intruders of one encounter.
#[derive(Clone, Debug, PartialEq)]
pub struct Encounter {
    pub intruders: Vec<IntruderStart>,
}

/// The scenarios `sim campaign --scenario` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Scenario {
    /// §4.2: the intruder starts at the destination and flies straight to home.
    Opposite,
    /// §4.3: the intruder starts at the mission's midpoint heading South and turns at random.
    Random,
    /// Head-on from the destination with a lateral offset uniform in ±[`HEAD_ON_OFFSET_M`].
    HeadOn,
    /// Straight tracks crossing at the midpoint at an angle uniform in 0°–180° from either
    /// side, arriving up to [`ARRIVAL_JITTER_S`] early or late.
    Crossing,
    /// Own aircraft catches up with a slower intruder ahead on nearly the same track.
    Overtaking,
    /// An intruder circling (bank every step) near the mission's midpoint.
    Circling,
    /// A pursuer starting near the destination that always turns towards own aircraft.
    Intercepting,
    /// A head-on intruder and a crossing one at once.
    TwoIntruders,
    /// [`Scenario::Crossing`] with an intruder [`FAST_SPEED_RATIO`] times faster than own
    /// aircraft (uniform), still meeting at the midpoint up to [`ARRIVAL_JITTER_S`] off.
    FastCrossing,
    /// A faster intruder ([`OVERTAKER_SPEED_RATIO`]) catching up from behind on nearly
    /// the same track: behind own aircraft, where the paper's sensor cannot see it.
    Overtaken,
    /// A head-on intruder and one crossing from each side at 45°–135°, all at once.
    ThreeIntruders,
    /// [`Scenario::HeadOn`] with the intruder level at an altitude offset uniform in
    /// ±[`ALTITUDE_OFFSET_M`]: most pass clear above or below.
    AltitudeOffset,
    /// [`Scenario::Crossing`] by an intruder climbing or descending at
    /// [`THROUGH_RATE_MPS`], through own altitude as it crosses own track.
    ClimbingThrough,
    /// [`Scenario::Intercepting`] by a pursuer that starts up to [`PURSUER_ALTITUDE_M`] above
    /// or below and follows own altitude at up to [`PURSUER_VERTICAL_MPS`].
    Pursuing3d,
}

/// Largest lateral offset of the head-on scenario, m.
pub const HEAD_ON_OFFSET_M: f64 = 5.0;
/// Largest early or late arrival at the crossing point, s.
pub const ARRIVAL_JITTER_S: f64 = 5.0;
/// The overtaken intruder's speed, as a fraction of own speed.
pub const OVERTAKEN_SPEED_RATIO: f64 = 0.5;
/// How far ahead the overtaken intruder starts, m (outside the sensor's range).
pub const OVERTAKEN_START_M: f64 = 12.0;
/// Largest lateral offset of the overtaken intruder, m.
pub const OVERTAKEN_OFFSET_M: f64 = 1.0;
/// Largest lateral offset of the circling intruder's centre from the track, m.
pub const CIRCLE_OFFSET_M: f64 = 3.0;
/// Largest lateral offset of the pursuer's start, m.
pub const PURSUER_OFFSET_M: f64 = 10.0;
/// The fast crossing intruder's speed range, as multiples of own speed.
pub const FAST_SPEED_RATIO: [f64; 2] = [1.0, 3.0];
/// The overtaking intruder's speed range, as multiples of own speed.
pub const OVERTAKER_SPEED_RATIO: [f64; 2] = [1.5, 3.0];
/// When the overtaking intruder would catch up with own aircraft if neither turned, s.
pub const OVERTAKER_CATCH_UP_S: [f64; 2] = [8.0, 20.0];
/// Largest altitude offset of the altitude-offset intruder, m.
pub const ALTITUDE_OFFSET_M: f64 = 10.0;
/// The climbing-through intruder's vertical speed range, m/s.
pub const THROUGH_RATE_MPS: [f64; 2] = [0.5, 1.5];
/// Largest altitude offset of the 3-D pursuer's start, m.
pub const PURSUER_ALTITUDE_M: f64 = 5.0;
/// The 3-D pursuer's fastest climb or descent, m/s.
pub const PURSUER_VERTICAL_MPS: f64 = 1.0;

impl Scenario {
    /// Every scenario, in the order of their stream keys (new ones go at the end).
    pub const ALL: [Scenario; 14] = [
        Scenario::Opposite,
        Scenario::Random,
        Scenario::HeadOn,
        Scenario::Crossing,
        Scenario::Overtaking,
        Scenario::Circling,
        Scenario::Intercepting,
        Scenario::TwoIntruders,
        Scenario::FastCrossing,
        Scenario::Overtaken,
        Scenario::ThreeIntruders,
        Scenario::AltitudeOffset,
        Scenario::ClimbingThrough,
        Scenario::Pursuing3d,
    ];

    /// Whether the scenario's intruders leave the mission's altitude (the rest fly level
    /// at it).
    pub fn is_3d(self) -> bool {
        matches!(
            self,
            Scenario::AltitudeOffset | Scenario::ClimbingThrough | Scenario::Pursuing3d
        )
    }

    /// How many intruders the scenario flies.
    pub fn intruder_count(self) -> usize {
        match self {
            Scenario::TwoIntruders => 2,
            Scenario::ThreeIntruders => 3,
            _ => 1,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Scenario::Opposite => "opposite",
            Scenario::Random => "random",
            Scenario::HeadOn => "head-on",
            Scenario::Crossing => "crossing",
            Scenario::Overtaking => "overtaking",
            Scenario::Circling => "circling",
            Scenario::Intercepting => "intercepting",
            Scenario::TwoIntruders => "two-intruders",
            Scenario::FastCrossing => "fast-crossing",
            Scenario::Overtaken => "overtaken",
            Scenario::ThreeIntruders => "three-intruders",
            Scenario::AltitudeOffset => "altitude-offset",
            Scenario::ClimbingThrough => "climbing-through",
            Scenario::Pursuing3d => "pursuing-3d",
        }
    }

    /// A key for the scenario's random streams (stable: part of every campaign's results).
    pub fn stream_key(self) -> u64 {
        Scenario::ALL.iter().position(|s| *s == self).unwrap_or(0) as u64
    }

    /// Encounter geometry drawn from `rng` for the model's mission and speeds.
    pub fn encounter(self, params: &ModelParams, rng: &mut Rng) -> Encounter {
        let g = Geometry::new(params);
        let intruders = match self {
            Scenario::Opposite => vec![g.head_on(0.0, IntruderBehaviour::Straight)],
            Scenario::Random => vec![g.straight(
                Pose::new(0.0, g.length_m / 2.0, -FRAC_PI_2),
                IntruderBehaviour::Random,
            )],
            Scenario::HeadOn => vec![g.head_on(
                rng.gen_range(-HEAD_ON_OFFSET_M..=HEAD_ON_OFFSET_M),
                IntruderBehaviour::Straight,
            )],
            Scenario::Crossing => {
                let angle = rng.gen_range(0.0..=PI);
                vec![g.crossing(angle, side(rng), rng.gen_range(-1.0..=1.0))]
            }
            Scenario::Overtaking => vec![IntruderStart {
                speed_mps: g.speed_mps * OVERTAKEN_SPEED_RATIO,
                ..g.straight(
                    Pose::new(
                        rng.gen_range(-OVERTAKEN_OFFSET_M..=OVERTAKEN_OFFSET_M),
                        OVERTAKEN_START_M,
                        FRAC_PI_2,
                    ),
                    IntruderBehaviour::Straight,
                )
            }],
            Scenario::Circling => vec![g.circling(
                rng.gen_range(-CIRCLE_OFFSET_M..=CIRCLE_OFFSET_M),
                rng.gen_range(-PI..PI),
                if rng.gen_bool(0.5) {
                    Turn::Left
                } else {
                    Turn::Right
                },
            )],
            Scenario::Intercepting => vec![g.pursuer(rng)],
            Scenario::TwoIntruders => vec![
                g.head_on(
                    rng.gen_range(-HEAD_ON_OFFSET_M..=HEAD_ON_OFFSET_M),
                    IntruderBehaviour::Straight,
                ),
                g.crossing(FRAC_PI_2, side(rng), rng.gen_range(-1.0..=1.0)),
            ],
            Scenario::FastCrossing => {
                let angle = rng.gen_range(0.0..=PI);
                let side = side(rng);
                let jitter = rng.gen_range(-1.0..=1.0);
                let [low, high] = FAST_SPEED_RATIO;
                let speed = g.speed_mps * rng.gen_range(low..=high);
                vec![g.crossing_at(angle, side, jitter, speed)]
            }
            Scenario::Overtaken => {
                let [low, high] = OVERTAKER_SPEED_RATIO;
                let speed = g.speed_mps * rng.gen_range(low..=high);
                let [soon, late] = OVERTAKER_CATCH_UP_S;
                let behind_m = rng.gen_range(soon..=late) * (speed - g.speed_mps);
                let offset = rng.gen_range(-OVERTAKEN_OFFSET_M..=OVERTAKEN_OFFSET_M);
                vec![IntruderStart {
                    speed_mps: speed,
                    ..g.straight(
                        Pose::new(offset, -behind_m, FRAC_PI_2),
                        IntruderBehaviour::Straight,
                    )
                }]
            }
            Scenario::ThreeIntruders => {
                let from_right = rng.gen_range(FRAC_PI_4..=3.0 * FRAC_PI_4);
                let from_left = rng.gen_range(FRAC_PI_4..=3.0 * FRAC_PI_4);
                vec![
                    g.head_on(
                        rng.gen_range(-HEAD_ON_OFFSET_M..=HEAD_ON_OFFSET_M),
                        IntruderBehaviour::Straight,
                    ),
                    g.crossing(from_right, 1.0, rng.gen_range(-1.0..=1.0)),
                    g.crossing(from_left, -1.0, rng.gen_range(-1.0..=1.0)),
                ]
            }
            Scenario::AltitudeOffset => vec![IntruderStart {
                z_m: rng.gen_range(-ALTITUDE_OFFSET_M..=ALTITUDE_OFFSET_M),
                ..g.head_on(
                    rng.gen_range(-HEAD_ON_OFFSET_M..=HEAD_ON_OFFSET_M),
                    IntruderBehaviour::Straight,
                )
            }],
            Scenario::ClimbingThrough => {
                let angle = rng.gen_range(0.0..=PI);
                let side = side(rng);
                let jitter = rng.gen_range(-1.0..=1.0);
                let [slow, fast] = THROUGH_RATE_MPS;
                let vz_mps =
                    rng.gen_range(slow..=fast) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                // It reaches the crossing point (and own altitude) when the jitter says.
                let crossing_s = g.length_m / 2.0 / g.speed_mps + jitter * ARRIVAL_JITTER_S;
                vec![IntruderStart {
                    z_m: -vz_mps * crossing_s,
                    vz_mps,
                    ..g.crossing(angle, side, jitter)
                }]
            }
            Scenario::Pursuing3d => {
                let pursuer = g.pursuer(rng);
                vec![IntruderStart {
                    z_m: rng.gen_range(-PURSUER_ALTITUDE_M..=PURSUER_ALTITUDE_M),
                    vz_mps: PURSUER_VERTICAL_MPS,
                    behaviour: IntruderBehaviour::Pursuing,
                    ..pursuer
                }]
            }
        };
        Encounter { intruders }
    }
}

/// Left (+1) or right (−1), evenly.
fn side(rng: &mut Rng) -> f64 {
    if rng.gen_bool(0.5) {
        1.0
    } else {
        -1.0
    }
}

/// The mission the scenarios are built around.
#[derive(Clone, Copy, Debug)]
pub struct Geometry {
    pub length_m: f64,
    pub speed_mps: f64,
    pub bank_rad: f64,
    pub step_m: f64,
}

impl Geometry {
    pub fn new(params: &ModelParams) -> Geometry {
        Geometry {
            length_m: params.mission.length_m,
            speed_mps: params.dynamics.speed_mps,
            bank_rad: params.dynamics.bank_angle_rad,
            step_m: params.step_length_m(),
        }
    }

    fn straight(&self, pose: Pose, behaviour: IntruderBehaviour) -> IntruderStart {
        IntruderStart {
            pose,
            behaviour,
            speed_mps: self.speed_mps,
            circling: Turn::Left,
            z_m: 0.0,
            vz_mps: 0.0,
        }
    }

    /// A pursuer up to [`PURSUER_OFFSET_M`] East or West of the destination, heading for
    /// home and turning towards own aircraft every step.
    fn pursuer(&self, rng: &mut Rng) -> IntruderStart {
        let x = rng.gen_range(-PURSUER_OFFSET_M..=PURSUER_OFFSET_M);
        let start = Pose::new(x, self.length_m, 0.0);
        self.straight(
            Pose::new(x, self.length_m, start.bearing_to(0.0, 0.0)),
            IntruderBehaviour::Intercepting,
        )
    }

    /// At the destination shifted `offset_m` East, flying South.
    fn head_on(&self, offset_m: f64, behaviour: IntruderBehaviour) -> IntruderStart {
        self.straight(Pose::new(offset_m, self.length_m, -FRAC_PI_2), behaviour)
    }

    /// A straight intruder whose track crosses own track at the mission's midpoint at
    /// `angle_rad` (0: same direction, π: head-on), coming from the right for `side` = +1
    /// and the left for −1, reaching the midpoint `jitter` × [`ARRIVAL_JITTER_S`] after own
    /// aircraft would (negative: before).
    pub fn crossing(&self, angle_rad: f64, side: f64, jitter: f64) -> IntruderStart {
        self.crossing_at(angle_rad, side, jitter, self.speed_mps)
    }

    /// [`Geometry::crossing`] by an intruder flying `speed_mps`: it starts as far out as
    /// it flies in the time own aircraft takes to the midpoint (plus the jitter).
    pub fn crossing_at(
        &self,
        angle_rad: f64,
        side: f64,
        jitter: f64,
        speed_mps: f64,
    ) -> IntruderStart {
        let heading = FRAC_PI_2 + side * angle_rad;
        let own_to_go_m = self.length_m / 2.0 + jitter * ARRIVAL_JITTER_S * self.speed_mps;
        let to_go_m = own_to_go_m * (speed_mps / self.speed_mps);
        let (s, c) = heading.sin_cos();
        IntruderStart {
            speed_mps,
            ..self.straight(
                Pose::new(-to_go_m * c, self.length_m / 2.0 - to_go_m * s, heading),
                IntruderBehaviour::Straight,
            )
        }
    }

    /// On the circle an intruder banking every step flies, centred `offset_m` East of the
    /// midpoint, at `phase_rad` around it, turning `turn`.
    fn circling(&self, offset_m: f64, phase_rad: f64, turn: Turn) -> IntruderStart {
        // A regular polygon with side step_m and exterior angle bank_rad.
        let radius = self.step_m / (2.0 * (self.bank_rad / 2.0).sin());
        let (cx, cy) = (offset_m, self.length_m / 2.0);
        // Turn-then-fly: after this step's bank the chord to the next vertex is flown.
        let heading = phase_rad + turn.sign() * (FRAC_PI_2 - self.bank_rad / 2.0);
        IntruderStart {
            circling: turn,
            behaviour: IntruderBehaviour::Circling,
            ..self.straight(
                Pose::new(
                    cx + radius * phase_rad.cos(),
                    cy + radius * phase_rad.sin(),
                    heading,
                ),
                IntruderBehaviour::Circling,
            )
        }
    }
}

impl fmt::Display for Scenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// By name, as in `sim campaign --scenario` (a model file's `initial_belief.scenarios`).
impl Serialize for Scenario {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Scenario {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Scenario, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

impl FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Scenario, String> {
        super::parse_named("scenario", s, &Scenario::ALL, Scenario::name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{stream, Purpose};

    fn params() -> ModelParams {
        ModelParams::default()
    }

    #[test]
    fn the_papers_experiments_are_placed_as_written() {
        let mut rng = stream(1, Purpose::Scenario, &[0]);
        let o = Scenario::Opposite.encounter(&params(), &mut rng);
        assert_eq!(o.intruders.len(), 1);
        let i = o.intruders[0];
        assert_eq!((i.pose.x_m, i.pose.y_m), (0.0, 30.0), "at the destination");
        assert!(
            (i.pose.heading_rad + FRAC_PI_2).abs() < 1e-12,
            "flying South"
        );
        assert_eq!(i.behaviour, IntruderBehaviour::Straight);
        let r = Scenario::Random.encounter(&params(), &mut rng).intruders[0];
        assert_eq!((r.pose.x_m, r.pose.y_m), (0.0, 15.0), "the midpoint");
        assert_eq!(r.behaviour, IntruderBehaviour::Random);
    }

    #[test]
    fn crossing_tracks_meet_at_the_midpoint_on_time() {
        let g = Geometry::new(&params());
        for angle_deg in [0.0f64, 45.0, 90.0, 135.0, 180.0] {
            for side in [1.0, -1.0] {
                let i = g.crossing(angle_deg.to_radians(), side, 0.0);
                let at_15s = i.pose.advance(0.0, 15.0);
                assert!(
                    at_15s.x_m.abs() < 1e-9 && (at_15s.y_m - 15.0).abs() < 1e-9,
                    "{angle_deg}° side {side}: {at_15s:?}"
                );
            }
        }
        let from_right = g.crossing(FRAC_PI_2, 1.0, 0.0);
        assert!(from_right.pose.x_m > 14.9, "side +1 comes from the East");
    }

    #[test]
    fn fast_crossings_meet_at_the_midpoint_on_time_at_their_own_speed() {
        let g = Geometry::new(&params());
        for speed in [1.0, 2.0, 3.0] {
            for jitter in [-1.0, 0.0, 1.0] {
                let i = g.crossing_at(FRAC_PI_2, 1.0, jitter, speed);
                assert_eq!(i.speed_mps, speed);
                // Own aircraft reaches the midpoint after 15 s; the intruder 5 s × jitter later.
                let t_s = 15.0 + 5.0 * jitter;
                let there = i.pose.advance(0.0, speed * t_s);
                assert!(
                    there.x_m.abs() < 1e-9 && (there.y_m - 15.0).abs() < 1e-9,
                    "{speed} m/s, jitter {jitter}: {there:?}"
                );
            }
        }
        let mut rng = stream(1, Purpose::Scenario, &[0]);
        for _ in 0..200 {
            let i = Scenario::FastCrossing
                .encounter(&params(), &mut rng)
                .intruders[0];
            assert!((1.0..=3.0).contains(&i.speed_mps), "{}", i.speed_mps);
        }
    }

    #[test]
    fn an_overtaker_comes_from_behind_faster_and_would_catch_up_mid_mission() {
        let mut rng = stream(2, Purpose::Scenario, &[0]);
        for _ in 0..200 {
            let i = Scenario::Overtaken.encounter(&params(), &mut rng).intruders[0];
            assert!((1.5..=3.0).contains(&i.speed_mps), "{}", i.speed_mps);
            assert!(
                i.pose.y_m < 0.0 && i.pose.x_m.abs() <= 1.0,
                "behind home: {i:?}"
            );
            assert!(
                (i.pose.heading_rad - FRAC_PI_2).abs() < 1e-12,
                "flying North"
            );
            let catch_up_s = -i.pose.y_m / (i.speed_mps - 1.0);
            assert!(
                (8.0 - 1e-9..=20.0 + 1e-9).contains(&catch_up_s),
                "{catch_up_s}"
            );
        }
    }

    #[test]
    fn three_intruders_come_head_on_and_from_both_sides() {
        let mut rng = stream(3, Purpose::Scenario, &[0]);
        for _ in 0..100 {
            let e = Scenario::ThreeIntruders.encounter(&params(), &mut rng);
            let [ahead, right, left] = e.intruders[..] else {
                panic!("three intruders: {e:?}")
            };
            assert!(
                (ahead.pose.heading_rad + FRAC_PI_2).abs() < 1e-12,
                "head-on"
            );
            assert!(
                right.pose.x_m > 0.0 && left.pose.x_m < 0.0,
                "{right:?} {left:?}"
            );
        }
    }

    #[test]
    fn a_circling_intruder_stays_on_its_circle() {
        let g = Geometry::new(&params());
        let i = g.circling(1.0, 0.3, Turn::Right);
        let mut p = i.pose;
        let radius = 1.0 / (2.0 * (g.bank_rad / 2.0).sin());
        for _ in 0..24 {
            // The polygon's vertices are on the circle after turn-then-fly steps.
            p = p.advance(Turn::Right.sign() * g.bank_rad, g.step_m);
            let r = (p.x_m - 1.0).hypot(p.y_m - 15.0);
            assert!((r - radius).abs() < 1e-9, "r = {r}");
        }
    }

    #[test]
    fn names_round_trip_and_unknown_names_list_the_choices() {
        for s in Scenario::ALL {
            assert_eq!(s.name().parse::<Scenario>(), Ok(s));
        }
        let e = "hover".parse::<Scenario>().unwrap_err();
        assert!(
            e.contains("opposite") && e.contains("three-intruders"),
            "{e}"
        );
    }
}
