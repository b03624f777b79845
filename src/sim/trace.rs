//! One encounter of a campaign, decision by decision: what the controller observed and
//! commanded, at which policy node, and where every aircraft was (`px4-cas sim trace`) — to
//! see why a campaign's NMAC happened, with the very streams the campaign flew it on.

use serde::Serialize;

use super::flight::{ControllerKind, Simulator, VehicleModel};
use super::metrics::Metrics;
use super::scenario::Scenario;
use crate::cas::{Avoidance, Command};
use crate::encounter::sensor::SensorModel;
use crate::pomdp::graph::NodeId;

/// One decision: the observation, the command, and everyone's position when it was made
/// (x East, y North, z above the mission's altitude, m).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Decision {
    pub t_s: f64,
    pub observation: String,
    pub command: &'static str,
    /// The policy node the command comes from (MCVI only; `None` once released).
    pub node: Option<NodeId>,
    pub own_m: [f64; 3],
    pub intruders_m: Vec<[f64; 3]>,
}

/// A traced encounter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EncounterTrace {
    pub scenario: &'static str,
    pub seed: u64,
    pub encounter: u64,
    pub metrics: Metrics,
    pub decisions: Vec<Decision>,
}

/// Wraps a controller and notes each decision.
struct Noting<'a> {
    inner: &'a mut dyn Avoidance,
    noted: Vec<(usize, Command, Option<NodeId>)>,
}

impl Avoidance for Noting<'_> {
    fn sensor(&self) -> Option<&SensorModel> {
        self.inner.sensor()
    }
    fn decide(&mut self, observation: usize) -> Command {
        let command = self.inner.decide(observation);
        self.noted.push((observation, command, self.inner.node()));
        command
    }
    fn node(&self) -> Option<NodeId> {
        self.inner.node()
    }
}

/// Encounter `index` of the `scenario` campaign with `seed`, flown by a fresh `controller`
/// exactly as the campaign flies it. `None` if the controller needs a policy the simulator
/// was not given.
pub fn trace(
    sim: &Simulator,
    scenario: Scenario,
    seed: u64,
    index: u64,
    controller: ControllerKind,
) -> Option<EncounterTrace> {
    let mut inner = sim.controller(controller)?;
    let mut noting = Noting {
        inner: inner.as_mut(),
        noted: Vec::new(),
    };
    let flight = sim.encounter_with(scenario, seed, index, &mut noting, true);
    let samples = flight.trace.expect("asked for a trace");
    let p = sim.model.params();
    let period_s = p.dynamics.decision_period_s;
    let per_decision = match sim.vehicle {
        VehicleModel::Ideal => 1,
        VehicleModel::Multicopter => sim.params.ticks_per_decision(period_s) as usize,
    };
    let paper = SensorModel::lrn(p.sensor.detection_range_m);
    let sensor = noting.sensor().unwrap_or(&paper).clone();
    let at = |k: usize| {
        let i = (k * per_decision).min(samples.own.len() - 1);
        let (x, y) = samples.own[i];
        let own_m = [x, y, samples.own_z_m[i]];
        let intruders_m = samples
            .intruders
            .iter()
            .zip(&samples.intruders_z_m)
            .map(|(track, z)| [track[i].0, track[i].1, z[i]])
            .collect();
        (own_m, intruders_m)
    };
    let decisions = noting
        .noted
        .iter()
        .enumerate()
        .map(|(k, &(observation, command, node))| {
            let (own_m, intruders_m) = at(k);
            Decision {
                t_s: k as f64 * period_s,
                observation: sensor.name(observation),
                command: command.name(),
                node,
                own_m,
                intruders_m,
            }
        })
        .collect();
    Some(EncounterTrace {
        scenario: scenario.name(),
        seed,
        encounter: index,
        metrics: flight.metrics,
        decisions,
    })
}

/// The first encounter from `from` (at most `search` of them) that ends in an NMAC with
/// `controller`, if any.
pub fn first_nmac(
    sim: &Simulator,
    scenario: Scenario,
    seed: u64,
    from: u64,
    search: u64,
    controller: ControllerKind,
) -> Option<u64> {
    (from..from.saturating_add(search)).find(|&i| {
        sim.encounter(scenario, seed, i, controller, false)
            .is_some_and(|f| f.metrics.nmac)
    })
}
