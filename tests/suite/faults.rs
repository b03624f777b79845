//! Fault injection, end to end over loopback UDP (issue 6): the daemon as deployed
//! (`px4-cas run`) against the bench vehicle and the injector, each its own process, in
//! real time, with one fault per flight — and the daemon refusing a corrupt policy.
//!
//! The flights run in threads, six at a time (≈ 40–75 s each, the suite ≈ 116 s), never beside
//! another test's rigs ([`flight::one_flying_test_at_a_time`]); each child is
//! reaped by the rig's guards whatever happens, every wait has a deadline, ports are free
//! ones on 127.0.0.1, the encounter is the opposite flight with seed 2026 at a fixed phase.
//! For each fault the test asserts what the daemon must do, and prints one row of the
//! table in docs/safety.md ("Fault injection"): what the daemon did, how fast, what the
//! vehicle ended in, whether the recorder log is whole. Regenerate it with
//!
//! ```sh
//! cargo test --release --test suite faults:: -- --nocapture
//! ```
//!
//! The daemon flies the shipped configuration (`config/px4-cas.toml`, the 3-D policy); to run
//! the same faults with another, e.g. the L/R/N flight policy's, set `PX4_CAS_FAULTS_CONFIG`:
//!
//! ```sh
//! PX4_CAS_FAULTS_CONFIG=config/px4-cas-flight.toml cargo test --release --test suite faults:: -- --nocapture
//! ```
//!
//! Times are on the vehicle's clock (its report's mode changes and setpoint streams); the
//! daemon's log lines are put on it with the vehicle's boot time (`boot_unix_s`), to about
//! a millisecond. Faults the vehicle injects fire a fixed time after it first enters
//! OFFBOARD, mid avoidance. Real time on a loaded 2-core machine: bounds are generous.

use crate::common::flight;

use std::net::UdpSocket;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use flight::{
    check, engagements, fly, modes, no_flip_back, offboard_entered_and_left, reached, root, spec,
    told_at, Flight, EXE,
};
use px4_cas::bench::rig::{Rig, RigSpec};
use px4_cas::bench::vehicle::REBOOT_DOWNTIME_S;
use px4_cas::sim::scenario::Scenario;
use serde_json::Value;

/// Flights flown at once.
const WAVE: usize = 6;
/// The vehicle's faults fire this long after it first enters OFFBOARD, s.
const INTO_OFFBOARD_S: f64 = 1.0;
/// PX4's `COM_OF_LOSS_T` as the bench vehicle has it, s.
const OFFBOARD_LOSS_S: f64 = 1.0;

/// One row of the table.
struct Row {
    fault: &'static str,
    did: String,
    reaction: String,
    ended: String,
    records: String,
}

impl Row {
    /// The row of flight `f`, whose recorder log must be whole.
    fn of(
        f: &Flight,
        fault: &'static str,
        did: impl Into<String>,
        reaction: String,
    ) -> Result<Row, String> {
        Ok(Row {
            fault,
            did: did.into(),
            reaction,
            ended: ended(f),
            records: records_intact(f, 0)?,
        })
    }
}

fn now_unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Days from 1970-01-01 to a civil date (proleptic Gregorian).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * ((m + 9) % 12) + 2) / 5 + d - 1;
    era * 146_097 + yoe * 365 + yoe / 4 - yoe / 100 + doy - 719_468
}

/// Unix seconds of an RFC 3339 UTC timestamp as tracing prints it
/// ("2026-12-14T22:11:10.512345Z").
fn unix_s(stamp: &str) -> Option<f64> {
    let (date, time) = stamp.trim_end_matches('Z').split_once('T')?;
    let mut d = date.split('-').map(|p| p.parse::<i64>().ok());
    let days = days_from_civil(d.next()??, d.next()??, d.next()??);
    let mut t = time.split(':').map(|p| p.parse::<f64>().ok());
    let (h, m, s) = (t.next()??, t.next()??, t.next()??);
    Some(days as f64 * 86_400.0 + h * 3600.0 + m * 60.0 + s)
}

/// When the vehicle booted, on the wall clock.
fn boot_unix_s(f: &Flight) -> f64 {
    f.finished.vehicle["boot_unix_s"]
        .as_f64()
        .unwrap_or(f64::NAN)
}

/// The daemon's log lines on the vehicle's clock: (s since the vehicle booted, line).
fn log_lines(f: &Flight, log: &str) -> Vec<(f64, String)> {
    let boot = boot_unix_s(f);
    log.lines()
        .filter_map(|l| {
            let (stamp, rest) = l.split_once(' ')?;
            Some((unix_s(stamp)? - boot, rest.trim().to_string()))
        })
        .collect()
}

/// When the first log line containing `needle` at or after `after_s` was written.
fn logged(f: &Flight, log: &str, needle: &str, after_s: f64) -> Option<f64> {
    log_lines(f, log)
        .into_iter()
        .find(|(t, l)| *t >= after_s && l.contains(needle))
        .map(|(t, _)| t)
}

/// A wall-clock instant the test noted (`what` if it never came) on the vehicle's clock.
fn vehicle_s(f: &Flight, unix_s: Option<f64>, what: &str) -> Result<f64, String> {
    Ok(unix_s.ok_or(what)? - boot_unix_s(f))
}

/// The vehicle reached the destination, whether or not the daemon's log shows it.
fn vehicle_reached(f: &Flight) -> Result<(), String> {
    check(
        f.finished.vehicle["reached_s"].is_number(),
        format!("destination not reached: {:?}", modes(f)),
    )
}

fn ms(from_s: f64, to_s: f64) -> f64 {
    (to_s - from_s) * 1000.0
}

/// The first mode change at or after `after_s` into `mode` (by `cause`, if given).
fn mode_after(f: &Flight, after_s: f64, mode: &str, cause: Option<&str>) -> Option<f64> {
    modes(f)
        .into_iter()
        .find(|(t, m, c)| *t >= after_s && m == mode && cause.is_none_or(|want| c == want))
        .map(|(t, _, _)| t)
}

fn first_offboard_s(f: &Flight) -> Result<f64, String> {
    mode_after(f, 0.0, "OFFBOARD", None).ok_or(format!("OFFBOARD never entered: {:?}", modes(f)))
}

/// The setpoint streams the vehicle received: [first, last] setpoint, s.
fn spans(f: &Flight) -> Vec<[f64; 2]> {
    f.finished.vehicle["stream"]["spans_s"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|s| Some([s[0].as_f64()?, s[1].as_f64()?]))
                .collect()
        })
        .unwrap_or_default()
}

/// The last setpoint received at or before `t_s`.
fn last_setpoint_before(f: &Flight, t_s: f64) -> Option<f64> {
    spans(f)
        .iter()
        .map(|s| s[1])
        .filter(|end| *end <= t_s)
        .fold(None, |a: Option<f64>, e| Some(a.map_or(e, |a| a.max(e))))
}

/// "AUTO.MISSION (command), destination reached".
fn ended(f: &Flight) -> String {
    let last = modes(f)
        .last()
        .map_or("?".into(), |(_, m, c)| format!("{m} ({c})"));
    let reached = if f.finished.vehicle["reached_s"].is_number() {
        "destination reached"
    } else {
        "destination not reached"
    };
    let nmac = match f.analysis["metrics"]["min_dis_m"].as_f64() {
        Some(d) if f.analysis["metrics"]["nmac"] == false => format!(", minDis {d:.2} m"),
        Some(d) => format!(", NMAC (minDis {d:.2} m)"),
        None => String::new(),
    };
    let landed = if f.finished.vehicle["landed_s"].is_number() {
        ", descended blind, landed and disarmed"
    } else {
        ""
    };
    format!(
        "{last}{landed}, {reached}{nmac}, {} engagement(s)",
        engagements(f)
    )
}

/// The recorder log parses completely with `analyze` and has one line per tick the
/// daemon(s) counted; `extra_ticks` are those of daemons whose summary is gone (killed).
fn records_intact(f: &Flight, extra_ticks: u64) -> Result<String, String> {
    let lines = f.analysis["lines"].as_u64().unwrap_or(0);
    let ticks = f.finished.daemon["ticks"].as_u64().unwrap_or(0) + extra_ticks;
    let lost = f.finished.daemon["records"]["lost"].as_u64().unwrap_or(0);
    check(
        f.analysis["truncated"].is_null() && lines == ticks && lost == 0 && lines > 0,
        format!(
            "recorder log: {lines} lines for {ticks} ticks, {lost} lost, truncated {}",
            f.analysis["truncated"]
        ),
    )?;
    Ok(format!("{lines}/{ticks} lines, all parse"))
}

/// The opposite encounter, seed 2026, with the vehicle's fault flags `vehicle_args`, the
/// daemon flying `PX4_CAS_FAULTS_CONFIG` (from the repository root) if set.
fn opposite(dir: &Path, vehicle_args: &str) -> RigSpec {
    let args: Vec<&str> = vehicle_args.split_whitespace().collect();
    let s = spec(dir, Scenario::Opposite, 2026, &args);
    match std::env::var_os("PX4_CAS_FAULTS_CONFIG") {
        Some(config) => RigSpec {
            config: root().join(config),
            ..s
        },
        None => s,
    }
}

/// Flies the opposite encounter with `vehicle_args`, the vehicle giving up after `max_s`;
/// the directory lives as long as the flight is looked at.
fn fly_opposite(vehicle_args: &str, max_s: f64) -> Result<(Flight, tempfile::TempDir), String> {
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let mut s = opposite(dir.path(), vehicle_args);
    s.max_s = max_s;
    Ok((flown(&s, |_| {})?, dir))
}

/// Flies `spec` with `during`, and checks what every flight must show, whatever the
/// fault: the daemon takes OFFBOARD only from AUTO.MISSION (never from a mode it did not
/// command, such as PX4's failsafe or the pilot's).
fn flown(spec: &RigSpec, during: impl FnMut(&mut Rig)) -> Result<Flight, String> {
    let f = fly(spec, during)?;
    no_flip_back(&f)?;
    let m = modes(&f);
    let grabbed = m
        .windows(2)
        .find(|w| w[1].1 == "OFFBOARD" && w[0].1 != "AUTO.MISSION");
    check(
        grabbed.is_none(),
        format!("OFFBOARD entered from {:?}: {m:?}", grabbed.map(|w| &w[0])),
    )?;
    Ok(f)
}

/// The vehicle's mode changes from `from_s` on: "POSCTL (offboard loss) +1.00 s, …".
fn timeline(f: &Flight, from_s: f64) -> String {
    modes(f)
        .into_iter()
        .filter(|(t, _, _)| *t >= from_s)
        .map(|(t, m, c)| format!("{m} ({c}) +{:.2} s", t - from_s))
        .collect::<Vec<_>>()
        .join(", ")
}

/// PX4's offboard-loss failsafe after `after_s`, as the bench vehicle mirrors it: exactly
/// `COM_OF_LOSS_T` after the last setpoint it received, `mode` (POSCTL for `COM_OBL_RC_ACT`
/// 0, AUTO.LOITER for 5);
/// returns (failsafe, last setpoint).
fn offboard_loss_failsafe(f: &Flight, after_s: f64, mode: &str) -> Result<(f64, f64), String> {
    let failsafe_s = mode_after(f, after_s, mode, Some("offboard loss"))
        .ok_or(format!("no offboard-loss failsafe: {:?}", modes(f)))?;
    let last_sp = last_setpoint_before(f, failsafe_s).unwrap_or(f64::NAN);
    check(
        (failsafe_s - last_sp - OFFBOARD_LOSS_S).abs() <= 0.05,
        format!(
            "failsafe {:.3} s after the last setpoint",
            failsafe_s - last_sp
        ),
    )?;
    Ok((failsafe_s, last_sp))
}

/// When the daemon's fallback (AUTO.MISSION, commanded) reached PX4 after the telemetry was
/// lost at `lost_s`: within 1.5 s (the watchdog's 0.5 s, with room for a loaded machine).
fn fallback_after(f: &Flight, lost_s: f64) -> Result<f64, String> {
    let back_s = mode_after(f, lost_s, "AUTO.MISSION", Some("command"))
        .ok_or(format!("no fallback to AUTO.MISSION: {:?}", modes(f)))?;
    check(
        ms(lost_s, back_s) <= 1500.0,
        format!("fallback {:.0} ms after the loss", ms(lost_s, back_s)),
    )?;
    Ok(back_s)
}

fn telemetry_stops() -> Result<Row, String> {
    let (f, _dir) = fly_opposite("--telemetry-loss-after-s 1.0", 75.0)?;
    let lost_s = first_offboard_s(&f)? + INTO_OFFBOARD_S;
    let back_s = fallback_after(&f, lost_s)?;
    let noticed_s = logged(&f, &f.daemon_log, "watchdog: telemetry stale", lost_s - 0.1)
        .ok_or("no watchdog notice")?;
    // The daemon saw no position after the loss, so only the vehicle knows it arrived.
    vehicle_reached(&f)?;
    Row::of(
        &f,
        "telemetry stops (position + attitude, for good)",
        "watchdog: telemetry stale → stream stopped, AUTO.MISSION commanded; passive after",
        format!(
            "notice {:.0}, AUTO.MISSION {:.0}",
            ms(lost_s, noticed_s),
            ms(lost_s, back_s)
        ),
    )
}

fn telemetry_gap() -> Result<Row, String> {
    let (f, _dir) = fly_opposite("--telemetry-loss-after-s 1.0 --telemetry-gap-s 2.0", 75.0)?;
    let lost_s = first_offboard_s(&f)? + INTO_OFFBOARD_S;
    let resumed_s = lost_s + 2.0;
    let back_s = fallback_after(&f, lost_s)?;
    // The intruder is still ahead when the telemetry returns: the daemon engages again.
    let again_s = mode_after(&f, resumed_s, "OFFBOARD", Some("command"))
        .ok_or(format!("no OFFBOARD after the gap: {:?}", modes(&f)))?;
    let engaged_s = logged(&f, &f.daemon_log, "avoiding", resumed_s)
        .ok_or("no new engagement noticed after the gap")?;
    // The fallback flies the mission towards the head-on intruder for the 2 s the daemon is
    // blind; the walk then restarts at the entry node with the intruder ≈ 4 m ahead, which
    // the flight model's b0 holds as a late detection (`initial_belief.late_fraction`).
    reached(&f)?;
    check(
        f.analysis["metrics"]["nmac"] == false,
        format!("NMAC: {}", f.analysis["metrics"]),
    )?;
    Row::of(
        &f,
        "telemetry gap of 2 s, then back",
        format!(
            "watchdog → AUTO.MISSION; fresh again: monitoring, the intruder still in the sector \
             → engaged again. Vehicle: {}",
            timeline(&f, lost_s)
        ),
        format!(
            "AUTO.MISSION {:.0}; after the gap: engaging {:.0}, OFFBOARD {:.0}",
            ms(lost_s, back_s),
            ms(resumed_s, engaged_s),
            ms(resumed_s, again_s)
        ),
    )
}

fn link_flaps() -> Result<Row, String> {
    let (f, _dir) = fly_opposite(
        "--link-flap-after-s 1.0 --link-flap-silent-s 2.0 --link-flap-every-s 4.0 --link-flaps 3",
        75.0,
    )?;
    let down_s = first_offboard_s(&f)? + INTO_OFFBOARD_S;
    // PX4's side: the setpoints stop reaching it, COM_OF_LOSS_T later it holds (AUTO.LOITER,
    // the bench's COM_OBL_RC_ACT 5).
    let (failsafe_s, _) = offboard_loss_failsafe(&f, down_s, "AUTO.LOITER")?;
    let noticed_s = logged(&f, &f.daemon_log, "watchdog: telemetry stale", down_s - 0.1)
        .ok_or("no watchdog notice")?;
    // Back up, PX4 shows its failsafe's AUTO.LOITER, a mode the daemon did not command: it
    // yields. Its fallback request went into the dead link and is not re-sent before a
    // HEARTBEAT has shown the mode, so it cannot land on top of PX4's failsafe.
    let up_s = down_s + 2.0;
    let yielded_s = logged(
        &f,
        &f.daemon_log,
        "pilot took over (AUTO.LOITER)",
        up_s - 0.1,
    )
    .ok_or(format!(
        "the daemon did not yield to PX4's failsafe: {:?}",
        modes(&f)
    ))?;
    check(
        ms(up_s, yielded_s) <= 1500.0,
        format!(
            "yielded {:.0} ms after the link returned",
            ms(up_s, yielded_s)
        ),
    )?;
    check(
        modes(&f).last().is_some_and(|(t, _, _)| *t == failsafe_s),
        format!(
            "a mode change after PX4's failsafe: {}",
            timeline(&f, down_s)
        ),
    )?;
    Row::of(
        &f,
        "onboard link flaps: down both ways 2 s every 4 s, 3 times",
        format!(
            "watchdog: telemetry stale → AUTO.MISSION, lost on the dead link and not re-sent \
             unheard; link back, PX4 in its failsafe AUTO.LOITER: \"pilot took over (AUTO.LOITER)\", hands \
             off; {} messages lost to the outages",
            f.finished.vehicle["dropped_by_faults"]
        ),
        format!(
            "notice {:.0}; PX4 failsafe {:.0} (COM_OF_LOSS_T after the last setpoint); \
             yielded {:.0} after the link returned",
            ms(down_s, noticed_s),
            ms(down_s, failsafe_s),
            ms(up_s, yielded_s)
        ),
    )
}

fn reboot() -> Result<Row, String> {
    let (f, _dir) = fly_opposite("--reboot-after-s 1.0", 25.0)?;
    let reboot_s = mode_after(&f, 0.0, "AUTO.LOITER", Some("reboot"))
        .ok_or(format!("no reboot: {:?}", modes(&f)))?;
    let back_s = reboot_s + REBOOT_DOWNTIME_S;
    let noticed_s = logged(&f, &f.daemon_log, "CAS: autopilot rebooted", reboot_s)
        .ok_or("the daemon did not notice the reboot")?;
    check(
        ms(back_s, noticed_s) <= 500.0,
        format!(
            "reboot noticed {:.0} ms after the autopilot was back",
            ms(back_s, noticed_s)
        ),
    )?;
    let stale = spans(&f).into_iter().filter(|s| s[1] > back_s).count();
    check(
        stale == 0,
        format!(
            "{stale} setpoint stream(s) reached the rebooted autopilot: {:?}",
            spans(&f)
        ),
    )?;
    check(
        modes(&f).last().is_some_and(|(_, _, c)| c == "reboot"),
        format!(
            "the daemon changed the rebooted vehicle's mode: {:?}",
            modes(&f)
        ),
    )?;
    let text = std::fs::read_to_string(&f.finished.log).unwrap_or_default();
    let last: Value = text
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok())
        .unwrap_or_default();
    check(
        last["passive"] == "disarmed" && last["mode"] == "AUTO.LOITER",
        format!("last recorder line: {last}"),
    )?;
    check(
        told_at(&f, "CAS: autopilot rebooted").len() == 1,
        "the pilot was not told of the reboot",
    )?;
    Row::of(
        &f,
        "autopilot reboots (silent 2 s, back disarmed in AUTO.LOITER, time_boot_ms from 0)",
        "watchdog: telemetry stale → AUTO.MISSION (unheard); on the first message after \
              boot \"autopilot rebooted\": vehicle belief, origin and tracks dropped, no stream; \
              passive (disarmed)",
        format!(
            "watchdog {:.0}; reboot noticed {:.0} after the autopilot was back",
            logged(&f, &f.daemon_log, "watchdog", reboot_s).map_or(f64::NAN, |t| ms(reboot_s, t)),
            ms(back_s, noticed_s)
        ),
    )
}

fn offboard_refused() -> Result<Row, String> {
    let (f, _dir) = fly_opposite("--refuse-offboard", 75.0)?;
    check(
        !modes(&f).iter().any(|(_, m, _)| m == "OFFBOARD"),
        format!("OFFBOARD entered: {:?}", modes(&f)),
    )?;
    let refused = f.finished.vehicle["offboard_refused"].as_u64().unwrap_or(0);
    check(refused >= 1, format!("no refusal: {}", f.finished.vehicle))?;
    let engaged_s =
        logged(&f, &f.daemon_log, "avoiding", f64::NEG_INFINITY).ok_or("never engaged")?;
    let said = "OFFBOARD refused: holding in AUTO.LOITER, 5 m";
    let gave_up_s = logged(&f, &f.daemon_log, said, engaged_s)
        .ok_or("the daemon did not give up loudly, holding")?;
    // PX4 holds (commanded), moved aside by DO_REPOSITION, then the mission again.
    let loiter_s = mode_after(&f, gave_up_s - 0.1, "AUTO.LOITER", Some("command"))
        .ok_or(format!("no AUTO.LOITER: {:?}", modes(&f)))?;
    let back_s = mode_after(&f, loiter_s, "AUTO.MISSION", Some("command"))
        .ok_or(format!("not back to the mission: {:?}", modes(&f)))?;
    check(
        f.analysis["metrics"]["nmac"] == false,
        format!("an NMAC: {}", f.analysis["metrics"]),
    )?;
    reached(&f)?;
    Row::of(
        &f,
        "OFFBOARD denied (TEMPORARILY_REJECTED, every time)",
        format!(
            "{refused} requests with backoff, then \"CAS: {said} …, back to mission when \
             clear\" (CRITICAL): AUTO.LOITER, DO_REPOSITION 5 m aside; clear → AUTO.MISSION"
        ),
        format!(
            "gave up {:.0} after engaging; AUTO.LOITER {:.0} after that; mission again {:.1} s later",
            ms(engaged_s, gave_up_s),
            ms(gave_up_s, loiter_s),
            back_s - loiter_s
        ),
    )
}

fn pilot_takeover() -> Result<Row, String> {
    let (f, _dir) = fly_opposite("--pilot-takeover-after-s 1.0", 25.0)?;
    let m = modes(&f);
    let takeover_s =
        mode_after(&f, 0.0, "POSCTL", Some("pilot")).ok_or(format!("no pilot takeover: {m:?}"))?;
    check(
        m.last().is_some_and(|(_, _, c)| c == "pilot"),
        format!("the daemon took control back from the pilot: {m:?}"),
    )?;
    let noticed_s = logged(
        &f,
        &f.daemon_log,
        "pilot took over (POSCTL), hands off",
        takeover_s,
    )
    .ok_or("the daemon did not yield")?;
    let stream_end_s = spans(&f).last().map_or(f64::NAN, |s| s[1]);
    Row::of(
        &f,
        "pilot override (RC to POSCTL) 1 s into OFFBOARD",
        "\"pilot took over (POSCTL), hands off 30 s\": stream stopped, executor reset, no \
              command",
        format!(
            "notice {:.0}, last setpoint {:.0} (the HEARTBEAT shows the mode: ≤ 1 s)",
            ms(takeover_s, noticed_s),
            ms(takeover_s, stream_end_s)
        ),
    )
}

/// True once the recorder log shows the daemon avoiding.
fn avoiding(log: &Path) -> bool {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .contains("\"control\":\"avoiding\"")
}

fn injector_dies() -> Result<Row, String> {
    let dir = tempfile::tempdir().unwrap();
    let s = opposite(dir.path(), "");
    let mut killed_unix_s = None;
    let f = flown(&s, |rig: &mut Rig| {
        if killed_unix_s.is_none() && avoiding(&rig.log) {
            rig.injector.kill();
            killed_unix_s = Some(now_unix_s());
        }
    })?;
    let killed_s = vehicle_s(&f, killed_unix_s, "never avoiding, injector not killed")?;
    offboard_entered_and_left(&f)?;
    let back_s = mode_after(&f, killed_s, "AUTO.MISSION", Some("command")).ok_or(format!(
        "no release after the injector died: {:?}",
        modes(&f)
    ))?;
    reached(&f)?;
    Row::of(
        &f,
        "injector killed (SIGKILL) mid avoidance",
        "the track is propagated, then dropped after traffic.stale_s (3 s): \"clear of …, \
              back to mission\", AUTO.MISSION",
        format!("AUTO.MISSION {:.0}", ms(killed_s, back_s)),
    )
}

/// What the daemon's recorder log held when it was killed.
struct AtKill {
    unix_s: f64,
    lines: u64,
    whole: bool,
    restarted_unix_s: Option<f64>,
    restart_log: Option<std::path::PathBuf>,
}

/// The daemon killed mid avoidance with PX4's `COM_OBL_RC_ACT` = `action` and no RC, as
/// on PX4 SITL: 0 (PX4's default) makes PX4 switch to POSCTL, which cannot run without an
/// RC: it comes down blind; 5 holds in AUTO.LOITER.
fn daemon_killed(action: u8) -> Result<Row, String> {
    let (failsafe, fault) = match action {
        0 => ("POSCTL", "daemon killed (SIGKILL) mid avoidance, restarted 2.5 s later; PX4's default COM_OBL_RC_ACT = 0, no RC"),
        _ => ("AUTO.LOITER", "daemon killed (SIGKILL) mid avoidance, restarted 2.5 s later; COM_OBL_RC_ACT = 5 (Hold), no RC"),
    };
    let dir = tempfile::tempdir().unwrap();
    let mut s = opposite(dir.path(), &format!("--com-obl-rc-act {action}"));
    if action == 0 {
        // The shipped configuration refuses to take control on PX4's default without an RC
        // (daemon_core, the pymavlink peer); to fly what PX4 then does, this one accepts it.
        let shipped = std::fs::read_to_string(&s.config).unwrap();
        assert!(shipped.contains("\naccept = []\n"));
        let accepting = dir.path().join("accepting.toml");
        let text = shipped.replace("\naccept = []\n", "\naccept = [\"COM_OBL_RC_ACT\"]\n");
        std::fs::write(&accepting, text).unwrap();
        s.config = accepting;
    }
    // Room for the blind descent (10 m at 0.7 m/s) and the disarm after it.
    s.max_s = 40.0;
    let mut kill: Option<AtKill> = None;
    let mut restart_error = None;
    let f = flown(&s, |rig: &mut Rig| match kill.as_mut() {
        None if avoiding(&rig.log) => {
            rig.daemon.kill();
            let text = std::fs::read_to_string(&rig.log).unwrap_or_default();
            kill = Some(AtKill {
                unix_s: now_unix_s(),
                lines: text.lines().count() as u64,
                whole: text.ends_with('\n')
                    && text
                        .lines()
                        .all(|l| serde_json::from_str::<Value>(l).is_ok()),
                restarted_unix_s: None,
                restart_log: None,
            });
        }
        // PX4's failsafe has had its second; systemd would restart the daemon about now.
        Some(k) if k.restarted_unix_s.is_none() && now_unix_s() - k.unix_s >= 2.5 => {
            match rig.restart_daemon() {
                Ok(log) => k.restart_log = Some(log),
                Err(e) => restart_error = Some(format!("{e:#}")),
            }
            k.restarted_unix_s = Some(now_unix_s());
        }
        _ => {}
    })?;
    if let Some(e) = restart_error {
        return Err(e);
    }
    let k = kill.ok_or("never avoiding, daemon not killed")?;
    let killed_s = vehicle_s(&f, Some(k.unix_s), "")?;
    let restarted_s = vehicle_s(&f, k.restarted_unix_s, "not restarted")?;
    let (failsafe_s, last_sp) = offboard_loss_failsafe(&f, killed_s - 0.2, failsafe)?;
    // The restarted daemon finds the failsafe's mode, one it did not command: it stays
    // passive.
    check(
        modes(&f).last().is_some_and(|(t, _, _)| *t == failsafe_s),
        format!("a mode change after the restart: {:?}", modes(&f)),
    )?;
    check(
        spans(&f).iter().all(|s| s[0] < restarted_s),
        format!("the restarted daemon streamed: {:?}", spans(&f)),
    )?;
    check(
        k.whole,
        format!("the log at the kill ({} lines) holds a torn line", k.lines),
    )?;
    let text = std::fs::read_to_string(&f.finished.log).unwrap_or_default();
    let after: Vec<Value> = text
        .lines()
        .skip(k.lines as usize)
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    check(
        after
            .iter()
            .all(|l| l["control"] == "idle" && l["passive"].is_string())
            && after
                .iter()
                .any(|l| l["passive"] == format!("not in mission ({failsafe})")),
        format!("the restarted daemon's lines: {after:?}"),
    )?;
    let restart_log =
        std::fs::read_to_string(k.restart_log.unwrap_or_default()).unwrap_or_default();
    check(
        !restart_log.contains("CAS: intruder"),
        "the restarted daemon engaged",
    )?;
    // Restarted beside the intruder: its reference point comes with the first position
    // telemetry (≤ 33 ms after start at 30 Hz), and a report that beats it waits for it, so
    // none is refused for want of one (on real PX4 every report was, for 1–4 s).
    let no_origin = f.finished.daemon["rejected"]["no_origin"].as_u64();
    check(
        no_origin == Some(0),
        format!("the restarted daemon refused reports as no_origin: {no_origin:?}"),
    )?;
    let up = format!("CAS: px4-cas up, passive: not in mission ({failsafe})");
    check(
        restart_log.contains(&up),
        "the restarted daemon did not announce itself as passive",
    )?;
    // Both starts said what losing the daemon does with COM_OBL_RC_ACT 0, and the vehicle
    // (the ground station's side of the link) heard it; with 5, nothing was said of it.
    let warning = "CAS: PX4 COM_OBL_RC_ACT=0 (Position) without RC: losing px4-cas, PX4 descends blind and lands; set 5 (Hold) (accepted in px4.accept)";
    let heard = f.finished.vehicle["statustexts"]
        .as_array()
        .map_or(0, |t| t.iter().filter(|t| t[1] == warning).count());
    let said = [&f.daemon_log, &restart_log]
        .iter()
        .filter(|log| log.contains("COM_OBL_RC_ACT=0"))
        .count();
    check(
        (heard, said) == if action == 0 { (2, 2) } else { (0, 0) },
        format!(
            "COM_OBL_RC_ACT {action}: the warning heard {heard} times, logged at {said} starts"
        ),
    )?;
    let warned = if action == 0 {
        format!("at each start \"{warning}\"; ")
    } else {
        String::new()
    };
    let landed = f.finished.vehicle["landed_s"].is_number();
    check(
        landed == (action == 0),
        format!("landed: {landed} with COM_OBL_RC_ACT {action}"),
    )?;
    let px4 = if action == 0 {
        "PX4's failsafe: POSCTL, which cannot run without an RC: it descends at 0.7 m/s, lands and disarms"
    } else {
        "PX4's failsafe: AUTO.LOITER, holding position and height"
    };
    let records = records_intact(&f, k.lines)?;
    Ok(Row {
        fault,
        did: format!(
            "{warned}nothing (killed); {px4}; the restarted daemon says \"{up}\", stays passive, sends \
             no setpoint or command, refuses no ADS-B report for want of an origin; {} lines \
             logged up to the kill, none torn",
            k.lines
        ),
        reaction: format!(
            "PX4 failsafe {:.0} after the kill ({:.0} after the last setpoint)",
            ms(killed_s, failsafe_s),
            ms(last_sp, failsafe_s)
        ),
        ended: ended(&f),
        records,
    })
}

/// `systemctl stop` mid avoidance, the intruder still near: the daemon finishes the
/// manoeuvre (handing back to the mission into the intruder is what gave an NMAC on real
/// PX4), then hands back and exits 0.
fn daemon_terminated() -> Result<Row, String> {
    let dir = tempfile::tempdir().unwrap();
    let s = opposite(dir.path(), "");
    let (mut avoiding_unix_s, mut term_unix_s) = (None, None);
    let f = flown(&s, |rig: &mut Rig| {
        if avoiding_unix_s.is_none() && avoiding(&rig.log) {
            avoiding_unix_s = Some(now_unix_s());
        }
        if term_unix_s.is_none()
            && avoiding_unix_s.is_some_and(|t| now_unix_s() >= t + INTO_OFFBOARD_S)
        {
            rig.daemon.terminate();
            term_unix_s = Some(now_unix_s());
        }
    })?;
    let term_s = vehicle_s(&f, term_unix_s, "never avoiding, daemon not stopped")?;
    let told = told_at(&f, "CAS: stopping after this avoidance");
    check(
        told.iter().any(|t| *t >= term_s - 0.05),
        format!("no \"stopping after this avoidance\" after the TERM: {told:?}"),
    )?;
    let back_s = mode_after(&f, term_s, "AUTO.MISSION", Some("command"))
        .ok_or(format!("not handed back after the TERM: {:?}", modes(&f)))?;
    check(
        f.finished.daemon["settled_on_exit"] == true,
        format!("not settled on exit: {}", f.finished.daemon),
    )?;
    // The recorder log ends at the daemon's exit, after the intruder had passed (the
    // policy released: "clear of …"); the vehicle goes on to the destination.
    check(
        f.analysis["metrics"]["nmac"] == false,
        format!("NMAC: {}", f.analysis["metrics"]),
    )?;
    vehicle_reached(&f)?;
    Row::of(
        &f,
        "daemon stopped (SIGTERM, `systemctl stop`) 1 s into the avoidance, intruder near",
        "\"CAS: stopping after this avoidance, <=20 s\" (WARNING); the policy flies on until it \
         releases (\"clear of …, back to mission\"), AUTO.MISSION, exit 0 settled",
        format!("AUTO.MISSION {:.0} after the TERM", ms(term_s, back_s)),
    )
}

fn disk_full() -> Result<Row, String> {
    let dir = tempfile::tempdir().unwrap();
    let mut s = opposite(dir.path(), "");
    s.recorder = Some("/dev/full".into());
    let f = flown(&s, |_| {})?;
    let v = &f.finished.vehicle;
    check(
        v["reached_s"].is_number(),
        format!("destination not reached: {:?}", modes(&f)),
    )?;
    offboard_entered_and_left(&f)?;
    let ticks = f.finished.daemon["ticks"].as_u64().unwrap_or(0);
    let records = &f.finished.daemon["records"];
    check(
        ticks > 0 && records["lost"].as_u64() == Some(ticks) && records["written"] == 0,
        format!("{ticks} ticks, recorder {records}"),
    )?;
    let errors = f.daemon_log.matches("flight recorder cannot write").count();
    let told_s = told_at(&f, "recorder write failed");
    let statustexts = told_s.len();
    check(
        errors == 1 && statustexts == 1,
        format!("{errors} recorder error lines and {statustexts} STATUSTEXTs, expected one each"),
    )?;
    let running_s =
        logged(&f, &f.daemon_log, "px4-cas running", f64::NEG_INFINITY).ok_or("no running line")?;
    let error_s = logged(&f, &f.daemon_log, "flight recorder cannot write", running_s)
        .ok_or("no recorder error")?;
    Ok(Row {
        fault: "recorder disk full (recorder.path = /dev/full: ENOSPC)",
        did: format!(
            "flies on; one ERROR line and one STATUSTEXT; backlog in memory (peak {}); summary: \
             {} of {ticks} records lost",
            records["waiting_peak"], records["lost"]
        ),
        reaction: format!(
            "error {:.0} after start (the first tick); STATUSTEXT held until PX4 talked, \
             heard {:.0} after the vehicle booted",
            ms(running_s, error_s),
            told_s.first().map_or(f64::NAN, |t| t * 1000.0)
        ),
        ended: ended(&f),
        records: "none written (the disk is full); lost records counted, none torn".into(),
    })
}

/// A MAVLink HEARTBEAT frame as PX4 sends it.
fn px4_heartbeat() -> Vec<u8> {
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};
    let mut buf = vec![];
    let header = mavlink::MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    mavlink::write_v2_msg(
        &mut buf,
        header,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    )
    .unwrap();
    buf
}

/// `px4-cas run` on a policy spoilt by `spoil`: must exit non-zero within seconds, naming
/// the file and what is wrong, without a datagram to a vehicle that talks to it.
fn refuses(spoil: fn(&[u8]) -> Vec<u8>, expect: &str) -> Result<(f64, String), String> {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(root().join("policies/flight.json")).unwrap();
    let policy = dir.path().join("flight.json");
    std::fs::write(&policy, spoil(&good)).unwrap();
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle
        .set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let daemon_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let text = std::fs::read_to_string(root().join("config/px4-cas.toml")).unwrap();
    let mut config: toml::Table = text.parse().unwrap();
    config["links"]["autopilot"]["address"] = format!("udpin:127.0.0.1:{daemon_port}").into();
    config["policy"]["file"] = policy.display().to_string().into();
    config["policy"]["model"] = root()
        .join("config/model-flight.toml")
        .display()
        .to_string()
        .into();
    let log = dir.path().join("flight.jsonl");
    config["recorder"]["path"] = log.display().to_string().into();
    let config_path = dir.path().join("px4-cas.toml");
    std::fs::write(&config_path, toml::to_string(&config).unwrap()).unwrap();
    let started = Instant::now();
    let mut child = Command::new(EXE)
        .args(["run", "--config"])
        .arg(&config_path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let reaped = Reaper(&mut child);
    let mut heard = 0;
    let status = loop {
        let _ = vehicle.send_to(&px4_heartbeat(), ("127.0.0.1", daemon_port));
        let mut buf = [0u8; 512];
        if vehicle.recv_from(&mut buf).is_ok() {
            heard += 1;
        }
        if let Some(status) = reaped.0.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        if started.elapsed() > Duration::from_secs(10) {
            return Err("px4-cas run did not exit within 10 s".into());
        }
    };
    let exited_ms = started.elapsed().as_secs_f64() * 1000.0;
    let mut stderr = String::new();
    if let Some(mut e) = reaped.0.stderr.take() {
        use std::io::Read as _;
        let _ = e.read_to_string(&mut stderr);
    }
    check(
        !status.success(),
        format!("exit {status} on a corrupt policy"),
    )?;
    check(
        stderr.contains(&policy.display().to_string()) && stderr.contains(expect),
        format!("the error does not say where and what ({expect:?}): {stderr}"),
    )?;
    check(heard == 0, format!("{heard} datagrams reached the vehicle"))?;
    check(!log.exists(), "the recorder file was created")?;
    let first = stderr
        .lines()
        .next()
        .unwrap_or("")
        .replace(&dir.path().display().to_string(), "…");
    Ok((exited_ms, first))
}

/// Kills and reaps the child when dropped (a failing check must not leave it running).
struct Reaper<'a>(&'a mut std::process::Child);

impl Drop for Reaper<'_> {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn truncated(good: &[u8]) -> Vec<u8> {
    good[..good.len() / 2].to_vec()
}

/// One bit flipped in the first successor index of the node table ('2' 0x32 ↔ '3' 0x33, …):
/// still valid JSON and a valid graph, so only the file's digest tells.
fn bit_flipped(good: &[u8]) -> Vec<u8> {
    let mut bad = good.to_vec();
    let next = String::from_utf8_lossy(good).find("\"next\": [").unwrap();
    let at = next + good[next..].iter().position(u8::is_ascii_digit).unwrap();
    bad[at] ^= 0x01;
    bad
}

fn corrupt_policy() -> Result<Row, String> {
    let (truncated_ms, truncated_error) = refuses(truncated, "the file is truncated")?;
    let (flipped_ms, flipped_error) = refuses(bit_flipped, "corrupted or edited")?;
    Ok(Row {
        fault: "corrupt policy file at start-up (truncated at half; one bit flipped in a \
                successor index)",
        did: format!(
            "refuses to start, exit 1, nothing sent to a vehicle that talks to it, no recorder \
             file: `{truncated_error}` / `{flipped_error}`"
        ),
        reaction: format!("exits {truncated_ms:.0} / {flipped_ms:.0} after start"),
        ended: "untouched".into(),
        records: "none (never started)".into(),
    })
}

#[test]
fn faults_end_to_end() {
    let _flying = flight::one_flying_test_at_a_time();
    type Case = fn() -> Result<Row, String>;
    let cases: [(&str, Case); 12] = [
        ("1 telemetry stops", telemetry_stops),
        ("2 telemetry gap", telemetry_gap),
        ("3 link flaps", link_flaps),
        ("4 reboot", reboot),
        ("5 OFFBOARD denied", offboard_refused),
        ("6 pilot override", pilot_takeover),
        ("7 injector dies", injector_dies),
        ("8 daemon killed", || daemon_killed(0)),
        ("9 corrupt policy", corrupt_policy),
        ("10 disk full", disk_full),
        ("11 daemon stopped", daemon_terminated),
        ("12 daemon killed, Hold", || daemon_killed(5)),
    ];
    let start = Instant::now();
    let count = cases.len();
    let mut failures = vec![];
    println!("| fault | what the daemon did | reaction (ms from the fault) | vehicle ended in | recorded data |");
    println!("|---|---|---|---|---|");
    // Six real-time flights at once (18 processes on 2 cores) leave the daemons their
    // timing; twelve at once starved one into never engaging.
    for wave in cases.chunks(WAVE) {
        let handles: Vec<_> = wave
            .iter()
            .map(|&(name, case)| (name, std::thread::spawn(case)))
            .collect();
        for (name, h) in handles {
            match h.join() {
                Ok(Ok(r)) => println!(
                    "| {} | {} | {} | {} | {} |",
                    r.fault, r.did, r.reaction, r.ended, r.records
                ),
                Ok(Err(e)) => failures.push(format!("{name}: {e}")),
                Err(_) => failures.push(format!("{name}: panicked")),
            }
        }
    }
    println!("{count} faults in {:.1} s", start.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn rfc3339_stamps_become_unix_seconds() {
    assert_eq!(unix_s("1970-01-01T00:00:01.5Z"), Some(1.5));
    assert_eq!(unix_s("2026-12-15T00:00:00Z"), Some(1_797_292_800.0));
    assert_eq!(unix_s("2024-02-29T12:00:00Z"), Some(1_709_208_000.0));
    assert_eq!(unix_s("garbage"), None);
}
