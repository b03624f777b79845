//! `px4-cas sim {paper|campaign|merge|sweep|trace}`: the encounter simulator's reports.
//!
//! Results go to stdout as JSON with `--json` and to files under `--out`; tables for
//! people, and progress, go to stderr. A campaign is flown in memory, as one shard of a
//! cluster job (`--shard`, a part file in `--out`), or in parts on this machine that a
//! killed run resumes from (`--out` alone); `merge` combines parts.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{ensure, Context, Result};
use clap::{Args as ClapArgs, Subcommand};
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::encounter::EncounterModel;
use px4_cas::sim::campaign::{self, CampaignId, CampaignReport, CampaignSpec, Tally};
use px4_cas::sim::flight::{ControllerKind, Simulator, VehicleModel};
use px4_cas::sim::scenario::Scenario;
use px4_cas::sim::shard::{self, Part, Shard};
use px4_cas::sim::{paper, sweep, trace};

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
    /// Fly a policy solved for another model in this model's world (its dynamics, NMAC,
    /// release and scenarios; the policy keeps its own sensor): e.g. a plane policy judged
    /// by a 3-D model's NMAC cylinder. Without it such a policy is refused.
    #[arg(long = "across-models")]
    across_models: bool,
}

/// Which encounters, flown by what: a campaign's identity without its size.
#[derive(ClapArgs)]
pub struct Flown {
    /// opposite, random, head-on, crossing, overtaking, circling, intercepting,
    /// two-intruders, fast-crossing, overtaken, three-intruders; 3-D: altitude-offset,
    /// climbing-through, pursuing-3d.
    #[arg(long)]
    scenario: Scenario,
    /// unequipped, rule-based or mcvi.
    #[arg(long)]
    controller: ControllerKind,
    #[arg(long, default_value_t = 2026)]
    seed: u64,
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
        #[command(flatten)]
        flown: Flown,
        /// Number of encounters.
        #[arg(long)]
        encounters: u64,
        /// Fly one shard only: I/N flies encounters I, I+N, I+2N, …; auto/N takes I from
        /// SLURM_ARRAY_TASK_ID (Slurm array job) or JOB_COMPLETION_INDEX (Kubernetes indexed
        /// Job). Its part file goes to --out; `sim merge` combines the N parts.
        #[arg(long)]
        shard: Option<String>,
        /// Directory for part files. With --shard: that shard's part. Without: the whole
        /// campaign, flown in --parts parts, each written as it finishes; run again after a
        /// kill, it resumes from the parts already there. The report goes to campaign.json.
        #[arg(long)]
        out: Option<PathBuf>,
        /// With --out and no --shard: how many parts to fly the campaign in.
        #[arg(long)]
        parts: Option<u64>,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Merges the parts of a campaign (part files, or directories of them) into its report,
    /// identical to the single run's; refuses parts of different campaigns or splits, and a
    /// missing, repeated or damaged part.
    Merge {
        /// Part files, or directories holding part-*.json files.
        #[arg(required = true)]
        parts: Vec<PathBuf>,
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
    /// One encounter of a campaign, decision by decision (observation, command, policy node,
    /// every aircraft's position), flown on the campaign's own streams: why encounter N of a
    /// campaign ended as it did.
    Trace {
        #[command(flatten)]
        setup: Setup,
        #[command(flatten)]
        flown: Flown,
        /// The encounter, numbered from 0 as `sim campaign` flies them.
        #[arg(long, default_value_t = 0)]
        encounter: u64,
        /// Trace the first encounter from --encounter on that ends in an NMAC.
        #[arg(long = "first-nmac")]
        first_nmac: bool,
        /// With --first-nmac: how many encounters to search.
        #[arg(long, default_value_t = 100_000)]
        search: u64,
        /// Print the trace as JSON on stdout.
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
            flown,
            encounters,
            shard,
            out,
            parts,
            json,
        } => run_campaign(
            &setup,
            &CampaignSpec {
                scenario: flown.scenario,
                controller: flown.controller,
                encounters,
                seed: flown.seed,
            },
            &Split { shard, out, parts },
            json,
        ),
        Command::Merge { parts, json } => run_merge(&parts, json),
        Command::Sweep {
            setup,
            encounters,
            step_deg,
            seed,
            out,
            json,
        } => run_sweep(&setup, encounters, step_deg, seed, &out, json),
        Command::Trace {
            setup,
            flown,
            encounter,
            first_nmac,
            search,
            json,
        } => {
            let Flown {
                scenario,
                controller,
                seed,
            } = flown;
            let sim = setup.simulator(controller == ControllerKind::Mcvi)?;
            let index = if first_nmac {
                trace::first_nmac(&sim, scenario, seed, encounter, search, controller)
                    .with_context(|| {
                        format!(
                            "no NMAC in encounters {encounter}–{} of {} with {controller:?}: \
                             raise --search or start elsewhere with --encounter",
                            encounter.saturating_add(search).saturating_sub(1),
                            scenario.name()
                        )
                    })?
            } else {
                encounter
            };
            let t = trace::trace(&sim, scenario, seed, index, controller)
                .context("the MCVI controller needs a policy")?;
            eprint!("{}", trace_table(&t));
            if json {
                super::print_json(&serde_json::to_value(&t)?)?;
            }
            Ok(())
        }
    }
}

/// The trace as a table for people.
fn trace_table(t: &trace::EncounterTrace) -> String {
    let mut out = format!(
        "{} encounter {} (seed {}): NMAC {}, minDis {:.2} m, engagements {}, time {}\n\
         | t (s) | observation | command | node | own x, y, z (m) | intruders x, y, z (m) |\n\
         |---:|---|---|---:|---|---|\n",
        t.scenario,
        t.encounter,
        t.seed,
        if t.metrics.nmac { "yes" } else { "no" },
        t.metrics.min_dis_m,
        t.metrics.engagements,
        t.metrics
            .time_s
            .map_or("— (not arrived)".into(), |s| format!("{s:.1} s")),
    );
    let xyz = |p: &[f64; 3]| format!("{:.2}, {:.2}, {:.2}", p[0], p[1], p[2]);
    for d in &t.decisions {
        let intruders: Vec<String> = d.intruders_m.iter().map(xyz).collect();
        out.push_str(&format!(
            "| {:.0} | {} | {} | {} | {} | {} |\n",
            d.t_s,
            d.observation,
            d.command,
            d.node.map_or("—".into(), |n| n.to_string()),
            xyz(&d.own_m),
            intruders.join("; ")
        ));
    }
    out
}

impl Setup {
    /// The simulator, with the policy loaded (and checked against the model) if `mcvi`.
    fn simulator(&self, mcvi: bool) -> Result<Simulator> {
        super::set_threads(self.threads)?;
        let params = super::model_params(self.model.as_deref())?;
        let model = EncounterModel::new(params.clone())
            .map_err(|e| anyhow::anyhow!("the model is invalid: {e}"))?;
        let sim = super::sim_params(self.sim.as_deref(), params.dynamics.decision_period_s)?;
        let policy = match (mcvi, &self.policy) {
            (false, _) => None,
            (true, None) => Some(super::load_policy(None, &params, self.model.as_deref())?),
            (true, Some(path)) => {
                let policy = EncounterPolicy::load(path)?;
                if !self.across_models {
                    let label = super::model_label(self.model.as_deref());
                    policy.check_model(&params, &label).map_err(|e| {
                        anyhow::anyhow!(
                            "{}: {e}; to fly it in this model's world anyway, pass --across-models",
                            path.display()
                        )
                    })?;
                }
                Some(policy)
            }
        }
        .map(Arc::new);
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

/// How a campaign is split: `--shard`, `--out`, `--parts`.
struct Split {
    shard: Option<String>,
    out: Option<PathBuf>,
    parts: Option<u64>,
}

/// Parts a campaign with `--out` and no `--parts` is flown in.
const DEFAULT_PARTS: u64 = 16;

fn run_campaign(setup: &Setup, spec: &CampaignSpec, split: &Split, json: bool) -> Result<()> {
    ensure!(
        spec.encounters >= 1,
        "--encounters must be at least 1; got {}",
        spec.encounters
    );
    ensure!(
        split.parts.is_none() || (split.out.is_some() && split.shard.is_none()),
        "--parts splits a campaign flown on this machine into part files: it needs --out DIR and no --shard"
    );
    let shard = split
        .shard
        .as_deref()
        .map(|s| Shard::parse(s, &|name| std::env::var(name).ok()))
        .transpose()
        .map_err(anyhow::Error::msg)?;
    if shard.is_some() {
        ensure!(
            split.out.is_some(),
            "--shard needs --out DIR: the shard's part file goes there, for `sim merge`"
        );
    }
    let sim = setup.simulator(spec.controller == ControllerKind::Mcvi)?;
    let id = CampaignId::new(&sim, spec);
    let started = Instant::now();
    let (tally, mut extra) = match (&split.out, shard) {
        (None, _) => {
            let bar = super::progress_bar(spec.encounters, "encounters");
            let tally = campaign::run(&sim, spec, Shard::WHOLE, &|n| bar.inc(n))
                .context("no policy for MCVI")?;
            bar.finish_and_clear();
            (tally, serde_json::json!({ "flown": spec.encounters }))
        }
        (Some(dir), Some(shard)) => {
            shard.check(spec.encounters).map_err(anyhow::Error::msg)?;
            create_dir(dir)?;
            let n = shard.encounters(spec.encounters);
            let bar = super::progress_bar(n, "encounters");
            let tally =
                campaign::run(&sim, spec, shard, &|n| bar.inc(n)).context("no policy for MCVI")?;
            bar.finish_and_clear();
            let path = Part::write(dir, &id, shard, &tally).map_err(anyhow::Error::msg)?;
            eprintln!("wrote {shard} to {}", path.display());
            let extra = serde_json::json!({
                "flown": n,
                "shard": shard,
                "part": path.display().to_string(),
                "campaign_encounters": spec.encounters,
            });
            (tally, extra)
        }
        (Some(dir), None) => fly_in_parts(&sim, spec, &id, dir, split.parts)?,
    };
    let seconds = started.elapsed().as_secs_f64();
    let flown = extra["flown"].as_u64().unwrap_or(0);
    eprintln!(
        "flew {flown} encounters in {seconds:.2} s ({:.0}/s)",
        flown as f64 / seconds
    );
    let report = CampaignReport::of(&id, &tally);
    if let Some(dir) = split.out.as_ref().filter(|_| shard.is_none()) {
        let text = serde_json::to_string_pretty(&report)?;
        let path = write(dir, "campaign.json", &text)?;
        eprintln!("wrote the report to {}", path.display());
    }
    extra["seconds"] = seconds.into();
    extra["encounters_per_s"] = (flown as f64 / seconds).into();
    if let Some(mib) = super::peak_rss_mib() {
        extra["peak_rss_mib"] = mib.into();
    }
    print_report(&report, extra, json)
}

/// Flies the whole campaign on this machine in `parts` parts (default [`DEFAULT_PARTS`], at
/// most one per encounter) written to `dir` as each finishes; parts already there (from a
/// run that was killed) are checked and reused instead of flown again.
fn fly_in_parts(
    sim: &Simulator,
    spec: &CampaignSpec,
    id: &CampaignId,
    dir: &Path,
    parts: Option<u64>,
) -> Result<(Tally, serde_json::Value)> {
    let count = parts.unwrap_or(DEFAULT_PARTS.min(spec.encounters));
    ensure!(count >= 1, "--parts must be at least 1; got {count}");
    Shard { index: 0, count }
        .check(spec.encounters)
        .map_err(|e| anyhow::anyhow!("--parts {count}: {e}"))?;
    create_dir(dir)?;
    let bar = super::progress_bar(spec.encounters, "encounters");
    let (mut done, mut resumed, mut flown) = (Vec::new(), 0u64, 0u64);
    for index in 0..count {
        let shard = Shard { index, count };
        let path = dir.join(shard.file_name());
        let part = if path.exists() {
            let part = Part::read(&path).map_err(|e| {
                anyhow::anyhow!(
                    "{e}\n(resuming the campaign in {}: delete the file to fly its shard again)",
                    dir.display()
                )
            })?;
            let differ = shard::differences(&part.campaign, id);
            ensure!(
                differ.is_empty(),
                "{} is a part of another campaign (the part's vs this run's: {}): use another --out, or delete the directory's parts",
                path.display(),
                differ.join(", ")
            );
            resumed += 1;
            bar.inc(part.tally.encounters);
            part
        } else {
            let tally =
                campaign::run(sim, spec, shard, &|n| bar.inc(n)).context("no policy for MCVI")?;
            Part::write(dir, id, shard, &tally).map_err(anyhow::Error::msg)?;
            flown += tally.encounters;
            Part {
                path,
                campaign: id.clone(),
                shard,
                tally,
            }
        };
        done.push(part);
    }
    bar.finish_and_clear();
    if resumed > 0 {
        eprintln!(
            "resumed {resumed} of {count} parts already in {}",
            dir.display()
        );
    }
    let (_, tally) = shard::merge(&done).map_err(anyhow::Error::msg)?;
    Ok((
        tally,
        serde_json::json!({ "flown": flown, "parts": count, "resumed_parts": resumed }),
    ))
}

fn run_merge(paths: &[PathBuf], json: bool) -> Result<()> {
    let mut files = Vec::new();
    for path in paths {
        if path.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("reading {}", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("part-") && n.ends_with(".json"))
                })
                .collect();
            ensure!(
                !found.is_empty(),
                "{} holds no part-*.json files (written by `sim campaign --shard I/N --out DIR`)",
                path.display()
            );
            found.sort();
            files.extend(found);
        } else {
            files.push(path.clone());
        }
    }
    let parts: Vec<Part> = files
        .iter()
        .map(|p| Part::read(p))
        .collect::<Result<_, _>>()
        .map_err(anyhow::Error::msg)?;
    let (id, tally) = shard::merge(&parts).map_err(anyhow::Error::msg)?;
    eprintln!(
        "merged {} parts of {}",
        parts.len(),
        parts[0].path.display()
    );
    let report = CampaignReport::of(&id, &tally);
    print_report(&report, serde_json::json!({ "parts": parts.len() }), json)
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

/// The report for people on stderr and, with `--json`, as JSON on stdout with `extra`'s
/// members (how it was flown) beside the report's.
fn print_report(report: &CampaignReport, extra: serde_json::Value, json: bool) -> Result<()> {
    let p = &report.nmac;
    let u = &report.unequipped_nmac;
    let m = &report.metrics;
    eprintln!(
        "{} × {} ({} vehicle), seed {}: {} encounters",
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
        "  completion {:.4}; mean/median/p95: actNum {:.2}/{:.2}/{:.2}, engagements {:.2}/{:.2}/{:.2}, minDis {:.2}/{:.2}/{:.2} m, maxDvtDis {:.2}/{:.2}/{:.2} m, incFltDis {:.2}/{:.2}/{:.2} m, altChange {:.2}/{:.2}/{:.2} m, time {:.1}/{:.1}/{:.1} s",
        report.completion.rate,
        m.act_num.mean, m.act_num.median, m.act_num.p95,
        m.engagements.mean, m.engagements.median, m.engagements.p95,
        m.min_dis_m.mean, m.min_dis_m.median, m.min_dis_m.p95,
        m.max_dvt_dis_m.mean, m.max_dvt_dis_m.median, m.max_dvt_dis_m.p95,
        m.inc_flt_dis_m.mean, m.inc_flt_dis_m.median, m.inc_flt_dis_m.p95,
        m.altitude_change_m.mean, m.altitude_change_m.median, m.altitude_change_m.p95,
        m.time_s.mean, m.time_s.median, m.time_s.p95,
    );
    if json {
        let mut value = serde_json::to_value(report)?;
        if let (Some(v), Some(extra)) = (value.as_object_mut(), extra.as_object()) {
            v.extend(extra.clone());
        }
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
