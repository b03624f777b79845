//! One simulated flight: own aircraft flies the mission through the shared decision core
//! (classifier → controller → guidance) while the scenario's intruders fly their behaviour
//! models, sampled into the paper's metrics.
//!
//! Two vehicle models fly the commands. **Ideal** is the paper's discrete step (bank, then
//! fly one step per decision, eq. 6), exactly the model the policy was solved on.
//! **Multicopter** is a point mass tracking setpoints at `multicopter.rate_hz` like PX4's
//! position controller: on a bank it is given a setpoint moving at mission speed along the
//! new heading, continuing the previous step's reference while the vehicle keeps up with it
//! (`Guidance::step_origin`, the daemon's rule too); on release it flies straight at the
//! destination as PX4's mission mode does. Intruders keep the discrete model (turn at each
//! decision, then straight), interpolated between decisions.

use std::f64::consts::FRAC_PI_2;
use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use rand::Rng as _;

use super::metrics::{Metrics, MetricsAccumulator, Point};
use super::params::SimParams;
use super::parse_named;
use super::scenario::{Encounter, IntruderStart};
use super::vehicle::{PointMass, Setpoint, VerticalAxis};
use crate::cas::classifier::{classify, Intruder, Own};
use crate::cas::executor::McviExecutor;
use crate::cas::guidance::Guidance;
use crate::cas::{Avoidance, Command, RuleBased, Unequipped};
use crate::encounter::geometry::{Pose, Turn};
use crate::encounter::intruder::{intruder_turn, pursuit_vertical_rate_mps};
use crate::encounter::policy::EncounterPolicy;
use crate::encounter::sensor::{report_error, SensorModel};
use crate::encounter::vertical::Manoeuvre;
use crate::encounter::EncounterModel;
use crate::rng::{Purpose, Rng};

/// How own aircraft flies the commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VehicleModel {
    Ideal,
    Multicopter,
}

/// The collision avoidance on board.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControllerKind {
    Unequipped,
    RuleBased,
    Mcvi,
}

/// Everything a flight needs besides the encounter and the controller.
#[derive(Clone, Debug)]
pub struct Simulator {
    pub model: EncounterModel,
    pub params: SimParams,
    pub vehicle: VehicleModel,
    guidance: Guidance,
    policy: Option<Arc<EncounterPolicy>>,
}

/// Sampled positions of a flight, for plots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    pub own: Vec<Point>,
    /// One track per intruder.
    pub intruders: Vec<Vec<Point>>,
    /// Own altitude above the mission's at each sample, m (0 in the plane).
    pub own_z_m: Vec<f64>,
    /// Each intruder's altitude above the mission's at each sample, m.
    pub intruders_z_m: Vec<Vec<f64>>,
}

/// The result of one flight.
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    pub metrics: Metrics,
    pub trace: Option<Trace>,
}

/// An intruder in flight: its pose at the last decision and its next one. Public so that
/// the bench's injector flies its intruders with this very code.
pub struct Flying {
    start: IntruderStart,
    pose: Pose,
    next: Pose,
    /// Altitude above the mission's at the last decision and at the next one, m, and the
    /// climb rate in between, m/s.
    z_m: f64,
    next_z_m: f64,
    vz_mps: f64,
    draws: Rng,
}

impl Flying {
    /// An intruder at its start, drawing its turns from `draws`.
    pub fn new(start: IntruderStart, draws: Rng) -> Flying {
        Flying {
            start,
            pose: start.pose,
            next: start.pose,
            z_m: start.z_m,
            next_z_m: start.z_m,
            vz_mps: start.vz_mps,
            draws,
        }
    }

    /// The pose the coming step starts from (after [`Flying::decide`]), or the start pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The pose at the end of the coming step: where the intruder is at the next decision.
    pub fn next(&self) -> Pose {
        self.next
    }

    pub fn speed_mps(&self) -> f64 {
        self.start.speed_mps
    }

    /// The altitude (above the mission's, m) at the next decision and the climb rate that
    /// led there: what a track reports then.
    pub fn next_altitude(&self) -> (f64, f64) {
        (self.next_z_m, self.vz_mps)
    }

    /// Chooses the turn (and climb) for the coming step and where it leads; own aircraft
    /// is at `own` and `own_z_m` above the mission's altitude.
    pub fn decide(&mut self, own: &Pose, own_z_m: f64, bank_rad: f64, step_s: f64) {
        self.pose = self.next;
        self.z_m = self.next_z_m;
        if let Some(vz_mps) = pursuit_vertical_rate_mps(
            self.start.behaviour,
            self.z_m,
            own_z_m,
            self.start.vz_mps.abs(),
            step_s,
        ) {
            self.vz_mps = vz_mps;
        }
        self.next_z_m = self.z_m + self.vz_mps * step_s;
        let turn = intruder_turn(
            self.start.behaviour,
            &self.pose,
            own,
            self.start.circling,
            bank_rad,
            self.draws.gen(),
        );
        self.next = self
            .pose
            .advance(turn.sign() * bank_rad, self.start.speed_mps * step_s);
    }

    /// Position a fraction `f` of the way through the step.
    pub fn at(&self, f: f64) -> Point {
        (
            self.pose.x_m + f * (self.next.x_m - self.pose.x_m),
            self.pose.y_m + f * (self.next.y_m - self.pose.y_m),
        )
    }

    /// Altitude above the mission's a fraction `f` of the way through the step.
    pub fn altitude_at(&self, f: f64) -> f64 {
        self.z_m + f * (self.next_z_m - self.z_m)
    }
}

/// Keeps samples when a trace is wanted.
struct Recorder(Option<Trace>);

impl Recorder {
    fn push(&mut self, own: Point, own_z_m: f64, intruders: &[Point], intruders_z_m: &[f64]) {
        if let Some(t) = &mut self.0 {
            t.own.push(own);
            t.own_z_m.push(own_z_m);
            for (track, p) in t.intruders.iter_mut().zip(intruders) {
                track.push(*p);
            }
            for (track, z) in t.intruders_z_m.iter_mut().zip(intruders_z_m) {
                track.push(*z);
            }
        }
    }
}

impl Simulator {
    /// A simulator for `model`; `policy` is needed only to fly [`ControllerKind::Mcvi`].
    pub fn new(
        model: EncounterModel,
        params: SimParams,
        vehicle: VehicleModel,
        policy: Option<Arc<EncounterPolicy>>,
    ) -> Simulator {
        let guidance = Guidance::new(model.params());
        Simulator {
            model,
            params,
            vehicle,
            guidance,
            policy,
        }
    }

    /// The policy the MCVI controller flies, if the simulator was given one.
    pub fn policy(&self) -> Option<&EncounterPolicy> {
        self.policy.as_deref()
    }

    /// A fresh controller of `kind` (released, no intruder seen yet). `None` for MCVI
    /// without a policy.
    pub fn controller(&self, kind: ControllerKind) -> Option<Box<dyn Avoidance>> {
        Some(match kind {
            ControllerKind::Unequipped => Box::new(Unequipped),
            ControllerKind::RuleBased => Box::new(RuleBased),
            ControllerKind::Mcvi => Box::new(McviExecutor::new(self.policy.clone()?)),
        })
    }

    /// Flies `encounter` with `controller`. Intruder j's turns come from
    /// `streams(j, Purpose::Intruder)`, one draw per decision, and the errors of its reports
    /// (the model's `sensor.position_sigma_m`) from `streams(j, Purpose::ReportError)`, so
    /// every controller meets the same intruders, reported the same.
    pub fn fly(
        &self,
        encounter: &Encounter,
        streams: impl Fn(usize, Purpose) -> Rng,
        controller: &mut dyn Avoidance,
        trace: bool,
    ) -> Flight {
        let p = self.model.params();
        let period_s = p.dynamics.decision_period_s;
        let speed_mps = p.dynamics.speed_mps;
        // The baselines' sensor; an MCVI controller brings its policy's.
        let paper = SensorModel::lrn(p.sensor.detection_range_m);
        let bank = p.dynamics.bank_angle_rad;
        let mut intruders: Vec<Flying> = encounter
            .intruders
            .iter()
            .enumerate()
            .map(|(j, s)| Flying::new(*s, streams(j, Purpose::Intruder)))
            .collect();
        let sigma_m = p.sensor.position_sigma_m();
        let mut report_errors: Vec<Rng> = (0..intruders.len())
            .map(|j| streams(j, Purpose::ReportError))
            .collect();
        let mut positions: Vec<Point> = intruders.iter().map(|i| i.at(0.0)).collect();
        let mut altitudes: Vec<f64> = intruders.iter().map(|i| i.altitude_at(0.0)).collect();
        let mut tracks: Vec<Intruder> = Vec::with_capacity(intruders.len());
        let home = Pose::new(0.0, 0.0, FRAC_PI_2);
        let mut acc = MetricsAccumulator::new(
            (home.x_m, home.y_m),
            self.model.destination(),
            p.reward.nmac_radius_m,
            &positions,
        );
        if self.model.is_3d() {
            acc = acc.in_3d(self.model.nmac_half_height_m(), 0.0, &altitudes);
        }
        let mut recorder = Recorder(trace.then(|| Trace {
            own: vec![(home.x_m, home.y_m)],
            intruders: positions.iter().map(|p| vec![*p]).collect(),
            own_z_m: vec![0.0],
            intruders_z_m: altitudes.iter().map(|z| vec![*z]).collect(),
        }));
        let mut vehicle = PointMass::cruising(0.0, 0.0, FRAC_PI_2, speed_mps);
        let mut vertical = VerticalAxis::default();
        let ticks = self.params.ticks_per_decision(period_s);
        let decisions = (self.params.run.max_time_s / period_s).ceil() as u32;
        // The end of the avoidance step being flown (multicopter), where the next one starts,
        // and its altitude.
        let mut step_end: Option<(Pose, f64)> = None;
        'flight: for k in 0..decisions {
            let own = Pose::new(vehicle.x_m, vehicle.y_m, vehicle.heading_rad);
            let t0 = f64::from(k) * period_s;
            tracks.clear();
            tracks.extend(intruders.iter().zip(&mut report_errors).zip(0u32..).map(
                |((i, errors), id)| {
                    let (z_m, vz_mps) = i.next_altitude();
                    Intruder::flying(id, &i.next, i.speed_mps())
                        .at_altitude(z_m, vz_mps)
                        .reported_with(report_error(sigma_m, errors))
                },
            ));
            let own_motion = match self.vehicle {
                VehicleModel::Ideal => Own::flying(own, speed_mps),
                VehicleModel::Multicopter => Own {
                    pose: own,
                    vx_mps: vehicle.vx_mps,
                    vy_mps: vehicle.vy_mps,
                    z_m: 0.0,
                },
            }
            .at_altitude(vertical.z_m);
            let sensor = controller.sensor().unwrap_or(&paper);
            let classification = classify(sensor, &own_motion, &tracks);
            let (observation, nearest) = (classification.observation, classification.nearest());
            let command = controller.decide(observation);
            acc.control(command.is_avoiding());
            if command.is_avoiding() && command != Command::Bank(Turn::Straight) {
                acc.bank();
            }
            for i in &mut intruders {
                i.decide(&own, vertical.z_m, bank, period_s);
            }
            match self.vehicle {
                VehicleModel::Ideal => {
                    let next = self.guidance.setpoint(&own, command);
                    vertical.z_m = self.guidance.altitude(vertical.z_m, command, nearest);
                    vehicle = PointMass {
                        x_m: next.x_m,
                        y_m: next.y_m,
                        heading_rad: next.heading_rad,
                        ..vehicle
                    };
                    positions.clear();
                    positions.extend(intruders.iter().map(|i| i.at(1.0)));
                    altitudes.clear();
                    altitudes.extend(intruders.iter().map(|i| i.altitude_at(1.0)));
                    acc.sample_at_altitudes(
                        (next.x_m, next.y_m),
                        vertical.z_m,
                        &positions,
                        &altitudes,
                    );
                    recorder.push((next.x_m, next.y_m), vertical.z_m, &positions, &altitudes);
                    if self.model.at_destination(&next, vertical.z_m) {
                        acc.arrive(t0 + period_s);
                        break 'flight;
                    }
                }
                VehicleModel::Multicopter => {
                    let (origin, z_origin) = match (command, step_end) {
                        (Command::Release | Command::Manoeuvre(Manoeuvre::Hold), _) => {
                            (own, vertical.z_m)
                        }
                        (_, end) => (
                            self.guidance
                                .step_origin(&own, end.as_ref().map(|(p, _)| p)),
                            end.map_or(vertical.z_m, |(_, z)| z),
                        ),
                    };
                    let target = self.reference(&origin, command);
                    let z_target = self.guidance.altitude(z_origin, command, nearest);
                    step_end = command.is_avoiding().then_some((target, z_target));
                    let (vx, vy, vz) = (
                        (target.x_m - origin.x_m) / period_s,
                        (target.y_m - origin.y_m) / period_s,
                        (z_target - z_origin) / period_s,
                    );
                    let dt_s = period_s / f64::from(ticks);
                    for j in 1..=ticks {
                        let f = f64::from(j) / f64::from(ticks);
                        // The moving reference at the start of the tick.
                        let r = f64::from(j - 1) / f64::from(ticks);
                        let sp = Setpoint {
                            x_m: origin.x_m + r * (target.x_m - origin.x_m),
                            y_m: origin.y_m + r * (target.y_m - origin.y_m),
                            vx_mps: vx,
                            vy_mps: vy,
                            heading_rad: target.heading_rad,
                        };
                        vehicle.step(&self.params.point_mass, &sp, dt_s);
                        let z_sp = z_origin + r * (z_target - z_origin);
                        vertical.step(&self.params.vertical_loop, z_sp, vz, dt_s);
                        positions.clear();
                        positions.extend(intruders.iter().map(|i| i.at(f)));
                        altitudes.clear();
                        altitudes.extend(intruders.iter().map(|i| i.altitude_at(f)));
                        let here = (vehicle.x_m, vehicle.y_m);
                        acc.sample_at_altitudes(here, vertical.z_m, &positions, &altitudes);
                        recorder.push(here, vertical.z_m, &positions, &altitudes);
                        let pose = Pose::new(vehicle.x_m, vehicle.y_m, vehicle.heading_rad);
                        if self.model.at_destination(&pose, vertical.z_m) {
                            acc.arrive(t0 + f * period_s);
                            break 'flight;
                        }
                    }
                }
            }
        }
        Flight {
            metrics: acc.finish(),
            trace: recorder.0,
        }
    }

    /// Where the multicopter's setpoint is at the end of this decision period: one step
    /// along the commanded heading, or (released) one step straight at the destination.
    fn reference(&self, own: &Pose, command: Command) -> Pose {
        match command {
            Command::Bank(_) | Command::Manoeuvre(_) => self.guidance.setpoint(own, command),
            Command::Release => self.guidance.direct(own),
        }
    }
}

impl VehicleModel {
    pub const ALL: [VehicleModel; 2] = [VehicleModel::Ideal, VehicleModel::Multicopter];
    pub fn name(self) -> &'static str {
        match self {
            VehicleModel::Ideal => "ideal",
            VehicleModel::Multicopter => "multicopter",
        }
    }
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::Unequipped,
        ControllerKind::RuleBased,
        ControllerKind::Mcvi,
    ];
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Unequipped => "unequipped",
            ControllerKind::RuleBased => "rule-based",
            ControllerKind::Mcvi => "mcvi",
        }
    }
}

impl FromStr for VehicleModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_named("vehicle model", s, &VehicleModel::ALL, VehicleModel::name)
    }
}

impl FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_named("controller", s, &ControllerKind::ALL, ControllerKind::name)
    }
}

impl fmt::Display for VehicleModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
