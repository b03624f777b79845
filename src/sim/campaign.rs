//! Campaigns: many encounters of one scenario, each flown by the controller under test and
//! by the unequipped aircraft, in parallel and deterministically.
//!
//! Encounter `i` is drawn from streams keyed by (seed, scenario, i) alone — its geometry
//! from one, each intruder's turns from another — so the same seed gives the same
//! encounters to every controller, on any number of threads, in any order. Results are
//! gathered in encounter order, which makes the report independent of scheduling too.

use rayon::prelude::*;
use serde::Serialize;

use super::flight::{ControllerKind, Flight, Simulator};
use super::metrics::Metrics;
use super::scenario::{Encounter, Scenario};
use super::stats::{Distribution, Proportion, RiskRatio};
use crate::encounter::params::ModelParams;
use crate::rng::{stream, Purpose, Rng};

/// Encounters per unit of parallel work (and per progress update).
const CHUNK: u64 = 2048;

impl Simulator {
    /// Flies encounter `index` of `scenario` for `seed` with a fresh `controller`.
    /// `None` if the controller needs a policy the simulator was not given.
    pub fn encounter(
        &self,
        scenario: Scenario,
        seed: u64,
        index: u64,
        controller: ControllerKind,
        trace: bool,
    ) -> Option<Flight> {
        let encounter = campaign_encounter(self.model.params(), scenario, seed, index);
        let mut c = self.controller(controller)?;
        Some(self.fly(
            &encounter,
            |j| intruder_draws(scenario, seed, index, j),
            c.as_mut(),
            trace,
        ))
    }
}

/// The geometry of encounter `index` of a `scenario` campaign with `seed` (the bench's
/// injector flies the same encounters).
pub fn campaign_encounter(
    params: &ModelParams,
    scenario: Scenario,
    seed: u64,
    index: u64,
) -> Encounter {
    let key = scenario.stream_key();
    scenario.encounter(params, &mut stream(seed, Purpose::Scenario, &[key, index]))
}

/// The turn draws of intruder `j` in encounter `index` of a `scenario` campaign.
pub fn intruder_draws(scenario: Scenario, seed: u64, index: u64, j: usize) -> Rng {
    let key = scenario.stream_key();
    stream(seed, Purpose::Intruder, &[key, index, j as u64])
}

/// What to fly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CampaignSpec {
    pub scenario: Scenario,
    pub controller: ControllerKind,
    pub encounters: u64,
    pub seed: u64,
}

/// Mean, median and 95th percentile of each metric.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricSummary {
    #[serde(rename = "actNum")]
    pub act_num: Distribution,
    #[serde(rename = "minDis")]
    pub min_dis_m: Distribution,
    #[serde(rename = "maxDvtDis")]
    pub max_dvt_dis_m: Distribution,
    #[serde(rename = "incFltDis")]
    pub inc_flt_dis_m: Distribution,
    /// Over the flights that reached the destination.
    pub time_s: Distribution,
}

impl MetricSummary {
    pub fn of(flights: &[Metrics]) -> MetricSummary {
        let column = |f: fn(&Metrics) -> Option<f64>| {
            let mut v: Vec<f64> = flights.iter().filter_map(f).collect();
            Distribution::of(&mut v)
        };
        MetricSummary {
            act_num: column(|m| Some(f64::from(m.act_num))),
            min_dis_m: column(|m| Some(m.min_dis_m)),
            max_dvt_dis_m: column(|m| Some(m.max_dvt_dis_m)),
            inc_flt_dis_m: column(|m| Some(m.inc_flt_dis_m)),
            time_s: column(|m| m.time_s),
        }
    }
}

/// A campaign's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignReport {
    pub scenario: String,
    pub controller: String,
    pub vehicle: String,
    pub encounters: u64,
    pub seed: u64,
    /// NMAC probability of the controller, with its Clopper–Pearson 95% interval.
    pub nmac: Proportion,
    /// The unequipped aircraft's on the same encounters.
    pub unequipped_nmac: Proportion,
    /// nmac.rate / unequipped_nmac.rate, from the matched pairs.
    pub risk_ratio: RiskRatio,
    /// Flights that reached the destination within the time limit.
    pub completion: Proportion,
    pub metrics: MetricSummary,
}

/// NMAC agreement between the controller and the unequipped aircraft on the same encounters.
#[derive(Clone, Copy, Debug, Default)]
struct Pairs {
    both: u64,
    only_controller: u64,
    only_unequipped: u64,
}

/// Flies `spec` (each encounter by the controller and by the unequipped aircraft), calling
/// `progress` with the number of encounters finished by each unit of work.
/// `None` if the controller needs a policy the simulator was not given.
pub fn run(
    sim: &Simulator,
    spec: &CampaignSpec,
    progress: &(dyn Fn(u64) + Sync),
) -> Option<CampaignReport> {
    sim.controller(spec.controller)?;
    let chunks: Vec<(Vec<Metrics>, Pairs)> = (0..spec.encounters.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(spec.encounters);
            let mut pairs = Pairs::default();
            let mut flights = Vec::with_capacity((range.end - range.start) as usize);
            for i in range.clone() {
                let fly = |kind| {
                    sim.encounter(spec.scenario, spec.seed, i, kind, false)
                        .map(|f| f.metrics)
                };
                let mine = fly(spec.controller)?;
                let reference = if spec.controller == ControllerKind::Unequipped {
                    mine
                } else {
                    fly(ControllerKind::Unequipped)?
                };
                match (mine.nmac, reference.nmac) {
                    (true, true) => pairs.both += 1,
                    (true, false) => pairs.only_controller += 1,
                    (false, true) => pairs.only_unequipped += 1,
                    (false, false) => {}
                }
                flights.push(mine);
            }
            progress(range.end - range.start);
            Some((flights, pairs))
        })
        .collect::<Option<_>>()?;
    let mut pairs = Pairs::default();
    let mut flights = Vec::with_capacity(spec.encounters as usize);
    for (f, p) in chunks {
        flights.extend(f);
        pairs.both += p.both;
        pairs.only_controller += p.only_controller;
        pairs.only_unequipped += p.only_unequipped;
    }
    let n = spec.encounters;
    let completed = flights.iter().filter(|m| m.completed()).count() as u64;
    Some(CampaignReport {
        scenario: spec.scenario.name().to_string(),
        controller: spec.controller.name().to_string(),
        vehicle: sim.vehicle.name().to_string(),
        encounters: n,
        seed: spec.seed,
        nmac: Proportion::clopper_pearson(pairs.both + pairs.only_controller, n),
        unequipped_nmac: Proportion::clopper_pearson(pairs.both + pairs.only_unequipped, n),
        risk_ratio: RiskRatio::paired(pairs.both, pairs.only_controller, pairs.only_unequipped),
        completion: Proportion::clopper_pearson(completed, n),
        metrics: MetricSummary::of(&flights),
    })
}
