//! `px4-cas analyze LOG`: the paper's metrics, a timeline of mode changes and an SVG of the
//! flight, from the daemon's flight recorder log (`bench::analysis`, the simulator's metric
//! code) or from PX4's own flight log, a ULog (`bench::ulog_analysis`). The file's first bytes
//! say which: the ULog magic, or JSON; either may be xz-compressed (decompressed in memory).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use px4_cas::bench::analysis::{analyze, Analysis};
use px4_cas::bench::ulog;
use px4_cas::bench::ulog_analysis::{analyze_ulog, UlogAnalysis};
use px4_cas::encounter::params::ModelParams;
use px4_cas::sim::metrics::Metrics;

#[derive(clap::Args)]
pub struct Args {
    /// A flight recorder log (JSON lines, `[recorder] path` of the daemon's configuration),
    /// or PX4's flight log (ULog, `.ulg`); either may be xz-compressed (`.xz`).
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

/// What `analyze` reads, in words, for the errors.
const EXPECTED: &str = "expected PX4's flight log (ULog, .ulg, optionally .xz-compressed) or a \
                        px4-cas flight recorder log (JSON lines)";

/// The xz container's magic bytes.
const XZ_MAGIC: [u8; 6] = [0xFD, b'7', b'z', b'X', b'Z', 0x00];

/// What a log file holds.
enum Log {
    Ulog(Vec<u8>),
    Recorder(String),
}

/// Reads `path`, decompresses it if it is xz, and tells a ULog from a recorder log by the
/// first bytes; anything else is an error naming the file and what was expected.
fn load(path: &Path) -> Result<Log> {
    let mut bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.starts_with(&XZ_MAGIC) {
        let mut out = Vec::new();
        lzma_rs::xz_decompress(&mut bytes.as_slice(), &mut out).map_err(|e| {
            anyhow::anyhow!(
                "{}: xz-compressed, but the xz data is truncated or corrupt ({e}); expected a \
                 complete .xz file (xz -t checks one)",
                path.display()
            )
        })?;
        bytes = out;
    }
    if bytes.is_empty() {
        bail!("{}: the file is empty; {EXPECTED}", path.display());
    }
    if ulog::is_ulog(&bytes) {
        return Ok(Log::Ulog(bytes));
    }
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    if first != Some(&b'{') {
        bail!(
            "{}: neither a ULog (it does not start with the ULog magic bytes \"ULog\" 01 12 35) \
             nor JSON lines (its first character is not '{{'); {EXPECTED}",
            path.display()
        );
    }
    Ok(Log::Recorder(String::from_utf8_lossy(&bytes).into_owned()))
}

/// The paper's metrics on one line of stderr, then where the destination stands.
fn print_metrics(m: &Metrics, destination: String) {
    eprintln!(
        "actNum {}  engagements {}  minDis {:.2} m  maxDvtDis {:.2} m  incFltDis {:.2} m  \
         NMAC {}  destination {destination}",
        m.act_num,
        m.engagements,
        m.min_dis_m,
        m.max_dvt_dis_m,
        m.inc_flt_dis_m,
        if m.nmac { "YES" } else { "no" },
    );
}

/// Prints the metrics and the timeline on stderr.
pub fn print_human(a: &Analysis, svg: &Path) {
    let m = &a.metrics;
    print_metrics(
        m,
        match m.time_s {
            Some(t) => format!("reached {t:.0} s after the mission started"),
            None => "NOT reached".into(),
        },
    );
    for e in &a.timeline {
        eprintln!("  {:7.2} s  {:<8} {}", e.t_s, e.what, e.value);
    }
    if let Some(off_m) = a.hand_back_off_altitude_m {
        eprintln!("handed back {off_m:.2} m off the mission's altitude (the worst hand-back)");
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
            "traffic refused (ADS-B and Remote ID): {} out of range, {} jumps, {} table full, \
             {} without coordinates, {} before an origin, {} Remote ID key collisions, {} \
             Basic IDs with the identity map full; {} tracks first seen close (held); {} of \
             our own Remote ID messages (not traffic)",
            r.out_of_range,
            r.jump,
            r.table_full,
            r.no_coordinates,
            r.no_origin,
            r.key_collision,
            r.identities_full,
            r.first_sight_close,
            r.own_remote_id
        );
    }
    if let Some(why) = &a.truncated {
        eprintln!("warning: {why}");
    }
    eprintln!("{} lines analysed; plot: {}", a.lines, svg.display());
}

/// Prints the ULog's metrics, encounters, OFFBOARD spans and timeline on stderr.
pub fn print_ulog_human(a: &UlogAnalysis, svg: &Path) {
    let m = &a.metrics;
    print_metrics(
        m,
        match (m.time_s, a.mission_start_t_s) {
            (Some(t), Some(start)) => {
                format!("reached {t:.1} s after AUTO.MISSION began ({start:.2} s)")
            }
            (Some(t), None) => format!("reached {t:.1} s after the log began"),
            (None, _) => "NOT reached".into(),
        },
    );
    let at = |d: Option<f64>, t: Option<f64>| match (d, t) {
        (Some(d), Some(t)) => format!("{d:.2} m at {t:.2} s"),
        _ => "not measured".into(),
    };
    for e in &a.encounters {
        eprintln!(
            "intruder {} {}: {} reports {:.2}–{:.2} s; closest {} horizontally ({}), {} in 3-D",
            e.icao_hex,
            e.callsign,
            e.reports,
            e.first_report_t_s,
            e.last_report_t_s,
            at(e.closest_m, e.closest_t_s),
            if e.nmac { "NMAC" } else { "no NMAC" },
            at(e.closest_3d_m, e.closest_3d_t_s),
        );
    }
    for s in &a.offboard {
        let tracking = s.tracking.as_ref().map_or_else(
            || "no setpoint position to compare".to_string(),
            |t| {
                format!(
                    "setpoint tracking mean {:.2} m, max {:.2} m at {:.2} s ({} setpoints)",
                    t.mean_m, t.max_m, t.max_t_s, t.setpoints
                )
            },
        );
        eprintln!(
            "OFFBOARD {:.2}–{:.2} s ({:.2} s), entered by {}, left to {} by {}; {} banks; {tracking}",
            s.start_t_s,
            s.end_t_s,
            s.duration_s,
            s.entered_by,
            s.left_to.as_deref().unwrap_or("(log ends)"),
            s.left_by.as_deref().unwrap_or("-"),
            s.banks,
        );
    }
    eprintln!("timeline (PX4 boot seconds):");
    for e in &a.timeline {
        eprintln!("  {:7.2} s  {:<8} {}", e.t_s, e.what, e.value);
    }
    for w in &a.warnings {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "{} data messages analysed ({:.2}–{:.2} s); plot: {}",
        a.messages,
        a.log_start_t_s,
        a.log_end_t_s,
        svg.display()
    );
}

/// Analyses the recorder log `log` for the model `params` and writes its SVG to `svg`.
pub fn analyze_file(log: &Path, params: &ModelParams, svg: &Path) -> Result<Analysis> {
    let bytes = std::fs::read(log).with_context(|| format!("reading {}", log.display()))?;
    analyze_recorder(log, &String::from_utf8_lossy(&bytes), params, svg)
}

fn analyze_recorder(log: &Path, text: &str, params: &ModelParams, svg: &Path) -> Result<Analysis> {
    let analysis = analyze(text, params).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a flight recorder log: {e}; {EXPECTED}",
            log.display()
        )
    })?;
    let title = format!("Flight recorded in {}", log.display());
    std::fs::write(svg, analysis.plot(&title))
        .with_context(|| format!("writing {}", svg.display()))?;
    Ok(analysis)
}

/// Analyses the ULog `bytes` of the file `log` and writes its SVG to `svg`.
pub fn analyze_ulog_file(
    log: &Path,
    bytes: &[u8],
    model: Option<&Path>,
    svg: &Path,
) -> Result<UlogAnalysis> {
    let params = super::model_params(model)?;
    // A parser panic on a broken file comes back as an error: keep its message off stderr.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let topics = ulog::read(bytes);
    std::panic::set_hook(hook);
    let topics = topics.map_err(|e| anyhow::anyhow!("{}: {e}", log.display()))?;
    let analysis =
        analyze_ulog(&topics, &params).map_err(|e| anyhow::anyhow!("{}: {e}", log.display()))?;
    let title = format!("PX4 flight log {}", log.display());
    std::fs::write(svg, analysis.plot(&title))
        .with_context(|| format!("writing {}", svg.display()))?;
    Ok(analysis)
}

pub fn run(args: Args) -> Result<()> {
    let svg = args
        .svg
        .clone()
        .unwrap_or_else(|| args.log.with_extension("svg"));
    let mut value = match load(&args.log)? {
        Log::Ulog(bytes) => {
            let analysis = analyze_ulog_file(&args.log, &bytes, args.model.as_deref(), &svg)?;
            print_ulog_human(&analysis, &svg);
            serde_json::to_value(&analysis)?
        }
        Log::Recorder(text) => {
            let params = super::model_params(args.model.as_deref())?;
            let analysis = analyze_recorder(&args.log, &text, &params, &svg)?;
            print_human(&analysis, &svg);
            let mut value = serde_json::to_value(&analysis)?;
            value["format"] = "recorder".into();
            value
        }
    };
    if args.json {
        value["svg"] = svg.display().to_string().into();
        super::print_json(&value)?;
    }
    Ok(())
}
