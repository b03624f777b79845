//! The bench vehicle's logic: a stand-in PX4 as a sans-IO state machine, fed with decoded
//! messages and the time, like the daemon's (ARCHITECTURE.md rule 2).
//!
//! It behaves like PX4 where the daemon depends on it: PX4's custom-mode HEARTBEAT, the
//! AUTO.MISSION flight (straight to one waypoint at the mission speed, then loiter there),
//! DO_SET_MODE with PX4's acceptance rules (OFFBOARD only while valid setpoints stream),
//! the offboard-loss failsafe (`COM_OF_LOSS_T`, then `COM_OBL_RC_ACT`: Position, Altitude,
//! Land or Hold; without an RC, PX4 cannot run Position or Altitude control and descends
//! at `MPC_LAND_SPEED` to the ground, then disarms, as PX4 SITL did), and
//! ADSB_VEHICLE re-sent on the other link, and the parameters and SYS_STATUS px4-cas's
//! start-up check reads. The airframe is the simulator's
//! [`PointMass`] and [`VerticalAxis`] — the same code the simulator's multicopter flies,
//! PX4's vertical loop included: OFFBOARD follows the setpoint's altitude and climb rate,
//! the mission flies at its altitude, a hold keeps the altitude it was entered at — and the
//! telemetry it sends is [`super::telemetry`]'s. Where this differs from PX4, docs/bench.md says so.
//!
//! Fault hooks for the end-to-end and fault-injection tests ([`Faults`]): refuse OFFBOARD,
//! a pilot taking over on the RC mode switch, the onboard link's position telemetry going
//! silent (for good or for a gap), the onboard link flapping down and up (both ways), and
//! the autopilot rebooting in flight.

use std::time::Duration;

use mavlink::dialects::common::{
    AdsbFlags, MavCmd, MavDoRepositionFlags, MavFrame, MavMessage, MavModeFlag, MavParamType,
    MavResult, MavSeverity, PositionTargetTypemask, COMMAND_ACK_DATA, COMMAND_INT_DATA,
    COMMAND_LONG_DATA, MISSION_ITEM_REACHED_DATA, PARAM_REQUEST_READ_DATA, PARAM_VALUE_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use serde::Serialize;

use super::telemetry::{self, Kind, Streams};
use crate::daemon::frames::{heading_from_yaw, project, LatLon, Px4Mode};
use crate::daemon::messages::{Reassembly, StatusTexts};
use crate::daemon::mode_rate::CURRENT_MODE_ID;
use crate::daemon::Sender;
use crate::encounter::geometry::Pose;
use crate::sim::vehicle::{PointMass, PointMassParams, Setpoint, VerticalAxis, VerticalLoopParams};

/// The vehicle's two MAVLink links, as PX4 SITL has them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Link {
    /// The onboard/API link (`-m onboard`), where the companion computer listens.
    Onboard = 0,
    /// The ground station link (`-m normal`).
    Gcs = 1,
}

impl Link {
    pub const ALL: [Link; 2] = [Link::Onboard, Link::Gcs];
}

/// What can go wrong, on purpose, for the tests. Times are from the moment the vehicle
/// first enters OFFBOARD (mid avoidance), except the pilot's, which is from the moment it
/// last entered it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Faults {
    /// Answer every OFFBOARD request with TEMPORARILY_REJECTED.
    pub refuse_offboard: bool,
    /// This long after entering OFFBOARD, the pilot flips the RC mode switch to POSCTL.
    pub pilot_takeover_after_s: Option<f64>,
    /// This long after first entering OFFBOARD, position and attitude telemetry stop on the
    /// onboard link (HEARTBEAT goes on)...
    pub telemetry_loss_after_s: Option<f64>,
    /// ...for this long, then they resume (`None`: for good).
    pub telemetry_gap_s: Option<f64>,
    /// The onboard link goes down both ways, repeatedly.
    pub link_flap: Option<LinkFlap>,
    /// This long after first entering OFFBOARD the autopilot reboots: both links silent for
    /// [`REBOOT_DOWNTIME_S`], then it is back disarmed in AUTO.LOITER, its `time_boot_ms`
    /// counting from 0 again.
    pub reboot_after_s: Option<f64>,
}

/// The onboard link dropping everything in both directions for a while, again and again, as
/// a loose connector or a radio at the edge of its range does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkFlap {
    /// The first outage starts this long after the vehicle first enters OFFBOARD, s.
    pub after_s: f64,
    /// Each outage lasts this long, s.
    pub silent_s: f64,
    /// Outages start this far apart, s (more than `silent_s`).
    pub every_s: f64,
    /// How many outages there are.
    pub count: u32,
}

impl LinkFlap {
    /// Down `since_s` after the first OFFBOARD?
    fn down(&self, since_s: f64) -> bool {
        let into_s = since_s - self.after_s;
        if into_s < 0.0 {
            return false;
        }
        let outage = (into_s / self.every_s).floor();
        outage < f64::from(self.count) && into_s - outage * self.every_s < self.silent_s
    }
}

/// How long a rebooting autopilot is silent before it talks again, s (PX4 on a flight
/// controller takes a few seconds; the bench keeps the test short).
pub const REBOOT_DOWNTIME_S: f64 = 2.0;

/// Everything the vehicle is configured with.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleParams {
    /// Home (and PX4's local origin).
    pub home: LatLon,
    pub home_alt_m: f64,
    /// The altitude the vehicle hovers and flies at, above home.
    pub flight_up_m: f64,
    /// The one mission waypoint, this far North of home.
    pub mission_length_m: f64,
    /// Mission speed (the mission item's speed, `MPC_XY_CRUISE`), m/s.
    pub speed_mps: f64,
    /// Waypoint acceptance radius (`NAV_ACC_RAD`), m.
    pub acceptance_radius_m: f64,
    /// The vehicle boots hovering over home in AUTO.LOITER and starts the mission this
    /// long after boot (`None`: only when commanded).
    pub mission_start_s: Option<f64>,
    /// `COM_OF_LOSS_T`: OFFBOARD is left this long after the last valid setpoint, and a
    /// stream older than this does not count for entering it.
    pub offboard_loss_s: f64,
    /// A stream must have lasted this long before OFFBOARD is accepted (PX4 SITL took 3
    /// setpoints at 10 Hz).
    pub offboard_min_stream_s: f64,
    pub point_mass: PointMassParams,
    /// PX4's vertical loop (MPC_Z_P, MPC_Z_VEL_P_ACC, MPC_Z_VEL_MAX_UP/DN, MPC_ACC_UP/DOWN_MAX).
    pub vertical_loop: VerticalLoopParams,
    /// Physics rate, Hz.
    pub physics_hz: f64,
    /// `COM_OBL_RC_ACT`: what the offboard-loss failsafe switches to.
    pub offboard_loss_action: OffboardLossAction,
    /// An RC transmitter is connected (its sticks centred): POSCTL and ALTCTL hold. Without
    /// one (PX4 SITL, most companion set-ups) they cannot run and the vehicle descends.
    pub rc: bool,
    pub faults: Faults,
    /// End the run once the mission is complete and the vehicle settled (the demo's cue).
    pub exit_when_done: bool,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            // The home of the real PX4 SITL recording in ../shared/fixtures.
            home: LatLon {
                lat_deg: 47.397_744_6,
                lon_deg: 8.545_593_7,
            },
            home_alt_m: 489.109,
            flight_up_m: 10.0,
            mission_length_m: 30.0,
            speed_mps: 1.0,
            acceptance_radius_m: 2.0,
            mission_start_s: Some(3.0),
            offboard_loss_s: 1.0,
            offboard_min_stream_s: 0.2,
            point_mass: PointMassParams::default(),
            vertical_loop: VerticalLoopParams::default(),
            physics_hz: 100.0,
            offboard_loss_action: OffboardLossAction::Hold,
            rc: false,
            faults: Faults::default(),
            exit_when_done: false,
        }
    }
}

/// `COM_OBL_RC_ACT`, the values the bench models (PX4's default is Position; the bench's is
/// Hold, the setting docs/operations.md asks for).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OffboardLossAction {
    /// 0: POSCTL (descends without an RC).
    Position,
    /// 1: ALTCTL (descends without an RC).
    Altitude,
    /// 4: AUTO.LAND.
    Land,
    /// 5: AUTO.LOITER, holding position and altitude.
    Hold,
}

impl OffboardLossAction {
    /// From the parameter's value; `None` for the ones the bench does not model (2 Manual,
    /// 3 Return, 6 Terminate, 7 Disarm).
    pub fn from_param(value: u8) -> Option<OffboardLossAction> {
        Some(match value {
            0 => OffboardLossAction::Position,
            1 => OffboardLossAction::Altitude,
            4 => OffboardLossAction::Land,
            5 => OffboardLossAction::Hold,
            _ => return None,
        })
    }

    /// The parameter's value.
    pub fn param(self) -> u8 {
        match self {
            OffboardLossAction::Position => 0,
            OffboardLossAction::Altitude => 1,
            OffboardLossAction::Land => 4,
            OffboardLossAction::Hold => 5,
        }
    }

    fn mode(self) -> Px4Mode {
        match self {
            OffboardLossAction::Position => Px4Mode::POSCTL,
            OffboardLossAction::Altitude => Px4Mode::ALTCTL,
            OffboardLossAction::Land => Px4Mode::LAND,
            OffboardLossAction::Hold => Px4Mode::LOITER,
        }
    }
}

/// `MPC_LAND_SPEED`: how fast PX4 descends when it lands, or cannot hold height, m/s.
pub const LAND_SPEED_MPS: f64 = 0.7;
/// `COM_DISARM_LAND`: PX4 disarms this long after touching down, s.
pub const DISARM_AFTER_LANDING_S: f64 = 2.0;

/// PX4's own ids.
pub const SYSTEM_ID: u8 = 1;
pub const COMPONENT_ID: u8 = 1;

/// A mode change, for the summary and the tests.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModeChange {
    pub t_s: f64,
    pub mode: String,
    /// "boot", "command", "mission complete", "offboard loss", "pilot", "reboot".
    pub cause: &'static str,
}

/// What the vehicle saw of the daemon's setpoint stream and how fast it reacted.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamStats {
    pub setpoints: u64,
    /// Setpoints that failed PX4's checks (frame, target, mask, NaN).
    pub rejected: u64,
    /// Intervals between consecutive setpoints of one stream, s.
    pub intervals_s: Vec<f64>,
    /// Each stream's first and last setpoint, s since boot (a stream ends when none has
    /// come for `COM_OF_LOSS_T`).
    pub spans_s: Vec<[f64; 2]>,
    /// For each stream that starts (an engagement): time since the last ADSB_VEHICLE re-sent
    /// to the daemon, s.
    pub adsb_to_setpoint_s: Vec<f64>,
}

/// What a flight came to.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Report {
    pub modes: Vec<ModeChange>,
    /// When the mission reached its waypoint (in AUTO.MISSION), s since boot.
    pub reached_s: Option<f64>,
    pub offboard_requests: u32,
    pub offboard_refused: u32,
    pub adsb_relayed: u64,
    /// Messages that arrived while their link was down (link flap, reboot) and were lost.
    pub dropped_by_faults: u64,
    /// The STATUSTEXTs the vehicle heard on the onboard link (the daemon's reports to the
    /// pilot; PX4 would forward them with `MAV_x_FORWARD`): (s since boot, text).
    pub statustexts: Vec<(f64, String)>,
    pub stream: StreamStats,
    /// When the vehicle touched down (a landing, or a blind descent), s since boot.
    pub landed_s: Option<f64>,
    /// Its height above home at the end, m.
    pub final_up_m: f64,
    /// Where the vehicle is, paper frame (x East, y North) from home.
    pub final_x_m: f64,
    pub final_y_m: f64,
}

/// The last valid setpoint and when the stream it belongs to began.
#[derive(Clone, Copy, Debug)]
struct Stream {
    setpoint: Setpoint,
    /// Its altitude above home (`None`: z ignored, the altitude held) and climb rate
    /// feed-forward, m, m/s (up positive).
    up_m: Option<f64>,
    up_mps: f64,
    last_s: f64,
    since_s: f64,
}

/// The stand-in PX4.
pub struct BenchVehicle {
    params: VehicleParams,
    mode: Px4Mode,
    armed: bool,
    /// Height above home and climb rate (up positive), m, m/s.
    vertical: VerticalAxis,
    /// The altitude holds (LOITER, POSCTL, an OFFBOARD stream ignoring z) keep, above home, m.
    hold_up_m: f64,
    body: PointMass,
    /// Where LOITER/POSCTL hold.
    hold: Pose,
    /// LOITER goes to `hold` at the mission speed (a DO_REPOSITION), rather than holding
    /// where it was.
    repositioned: bool,
    physics_s: f64,
    mission_started: bool,
    stream: Option<Stream>,
    offboard_since_s: Option<f64>,
    /// When OFFBOARD was first entered: the faults' clock.
    first_offboard_s: Option<f64>,
    /// When the autopilot (last) booted: `time_boot_ms` counts from here.
    boot_s: f64,
    rebooted: bool,
    last_adsb_s: Option<f64>,
    streams: Streams,
    report: Report,
    /// Numbers the vehicle's chunked STATUSTEXTs.
    texts: StatusTexts,
    /// The daemon's chunked STATUSTEXTs, put back together.
    heard: Reassembly,
}

/// One outgoing message and the link it goes out on.
pub type Out = (Link, MavMessage);

impl BenchVehicle {
    pub fn new(params: VehicleParams) -> BenchVehicle {
        let body = PointMass::cruising(0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0);
        let up_m = params.flight_up_m;
        let mut v = BenchVehicle {
            vertical: VerticalAxis {
                z_m: up_m,
                vz_mps: 0.0,
            },
            hold_up_m: up_m,
            streams: Streams::px4(),
            hold: Pose::new(0.0, 0.0, body.heading_rad),
            repositioned: false,
            params,
            mode: Px4Mode::LOITER,
            armed: true,
            body,
            physics_s: 0.0,
            mission_started: false,
            stream: None,
            offboard_since_s: None,
            first_offboard_s: None,
            boot_s: 0.0,
            rebooted: false,
            last_adsb_s: None,
            report: Report::default(),
            texts: StatusTexts::default(),
            heard: Reassembly::default(),
        };
        v.set_mode(0.0, Px4Mode::LOITER, "boot", &mut vec![]);
        v
    }

    pub fn report(&self) -> Report {
        Report {
            final_up_m: self.vertical.z_m,
            final_x_m: self.body.x_m,
            final_y_m: self.body.y_m,
            ..self.report.clone()
        }
    }

    /// Mission complete and settled over the waypoint.
    pub fn done(&self) -> bool {
        self.report.reached_s.is_some() && self.body.speed_mps() < 0.05
    }

    fn destination(&self) -> (f64, f64) {
        (0.0, self.params.mission_length_m)
    }

    fn set_mode(&mut self, now_s: f64, mode: Px4Mode, cause: &'static str, out: &mut Vec<Out>) {
        self.mission_started |= mode == Px4Mode::MISSION;
        if mode != Px4Mode::OFFBOARD {
            self.offboard_since_s = None;
        } else if self.mode != Px4Mode::OFFBOARD {
            self.offboard_since_s = Some(now_s);
            self.first_offboard_s.get_or_insert(now_s);
        }
        if matches!(mode, Px4Mode::LOITER | Px4Mode::POSCTL) {
            self.hold = Pose::new(self.body.x_m, self.body.y_m, self.body.heading_rad);
        }
        if mode != self.mode {
            self.hold_up_m = self.vertical.z_m;
        }
        self.repositioned = false;
        if self
            .report
            .modes
            .last()
            .is_some_and(|m| m.mode == mode.name())
        {
            self.mode = mode;
            return;
        }
        self.mode = mode;
        self.report.modes.push(ModeChange {
            t_s: now_s,
            mode: mode.name(),
            cause,
        });
        if cause != "command" && cause != "boot" {
            let text = format!("{}: {}", cause, mode.name());
            for link in Link::ALL {
                for message in self.texts.encode(MavSeverity::MAV_SEVERITY_WARNING, &text) {
                    out.push((link, message));
                }
            }
        }
    }

    /// Takes in one message that arrived on `link` from `from`.
    pub fn handle(
        &mut self,
        now: Duration,
        link: Link,
        from: Sender,
        message: &MavMessage,
        out: &mut Vec<Out>,
    ) {
        let now_s = now.as_secs_f64();
        if !self.link_up(now_s, link) {
            self.report.dropped_by_faults += 1;
            return;
        }
        let sent_before = out.len();
        self.receive(now_s, link, from, message, out);
        self.silence(now_s, out, sent_before);
    }

    /// One message on a link that is up.
    fn receive(
        &mut self,
        now_s: f64,
        link: Link,
        from: Sender,
        message: &MavMessage,
        out: &mut Vec<Out>,
    ) {
        match message {
            MavMessage::COMMAND_LONG(c) if for_us(c.target_system, c.target_component) => {
                let result = self.command(now_s, link, c, out);
                out.push((link, ack(c.command, result, from)));
            }
            MavMessage::PARAM_REQUEST_READ(r) if for_us(r.target_system, r.target_component) => {
                if let Some(value) = self.param_value(r) {
                    out.push((link, value));
                }
            }
            MavMessage::COMMAND_INT(c) if for_us(c.target_system, c.target_component) => {
                let result = self.command_int(now_s, c, out);
                out.push((link, ack(c.command, result, from)));
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => self.setpoint(now_s, s),
            MavMessage::STATUSTEXT(t) if link == Link::Onboard => {
                let sender = (from.system_id, from.component_id);
                if let Some(text) = self.heard.feed(sender, t) {
                    self.report.statustexts.push((now_s, text));
                }
            }
            MavMessage::ADSB_VEHICLE(a) => {
                // PX4 re-publishes traffic on its other links, without the SIMULATED bit.
                let mut relayed = a.clone();
                relayed.flags.remove(AdsbFlags::ADSB_FLAGS_SIMULATED);
                for other in Link::ALL.into_iter().filter(|l| *l != link) {
                    out.push((other, MavMessage::ADSB_VEHICLE(relayed.clone())));
                }
                self.report.adsb_relayed += 1;
                self.last_adsb_s = Some(now_s);
            }
            MavMessage::OPEN_DRONE_ID_LOCATION(_) | MavMessage::OPEN_DRONE_ID_BASIC_ID(_) => {
                // Remote ID heard from other aircraft: PX4 forwards it between links
                // (MAV_x_FORWARD), as it is.
                for other in Link::ALL.into_iter().filter(|l| *l != link) {
                    out.push((other, message.clone()));
                }
                if matches!(message, MavMessage::OPEN_DRONE_ID_LOCATION(_)) {
                    self.report.adsb_relayed += 1;
                    self.last_adsb_s = Some(now_s);
                }
            }
            _ => {}
        }
    }

    /// COMMAND_INT: MAV_CMD_DO_REPOSITION in MAV_FRAME_GLOBAL, as a ground station's "go
    /// to" (PX4 Navigator): armed, with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE it switches to
    /// AUTO.LOITER and flies to the point at the mission speed, facing it; the altitude is
    /// the vehicle's own (the bench flies a plane). Anything else is unsupported.
    fn command_int(&mut self, now_s: f64, c: &COMMAND_INT_DATA, out: &mut Vec<Out>) -> MavResult {
        if c.command != MavCmd::MAV_CMD_DO_REPOSITION || c.frame != MavFrame::MAV_FRAME_GLOBAL {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        let change_mode = MavDoRepositionFlags::MAV_DO_REPOSITION_FLAGS_CHANGE_MODE.bits() as f32;
        let Some(to) = LatLon::from_e7(c.x, c.y) else {
            return MavResult::MAV_RESULT_DENIED;
        };
        if !self.armed || (self.mode != Px4Mode::LOITER && c.param2 != change_mode) {
            return MavResult::MAV_RESULT_DENIED;
        }
        self.set_mode(now_s, Px4Mode::LOITER, "command", out);
        let (x_m, y_m) = project(self.params.home, to);
        self.hold = Pose::new(x_m, y_m, self.body.heading_rad);
        self.repositioned = true;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// PX4's answer to a PARAM_REQUEST_READ of one of the parameters the bench has (what
    /// px4-cas checks at start), integers encoded bytewise as PX4 does; by name or by index.
    /// `NAV_TRAFF_AVOID` is 1 (warn only): the bench has no traffic avoidance of its own.
    /// Anything else goes unanswered, as PX4 does for a name it does not know.
    fn param_value(&self, r: &PARAM_REQUEST_READ_DATA) -> Option<MavMessage> {
        let int = |v: i32| (f32::from_bits(v as u32), MavParamType::MAV_PARAM_TYPE_INT32);
        let params = [
            (
                "COM_OBL_RC_ACT",
                int(self.params.offboard_loss_action.param().into()),
            ),
            (
                "COM_OF_LOSS_T",
                (
                    self.params.offboard_loss_s as f32,
                    MavParamType::MAV_PARAM_TYPE_REAL32,
                ),
            ),
            ("NAV_TRAFF_AVOID", int(1)),
        ];
        let asked = r.param_id.to_str().unwrap_or_default();
        let index = match usize::try_from(r.param_index) {
            Ok(i) => i,
            Err(_) => params.iter().position(|(name, _)| *name == asked)?,
        };
        let (name, (param_value, param_type)) = params.get(index)?;
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: *param_value,
            param_count: params.len() as u16,
            param_index: index as u16,
            param_id: (*name).into(),
            param_type: *param_type,
        }))
    }

    fn command(
        &mut self,
        now_s: f64,
        link: Link,
        c: &COMMAND_LONG_DATA,
        out: &mut Vec<Out>,
    ) -> MavResult {
        match c.command {
            // PX4 takes any stream it has; the bench, CURRENT_MODE (what px4-cas asks for).
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL if c.param1 == CURRENT_MODE_ID as f32 => {
                let period_s = match c.param2 {
                    0.0 => Some(telemetry::CURRENT_MODE_DEFAULT_S),
                    us if us < 0.0 => None,
                    us => Some(f64::from(us) / 1e6),
                };
                self.streams
                    .set_period(Kind::CurrentMode, link, period_s, now_s);
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
                if c.param1 != custom {
                    return MavResult::MAV_RESULT_UNSUPPORTED;
                }
                let (Some(main), Some(sub)) = (small(c.param2), small(c.param3)) else {
                    return MavResult::MAV_RESULT_DENIED;
                };
                let target = Px4Mode::from_custom_mode(Px4Mode { main, sub }.custom_mode());
                match target {
                    Px4Mode::OFFBOARD => {
                        self.report.offboard_requests += 1;
                        if self.params.faults.refuse_offboard || !self.streaming(now_s) {
                            self.report.offboard_refused += 1;
                            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                        }
                    }
                    Px4Mode::MISSION | Px4Mode::LOITER | Px4Mode::POSCTL | Px4Mode::RTL => {}
                    _ => return MavResult::MAV_RESULT_UNSUPPORTED,
                }
                self.set_mode(now_s, target, "command", out);
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                self.armed = c.param1 == 1.0;
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    /// A valid, fresh stream long enough for OFFBOARD.
    fn streaming(&self, now_s: f64) -> bool {
        self.stream.is_some_and(|s| {
            now_s - s.last_s <= self.params.offboard_loss_s
                && s.last_s - s.since_s >= self.params.offboard_min_stream_s
        })
    }

    /// PX4's checks on SET_POSITION_TARGET_LOCAL_NED; a valid one is proof of life.
    fn setpoint(&mut self, now_s: f64, s: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
        let ignore_position = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE;
        let ignore_velocity = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE;
        let uses_position = !s.type_mask.intersects(ignore_position);
        let uses_velocity = !s.type_mask.intersects(ignore_velocity);
        let uses_yaw = !s
            .type_mask
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
        let uses_z = !s
            .type_mask
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE);
        let uses_vz = !s
            .type_mask
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE);
        let valid = s.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED
            && for_us(s.target_system, s.target_component)
            && (uses_position || uses_velocity)
            && [s.x, s.y, s.z, s.vx, s.vy, s.vz, s.yaw]
                .iter()
                .all(|v| v.is_finite());
        if !valid {
            self.report.stream.rejected += 1;
            return;
        }
        let setpoint = Setpoint {
            x_m: if uses_position {
                s.y.into()
            } else {
                self.body.x_m
            },
            y_m: if uses_position {
                s.x.into()
            } else {
                self.body.y_m
            },
            vx_mps: if uses_velocity { s.vy.into() } else { 0.0 },
            vy_mps: if uses_velocity { s.vx.into() } else { 0.0 },
            heading_rad: if uses_yaw {
                heading_from_yaw(s.yaw.into())
            } else {
                self.body.heading_rad
            },
        };
        let stats = &mut self.report.stream;
        stats.setpoints += 1;
        let fresh = self
            .stream
            .filter(|old| now_s - old.last_s <= self.params.offboard_loss_s);
        match fresh {
            Some(old) => {
                stats.intervals_s.push(now_s - old.last_s);
                if let Some(span) = stats.spans_s.last_mut() {
                    span[1] = now_s;
                }
            }
            None => stats.spans_s.push([now_s, now_s]),
        }
        // A stream that starts is an engagement: how long after the last report it came.
        // (Each setpoint of a stream differs from the one before: the reference moves.)
        if let (None, Some(adsb_s)) = (fresh, self.last_adsb_s) {
            stats.adsb_to_setpoint_s.push(now_s - adsb_s);
        }
        self.stream = Some(Stream {
            setpoint,
            // LOCAL_NED's z is down from home, PX4's local origin here.
            up_m: uses_z.then(|| -f64::from(s.z)),
            up_mps: if uses_vz { -f64::from(s.vz) } else { 0.0 },
            last_s: now_s,
            since_s: fresh.map_or(now_s, |old| old.since_s),
        });
    }

    /// Runs physics, failsafes, faults and telemetry up to `now`.
    pub fn poll(&mut self, now: Duration, out: &mut Vec<Out>) {
        let now_s = now.as_secs_f64();
        let sent_before = out.len();
        let dt_s = 1.0 / self.params.physics_hz;
        while self.physics_s + dt_s <= now_s {
            self.physics_s += dt_s;
            self.tick(self.physics_s, dt_s, out);
        }
        let telemetry = telemetry::State {
            time_boot_ms: ((now_s - self.boot_s).max(0.0) * 1000.0) as u32,
            mode: self.mode,
            armed: self.armed,
            body: self.body,
            up_m: self.vertical.z_m,
            up_mps: self.vertical.vz_mps,
            home: self.params.home,
            home_alt_m: self.params.home_alt_m,
            target: self.target(),
            mission_item: u16::from(self.report.reached_s.is_some()),
            rc: self.params.rc,
        };
        let position_lost = self.telemetry_lost(now_s);
        self.streams.due(now_s, &telemetry, position_lost, out);
        self.silence(now_s, out, sent_before);
    }

    /// Where the mode is taking the vehicle (x, y from home, height above home): the
    /// waypoint, home on RTL, the stream's setpoint in OFFBOARD, else where it holds.
    fn target(&self) -> (f64, f64, f64) {
        let (dx, dy) = self.destination();
        match (self.mode, self.stream) {
            (Px4Mode::MISSION, _) => (dx, dy, self.params.flight_up_m),
            (Px4Mode::RTL, _) => (0.0, 0.0, self.params.flight_up_m),
            (Px4Mode::OFFBOARD, Some(s)) => (
                s.setpoint.x_m,
                s.setpoint.y_m,
                s.up_m.unwrap_or(self.hold_up_m),
            ),
            _ => (self.hold.x_m, self.hold.y_m, self.hold_up_m),
        }
    }

    /// Seconds since OFFBOARD was first entered, if it was.
    fn since_first_offboard_s(&self, t_s: f64) -> Option<f64> {
        self.first_offboard_s.map(|first| t_s - first)
    }

    /// The telemetry-loss fault: position and attitude silent on the onboard link.
    fn telemetry_lost(&self, t_s: f64) -> bool {
        let faults = &self.params.faults;
        match (
            self.since_first_offboard_s(t_s),
            faults.telemetry_loss_after_s,
        ) {
            (Some(since_s), Some(after_s)) => {
                since_s >= after_s
                    && faults
                        .telemetry_gap_s
                        .is_none_or(|gap| since_s < after_s + gap)
            }
            _ => false,
        }
    }

    /// Whether `link` carries anything now: not while the autopilot reboots, and the
    /// onboard link not while it flaps down.
    fn link_up(&self, t_s: f64, link: Link) -> bool {
        let rebooting = self.rebooted && t_s < self.boot_s;
        let flapped = link == Link::Onboard
            && self
                .params
                .faults
                .link_flap
                .zip(self.since_first_offboard_s(t_s))
                .is_some_and(|(flap, since_s)| flap.down(since_s));
        !rebooting && !flapped
    }

    /// Drops what a link that is down cannot carry from `out[from..]`.
    fn silence(&self, t_s: f64, out: &mut Vec<Out>, from: usize) {
        let kept: Vec<Out> = out
            .drain(from..)
            .filter(|(link, _)| self.link_up(t_s, *link))
            .collect();
        out.extend(kept);
    }

    /// The reboot fault: everything PX4 held in memory is gone; it comes back disarmed in
    /// AUTO.LOITER (it does not restart a mission by itself) after [`REBOOT_DOWNTIME_S`].
    fn reboot(&mut self, t_s: f64, out: &mut Vec<Out>) {
        self.rebooted = true;
        self.armed = false;
        self.stream = None;
        self.mission_started = true;
        self.boot_s = t_s + REBOOT_DOWNTIME_S;
        self.streams = Streams::px4();
        self.set_mode(t_s, Px4Mode::LOITER, "reboot", out);
    }

    /// One physics step at `t_s`: modes first (failsafe, faults, mission progress), then
    /// the airframe towards the mode's setpoint.
    fn tick(&mut self, t_s: f64, dt_s: f64, out: &mut Vec<Out>) {
        if !self.mission_started && self.params.mission_start_s.is_some_and(|s| t_s >= s) {
            self.set_mode(t_s, Px4Mode::MISSION, "command", out);
        }
        let reboot_due = self
            .params
            .faults
            .reboot_after_s
            .zip(self.since_first_offboard_s(t_s))
            .is_some_and(|(after_s, since_s)| since_s >= after_s);
        if reboot_due && !self.rebooted {
            self.reboot(t_s, out);
        }
        if let Some(since_s) = self.offboard_since_s {
            let fresh = self
                .stream
                .is_some_and(|s| t_s - s.last_s <= self.params.offboard_loss_s);
            if !fresh {
                let mode = self.params.offboard_loss_action.mode();
                self.set_mode(t_s, mode, "offboard loss", out);
                if self.descends() {
                    // What PX4 SITL said, without an RC, before it came down.
                    for link in Link::ALL {
                        let text = "Matching flight task was not able to run, Nav state: 2";
                        for m in self.texts.encode(MavSeverity::MAV_SEVERITY_ERROR, text) {
                            out.push((link, m));
                        }
                    }
                }
            } else if self
                .params
                .faults
                .pilot_takeover_after_s
                .is_some_and(|d| t_s - since_s >= d)
            {
                self.set_mode(t_s, Px4Mode::POSCTL, "pilot", out);
            }
        }
        let (dx, dy) = self.destination();
        let to_go_m = (self.body.x_m - dx).hypot(self.body.y_m - dy);
        // Only the mission reaches its waypoint (PX4's Navigator): hovering over it in
        // OFFBOARD or a hold is not the mission complete.
        if self.report.reached_s.is_none()
            && self.mode == Px4Mode::MISSION
            && to_go_m <= self.params.acceptance_radius_m
        {
            self.report.reached_s = Some(t_s);
            for link in Link::ALL {
                out.push((
                    link,
                    MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 0 }),
                ));
            }
        }
        let setpoint = match self.mode {
            Px4Mode::OFFBOARD => self.stream.map(|s| s.setpoint),
            // After the last waypoint PX4 stays in AUTO.MISSION, holding over it.
            Px4Mode::MISSION => Some(self.towards(dx, dy)),
            Px4Mode::RTL => Some(self.towards(0.0, 0.0)),
            Px4Mode::LOITER if self.repositioned => {
                Some(self.towards(self.hold.x_m, self.hold.y_m))
            }
            _ => Some(Setpoint {
                x_m: self.hold.x_m,
                y_m: self.hold.y_m,
                vx_mps: 0.0,
                vy_mps: 0.0,
                heading_rad: self.hold.heading_rad,
            }),
        };
        if let (Some(sp), true) = (setpoint, self.armed) {
            self.body.step(&self.params.point_mass, &sp, dt_s);
        }
        self.vertical(t_s, dt_s);
    }

    /// In a mode it cannot hold height in (POSCTL or ALTCTL without an RC) or landing, the
    /// vehicle comes down at [`LAND_SPEED_MPS`], and disarms [`DISARM_AFTER_LANDING_S`]
    /// after touching down.
    fn descends(&self) -> bool {
        let rc = self.params.rc || self.params.faults.pilot_takeover_after_s.is_some();
        self.mode == Px4Mode::LAND
            || (matches!(self.mode, Px4Mode::POSCTL | Px4Mode::ALTCTL) && !rc)
    }

    /// Otherwise PX4's vertical loop flies the mode's altitude: the stream's in OFFBOARD,
    /// the mission's in AUTO.MISSION and RTL, the one a hold was entered at.
    fn vertical(&mut self, t_s: f64, dt_s: f64) {
        if !self.armed {
            return;
        }
        if !self.descends() {
            let (up_m, up_mps) = match (self.mode, self.stream) {
                (Px4Mode::OFFBOARD, Some(s)) => (s.up_m.unwrap_or(self.hold_up_m), s.up_mps),
                (Px4Mode::MISSION | Px4Mode::RTL, _) => (self.params.flight_up_m, 0.0),
                _ => (self.hold_up_m, 0.0),
            };
            self.vertical
                .step(&self.params.vertical_loop, up_m, up_mps, dt_s);
            return;
        }
        let up_m = (self.vertical.z_m - LAND_SPEED_MPS * dt_s).max(0.0);
        self.vertical = VerticalAxis {
            z_m: up_m,
            vz_mps: -LAND_SPEED_MPS,
        };
        if up_m == 0.0 {
            self.vertical.vz_mps = 0.0;
            let landed_s = *self.report.landed_s.get_or_insert(t_s);
            if t_s - landed_s >= DISARM_AFTER_LANDING_S {
                self.armed = false;
            }
        }
    }

    /// PX4's mission flight to a waypoint: along the straight line at the mission speed,
    /// slowing down over the last metre to stop on it.
    fn towards(&self, x_m: f64, y_m: f64) -> Setpoint {
        let here = Pose::new(self.body.x_m, self.body.y_m, self.body.heading_rad);
        let to_go_m = here.distance_to(x_m, y_m);
        let bearing = here.bearing_to(x_m, y_m);
        let speed = self
            .params
            .speed_mps
            .min(self.params.point_mass.position_gain_per_s * to_go_m);
        Setpoint {
            x_m: self.body.x_m,
            y_m: self.body.y_m,
            vx_mps: speed * bearing.cos(),
            vy_mps: speed * bearing.sin(),
            // Over the waypoint PX4 keeps its yaw rather than spin after the last centimetre.
            heading_rad: if to_go_m > 0.5 {
                bearing
            } else {
                self.body.heading_rad
            },
        }
    }
}

/// PX4's COMMAND_ACK of `command` to its sender.
fn ack(command: MavCmd, result: MavResult, to: Sender) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.system_id,
        target_component: to.component_id,
    })
}

/// PX4 takes commands addressed to it or to everyone.
fn for_us(system_id: u8, component_id: u8) -> bool {
    (system_id == SYSTEM_ID || system_id == 0)
        && (component_id == COMPONENT_ID || component_id == 0)
}

/// A DO_SET_MODE parameter that must be a small whole number.
fn small(v: f32) -> Option<u8> {
    (v.is_finite() && v.fract() == 0.0 && (0.0..=255.0).contains(&v)).then_some(v as u8)
}

impl super::udp::Core for BenchVehicle {
    fn handle(
        &mut self,
        now: Duration,
        link: usize,
        from: Sender,
        message: &MavMessage,
        out: &mut Vec<(usize, MavMessage)>,
    ) {
        let mut mine = vec![];
        let link = if link == Link::Gcs as usize {
            Link::Gcs
        } else {
            Link::Onboard
        };
        BenchVehicle::handle(self, now, link, from, message, &mut mine);
        out.extend(mine.into_iter().map(|(l, m)| (l as usize, m)));
    }

    fn poll(&mut self, now: Duration, out: &mut Vec<(usize, MavMessage)>) {
        let mut mine = vec![];
        BenchVehicle::poll(self, now, &mut mine);
        out.extend(mine.into_iter().map(|(l, m)| (l as usize, m)));
    }

    fn finished(&self) -> bool {
        self.params.exit_when_done && self.done()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::ADSB_VEHICLE_DATA;

    const DAEMON: Sender = Sender {
        system_id: 1,
        component_id: 191,
    };

    fn at(t_s: f64) -> Duration {
        Duration::from_secs_f64(t_s)
    }

    fn set_mode(v: &mut BenchVehicle, t_s: f64, mode: Px4Mode) -> MavResult {
        let mut out = vec![];
        let command = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            param2: f32::from(mode.main),
            param3: f32::from(mode.sub),
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        v.handle(at(t_s), Link::Onboard, DAEMON, &command, &mut out);
        match out.as_slice() {
            [(Link::Onboard, MavMessage::COMMAND_ACK(a))] => {
                assert_eq!((a.target_system, a.target_component), (1, 191));
                a.result
            }
            other => panic!("{other:?}"),
        }
    }

    fn setpoint(north_m: f32, east_m: f32) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: north_m,
            y: east_m,
            z: -10.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(0x09F8),
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    /// Runs the vehicle from `from_s` to `to_s` in 10 ms polls, streaming `sp` at 10 Hz
    /// when given; returns what it sent.
    fn run(v: &mut BenchVehicle, from_s: f64, to_s: f64, sp: Option<(f32, f32)>) -> Vec<Out> {
        let mut out = vec![];
        let mut t = from_s;
        let mut k = 0u32;
        while t < to_s {
            if let (Some((n, e)), 0) = (sp, k % 10) {
                v.handle(at(t), Link::Onboard, DAEMON, &setpoint(n, e), &mut out);
            }
            v.poll(at(t), &mut out);
            k += 1;
            t = from_s + f64::from(k) * 0.01;
        }
        out
    }

    #[test]
    fn its_vertical_response_is_the_simulators_multicopters() {
        use crate::daemon::messages::{self, Setpoint as Target};
        use crate::daemon::reference::StepReference;
        // A 3-D policy's steps as the daemon streams them (climb 1.5 m, hold, descend 1 m
        // twice, hold), against the simulator's multicopter flying the same moving reference
        // at its 20 Hz (sim::flight): the same altitude, to within 10 cm all along (6.7 cm
        // at worst: the bench holds each 10 Hz setpoint for 0.1 s, the simulator moves its
        // reference every 50 ms).
        let mut v = BenchVehicle::new(VehicleParams {
            mission_start_s: None,
            ..VehicleParams::default()
        });
        let ids = crate::daemon::config::Ids {
            system_id: 1,
            component_id: 1,
        };
        let steps_m = [1.5, 0.0, -1.0, -1.0, 0.0, 0.0];
        let mut out = vec![];
        let up_at = |step: usize| 10.0 + steps_m[..step].iter().sum::<f64>();
        let reference = |step: usize, start_s: f64| {
            StepReference::new(
                (0.0, 0.0, -up_at(step)),
                Target::hold((0.0, 0.0, -up_at(step + 1)), 0.0),
                Pose::new(0.0, 0.0, 0.0),
                start_s,
                1.0,
            )
        };
        let hold = StepReference::new(
            (0.0, 0.0, -10.0),
            Target::hold((0.0, 0.0, -10.0), 0.0),
            Pose::new(0.0, 0.0, 0.0),
            0.0,
            1.0,
        );
        let (start_s, mut sim) = (
            1.0,
            VerticalAxis {
                z_m: 10.0,
                vz_mps: 0.0,
            },
        );
        let loop_params = VerticalLoopParams::default();
        let mut worst_m: f64 = 0.0;
        for k in 0..((start_s + steps_m.len() as f64) * 100.0) as u32 {
            let t = f64::from(k) * 0.01;
            let (step, r) = if t < start_s {
                (None, hold)
            } else {
                let step = ((t - start_s) as usize).min(steps_m.len() - 1);
                (Some(step), reference(step, start_s + step as f64))
            };
            if k % 10 == 0 {
                let sp = messages::setpoint(ids, (t * 1000.0) as u32, &r.at(t));
                v.handle(at(t), Link::Onboard, DAEMON, &sp, &mut out);
            }
            if k == 50 {
                assert_eq!(
                    set_mode(&mut v, t, Px4Mode::OFFBOARD),
                    MavResult::MAV_RESULT_ACCEPTED
                );
            }
            v.poll(at(t), &mut out);
            // The simulator's tick: 50 ms, the reference at the tick's start.
            if let (Some(step), 0) = (step, k % 5) {
                let z_sp = -r.at(t).down_m;
                let vz_ff = steps_m[step];
                sim.step(&loop_params, z_sp, vz_ff, 0.05);
            }
            if k % 5 == 4 && t > start_s {
                worst_m = worst_m.max((v.vertical.z_m - sim.z_m).abs());
            }
        }
        assert!(worst_m <= 0.1, "bench and simulator {worst_m:.3} m apart");
        assert!((v.vertical.z_m - 9.5).abs() < 0.1, "{:?}", v.vertical);
    }

    #[test]
    fn it_flies_the_mission_to_the_waypoint_and_holds_there() {
        let mut v = BenchVehicle::new(VehicleParams::default());
        let out = run(&mut v, 0.0, 40.0, None);
        assert_eq!(v.mode, Px4Mode::MISSION);
        let reached_s = v.report().reached_s.unwrap();
        // 3 s of hover, then 28 m (to the 2 m acceptance radius) at 1 m/s.
        assert!((30.5..31.6).contains(&reached_s), "{reached_s}");
        assert!(v.done() && (v.body.y_m - 30.0).abs() < 0.05, "{:?}", v.body);
        assert!(out
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::MISSION_ITEM_REACHED(_))));
    }

    #[test]
    fn offboard_needs_a_stream_and_falls_back_when_it_stops() {
        let mut v = BenchVehicle::new(VehicleParams::default());
        run(&mut v, 0.0, 5.0, None);
        assert_eq!(
            set_mode(&mut v, 5.0, Px4Mode::OFFBOARD),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        assert_eq!(v.mode, Px4Mode::MISSION);
        run(&mut v, 5.0, 5.5, Some((3.0, 1.0)));
        assert_eq!(
            set_mode(&mut v, 5.5, Px4Mode::OFFBOARD),
            MavResult::MAV_RESULT_ACCEPTED
        );
        run(&mut v, 5.5, 10.0, Some((3.0, 1.0)));
        let b = v.body;
        assert_eq!(v.mode, Px4Mode::OFFBOARD, "{:?}", v.report().modes);
        assert!(
            (b.y_m - 3.0).abs() < 0.1 && (b.x_m - 1.0).abs() < 0.1,
            "{b:?}"
        );
        // The last setpoint came at 9.9 s: COM_OF_LOSS_T later, AUTO.LOITER (the bench's
        // COM_OBL_RC_ACT 5).
        run(&mut v, 10.0, 10.85, None);
        assert_eq!(v.mode, Px4Mode::OFFBOARD);
        run(&mut v, 10.85, 11.0, None);
        assert_eq!(v.mode, Px4Mode::LOITER);
        let last = v.report().modes.last().cloned().unwrap();
        assert_eq!(
            (last.mode.as_str(), last.cause),
            ("AUTO.LOITER", "offboard loss")
        );
        let s = v.report().stream;
        assert!(
            s.intervals_s.iter().all(|i| (i - 0.1).abs() < 1e-6),
            "{s:?}"
        );
    }

    /// Offboard loss as PX4 reacts to it, by `COM_OBL_RC_ACT` and whether an RC is there:
    /// the default (Position) without an RC comes down blind and disarms on the ground.
    #[test]
    fn current_mode_comes_every_2_s_or_as_often_as_asked() {
        let is_mode = |m: &MavMessage| matches!(m, MavMessage::CURRENT_MODE(_));
        let mut v = BenchVehicle::new(VehicleParams::default());
        let out = run(&mut v, 0.0, 4.0, None);
        assert_eq!(onboard(&out, is_mode), 2);
        let ask = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: 436.0,
            param2: 100_000.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let mut acks = vec![];
        v.handle(at(4.0), Link::Onboard, DAEMON, &ask, &mut acks);
        assert!(
            matches!(&acks[..], [(Link::Onboard, MavMessage::COMMAND_ACK(a))]
            if a.result == MavResult::MAV_RESULT_ACCEPTED)
        );
        let out = run(&mut v, 4.0, 5.0, None);
        assert_eq!(onboard(&out, is_mode), 10);
        let gcs = out
            .iter()
            .filter(|(l, m)| *l == Link::Gcs && is_mode(m))
            .count();
        assert!(gcs <= 1, "the other link keeps its rate");
    }

    #[test]
    fn it_answers_the_daemons_settings_check_as_px4_does() {
        use crate::daemon::px4_settings::{Param, Px4Settings};
        for (action, rc) in [
            (OffboardLossAction::Position, false),
            (OffboardLossAction::Hold, false),
            (OffboardLossAction::Position, true),
        ] {
            let mut v = BenchVehicle::new(VehicleParams {
                offboard_loss_action: action,
                rc,
                ..VehicleParams::default()
            });
            let mut settings = Px4Settings::new(0.35);
            let mut out = vec![];
            for request in settings.requests(0.0, (SYSTEM_ID, COMPONENT_ID)) {
                v.handle(at(0.0), Link::Onboard, DAEMON, &request, &mut out);
            }
            out.extend(run(&mut v, 0.0, 0.5, None));
            assert_eq!(
                onboard(&out, |m| matches!(m, MavMessage::PARAM_VALUE(_))),
                3
            );
            for (_, m) in &out {
                settings.update(m);
            }
            assert!(!settings.pending(0.5));
            assert_eq!(
                settings.value(Param::ComOblRcAct),
                Some(f64::from(action.param()))
            );
            assert_eq!(settings.value(Param::ComOfLossT), Some(1.0));
            assert_eq!(settings.value(Param::NavTraffAvoid), Some(1.0));
            assert_eq!(settings.rc(), Some(rc));
            let blind = action == OffboardLossAction::Position && !rc;
            assert_eq!(!settings.hazards().is_empty(), blind, "{action:?}, rc {rc}");
        }
        // An unknown name goes unanswered; an index is answered.
        let mut v = BenchVehicle::new(VehicleParams::default());
        let mut out = vec![];
        let read = |param_id: &str, param_index: i16| {
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index,
                target_system: 1,
                target_component: 1,
                param_id: param_id.into(),
            })
        };
        v.handle(
            at(0.0),
            Link::Onboard,
            DAEMON,
            &read("SYS_AUTOSTART", -1),
            &mut out,
        );
        assert!(out.is_empty());
        v.handle(at(0.0), Link::Onboard, DAEMON, &read("", 1), &mut out);
        assert!(
            matches!(&out[..], [(Link::Onboard, MavMessage::PARAM_VALUE(p))]
            if p.param_id.to_str().unwrap() == "COM_OF_LOSS_T" && p.param_index == 1)
        );
    }

    #[test]
    fn offboard_loss_follows_com_obl_rc_act_and_descends_without_rc() {
        let lose_offboard = |action, rc| {
            let mut v = BenchVehicle::new(VehicleParams {
                offboard_loss_action: action,
                rc,
                ..VehicleParams::default()
            });
            run(&mut v, 0.0, 5.0, Some((3.0, 0.0)));
            assert_eq!(
                set_mode(&mut v, 5.0, Px4Mode::OFFBOARD),
                MavResult::MAV_RESULT_ACCEPTED
            );
            let out = run(&mut v, 5.0, 7.0, None);
            (v, out)
        };
        let (mut v, out) = lose_offboard(OffboardLossAction::Position, false);
        assert_eq!(v.mode, Px4Mode::POSCTL);
        let said = out.iter().any(|(_, m)| {
            matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap().starts_with("Matching flight task"))
        });
        assert!(said, "PX4's complaint");
        let loss_s = v.report().modes.last().unwrap().t_s;
        let up_m = v.report().final_up_m;
        assert!(
            (up_m - (10.0 - LAND_SPEED_MPS * (7.0 - loss_s))).abs() < 0.02,
            "{up_m}"
        );
        // 10 m at 0.7 m/s: down 14.3 s after the loss, disarmed 2 s later.
        let down_s = loss_s + 10.0 / LAND_SPEED_MPS;
        run(&mut v, 7.0, down_s - 0.1, None);
        assert!(v.armed && v.report().landed_s.is_none());
        run(&mut v, down_s - 0.1, down_s + 1.0, None);
        let landed_s = v.report().landed_s.expect("landed");
        assert!((landed_s - down_s).abs() < 0.02, "{landed_s} vs {down_s}");
        assert!(v.armed, "not yet disarmed");
        run(&mut v, down_s + 1.0, down_s + 2.1, None);
        assert!(
            !v.armed,
            "disarmed {DISARM_AFTER_LANDING_S} s after touching down"
        );
        assert_eq!(v.report().final_up_m, 0.0);

        for (action, rc, mode) in [
            (OffboardLossAction::Hold, false, Px4Mode::LOITER),
            (OffboardLossAction::Position, true, Px4Mode::POSCTL),
        ] {
            let (mut v, _) = lose_offboard(action, rc);
            run(&mut v, 7.0, 25.0, None);
            assert_eq!(v.mode, mode);
            assert!(
                v.armed && v.report().landed_s.is_none(),
                "{action:?}, rc {rc}"
            );
            assert_eq!(v.report().final_up_m, 10.0, "holds its height");
        }
        let (mut v, _) = lose_offboard(OffboardLossAction::Land, true);
        assert_eq!(v.mode, Px4Mode::LAND);
        run(&mut v, 7.0, 25.0, None);
        assert!(v.report().landed_s.is_some(), "lands even with an RC");
    }

    #[test]
    fn faults_refuse_offboard_and_take_over() {
        let mut v = streamed_to_5_s(Faults {
            refuse_offboard: true,
            ..Faults::default()
        });
        assert_eq!(
            set_mode(&mut v, 5.0, Px4Mode::OFFBOARD),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        let mut v = in_offboard_at_5_s(Faults {
            pilot_takeover_after_s: Some(1.0),
            telemetry_loss_after_s: Some(0.5),
            ..Faults::default()
        });
        let out = run(&mut v, 5.0, 6.2, Some((3.0, 0.0)));
        assert_eq!(v.mode, Px4Mode::POSCTL);
        assert_eq!(v.report().modes.last().unwrap().cause, "pilot");
        let late: Vec<_> = run(&mut v, 6.2, 7.2, None);
        assert!(out
            .iter()
            .any(|(l, m)| *l == Link::Onboard && matches!(m, MavMessage::GLOBAL_POSITION_INT(_))));
        assert!(!late.iter().any(|(l, m)| *l == Link::Onboard
            && matches!(
                m,
                MavMessage::GLOBAL_POSITION_INT(_) | MavMessage::ATTITUDE(_)
            )));
        assert!(late
            .iter()
            .any(|(l, m)| *l == Link::Onboard && matches!(m, MavMessage::HEARTBEAT(_))));
    }

    /// A vehicle with `faults`, streamed to from boot to 5 s.
    fn streamed_to_5_s(faults: Faults) -> BenchVehicle {
        let mut v = BenchVehicle::new(VehicleParams {
            faults,
            ..VehicleParams::default()
        });
        run(&mut v, 0.0, 5.0, Some((3.0, 0.0)));
        v
    }

    /// A vehicle with `faults` that entered OFFBOARD at 5 s.
    fn in_offboard_at_5_s(faults: Faults) -> BenchVehicle {
        let mut v = streamed_to_5_s(faults);
        assert_eq!(
            set_mode(&mut v, 5.0, Px4Mode::OFFBOARD),
            MavResult::MAV_RESULT_ACCEPTED
        );
        v
    }

    fn onboard(out: &[Out], f: fn(&MavMessage) -> bool) -> usize {
        out.iter()
            .filter(|(l, m)| *l == Link::Onboard && f(m))
            .count()
    }

    fn is_position(m: &MavMessage) -> bool {
        matches!(m, MavMessage::GLOBAL_POSITION_INT(_))
    }

    #[test]
    fn a_telemetry_gap_ends_and_position_resumes() {
        let mut v = in_offboard_at_5_s(Faults {
            telemetry_loss_after_s: Some(0.5),
            telemetry_gap_s: Some(1.0),
            ..Faults::default()
        });
        let before = run(&mut v, 5.0, 5.5, Some((3.0, 0.0)));
        let gap = run(&mut v, 5.5, 6.5, Some((3.0, 0.0)));
        let after = run(&mut v, 6.5, 7.0, Some((3.0, 0.0)));
        assert!(onboard(&before, is_position) >= 20);
        assert_eq!(onboard(&gap, is_position), 0);
        assert!(onboard(&after, is_position) >= 20);
        assert!(onboard(&gap, |m| matches!(m, MavMessage::HEARTBEAT(_))) >= 1);
        assert_eq!(v.mode, Px4Mode::OFFBOARD, "the setpoints still arrive");
    }

    #[test]
    fn a_flapping_link_is_silent_both_ways_and_offboard_fails_safe() {
        let flap = LinkFlap {
            after_s: 0.5,
            silent_s: 2.0,
            every_s: 3.0,
            count: 2,
        };
        let mut v = in_offboard_at_5_s(Faults {
            link_flap: Some(flap),
            ..Faults::default()
        });
        run(&mut v, 5.0, 5.5, Some((3.0, 0.0)));
        // Down 5.5–7.5 s: nothing out on the onboard link, setpoints lost, so COM_OF_LOSS_T
        // after the last one that got through (5.4 s) PX4's failsafe holds in AUTO.LOITER.
        let down = run(&mut v, 5.5, 7.5, Some((3.0, 0.0)));
        assert_eq!(onboard(&down, |_| true), 0);
        assert!(down.iter().any(|(l, _)| *l == Link::Gcs));
        assert!(v.report().dropped_by_faults >= 19);
        let last = v.report().modes.last().cloned().unwrap();
        assert_eq!(
            (last.mode.as_str(), last.cause),
            ("AUTO.LOITER", "offboard loss")
        );
        assert!((last.t_s - 6.4).abs() < 0.02, "{last:?}");
        let up = run(&mut v, 7.5, 8.5, None);
        assert!(onboard(&up, is_position) >= 45);
        let second = run(&mut v, 8.5, 10.5, None);
        assert_eq!(
            onboard(&second, |_| true),
            0,
            "the second outage, 8.5–10.5 s"
        );
        let third = run(&mut v, 10.5, 13.0, None);
        assert!(onboard(&third, is_position) >= 120, "two outages only");
        assert_eq!(
            v.report().stream.spans_s,
            vec![[0.0, 5.4]],
            "one stream, cut by the first outage"
        );
    }

    #[test]
    fn a_reboot_goes_silent_then_comes_back_disarmed_with_its_clock_reset() {
        let mut v = in_offboard_at_5_s(Faults {
            reboot_after_s: Some(1.0),
            ..Faults::default()
        });
        let before = run(&mut v, 5.0, 6.05, Some((3.0, 0.0)));
        let boot_ms = |out: &[Out]| {
            out.iter()
                .filter_map(|(_, m)| match m {
                    MavMessage::GLOBAL_POSITION_INT(g) => Some(g.time_boot_ms),
                    _ => None,
                })
                .collect::<Vec<_>>()
        };
        assert!(boot_ms(&before).iter().all(|t| *t >= 5000));
        // Rebooted at 6.0 s (a physics step of 10 ms later at most).
        let down = run(&mut v, 6.05, 6.0 + REBOOT_DOWNTIME_S, Some((3.0, 0.0)));
        assert!(down.is_empty(), "{down:?}");
        let back = run(&mut v, 8.05, 9.0, Some((3.0, 0.0)));
        let times = boot_ms(&back);
        assert!(
            times[0] < 100 && times.windows(2).all(|w| w[0] <= w[1]),
            "{times:?}"
        );
        let beat = back.iter().find_map(|(_, m)| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        });
        let beat = beat.unwrap();
        assert!(!beat
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        assert_eq!(Px4Mode::from_custom_mode(beat.custom_mode), Px4Mode::LOITER);
        assert_eq!(v.report().modes.last().unwrap().cause, "reboot");
        // Setpoints after the reboot do not put it back in OFFBOARD or move it.
        let (x, y) = (v.body.x_m, v.body.y_m);
        run(&mut v, 9.0, 11.0, Some((3.0, 5.0)));
        assert_eq!((v.mode, v.body.x_m, v.body.y_m), (Px4Mode::LOITER, x, y));
    }

    #[test]
    fn what_the_daemon_tells_the_pilot_is_in_the_report() {
        let mut v = BenchVehicle::new(VehicleParams::default());
        let text = "CAS: recorder write failed, flying on";
        let long = format!("{text}; {}", "and more ".repeat(10))[..120].to_string();
        assert_eq!(long.len(), 120);
        let mut texts = StatusTexts::default();
        for (t, said) in [(1.5, text), (2.0, long.as_str())] {
            for message in texts.encode(MavSeverity::MAV_SEVERITY_ERROR, said) {
                v.handle(at(t), Link::Onboard, DAEMON, &message, &mut vec![]);
            }
        }
        assert_eq!(
            v.report().statustexts,
            vec![(1.5, text.to_string()), (2.0, long.clone())],
            "a chunked text is heard whole"
        );
    }

    #[test]
    fn adsb_is_relayed_to_the_other_link_and_telemetry_has_px4s_rates() {
        let mut v = BenchVehicle::new(VehicleParams::default());
        let mut out = vec![];
        let report = ADSB_VEHICLE_DATA {
            ICAO_address: 7,
            flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS | AdsbFlags::ADSB_FLAGS_SIMULATED,
            ..Default::default()
        };
        let gcs = Sender {
            system_id: 255,
            component_id: 190,
        };
        v.handle(
            at(0.0),
            Link::Gcs,
            gcs,
            &MavMessage::ADSB_VEHICLE(report),
            &mut out,
        );
        match out.as_slice() {
            [(Link::Onboard, MavMessage::ADSB_VEHICLE(a))] => {
                assert_eq!(a.flags, AdsbFlags::ADSB_FLAGS_VALID_COORDS)
            }
            other => panic!("{other:?}"),
        }
        let out = run(&mut v, 0.0, 10.0, None);
        // Within one message of the rate over 10 s (the schedule is in floating point).
        let count = |link: Link, f: fn(&MavMessage) -> bool| {
            out.iter().filter(|(l, m)| *l == link && f(m)).count() as i64
        };
        let near = |n: i64, expected: i64| (n - expected).abs() <= 1;
        assert!(near(
            count(Link::Onboard, |m| matches!(m, MavMessage::ATTITUDE(_))),
            1000
        ));
        assert!(near(
            count(Link::Onboard, |m| matches!(
                m,
                MavMessage::GLOBAL_POSITION_INT(_)
            )),
            500
        ));
        assert!(near(
            count(Link::Onboard, |m| matches!(m, MavMessage::ODOMETRY(_))),
            300
        ));
        assert!(near(
            count(Link::Onboard, |m| matches!(m, MavMessage::HEARTBEAT(_))),
            10
        ));
        assert!(near(
            count(Link::Onboard, |m| matches!(m, MavMessage::HOME_POSITION(_))),
            5
        ));
        assert!(near(
            count(Link::Gcs, |m| matches!(
                m,
                MavMessage::GLOBAL_POSITION_INT(_)
            )),
            50
        ));
        let beat = out.iter().find_map(|(_, m)| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        });
        let beat = beat.unwrap();
        assert_eq!(
            beat.autopilot,
            mavlink::dialects::common::MavAutopilot::MAV_AUTOPILOT_PX4
        );
        assert_eq!(beat.custom_mode, 0x0304_0000, "boots in AUTO.LOITER");
    }
}
