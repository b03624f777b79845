//! `px4-cas analyze LOG`: the paper's metrics, a timeline of mode changes and an SVG of the
//! flight from a flight recorder log (`bench::analysis`, the simulator's metric code).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use px4_cas::bench::analysis::{analyze, Analysis};

#[derive(clap::Args)]
pub struct Args {
    /// A flight recorder log (JSON lines, `[recorder] path` of the daemon's configuration).
    log: PathBuf,
    /// Model file for the mission and the NMAC radius (default: the shipped
    /// config/model.toml; config/model-flight.toml has the same geometry).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Where to write the SVG of the flight (default: LOG with the extension .svg).
    #[arg(long)]
    svg: Option<PathBuf>,
    /// Print the analysis as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Prints the metrics and the timeline on stderr.
pub fn print_human(a: &Analysis, svg: &Path) {
    let m = &a.metrics;
    eprintln!(
        "actNum {}  minDis {:.2} m  maxDvtDis {:.2} m  incFltDis {:.2} m  NMAC {}  \
         destination {}",
        m.act_num,
        m.min_dis_m,
        m.max_dvt_dis_m,
        m.inc_flt_dis_m,
        if m.nmac { "YES" } else { "no" },
        match m.time_s {
            Some(t) => format!("reached {t:.0} s after the mission started"),
            None => "NOT reached".into(),
        }
    );
    for e in &a.timeline {
        eprintln!("  {:7.2} s  {:<8} {}", e.t_s, e.what, e.value);
    }
    if let Some(l) = &a.tick_late {
        eprintln!(
            "decision ticks late after their schedule: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms \
             ({} ticks)",
            l.p50_s * 1e3,
            l.p99_s * 1e3,
            l.max_s * 1e3,
            l.ticks
        );
    }
    if let Some(r) = &a.rejected {
        eprintln!(
            "ADS-B refused: {} out of range, {} jumps, {} table full, {} without coordinates, \
             {} before an origin; {} tracks first seen close (held)",
            r.out_of_range,
            r.jump,
            r.table_full,
            r.no_coordinates,
            r.no_origin,
            r.first_sight_close
        );
    }
    if let Some(why) = &a.truncated {
        eprintln!("warning: {why}");
    }
    eprintln!("{} lines analysed; plot: {}", a.lines, svg.display());
}

/// Analyses `log` and writes its SVG to `svg`.
pub fn analyze_file(log: &Path, model: Option<&Path>, svg: &Path) -> Result<Analysis> {
    let params = super::model_params(model)?;
    let bytes = std::fs::read(log).with_context(|| format!("reading {}", log.display()))?;
    let text = String::from_utf8_lossy(&bytes);
    let analysis =
        analyze(&text, &params).map_err(|e| anyhow::anyhow!("{}: {e}", log.display()))?;
    let title = format!("Flight recorded in {}", log.display());
    std::fs::write(svg, analysis.plot(&title))
        .with_context(|| format!("writing {}", svg.display()))?;
    Ok(analysis)
}

pub fn run(args: Args) -> Result<()> {
    let svg = args
        .svg
        .clone()
        .unwrap_or_else(|| args.log.with_extension("svg"));
    let analysis = analyze_file(&args.log, args.model.as_deref(), &svg)?;
    print_human(&analysis, &svg);
    if args.json {
        let mut value = serde_json::to_value(&analysis)?;
        value["svg"] = svg.display().to_string().into();
        super::print_json(&value)?;
    }
    Ok(())
}
