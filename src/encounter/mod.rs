//! The paper's encounter model (§3) as a [`Pomdp`].
//!
//! Two aircraft fly in a plane at the same speed. A state is (x1, y1, θ1, x2, y2, θ2, u)
//! plus the bookkeeping an episode needs (steps since first detection, a circling
//! intruder's direction). Beyond the paper, the intruder may fly its own speed (drawn per
//! encounter from `intruder.speed_range_mps`) and an NMAC may be judged along each step
//! (`reward.nmac_along_step`). Own aircraft banks left, flies straight or banks right (eq. 6);
//! the intruder follows its behaviour model; the observation is L/R/N from eqs. (7)–(9);
//! rewards follow Table 1. b0 is the belief *at first detection*: see
//! [`EncounterModel::sample_initial_state`] and `docs/model.md` for why and how.

pub mod geometry;
pub mod intruder;
pub mod params;
pub mod policy;
pub mod sensor;

use rand::Rng as _;
use std::f64::consts::FRAC_PI_2;

use crate::pomdp::{Pomdp, Rng, Step};
use geometry::closest_approach_at;
use geometry::{Observation, Pose, Turn};
use intruder::intruder_turn;
use params::{InitialBeliefKind, Invalid, ModelParams, ReleaseFlight};
use sensor::{Intruder, Own, SensorModel, NOT_DETECTED};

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
    /// The error of the intruder's reported position this decision, (East, North) m: drawn
    /// afresh every step when `sensor.position_sigma_m` > 0, zero otherwise.
    pub report_error_m: [f64; 2],
}

/// The default policy's action with `protocol.release_flight = "direct"`: straight at the
/// destination. Not one of the policy's three actions (a node never carries it).
pub const DIRECT: usize = 3;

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

    /// The intruder as the sensor reports it in state `s`: its position (with the
    /// report's error) and velocity.
    pub fn reported_intruder(&self, s: &EncounterState) -> Intruder {
        Intruder::flying(0, &s.intruder, s.intruder_speed_mps).reported_with(s.report_error_m)
    }

    /// The observation in state `s`: eqs. (7)–(9), or the informed sensor's.
    pub fn observation(&self, s: &EncounterState) -> usize {
        self.sensor
            .observe(&Own::flying(s.own, s.speed_mps), &self.reported_intruder(s))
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

    /// Horizontal distance between the aircraft.
    pub fn separation_m(&self, s: &EncounterState) -> f64 {
        s.own.distance_to(s.intruder.x_m, s.intruder.y_m)
    }

    pub fn at_destination(&self, own: &Pose) -> bool {
        let r = self.params.mission.destination_radius_m;
        own.distance_squared_to(self.destination.0, self.destination.1) <= r * r
    }

    /// Whether the aircraft are within the NMAC radius (or passed within it on the step
    /// that led here, when the model judges NMACs along the step).
    pub fn is_nmac(&self, s: &EncounterState) -> bool {
        let r = self.params.reward.nmac_radius_m;
        s.nmac_on_the_way || s.own.distance_squared_to(s.intruder.x_m, s.intruder.y_m) <= r * r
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

    /// Own aircraft after `action`: a bank (or straight) then one step, or [`DIRECT`].
    fn own_step(&self, own: &Pose, action: usize) -> Pose {
        match Turn::from_index(action) {
            Some(turn) => own.advance(
                turn.sign() * self.params.dynamics.bank_angle_rad,
                self.step_m,
            ),
            None => own.step_towards(self.destination.0, self.destination.1, self.step_m),
        }
    }

    /// Moves both aircraft one step: own with `action` (a turn's index or [`DIRECT`]), the
    /// intruder by its behaviour.
    pub fn advance(&self, s: &EncounterState, action: usize, draw: u64) -> EncounterState {
        let bank = self.params.dynamics.bank_angle_rad;
        let theirs = intruder_turn(
            self.params.intruder.behaviour,
            &s.intruder,
            &s.own,
            s.circling,
            bank,
            draw,
        );
        let own = self.own_step(&s.own, action);
        let intruder_step_m = s.intruder_speed_mps * self.params.dynamics.flight_time_s;
        let intruder = s.intruder.advance(theirs.sign() * bank, intruder_step_m);
        let nmac_on_the_way = self.params.nmac_along_step() && {
            let (miss_m, _) = closest_approach_at(
                (s.own.x_m, s.own.y_m),
                (own.x_m, own.y_m),
                (s.intruder.x_m, s.intruder.y_m),
                (intruder.x_m, intruder.y_m),
            );
            miss_m <= self.params.reward.nmac_radius_m
        };
        EncounterState {
            own,
            intruder,
            steps: s.steps + 1,
            nmac_on_the_way,
            ..*s
        }
    }

    /// Table 1, judged in the state the action leads to: −100 in an NMAC, otherwise +100
    /// on arrival, otherwise −1 for banking and 0 for flying straight (or [`DIRECT`]: the
    /// mission's own flight is not a manoeuvre).
    fn reward(&self, next: &EncounterState, action: usize) -> f64 {
        let r = &self.params.reward;
        if self.is_nmac(next) {
            r.nmac_reward
        } else if self.at_destination(&next.own) {
            r.destination_reward
        } else if matches!(Turn::from_index(action), Some(Turn::Left | Turn::Right)) {
            r.bank_reward
        } else {
            0.0
        }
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
        EncounterState {
            intruder: Pose::new(
                own.x_m + radius * bearing.cos(),
                own.y_m + radius * bearing.sin(),
                heading,
            ),
            own,
            speed_mps: self.params.dynamics.speed_mps,
            intruder_speed_mps: self.intruder_speed(rng),
            nmac_on_the_way: false,
            steps: 0,
            circling,
            report_error_m: self.report_error(rng),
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
        let mut s = EncounterState {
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
            report_error_m: self.report_error(rng),
        };
        if self.detects(&s) {
            return None;
        }
        for _ in 0..b.max_approach_steps {
            s = self.advance(&s, self.default_action(&s), rng.gen());
            s.report_error_m = self.report_error(rng);
            if self.at_destination(&s.own) {
                return None;
            }
            if self.detects(&s) {
                return Some(EncounterState { steps: 0, ..s });
            }
        }
        None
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
            report_error_m: [0.0, 0.0],
        }
    }
}

impl Pomdp for EncounterModel {
    type State = EncounterState;

    fn num_actions(&self) -> usize {
        3
    }
    fn num_observations(&self) -> usize {
        self.sensor.count()
    }
    fn action_name(&self, action: usize) -> String {
        match Turn::from_index(action) {
            Some(turn) => turn.name(),
            None if action == DIRECT => "direct",
            None => "?",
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
            InitialBeliefKind::Approach if self.late_detection(rng) => self.sector(rng),
            InitialBeliefKind::Approach => (0..MAX_SPAWN_ATTEMPTS)
                .find_map(|_| self.try_spawn(rng))
                .unwrap_or_else(|| self.head_on_at_detection()),
        }
    }

    fn step(&self, s: &EncounterState, action: usize, rng: &mut Rng) -> Step<EncounterState> {
        let mut next = self.advance(s, action, rng.gen());
        next.report_error_m = self.report_error(rng);
        Step {
            observation: self.observation(&next),
            reward: self.reward(&next, action),
            state: next,
        }
    }

    fn is_terminal(&self, s: &EncounterState) -> bool {
        self.at_destination(&s.own) || s.steps >= self.params.mission.max_steps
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

    fn is_failure(&self, s: &EncounterState) -> bool {
        self.is_nmac(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{stream, Purpose};

    fn model() -> EncounterModel {
        EncounterModel::new(ModelParams::default()).unwrap()
    }

    /// Both aircraft at the paper's 1 m/s, at the start of an encounter.
    fn state(own: Pose, intruder: Pose) -> EncounterState {
        EncounterState {
            own,
            intruder,
            speed_mps: 1.0,
            intruder_speed_mps: 1.0,
            nmac_on_the_way: false,
            steps: 0,
            circling: Turn::Left,
            report_error_m: [0.0, 0.0],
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
}
