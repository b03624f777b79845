//! A flight recorder log read back into the paper's metrics (`px4-cas analyze`, and the
//! demo's verdict), with the simulator's own metric code ([`MetricsAccumulator`]).
//!
//! The log has one line per decision tick (daemon/record.rs): own pose and every track in
//! the paper frame, the action, PX4's mode and the daemon's control state. Own aircraft is
//! sampled at each tick until it reaches the destination, as the simulator samples its
//! flights; each intruder (by ICAO address) is measured over the ticks it was tracked,
//! with the closest approach found between ticks as well as at them. A log that ends in a
//! broken line (a killed daemon, a full disk) is analysed up to the last complete line, and
//! the result says so.
//!
//! For a 3-D model, NMACs are intrusions into its cylinder, judged on the heights the log
//! carries (own `own_up_m`, each track's `up_m`; a track without one is taken to be at our
//! altitude), and altitudes count from the mission's: the altitude of the latest tick at
//! which the daemon was idle, which is what it takes over at and returns to.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::rig::quantile;
use crate::daemon::traffic::Rejections;
use crate::encounter::geometry::Pose;
use crate::encounter::params::ModelParams;
use crate::encounter::EncounterModel;
use crate::sim::metrics::{Metrics, MetricsAccumulator, Point};
use crate::sim::svg::{self, Plot, Series, Style};

/// The fields of a recorder line the analysis reads.
#[derive(Deserialize)]
struct Line {
    t_s: f64,
    mode: Option<String>,
    own: Option<Pose>,
    /// Absent from logs older than the field.
    #[serde(default)]
    own_up_m: Option<f64>,
    tracks: Vec<TrackLine>,
    action: Option<String>,
    control: String,
    watchdog: WatchdogLine,
    /// Absent from logs older than the field.
    #[serde(default)]
    late_s: Option<f64>,
    #[serde(default)]
    rejected: Option<Rejections>,
    #[serde(default)]
    notices: Vec<String>,
}

#[derive(Deserialize)]
struct TrackLine {
    icao: u32,
    x_m: f64,
    y_m: f64,
    up_m: Option<f64>,
}

#[derive(Deserialize)]
struct WatchdogLine {
    tripped: Option<String>,
}

/// One change worth a line in the timeline.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    pub t_s: f64,
    /// "mode" (PX4's), "control" (the daemon's), "watchdog", or "said" (a STATUSTEXT the
    /// daemon sent); from a ULog also "command" (a mode command PX4 received, with its
    /// answer) and "log" (a text PX4 logged).
    pub what: &'static str,
    pub value: String,
}

/// How late the decision ticks ran after their schedule (the recorder's `late_s`), s.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Lateness {
    pub ticks: usize,
    pub p50_s: f64,
    pub p99_s: f64,
    pub max_s: f64,
}

impl Lateness {
    fn of(late_s: &[f64]) -> Option<Lateness> {
        Some(Lateness {
            ticks: late_s.len(),
            p50_s: quantile(late_s, 0.5)?,
            p99_s: quantile(late_s, 0.99)?,
            max_s: quantile(late_s, 1.0)?,
        })
    }
}

/// What a log says about its flight.
#[derive(Clone, Debug, Serialize)]
pub struct Analysis {
    pub metrics: Metrics,
    pub reached: bool,
    /// Complete lines analysed.
    pub lines: usize,
    /// Why the analysis stopped before the end of the file, if it did.
    pub truncated: Option<String>,
    pub timeline: Vec<Event>,
    /// The decision ticks' lateness (None for logs without `late_s`).
    pub tick_late: Option<Lateness>,
    /// ADS-B reports the daemon refused, by reason, at the last line.
    pub rejected: Option<Rejections>,
    /// 3-D: how far off the mission's altitude the vehicle was when the daemon handed back
    /// (the worst hand-back), m; `None` without one or without heights in the log.
    pub hand_back_off_altitude_m: Option<f64>,
    /// Own positions at each tick up to arrival, paper frame.
    #[serde(skip)]
    pub own: Vec<Point>,
    /// Positions where the daemon held control (engaging, avoiding, releasing).
    #[serde(skip)]
    pub controlled: Vec<Point>,
    #[serde(skip)]
    pub intruders: BTreeMap<u32, Vec<Point>>,
}

/// "analysed lines 1–n", or that nothing was.
fn analysed(lines: usize) -> String {
    match lines {
        0 => "nothing analysed".into(),
        n => format!("analysed lines 1–{n}"),
    }
}

/// Analyses the text of a recorder log for the mission and NMAC radius of `params`.
pub fn analyze(text: &str, params: &ModelParams) -> Result<Analysis, String> {
    let model = EncounterModel::new(params.clone()).map_err(|e| e.to_string())?;
    let destination = model.destination();
    let radius_m = params.reward.nmac_radius_m;
    let mut own_metrics = MetricsAccumulator::new((0.0, 0.0), destination, radius_m, &[]);
    let mut intruder_metrics: BTreeMap<u32, MetricsAccumulator> = BTreeMap::new();
    let mut analysis = Analysis {
        metrics: own_metrics.finish(),
        reached: false,
        lines: 0,
        truncated: None,
        timeline: vec![],
        tick_late: None,
        rejected: None,
        hand_back_off_altitude_m: None,
        own: vec![],
        controlled: vec![],
        intruders: BTreeMap::new(),
    };
    let half_height_m = model.nmac_half_height_m();
    let three_d = model.is_3d();
    // The mission's height above the reference point (the latest idle tick's).
    let mut mission_up_m: Option<f64> = None;
    let mut mission_start_s = None;
    let mut late_s = vec![];
    let mut last: (Option<String>, String, Option<String>) = (None, String::new(), None);
    for (index, raw) in text.split_inclusive('\n').enumerate() {
        let number = index + 1;
        let line: Line = match serde_json::from_str(raw.trim_end()) {
            Ok(l) => l,
            Err(e) if !raw.ends_with('\n') => {
                analysis.truncated = Some(format!(
                    "line {number} is incomplete ({e}): the log was cut mid-line; {}",
                    analysed(number - 1)
                ));
                break;
            }
            Err(e) => {
                analysis.truncated = Some(format!(
                    "line {number} is not a recorder line ({e}); {}",
                    analysed(number - 1)
                ));
                break;
            }
        };
        analysis.lines = number;
        late_s.extend(line.late_s);
        analysis.rejected = line.rejected.or(analysis.rejected);
        for (what, before, now) in [
            ("mode", last.0.clone(), line.mode.clone()),
            ("control", Some(last.1.clone()), Some(line.control.clone())),
            ("watchdog", last.2.clone(), line.watchdog.tripped.clone()),
        ] {
            if before != now {
                analysis.timeline.push(Event {
                    t_s: line.t_s,
                    what,
                    value: now.unwrap_or_else(|| "ok".into()),
                });
            }
        }
        analysis
            .timeline
            .extend(line.notices.iter().map(|text| Event {
                t_s: line.t_s,
                what: "said",
                value: text.clone(),
            }));
        let handed_back = line.control == "idle" && !matches!(last.1.as_str(), "" | "idle");
        if let (true, true, Some(up), Some(mission)) =
            (three_d, handed_back, line.own_up_m, mission_up_m)
        {
            let off_m = (up - mission).abs();
            let worst = analysis.hand_back_off_altitude_m.get_or_insert(off_m);
            *worst = worst.max(off_m);
        }
        if line.control == "idle" {
            mission_up_m = line.own_up_m.or(mission_up_m);
        }
        // Altitude above the mission's, m (0 in the plane, or while the log has none).
        let z_of = |up_m: Option<f64>, otherwise_m: f64| match (three_d, up_m, mission_up_m) {
            (true, Some(up), Some(mission)) => up - mission,
            _ => otherwise_m,
        };
        let own_z_m = z_of(line.own_up_m, 0.0);
        last = (
            line.mode.clone(),
            line.control.clone(),
            line.watchdog.tripped,
        );
        if mission_start_s.is_none() && line.mode.as_deref() == Some("AUTO.MISSION") {
            mission_start_s = Some(line.t_s);
        }
        let Some(own) = line.own.filter(|_| !analysis.reached) else {
            continue;
        };
        let here = (own.x_m, own.y_m);
        own_metrics.sample_at_altitudes(here, own_z_m, &[], &[]);
        analysis.own.push(here);
        if line.control != "idle" && line.control != "holdoff" {
            analysis.controlled.push(here);
        }
        // As the simulator counts them: any action but release is the avoidance in charge,
        // any but straight on (and release) a manoeuvre.
        let action = line.action.as_deref();
        own_metrics.control(action.is_some_and(|a| a != "release"));
        if action.is_some_and(|a| a != "release" && a != "straight") {
            own_metrics.bank();
        }
        for t in &line.tracks {
            let at = (t.x_m, t.y_m);
            let z_m = z_of(t.up_m, own_z_m);
            intruder_metrics
                .entry(t.icao)
                .and_modify(|m| m.sample_at_altitudes(here, own_z_m, &[at], &[z_m]))
                .or_insert_with(|| {
                    let m = MetricsAccumulator::new(here, destination, radius_m, &[at]);
                    if three_d {
                        m.in_3d(half_height_m, own_z_m, &[z_m])
                    } else {
                        m
                    }
                });
            analysis.intruders.entry(t.icao).or_default().push(at);
        }
        if model.at_destination(&own, own_z_m) {
            analysis.reached = true;
            own_metrics.arrive(line.t_s - mission_start_s.unwrap_or(0.0));
        }
    }
    if analysis.lines == 0 {
        return Err(analysis
            .truncated
            .unwrap_or_else(|| "the log is empty".into()));
    }
    analysis.tick_late = Lateness::of(&late_s);
    let closest = intruder_metrics
        .values()
        .map(MetricsAccumulator::finish)
        .min_by(|a, b| a.min_dis_m.total_cmp(&b.min_dis_m));
    analysis.metrics = Metrics {
        min_dis_m: closest.map_or(f64::INFINITY, |m| m.min_dis_m),
        nmac: closest.is_some_and(|m| m.nmac),
        ..own_metrics.finish()
    };
    Ok(analysis)
}

impl Analysis {
    /// The flown trajectories: own, each intruder, where the daemon was in control.
    pub fn plot(&self, title: &str) -> String {
        flight_plot(
            title,
            ("own (daemon ticks)", &self.own),
            &self.intruders,
            ("daemon in control", &self.controlled),
        )
    }
}

/// The plot of a flight in the paper frame: own track (`own`: label, points), each
/// intruder's (by ICAO address), and the points of own track under collision avoidance
/// (`controlled`). Shared by the recorder's and the ULog's analyses.
pub fn flight_plot(
    title: &str,
    own: (&str, &[Point]),
    intruders: &BTreeMap<u32, Vec<Point>>,
    controlled: (&str, &[Point]),
) -> String {
    let mut series = vec![Series {
        label: own.0.into(),
        color: svg::BLUE,
        style: Style::LineDots,
        points: own.1.to_vec(),
    }];
    for (icao, track) in intruders {
        series.push(Series {
            label: format!("intruder {icao:06X}"),
            color: svg::ORANGE,
            style: Style::Dashed,
            points: track.clone(),
        });
    }
    series.push(Series {
        label: controlled.0.into(),
        color: svg::RED,
        style: Style::Dots,
        points: controlled.1.to_vec(),
    });
    Plot {
        title: title.into(),
        x_label: "East (m)".into(),
        y_label: "North (m)".into(),
        equal_aspect: true,
        margin: 2.0,
        series,
    }
    .render()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(t_s: f64, y_m: f64, intruder_y_m: f64, action: &str, control: &str) -> String {
        format!(
            "{{\"t_s\":{t_s},\"mode\":\"AUTO.MISSION\",\"own\":{{\"x_m\":0.0,\"y_m\":{y_m},\
             \"heading_rad\":1.57}},\"tracks\":[{{\"icao\":1,\"x_m\":3.0,\"y_m\":{intruder_y_m},\
             \"up_m\":null,\"age_s\":0.1}}],\"action\":\"{action}\",\"control\":\"{control}\",\
             \"watchdog\":{{\"tripped\":null}}}}\n"
        )
    }

    #[test]
    fn metrics_and_timeline_from_a_log() {
        let mut log = String::new();
        for k in 0..=30 {
            let control = if (10..13).contains(&k) {
                "avoiding"
            } else {
                "idle"
            };
            let action = if k == 10 { "right" } else { "release" };
            log += &line(
                f64::from(k),
                f64::from(k),
                30.0 - f64::from(k),
                action,
                control,
            );
        }
        let a = analyze(&log, &ModelParams::default()).unwrap();
        assert!(a.reached && a.truncated.is_none());
        assert_eq!(a.metrics.act_num, 1);
        // Head-on 3 m apart laterally, closest between the ticks at 15 s.
        assert!((a.metrics.min_dis_m - 3.0).abs() < 1e-9, "{:?}", a.metrics);
        assert!(!a.metrics.nmac);
        let controls: Vec<&str> = a
            .timeline
            .iter()
            .filter(|e| e.what == "control")
            .map(|e| e.value.as_str())
            .collect();
        assert_eq!(controls, ["idle", "avoiding", "idle"]);
        assert!(a.plot("t").starts_with("<svg"));
    }

    #[test]
    fn a_3d_log_judges_nmac_by_the_cylinder_and_the_altitude_of_the_hand_back() {
        // Head-on through the same point (x = 0): at co-altitude an NMAC; with own aircraft
        // climbed 3 m over the intruder (half-height 1.5 m) none, and the hand-back 0.2 m
        // above the mission's altitude (10 m).
        let params = ModelParams::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/model-3d.toml"),
        )
        .unwrap();
        let log = |climbed_m: f64| {
            (0..=30)
                .map(|k| {
                    let control = if (10..20).contains(&k) {
                        "avoiding"
                    } else {
                        "idle"
                    };
                    let own_up_m = match k {
                        10..=19 => 10.0 + climbed_m,
                        20 => 10.2,
                        _ => 10.0,
                    };
                    line(
                        f64::from(k),
                        f64::from(k),
                        30.0 - f64::from(k),
                        "climb",
                        control,
                    )
                    .replace("\"x_m\":3.0", "\"x_m\":0.0")
                    .replace("\"up_m\":null", "\"up_m\":10.0")
                    .replace("\"tracks\"", &format!("\"own_up_m\":{own_up_m},\"tracks\""))
                })
                .collect::<String>()
        };
        let level = analyze(&log(0.0), &params).unwrap();
        assert!(level.metrics.nmac, "{:?}", level.metrics);
        let over = analyze(&log(3.0), &params).unwrap();
        assert!(!over.metrics.nmac, "{:?}", over.metrics);
        assert_eq!(
            over.metrics.min_dis_m, 0.0,
            "horizontally through each other"
        );
        // Up 3 m and back down to the hand-back; what the mission flies after is its own.
        assert!((over.metrics.altitude_change_m - 6.0).abs() < 1e-9);
        assert!((over.hand_back_off_altitude_m.unwrap() - 0.2).abs() < 1e-9);
        // The same log read for the plane: an NMAC, whatever the altitudes.
        assert!(
            analyze(&log(3.0), &ModelParams::default())
                .unwrap()
                .metrics
                .nmac
        );
    }

    #[test]
    fn what_the_daemon_said_is_in_the_timeline() {
        let said = line(0.0, 0.0, 30.0, "release", "idle").replace(
            "}\n",
            ",\"notices\":[\"CAS: px4-cas up, monitoring\",\"CAS: monitoring\"]}\n",
        );
        let log = said + &line(1.0, 1.0, 29.0, "release", "idle");
        let a = analyze(&log, &ModelParams::default()).unwrap();
        let texts: Vec<(f64, &str)> = a
            .timeline
            .iter()
            .filter(|e| e.what == "said")
            .map(|e| (e.t_s, e.value.as_str()))
            .collect();
        assert_eq!(
            texts,
            [
                (0.0, "CAS: px4-cas up, monitoring"),
                (0.0, "CAS: monitoring")
            ]
        );
    }

    #[test]
    fn a_truncated_log_is_analysed_up_to_its_last_complete_line() {
        let mut log =
            line(0.0, 0.0, 30.0, "release", "idle") + &line(1.0, 1.0, 29.0, "release", "idle");
        log += "{\"t_s\":2.0,\"mo";
        let a = analyze(&log, &ModelParams::default()).unwrap();
        assert_eq!(a.lines, 2);
        assert!(a
            .truncated
            .as_deref()
            .unwrap()
            .contains("line 3 is incomplete"));
        assert!(!a.reached);
        let e = analyze("{\"t_s\":", &ModelParams::default()).unwrap_err();
        assert!(e.contains("line 1 is incomplete"), "{e}");
    }
}
