//! The paper's encounter model (§3) as a [`Pomdp`].
//!
//! Two aircraft fly in a plane at the same speed. A state is (x1, y1, θ1, x2, y2, θ2, u)
//! plus the bookkeeping an episode needs (steps since first detection, a circling
//! intruder's direction). Beyond the paper, the intruder may fly its own speed (drawn per
//! encounter from `intruder.speed_range_mps`) and an NMAC may be judged along each step
//! (`reward.nmac_along_step`). Own aircraft banks left, flies straight or banks right (eq. 6);
//! the intruder follows its behaviour model; the observation is L/R/N from eqs. (7)–(9);
//! rewards follow Table 1. b0 is the belief *at first detection*: see
//! [`EncounterModel::sample_initial_state`] and `docs/model.md` for why and how. A model with
//! a `[vertical]` section is 3-D ([`vertical`]): altitudes, three more actions and the NMAC
//! cylinder; without one, nothing of it is drawn or stored, and the plane is the paper's.

pub mod geometry;
pub mod intruder;
pub mod params;
pub mod policy;
pub mod sensor;
pub mod vertical;

use rand::Rng as _;
use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_2;

use crate::pomdp::{Pomdp, Rng, Step};
use geometry::closest_approach_at;
use geometry::{Observation, Pose, Turn};
use intruder::{intruder_turn, pursuit_vertical_rate_mps};
use params::{InitialBeliefKind, IntruderBehaviour, Invalid, ModelParams, Nearest, ReleaseFlight};
use sensor::{Intruder, Own, SensorModel, NOT_DETECTED};
use vertical::{cylinder_intrusion, horizontal_after, Manoeuvre};

/// One state of the encounter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EncounterState {
    pub own: Pose,
    pub intruder: Pose,
    /// u, own speed.
    pub speed_mps: f64,
    /// The intruder's speed (u in the paper, where both fly the same).
    pub intruder_speed_mps: f64,
    /// Whether the step that led here passed within the NMAC radius between the decisions
    /// (`reward.nmac_along_step`; always false otherwise).
    pub nmac_on_the_way: bool,
    /// Steps since first detection.
    pub steps: u32,
    /// The direction a circling intruder keeps turning.
    pub circling: Turn,
    /// How the intruder turns: `intruder.behaviour`, or one of `intruder.mixture`'s.
    pub behaviour: IntruderBehaviour,
    /// The error of the intruder's reported position this decision, (East, North) m: drawn
    /// afresh every step when `sensor.position_sigma_m` > 0, zero otherwise.
    pub report_error_m: [f64; 2],
    /// Own altitude above the mission's, m (3-D models; 0 in the plane).
    pub own_z_m: f64,
    /// The intruder's altitude above the mission's, m (3-D models; 0 in the plane).
    pub intruder_z_m: f64,
    /// The intruder's vertical rate, up positive, m/s (3-D models; 0 in the plane).
    pub intruder_vz_mps: f64,
}

/// The default policy's action with `protocol.release_flight = "direct"`: straight at the
/// destination (and, 3-D, back to the mission's altitude). Beyond every model's actions (a
/// node never carries it).
pub const DIRECT: usize = 6;

/// Attempts at drawing an encounter that reaches first detection before giving up on it.
const MAX_SPAWN_ATTEMPTS: usize = 10_000;

/// The encounter model, built from validated parameters.
#[derive(Clone, Debug)]
pub struct EncounterModel {
    params: ModelParams,
    sensor: SensorModel,
    step_m: f64,
    destination: (f64, f64),
}

impl EncounterModel {
    /// The model for `params`, or the first invalid parameter.
    pub fn new(params: ModelParams) -> Result<EncounterModel, Invalid> {
        params.validate()?;
        let step_m = params.step_length_m();
        let destination = (0.0, params.mission.length_m);
        Ok(EncounterModel {
            sensor: SensorModel::new(&params.sensor),
            params,
            step_m,
            destination,
        })
    }

    pub fn params(&self) -> &ModelParams {
        &self.params
    }

    /// The destination, `mission.length_m` North of home (the origin).
    pub fn destination(&self) -> (f64, f64) {
        self.destination
    }

    /// The observation model the policy sees.
    pub fn sensor(&self) -> &SensorModel {
        &self.sensor
    }

    /// Whether the model is 3-D (a `[vertical]` section).
    pub fn is_3d(&self) -> bool {
        self.params.vertical.is_some()
    }

    /// The intruder as the sensor reports it in state `s`: its position (with the
    /// report's error), altitude and velocity.
    pub fn reported_intruder(&self, s: &EncounterState) -> Intruder {
        Intruder::flying(0, &s.intruder, s.intruder_speed_mps)
            .at_altitude(s.intruder_z_m, s.intruder_vz_mps)
            .reported_with(s.report_error_m)
    }

    /// The observation in state `s`: eqs. (7)–(9), or the informed sensor's.
    pub fn observation(&self, s: &EncounterState) -> usize {
        if let SensorModel::Lrn { range_m } = self.sensor {
            // Hot path: L/R/N needs the positions only, not the velocities (two sines and
            // cosines a step).
            let [ex, ey] = s.report_error_m;
            let (x_m, y_m) = (s.intruder.x_m + ex, s.intruder.y_m + ey);
            return geometry::observe(&s.own, x_m, y_m, range_m).index();
        }
        let own = Own::flying(s.own, s.speed_mps).at_altitude(s.own_z_m);
        self.sensor.observe(&own, &self.reported_intruder(s))
    }

    /// The paper's L/R/N in state `s` at the model's detection range, whatever sensor the
    /// policy sees: what the rule-based controller reacts to.
    pub fn lrn_observation(&self, s: &EncounterState) -> Observation {
        let t = self.reported_intruder(s);
        geometry::observe(&s.own, t.x_m, t.y_m, self.sensor.range_m())
    }

    /// A fresh report error ([`sensor::report_error`] with `sensor.position_sigma_m`).
    fn report_error(&self, rng: &mut Rng) -> [f64; 2] {
        sensor::report_error(self.params.sensor.position_sigma_m(), rng)
    }

    /// Whether the sensor detects the intruder in `s`.
    fn detects(&self, s: &EncounterState) -> bool {
        self.observation(s) != NOT_DETECTED
    }

    /// The intruder's reported horizontal distance and whether it reads closing, when it is
    /// detected.
    fn detected_nearest(&self, s: &EncounterState) -> Option<Nearest> {
        let observation = self.observation(s);
        (observation != NOT_DETECTED).then(|| {
            let t = self.reported_intruder(s);
            Nearest {
                distance_m: s.own.distance_to(t.x_m, t.y_m),
                closing: self.sensor.closing(observation),
            }
        })
    }

    /// Horizontal distance between the aircraft.
    pub fn separation_m(&self, s: &EncounterState) -> f64 {
        s.own.distance_to(s.intruder.x_m, s.intruder.y_m)
    }

    /// Whether own aircraft at `own`, `own_z_m` above the mission's altitude, has arrived:
    /// within the destination radius and (3-D) back at the mission's altitude.
    pub fn at_destination(&self, own: &Pose, own_z_m: f64) -> bool {
        let r = self.params.mission.destination_radius_m;
        own.distance_squared_to(self.destination.0, self.destination.1) <= r * r
            && self
                .params
                .vertical
                .as_ref()
                .is_none_or(|v| own_z_m.abs() <= v.altitude_tolerance_m)
    }

    /// The NMAC cylinder's half-height (infinite in the plane: every altitude is the same).
    pub fn nmac_half_height_m(&self) -> f64 {
        self.params
            .vertical
            .as_ref()
            .map_or(f64::INFINITY, |v| v.nmac_half_height_m)
    }

    /// Whether the aircraft are within the NMAC radius (3-D: the cylinder) now, or passed
    /// within it on the step that led here when the model judges NMACs along the step.
    pub fn is_nmac(&self, s: &EncounterState) -> bool {
        let r = self.params.reward.nmac_radius_m;
        s.nmac_on_the_way
            || (s.own.distance_squared_to(s.intruder.x_m, s.intruder.y_m) <= r * r
                && (s.intruder_z_m - s.own_z_m).abs() <= self.nmac_half_height_m())
    }

    /// An intruder speed for a new encounter: drawn from `intruder.speed_range_mps`, or own
    /// speed (drawing nothing, so the paper's model keeps its random streams).
    fn intruder_speed(&self, rng: &mut Rng) -> f64 {
        let own = self.params.dynamics.speed_mps;
        match self.params.intruder.speed_bounds_mps(own) {
            [low, high] if low < high => rng.gen_range(low..=high),
            [speed, _] => speed,
        }
    }

    /// "Fly towards the destination" with the paper's discrete turns.
    pub fn towards_destination(&self, own: &Pose) -> Turn {
        own.turn_towards(
            self.destination.0,
            self.destination.1,
            self.params.dynamics.bank_angle_rad,
        )
    }

    /// Own aircraft after `action` from `s`, and its altitude: a bank (or straight) then one
    /// step, level; a 3-D [`Manoeuvre`]; or [`DIRECT`], straight at the destination and (3-D)
    /// back towards the mission's altitude once no intruder is detected (while one is, the
    /// released aircraft keeps the altitude the avoidance left it at).
    fn own_step(&self, s: &EncounterState, action: usize) -> (Pose, f64) {
        let (own, own_z_m) = (&s.own, s.own_z_m);
        if let Some(turn) = Turn::from_index(action) {
            let bank = turn.sign() * self.params.dynamics.bank_angle_rad;
            return (own.advance(bank, self.step_m), own_z_m);
        }
        let dt_s = self.params.dynamics.flight_time_s;
        match (Manoeuvre::from_index(action), &self.params.vertical) {
            (Some(m), Some(v)) => (
                horizontal_after(m, own, self.step_m),
                v.altitude_after(own_z_m, Some(m), false, dt_s),
            ),
            (_, vertical) => (
                own.step_towards(self.destination.0, self.destination.1, self.step_m),
                vertical.as_ref().map_or(own_z_m, |v| {
                    let returning = !v.keeps_altitude(self.detected_nearest(s));
                    v.altitude_after(own_z_m, None, returning, dt_s)
                }),
            ),
        }
    }

    /// Moves both aircraft one step: own with `action` (a turn's index or [`DIRECT`]), the
    /// intruder by its behaviour.
    pub fn advance(&self, s: &EncounterState, action: usize, draw: u64) -> EncounterState {
        let bank = self.params.dynamics.bank_angle_rad;
        let theirs = intruder_turn(s.behaviour, &s.intruder, &s.own, s.circling, bank, draw);
        let (own, own_z_m) = self.own_step(s, action);
        let dt_s = self.params.dynamics.flight_time_s;
        let intruder = s
            .intruder
            .advance(theirs.sign() * bank, s.intruder_speed_mps * dt_s);
        let intruder_vz_mps = self
            .params
            .vertical
            .as_ref()
            .and_then(|v| {
                pursuit_vertical_rate_mps(
                    s.behaviour,
                    s.intruder_z_m,
                    s.own_z_m,
                    v.pursuer_vertical_mps(),
                    dt_s,
                )
            })
            .unwrap_or(s.intruder_vz_mps);
        let intruder_z_m = s.intruder_z_m + intruder_vz_mps * dt_s;
        let radius_m = self.params.reward.nmac_radius_m;
        let nmac_on_the_way = self.params.nmac_along_step()
            && if self.is_3d() {
                let r0 = (s.intruder.x_m - s.own.x_m, s.intruder.y_m - s.own.y_m);
                let r1 = (intruder.x_m - own.x_m, intruder.y_m - own.y_m);
                let z0 = s.intruder_z_m - s.own_z_m;
                cylinder_intrusion(
                    r0,
                    (r1.0 - r0.0, r1.1 - r0.1),
                    z0,
                    intruder_z_m - own_z_m - z0,
                    radius_m,
                    self.nmac_half_height_m(),
                )
            } else {
                let (miss_m, _) = closest_approach_at(
                    (s.own.x_m, s.own.y_m),
                    (own.x_m, own.y_m),
                    (s.intruder.x_m, s.intruder.y_m),
                    (intruder.x_m, intruder.y_m),
                );
                miss_m <= radius_m
            };
        EncounterState {
            own,
            intruder,
            own_z_m,
            intruder_z_m,
            intruder_vz_mps,
            steps: s.steps + 1,
            nmac_on_the_way,
            ..*s
        }
    }

    /// Table 1, judged in the state the action leads to: −100 in an NMAC, otherwise +100
    /// on arrival, otherwise −1 for banking and 0 for flying straight (or [`DIRECT`]: the
    /// mission's own flight is not a manoeuvre). 3-D: a hold pays `vertical.hold_reward`,
    /// and every metre of altitude changed (climbing, descending, returning) pays
    /// `vertical.altitude_reward_per_m`, on top of the rest.
    fn reward(&self, s: &EncounterState, next: &EncounterState, action: usize) -> f64 {
        let r = &self.params.reward;
        if self.is_nmac(next) {
            return r.nmac_reward;
        }
        let altitude = self.params.vertical.as_ref().map_or(0.0, |v| {
            v.altitude_reward_per_m * (next.own_z_m - s.own_z_m).abs()
        });
        altitude
            + if self.at_destination(&next.own, next.own_z_m) {
                r.destination_reward
            } else if matches!(Turn::from_index(action), Some(Turn::Left | Turn::Right)) {
                r.bank_reward
            } else if let (Some(Manoeuvre::Hold), Some(v)) =
                (Manoeuvre::from_index(action), &self.params.vertical)
            {
                v.hold_reward
            } else {
                0.0
            }
    }

    /// The intruder's altitude and vertical rate at first detection (3-D), or level flight
    /// (drawing nothing, so a plane model keeps its random streams).
    fn intruder_altitude(&self, rng: &mut Rng) -> (f64, f64) {
        let Some(v) = &self.params.vertical else {
            return (0.0, 0.0);
        };
        let uniform = |[low, high]: [f64; 2], rng: &mut Rng| {
            if low < high {
                rng.gen_range(low..=high)
            } else {
                low
            }
        };
        let z = uniform(v.intruder_altitude_m, rng);
        (z, uniform(v.intruder_vertical_rate_mps, rng))
    }

    /// The behaviour of one encounter's intruder: one of `intruder.mixture`'s by its share,
    /// else `intruder.behaviour`; draws nothing when there is no mixture, so a b0 without
    /// one keeps its streams.
    fn intruder_behaviour(&self, rng: &mut Rng) -> IntruderBehaviour {
        let i = &self.params.intruder;
        if i.mixture.is_empty() {
            return i.behaviour;
        }
        by_share(&i.mixture, rng.gen()).unwrap_or(i.behaviour)
    }

    /// Whether an `approach` draw is a late detection instead (`late_fraction`); draws
    /// nothing when there are none, so a b0 without them keeps its streams.
    fn late_detection(&self, rng: &mut Rng) -> bool {
        let p = self.params.initial_belief.late_fraction;
        p > 0.0 && rng.gen::<f64>() < p
    }

    /// The reference implementation's b0: own aircraft `destination_ahead_m` short of the
    /// destination and heading to it; the intruder uniform by area in the detection
    /// half-disc (the informed sensor: the disc) between `min_range_m` and the detection
    /// range, with a uniform heading.
    fn sector(&self, rng: &mut Rng) -> EncounterState {
        let b = &self.params.initial_belief;
        let r_max = self.params.sensor.detection_range_m;
        let radius = rng
            .gen_range(b.min_range_m * b.min_range_m..=r_max * r_max)
            .sqrt();
        // Bearing from own heading: within ±90° is the front half-disc (y′ ≥ 0), what the
        // paper's sensor sees; the informed sensor sees all around.
        let bearing = if self.sensor.is_lrn() {
            FRAC_PI_2 + rng.gen_range(-FRAC_PI_2..=FRAC_PI_2)
        } else {
            rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI)
        };
        let heading = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let circling = if rng.gen_bool(0.5) {
            Turn::Left
        } else {
            Turn::Right
        };
        let own = Pose::new(0.0, self.destination.1 - b.destination_ahead_m, FRAC_PI_2);
        let intruder_speed_mps = self.intruder_speed(rng);
        let report_error_m = self.report_error(rng);
        let (intruder_z_m, intruder_vz_mps) = self.intruder_altitude(rng);
        let behaviour = self.intruder_behaviour(rng);
        EncounterState {
            intruder: Pose::new(
                own.x_m + radius * bearing.cos(),
                own.y_m + radius * bearing.sin(),
                heading,
            ),
            own,
            speed_mps: self.params.dynamics.speed_mps,
            intruder_speed_mps,
            nmac_on_the_way: false,
            steps: 0,
            circling,
            behaviour,
            report_error_m,
            own_z_m: 0.0,
            intruder_z_m,
            intruder_vz_mps,
        }
    }

    /// One draw of the encounter before detection: home, heading North; the intruder
    /// uniformly in the spawn disc around the mission's midpoint, outside the sensor, with a
    /// uniform heading. Both fly (own towards the destination) until the first detection,
    /// which is returned; `None` if own arrives or time runs out first.
    fn try_spawn(&self, rng: &mut Rng) -> Option<EncounterState> {
        let b = &self.params.initial_belief;
        let radius = b.spawn_radius_m * rng.gen::<f64>().sqrt();
        let angle = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let heading = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let circling = if rng.gen_bool(0.5) {
            Turn::Left
        } else {
            Turn::Right
        };
        let behaviour = self.intruder_behaviour(rng);
        let s = EncounterState {
            own: Pose::new(0.0, 0.0, FRAC_PI_2),
            intruder: Pose::new(
                radius * angle.cos(),
                self.destination.1 / 2.0 + radius * angle.sin(),
                heading,
            ),
            speed_mps: self.params.dynamics.speed_mps,
            intruder_speed_mps: self.intruder_speed(rng),
            nmac_on_the_way: false,
            steps: 0,
            circling,
            behaviour,
            report_error_m: self.report_error(rng),
            own_z_m: 0.0,
            intruder_z_m: 0.0,
            intruder_vz_mps: 0.0,
        };
        if self.detects(&s) {
            return None;
        }
        let s = self.fly_until_detected(s, rng)?;
        // The altitude is drawn at the detection: `vertical.intruder_altitude_m` is where b0
        // puts the intruder relative to own.
        let (intruder_z_m, intruder_vz_mps) = self.intruder_altitude(rng);
        Some(EncounterState {
            intruder_z_m,
            intruder_vz_mps,
            ..s
        })
    }

    /// Both aircraft fly from `s` (own on the mission) for up to
    /// `initial_belief.max_approach_steps` until the sensor first detects the intruder: that
    /// state, its step count reset; `None` if own arrives or time runs out first.
    fn fly_until_detected(&self, mut s: EncounterState, rng: &mut Rng) -> Option<EncounterState> {
        for _ in 0..self.params.initial_belief.max_approach_steps {
            s = self.advance(&s, self.default_action(&s), rng.gen());
            s.report_error_m = self.report_error(rng);
            if self.at_destination(&s.own, s.own_z_m) {
                return None;
            }
            if self.detects(&s) {
                return Some(EncounterState { steps: 0, ..s });
            }
        }
        None
    }

    /// One draw of a scenario's encounter (`initial_belief.scenarios`, by weight) at its
    /// first detection: own at home heading North on the mission, the intruder where and as
    /// the simulator's scenario starts it (altitude and vertical rate included), both flown
    /// until detected (at once, for an intruder that starts within range); `None` if it
    /// never is.
    fn try_scenario(&self, rng: &mut Rng) -> Option<EncounterState> {
        let scenarios = &self.params.initial_belief.scenarios;
        let total: f64 = scenarios.values().sum();
        let scenario = by_share(scenarios, rng.gen::<f64>() * total)
            .or_else(|| scenarios.keys().next_back().copied())?;
        let start = *scenario.encounter(&self.params, rng).intruders.first()?;
        let s = EncounterState {
            own: Pose::new(0.0, 0.0, FRAC_PI_2),
            intruder: start.pose,
            speed_mps: self.params.dynamics.speed_mps,
            intruder_speed_mps: start.speed_mps,
            nmac_on_the_way: false,
            steps: 0,
            circling: start.circling,
            behaviour: start.behaviour,
            report_error_m: self.report_error(rng),
            own_z_m: 0.0,
            intruder_z_m: start.z_m,
            intruder_vz_mps: start.vz_mps,
        };
        if self.detects(&s) {
            return Some(s);
        }
        self.fly_until_detected(s, rng)
    }

    /// The opposite-flight geometry at the moment of detection, used only if no random
    /// spawn reached a detection: the intruder dead ahead at the detection range.
    fn head_on_at_detection(&self) -> EncounterState {
        let range = self.params.sensor.detection_range_m;
        let own_y = (self.destination.1 - range) / 2.0;
        EncounterState {
            own: Pose::new(0.0, own_y.max(0.0), FRAC_PI_2),
            intruder: Pose::new(0.0, own_y.max(0.0) + range, -FRAC_PI_2),
            speed_mps: self.params.dynamics.speed_mps,
            intruder_speed_mps: self.params.dynamics.speed_mps,
            nmac_on_the_way: false,
            steps: 0,
            circling: Turn::Left,
            behaviour: self.params.intruder.behaviour,
            report_error_m: [0.0, 0.0],
            own_z_m: 0.0,
            intruder_z_m: 0.0,
            intruder_vz_mps: 0.0,
        }
    }
}

/// The key whose share the draw `u` falls in, the shares laid end to end in key order
/// (`None` past the last: what is left over).
fn by_share<K: Copy>(shares: &BTreeMap<K, f64>, mut u: f64) -> Option<K> {
    for (key, share) in shares {
        if u < *share {
            return Some(*key);
        }
        u -= share;
    }
    None
}

impl Pomdp for EncounterModel {
    type State = EncounterState;

    /// The paper's three turns; a 3-D model adds climb, descend and hold.
    fn num_actions(&self) -> usize {
        if self.is_3d() {
            3 + Manoeuvre::ALL.len()
        } else {
            3
        }
    }
    fn num_observations(&self) -> usize {
        self.sensor.count()
    }
    fn action_name(&self, action: usize) -> String {
        match (Turn::from_index(action), Manoeuvre::from_index(action)) {
            (Some(turn), _) => turn.name(),
            (None, Some(m)) if self.is_3d() => m.name(),
            _ if action == DIRECT => "direct",
            _ => "?",
        }
        .to_string()
    }
    fn observation_name(&self, observation: usize) -> String {
        self.sensor.name(observation)
    }
    fn discount(&self) -> f64 {
        self.params.reward.discount
    }
    fn max_abs_reward(&self) -> f64 {
        let r = &self.params.reward;
        r.nmac_reward
            .abs()
            .max(r.bank_reward.abs())
            .max(r.destination_reward.abs())
    }

    /// b0 is the state at first detection (see `docs/model.md`): either the reference's
    /// sector distribution, or simulated approaches from a spawn disc.
    fn sample_initial_state(&self, rng: &mut Rng) -> EncounterState {
        match self.params.initial_belief.kind {
            InitialBeliefKind::Sector => self.sector(rng),
            InitialBeliefKind::Approach | InitialBeliefKind::Scenarios
                if self.late_detection(rng) =>
            {
                self.sector(rng)
            }
            InitialBeliefKind::Approach => (0..MAX_SPAWN_ATTEMPTS)
                .find_map(|_| self.try_spawn(rng))
                .unwrap_or_else(|| self.head_on_at_detection()),
            InitialBeliefKind::Scenarios => (0..MAX_SPAWN_ATTEMPTS)
                .find_map(|_| self.try_scenario(rng))
                .unwrap_or_else(|| self.head_on_at_detection()),
        }
    }

    fn step(&self, s: &EncounterState, action: usize, rng: &mut Rng) -> Step<EncounterState> {
        let mut next = self.advance(s, action, rng.gen());
        next.report_error_m = self.report_error(rng);
        Step {
            observation: self.observation(&next),
            reward: self.reward(s, &next, action),
            state: next,
        }
    }

    fn is_terminal(&self, s: &EncounterState) -> bool {
        self.at_destination(&s.own, s.own_z_m) || s.steps >= self.params.mission.max_steps
    }

    /// The value of flying straight to the destination with nothing in the way: the
    /// arrival reward, discounted by the fewest steps that can cover the distance.
    fn upper_bound(&self, s: &EncounterState) -> f64 {
        if self.is_terminal(s) {
            return 0.0;
        }
        let m = &self.params.mission;
        let to_go =
            s.own.distance_to(self.destination.0, self.destination.1) - m.destination_radius_m;
        let steps = (to_go / self.step_m).ceil().max(1.0);
        let reward = self.params.reward.destination_reward;
        if steps > f64::from(m.max_steps - s.steps) || reward <= 0.0 {
            0.0
        } else {
            reward * self.discount().powf(steps - 1.0)
        }
    }

    /// The mission: `protocol.release_flight`'s discrete turn towards the destination, or
    /// [`DIRECT`].
    fn default_action(&self, s: &EncounterState) -> usize {
        match self.params.protocol.release_flight() {
            ReleaseFlight::Turn => self.towards_destination(&s.own).index(),
            ReleaseFlight::Direct => DIRECT,
        }
    }

    fn initial_observation(&self, s: &EncounterState) -> Option<usize> {
        let o = self.observation(s);
        (o != NOT_DETECTED).then_some(o)
    }

    /// N: `protocol.max_unseen_steps`; a clear intruder (informed, `protocol.clear_range_m`):
    /// released at once; anything else: no limit.
    fn max_run(&self, observation: usize) -> Option<usize> {
        let p = &self.params.protocol;
        if observation == NOT_DETECTED {
            return Some(p.max_unseen_steps as usize);
        }
        let clear_m = p.clear_range_m?;
        self.sensor
            .reading(observation)
            .filter(|r| r.opening && r.low_m >= clear_m)
            .map(|_| 0)
    }

    /// `protocol.release_while_closing = false`: not on a closing intruder's observation.
    fn may_release(&self, observation: usize) -> bool {
        self.params.protocol.release_while_closing != Some(false)
            || self.sensor.reading(observation).is_none_or(|r| r.opening)
    }

    fn is_failure(&self, s: &EncounterState) -> bool {
        self.is_nmac(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{stream, Purpose};
    use crate::sim::scenario::Scenario;

    fn model() -> EncounterModel {
        EncounterModel::new(ModelParams::default()).unwrap()
    }

    /// Both aircraft at the paper's 1 m/s, at the start of an encounter; the intruder flies
    /// straight.
    fn state(own: Pose, intruder: Pose) -> EncounterState {
        EncounterState {
            own,
            intruder,
            speed_mps: 1.0,
            intruder_speed_mps: 1.0,
            nmac_on_the_way: false,
            steps: 0,
            circling: Turn::Left,
            behaviour: IntruderBehaviour::Straight,
            report_error_m: [0.0, 0.0],
            own_z_m: 0.0,
            intruder_z_m: 0.0,
            intruder_vz_mps: 0.0,
        }
    }

    #[test]
    fn only_n_is_limited_and_by_max_unseen_steps() {
        let n = Observation::None.index();
        assert_eq!(model().max_run(n), Some(3));
        let mut params = ModelParams::default();
        params.protocol.max_unseen_steps = 0;
        let paper = EncounterModel::new(params).unwrap();
        assert_eq!(paper.max_run(n), Some(0));
        for side in [Observation::Left, Observation::Right] {
            assert_eq!(model().max_run(side.index()), None);
            assert_eq!(paper.max_run(side.index()), None);
        }
    }

    #[test]
    fn sector_initial_states_are_detections_twenty_metres_short_of_the_destination() {
        let m = model();
        for i in 0..500 {
            let s = m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[i]));
            assert!(m.initial_observation(&s).is_some(), "detected at b0");
            assert!((s.own.y_m - 10.0).abs() < 1e-12 && s.own.x_m == 0.0);
            let d = m.separation_m(&s);
            assert!((2.0..=10.0 + 1e-9).contains(&d), "d = {d}");
        }
    }

    #[test]
    fn approach_initial_states_are_first_detections_on_the_way_to_the_destination() {
        let mut p = ModelParams::default();
        p.initial_belief.kind = InitialBeliefKind::Approach;
        let m = EncounterModel::new(p).unwrap();
        for i in 0..500 {
            let s = m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[i]));
            assert!(m.initial_observation(&s).is_some(), "detected at b0");
            assert_eq!(s.steps, 0);
            assert!(
                s.own.x_m.abs() < 1e-9 && (s.own.heading_rad - FRAC_PI_2).abs() < 1e-9,
                "own flew straight North"
            );
            assert!(!m.is_terminal(&s));
        }
    }

    fn scenario_model(scenarios: &[(Scenario, f64)], vertical: bool) -> EncounterModel {
        let mut p = ModelParams::default();
        p.initial_belief.kind = InitialBeliefKind::Scenarios;
        p.initial_belief.scenarios = scenarios.iter().copied().collect();
        if vertical {
            p.vertical = Some(params::Vertical::default());
            p.protocol.release_flight = Some(ReleaseFlight::Direct);
        }
        EncounterModel::new(p).unwrap()
    }

    fn b0(m: &EncounterModel, n: u64) -> Vec<EncounterState> {
        (0..n)
            .map(|i| m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[i])))
            .collect()
    }

    #[test]
    fn scenario_initial_states_are_the_scenarios_first_detections() {
        let m = scenario_model(&[(Scenario::HeadOn, 1.0)], false);
        for s in b0(&m, 500) {
            assert!(m.initial_observation(&s).is_some(), "detected at b0");
            assert_eq!(s.steps, 0);
            assert!(
                s.own.x_m.abs() < 1e-9 && s.own.heading_rad == FRAC_PI_2,
                "on the mission"
            );
            assert!(
                s.intruder.heading_rad == -FRAC_PI_2 && s.intruder.x_m.abs() <= 5.0,
                "head-on from the destination, offset ±5 m: {:?}",
                s.intruder
            );
            assert_eq!(s.behaviour, IntruderBehaviour::Straight);
            assert!(
                (m.separation_m(&s) - 10.0).abs() <= 2.0,
                "just inside the range"
            );
        }
        // An overtaken slower intruder keeps its half speed; a circling one its circle.
        let m = scenario_model(
            &[(Scenario::Overtaking, 1.0), (Scenario::Circling, 3.0)],
            false,
        );
        let drawn = b0(&m, 2000);
        let circling = drawn
            .iter()
            .filter(|s| s.behaviour == IntruderBehaviour::Circling)
            .count() as f64
            / drawn.len() as f64;
        assert!(
            (circling - 0.75).abs() < 0.03,
            "weights 1 : 3, got {circling}"
        );
        assert!(drawn
            .iter()
            .filter(|s| s.behaviour == IntruderBehaviour::Straight)
            .all(|s| s.intruder_speed_mps == 0.5 && s.intruder.heading_rad == FRAC_PI_2));
    }

    #[test]
    fn a_3d_scenario_brings_its_altitudes_and_rates_into_b0() {
        let m = scenario_model(&[(Scenario::ClimbingThrough, 1.0)], true);
        let drawn = b0(&m, 500);
        assert!(drawn
            .iter()
            .all(|s| (0.5..=1.5).contains(&s.intruder_vz_mps.abs())));
        // It reaches own altitude as it crosses own track: most are detected before then,
        // still below and climbing or above and descending.
        let before = drawn
            .iter()
            .filter(|s| s.intruder_z_m * s.intruder_vz_mps < 0.0)
            .count();
        assert!(before > 450, "{before} of 500");
    }

    #[test]
    fn rewards_follow_table_one() {
        let m = model();
        let s = state(
            Pose::new(0.0, 0.0, FRAC_PI_2),
            Pose::new(0.0, 9.0, -FRAC_PI_2),
        );
        let mut straight_intruder = m.clone();
        straight_intruder.params.intruder.behaviour = params::IntruderBehaviour::Straight;
        assert_eq!(
            straight_intruder
                .step(
                    &s,
                    Turn::Straight.index(),
                    &mut stream(0, Purpose::Evaluation, &[0])
                )
                .reward,
            0.0
        );
        assert_eq!(
            straight_intruder
                .step(
                    &s,
                    Turn::Left.index(),
                    &mut stream(0, Purpose::Evaluation, &[0])
                )
                .reward,
            -1.0
        );
        let close = EncounterState {
            intruder: Pose::new(0.0, 3.5, -FRAC_PI_2),
            ..s
        };
        assert_eq!(
            straight_intruder
                .step(
                    &close,
                    Turn::Left.index(),
                    &mut stream(0, Purpose::Evaluation, &[0])
                )
                .reward,
            -100.0
        );
        let arriving = EncounterState {
            own: Pose::new(0.0, 27.5, FRAC_PI_2),
            intruder: Pose::new(20.0, 0.0, 0.0),
            ..s
        };
        let step = straight_intruder.step(
            &arriving,
            Turn::Straight.index(),
            &mut stream(0, Purpose::Evaluation, &[0]),
        );
        assert_eq!(step.reward, 100.0);
        assert!(m.is_terminal(&step.state));
    }

    #[test]
    fn upper_bound_is_never_below_what_flying_straight_home_earns() {
        let m = model();
        let s = state(Pose::new(0.0, 10.0, FRAC_PI_2), Pose::new(50.0, 0.0, 0.0));
        // 20 m to go, radius 2 m: 18 steps, the last one paid.
        let expected = 100.0 * 0.95f64.powi(17);
        assert!((m.upper_bound(&s) - expected).abs() < 1e-9);
        let mut x = s;
        let mut value = 0.0;
        let mut w = 1.0;
        let mut rng = stream(3, Purpose::Evaluation, &[0]);
        while !m.is_terminal(&x) {
            let step = m.step(&x, m.default_action(&x), &mut rng);
            value += w * step.reward;
            w *= 0.95;
            x = step.state;
        }
        assert!(value <= m.upper_bound(&s) + 1e-9);
    }

    /// The paper's model with intruders at 0.5–3 m/s and NMACs judged along the step.
    fn with_speeds() -> EncounterModel {
        let mut p = ModelParams::default();
        p.intruder.speed_range_mps = Some([0.5, 3.0]);
        p.reward.nmac_along_step = Some(true);
        EncounterModel::new(p).unwrap()
    }

    #[test]
    fn a_mixture_gives_b0_intruders_of_each_behaviour_by_its_share_and_they_fly_it() {
        let mut p = ModelParams::default();
        p.intruder.mixture = [
            (IntruderBehaviour::Circling, 0.2),
            (IntruderBehaviour::Intercepting, 0.3),
        ]
        .into();
        let m = EncounterModel::new(p).unwrap();
        let drawn: Vec<EncounterState> = (0..2000)
            .map(|i| m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[i])))
            .collect();
        let share = |b: IntruderBehaviour| {
            drawn.iter().filter(|s| s.behaviour == b).count() as f64 / drawn.len() as f64
        };
        assert!((share(IntruderBehaviour::Random) - 0.5).abs() < 0.04);
        assert!((share(IntruderBehaviour::Circling) - 0.2).abs() < 0.03);
        assert!((share(IntruderBehaviour::Intercepting) - 0.3).abs() < 0.03);
        // A pursuer 5 m East of own aircraft, heading North, turns left towards it whatever
        // the draw; a random intruder does not, for some draw.
        let pursuer = EncounterState {
            behaviour: IntruderBehaviour::Intercepting,
            ..state(
                Pose::new(0.0, 0.0, FRAC_PI_2),
                Pose::new(5.0, 0.0, FRAC_PI_2),
            )
        };
        let heading = |s: &EncounterState, draw| m.advance(s, DIRECT, draw).intruder.heading_rad;
        assert!((0..3).all(|d| heading(&pursuer, d) > FRAC_PI_2));
        let random = EncounterState {
            behaviour: IntruderBehaviour::Random,
            ..pursuer
        };
        assert!((0..3).any(|d| heading(&random, d) <= FRAC_PI_2));
        // Without a mixture b0 draws nothing for it: the shipped models' b0 is unchanged.
        let plain = model();
        let mut a = stream(1, Purpose::InitialBelief, &[7]);
        let mut b = a.clone();
        assert_eq!(plain.intruder_behaviour(&mut a), IntruderBehaviour::Random);
        assert_eq!(a.gen::<u64>(), b.gen::<u64>());
    }

    #[test]
    fn without_release_while_closing_only_n_and_opening_intruders_may_release() {
        let mut p: ModelParams =
            toml::from_str(include_str!("../../config/model-informed.toml")).unwrap();
        p.protocol.release_while_closing = Some(false);
        let m = EncounterModel::new(p.clone()).unwrap();
        let own = Pose::new(0.0, 10.0, FRAC_PI_2);
        let closing = state(own, Pose::new(0.0, 16.0, -FRAC_PI_2));
        let opening = state(own, Pose::new(0.0, 16.0, FRAC_PI_2));
        assert!(!m.may_release(m.observation(&closing)));
        assert!(m.may_release(m.observation(&opening)));
        assert!(m.may_release(NOT_DETECTED));
        p.protocol.release_while_closing = None;
        let anywhere = EncounterModel::new(p).unwrap();
        assert!(anywhere.may_release(anywhere.observation(&closing)));
        // The paper's sensor does not say whether an intruder closes.
        let mut lrn = ModelParams::default();
        lrn.protocol.release_while_closing = Some(false);
        let e = lrn.validate().unwrap_err();
        assert_eq!((e.section, e.key), ("protocol", "release_while_closing"));
    }

    #[test]
    fn a_graph_solved_without_release_while_closing_never_releases_on_a_closing_intruder() {
        use crate::pomdp::graph::RELEASE;
        use crate::pomdp::mcvi::{solve, Control, SolverParams};
        let mut p: ModelParams =
            toml::from_str(include_str!("../../config/model-informed.toml")).unwrap();
        let m = EncounterModel::new(p.clone()).unwrap();
        let closing: Vec<usize> = (0..m.num_observations())
            .filter(|&o| m.sensor.reading(o).is_some_and(|r| !r.opening))
            .collect();
        let params = SolverParams {
            initial_particles: 256,
            particles: 64,
            max_iterations: 8,
            check_runs: 500,
            ..SolverParams::default()
        };
        // Release edges on closing observations in the graphs solved with seeds 1-4.
        let releases = |m: &EncounterModel| -> Vec<usize> {
            (1..=4)
                .map(|seed| {
                    let params = SolverParams { seed, ..params };
                    let g = solve(m, &params, &mut |_: &_| Control::Continue).graph;
                    g.nodes()
                        .iter()
                        .flatten()
                        .flat_map(|n| closing.iter().map(|&o| n.next[o]))
                        .filter(|&next| next == RELEASE)
                        .count()
                })
                .collect()
        };
        assert!(
            releases(&m).iter().sum::<usize>() > 0,
            "unconstrained, some solve releases on closing intruders"
        );
        p.protocol.release_while_closing = Some(false);
        assert_eq!(releases(&EncounterModel::new(p).unwrap()), [0; 4]);
    }

    #[test]
    fn mixture_shares_out_of_range_are_named() {
        for shares in [[0.5, 0.6], [-0.1, 0.2], [f64::NAN, 0.0]] {
            let mut p = ModelParams::default();
            p.intruder.mixture = [
                (IntruderBehaviour::Circling, shares[0]),
                (IntruderBehaviour::Intercepting, shares[1]),
            ]
            .into();
            let e = p.validate().unwrap_err();
            assert_eq!((e.section, e.key), ("intruder", "mixture"), "{shares:?}");
            assert!(e.message.contains("add up to at most 1"), "{}", e.message);
        }
    }

    #[test]
    fn intruder_speeds_are_drawn_per_encounter_and_flown() {
        let m = with_speeds();
        let speeds: Vec<f64> = (0..500)
            .map(|i| {
                m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[i]))
                    .intruder_speed_mps
            })
            .collect();
        assert!(speeds.iter().all(|v| (0.5..=3.0).contains(v)));
        assert!(speeds.iter().any(|v| *v < 1.0) && speeds.iter().any(|v| *v > 2.5));
        let s = EncounterState {
            intruder_speed_mps: 2.5,
            ..m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[0]))
        };
        let next = m.advance(&s, Turn::Straight.index(), 0);
        let flown = s.intruder.distance_to(next.intruder.x_m, next.intruder.y_m);
        assert!((flown - 2.5).abs() < 1e-9, "2.5 m in a 1 s step: {flown}");
        assert_eq!(
            m.reported_intruder(&next)
                .vx_mps
                .hypot(m.reported_intruder(&next).vy_mps),
            2.5
        );
        // Without a range every intruder flies own speed, and b0 draws nothing for it.
        let paper = model().sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[0]));
        assert_eq!(paper.intruder_speed_mps, paper.speed_mps);
    }

    #[test]
    fn a_fast_intruder_passing_through_between_decisions_is_an_nmac_along_the_step() {
        // Head-on 1.5 m abeam and 2 m ahead, closing at 4 m/s: 2.5 m apart before and after
        // the step, 1.5 m half-way through it.
        let s = EncounterState {
            intruder_speed_mps: 3.0,
            ..state(
                Pose::new(0.0, 0.0, FRAC_PI_2),
                Pose::new(1.5, 2.0, -FRAC_PI_2),
            )
        };
        let mut straight = with_speeds();
        straight.params.intruder.behaviour = params::IntruderBehaviour::Straight;
        let next = straight.advance(&s, Turn::Straight.index(), 0);
        assert!(
            straight.separation_m(&next) > 2.0,
            "apart again at the decision"
        );
        assert!(straight.is_nmac(&next) && straight.is_failure(&next));
        let step = straight.step(
            &s,
            Turn::Straight.index(),
            &mut stream(0, Purpose::Evaluation, &[0]),
        );
        assert_eq!(step.reward, -100.0);
        // The paper judges at the decisions only.
        let mut at_decisions = straight.clone();
        at_decisions.params.reward.nmac_along_step = None;
        assert!(!at_decisions.is_nmac(&at_decisions.advance(&s, Turn::Straight.index(), 0)));
    }

    #[test]
    fn a_direct_release_flies_straight_at_the_destination_free_of_bank_cost() {
        let mut p = ModelParams::default();
        p.protocol.release_flight = Some(ReleaseFlight::Direct);
        p.intruder.behaviour = params::IntruderBehaviour::Straight;
        let m = EncounterModel::new(p).unwrap();
        // 10 m East of the track, heading North: the destination (0, 30) is 27° left.
        let s = state(Pose::new(10.0, 10.0, FRAC_PI_2), Pose::new(-20.0, 0.0, 0.0));
        assert_eq!(m.default_action(&s), DIRECT);
        assert_eq!(m.action_name(DIRECT), "direct");
        let step = m.step(&s, DIRECT, &mut stream(0, Purpose::Evaluation, &[0]));
        let own = step.state.own;
        let bearing = s.own.bearing_to(0.0, 30.0);
        assert!(
            (own.heading_rad - bearing).abs() < 1e-12,
            "heads for it at once"
        );
        assert!(
            (s.own.distance_to(own.x_m, own.y_m) - 1.0).abs() < 1e-12,
            "one step"
        );
        assert_eq!(step.reward, 0.0, "the mission's turn is not a manoeuvre");
        // The paper's release turns π/6 at most, and pays for it.
        let paper = model();
        assert_eq!(paper.default_action(&s), Turn::Left.index());
    }

    #[test]
    fn every_step_draws_once_so_paired_runs_see_the_same_intruder() {
        let m = model();
        let s = m.sample_initial_state(&mut stream(5, Purpose::InitialBelief, &[0]));
        let a = m.step(&s, 0, &mut stream(9, Purpose::Evaluation, &[0]));
        let b = m.step(&s, 2, &mut stream(9, Purpose::Evaluation, &[0]));
        assert_eq!(a.state.intruder, b.state.intruder);
    }

    /// The 3-D model with the default `[vertical]` (climb 1.5, descend 1 m/s, half-height
    /// 1.5 m, −0.5 a metre, hold −1) and a straight intruder.
    fn three_d() -> EncounterModel {
        let mut p = ModelParams::default();
        p.protocol.release_flight = Some(ReleaseFlight::Direct);
        p.vertical = Some(params::Vertical::default());
        p.intruder.behaviour = params::IntruderBehaviour::Straight;
        EncounterModel::new(p).unwrap()
    }

    #[test]
    fn a_3d_model_has_six_actions_and_climbing_clear_of_the_cylinder_is_no_nmac() {
        let m = three_d();
        assert_eq!(m.num_actions(), 6);
        let names: Vec<String> = (0..6).map(|a| m.action_name(a)).collect();
        assert_eq!(
            names,
            ["left", "straight", "right", "climb", "descend", "hold"]
        );
        assert_eq!(
            model().num_actions(),
            3,
            "the plane keeps the paper's three"
        );
        // Head-on 4 m apart at co-altitude, closing 2 m a step: straight on is an NMAC at
        // 2 m; two climbs put 3 m between them before the intruder is within 2 m.
        let s = state(
            Pose::new(0.0, 10.0, FRAC_PI_2),
            Pose::new(0.0, 16.0, -FRAC_PI_2),
        );
        let mut rng = stream(0, Purpose::Evaluation, &[0]);
        let climb = Manoeuvre::Climb.index();
        let first = m.step(&s, climb, &mut rng);
        assert_eq!(first.state.own_z_m, 1.5);
        assert!((first.reward + 0.75).abs() < 1e-12, "1.5 m at −0.5 a metre");
        let second = m.step(&first.state, climb, &mut rng);
        assert!(m.separation_m(&second.state) <= 2.0 && !m.is_nmac(&second.state));
        let level = m.step(&m.step(&s, 1, &mut rng).state, 1, &mut rng);
        assert!(m.is_nmac(&level.state));
        // Along the step: passing through each other 3 m above is clear, 1 m above is not.
        let mut along = m.params().clone();
        along.reward.nmac_along_step = Some(true);
        let along = EncounterModel::new(along).unwrap();
        let close = state(
            Pose::new(0.0, 10.0, FRAC_PI_2),
            Pose::new(0.0, 11.5, -FRAC_PI_2),
        );
        for (z, nmac) in [(3.0, false), (1.0, true)] {
            let s = EncounterState {
                intruder_z_m: z,
                ..close
            };
            assert_eq!(along.advance(&s, 1, 0).nmac_on_the_way, nmac, "{z} m above");
        }
    }

    #[test]
    fn a_pursuer_follows_own_altitude_at_b0s_fastest_rate_and_an_interceptor_keeps_its_own() {
        // Default [vertical]: b0 draws rates in [−1, 1] m/s, so a pursuer climbs or descends
        // at up to 1 m/s.
        let m = three_d();
        let pursuer = EncounterState {
            behaviour: IntruderBehaviour::Pursuing,
            intruder_z_m: 3.0,
            intruder_vz_mps: 0.25,
            ..state(
                Pose::new(0.0, 0.0, FRAC_PI_2),
                Pose::new(5.0, 0.0, FRAC_PI_2),
            )
        };
        let climb = Manoeuvre::Climb.index();
        // Own level at 0: the pursuer comes down at its fastest, and reports that rate.
        let next = m.advance(&pursuer, 1, 0);
        assert_eq!((next.intruder_z_m, next.intruder_vz_mps), (2.0, -1.0));
        // Own 0.5 m under it: onto own altitude (judged where own was), not past it.
        let near = EncounterState {
            own_z_m: 2.5,
            ..pursuer
        };
        let next = m.advance(&near, climb, 0);
        assert_eq!((next.intruder_z_m, next.intruder_vz_mps), (2.5, -0.5));
        assert_eq!(next.own_z_m, 4.0, "own climbed 1.5 m meanwhile");
        // It turns towards own aircraft as an interceptor does.
        assert!((0..3).all(|d| m.advance(&pursuer, 1, d).intruder.heading_rad > FRAC_PI_2));
        // An interceptor pursues in the plane only: it keeps its vertical rate.
        let interceptor = EncounterState {
            behaviour: IntruderBehaviour::Intercepting,
            ..pursuer
        };
        let next = m.advance(&interceptor, 1, 0);
        assert_eq!((next.intruder_z_m, next.intruder_vz_mps), (3.25, 0.25));
    }

    #[test]
    fn a_release_keeps_its_altitude_only_while_an_intruder_is_within_hold_altitude_within_m_and_closing_if_asked(
    ) {
        let seen_8_m_away = EncounterState {
            own_z_m: 2.0,
            ..state(
                Pose::new(0.0, 10.0, FRAC_PI_2),
                Pose::new(8.0, 10.0, FRAC_PI_2),
            )
        };
        let after = |within: Option<f64>| {
            let mut p = three_d().params().clone();
            p.sensor.detection_range_m = 10.0;
            p.vertical.as_mut().unwrap().hold_altitude_within_m = within;
            let m = EncounterModel::new(p).unwrap();
            assert!(m.detects(&seen_8_m_away));
            m.advance(&seen_8_m_away, DIRECT, 0).own_z_m
        };
        assert_eq!(after(None), 2.0, "kept while any intruder is detected");
        assert_eq!(after(Some(9.0)), 2.0, "kept: within 9 m");
        assert_eq!(after(Some(5.0)), 1.0, "back down at 1 m/s: beyond 5 m");
        // Flying beside us, the range does not shrink: opening. Only closing intruders keep it
        // with hold_altitude_while_closing.
        let while_closing = |intruder: Pose| {
            let mut p = three_d().params().clone();
            p.sensor.detection_range_m = 10.0;
            p.sensor.observations = params::ObservationKind::Informed;
            p.sensor.range_bins_m = Some(vec![]);
            p.vertical.as_mut().unwrap().hold_altitude_while_closing = Some(true);
            let m = EncounterModel::new(p).unwrap();
            let s = EncounterState {
                own_z_m: 2.0,
                ..state(Pose::new(0.0, 10.0, FRAC_PI_2), intruder)
            };
            m.advance(&s, DIRECT, 0).own_z_m
        };
        assert_eq!(
            while_closing(Pose::new(8.0, 10.0, FRAC_PI_2)),
            1.0,
            "opening"
        );
        assert_eq!(
            while_closing(Pose::new(0.0, 18.0, -FRAC_PI_2)),
            2.0,
            "closing head-on"
        );
        for bad in [0.0, 10.5, f64::NAN] {
            let mut p = three_d().params().clone();
            p.sensor.detection_range_m = 10.0;
            p.vertical.as_mut().unwrap().hold_altitude_within_m = Some(bad);
            let e = p.validate().unwrap_err();
            assert_eq!((e.section, e.key), ("vertical", "hold_altitude_within_m"));
        }
        // The paper's sensor cannot tell closing from opening.
        let mut p = three_d().params().clone();
        p.vertical.as_mut().unwrap().hold_altitude_while_closing = Some(true);
        let e = p.validate().unwrap_err();
        assert_eq!(
            (e.section, e.key),
            ("vertical", "hold_altitude_while_closing")
        );
    }

    #[test]
    fn a_release_also_keeps_its_altitude_while_an_intruder_approaches_within_hold_altitude_closing_within_m(
    ) {
        let informed = |closing_within: Option<f64>| {
            let mut p = three_d().params().clone();
            p.sensor.detection_range_m = 10.0;
            p.sensor.observations = params::ObservationKind::Informed;
            p.sensor.range_bins_m = Some(vec![]);
            let v = p.vertical.as_mut().unwrap();
            v.hold_altitude_within_m = Some(5.0);
            v.hold_altitude_closing_within_m = closing_within;
            p
        };
        let after = |closing_within: Option<f64>, intruder: Pose| {
            let m = EncounterModel::new(informed(closing_within)).unwrap();
            let s = EncounterState {
                own_z_m: 2.0,
                ..state(Pose::new(0.0, 10.0, FRAC_PI_2), intruder)
            };
            assert!(m.detects(&s));
            m.advance(&s, DIRECT, 0).own_z_m
        };
        let head_on_8_m = Pose::new(0.0, 18.0, -FRAC_PI_2);
        let beside_8_m = Pose::new(8.0, 10.0, FRAC_PI_2);
        assert_eq!(after(None, head_on_8_m), 1.0, "beyond 5 m: back down");
        assert_eq!(after(Some(9.0), head_on_8_m), 2.0, "approaching within 9 m");
        assert_eq!(
            after(Some(7.0), head_on_8_m),
            1.0,
            "approaching, beyond 7 m"
        );
        assert_eq!(after(Some(9.0), beside_8_m), 1.0, "within 9 m but opening");
        for bad in [0.0, 10.5, f64::NAN] {
            let e = informed(Some(bad)).validate().unwrap_err();
            assert_eq!(
                (e.section, e.key),
                ("vertical", "hold_altitude_closing_within_m"),
                "{bad}"
            );
        }
        let mut lrn = three_d().params().clone();
        lrn.vertical
            .as_mut()
            .unwrap()
            .hold_altitude_closing_within_m = Some(5.0);
        let e = lrn.validate().unwrap_err();
        assert_eq!(
            (e.section, e.key),
            ("vertical", "hold_altitude_closing_within_m")
        );
        assert!(e.to_string().contains("informed"), "{e}");
    }

    #[test]
    fn a_hold_stays_put_and_arrival_needs_the_missions_altitude() {
        let m = three_d();
        let far = Pose::new(50.0, 0.0, 0.0);
        let s = state(Pose::new(0.0, 10.0, FRAC_PI_2), far);
        let mut rng = stream(0, Purpose::Evaluation, &[0]);
        let held = m.step(&s, Manoeuvre::Hold.index(), &mut rng);
        assert_eq!((held.state.own, held.reward), (s.own, -1.0));
        // On the destination 2 m up: not arrived; the release descends at 1 m/s onto it.
        let above = EncounterState {
            own: Pose::new(0.0, 29.0, FRAC_PI_2),
            own_z_m: 2.0,
            ..s
        };
        assert!(!m.is_terminal(&above));
        let down = m.step(&above, m.default_action(&above), &mut rng);
        assert_eq!(down.state.own_z_m, 1.0);
        assert!(
            (down.reward + 0.5).abs() < 1e-12,
            "not arrived, 1 m descended"
        );
        let arrived = m.step(&down.state, m.default_action(&down.state), &mut rng);
        assert_eq!(arrived.state.own_z_m, 0.0);
        assert!(
            (arrived.reward - 99.5).abs() < 1e-12,
            "arrival less the last metre"
        );
        assert!(m.is_terminal(&arrived.state));
    }

    #[test]
    fn a_3d_b0_draws_the_intruders_altitude_and_rate_from_their_ranges() {
        let mut p = three_d().params().clone();
        p.initial_belief.kind = InitialBeliefKind::Approach;
        let m = EncounterModel::new(p).unwrap();
        let draws: Vec<(f64, f64)> = (0..300)
            .map(|i| {
                let s = m.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[i]));
                assert_eq!(s.own_z_m, 0.0);
                (s.intruder_z_m, s.intruder_vz_mps)
            })
            .collect();
        assert!(draws.iter().all(|(z, v)| z.abs() <= 5.0 && v.abs() <= 1.0));
        assert!(draws.iter().any(|(z, _)| *z > 4.0) && draws.iter().any(|(z, _)| *z < -4.0));
        assert!(draws.iter().any(|(_, v)| *v > 0.9) && draws.iter().any(|(_, v)| *v < -0.9));
    }
}
