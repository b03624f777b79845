//! `sim paper`: the paper's two experiments (§4.2 opposite flight, §4.3 random interfering
//! flight, 50 paired runs) for the rule-based and MCVI controllers, with our numbers beside
//! Tables 2 and 3, as Markdown, CSV, JSON and SVG.

use std::fmt::Write as _;

use serde::Serialize;

use super::flight::{ControllerKind, Flight, Simulator};
use super::metrics::Metrics;
use super::scenario::Scenario;
use super::stats::quantile;
use super::svg::{self, Panel, Plot, Series, Style};

/// The controllers the paper compares.
pub const CONTROLLERS: [ControllerKind; 2] = [ControllerKind::RuleBased, ControllerKind::Mcvi];

/// The metrics of Tables 2 and 3, in their order.
pub const METRICS: [&str; 4] = ["actNum", "minDis", "maxDvtDis", "incFltDis"];

fn metric(m: &Metrics, i: usize) -> f64 {
    [
        f64::from(m.act_num),
        m.min_dis_m,
        m.max_dvt_dis_m,
        m.inc_flt_dis_m,
    ][i]
}

/// Table 2: opposite flight, [rule-based, MCVI] per metric.
const TABLE_2: [[f64; 2]; 4] = [[4.0, 5.0], [2.51, 2.95], [9.69, 5.88], [14.83, 9.67]];
/// Table 3 means, [rule-based, MCVI] per metric.
const TABLE_3_MEAN: [[f64; 2]; 4] = [[3.82, 4.96], [5.54, 6.06], [8.85, 5.40], [9.14, 7.10]];
/// Table 3 medians.
const TABLE_3_MEDIAN: [[f64; 2]; 4] = [[2.5, 4.0], [5.88, 6.04], [7.50, 5.60], [6.67, 6.87]];

/// One metric of one controller in one experiment, beside the paper's value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricRow {
    pub metric: &'static str,
    pub mean: f64,
    pub median: f64,
    pub paper_mean: f64,
    /// The paper gives medians for the random experiment only.
    pub paper_median: Option<f64>,
}

/// One controller in one experiment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ControllerResult {
    pub controller: &'static str,
    pub runs: usize,
    pub nmac: usize,
    pub completed: usize,
    pub metrics: Vec<MetricRow>,
}

/// One experiment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Experiment {
    pub name: &'static str,
    pub table: &'static str,
    pub controllers: Vec<ControllerResult>,
}

/// The whole report (`sim paper --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PaperReport {
    pub vehicle: &'static str,
    pub seed: u64,
    pub experiments: Vec<Experiment>,
}

/// The flights behind the report, for the CSV and the plots.
pub struct Paper {
    pub report: PaperReport,
    /// The opposite flight of each controller in [`CONTROLLERS`], with traces.
    pub opposite: Vec<Flight>,
    /// The random experiment's metrics, per controller, per run.
    pub random: Vec<Vec<Metrics>>,
}

fn summarise(
    kind: ControllerKind,
    column: usize,
    flights: &[Metrics],
    paper_mean: &[[f64; 2]; 4],
    paper_median: Option<&[[f64; 2]; 4]>,
) -> ControllerResult {
    let metrics = METRICS
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let mut v: Vec<f64> = flights.iter().map(|m| metric(m, i)).collect();
            v.sort_unstable_by(f64::total_cmp);
            MetricRow {
                metric: name,
                mean: v.iter().sum::<f64>() / v.len() as f64,
                median: quantile(&v, 0.5),
                paper_mean: paper_mean[i][column],
                paper_median: paper_median.map(|t| t[i][column]),
            }
        })
        .collect();
    ControllerResult {
        controller: kind.name(),
        runs: flights.len(),
        nmac: flights.iter().filter(|m| m.nmac).count(),
        completed: flights.iter().filter(|m| m.completed()).count(),
        metrics,
    }
}

/// Flies both experiments: the opposite flight once per controller, the random one
/// `random_runs` times per controller on paired encounters (seeded by `seed`). `None` if
/// the simulator has no policy for MCVI.
pub fn run(sim: &Simulator, seed: u64, random_runs: u64) -> Option<Paper> {
    let opposite: Vec<Flight> = CONTROLLERS
        .iter()
        .map(|c| sim.encounter(Scenario::Opposite, seed, 0, *c, true))
        .collect::<Option<_>>()?;
    let random: Vec<Vec<Metrics>> = CONTROLLERS
        .iter()
        .map(|c| {
            (0..random_runs)
                .map(|i| {
                    sim.encounter(Scenario::Random, seed, i, *c, false)
                        .map(|f| f.metrics)
                })
                .collect::<Option<_>>()
        })
        .collect::<Option<_>>()?;
    let experiments = vec![
        Experiment {
            name: "opposite",
            table: "Table 2",
            controllers: CONTROLLERS
                .iter()
                .zip(&opposite)
                .enumerate()
                .map(|(col, (c, f))| summarise(*c, col, &[f.metrics], &TABLE_2, None))
                .collect(),
        },
        Experiment {
            name: "random",
            table: "Table 3",
            controllers: CONTROLLERS
                .iter()
                .zip(&random)
                .enumerate()
                .map(|(col, (c, r))| summarise(*c, col, r, &TABLE_3_MEAN, Some(&TABLE_3_MEDIAN)))
                .collect(),
        },
    ];
    Some(Paper {
        report: PaperReport {
            vehicle: sim.vehicle.name(),
            seed,
            experiments,
        },
        opposite,
        random,
    })
}

fn cell(v: f64) -> String {
    format!("{v:.2}")
}

impl Paper {
    /// The tables, ours beside the paper's.
    pub fn markdown(&self) -> String {
        let r = &self.report;
        let mut out = format!(
            "# The paper's experiments, reproduced\n\nVehicle model: **{}**; seed {}. \
             Generated by `px4-cas sim paper`.\n",
            r.vehicle, r.seed
        );
        for e in &r.experiments {
            let runs = e.controllers.first().map_or(0, |c| c.runs);
            let _ = writeln!(
                out,
                "\n## {} flight ({}, {} run{})\n",
                e.name,
                e.table,
                runs,
                if runs == 1 { "" } else { "s" }
            );
            let random = runs > 1;
            let mut header = String::from("| metric |");
            let mut rule = String::from("|---|");
            for c in &e.controllers {
                if random {
                    let _ = write!(
                        header,
                        " {0} mean | paper | {0} median | paper |",
                        c.controller
                    );
                    rule.push_str("---:|---:|---:|---:|");
                } else {
                    let _ = write!(header, " {} | paper |", c.controller);
                    rule.push_str("---:|---:|");
                }
            }
            let _ = writeln!(out, "{header}\n{rule}");
            for (i, name) in METRICS.iter().enumerate() {
                let mut row = format!("| {name} |");
                for c in &e.controllers {
                    let m = &c.metrics[i];
                    let _ = write!(row, " {} | {} |", cell(m.mean), cell(m.paper_mean));
                    if let (true, Some(pm)) = (random, m.paper_median) {
                        let _ = write!(row, " {} | {} |", cell(m.median), cell(pm));
                    }
                }
                let _ = writeln!(out, "{row}");
            }
            let mut row = String::from("| NMAC (min distance ≤ NMAC radius) |");
            for c in &e.controllers {
                let _ = write!(row, " {} of {} | 0 |", c.nmac, c.runs);
                if random {
                    row.push_str(" | |");
                }
            }
            let _ = writeln!(out, "{row}");
            let mut row = String::from("| reached the destination |");
            for c in &e.controllers {
                let _ = write!(row, " {} of {} | |", c.completed, c.runs);
                if random {
                    row.push_str(" | |");
                }
            }
            let _ = writeln!(out, "{row}");
        }
        out
    }

    /// One row per flight.
    pub fn csv(&self) -> String {
        let mut out = String::from(
            "experiment,controller,run,actNum,minDis,maxDvtDis,incFltDis,nmac,time_s\n",
        );
        let rows = CONTROLLERS
            .iter()
            .zip(&self.opposite)
            .map(|(c, f)| ("opposite", *c, 0, f.metrics))
            .chain(CONTROLLERS.iter().zip(&self.random).flat_map(|(c, runs)| {
                runs.iter()
                    .enumerate()
                    .map(move |(i, m)| ("random", *c, i, *m))
            }));
        for (e, c, i, m) in rows {
            let _ = writeln!(
                out,
                "{e},{},{i},{},{:.4},{:.4},{:.4},{},{}",
                c.name(),
                m.act_num,
                m.min_dis_m,
                m.max_dvt_dis_m,
                m.inc_flt_dis_m,
                m.nmac,
                m.time_s.map_or(String::new(), |t| format!("{t:.2}"))
            );
        }
        out
    }

    /// Fig. 4: the opposite flight's trajectories.
    pub fn opposite_svg(&self, destination: (f64, f64)) -> String {
        let mut series = vec![Series {
            label: "mission".into(),
            color: svg::GREEN,
            style: Style::Dashed,
            points: vec![(0.0, 0.0), destination],
        }];
        for (c, f) in CONTROLLERS.iter().zip(&self.opposite) {
            let Some(t) = &f.trace else { continue };
            series.push(Series {
                label: c.name().into(),
                color: if *c == ControllerKind::Mcvi {
                    svg::BLUE
                } else {
                    svg::ORANGE
                },
                style: Style::Line,
                points: t.own.clone(),
            });
        }
        if let Some(t) = self.opposite.first().and_then(|f| f.trace.as_ref()) {
            for track in &t.intruders {
                series.push(Series {
                    label: "intruder".into(),
                    color: svg::GREY,
                    style: Style::Dashed,
                    points: track.clone(),
                });
            }
        }
        Plot {
            title: format!(
                "Opposite flight ({} vehicle): own paths and the intruder",
                self.report.vehicle
            ),
            x_label: "East, m".into(),
            y_label: "North, m".into(),
            equal_aspect: true,
            margin: 2.0,
            series,
        }
        .render()
    }

    /// The random experiment's per-metric distributions, the paper's means as diamonds.
    pub fn distributions_svg(&self) -> String {
        let panels: Vec<Panel> = METRICS
            .iter()
            .enumerate()
            .map(|(i, name)| Panel {
                title: format!("{name}{}", if i == 0 { "" } else { ", m" }),
                groups: CONTROLLERS
                    .iter()
                    .zip(&self.random)
                    .enumerate()
                    .map(|(col, (c, runs))| {
                        (
                            c.name().to_string(),
                            if *c == ControllerKind::Mcvi {
                                svg::BLUE
                            } else {
                                svg::ORANGE
                            },
                            runs.iter().map(|m| metric(m, i)).collect(),
                            Some(TABLE_3_MEAN[i][col]),
                        )
                    })
                    .collect(),
            })
            .collect();
        svg::distributions(
            &format!(
                "Random interfering flight ({} vehicle, {} paired runs): ◇ = paper's mean",
                self.report.vehicle,
                self.random.first().map_or(0, Vec::len)
            ),
            &panels,
        )
    }
}
