//! `sim sweep`: NMAC rate against crossing angle for each controller.
//!
//! At every angle the intruder's track crosses own track at the mission's midpoint, from a
//! random side, arriving up to `scenario::ARRIVAL_JITTER_S` early or late; every controller
//! flies the same encounters at every angle.

use std::fmt::Write as _;

use rand::Rng as _;
use rayon::prelude::*;
use serde::Serialize;

use super::flight::{ControllerKind, Simulator};
use super::scenario::{Encounter, Geometry};
use super::stats::Proportion;
use super::svg::{self, Plot, Series, Style};
use crate::rng::{stream, Purpose};

/// Stream key of the sweep's encounters (distinct from every scenario's).
const SWEEP_KEY: u64 = 1000;

/// One controller at one angle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepPoint {
    pub angle_deg: f64,
    pub controller: &'static str,
    pub nmac: Proportion,
    /// Mean closest approach, m.
    pub min_dis_mean_m: f64,
}

/// The sweep (`sim sweep --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepReport {
    pub vehicle: &'static str,
    pub seed: u64,
    pub encounters_per_point: u64,
    pub points: Vec<SweepPoint>,
}

/// Flies `encounters` crossings at each of `angles_deg` with each of `controllers`.
/// `None` if MCVI is asked for without a policy.
pub fn run(
    sim: &Simulator,
    angles_deg: &[f64],
    controllers: &[ControllerKind],
    encounters: u64,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Option<SweepReport> {
    let g = Geometry::new(sim.model.params());
    let mut points = Vec::new();
    for (a, angle_deg) in angles_deg.iter().enumerate() {
        for kind in controllers {
            let flights: Vec<(bool, f64)> = (0..encounters)
                .into_par_iter()
                .map(|i| {
                    let mut rng = stream(seed, Purpose::Scenario, &[SWEEP_KEY, a as u64, i]);
                    let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                    let encounter = Encounter {
                        intruders: vec![g.crossing(
                            angle_deg.to_radians(),
                            side,
                            rng.gen_range(-1.0..=1.0),
                        )],
                    };
                    let mut c = sim.controller(*kind)?;
                    let f = sim.fly(
                        &encounter,
                        |j, purpose| stream(seed, purpose, &[SWEEP_KEY, a as u64, i, j as u64]),
                        c.as_mut(),
                        false,
                    );
                    Some((f.metrics.nmac, f.metrics.min_dis_m))
                })
                .collect::<Option<_>>()?;
            progress(encounters);
            let nmacs = flights.iter().filter(|f| f.0).count() as u64;
            points.push(SweepPoint {
                angle_deg: *angle_deg,
                controller: kind.name(),
                nmac: Proportion::clopper_pearson(nmacs, encounters),
                min_dis_mean_m: flights.iter().map(|f| f.1).sum::<f64>() / encounters as f64,
            });
        }
    }
    Some(SweepReport {
        vehicle: sim.vehicle.name(),
        seed,
        encounters_per_point: encounters,
        points,
    })
}

fn color(controller: &str) -> &'static str {
    match controller {
        "mcvi" => svg::BLUE,
        "rule-based" => svg::ORANGE,
        _ => svg::GREY,
    }
}

impl SweepReport {
    fn controllers(&self) -> Vec<&'static str> {
        let mut names: Vec<&'static str> = Vec::new();
        for p in &self.points {
            if !names.contains(&p.controller) {
                names.push(p.controller);
            }
        }
        names
    }

    /// NMAC rate (with its 95% interval) per angle and controller.
    pub fn markdown(&self) -> String {
        let names = self.controllers();
        let mut out = format!(
            "| crossing angle | {} |\n|---:|{}\n",
            names.join(" NMAC rate [95% CI] | ") + " NMAC rate [95% CI]",
            "---:|".repeat(names.len())
        );
        let mut angles: Vec<f64> = self.points.iter().map(|p| p.angle_deg).collect();
        angles.dedup();
        for a in angles {
            let mut row = format!("| {a:.0}° |");
            for n in &names {
                if let Some(p) = self
                    .points
                    .iter()
                    .find(|p| p.angle_deg == a && p.controller == *n)
                {
                    let _ = write!(
                        row,
                        " {:.4} [{:.4}, {:.4}] |",
                        p.nmac.rate, p.nmac.ci95[0], p.nmac.ci95[1]
                    );
                }
            }
            let _ = writeln!(out, "{row}");
        }
        out
    }

    /// NMAC rate against crossing angle, one line per controller.
    pub fn svg(&self) -> String {
        let series = self
            .controllers()
            .into_iter()
            .map(|n| Series {
                label: n.to_string(),
                color: color(n),
                style: Style::LineDots,
                points: self
                    .points
                    .iter()
                    .filter(|p| p.controller == n)
                    .map(|p| (p.angle_deg, p.nmac.rate))
                    .collect(),
            })
            .collect();
        Plot {
            title: format!(
                "NMAC rate vs crossing angle ({} vehicle, {} encounters per point)",
                self.vehicle, self.encounters_per_point
            ),
            x_label: "crossing angle, degrees (0 = same direction, 180 = head-on)".into(),
            y_label: "NMAC rate".into(),
            equal_aspect: false,
            margin: 0.0,
            series,
        }
        .render()
    }
}
