//! The daemon's logic as a sans-IO state machine (ARCHITECTURE.md rule 2).
//!
//! [`Daemon::handle`] takes one decoded MAVLink message with its sender's ids and the
//! current time; [`Daemon::poll`] takes the current time and runs what is due (the decision
//! tick, the setpoint stream, mode-request retries, the watchdog, our HEARTBEAT). Both append
//! what is to be sent and recorded to an [`Outputs`]; nothing here reads a clock or touches a
//! socket, so the tests drive it at full speed with a simulated clock.
//!
//! Control: `Idle` → (a detection while eligible) `Engaging`: setpoints stream for
//! `prestream_s`, then DO_SET_MODE OFFBOARD, confirmed by the HEARTBEAT's mode → `Avoiding`:
//! the shared executor walks the policy graph, the shared guidance gives each step's
//! setpoint → (release) `Releasing`: DO_SET_MODE AUTO.MISSION, streaming the last setpoint
//! until the HEARTBEAT confirms → `Idle`. A 3-D policy's climbs, descents and holds move the
//! setpoint's altitude too, never below the `[floor]`; its release first flies back to the
//! mission's altitude (towards the mission's waypoint, altitude kept while an intruder is
//! seen), and hands back once there. A mode change we did not command → `Holdoff`
//! (hands off for `pilot_holdoff_s`); a stale input or a late loop → the watchdog stops the
//! stream and commands the fallback mode. Every mode request is retried with backoff a
//! bounded number of times, then given up loudly. An autopilot whose clock went back
//! rebooted: everything believed about it is dropped and the daemon starts over, passive.

use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, MavSeverity};

use super::config::{DaemonConfig, Mode};
use super::frames::{ned_from_paper, project, reproject, yaw_from_heading, Px4Mode};
use super::messages::{self, Setpoint, StatusTexts, Threat};
use super::mode_rate::ModeRate;
use super::px4_settings::{Hazard, Px4Settings};
use super::record::{ThreatRecord, TickRecord, TrackRecord, WatchdogRecord};
use super::reference::StepReference;
use super::traffic::{track_name, Track, TrafficTable};
use super::vehicle::Vehicle;
use crate::cas::classifier::{classify, Classification, Intruder, Own};
use crate::cas::executor::McviExecutor;
use crate::cas::guidance::Guidance;
use crate::cas::{Avoidance, Command};
use crate::encounter::geometry::{Observation, Pose, Turn};
use crate::encounter::params::Nearest;
use crate::encounter::policy::EncounterPolicy;
use crate::encounter::sensor::NOT_DETECTED;
use crate::encounter::vertical::Manoeuvre;

/// A message's sender.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sender {
    pub system_id: u8,
    pub component_id: u8,
}

/// Where an outgoing message goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dest {
    /// Commands and setpoints: the autopilot link only.
    Autopilot,
    /// Reports (HEARTBEAT, STATUSTEXT, COLLISION): every link.
    All,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Outgoing {
    pub to: Dest,
    pub message: MavMessage,
}

/// A state change worth a log line (also sent as STATUSTEXT).
#[derive(Clone, Debug, PartialEq)]
pub struct Notice {
    pub severity: MavSeverity,
    pub text: String,
}

/// What one call produced.
#[derive(Clone, Debug, Default)]
pub struct Outputs {
    pub messages: Vec<Outgoing>,
    pub notices: Vec<Notice>,
    pub records: Vec<TickRecord>,
}

impl Outputs {
    pub fn clear(&mut self) {
        self.messages.clear();
        self.notices.clear();
        self.records.clear();
    }
}

/// Who is flying.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Control {
    /// PX4 flies its mission; we watch.
    Idle,
    /// Streaming setpoints, OFFBOARD requested (or about to be).
    Engaging,
    /// PX4 in OFFBOARD on our request, flying our setpoints.
    Avoiding,
    /// Handing back: `target` requested; the stream goes on until PX4 confirms, unless the
    /// watchdog stopped it.
    Releasing { target: Px4Mode, streaming: bool },
    /// Hands off until `until_s` (pilot override, or a request given up).
    Holdoff { until_s: f64 },
    /// PX4 refused OFFBOARD: it holds in `offboard.denied_mode` on our request (moved aside
    /// when that is AUTO.LOITER); back to the mission once clear.
    Holding,
}

impl Control {
    pub fn name(self) -> &'static str {
        match self {
            Control::Idle => "idle",
            Control::Engaging => "engaging",
            Control::Avoiding => "avoiding",
            Control::Releasing { .. } => "releasing",
            Control::Holdoff { .. } => "holdoff",
            Control::Holding => "holding",
        }
    }
}

/// A DO_SET_MODE in flight.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ModeRequest {
    target: Px4Mode,
    /// Attempts sent so far.
    sent: u32,
    /// The attempt whose rejection was handled (PX4 sends each COMMAND_ACK twice).
    rejected: u32,
    /// When the last attempt went out.
    sent_s: f64,
    /// When to send the next attempt (or give up, once all are spent).
    due_s: f64,
}

impl ModeRequest {
    /// A request for `target` whose first attempt goes out at `due_s`.
    fn new(target: Px4Mode, due_s: f64) -> ModeRequest {
        ModeRequest {
            target,
            sent: 0,
            rejected: 0,
            sent_s: f64::NEG_INFINITY,
            due_s,
        }
    }
}

/// Why the watchdog tripped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trip {
    TelemetryStale,
    LinkSilent,
    TickOverrun,
}

impl Trip {
    pub fn name(self) -> &'static str {
        match self {
            Trip::TelemetryStale => "telemetry stale",
            Trip::LinkSilent => "link silent",
            Trip::TickOverrun => "tick overrun",
        }
    }
}

/// What a command would do, for advisory texts.
fn advice(command: Command) -> String {
    match command {
        Command::Bank(t) => format!("turn {}", t.name()),
        Command::Manoeuvre(m) => m.name().to_string(),
        Command::Release => "return to the mission's altitude".to_string(),
    }
}

fn side(o: Observation) -> &'static str {
    match o {
        Observation::Left => "LEFT",
        Observation::Right => "RIGHT",
        Observation::None => "none",
    }
}

/// The flight daemon's state.
pub struct Daemon {
    config: DaemonConfig,
    range_m: f64,
    /// The model's speed: own motion for the sensor until the vehicle reports a velocity.
    speed_mps: f64,
    executor: McviExecutor,
    guidance: Guidance,
    pub vehicle: Vehicle,
    pub traffic: TrafficTable,
    control: Control,
    request: Option<ModeRequest>,
    /// The step being streamed, if any.
    stream: Option<StepReference>,
    /// The mission's altitude (LOCAL_NED down) when the daemon took over: plane policies
    /// hold it, a 3-D policy's altitudes are relative to it and its release returns to it.
    mission_down_m: f64,
    /// The mission's course then (paper-frame heading), and its waypoint (paper frame, as
    /// PX4 last reported it in AUTO.MISSION): a 3-D return flies to the waypoint, along the
    /// course without one.
    mission_course_rad: f64,
    mission_waypoint: Option<(f64, f64)>,
    /// The lowest altitude a 3-D policy may command, relative to the mission's (≤ 0), and
    /// above home (if known), m.
    floor_z_m: f64,
    floor_up_m: Option<f64>,
    /// What the last STATUSTEXT said the vertical manoeuvre was ("climbing", ...).
    doing: Option<&'static str>,
    /// Whether this engagement has said that the floor stops its descent (said once: a
    /// policy held at the floor asks to descend again after each turn or return).
    floor_said: bool,
    next_setpoint_s: f64,
    next_heartbeat_s: f64,
    next_decision_s: Option<f64>,
    last_poll_s: Option<f64>,
    /// The worst gap between two polls since the last decision tick.
    worst_gap_s: f64,
    /// The (threat, side) last reported, so that reports go out on changes only.
    reported: Option<(u32, Observation)>,
    last_trip: Option<Trip>,
    shutting_down: bool,
    /// Shutting down mid-avoidance with an intruder near: the manoeuvre goes on until the
    /// policy releases, or until this time, when PX4 is told to hold.
    finish_by_s: Option<f64>,
    /// Numbers our chunked STATUSTEXTs.
    texts: StatusTexts,
    /// What we told the ground station since the last recorder line, for the next one.
    unrecorded: Vec<String>,
    /// Why we were passive when we last said so (`None` inside: monitoring); `None` until
    /// the first announcement, made once the autopilot is heard and its settings read.
    announced: Option<Option<String>>,
    /// PX4's failsafe settings, read at start (docs/safety.md).
    pub settings: Px4Settings,
    /// The hazards last said; `None` until the settings check first settled.
    hazards_said: Option<Vec<Hazard>>,
    /// The request for CURRENT_MODE at `offboard.mode_rate_hz`.
    mode_rate: ModeRate,
    /// Since when setpoints (an engagement's, or the warm "hold here" stream) have gone out
    /// without a break.
    stream_since_s: Option<f64>,
    /// The last hand-back to the mission: when, and how near the nearest intruder was, m.
    released: Option<(f64, f64)>,
    /// The intruder a release waits for (closing in within `offboard.release_clear_m`).
    waiting_for: Option<u32>,
    /// The turn of the last step streamed: the side to move to if OFFBOARD is refused.
    last_turn: Option<Turn>,
    /// Holding after a refused OFFBOARD: the DO_REPOSITION to send once PX4 holds.
    sidestep: Option<MavMessage>,
}

/// What a shutdown does, so that the shell gives it the time it needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shutdown {
    /// Hands back (to the mission) at once, or holds nothing: at most
    /// `offboard.shutdown_timeout_s` for PX4 to confirm.
    HandBack,
    /// Finishes the manoeuvre against an intruder within the detection range for at most
    /// `within_s`, then holds (AUTO.LOITER); the confirmation's timeout comes on top.
    Finish { within_s: f64 },
}

impl Shutdown {
    /// How long the shell waits for [`Daemon::settled`] before it gives up.
    pub fn budget_s(self, confirm_timeout_s: f64) -> f64 {
        match self {
            Shutdown::HandBack => confirm_timeout_s,
            Shutdown::Finish { within_s } => within_s + confirm_timeout_s,
        }
    }
}

impl Daemon {
    /// A daemon flying `policy` (already checked) with `config` (already validated).
    pub fn new(config: &DaemonConfig, policy: Arc<EncounterPolicy>) -> Daemon {
        let params = policy.model.params().clone();
        Daemon {
            config: config.clone(),
            range_m: params.sensor.detection_range_m,
            speed_mps: params.dynamics.speed_mps,
            guidance: Guidance::new(&params),
            executor: McviExecutor::new(policy),
            vehicle: Vehicle::default(),
            traffic: TrafficTable::new(&config.traffic),
            control: Control::Idle,
            request: None,
            stream: None,
            mission_down_m: 0.0,
            mission_course_rad: 0.0,
            mission_waypoint: None,
            floor_z_m: 0.0,
            floor_up_m: None,
            doing: None,
            floor_said: false,
            next_setpoint_s: 0.0,
            next_heartbeat_s: 0.0,
            next_decision_s: None,
            last_poll_s: None,
            worst_gap_s: 0.0,
            reported: None,
            last_trip: None,
            shutting_down: false,
            finish_by_s: None,
            texts: StatusTexts::default(),
            unrecorded: Vec::new(),
            announced: None,
            settings: Px4Settings::new(
                config.watchdog.tick_overrun_s + 1.0 / config.offboard.setpoint_rate_hz,
            ),
            hazards_said: None,
            mode_rate: ModeRate::new(config.offboard.mode_rate_hz),
            stream_since_s: None,
            released: None,
            waiting_for: None,
            last_turn: None,
            sidestep: None,
        }
    }

    pub fn control(&self) -> Control {
        self.control
    }

    fn advisory(&self) -> bool {
        self.config.mode == Mode::Advisory
    }

    /// True when the daemon neither holds nor is taking or handing back control: what a
    /// shutdown waits for.
    pub fn settled(&self) -> bool {
        matches!(
            self.control,
            Control::Idle | Control::Holdoff { .. } | Control::Holding
        )
    }

    /// Takes in one message.
    pub fn handle(&mut self, now: Duration, from: Sender, message: &MavMessage, out: &mut Outputs) {
        let now_s = now.as_secs_f64();
        let ours = Sender {
            system_id: self.config.identity.system_id,
            component_id: self.config.identity.component_id,
        };
        let autopilot = Sender {
            system_id: self.config.vehicle.system_id,
            component_id: self.config.vehicle.component_id,
        };
        if from == ours {
            return;
        }
        if let MavMessage::ADSB_VEHICLE(report) = message {
            let origin = self.vehicle.origin.map(|(o, _)| o);
            let own = self.vehicle.pose().map(|p| (p.x_m, p.y_m));
            // A rejected report is as if it had not arrived; the table counts it by reason.
            // Implausible traffic never trips the watchdog: a spoofer could otherwise force
            // the fallback at will (docs/safety.md).
            let _ = self.traffic.update(now_s, origin, own, report);
            return;
        }
        if let MavMessage::OPEN_DRONE_ID_LOCATION(location) = message {
            let origin = self.vehicle.origin.map(|(o, _)| o);
            let own = self.vehicle.pose().map(|p| (p.x_m, p.y_m));
            // Remote ID heard from another aircraft: the same rules, counted the same way.
            let _ = self.traffic.update_remote_id(now_s, origin, own, location);
            return;
        }
        if let MavMessage::OPEN_DRONE_ID_BASIC_ID(basic_id) = message {
            let _ = self.traffic.update_basic_id(now_s, basic_id);
            return;
        }
        if from != autopilot {
            return;
        }
        if let Some((before_ms, now_ms)) = self.vehicle.rebooted_by(message) {
            self.on_reboot(before_ms, now_ms, out);
        }
        let mode_before = self.vehicle.mode;
        self.vehicle.update(now_s, message);
        self.settings.update(message);
        if let (Some((origin, _)), true) = (self.vehicle.origin, self.traffic.held() > 0) {
            let own = self.vehicle.pose().map(|p| (p.x_m, p.y_m));
            self.traffic.take_held(now_s, origin, own);
        }
        let to_us = |ack: &mavlink::dialects::common::COMMAND_ACK_DATA| {
            ack.target_system == 0
                || (ack.target_system == ours.system_id
                    && ack.target_component == ours.component_id)
        };
        match message {
            MavMessage::HEARTBEAT(_) | MavMessage::CURRENT_MODE(_) => {
                self.on_mode_report(now_s, mode_before, out)
            }
            MavMessage::COMMAND_ACK(ack)
                if ack.command == MavCmd::MAV_CMD_DO_SET_MODE && to_us(ack) =>
            {
                self.on_ack(now_s, ack.result, out)
            }
            MavMessage::COMMAND_ACK(ack)
                if ack.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && to_us(ack) =>
            {
                if let Some(text) = self.mode_rate.on_ack(ack.result) {
                    self.notify(out, MavSeverity::MAV_SEVERITY_WARNING, text);
                }
            }
            _ => {}
        }
    }

    /// Runs what is due at `now`.
    pub fn poll(&mut self, now: Duration, out: &mut Outputs) {
        let now_s = now.as_secs_f64();
        if let Some(last) = self.last_poll_s {
            self.worst_gap_s = self.worst_gap_s.max(now_s - last);
        }
        self.last_poll_s = Some(now_s);
        if now_s >= self.next_heartbeat_s {
            let active = self.stream.is_some() && !self.advisory();
            self.send(Dest::All, messages::heartbeat(active), out);
            self.next_heartbeat_s = now_s + 1.0;
        }
        if let Control::Holdoff { until_s } = self.control {
            if now_s >= until_s {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    "CAS: hold-off over, monitoring",
                );
                self.control = Control::Idle;
            }
        }
        self.finish_or_hold(now_s, out);
        self.check_settings(now_s, out);
        self.ask_mode_rate(now_s, out);
        self.watchdog(now_s, out);
        self.drive_request(now_s, out);
        let next_decision_s = *self.next_decision_s.get_or_insert(now_s);
        let due = now_s >= next_decision_s;
        if due || self.new_detection(now_s) {
            // A first detection comes before its schedule: not late.
            let late_s = if due { now_s - next_decision_s } else { 0.0 };
            self.decide(now_s, late_s, out);
            // A first detection starts the sensor period afresh, so the reaction does not
            // wait for the phase of the clock; the policy's observations stay one period
            // apart from there.
            let period_s = self.config.decision.period_s;
            self.next_decision_s = Some(if due {
                next_decision_s + period_s
            } else {
                now_s + period_s
            });
            self.worst_gap_s = 0.0;
        }
        self.stream_setpoint(now_s, out);
    }

    /// SIGTERM/SIGINT: take nothing new, and hand back if we hold (or are taking) OFFBOARD.
    /// Without an intruder within the detection range, to the mission at once. With one,
    /// handing back would fly the mission into it (as it did on real PX4), so the manoeuvre
    /// goes on for at most `offboard.shutdown_finish_s`: the policy's release hands back to
    /// the mission as always, and at the deadline PX4 is told to hold (AUTO.LOITER) where
    /// the manoeuvre brought it. The shell polls until [`Daemon::settled`] or the returned
    /// plan's budget.
    pub fn shutdown(&mut self, now: Duration, out: &mut Outputs) -> Shutdown {
        let now_s = now.as_secs_f64();
        self.shutting_down = true;
        if !matches!(self.control, Control::Engaging | Control::Avoiding) {
            return Shutdown::HandBack;
        }
        let within_s = self.config.offboard.shutdown_finish_s;
        match self.nearest_intruder_m(now_s) {
            Some(d) if d <= self.range_m && within_s > 0.0 => {
                tracing::info!(
                    distance_m = d,
                    within_s,
                    "shutdown: finishing the avoidance first"
                );
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("CAS: stopping after this avoidance, <={within_s:.0} s"),
                );
                self.finish_by_s = Some(now_s + within_s);
                Shutdown::Finish { within_s }
            }
            nearest => {
                self.hand_back_for_shutdown(now_s, nearest, out);
                Shutdown::HandBack
            }
        }
    }

    /// Shutting down with no time left to avoid: hold (AUTO.LOITER) if the nearest intruder
    /// is within the detection range, else back to the mission.
    fn hand_back_for_shutdown(&mut self, now_s: f64, nearest_m: Option<f64>, out: &mut Outputs) {
        let (target, text) = match nearest_m {
            Some(d) if d <= self.range_m => (
                Px4Mode::LOITER,
                format!("CAS: stopping, intruder {d:.0} m: holding (LOITER)"),
            ),
            _ => (
                Px4Mode::MISSION,
                "CAS: shutting down, back to mission".to_string(),
            ),
        };
        self.notify(out, MavSeverity::MAV_SEVERITY_WARNING, text);
        self.finish_by_s = None;
        self.executor.reset();
        self.release(now_s, target, true);
    }

    /// Shutting down mid-avoidance: once the manoeuvre is over the plan is done; at its
    /// deadline, hold if the intruder is still near, else hand back to the mission.
    fn finish_or_hold(&mut self, now_s: f64, out: &mut Outputs) {
        let Some(by_s) = self.finish_by_s else {
            return;
        };
        if !matches!(self.control, Control::Engaging | Control::Avoiding) {
            self.finish_by_s = None;
        } else if now_s >= by_s {
            let nearest = self.nearest_intruder_m(now_s);
            self.hand_back_for_shutdown(now_s, nearest, out);
        }
    }

    /// Reads PX4's failsafe settings once the autopilot is heard (PARAM_REQUEST_READ goes
    /// out in advisory mode too: it reads, it commands nothing), and says every hazard and
    /// unknown once the check settles, then every hazard that appears later (a parameter
    /// changed, the RC lost).
    fn check_settings(&mut self, now_s: f64, out: &mut Outputs) {
        if self.vehicle.heartbeat_s.is_none() {
            return;
        }
        let target = (
            self.config.vehicle.system_id,
            self.config.vehicle.component_id,
        );
        for message in self.settings.requests(now_s, target) {
            out.messages.push(Outgoing {
                to: Dest::Autopilot,
                message,
            });
        }
        if self.settings.pending(now_s) {
            return;
        }
        let hazards = self.settings.hazards();
        let first = self.hazards_said.is_none();
        let said = self.hazards_said.take().unwrap_or_default();
        for hazard in hazards.iter().filter(|h| !said.contains(h)) {
            let accepted = self.accepted(hazard);
            let text = if accepted {
                format!("CAS: PX4 {} (accepted in px4.accept)", hazard.text)
            } else {
                format!("CAS: PX4 {}; passive until then", hazard.text)
            };
            tracing::warn!(parameter = hazard.param.name(), accepted, "{}", hazard.text);
            self.notify(out, MavSeverity::MAV_SEVERITY_WARNING, text);
        }
        if first {
            for unknown in self.settings.unknowns(now_s) {
                tracing::warn!("{unknown}");
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("CAS: {unknown}"),
                );
            }
        }
        self.hazards_said = Some(hazards);
    }

    /// Asks PX4 once per boot for CURRENT_MODE at `offboard.mode_rate_hz` (`mode_rate`),
    /// once the autopilot is heard.
    fn ask_mode_rate(&mut self, now_s: f64, out: &mut Outputs) {
        if self.vehicle.heartbeat_s.is_none() {
            return;
        }
        if let Some(request) = self.mode_rate.due(now_s, self.config.vehicle) {
            self.send(Dest::Autopilot, request, out);
        }
        if let Some(text) = self.mode_rate.unanswered(now_s) {
            self.notify(out, MavSeverity::MAV_SEVERITY_WARNING, text);
        }
    }

    fn accepted(&self, hazard: &Hazard) -> bool {
        self.config
            .px4
            .accept
            .iter()
            .any(|a| a == hazard.param.name())
    }

    /// Why PX4's settings keep us from taking control, if they do: still being read (for at
    /// most the requests' retries), or a hazard the configuration does not accept.
    fn settings_refusal(&self, now_s: f64) -> Option<String> {
        if self.vehicle.heartbeat_s.is_some() && self.settings.pending(now_s) {
            return Some("reading PX4 settings".into());
        }
        let refused: Vec<&str> = self
            .settings
            .hazards()
            .iter()
            .filter(|h| !self.accepted(h))
            .map(|h| h.param.name())
            .collect();
        (!refused.is_empty()).then(|| format!("PX4 settings: {}", refused.join(", ")))
    }

    /// Tells the ground station that we are up, and every change between passive (with
    /// why) and monitoring, from the first tick at which the autopilot has been heard and
    /// its settings read (before, a text would go nowhere: links learn their peer from what
    /// it sends).
    fn announce(&mut self, now_s: f64, passive: &Option<String>, out: &mut Outputs) {
        let checking = self.announced.is_none() && self.settings.pending(now_s);
        if self.vehicle.mode.is_none() || checking || self.announced.as_ref() == Some(passive) {
            return;
        }
        let state = passive
            .as_ref()
            .map_or("monitoring".to_string(), |why| format!("passive: {why}"));
        let text = match self.announced {
            None => format!("CAS: px4-cas up, {state}"),
            Some(_) => format!("CAS: {state}"),
        };
        self.announced = Some(passive.clone());
        self.notify(out, MavSeverity::MAV_SEVERITY_INFO, text);
    }

    /// The last words before the process exits: why, what PX4 was left in, and that nothing
    /// avoids collisions any more.
    pub fn farewell(&mut self, why: &str, out: &mut Outputs) {
        let mode = self
            .vehicle
            .mode
            .map_or("mode unknown".to_string(), Px4Mode::name);
        self.notify(
            out,
            MavSeverity::MAV_SEVERITY_NOTICE,
            format!(
                "CAS: px4-cas stopped ({why}), PX4 in {mode}: no collision avoidance until it is restarted"
            ),
        );
    }

    /// The distance to the nearest intruder we know of (a confirmed track reported within
    /// `traffic.stale_s`), all around, m. It leaves the table as it is (tracks expire at
    /// the decision ticks), so it may be asked at every poll.
    fn nearest_intruder_m(&self, now_s: f64) -> Option<f64> {
        let own = self.fresh_pose(now_s)?;
        self.fresh_intruders(now_s)
            .iter()
            .map(|(i, _)| own.distance_to(i.x_m, i.y_m))
            .min_by(f64::total_cmp)
    }

    /// The confirmed intruders (with their tracks) reported within `traffic.stale_s`,
    /// without expiring the table: tracks expire at the decision ticks.
    fn fresh_intruders(&self, now_s: f64) -> Vec<(Intruder, &Track)> {
        let stale_s = self.config.traffic.stale_s;
        self.traffic
            .intruders(now_s, self.vehicle.up_m())
            .into_iter()
            .filter_map(|i| {
                let track = self.traffic.get(i.id)?;
                (now_s - track.seen_s <= stale_s).then_some((i, track))
            })
            .collect()
    }

    fn send(&self, to: Dest, message: MavMessage, out: &mut Outputs) {
        if self.advisory() && to == Dest::Autopilot {
            return; // advisory mode commands nothing, whatever the logic decided
        }
        out.messages.push(Outgoing { to, message });
    }

    fn notify(&mut self, out: &mut Outputs, severity: MavSeverity, text: impl Into<String>) {
        let text = text.into();
        for message in self.texts.encode(severity, &text) {
            self.send(Dest::All, message, out);
        }
        self.unrecorded.push(text.clone());
        out.notices.push(Notice { severity, text });
    }

    fn hold_off(&mut self, now_s: f64, out: &mut Outputs, severity: MavSeverity, why: String) {
        let holdoff_s = self.config.offboard.pilot_holdoff_s;
        self.notify(
            out,
            severity,
            format!("CAS: {why}, hands off {holdoff_s:.0} s"),
        );
        self.stream = None;
        self.request = None;
        self.executor.reset();
        self.control = Control::Holdoff {
            until_s: now_s + holdoff_s,
        };
    }

    fn release(&mut self, now_s: f64, target: Px4Mode, streaming: bool) {
        if !streaming {
            self.stream = None;
        }
        self.control = Control::Releasing { target, streaming };
        self.request = Some(ModeRequest::new(target, now_s));
    }

    fn stop(&mut self) {
        self.doing = None;
        self.floor_said = false;
        self.stream = None;
        self.request = None;
        self.control = Control::Idle;
    }

    /// The autopilot rebooted: nothing believed about it holds any more (origin, mode,
    /// positions, and the traffic placed about that origin), and a stream or mode request
    /// meant for the flight controller that was is dropped. What comes next is judged
    /// afresh: a rebooted PX4 is disarmed and not in a mission, so the daemon stays passive
    /// until it flies one again.
    fn on_reboot(&mut self, before_ms: u32, now_ms: u32, out: &mut Outputs) {
        self.notify(
            out,
            MavSeverity::MAV_SEVERITY_CRITICAL,
            format!(
                "CAS: autopilot rebooted ({:.1} s -> {:.1} s)",
                f64::from(before_ms) / 1000.0,
                f64::from(now_ms) / 1000.0
            ),
        );
        self.stream = None;
        self.request = None;
        self.executor.reset();
        self.reported = None;
        if !matches!(self.control, Control::Holdoff { .. }) {
            self.control = Control::Idle;
        }
        self.vehicle = Vehicle::default();
        self.traffic = TrafficTable::new(&self.config.traffic);
        self.settings.restart();
        self.hazards_said = None;
        self.mode_rate.restart();
        self.released = None;
    }

    /// A HEARTBEAT or CURRENT_MODE from the autopilot: what its mode means for control.
    fn on_mode_report(&mut self, now_s: f64, mode_before: Option<Px4Mode>, out: &mut Outputs) {
        let Some(mode) = self.vehicle.mode else {
            return;
        };
        let holding = !matches!(self.control, Control::Idle | Control::Holdoff { .. });
        if holding && !self.vehicle.armed {
            self.notify(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "CAS: vehicle disarmed, passive",
            );
            self.stop();
            return;
        }
        let changed = mode_before != Some(mode);
        match self.control {
            Control::Engaging if mode == Px4Mode::OFFBOARD => {
                self.request = None;
                self.control = Control::Avoiding;
                let threat = self
                    .reported
                    .map_or("traffic".into(), |(i, _)| track_name(i));
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("CAS: OFFBOARD, avoiding {threat}"),
                );
            }
            Control::Engaging if mode != Px4Mode::MISSION => {
                self.hold_off(
                    now_s,
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("pilot took over ({})", mode.name()),
                );
            }
            Control::Avoiding if mode != Px4Mode::OFFBOARD => {
                self.hold_off(
                    now_s,
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("pilot took over ({})", mode.name()),
                );
            }
            Control::Holding if self.request.is_some_and(|r| r.target == mode) => {
                self.request = None;
                if let Some(sidestep) = self.sidestep.take() {
                    self.send(Dest::Autopilot, sidestep, out);
                }
            }
            Control::Holding if self.request.is_none() && changed => {
                self.hold_off(
                    now_s,
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("pilot took over ({})", mode.name()),
                );
            }
            Control::Releasing { target, .. } if mode == target => {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("CAS: {} confirmed, monitoring", mode.name()),
                );
                self.stop();
            }
            Control::Releasing { .. } if mode != Px4Mode::OFFBOARD && changed => {
                self.hold_off(
                    now_s,
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("pilot took over ({})", mode.name()),
                );
            }
            _ => {}
        }
    }

    fn on_ack(&mut self, now_s: f64, result: MavResult, out: &mut Outputs) {
        let Some(request) = self.request.as_mut() else {
            return;
        };
        if request.sent == 0
            || request.rejected == request.sent
            || matches!(
                result,
                MavResult::MAV_RESULT_ACCEPTED | MavResult::MAV_RESULT_IN_PROGRESS
            )
        {
            return; // accepted: the HEARTBEAT will tell whether the mode really changed
        }
        request.rejected = request.sent;
        let max = self.config.offboard.max_attempts;
        let backoff_s = self.config.offboard.retry_backoff_s * 2f64.powi(request.sent as i32 - 1);
        request.due_s = if request.sent >= max {
            now_s
        } else {
            now_s + backoff_s
        };
        let text = format!(
            "CAS: {} rejected ({:?}) {}/{max}",
            request.target.name(),
            result,
            request.sent
        )
        .replace("MAV_RESULT_", "");
        self.notify(out, MavSeverity::MAV_SEVERITY_WARNING, text);
    }

    /// Sends the due attempt of the pending mode request, or gives up once all are spent.
    fn drive_request(&mut self, now_s: f64, out: &mut Outputs) {
        let Some(mut request) = self.request else {
            return;
        };
        if now_s < request.due_s {
            return;
        }
        // An attempt that timed out is retried (or given up) only once a mode report since
        // it shows the mode unchanged: while the link is dead nothing goes into the void,
        // and when it comes back PX4's own failsafe mode is seen before a stale request can
        // land on top of it. A rejection was heard: its retry needs no HEARTBEAT.
        let timed_out = request.sent > request.rejected;
        let heard_since = self.vehicle.mode_s.is_some_and(|t| t >= request.sent_s);
        if timed_out && !heard_since {
            return;
        }
        if request.sent >= self.config.offboard.max_attempts {
            let denied_mode = self.config.offboard.denied_mode.mode();
            if request.target == Px4Mode::OFFBOARD && denied_mode != Px4Mode::MISSION {
                self.offboard_refused(now_s, denied_mode, out);
                return;
            }
            let why = if request.target == Px4Mode::OFFBOARD {
                "OFFBOARD refused, staying in mission".to_string()
            } else {
                format!("{} refused, PX4 failsafe in charge", request.target.name())
            };
            self.hold_off(now_s, out, MavSeverity::MAV_SEVERITY_CRITICAL, why);
            return;
        }
        let message = messages::set_mode(
            self.config.vehicle,
            request.target,
            request.sent.min(255) as u8,
        );
        self.send(Dest::Autopilot, message, out);
        request.sent += 1;
        request.sent_s = now_s;
        request.due_s = now_s + self.config.offboard.mode_timeout_s;
        self.request = Some(request);
    }

    /// Streams the engagement's step, or while idle with an intruder within
    /// `offboard.warm_range_m` a "hold here" setpoint (PX4 ignores setpoints outside
    /// OFFBOARD; should anyone else switch it to OFFBOARD, it hovers), so that an
    /// engagement finds the stream already up and asks for OFFBOARD at once.
    /// Every OFFBOARD attempt refused, mid-encounter: the mission would fly on into the
    /// intruder (on the bench: an NMAC at 0.00 m). Ask PX4 for `mode` instead (AUTO.LOITER
    /// stops the vehicle within a second or two), and once it holds, move
    /// `offboard.denied_sidestep_m` sideways to the side the policy was turning (away from
    /// the intruder when it went straight) with DO_REPOSITION, which needs no OFFBOARD.
    fn offboard_refused(&mut self, now_s: f64, mode: Px4Mode, out: &mut Outputs) {
        let side = match (self.last_turn, self.reported) {
            (Some(Turn::Left), _) => 1.0,
            (Some(Turn::Right), _) => -1.0,
            (_, Some((_, Observation::Right))) => 1.0,
            _ => -1.0,
        };
        let distance_m = self.config.offboard.denied_sidestep_m;
        self.sidestep = match (
            self.fresh_pose(now_s),
            self.vehicle.origin,
            self.vehicle.global,
        ) {
            (Some(own), Some((origin, _)), Some(global))
                if mode == Px4Mode::LOITER && distance_m > 0.0 =>
            {
                let (s, c) = own.heading_rad.sin_cos();
                let to = reproject(
                    origin.at,
                    own.x_m - side * distance_m * s,
                    own.y_m + side * distance_m * c,
                );
                Some(messages::reposition(
                    self.config.vehicle,
                    to,
                    global.value.alt_m,
                ))
            }
            _ => None,
        };
        let aside = if self.sidestep.is_some() {
            format!(
                ", {distance_m:.0} m {}",
                if side > 0.0 { "left" } else { "right" }
            )
        } else {
            String::new()
        };
        self.notify(
            out,
            MavSeverity::MAV_SEVERITY_CRITICAL,
            format!(
                "CAS: OFFBOARD refused: holding in {}{aside}, back to mission when clear",
                mode.name()
            ),
        );
        self.stream = None;
        self.executor.reset();
        self.control = Control::Holding;
        self.request = Some(ModeRequest::new(mode, now_s));
    }

    fn stream_setpoint(&mut self, now_s: f64, out: &mut Outputs) {
        let sp = match self.stream {
            Some(step) => Some(step.at(now_s)),
            None => self.warm_setpoint(now_s),
        };
        let Some(sp) = sp else {
            self.stream_since_s = None;
            return;
        };
        if self.stream_since_s.is_none() {
            self.stream_since_s = Some(now_s);
            self.next_setpoint_s = now_s;
        }
        if now_s < self.next_setpoint_s {
            return;
        }
        let time_boot_ms = (now_s * 1000.0) as u32;
        self.send(
            Dest::Autopilot,
            messages::setpoint(self.config.vehicle, time_boot_ms, &sp),
            out,
        );
        self.next_setpoint_s =
            (self.next_setpoint_s + 1.0 / self.config.offboard.setpoint_rate_hz).max(now_s);
    }

    /// Where we are, held (not under a 3-D policy's floor), if the warm stream should run
    /// now: idle, eligible, active mode, and a confirmed intruder within
    /// `offboard.warm_range_m`.
    fn warm_setpoint(&self, now_s: f64) -> Option<Setpoint> {
        let range_m = self.config.offboard.warm_range_m;
        if range_m <= 0.0 || self.advisory() || self.control != Control::Idle {
            return None;
        }
        if self.passive_reason(now_s).is_some()
            || self.nearest_intruder_m(now_s).is_none_or(|d| d > range_m)
        {
            return None;
        }
        let here = self.vehicle.local?.value;
        let yaw = self.vehicle.yaw?.value;
        // A 3-D policy's floor holds here too: the vehicle may have sagged under it.
        let down_m = match self.guidance.vertical {
            Some(_) => here.down_m.min(self.floor_down_m()),
            None => here.down_m,
        };
        Some(Setpoint::hold((here.north_m, here.east_m, down_m), yaw))
    }

    /// The nearest intruder within `offboard.release_clear_m` that is closing in (its
    /// distance shrinking faster than 0.1 m/s), with its distance, m.
    fn closing_in(&self, now_s: f64) -> Option<(u32, f64)> {
        let clear_m = self.config.offboard.release_clear_m;
        let own = self.fresh_pose(now_s)?;
        let (ovx, ovy) = self.vehicle.velocity_mps.unwrap_or((0.0, 0.0));
        self.fresh_intruders(now_s)
            .iter()
            .filter_map(|(i, track)| {
                let (ivx, ivy) = track.velocity_mps.unwrap_or((0.0, 0.0));
                let (px, py) = (i.x_m - own.x_m, i.y_m - own.y_m);
                let d = px.hypot(py);
                let closing_mps = -(px * (ivx - ovx) + py * (ivy - ovy)) / d.max(1e-6);
                (d <= clear_m && closing_mps > 0.1).then_some((i.id, d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// True when a threat may not start an engagement yet: within
    /// `offboard.reengage_holdoff_s` of a hand-back, unless it is nearer than the nearest
    /// intruder was then.
    fn reengage_held(&self, now_s: f64, classification: Option<&Classification>) -> bool {
        let Some((at_s, distance_m)) = self.released else {
            return false;
        };
        let nearer = classification
            .and_then(|c| c.distance_m)
            .is_some_and(|d| d < distance_m);
        now_s - at_s < self.config.offboard.reengage_holdoff_s && !nearer
    }

    fn trip(&self, now_s: f64) -> Option<Trip> {
        let w = &self.config.watchdog;
        let link_age_s = self.vehicle.heartbeat_s.map(|t| now_s - t);
        if link_age_s.is_some_and(|a| a > w.link_silent_s) {
            return Some(Trip::LinkSilent);
        }
        if self
            .vehicle
            .telemetry_age_s(now_s)
            .is_some_and(|a| a > w.telemetry_stale_s)
        {
            return Some(Trip::TelemetryStale);
        }
        if self.worst_gap_s > w.tick_overrun_s {
            return Some(Trip::TickOverrun);
        }
        None
    }

    fn watchdog(&mut self, now_s: f64, out: &mut Outputs) {
        let trip = self.trip(now_s);
        let newly = trip.is_some() && trip != self.last_trip;
        self.last_trip = trip;
        let Some(trip) = trip else {
            return;
        };
        let fallback = self.config.offboard.fallback_mode.mode();
        match self.control {
            Control::Engaging if self.request.is_some_and(|r| r.sent == 0) => {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    format!("CAS: watchdog: {}, not engaging", trip.name()),
                );
                self.stop();
                self.executor.reset();
            }
            Control::Engaging | Control::Avoiding => {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    format!("CAS: watchdog: {}, {}", trip.name(), fallback.name()),
                );
                self.release(now_s, fallback, false);
                self.executor.reset();
            }
            Control::Releasing {
                streaming: true, ..
            } => {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    format!("CAS: watchdog: {}, {}", trip.name(), fallback.name()),
                );
                self.release(now_s, fallback, false);
            }
            _ if newly => {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("CAS: watchdog: {}, passive", trip.name()),
                );
            }
            _ => {}
        }
    }

    /// Why the daemon may not take control now, if it may not.
    fn passive_reason(&self, now_s: f64) -> Option<String> {
        let finishing = self.finish_by_s.is_some()
            && matches!(self.control, Control::Engaging | Control::Avoiding);
        if self.shutting_down && !finishing {
            return Some("shutting down".into());
        }
        if let Control::Holdoff { .. } = self.control {
            return Some("hold-off".into());
        }
        if let Some(trip) = self.trip(now_s) {
            return Some(format!("watchdog: {}", trip.name()));
        }
        if let (Control::Idle, Some(why)) = (self.control, self.settings_refusal(now_s)) {
            return Some(why);
        }
        if self.vehicle.pose().is_none() || self.vehicle.local.is_none() {
            return Some("no telemetry".into());
        }
        if !self.vehicle.armed {
            return Some("disarmed".into());
        }
        if self.vehicle.on_ground == Some(true) {
            return Some("landed".into());
        }
        match (self.control, self.vehicle.mode) {
            (Control::Idle, Some(m)) if m != Px4Mode::MISSION => {
                Some(format!("not in mission ({})", m.name()))
            }
            (_, None) => Some("mode unknown".into()),
            _ => None,
        }
    }

    /// The LOCAL_NED step for `command` from `own`, starting at `now_s`: continuing the
    /// step being flown while avoiding (`Guidance::step_origin`), else from where we are (a
    /// hold always: it stops where the vehicle is, as the simulator's multicopter does).
    /// Its altitude: the mission's for a plane policy; a 3-D policy's from the previous
    /// step's end (or where the vehicle is), moved as the guidance says (`nearest`: the
    /// nearest detected intruder, which may keep a return where it is) and never below the
    /// floor.
    fn step(
        &self,
        now_s: f64,
        own: &Pose,
        command: Command,
        nearest: Option<Nearest>,
    ) -> Option<StepReference> {
        let local = self.vehicle.local?.value;
        let previous = self.stream.filter(|_| {
            matches!(self.control, Control::Engaging | Control::Avoiding)
                && command != Command::Manoeuvre(Manoeuvre::Hold)
        });
        let origin = self
            .guidance
            .step_origin(own, previous.as_ref().map(|s| &s.end_pose));
        let from_m = match previous {
            Some(p) if origin == p.end_pose => (p.to.north_m, p.to.east_m, p.to.down_m),
            // Apply the step as a displacement from where PX4 thinks we are, so that an
            // offset between PX4's global and local estimates does not move the setpoint.
            _ if self.guidance.vertical.is_some() => (local.north_m, local.east_m, local.down_m),
            _ => (local.north_m, local.east_m, self.mission_down_m),
        };
        // Never below the floor, not even where the vehicle sagged under it.
        let from_m = (from_m.0, from_m.1, from_m.2.min(self.floor_down_m()));
        let step_m = self.guidance.step_m;
        let next = match (command, self.mission_waypoint) {
            // A 3-D release still off the mission's altitude: as the model's direct release,
            // to the mission's waypoint (holding over it once there); along the course
            // without one.
            (Command::Release, Some((x_m, y_m))) if origin.distance_to(x_m, y_m) > 1e-3 => {
                origin.step_towards(x_m, y_m, step_m)
            }
            (Command::Release, Some(_)) => origin,
            (Command::Release, None) => {
                Pose::new(origin.x_m, origin.y_m, self.mission_course_rad).advance(0.0, step_m)
            }
            _ => self.guidance.setpoint(&origin, command),
        };
        let z_from_m = self.mission_down_m - from_m.2;
        let z_to_m = self
            .guidance
            .altitude(z_from_m, command, nearest)
            .max(self.floor_z_m);
        let (dn, de) = ned_from_paper(next.x_m - origin.x_m, next.y_m - origin.y_m);
        let to = Setpoint::hold(
            (from_m.0 + dn, from_m.1 + de, self.mission_down_m - z_to_m),
            yaw_from_heading(next.heading_rad),
        );
        Some(StepReference::new(
            from_m,
            to,
            next,
            now_s,
            self.config.decision.period_s,
        ))
    }

    /// The floor in LOCAL_NED (down), m.
    fn floor_down_m(&self) -> f64 {
        self.mission_down_m - self.floor_z_m
    }

    /// While PX4 flies the mission: its altitude, course, waypoint and the floor below it, for an
    /// engagement that may start now. Without a height above home the floor is the mission's
    /// altitude (no descent).
    fn take_mission_altitude(&mut self, now_s: f64, own: Option<&Pose>) {
        if let Some(own) = own {
            self.mission_course_rad = own.heading_rad;
        }
        // PX4 sends the target at 1 Hz: one from this mode, at most two periods old.
        let target = self
            .vehicle
            .target
            .filter(|t| self.vehicle.mode == Some(Px4Mode::MISSION) && now_s - t.at_s <= 2.5);
        self.mission_waypoint = match (target, self.vehicle.origin) {
            (Some(t), Some((origin, _))) => Some(project(origin.at, t.value.at)),
            _ => None,
        };
        // The mission's altitude is its waypoint's where PX4 reports it (after a hand-back
        // low down, the mission climbs back to it), measured from PX4's local origin and
        // home, which do not move; else where the vehicle flies.
        let waypoint_alt_m = target.and_then(|t| t.value.alt_m);
        let origin_alt_m = self.vehicle.origin.map(|(o, _)| o.alt_m);
        let (down_m, height_m) = match (waypoint_alt_m, origin_alt_m) {
            (Some(alt_m), Some(origin_m)) => (
                origin_m - alt_m,
                Some(alt_m - self.vehicle.home_alt_m.unwrap_or(origin_m)),
            ),
            _ => (
                self.vehicle.local.map_or(0.0, |l| l.value.down_m),
                self.vehicle.height_above_home_m(),
            ),
        };
        self.mission_down_m = down_m;
        self.floor_up_m = height_m.map(|h| self.config.floor.height_m(h));
        self.floor_z_m = height_m.zip(self.floor_up_m).map_or(0.0, |(h, f)| f - h);
    }

    /// Own altitude above the mission's (the one the daemon took over at), m.
    fn mission_z_m(&self) -> Option<f64> {
        Some(self.mission_down_m - self.vehicle.local?.value.down_m)
    }

    /// A 3-D policy released while the vehicle is still off the mission's altitude (beyond
    /// the model's `altitude_tolerance_m`), or the step it flies ends off it (the hand-back
    /// streams that step until PX4 confirms): the daemon flies it back before handing back.
    fn returning(&self) -> bool {
        let Some(vertical) = self.guidance.vertical else {
            return false;
        };
        let commanded_z_m = self.stream.map(|s| self.mission_down_m - s.to.down_m);
        matches!(self.control, Control::Engaging | Control::Avoiding)
            && [self.mission_z_m(), commanded_z_m]
                .into_iter()
                .flatten()
                .any(|z| z.abs() > vertical.altitude_tolerance_m)
    }

    fn threat(&self, own: &Pose, c: &Classification, acting: bool) -> Option<Threat> {
        let t = c.threat?;
        let (px, py) = (t.x_m - own.x_m, t.y_m - own.y_m);
        let (ivx, ivy) = self
            .traffic
            .get(t.id)
            .and_then(|t| t.velocity_mps)
            .unwrap_or((0.0, 0.0));
        let (ovx, ovy) = self.vehicle.velocity_mps.unwrap_or((0.0, 0.0));
        let (vx, vy) = (ivx - ovx, ivy - ovy);
        let v2 = vx * vx + vy * vy;
        let t_s = if v2 > 1e-9 {
            (-(px * vx + py * vy) / v2).max(0.0)
        } else {
            0.0
        };
        let altitude_delta_m = match (
            self.traffic.get(t.id).and_then(|t| t.up_m),
            self.vehicle.up_m(),
        ) {
            (Some(a), Some(b)) => a - b,
            _ => 0.0,
        };
        Some(Threat {
            icao: t.id,
            time_to_closest_s: t_s,
            closest_m: (px + vx * t_s).hypot(py + vy * t_s),
            altitude_delta_m,
            acting,
        })
    }

    /// The decision tick: classify, step the executor, turn the action into a setpoint,
    /// act on it (unless advisory or passive), report, record.
    /// Own pose, if the telemetry behind it is fresh.
    fn fresh_pose(&self, now_s: f64) -> Option<Pose> {
        self.vehicle.pose().filter(|_| {
            self.vehicle
                .telemetry_age_s(now_s)
                .is_some_and(|a| a <= self.config.watchdog.telemetry_stale_s)
        })
    }

    /// `intruders` as the policy's sensor sees them from `own`, moving with the vehicle's
    /// reported ground velocity (flying its heading at the model's speed until one is known),
    /// at its height above the reference point (as the tracks' altitudes are).
    fn classify(&self, own: &Pose, intruders: &[Intruder]) -> Classification {
        let own = match self.vehicle.velocity_mps {
            Some((vx_mps, vy_mps)) => Own {
                pose: *own,
                vx_mps,
                vy_mps,
                z_m: 0.0,
            },
            None => Own::flying(*own, self.speed_mps),
        }
        .at_altitude(self.vehicle.up_m().unwrap_or(0.0));
        classify(self.executor.sensor_model(), &own, intruders)
    }

    /// The last decision saw nothing and an intruder is in the sensor's sector now.
    fn new_detection(&self, now_s: f64) -> bool {
        self.reported.is_none()
            && self.fresh_pose(now_s).is_some_and(|own| {
                let intruders = self.traffic.intruders(now_s, self.vehicle.up_m());
                self.classify(&own, &intruders).observation != NOT_DETECTED
            })
    }

    fn decide(&mut self, now_s: f64, late_s: f64, out: &mut Outputs) {
        self.traffic.expire(now_s);
        let own = self.fresh_pose(now_s);
        let intruders = self.traffic.intruders(now_s, self.vehicle.up_m());
        let classification = own.map(|p| self.classify(&p, &intruders));
        let passive = self.passive_reason(now_s);
        self.announce(now_s, &passive, out);
        let may_decide = passive.is_none() || self.advisory();
        let command = match classification {
            Some(c) if may_decide => self.executor.decide(c.observation),
            _ => {
                self.executor.reset();
                Command::Release
            }
        };
        if matches!(self.control, Control::Idle) {
            self.take_mission_altitude(now_s, own.as_ref());
        }
        let nearest = classification.as_ref().and_then(Classification::nearest);
        let setpoint = match (command, own) {
            (Command::Release, Some(p)) if passive.is_none() && self.returning() => {
                self.step(now_s, &p, command, nearest)
            }
            (Command::Release, _) | (_, None) => None,
            (_, Some(p)) => self.step(now_s, &p, command, nearest),
        }
        .map(|sp| (command, sp));
        self.act(now_s, classification.as_ref(), setpoint, out);
        if let (Some(p), Some(c)) = (own, classification.as_ref()) {
            if let Some(threat) = self.threat(&p, c, self.stream.is_some() && !self.advisory()) {
                self.send(Dest::All, messages::collision(&threat), out);
            }
        }
        out.records.push(TickRecord {
            t_s: now_s,
            late_s,
            advisory: self.advisory(),
            mode: self.vehicle.mode.map(Px4Mode::name),
            armed: self.vehicle.armed,
            mission_item: self.vehicle.mission_item,
            own,
            own_local: self.vehicle.local.map(|l| l.value),
            own_up_m: self.vehicle.up_m(),
            tracks: intruders
                .iter()
                .map(|i| TrackRecord {
                    icao: i.id,
                    x_m: i.x_m,
                    y_m: i.y_m,
                    up_m: self.traffic.get(i.id).and_then(|t| t.up_m),
                    age_s: self.traffic.get(i.id).map_or(0.0, |t| now_s - t.seen_s),
                })
                .collect(),
            threat: classification.and_then(|c| {
                Some(ThreatRecord {
                    icao: c.threat?.id,
                    distance_m: c.distance_m?,
                })
            }),
            observation: classification.map(|c| self.executor.sensor_model().name(c.observation)),
            node: self.executor.node(),
            action: own.map(|_| command.name()),
            setpoint: setpoint.map(|(_, step)| step.to),
            control: self.control.name(),
            passive,
            watchdog: WatchdogRecord {
                telemetry_age_s: self.vehicle.telemetry_age_s(now_s),
                link_age_s: self.vehicle.heartbeat_s.map(|t| now_s - t),
                tripped: self.trip(now_s).map(Trip::name),
            },
            rejected: self.traffic.rejected(),
            notices: std::mem::take(&mut self.unrecorded),
        });
    }

    /// Control transitions of the decision tick, and the reports on what changed. A
    /// setpoint exists only when the daemon may act (the executor is reset when passive).
    fn act(
        &mut self,
        now_s: f64,
        classification: Option<&Classification>,
        setpoint: Option<(Command, StepReference)>,
        out: &mut Outputs,
    ) {
        let seen = classification.and_then(|c| Some((c.threat?.id, c.side)));
        let changed = seen != self.reported;
        let previous = self.reported;
        self.reported = seen;
        if self.advisory() {
            match (changed, seen, setpoint) {
                (true, Some((i, o)), Some((command, _))) => self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!(
                        "CAS advisory: {} {}, would {}",
                        track_name(i),
                        side(o),
                        advice(command)
                    ),
                ),
                (true, Some((i, o)), None) => self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("CAS advisory: {} {}, would hold", track_name(i), side(o)),
                ),
                (true, None, Some((command, _))) => {
                    if let Some((i, _)) = previous {
                        self.notify(
                            out,
                            MavSeverity::MAV_SEVERITY_INFO,
                            format!(
                                "CAS advisory: {} unseen, would {}",
                                track_name(i),
                                advice(command)
                            ),
                        );
                    }
                }
                (true, None, None) => {
                    if let Some((i, _)) = previous {
                        self.notify(
                            out,
                            MavSeverity::MAV_SEVERITY_INFO,
                            format!("CAS advisory: clear of {}", track_name(i)),
                        );
                    }
                }
                _ => {}
            }
            return;
        }
        let taking = matches!(self.control, Control::Idle | Control::Releasing { .. });
        if taking && setpoint.is_some() && self.reengage_held(now_s, classification) {
            // Just handed back, and this threat is no nearer than the nearest was then: no
            // flip back to OFFBOARD (on real PX4 one came 120 ms after a hand-back).
            if changed {
                if let (Some((i, o)), Some((at_s, d))) = (seen, self.released) {
                    self.notify(
                        out,
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!(
                            "CAS: {} on {} {:.1} s after the hand-back, not nearer than {d:.1} m: not re-engaging",
                            track_name(i),
                            side(o),
                            now_s - at_s
                        ),
                    );
                }
            }
            self.executor.reset();
            return;
        }
        let closing = self.closing_in(now_s);
        if let Some((Command::Bank(turn), _)) = setpoint {
            self.last_turn = Some(turn);
        }
        match (self.control, setpoint) {
            (Control::Holding, _) => {
                self.executor.reset();
                if self.request.is_none() && closing.is_none() && seen.is_none() {
                    self.clear_back_to_mission(now_s, previous, false, out);
                }
            }
            (Control::Idle, Some((command, sp))) => {
                self.say_doing(command, &sp, out);
                self.stream = Some(sp);
                self.next_setpoint_s = now_s;
                self.control = Control::Engaging;
                // A stream already up (the warm one) needs no pre-stream of its own.
                let prestream_s = self.config.offboard.prestream_s;
                let due_s = self.stream_since_s.map_or(now_s + prestream_s, |since| {
                    (since + prestream_s).max(now_s)
                });
                self.request = Some(ModeRequest::new(Px4Mode::OFFBOARD, due_s));
                if let Some((i, o)) = seen {
                    self.notify(
                        out,
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("CAS: intruder {} on {}, avoiding", track_name(i), side(o)),
                    );
                }
            }
            (Control::Engaging | Control::Avoiding, Some((command, sp))) => {
                self.say_doing(command, &sp, out);
                self.stream = Some(sp);
                self.waiting_for = None;
                match (changed, seen, previous) {
                    (true, Some((i, o)), _) => self.notify(
                        out,
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("CAS: intruder {} on {}, avoiding", track_name(i), side(o)),
                    ),
                    // The policy follows N: the manoeuvre goes on with the intruder unseen.
                    (true, None, Some((i, _))) => self.notify(
                        out,
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("CAS: {} unseen, manoeuvre goes on", track_name(i)),
                    ),
                    _ => {}
                }
            }
            (
                Control::Releasing {
                    streaming: true, ..
                },
                Some((command, sp)),
            ) if self.vehicle.mode == Some(Px4Mode::OFFBOARD) => {
                self.say_doing(command, &sp, out);
                self.stream = Some(sp);
                // PX4 may have switched to the mission already: its HEARTBEAT says so up to
                // a second later. Ask for OFFBOARD again (the stream never stopped) and let
                // the HEARTBEAT confirm, or the mission we asked for reads as a pilot's.
                self.control = Control::Engaging;
                self.request = Some(ModeRequest::new(Px4Mode::OFFBOARD, now_s));
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    "CAS: new threat, avoiding again",
                );
            }
            (Control::Engaging, None) if self.request.is_some_and(|r| r.sent == 0) => {
                self.notify(
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    "CAS: threat gone before OFFBOARD, monitoring",
                );
                self.stop();
            }
            (Control::Engaging | Control::Avoiding, None) if closing.is_some() => {
                // Handing back now would let the mission turn back towards an intruder that
                // is still closing in (on real PX4: released at 7–9 m, re-engaged 120 ms
                // later): hold the end of the last step until it is past.
                let Some((i, d)) = closing else {
                    return;
                };
                if self.waiting_for != Some(i) {
                    self.waiting_for = Some(i);
                    self.notify(
                        out,
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!(
                            "CAS: {} {d:.1} m away and closing in: holding until it is past",
                            track_name(i)
                        ),
                    );
                }
            }
            (Control::Engaging | Control::Avoiding, None) => {
                self.waiting_for = None;
                self.clear_back_to_mission(now_s, previous, true, out);
            }
            _ => {}
        }
    }

    /// Tells the pilot when a 3-D policy's vertical manoeuvre changes (a turn says nothing
    /// here: the intruder's side is reported already); a descent stopped by the floor says so,
    /// once an engagement.
    fn say_doing(&mut self, command: Command, step: &StepReference, out: &mut Outputs) {
        let at_floor = step.to.down_m >= self.floor_down_m() - 1e-6;
        let doing = match command {
            Command::Manoeuvre(Manoeuvre::Descend) if at_floor => Some("at the floor"),
            Command::Manoeuvre(Manoeuvre::Climb) => Some("climbing"),
            Command::Manoeuvre(Manoeuvre::Descend) => Some("descending"),
            Command::Manoeuvre(Manoeuvre::Hold) => Some("holding"),
            Command::Release => Some("returning to the mission's altitude"),
            Command::Bank(_) => None,
        };
        let repeated_floor = doing == Some("at the floor") && self.floor_said;
        if let (Some(d), true) = (doing, doing != self.doing && !repeated_floor) {
            self.floor_said |= d == "at the floor";
            let text = match (d, self.floor_up_m) {
                ("at the floor", Some(up_m)) => {
                    format!("CAS: at the floor ({up_m:.1} m above home), not descending")
                }
                ("at the floor", None) => {
                    "CAS: at the floor (the mission's altitude), not descending".to_string()
                }
                _ => format!("CAS: {d}"),
            };
            self.notify(out, MavSeverity::MAV_SEVERITY_INFO, text);
        }
        self.doing = doing;
    }

    /// Clear of the encounter: says so, notes the hand-back (for `reengage_held`) and asks
    /// for AUTO.MISSION, the stream going on until PX4 confirms if `streaming`.
    fn clear_back_to_mission(
        &mut self,
        now_s: f64,
        previous: Option<(u32, Observation)>,
        streaming: bool,
        out: &mut Outputs,
    ) {
        let of = previous.map_or("traffic".into(), |(i, _)| track_name(i));
        self.notify(
            out,
            MavSeverity::MAV_SEVERITY_INFO,
            format!("CAS: clear of {of}, back to mission"),
        );
        let nearest_m = self.nearest_intruder_m(now_s).unwrap_or(f64::INFINITY);
        self.released = Some((now_s, nearest_m));
        self.release(now_s, Px4Mode::MISSION, streaming);
    }
}
