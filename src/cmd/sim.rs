//! `px4-cas sim {paper|campaign|sweep}`: the encounter simulator's reports.
//!
//! Results go to stdout as JSON with `--json` and to files under `--out`; tables for
//! people, and progress, go to stderr.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{ensure, Context, Result};
use clap::{Args as ClapArgs, Subcommand};
use px4_cas::encounter::EncounterModel;
use px4_cas::sim::campaign::{self, CampaignSpec};
use px4_cas::sim::flight::{ControllerKind, Simulator, VehicleModel};
use px4_cas::sim::scenario::Scenario;
use px4_cas::sim::{paper, sweep};

/// What every simulation needs: the model, the simulator's parameters, the vehicle model
/// and (for MCVI) the policy.
#[derive(ClapArgs)]
pub struct Setup {
    /// Policy file for the MCVI controller (default: the shipped policies/default.json,
    /// embedded in the binary).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Model file (default: the shipped config/model.toml); the policy must match it.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Simulator parameters (default: the shipped config/sim.toml).
    #[arg(long)]
    sim: Option<PathBuf>,
    /// ideal (the paper's discrete step) or multicopter (PX4-like point mass).
    #[arg(long, default_value = "ideal")]
    vehicle: VehicleModel,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Subcommand)]
pub enum Command {
    /// The paper's two experiments (§4.2, §4.3) beside Tables 2 and 3, with plots.
    Paper {
        #[command(flatten)]
        setup: Setup,
        /// Seed of the random experiment's paired runs.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Runs of the random experiment (the paper's 50).
        #[arg(long, default_value_t = 50)]
        runs: u64,
        /// Directory for paper.md, paper.csv, paper.json, opposite.svg, random.svg.
        #[arg(long, default_value = "sim-out/paper")]
        out: PathBuf,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Many paired encounters of one scenario: NMAC probability, risk ratio, metrics.
    Campaign {
        #[command(flatten)]
        setup: Setup,
        /// opposite, random, head-on, crossing, overtaking, circling, intercepting,
        /// two-intruders.
        #[arg(long)]
        scenario: Scenario,
        /// unequipped, rule-based or mcvi.
        #[arg(long)]
        controller: ControllerKind,
        /// Number of encounters.
        #[arg(long)]
        encounters: u64,
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// NMAC rate against crossing angle (0°–180°) for every controller.
    Sweep {
        #[command(flatten)]
        setup: Setup,
        /// Encounters per angle and controller.
        #[arg(long, default_value_t = 10_000)]
        encounters: u64,
        /// Angle step, degrees.
        #[arg(long, default_value_t = 15.0)]
        step_deg: f64,
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// Directory for sweep.md, sweep.json and sweep.svg.
        #[arg(long, default_value = "sim-out/sweep")]
        out: PathBuf,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Paper {
            setup,
            seed,
            runs,
            out,
            json,
        } => run_paper(&setup, seed, runs, &out, json),
        Command::Campaign {
            setup,
            scenario,
            controller,
            encounters,
            seed,
            json,
        } => run_campaign(
            &setup,
            &CampaignSpec {
                scenario,
                controller,
                encounters,
                seed,
            },
            json,
        ),
        Command::Sweep {
            setup,
            encounters,
            step_deg,
            seed,
            out,
            json,
        } => run_sweep(&setup, encounters, step_deg, seed, &out, json),
    }
}

impl Setup {
    /// The simulator, with the policy loaded (and checked against the model) if `mcvi`.
    fn simulator(&self, mcvi: bool) -> Result<Simulator> {
        super::set_threads(self.threads)?;
        let params = super::model_params(self.model.as_deref())?;
        let model = EncounterModel::new(params.clone())
            .map_err(|e| anyhow::anyhow!("the model is invalid: {e}"))?;
        let sim = super::sim_params(self.sim.as_deref(), params.dynamics.decision_period_s)?;
        let policy = if mcvi {
            Some(Arc::new(super::load_policy(
                self.policy.as_deref(),
                &params,
                self.model.as_deref(),
            )?))
        } else {
            None
        };
        Ok(Simulator::new(model, sim, self.vehicle, policy))
    }
}

fn write(dir: &Path, name: &str, text: &str) -> Result<PathBuf> {
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

fn run_paper(setup: &Setup, seed: u64, runs: u64, out: &Path, json: bool) -> Result<()> {
    ensure!(
        runs >= 1,
        "--runs must be at least 1 (the paper flew 50); got {runs}"
    );
    let sim = setup.simulator(true)?;
    let paper = paper::run(&sim, seed, runs).context("the MCVI controller needs a policy")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let markdown = paper.markdown();
    let report = serde_json::to_value(&paper.report)?;
    write(out, "paper.md", &markdown)?;
    write(out, "paper.csv", &paper.csv())?;
    write(out, "paper.json", &serde_json::to_string_pretty(&report)?)?;
    write(
        out,
        "opposite.svg",
        &paper.opposite_svg(sim.model.destination()),
    )?;
    write(out, "random.svg", &paper.distributions_svg())?;
    eprint!("{markdown}");
    eprintln!(
        "\nwrote paper.md, paper.csv, paper.json, opposite.svg, random.svg to {}",
        out.display()
    );
    if json {
        super::print_json(&report)?;
    }
    Ok(())
}

fn run_campaign(setup: &Setup, spec: &CampaignSpec, json: bool) -> Result<()> {
    ensure!(
        spec.encounters >= 1,
        "--encounters must be at least 1; got {}",
        spec.encounters
    );
    let sim = setup.simulator(spec.controller == ControllerKind::Mcvi)?;
    let bar = super::progress_bar(spec.encounters, "encounters");
    let started = Instant::now();
    let report = campaign::run(&sim, spec, &|n| bar.inc(n)).context("no policy for MCVI")?;
    let seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let rate = spec.encounters as f64 / seconds;
    let p = &report.nmac;
    let u = &report.unequipped_nmac;
    let m = &report.metrics;
    eprintln!(
        "{} × {} ({} vehicle), seed {}: {} encounters in {seconds:.2} s ({rate:.0}/s)",
        report.scenario, report.controller, report.vehicle, report.seed, report.encounters
    );
    eprintln!(
        "  NMAC {:.5} [{:.5}, {:.5}] ({} of {}); unequipped {:.5} [{:.5}, {:.5}]",
        p.rate, p.ci95[0], p.ci95[1], p.count, p.trials, u.rate, u.ci95[0], u.ci95[1]
    );
    match (report.risk_ratio.value, report.risk_ratio.ci95) {
        (Some(v), Some([lo, hi])) => eprintln!("  risk ratio {v:.3} [{lo:.3}, {hi:.3}]"),
        (Some(v), None) => eprintln!("  risk ratio {v:.3}"),
        _ => eprintln!("  risk ratio undefined (no NMAC without avoidance)"),
    }
    eprintln!(
        "  completion {:.4}; mean/median/p95: actNum {:.2}/{:.2}/{:.2}, minDis {:.2}/{:.2}/{:.2} m, maxDvtDis {:.2}/{:.2}/{:.2} m, incFltDis {:.2}/{:.2}/{:.2} m",
        report.completion.rate,
        m.act_num.mean, m.act_num.median, m.act_num.p95,
        m.min_dis_m.mean, m.min_dis_m.median, m.min_dis_m.p95,
        m.max_dvt_dis_m.mean, m.max_dvt_dis_m.median, m.max_dvt_dis_m.p95,
        m.inc_flt_dis_m.mean, m.inc_flt_dis_m.median, m.inc_flt_dis_m.p95,
    );
    if json {
        let mut value = serde_json::to_value(&report)?;
        value["seconds"] = seconds.into();
        value["encounters_per_s"] = rate.into();
        super::print_json(&value)?;
    }
    Ok(())
}

fn run_sweep(
    setup: &Setup,
    encounters: u64,
    step_deg: f64,
    seed: u64,
    out: &Path,
    json: bool,
) -> Result<()> {
    ensure!(
        encounters >= 1,
        "--encounters must be at least 1; got {encounters}"
    );
    ensure!(
        step_deg.is_finite() && step_deg > 0.0 && step_deg <= 180.0,
        "--step-deg must be in (0, 180] degrees; got {step_deg}"
    );
    let sim = setup.simulator(true)?;
    let steps = (180.0 / step_deg).floor() as u64;
    let angles: Vec<f64> = (0..=steps).map(|i| i as f64 * step_deg).collect();
    let bar = super::progress_bar(
        encounters * angles.len() as u64 * ControllerKind::ALL.len() as u64,
        "flights",
    );
    let report = sweep::run(
        &sim,
        &angles,
        &ControllerKind::ALL,
        encounters,
        seed,
        &|n| bar.inc(n),
    )
    .context("no policy for MCVI")?;
    bar.finish_and_clear();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let markdown = report.markdown();
    let value = serde_json::to_value(&report)?;
    write(out, "sweep.md", &markdown)?;
    write(out, "sweep.json", &serde_json::to_string_pretty(&value)?)?;
    write(out, "sweep.svg", &report.svg())?;
    eprint!("{markdown}");
    eprintln!("wrote sweep.md, sweep.json, sweep.svg to {}", out.display());
    if json {
        super::print_json(&value)?;
    }
    Ok(())
}
