//! Campaigns: many encounters of one scenario, each flown by the controller under test and
//! by the unequipped aircraft, in parallel and deterministically.
//!
//! Encounter `i` is drawn from streams keyed by (seed, scenario, i) alone — its geometry
//! from one, each intruder's turns from another — so the same seed gives the same
//! encounters to every controller, on any number of threads, in any order. Results are
//! summarised in a [`Tally`] of integers only (counts, fixed-point sums, histograms), so the
//! report is independent of scheduling too, and a campaign split into shards — on threads,
//! processes or machines — merges into exactly the single run's result. Memory does not
//! grow with the number of encounters.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::flight::{ControllerKind, Flight, Simulator};
use super::metrics::Metrics;
use super::scenario::{Encounter, Scenario};
use super::shard::Shard;
use super::sketch::{Column, ColumnRecord, Distribution};
use super::stats::{Proportion, RiskRatio};
use crate::cas::Avoidance;
use crate::encounter::params::ModelParams;
use crate::pomdp::policy_file::sha256;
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
        let mut c = self.controller(controller)?;
        Some(self.encounter_with(scenario, seed, index, c.as_mut(), trace))
    }

    /// [`Simulator::encounter`] flown by `controller` as it stands.
    pub fn encounter_with(
        &self,
        scenario: Scenario,
        seed: u64,
        index: u64,
        controller: &mut dyn Avoidance,
        trace: bool,
    ) -> Flight {
        let encounter = campaign_encounter(self.model.params(), scenario, seed, index);
        self.fly(
            &encounter,
            |j, purpose| intruder_stream(scenario, seed, index, j, purpose),
            controller,
            trace,
        )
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

/// The stream for `purpose` of intruder `j` in encounter `index` of a `scenario` campaign:
/// its turns ([`Purpose::Intruder`]) or its report errors ([`Purpose::ReportError`]).
pub fn intruder_stream(
    scenario: Scenario,
    seed: u64,
    index: u64,
    j: usize,
    purpose: Purpose,
) -> Rng {
    let key = scenario.stream_key();
    stream(seed, purpose, &[key, index, j as u64])
}

/// What to fly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CampaignSpec {
    pub scenario: Scenario,
    pub controller: ControllerKind,
    pub encounters: u64,
    pub seed: u64,
}

/// Everything that decides a campaign's encounters and how they are flown: two runs with
/// the same identity fly the same flights, so only their parts may be merged.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignId {
    pub scenario: String,
    pub controller: String,
    pub vehicle: String,
    pub seed: u64,
    /// Encounters of the whole campaign (all shards).
    pub encounters: u64,
    /// Fingerprint of the model parameters.
    pub model: String,
    /// Fingerprint of the simulator parameters.
    pub sim: String,
    /// Fingerprint of the policy file's contents, for the MCVI controller.
    pub policy: Option<String>,
}

impl CampaignId {
    /// The identity of `spec` flown on `sim`.
    pub fn new(sim: &Simulator, spec: &CampaignSpec) -> CampaignId {
        CampaignId {
            scenario: spec.scenario.name().to_string(),
            controller: spec.controller.name().to_string(),
            vehicle: sim.vehicle.name().to_string(),
            seed: spec.seed,
            encounters: spec.encounters,
            model: sim.model.params().fingerprint(),
            sim: fingerprint(&sim.params),
            policy: (spec.controller == ControllerKind::Mcvi)
                .then(|| sim.policy().map(|p| fingerprint(&p.file)))
                .flatten(),
        }
    }
}

/// `sha256:` and the hex SHA-256 of `value`'s JSON.
fn fingerprint<T: Serialize>(value: &T) -> String {
    sha256(
        serde_json::to_string(value)
            .expect("parameters serialise")
            .as_bytes(),
    )
}

/// Resolution of the metre-valued metrics' quantiles, m.
const METRE_RESOLUTION: f64 = 0.001;
/// Resolution of the times' quantiles, s.
const SECOND_RESOLUTION: f64 = 0.001;
/// actNum and engagements are integers: their quantiles are exact.
const COUNT_RESOLUTION: f64 = 1.0;

/// NMAC agreement between the controller and the unequipped aircraft on the same encounters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pairs {
    pub both: u64,
    pub only_controller: u64,
    pub only_unequipped: u64,
}

/// Everything a campaign (or any part of one) measured, in integers: merging tallies of
/// disjoint encounters, in any order, gives the tally of their union bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct Tally {
    pub encounters: u64,
    pub pairs: Pairs,
    pub completed: u64,
    act_num: Column,
    engagements: Column,
    min_dis_m: Column,
    max_dvt_dis_m: Column,
    inc_flt_dis_m: Column,
    /// Over the flights that reached the destination.
    time_s: Column,
    altitude_change_m: Column,
}

/// How a [`Tally`] is written into a campaign part.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TallyRecord {
    pub encounters: u64,
    pub pairs: Pairs,
    pub completed: u64,
    pub metrics: MetricRecords,
}

/// The metrics' summaries, named as in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricRecords {
    #[serde(rename = "actNum")]
    pub act_num: ColumnRecord,
    pub engagements: ColumnRecord,
    #[serde(rename = "minDis")]
    pub min_dis_m: ColumnRecord,
    #[serde(rename = "maxDvtDis")]
    pub max_dvt_dis_m: ColumnRecord,
    #[serde(rename = "incFltDis")]
    pub inc_flt_dis_m: ColumnRecord,
    pub time_s: ColumnRecord,
    #[serde(rename = "altChange")]
    pub altitude_change_m: ColumnRecord,
}

impl Default for Tally {
    fn default() -> Tally {
        Tally {
            encounters: 0,
            pairs: Pairs::default(),
            completed: 0,
            act_num: Column::new(COUNT_RESOLUTION),
            engagements: Column::new(COUNT_RESOLUTION),
            min_dis_m: Column::new(METRE_RESOLUTION),
            max_dvt_dis_m: Column::new(METRE_RESOLUTION),
            inc_flt_dis_m: Column::new(METRE_RESOLUTION),
            time_s: Column::new(SECOND_RESOLUTION),
            altitude_change_m: Column::new(METRE_RESOLUTION),
        }
    }
}

impl Tally {
    /// One encounter: the controller's flight, and whether the unequipped aircraft had an
    /// NMAC in the same encounter.
    pub fn record(&mut self, flight: &Metrics, unequipped_nmac: bool) {
        self.encounters += 1;
        match (flight.nmac, unequipped_nmac) {
            (true, true) => self.pairs.both += 1,
            (true, false) => self.pairs.only_controller += 1,
            (false, true) => self.pairs.only_unequipped += 1,
            (false, false) => {}
        }
        self.act_num.record(f64::from(flight.act_num));
        self.engagements.record(f64::from(flight.engagements));
        self.min_dis_m.record(flight.min_dis_m);
        self.max_dvt_dis_m.record(flight.max_dvt_dis_m);
        self.inc_flt_dis_m.record(flight.inc_flt_dis_m);
        self.altitude_change_m.record(flight.altitude_change_m);
        if let Some(t) = flight.time_s {
            self.completed += 1;
            self.time_s.record(t);
        }
    }

    /// Adds the tally of other encounters.
    pub fn merge(&mut self, other: &Tally) {
        self.encounters += other.encounters;
        self.pairs.both += other.pairs.both;
        self.pairs.only_controller += other.pairs.only_controller;
        self.pairs.only_unequipped += other.pairs.only_unequipped;
        self.completed += other.completed;
        self.act_num.merge(&other.act_num);
        self.engagements.merge(&other.engagements);
        self.min_dis_m.merge(&other.min_dis_m);
        self.max_dvt_dis_m.merge(&other.max_dvt_dis_m);
        self.inc_flt_dis_m.merge(&other.inc_flt_dis_m);
        self.time_s.merge(&other.time_s);
        self.altitude_change_m.merge(&other.altitude_change_m);
    }

    pub fn record_of(&self) -> TallyRecord {
        TallyRecord {
            encounters: self.encounters,
            pairs: self.pairs,
            completed: self.completed,
            metrics: MetricRecords {
                act_num: self.act_num.record_of(),
                engagements: self.engagements.record_of(),
                min_dis_m: self.min_dis_m.record_of(),
                max_dvt_dis_m: self.max_dvt_dis_m.record_of(),
                inc_flt_dis_m: self.inc_flt_dis_m.record_of(),
                time_s: self.time_s.record_of(),
                altitude_change_m: self.altitude_change_m.record_of(),
            },
        }
    }

    /// Rebuilds a tally from its record, checking that its counts agree with each other.
    pub fn from_record(r: &TallyRecord) -> Result<Tally, String> {
        let column = |name: &str, record: &ColumnRecord, resolution: f64| {
            Column::from_record(record, resolution).map_err(|e| format!("metrics.{name}: {e}"))
        };
        let m = &r.metrics;
        let tally = Tally {
            encounters: r.encounters,
            pairs: r.pairs,
            completed: r.completed,
            act_num: column("actNum", &m.act_num, COUNT_RESOLUTION)?,
            engagements: column("engagements", &m.engagements, COUNT_RESOLUTION)?,
            min_dis_m: column("minDis", &m.min_dis_m, METRE_RESOLUTION)?,
            max_dvt_dis_m: column("maxDvtDis", &m.max_dvt_dis_m, METRE_RESOLUTION)?,
            inc_flt_dis_m: column("incFltDis", &m.inc_flt_dis_m, METRE_RESOLUTION)?,
            time_s: column("time_s", &m.time_s, SECOND_RESOLUTION)?,
            altitude_change_m: column("altChange", &m.altitude_change_m, METRE_RESOLUTION)?,
        };
        let p = &r.pairs;
        let counts = [
            ("metrics.actNum.n", m.act_num.n, r.encounters),
            ("metrics.minDis.n", m.min_dis_m.n, r.encounters),
            ("metrics.maxDvtDis.n", m.max_dvt_dis_m.n, r.encounters),
            ("metrics.incFltDis.n", m.inc_flt_dis_m.n, r.encounters),
            ("metrics.altChange.n", m.altitude_change_m.n, r.encounters),
            ("metrics.time_s.n", m.time_s.n, r.completed),
        ];
        for (name, n, expected) in counts {
            if n != expected {
                return Err(format!("{name} is {n} but should be {expected}"));
            }
        }
        let nmacs = p.both + p.only_controller + p.only_unequipped;
        if r.completed > r.encounters || nmacs > r.encounters {
            return Err(format!(
                "more completions ({}) or NMAC pairs ({nmacs}) than encounters ({})",
                r.completed, r.encounters
            ));
        }
        Ok(tally)
    }
}

/// Mean, standard deviation, median and 95th percentile of each metric (quantiles within
/// the bound of [`super::sketch`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricSummary {
    #[serde(rename = "actNum")]
    pub act_num: Distribution,
    pub engagements: Distribution,
    #[serde(rename = "minDis")]
    pub min_dis_m: Distribution,
    #[serde(rename = "maxDvtDis")]
    pub max_dvt_dis_m: Distribution,
    #[serde(rename = "incFltDis")]
    pub inc_flt_dis_m: Distribution,
    /// Over the flights that reached the destination.
    pub time_s: Distribution,
    /// Altitude own aircraft climbed and descended, m (3-D flights; 0 in the plane).
    #[serde(rename = "altChange")]
    pub altitude_change_m: Distribution,
}

/// A campaign's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignReport {
    pub scenario: String,
    pub controller: String,
    pub vehicle: String,
    /// Encounters this report covers (the shard's, for one shard).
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

impl CampaignReport {
    /// The report of the encounters `tally` summarises, of the campaign `id`.
    pub fn of(id: &CampaignId, tally: &Tally) -> CampaignReport {
        let (p, n) = (&tally.pairs, tally.encounters);
        CampaignReport {
            scenario: id.scenario.clone(),
            controller: id.controller.clone(),
            vehicle: id.vehicle.clone(),
            encounters: n,
            seed: id.seed,
            nmac: Proportion::clopper_pearson(p.both + p.only_controller, n),
            unequipped_nmac: Proportion::clopper_pearson(p.both + p.only_unequipped, n),
            risk_ratio: RiskRatio::paired(p.both, p.only_controller, p.only_unequipped),
            completion: Proportion::clopper_pearson(tally.completed, n),
            metrics: MetricSummary {
                act_num: tally.act_num.distribution(),
                engagements: tally.engagements.distribution(),
                min_dis_m: tally.min_dis_m.distribution(),
                max_dvt_dis_m: tally.max_dvt_dis_m.distribution(),
                inc_flt_dis_m: tally.inc_flt_dis_m.distribution(),
                time_s: tally.time_s.distribution(),
                altitude_change_m: tally.altitude_change_m.distribution(),
            },
        }
    }
}

/// Flies the encounters of `shard` of `spec` (each by the controller and by the unequipped
/// aircraft), calling `progress` with the number of encounters finished by each unit of
/// work. `None` if the controller needs a policy the simulator was not given.
pub fn run(
    sim: &Simulator,
    spec: &CampaignSpec,
    shard: Shard,
    progress: &(dyn Fn(u64) + Sync),
) -> Option<Tally> {
    sim.controller(spec.controller)?;
    let n = shard.encounters(spec.encounters);
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .try_fold(Tally::default, |mut tally, c| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(n);
            for j in range.clone() {
                let i = shard.encounter(j);
                let fly = |kind| {
                    sim.encounter(spec.scenario, spec.seed, i, kind, false)
                        .map(|f| f.metrics)
                };
                let mine = fly(spec.controller)?;
                let unequipped_nmac = if spec.controller == ControllerKind::Unequipped {
                    mine.nmac
                } else {
                    fly(ControllerKind::Unequipped)?.nmac
                };
                tally.record(&mine, unequipped_nmac);
            }
            progress(range.end - range.start);
            Some(tally)
        })
        .try_reduce(Tally::default, |mut a, b| {
            a.merge(&b);
            Some(a)
        })
}
