//! PX4's flight log (ULog, read by [`super::ulog`]) turned into the paper's metrics and a
//! timeline, as [`super::analysis`] does for the daemon's flight recorder: the same flight
//! judged from the autopilot's side, with PX4's clock (boot seconds) and PX4's own record of
//! who asked for each mode.
//!
//! - **Own track**: `vehicle_global_position`, projected about the home position in force
//!   when AUTO.MISSION started (PX4's projection, `daemon::frames`), in the paper frame. The
//!   mission is the model's (home → `mission.length_m` North), as in the recorder analysis;
//!   maxDvtDis, incFltDis and the time to destination come from the simulator's
//!   [`MetricsAccumulator`], own sampled every [`PATH_SAMPLE_PERIOD_S`] from the start of
//!   AUTO.MISSION until own is within the destination radius.
//! - **Intruders**: `transponder_report` by ICAO address, each report projected the same
//!   way and interpolated linearly between reports (at most [`MAX_REPORT_GAP_S`] apart) to
//!   every own position sample; the closest approach is searched between samples too
//!   ([`closest_approach_at`]), horizontally (minDis, NMAC) and in 3-D (altitudes AMSL).
//! - **Modes**: `vehicle_status.nav_state` changes; each is attributed to the last mode
//!   command (`vehicle_command` from outside PX4: DO_SET_MODE, NAV_TAKEOFF, NAV_LAND,
//!   NAV_RETURN_TO_LAUNCH, MISSION_START) that asked for that mode at most
//!   [`COMMAND_WINDOW_S`] before it, with PX4's answer from `vehicle_command_ack`; a change no
//!   such command asked for is PX4's own (a failsafe, the end of a mission, take-off done).
//! - **actNum**: the bank commands the offboard controller gave, read from the
//!   `trajectory_setpoint`s PX4 logged while in OFFBOARD: the daemon streams each decision
//!   step as a reference moving along the step's course, so a new course at least half a
//!   bank angle away from the previous one is one bank; the first step is compared with the
//!   course PX4 was flying just before OFFBOARD.
//! - **Setpoint tracking**: at each of those setpoints, the horizontal (and 3-D) distance
//!   between its position and `vehicle_local_position` interpolated to the same time.

use std::collections::BTreeMap;

use serde::Serialize;

use super::analysis::{flight_plot, Event};
use super::ulog::{FlightLog, GlobalPosition, LocalPosition, TrajectorySetpoint};
use crate::daemon::frames::{project, LatLon, Px4Mode};
use crate::encounter::geometry::{wrap_angle, Pose};
use crate::encounter::params::ModelParams;
use crate::encounter::EncounterModel;
use crate::sim::metrics::{closest_approach_at, Metrics, MetricsAccumulator, Point};

/// A mode change is attributed to a mode command at most this long before it, s.
pub const COMMAND_WINDOW_S: f64 = 0.5;
/// PX4's answer to a command is looked for this long after it, s.
pub const ACK_WINDOW_S: f64 = 1.0;
/// Intruder positions are interpolated between reports at most this far apart, s.
pub const MAX_REPORT_GAP_S: f64 = 5.0;
/// Own track is sampled this often for the path metrics (the simulator's multicopter
/// rate), s: PX4 logs its position at up to 100 Hz, where position noise would add up to
/// flown distance.
pub const PATH_SAMPLE_PERIOD_S: f64 = 0.05;
/// The plot's own track: one point per this many seconds.
const PLOT_SAMPLE_PERIOD_S: f64 = 0.5;
/// Local positions further apart than this are not interpolated between, s.
const MAX_POSITION_GAP_S: f64 = 0.5;
/// Below this speed a setpoint's course is its yaw, not its velocity's direction, m/s.
const MIN_COURSE_SPEED_MPS: f64 = 0.1;

/// `vehicle_status.nav_state` values that matter here.
pub const NAV_AUTO_MISSION: u8 = 3;
pub const NAV_OFFBOARD: u8 = 14;

/// PX4's `vehicle_status.nav_state`, named as the recorder names PX4's modes.
pub fn nav_state_name(nav_state: u8) -> String {
    let name = match nav_state {
        0 => "MANUAL",
        1 => "ALTCTL",
        2 => "POSCTL",
        3 => "AUTO.MISSION",
        4 => "AUTO.LOITER",
        5 => "AUTO.RTL",
        6 => "POSCTL.SLOW",
        10 => "ACRO",
        12 => "DESCEND",
        13 => "TERMINATION",
        14 => "OFFBOARD",
        15 => "STABILIZED",
        17 => "AUTO.TAKEOFF",
        18 => "AUTO.LAND",
        19 => "AUTO.FOLLOW_TARGET",
        20 => "AUTO.PRECLAND",
        21 => "ORBIT",
        22 => "AUTO.VTOL_TAKEOFF",
        23..=30 => return format!("EXTERNAL{}", nav_state - 22),
        _ => return format!("NAV_STATE {nav_state}"),
    };
    name.into()
}

/// The nav_state a PX4 custom mode (DO_SET_MODE's param2/param3) selects, if it is one.
fn nav_state_of(mode: Px4Mode) -> Option<u8> {
    Some(match (mode.main, mode.sub) {
        (1, _) => 0,
        (2, _) => 1,
        (3, 0) => 2,
        (3, 1) => 21,
        (3, 2) => 6,
        (4, 2) => 17,
        (4, 3) => 4,
        (4, 4) => 3,
        (4, 5) => 5,
        (4, 6) => 18,
        (4, 8) => 19,
        (4, 9) => 20,
        (4, 10) => 22,
        (4, s @ 11..=18) => s + 12,
        (5, _) => 10,
        (6, _) => NAV_OFFBOARD,
        (7, _) => 15,
        (10, _) => 13,
        _ => return None,
    })
}

/// MAV_RESULT names.
fn result_name(result: u8) -> String {
    let name = match result {
        0 => "ACCEPTED",
        1 => "TEMPORARILY_REJECTED",
        2 => "DENIED",
        3 => "UNSUPPORTED",
        4 => "FAILED",
        5 => "IN_PROGRESS",
        6 => "CANCELLED",
        _ => return format!("MAV_RESULT {result}"),
    };
    name.into()
}

/// Who sent a command, by MAVLink ids: the daemon's defaults (component 191,
/// MAV_COMP_ID_ONBOARD_COMPUTER) and a ground station's (system 255 or component 190).
pub fn sender_name(system: u8, component: u16) -> String {
    let who = match (system, component) {
        (_, 191) => "px4-cas",
        (255, _) | (_, 190) => "ground station",
        _ => "MAVLink",
    };
    format!("{who} ({system}:{component})")
}

/// What a mode change is put down to when no command asked for it.
pub const PX4_ITSELF: &str = "PX4 (failsafe / itself)";

/// A command that asks PX4 for a mode, with the mode (nav_state) it asks for (`None`: a
/// DO_SET_MODE without a custom mode, which may select any).
fn mode_request(command: u32, params: [f64; 3]) -> Option<(&'static str, Option<u8>)> {
    Some(match command {
        176 => {
            let custom = (params[0] as u32) & 1 != 0;
            let mode = Px4Mode {
                main: params[1] as u8,
                sub: if params[1] as u8 == 4 {
                    params[2] as u8
                } else {
                    0
                },
            };
            ("DO_SET_MODE", custom.then(|| nav_state_of(mode)).flatten())
        }
        22 => ("NAV_TAKEOFF", Some(17)),
        21 => ("NAV_LAND", Some(18)),
        20 => ("NAV_RETURN_TO_LAUNCH", Some(5)),
        300 => ("MISSION_START", Some(NAV_AUTO_MISSION)),
        _ => return None,
    })
}

/// A mode command PX4 received from outside, and its answer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModeCommand {
    pub t_s: f64,
    /// "DO_SET_MODE", "NAV_TAKEOFF", …
    pub command: &'static str,
    /// The mode asked for, when the command names one.
    pub mode: Option<String>,
    pub by: String,
    pub source_system: u8,
    pub source_component: u16,
    /// PX4's answer (`vehicle_command_ack.result`), if logged within [`ACK_WINDOW_S`].
    pub result: Option<String>,
    #[serde(skip)]
    nav_state: Option<u8>,
}

/// A change of `vehicle_status.nav_state` and who asked for it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModeChange {
    pub t_s: f64,
    pub nav_state: u8,
    pub mode: String,
    /// "px4-cas (1:191)", "ground station (255:190)", or [`PX4_ITSELF`].
    pub commanded_by: String,
    /// The command it is put down to.
    pub command: Option<ModeCommand>,
}

/// One setpoint compared with own position: (time s, horizontal distance m, 3-D m).
type TrackingSample = (f64, f64, Option<f64>);

/// Setpoint tracking: distance between the setpoints PX4 received and where it was.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Tracking {
    /// Setpoints with a position compared.
    pub setpoints: usize,
    /// Horizontal distance, mean and largest, m.
    pub mean_m: f64,
    pub max_m: f64,
    pub max_t_s: f64,
    /// Largest 3-D distance (setpoints with an altitude), m.
    pub max_3d_m: Option<f64>,
}

impl Tracking {
    fn of(samples: &[TrackingSample]) -> Option<Tracking> {
        let (max_t_s, max_m) = samples
            .iter()
            .map(|&(t, d, _)| (t, d))
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        Some(Tracking {
            setpoints: samples.len(),
            mean_m: samples.iter().map(|s| s.1).sum::<f64>() / samples.len() as f64,
            max_m,
            max_t_s,
            max_3d_m: samples.iter().filter_map(|s| s.2).reduce(f64::max),
        })
    }
}

/// One stay in OFFBOARD.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OffboardSpan {
    pub start_t_s: f64,
    /// When PX4 left OFFBOARD (the end of the log if it never did).
    pub end_t_s: f64,
    pub duration_s: f64,
    pub entered_by: String,
    /// The mode PX4 went to, and who asked (None: the log ends in OFFBOARD).
    pub left_to: Option<String>,
    pub left_by: Option<String>,
    /// The offboard setpoint stream around it as PX4 saw it (`offboard_control_mode`):
    /// its first and last message, gaps under 0.5 s bridged.
    pub stream_from_t_s: Option<f64>,
    pub stream_to_t_s: Option<f64>,
    /// `trajectory_setpoint`s logged in the span.
    pub setpoints: usize,
    /// Banks read from them (see the module's doc).
    pub banks: u32,
    pub tracking: Option<Tracking>,
}

/// One intruder (ICAO address) and own aircraft's closest approach to it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Encounter {
    pub icao: u32,
    pub icao_hex: String,
    pub callsign: String,
    pub reports: usize,
    pub first_report_t_s: f64,
    pub last_report_t_s: f64,
    /// Horizontal closest approach and when, m and PX4 boot s (None: never measured, e.g.
    /// no own position while it was reported).
    pub closest_m: Option<f64>,
    pub closest_t_s: Option<f64>,
    /// 3-D closest approach (own altitude AMSL against the reported altitude) and when.
    pub closest_3d_m: Option<f64>,
    pub closest_3d_t_s: Option<f64>,
    /// Horizontal closest approach within the model's NMAC radius.
    pub nmac: bool,
}

/// Where the paper frame's origin is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Origin {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Where it came from: "home_position", or "vehicle_global_position" (the first own
    /// position, for a log without a home position).
    pub from: &'static str,
}

/// What a ULog says about its flight.
#[derive(Clone, Debug, Serialize)]
pub struct UlogAnalysis {
    pub format: &'static str,
    /// actNum from the offboard setpoints; minDis and NMAC from `transponder_report`; the
    /// rest from own track against the model's mission.
    pub metrics: Metrics,
    pub reached: bool,
    /// When AUTO.MISSION first started, PX4 boot s (the time to destination counts from it).
    pub mission_start_t_s: Option<f64>,
    pub origin: Origin,
    /// The first waypoint the navigator flew to in AUTO.MISSION, paper frame, m.
    pub logged_waypoint_m: Option<Point>,
    /// The log's first and last timestamps of the topics read, PX4 boot s.
    pub log_start_t_s: f64,
    pub log_end_t_s: f64,
    /// Data messages of the topics read.
    pub messages: usize,
    pub encounters: Vec<Encounter>,
    pub modes: Vec<ModeChange>,
    pub offboard: Vec<OffboardSpan>,
    /// Over every OFFBOARD span.
    pub tracking: Option<Tracking>,
    /// Mode changes, mode commands, PX4's logged texts, in time order.
    pub timeline: Vec<Event>,
    /// What the analysis could not do as it should, in words.
    pub warnings: Vec<String>,
    #[serde(skip)]
    pub own: Vec<Point>,
    #[serde(skip)]
    pub controlled: Vec<Point>,
    #[serde(skip)]
    pub intruders: BTreeMap<u32, Vec<Point>>,
}

impl UlogAnalysis {
    /// Own track (mission start to arrival), each intruder's reports, own track in OFFBOARD.
    pub fn plot(&self, title: &str) -> String {
        flight_plot(
            title,
            ("own (PX4 log)", &self.own),
            &self.intruders,
            ("OFFBOARD", &self.controlled),
        )
    }
}

/// Own position sample, paper frame.
#[derive(Clone, Copy)]
struct Own {
    t_s: f64,
    at: Point,
    alt_m: f64,
}

/// The change points of `vehicle_status.nav_state`.
fn nav_state_changes(log: &FlightLog) -> Vec<(f64, u8)> {
    let mut changes: Vec<(f64, u8)> = vec![];
    for s in &log.status {
        if changes.last().is_none_or(|&(_, n)| n != s.nav_state) {
            changes.push((s.t_s, s.nav_state));
        }
    }
    changes
}

fn mode_commands(log: &FlightLog) -> Vec<ModeCommand> {
    log.commands
        .iter()
        .filter(|c| c.from_external)
        .filter_map(|c| {
            let (command, nav_state) = mode_request(c.command, [c.param1, c.param2, c.param3])?;
            let result = log
                .acks
                .iter()
                .find(|a| {
                    a.command == c.command
                        && a.target_system == c.source_system
                        && a.target_component == c.source_component
                        && a.t_s >= c.t_s
                        && a.t_s - c.t_s <= ACK_WINDOW_S
                })
                .map(|a| result_name(a.result));
            Some(ModeCommand {
                t_s: c.t_s,
                command,
                mode: nav_state.map(nav_state_name),
                by: sender_name(c.source_system, c.source_component),
                source_system: c.source_system,
                source_component: c.source_component,
                result,
                nav_state,
            })
        })
        .collect()
}

fn attribute(changes: &[(f64, u8)], commands: &[ModeCommand]) -> Vec<ModeChange> {
    changes
        .iter()
        .map(|&(t_s, nav_state)| {
            let command = commands
                .iter()
                .filter(|c| {
                    c.t_s <= t_s
                        && t_s - c.t_s <= COMMAND_WINDOW_S
                        && c.nav_state.is_none_or(|n| n == nav_state)
                        && c.result.as_deref().is_none_or(|r| r == "ACCEPTED")
                })
                .max_by(|a, b| a.t_s.total_cmp(&b.t_s))
                .cloned();
            ModeChange {
                t_s,
                nav_state,
                mode: nav_state_name(nav_state),
                commanded_by: command
                    .as_ref()
                    .map_or_else(|| PX4_ITSELF.to_string(), |c| c.by.clone()),
                command,
            }
        })
        .collect()
}

/// The origin: the home position in force at `at_s` (the mission start), else the first
/// valid one, else the first own position.
fn origin(log: &FlightLog, at_s: Option<f64>) -> Result<Origin, String> {
    let valid = || {
        log.homes
            .iter()
            .filter(|h| h.valid && h.lat_deg.is_finite())
    };
    let home = at_s
        .and_then(|t| valid().rfind(|h| h.t_s <= t))
        .or_else(|| valid().next());
    if let Some(h) = home {
        return Ok(Origin {
            lat_deg: h.lat_deg,
            lon_deg: h.lon_deg,
            from: "home_position",
        });
    }
    let first = log.global.first().ok_or(
        "the ULog has no vehicle_global_position with a valid position: expected PX4's own \
         position (logged by PX4's default logger profile)",
    )?;
    Ok(Origin {
        lat_deg: first.lat_deg,
        lon_deg: first.lon_deg,
        from: "vehicle_global_position",
    })
}

/// Linear interpolation of `a` → `b` at `t`.
fn lerp(t: f64, (ta, a): (f64, f64), (tb, b): (f64, f64)) -> f64 {
    if tb <= ta {
        a
    } else {
        a + (b - a) * (t - ta) / (tb - ta)
    }
}

/// Local position at `t_s`, interpolated between samples at most
/// [`MAX_POSITION_GAP_S`] apart.
fn local_at(local: &[LocalPosition], t_s: f64) -> Option<[f64; 3]> {
    let i = local.partition_point(|p| p.t_s <= t_s);
    let (a, b) = (local.get(i.checked_sub(1)?)?, local.get(i)?);
    if b.t_s - a.t_s > MAX_POSITION_GAP_S {
        return None;
    }
    Some([
        lerp(t_s, (a.t_s, a.north_m), (b.t_s, b.north_m)),
        lerp(t_s, (a.t_s, a.east_m), (b.t_s, b.east_m)),
        lerp(t_s, (a.t_s, a.down_m), (b.t_s, b.down_m)),
    ])
}

/// A setpoint's course (rad from North, clockwise): its velocity's, else its yaw.
fn course(sp: &TrajectorySetpoint) -> Option<f64> {
    let [vn, ve, _] = sp.velocity_mps;
    if vn.is_finite() && ve.is_finite() && vn.hypot(ve) >= MIN_COURSE_SPEED_MPS {
        Some(ve.atan2(vn))
    } else {
        sp.yaw_rad.is_finite().then_some(sp.yaw_rad)
    }
}

/// The course PX4 was flying when OFFBOARD started at `t_s`: the last setpoint before it
/// (PX4's own flight task), else own velocity.
fn course_before(log: &FlightLog, t_s: f64) -> Option<f64> {
    let last_setpoint = log
        .setpoints
        .iter()
        .rev()
        .find(|sp| sp.t_s < t_s)
        .filter(|sp| t_s - sp.t_s <= 2.0)
        .and_then(course);
    last_setpoint.or_else(|| {
        let i = log.local.partition_point(|p| p.t_s <= t_s);
        let p = log.local.get(i.checked_sub(1)?)?;
        (p.north_mps.hypot(p.east_mps) >= MIN_COURSE_SPEED_MPS)
            .then(|| p.east_mps.atan2(p.north_mps))
    })
}

/// The `offboard_control_mode` run (gaps under 0.5 s bridged) that overlaps `from`–`to`.
fn stream_around(stream_s: &[f64], from: f64, to: f64) -> Option<(f64, f64)> {
    let mut runs: Vec<(f64, f64)> = vec![];
    for &t in stream_s {
        match runs.last_mut() {
            Some(run) if t - run.1 < 0.5 => run.1 = t,
            _ => runs.push((t, t)),
        }
    }
    let overlapping: Vec<&(f64, f64)> = runs
        .iter()
        .filter(|r| r.1 >= from - 0.5 && r.0 <= to)
        .collect();
    Some((overlapping.first()?.0, overlapping.last()?.1))
}

fn offboard_spans(
    log: &FlightLog,
    modes: &[ModeChange],
    half_bank_rad: f64,
) -> (Vec<OffboardSpan>, Vec<TrackingSample>) {
    let mut spans = vec![];
    let mut all_tracking = vec![];
    for (k, m) in modes.iter().enumerate() {
        if m.nav_state != NAV_OFFBOARD {
            continue;
        }
        let next = modes.get(k + 1);
        let end_t_s = next.map_or(log.end_s, |n| n.t_s);
        let inside: Vec<&TrajectorySetpoint> = log
            .setpoints
            .iter()
            .filter(|sp| sp.t_s >= m.t_s && sp.t_s < end_t_s)
            .collect();
        let mut banks = 0;
        let mut previous = course_before(log, m.t_s);
        let mut tracking = vec![];
        for sp in &inside {
            if let Some(c) = course(sp) {
                if previous.is_some_and(|p| wrap_angle(c - p).abs() >= half_bank_rad) {
                    banks += 1;
                }
                previous = Some(c);
            }
            let [n, e, d] = sp.position_m;
            if let (true, Some(at)) = (n.is_finite() && e.is_finite(), local_at(&log.local, sp.t_s))
            {
                let horizontal = (n - at[0]).hypot(e - at[1]);
                let vertical = d - at[2];
                tracking.push((
                    sp.t_s,
                    horizontal,
                    vertical.is_finite().then(|| horizontal.hypot(vertical)),
                ));
            }
        }
        let stream = stream_around(&log.offboard_stream_s, m.t_s, end_t_s);
        all_tracking.extend_from_slice(&tracking);
        spans.push(OffboardSpan {
            start_t_s: m.t_s,
            end_t_s,
            duration_s: end_t_s - m.t_s,
            entered_by: m.commanded_by.clone(),
            left_to: next.map(|n| n.mode.clone()),
            left_by: next.map(|n| n.commanded_by.clone()),
            stream_from_t_s: stream.map(|s| s.0),
            stream_to_t_s: stream.map(|s| s.1),
            setpoints: inside.len(),
            banks,
            tracking: Tracking::of(&tracking),
        });
    }
    (spans, all_tracking)
}

/// Each intruder's closest approach to own aircraft (every own sample, full rate).
fn encounters(
    log: &FlightLog,
    reference: LatLon,
    own: &[Own],
    nmac_radius_m: f64,
) -> (Vec<Encounter>, BTreeMap<u32, Vec<Point>>) {
    let mut by_icao: BTreeMap<u32, Vec<&super::ulog::TransponderReport>> = BTreeMap::new();
    for r in &log.transponders {
        by_icao.entry(r.icao).or_default().push(r);
    }
    let mut result = vec![];
    let mut tracks = BTreeMap::new();
    for (icao, mut reports) in by_icao {
        reports.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let placed: Vec<(f64, Point, f64)> = reports
            .iter()
            .map(|r| {
                let at = project(
                    reference,
                    LatLon {
                        lat_deg: r.lat_deg,
                        lon_deg: r.lon_deg,
                    },
                );
                (r.t_s, at, r.altitude_m)
            })
            .collect();
        let mut closest: Option<(f64, f64)> = None;
        let mut closest_3d: Option<(f64, f64)> = None;
        let mut previous: Option<(Own, Point)> = None;
        for o in own {
            let i = placed.partition_point(|p| p.0 <= o.t_s);
            let bracket = match (i.checked_sub(1).map(|k| placed[k]), placed.get(i)) {
                (Some(a), Some(&b)) if b.0 - a.0 <= MAX_REPORT_GAP_S => Some((a, b)),
                // Exactly at the last report.
                (Some(a), None) if a.0 == o.t_s => Some((a, a)),
                _ => None,
            };
            let Some((a, b)) = bracket else {
                previous = None;
                continue;
            };
            let intruder = (
                lerp(o.t_s, (a.0, a.1 .0), (b.0, b.1 .0)),
                lerp(o.t_s, (a.0, a.1 .1), (b.0, b.1 .1)),
            );
            let altitude_m = lerp(o.t_s, (a.0, a.2), (b.0, b.2));
            let (d, t) = match previous {
                Some((p, p_intruder)) => {
                    let (d, u) = closest_approach_at(p.at, o.at, p_intruder, intruder);
                    (d, p.t_s + u * (o.t_s - p.t_s))
                }
                None => ((intruder.0 - o.at.0).hypot(intruder.1 - o.at.1), o.t_s),
            };
            if closest.is_none_or(|c| d < c.0) {
                closest = Some((d, t));
            }
            let horizontal = (intruder.0 - o.at.0).hypot(intruder.1 - o.at.1);
            let d3 = horizontal.hypot(altitude_m - o.alt_m);
            if d3.is_finite() && closest_3d.is_none_or(|c| d3 < c.0) {
                closest_3d = Some((d3, o.t_s));
            }
            previous = Some((*o, intruder));
        }
        let (first, last) = (reports[0], reports[reports.len() - 1]);
        result.push(Encounter {
            icao,
            icao_hex: format!("{icao:06X}"),
            callsign: last.callsign.clone(),
            reports: reports.len(),
            first_report_t_s: first.t_s,
            last_report_t_s: last.t_s,
            closest_m: closest.map(|c| c.0),
            closest_t_s: closest.map(|c| c.1),
            closest_3d_m: closest_3d.map(|c| c.0),
            closest_3d_t_s: closest_3d.map(|c| c.1),
            nmac: closest.is_some_and(|c| c.0 <= nmac_radius_m),
        });
        tracks.insert(icao, placed.iter().map(|p| p.1).collect());
    }
    (result, tracks)
}

/// Keeps one sample per `period_s`.
fn thin<T: Copy>(
    samples: impl IntoIterator<Item = T>,
    t_s: impl Fn(&T) -> f64,
    period_s: f64,
) -> Vec<T> {
    let mut kept: Vec<T> = vec![];
    for s in samples {
        if kept
            .last()
            .is_none_or(|k| t_s(&s) - t_s(k) >= period_s - 1e-9)
        {
            kept.push(s);
        }
    }
    kept
}

fn timeline(log: &FlightLog, modes: &[ModeChange], commands: &[ModeCommand]) -> Vec<Event> {
    let mut events: Vec<Event> = vec![];
    events.extend(modes.iter().map(|m| Event {
        t_s: m.t_s,
        what: "mode",
        value: format!("{} ← {}", m.mode, m.commanded_by),
    }));
    events.extend(commands.iter().map(|c| Event {
        t_s: c.t_s,
        what: "command",
        value: format!(
            "{}{} from {}: {}",
            c.command,
            c.mode.as_deref().map_or(String::new(), |m| format!(" {m}")),
            c.by,
            c.result.as_deref().unwrap_or("no answer logged")
        ),
    }));
    events.extend(log.texts.iter().map(|t| Event {
        t_s: t.t_s,
        what: "log",
        value: t.text.clone(),
    }));
    // Commands before the mode changes they cause at the same timestamp.
    let rank = |what: &str| match what {
        "command" => 0,
        "mode" => 1,
        _ => 2,
    };
    events.sort_by(|a, b| {
        a.t_s
            .total_cmp(&b.t_s)
            .then(rank(a.what).cmp(&rank(b.what)))
    });
    events
}

/// Analyses the topics of a ULog for the mission, NMAC radius and bank angle of `params`.
pub fn analyze_ulog(log: &FlightLog, params: &ModelParams) -> Result<UlogAnalysis, String> {
    let model = EncounterModel::new(params.clone()).map_err(|e| e.to_string())?;
    let destination = model.destination();
    let radius_m = params.reward.nmac_radius_m;
    let mut warnings = vec![];
    if log.global.is_empty() {
        return Err(format!(
            "the ULog has no vehicle_global_position with a valid position ({} data messages \
             of the topics read): expected PX4's own position, which PX4's default logger \
             profile records",
            log.messages
        ));
    }
    if log.status.is_empty() {
        warnings.push("no vehicle_status: no mode timeline, no OFFBOARD spans".to_string());
    }
    if log.transponders.is_empty() {
        warnings.push(
            "no transponder_report with a position: no intruder, minDis is infinite".to_string(),
        );
    }
    let changes = nav_state_changes(log);
    let mission_start_t_s = changes
        .iter()
        .find(|c| c.1 == NAV_AUTO_MISSION)
        .map(|c| c.0);
    if mission_start_t_s.is_none() && !log.status.is_empty() {
        warnings
            .push("PX4 never was in AUTO.MISSION: the path metrics start with the log".to_string());
    }
    let origin = origin(log, mission_start_t_s)?;
    let reference = LatLon {
        lat_deg: origin.lat_deg,
        lon_deg: origin.lon_deg,
    };
    let place = |g: &GlobalPosition| Own {
        t_s: g.t_s,
        at: project(
            reference,
            LatLon {
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
            },
        ),
        alt_m: g.alt_m,
    };
    let own: Vec<Own> = log.global.iter().map(place).collect();

    // The path, as the simulator samples its flights.
    let path_start_s = mission_start_t_s.unwrap_or(own[0].t_s);
    let mut path = MetricsAccumulator::new((0.0, 0.0), destination, radius_m, &[]);
    let mut reached = false;
    let mut flown = vec![];
    for o in thin(
        own.iter().copied().filter(|o| o.t_s >= path_start_s),
        |o| o.t_s,
        PATH_SAMPLE_PERIOD_S,
    ) {
        path.sample(o.at, &[]);
        flown.push(o);
        let pose = Pose {
            x_m: o.at.0,
            y_m: o.at.1,
            heading_rad: 0.0,
        };
        if model.at_destination(&pose, 0.0) {
            reached = true;
            path.arrive(o.t_s - path_start_s);
            break;
        }
    }

    let commands = mode_commands(log);
    let modes = attribute(&changes, &commands);
    let half_bank_rad = params.dynamics.bank_angle_rad / 2.0;
    let (offboard, all_tracking) = offboard_spans(log, &modes, half_bank_rad);
    let (encounters, intruders) = encounters(log, reference, &own, radius_m);
    let closest = encounters
        .iter()
        .filter_map(|e| e.closest_m)
        .reduce(f64::min);
    let metrics = Metrics {
        act_num: offboard.iter().map(|s| s.banks).sum(),
        engagements: offboard.len() as u32,
        min_dis_m: closest.unwrap_or(f64::INFINITY),
        nmac: closest.is_some_and(|d| d <= radius_m),
        ..path.finish()
    };

    let logged_waypoint_m = log
        .mission_items
        .iter()
        .filter(|m| m.nav_cmd == 16 && m.lat_deg.is_finite() && m.lon_deg.is_finite())
        .find(|m| mission_start_t_s.is_none_or(|t| m.t_s >= t - 1.0))
        .map(|m| {
            project(
                reference,
                LatLon {
                    lat_deg: m.lat_deg,
                    lon_deg: m.lon_deg,
                },
            )
        });
    if let Some(w) = logged_waypoint_m {
        let off_m = (w.0 - destination.0).hypot(w.1 - destination.1);
        if off_m > params.mission.destination_radius_m {
            warnings.push(format!(
                "the log's mission waypoint ({:.1}, {:.1}) m is {off_m:.1} m from the model's \
                 destination ({:.1}, {:.1}) m; maxDvtDis, incFltDis and the time are measured \
                 against the model's (--model)",
                w.0, w.1, destination.0, destination.1
            ));
        }
    }

    let in_offboard = |t: f64| offboard.iter().any(|s| t >= s.start_t_s && t < s.end_t_s);
    let controlled = thin(
        own.iter().copied().filter(|o| in_offboard(o.t_s)),
        |o| o.t_s,
        PLOT_SAMPLE_PERIOD_S,
    )
    .iter()
    .map(|o| o.at)
    .collect();
    let plotted = thin(flown, |o| o.t_s, PLOT_SAMPLE_PERIOD_S)
        .iter()
        .map(|o| o.at)
        .collect();
    let log_start_t_s = own[0]
        .t_s
        .min(log.status.first().map_or(f64::INFINITY, |s| s.t_s));
    Ok(UlogAnalysis {
        format: "ulog",
        metrics,
        reached,
        mission_start_t_s,
        origin,
        logged_waypoint_m,
        log_start_t_s,
        log_end_t_s: log.end_s,
        messages: log.messages,
        encounters,
        timeline: timeline(log, &modes, &commands),
        modes,
        offboard,
        tracking: Tracking::of(&all_tracking),
        warnings,
        own: plotted,
        controlled,
        intruders,
    })
}

#[cfg(test)]
mod tests {
    use super::super::ulog::{CommandAck, NavState, TransponderReport, VehicleCommand};
    use super::*;
    use crate::daemon::frames::reproject;

    const HOME: LatLon = LatLon {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
    };

    fn global(t_s: f64, east_m: f64, north_m: f64) -> GlobalPosition {
        let p = reproject(HOME, east_m, north_m);
        GlobalPosition {
            t_s,
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
            alt_m: 500.0,
        }
    }

    fn set_mode(t_s: f64, main: f64, sub: f64, system: u8, component: u16) -> VehicleCommand {
        VehicleCommand {
            t_s,
            command: 176,
            param1: 1.0,
            param2: main,
            param3: sub,
            source_system: system,
            source_component: component,
            from_external: true,
        }
    }

    fn ack(t_s: f64, system: u8, component: u16) -> CommandAck {
        CommandAck {
            t_s,
            command: 176,
            result: 0,
            target_system: system,
            target_component: component,
        }
    }

    fn setpoint(t_s: f64, course_rad: f64, north_m: f64, east_m: f64) -> TrajectorySetpoint {
        TrajectorySetpoint {
            t_s,
            position_m: [north_m, east_m, -10.0],
            velocity_mps: [course_rad.cos(), course_rad.sin(), 0.0],
            yaw_rad: course_rad,
        }
    }

    /// A head-on flight North along the mission, an intruder 3 m East flying South, an
    /// OFFBOARD span with two banks (left, then straight, then right) while PX4's local
    /// position lags its setpoints by 0.5 m North.
    fn flight() -> FlightLog {
        let mut log = FlightLog::default();
        for k in 0..=300 {
            let t = f64::from(k) * 0.1;
            log.global.push(global(t, 0.0, t));
            log.local.push(LocalPosition {
                t_s: t,
                north_m: t,
                east_m: 0.0,
                down_m: -10.0,
                north_mps: 1.0,
                east_mps: 0.0,
            });
        }
        for k in 0..=60 {
            let t = f64::from(k) * 0.5;
            let p = reproject(HOME, 3.0, 30.0 - t);
            log.transponders.push(TransponderReport {
                t_s: t,
                icao: 0x4840D6,
                lat_deg: p.lat_deg,
                lon_deg: p.lon_deg,
                altitude_m: 504.0,
                heading_rad: std::f64::consts::PI,
                callsign: "INTRUDR1".into(),
            });
        }
        log.status = [(0.0, 4), (0.5, 3), (10.0, 14), (14.0, 3)]
            .map(|(t_s, nav_state)| NavState { t_s, nav_state })
            .to_vec();
        log.commands = vec![
            set_mode(0.4, 4.0, 4.0, 255, 190),
            set_mode(9.9, 6.0, 0.0, 1, 191),
            set_mode(13.9, 4.0, 4.0, 1, 191),
        ];
        log.acks = vec![ack(0.41, 255, 190), ack(9.91, 1, 191), ack(13.91, 1, 191)];
        // Before OFFBOARD PX4's mission task flies North; then left (−30°) twice as
        // straight, then right back to North.
        log.setpoints.push(setpoint(9.8, 0.0, 9.8, 0.0));
        let left = -std::f64::consts::FRAC_PI_6;
        for (t, c) in [(10.2, left), (11.2, left), (12.2, 0.0), (13.2, 0.0)] {
            log.setpoints.push(setpoint(t, c, t + 0.5, 0.0));
        }
        log.end_s = 30.0;
        log
    }

    #[test]
    fn closest_approach_modes_banks_and_tracking_of_a_flight() {
        let a = analyze_ulog(&flight(), &ModelParams::default()).unwrap();
        // Head-on 3 m apart laterally and 4 m vertically, closest at 15 s.
        let e = &a.encounters[0];
        assert!((e.closest_m.unwrap() - 3.0).abs() < 1e-3, "{e:?}");
        assert!((e.closest_t_s.unwrap() - 15.0).abs() < 0.05, "{e:?}");
        assert!((e.closest_3d_m.unwrap() - 5.0).abs() < 1e-3, "{e:?}");
        assert!(!e.nmac && !a.metrics.nmac);
        assert!((a.metrics.min_dis_m - 3.0).abs() < 1e-3);
        let by: Vec<(&str, &str)> = a
            .modes
            .iter()
            .map(|m| (m.mode.as_str(), m.commanded_by.as_str()))
            .collect();
        assert_eq!(
            by,
            [
                ("AUTO.LOITER", PX4_ITSELF),
                ("AUTO.MISSION", "ground station (255:190)"),
                ("OFFBOARD", "px4-cas (1:191)"),
                ("AUTO.MISSION", "px4-cas (1:191)"),
            ]
        );
        let span = &a.offboard[0];
        assert_eq!(
            (span.start_t_s, span.end_t_s, span.setpoints),
            (10.0, 14.0, 4)
        );
        assert_eq!(span.left_to.as_deref(), Some("AUTO.MISSION"));
        assert_eq!(span.banks, 2, "left, then straight, then right");
        assert_eq!(a.metrics.act_num, 2);
        let tracking = span.tracking.as_ref().unwrap();
        assert!((tracking.mean_m - 0.5).abs() < 1e-9 && (tracking.max_m - 0.5).abs() < 1e-9);
        // The mission: North at 1 m/s from 0.5 s, within 2 m of (0, 30) at 28.0 s.
        assert!(a.reached);
        assert!(
            (a.metrics.time_s.unwrap() - 27.5).abs() < 0.06,
            "{:?}",
            a.metrics
        );
        assert!(a.metrics.max_dvt_dis_m < 1e-6 && a.metrics.inc_flt_dis_m.abs() < 0.1);
        assert!(a.plot("t").starts_with("<svg"));
    }

    #[test]
    fn a_mode_change_no_command_asked_for_is_put_down_to_px4() {
        let mut log = flight();
        // The command asked for AUTO.LOITER, PX4 went to AUTO.MISSION: not the command's.
        log.commands[0] = set_mode(0.4, 4.0, 3.0, 255, 190);
        // The daemon's release came 0.6 s before PX4 switched: too long before.
        log.commands[2].t_s = 13.4;
        log.acks[2].t_s = 13.41;
        let a = analyze_ulog(&log, &ModelParams::default()).unwrap();
        assert_eq!(a.modes[1].commanded_by, PX4_ITSELF);
        assert_eq!(a.modes[3].commanded_by, PX4_ITSELF);
        assert_eq!(a.offboard[0].left_by.as_deref(), Some(PX4_ITSELF));
        let commands: Vec<&str> = a
            .timeline
            .iter()
            .filter(|e| e.what == "command")
            .map(|e| e.value.as_str())
            .collect();
        assert_eq!(
            commands[0],
            "DO_SET_MODE AUTO.LOITER from ground station (255:190): ACCEPTED"
        );
    }

    #[test]
    fn a_log_without_own_position_is_refused() {
        let log = FlightLog::default();
        let e = analyze_ulog(&log, &ModelParams::default()).unwrap_err();
        assert!(e.contains("vehicle_global_position"), "{e}");
    }
}
