//! The daemon's state machine against a scripted PX4, with a simulated clock: every case
//! of the must-show list, run at full speed and deterministically.
//!
//! The scripted vehicle answers as MAVLINK.md says PX4 does: telemetry at 50 Hz, HEARTBEAT
//! at 1 Hz (mode changes show in the next one), DO_SET_MODE ACKed and OFFBOARD entered only
//! after a setpoint stream, AUTO.MISSION flying North at 1 m/s, OFFBOARD flying to the
//! setpoint, and POSCTL after 1 s without setpoints. It answers PARAM_REQUEST_READ for the
//! failsafe settings the daemon checks (integers bytewise, as PX4 does: the recommended
//! COM_OBL_RC_ACT 5 unless a test sets another) and sends SYS_STATUS with its HEARTBEAT.
//! Asked with MAV_CMD_SET_MESSAGE_INTERVAL, it streams CURRENT_MODE at that rate.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::*;
use px4_cas::bench::flood::Flood;
use px4_cas::cas::executor::McviExecutor;
use px4_cas::cas::Avoidance;
use px4_cas::daemon::config::{Fallback, Floor, Mode};
use px4_cas::daemon::frames::{LatLon, Px4Mode, EARTH_RADIUS_M};
use px4_cas::daemon::machine::{Control, Shutdown};
use px4_cas::daemon::messages::Setpoint;
use px4_cas::daemon::record::TickRecord;
use px4_cas::daemon::{Daemon, DaemonConfig, Outputs, Sender};
use px4_cas::encounter::policy::EncounterPolicy;

const DT_S: f64 = 0.02;
const LAT0_DEG: f64 = 47.3977446;
const LON0_DEG: f64 = 8.5455937;
const PX4: Sender = Sender {
    system_id: 1,
    component_id: 1,
};

fn policy() -> Arc<EncounterPolicy> {
    Arc::new(
        EncounterPolicy::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/default.json"))
            .unwrap(),
    )
}

/// The shipped 3-D policy (climb, descend, hold beside the turns).
fn policy_3d() -> Arc<EncounterPolicy> {
    Arc::new(
        EncounterPolicy::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/3d.json"))
            .unwrap(),
    )
}

/// The index of the observation a record names, in the shipped policy's sensor model.
fn observation_index(name: &str) -> usize {
    let sensor = policy().model.sensor().clone();
    (0..sensor.count())
        .find(|o| sensor.name(*o) == name)
        .unwrap_or_else(|| panic!("no observation {name:?}"))
}

#[derive(Clone, Copy, PartialEq)]
enum Answer {
    Px4,
    Deny,
    /// Every OFFBOARD request TEMPORARILY_REJECTED, other modes as PX4.
    DenyOffboard,
    /// The link is down: commands do not arrive.
    Nothing,
}

/// A message the daemon sent, with the time.
struct Sent {
    t_s: f64,
    message: MavMessage,
}

/// A scripted PX4 plus an intruder broadcasting ADS-B.
struct Sim {
    daemon: Daemon,
    t_s: f64,
    mode: Px4Mode,
    armed: bool,
    north_m: f64,
    east_m: f64,
    down_m: f64,
    yaw_rad: f64,
    intruder: Option<(f64, f64, f64, f64)>, // north, east, v_north, v_east
    /// The intruder's height above home and vertical rate (up positive), m, m/s.
    intruder_up: (f64, f64),
    /// One-off ADS-B addresses around the vehicle, fed with the intruder's reports.
    flood: Option<Flood>,
    adsb_flags: AdsbFlags,
    telemetry: bool,
    heartbeats: bool,
    /// When the simulated PX4 (last) booted: its `time_boot_ms` counts from here.
    boot_s: f64,
    /// The daemon's loop is stalled: time passes, nothing is polled.
    stalled: bool,
    answer: Answer,
    last_setpoint: Option<(f64, Setpoint)>,
    setpoints_seen: usize,
    next_heartbeat_s: f64,
    next_adsb_s: f64,
    /// COM_OBL_RC_ACT, COM_OF_LOSS_T, NAV_TRAFF_AVOID as PX4 answers them; `None`: it
    /// does not answer PARAM_REQUEST_READ.
    px4_params: Option<[f64; 3]>,
    /// SYS_STATUS says an RC is connected.
    rc: bool,
    /// CURRENT_MODE's period once the daemon asked for one, and when the next is due.
    current_mode: Option<(f64, f64)>,
    /// Where a DO_REPOSITION sent the vehicle (north, east): AUTO.LOITER flies there.
    reposition: Option<(f64, f64)>,
    /// The mission's waypoint (north, east), sent as POSITION_TARGET_GLOBAL_INT with the
    /// HEARTBEAT while in AUTO.MISSION, as PX4 does at 1 Hz.
    waypoint: Option<(f64, f64)>,
    sent: Vec<Sent>,
    records: Vec<TickRecord>,
    notices: Vec<(f64, String)>,
}

impl Sim {
    fn new(mode: Mode) -> Sim {
        let config = DaemonConfig {
            mode,
            ..DaemonConfig::default()
        };
        Sim::with(config)
    }

    fn with(config: DaemonConfig) -> Sim {
        Sim::flying(config, policy())
    }

    /// The daemon flying `policy` (home 489 m AMSL, the mission 10 m above it).
    fn flying(config: DaemonConfig, policy: Arc<EncounterPolicy>) -> Sim {
        Sim {
            daemon: Daemon::new(&config, policy),
            t_s: 0.0,
            mode: Px4Mode::MISSION,
            armed: true,
            north_m: 0.0,
            east_m: 0.0,
            down_m: -10.0,
            yaw_rad: 0.0,
            intruder: Some((20.0, 1.0, -1.0, 0.0)),
            intruder_up: (10.0, 0.0),
            flood: None,
            adsb_flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS
                | AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE
                | AdsbFlags::ADSB_FLAGS_VALID_HEADING
                | AdsbFlags::ADSB_FLAGS_VALID_VELOCITY
                | AdsbFlags::ADSB_FLAGS_VERTICAL_VELOCITY_VALID,
            telemetry: true,
            heartbeats: true,
            boot_s: 0.0,
            stalled: false,
            answer: Answer::Px4,
            last_setpoint: None,
            setpoints_seen: 0,
            next_heartbeat_s: 0.0,
            next_adsb_s: 0.0,
            px4_params: Some([5.0, 1.0, 1.0]),
            rc: false,
            current_mode: None,
            reposition: None,
            waypoint: None,
            sent: vec![],
            records: vec![],
            notices: vec![],
        }
    }

    fn now(&self) -> Duration {
        Duration::from_secs_f64(self.t_s)
    }

    fn feed(&mut self, message: MavMessage) {
        let mut out = Outputs::default();
        self.daemon.handle(self.now(), PX4, &message, &mut out);
        self.take(out);
    }

    fn take(&mut self, out: Outputs) {
        for o in out.messages {
            self.sent.push(Sent {
                t_s: self.t_s,
                message: o.message.clone(),
            });
            self.react(o.message);
        }
        self.records.extend(out.records);
        self.notices
            .extend(out.notices.into_iter().map(|n| (self.t_s, n.text)));
    }

    /// AMSL altitude, mm, of a height above home (489 m AMSL; PX4's local origin too).
    fn altitude_mm(up_m: f64) -> i32 {
        489_000 + (up_m * 1000.0).round() as i32
    }

    fn geodetic(north_m: f64, east_m: f64) -> (i32, i32) {
        let lat = LAT0_DEG + (north_m / EARTH_RADIUS_M).to_degrees();
        let lon = LON0_DEG + (east_m / (EARTH_RADIUS_M * LAT0_DEG.to_radians().cos())).to_degrees();
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }

    fn heartbeat(&self) -> MavMessage {
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: (u32::from(self.mode.sub) << 24) | (u32::from(self.mode.main) << 16),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// PARAM_VALUE of the parameter `name` as PX4 sends it, if PX4 has it.
    fn param_value(&self, name: &str) -> Option<MavMessage> {
        let names = ["COM_OBL_RC_ACT", "COM_OF_LOSS_T", "NAV_TRAFF_AVOID"];
        let index = names.iter().position(|n| *n == name)?;
        let value = self.px4_params?[index];
        let (param_value, param_type) = if name == "COM_OF_LOSS_T" {
            (value as f32, MavParamType::MAV_PARAM_TYPE_REAL32)
        } else {
            (
                f32::from_bits(value as i32 as u32),
                MavParamType::MAV_PARAM_TYPE_INT32,
            )
        };
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value,
            param_count: 3,
            param_index: index as u16,
            param_id: name.into(),
            param_type,
        }))
    }

    /// A ground station sets one of PX4's parameters: PX4 broadcasts the new value.
    fn set_param(&mut self, name: &str, value: f64) {
        let index = ["COM_OBL_RC_ACT", "COM_OF_LOSS_T", "NAV_TRAFF_AVOID"]
            .iter()
            .position(|n| *n == name)
            .unwrap();
        self.px4_params.as_mut().unwrap()[index] = value;
        let broadcast = self.param_value(name).unwrap();
        self.feed(broadcast);
    }

    fn sys_status(&self) -> MavMessage {
        let receiver = if self.rc {
            MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        } else {
            MavSysStatusSensor::empty()
        };
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: receiver,
            onboard_control_sensors_enabled: MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER,
            onboard_control_sensors_health: receiver,
            ..Default::default()
        })
    }

    /// What PX4 does with a message from the daemon.
    fn react(&mut self, message: MavMessage) {
        match message {
            MavMessage::COMMAND_INT(c) if c.command == MavCmd::MAV_CMD_DO_REPOSITION => {
                let lat = f64::from(c.x) / 1e7;
                let lon = f64::from(c.y) / 1e7;
                let north_m = (lat - LAT0_DEG).to_radians() * EARTH_RADIUS_M;
                let east_m =
                    (lon - LON0_DEG).to_radians() * EARTH_RADIUS_M * LAT0_DEG.to_radians().cos();
                self.reposition = Some((north_m, east_m));
                self.mode = Px4Mode::LOITER;
                self.feed(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: c.command,
                    result: MavResult::MAV_RESULT_ACCEPTED,
                    progress: 0,
                    result_param2: 0,
                    target_system: 1,
                    target_component: 191,
                }));
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                if let Some(value) = self.param_value(r.param_id.to_str().unwrap()) {
                    self.feed(value);
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
                self.last_setpoint = Some((
                    self.t_s,
                    Setpoint {
                        north_m: s.x.into(),
                        east_m: s.y.into(),
                        down_m: s.z.into(),
                        yaw_rad: s.yaw.into(),
                        north_mps: s.vx.into(),
                        east_mps: s.vy.into(),
                        down_mps: s.vz.into(),
                    },
                ));
                self.setpoints_seen += 1;
            }
            MavMessage::COMMAND_LONG(_) if self.answer == Answer::Nothing => {}
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                assert_eq!(c.param1, 436.0, "only CURRENT_MODE is asked for");
                self.current_mode = Some((f64::from(c.param2) / 1e6, self.t_s));
                self.feed(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: c.command,
                    result: MavResult::MAV_RESULT_ACCEPTED,
                    progress: 0,
                    result_param2: 0,
                    target_system: 1,
                    target_component: 191,
                }));
            }
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                let target = Px4Mode {
                    main: c.param2 as u8,
                    sub: c.param3 as u8,
                };
                let streaming = self
                    .last_setpoint
                    .is_some_and(|(t, _)| self.t_s - t < 0.5 && self.setpoints_seen >= 3);
                let result = match self.answer {
                    Answer::Deny | Answer::Nothing => MavResult::MAV_RESULT_DENIED,
                    Answer::DenyOffboard if target == Px4Mode::OFFBOARD => {
                        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    }
                    Answer::Px4 | Answer::DenyOffboard => {
                        // As seen on SITL: OFFBOARD without a stream is ACCEPTED and ignored.
                        if target != Px4Mode::OFFBOARD || streaming {
                            self.mode = target;
                        }
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                };
                let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: MavCmd::MAV_CMD_DO_SET_MODE,
                    result,
                    progress: 0,
                    result_param2: 0,
                    target_system: 1,
                    target_component: 191,
                });
                // SITL's pcap: PX4 sends each DO_SET_MODE ack twice.
                self.feed(ack.clone());
                self.feed(ack);
            }
            _ => {}
        }
    }

    /// Advances the world by one 20 ms step and lets the daemon run.
    fn step(&mut self) {
        self.t_s += DT_S;
        let speed_mps = 1.0;
        if self.mode == Px4Mode::MISSION {
            self.north_m += speed_mps * DT_S;
            self.yaw_rad = 0.0;
        } else if let (Px4Mode::LOITER, Some((n, e))) = (self.mode, self.reposition) {
            let (dn, de) = (n - self.north_m, e - self.east_m);
            let d = dn.hypot(de);
            let step = (speed_mps * DT_S).min(d);
            if d > 1e-9 {
                self.north_m += dn / d * step;
                self.east_m += de / d * step;
            }
        } else if self.mode == Px4Mode::OFFBOARD {
            match self.last_setpoint {
                Some((t, sp)) if self.t_s - t <= 1.0 => {
                    let (dn, de) = (sp.north_m - self.north_m, sp.east_m - self.east_m);
                    let d = dn.hypot(de);
                    let step = (speed_mps * DT_S).min(d);
                    if d > 1e-9 {
                        self.north_m += dn / d * step;
                        self.east_m += de / d * step;
                    }
                    let climb_mps = 1.5;
                    self.down_m +=
                        (sp.down_m - self.down_m).clamp(-climb_mps * DT_S, climb_mps * DT_S);
                    self.yaw_rad = sp.yaw_rad;
                }
                _ => self.mode = Px4Mode { main: 3, sub: 0 }, // offboard loss: POSCTL
            }
        }
        if let Some((n, e, vn, ve)) = self.intruder.as_mut() {
            *n += *vn * DT_S;
            *e += *ve * DT_S;
            self.intruder_up.0 += self.intruder_up.1 * DT_S;
        }
        if self.telemetry {
            let (lat, lon) = Sim::geodetic(self.north_m, self.east_m);
            let time_boot_ms = ((self.t_s - self.boot_s) * 1000.0) as u32;
            self.feed(MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat,
                lon,
                alt: Sim::altitude_mm(-self.down_m),
                vx: 100,
                ..Default::default()
            }));
            self.feed(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms,
                x: self.north_m as f32,
                y: self.east_m as f32,
                z: self.down_m as f32,
                ..Default::default()
            }));
            self.feed(MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                yaw: self.yaw_rad as f32,
                ..Default::default()
            }));
        }
        if let Some((period_s, due_s)) = self.current_mode.filter(|_| self.heartbeats) {
            if self.t_s >= due_s {
                self.current_mode = Some((period_s, due_s + period_s));
                let custom_mode =
                    (u32::from(self.mode.sub) << 24) | (u32::from(self.mode.main) << 16);
                self.feed(MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
                    custom_mode,
                    intended_custom_mode: custom_mode,
                    ..Default::default()
                }));
            }
        }
        if self.t_s >= self.next_heartbeat_s && self.heartbeats {
            self.next_heartbeat_s += 1.0;
            self.feed(self.heartbeat());
            self.feed(self.sys_status());
            let (latitude, longitude) = Sim::geodetic(0.0, 0.0);
            self.feed(MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude,
                longitude,
                altitude: 489_000,
                q: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            }));
            if let (Some((n, e)), Px4Mode::MISSION) = (self.waypoint, self.mode) {
                let (lat_int, lon_int) = Sim::geodetic(n, e);
                self.feed(MavMessage::POSITION_TARGET_GLOBAL_INT(
                    POSITION_TARGET_GLOBAL_INT_DATA {
                        lat_int,
                        lon_int,
                        alt: 499.0,
                        ..Default::default()
                    },
                ));
            }
        }
        if self.t_s >= self.next_adsb_s {
            self.next_adsb_s += 0.5;
            if let Some((n, e, vn, ve)) = self.intruder {
                let (lat, lon) = Sim::geodetic(n, e);
                let course = ve.atan2(vn).to_degrees().rem_euclid(360.0);
                self.feed(MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA {
                    ICAO_address: 0x4840D6,
                    lat,
                    lon,
                    altitude: Sim::altitude_mm(self.intruder_up.0),
                    ver_velocity: (self.intruder_up.1 * 100.0).round() as i16,
                    heading: (course * 100.0).round() as u16,
                    hor_velocity: (vn.hypot(ve) * 100.0).round() as u16,
                    flags: self.adsb_flags,
                    callsign: "INTRUDR1".into(),
                    ..Default::default()
                }));
            }
        }
        if let Some(flood) = self.flood.as_mut() {
            let (lat, lon) = Sim::geodetic(self.north_m, self.east_m);
            let mut reports = vec![];
            let around = LatLon::from_e7(lat, lon).unwrap();
            flood.due(self.t_s, around, 499_000, &mut reports);
            for r in reports {
                self.feed(MavMessage::ADSB_VEHICLE(r));
            }
        }
        if !self.stalled {
            let mut out = Outputs::default();
            self.daemon.poll(self.now(), &mut out);
            self.take(out);
        }
    }

    fn run_until(&mut self, t_s: f64) {
        while self.t_s < t_s - 1e-9 {
            self.step();
        }
    }

    /// Runs until `done` holds (at most `limit_s` more seconds); returns the time.
    fn run_until_that(&mut self, limit_s: f64, done: impl Fn(&Sim) -> bool) -> f64 {
        let end = self.t_s + limit_s;
        while !done(self) {
            assert!(self.t_s < end, "not reached within {limit_s} s");
            self.step();
        }
        self.t_s
    }

    fn set_mode_commands(&self) -> Vec<(f64, Px4Mode)> {
        self.sent
            .iter()
            .filter_map(|s| match &s.message {
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => Some((
                    s.t_s,
                    Px4Mode {
                        main: c.param2 as u8,
                        sub: c.param3 as u8,
                    },
                )),
                _ => None,
            })
            .collect()
    }

    fn setpoint_times(&self) -> Vec<f64> {
        self.sent
            .iter()
            .filter(|s| matches!(s.message, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)))
            .map(|s| s.t_s)
            .collect()
    }

    /// Mode commands and setpoints: what flies the vehicle (not the CURRENT_MODE rate).
    fn commands_sent(&self) -> usize {
        self.sent
            .iter()
            .filter(|s| match &s.message {
                MavMessage::COMMAND_LONG(c) => c.command == MavCmd::MAV_CMD_DO_SET_MODE,
                m => matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)),
            })
            .count()
    }

    fn noticed(&self, needle: &str) -> bool {
        self.notices.iter().any(|(_, n)| n.contains(needle))
    }
}

fn avoiding(s: &Sim) -> bool {
    s.daemon.control() == Control::Avoiding
}

#[test]
fn detection_streams_setpoints_before_requesting_offboard() {
    let mut sim = Sim::new(Mode::Active);
    let t = sim.run_until_that(20.0, avoiding);
    let commands = sim.set_mode_commands();
    let setpoints = sim.setpoint_times();
    let (first_request_s, mode) = commands[0];
    assert_eq!(mode, Px4Mode::OFFBOARD);
    let before: Vec<f64> = setpoints
        .iter()
        .copied()
        .filter(|&s| s < first_request_s)
        .collect();
    assert!(
        before.len() >= 5,
        "{} setpoints before the request",
        before.len()
    );
    assert!(first_request_s - before[0] >= 0.5 - 1e-9, "prestream 0.5 s");
    assert!(sim.noticed("CAS: intruder ICAO 4840D6 on RIGHT, avoiding"));
    // At ≥ 10 Hz: no gap over 0.1 s (+ one poll) in the stream.
    let gaps = setpoints.windows(2).map(|w| w[1] - w[0]);
    assert!(gaps.fold(0.0, f64::max) <= 0.1 + DT_S + 1e-9);
    assert!(t < 10.0, "avoiding at {t}");
}

#[test]
fn the_daemon_follows_the_policy_graph() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    sim.run_until_that(30.0, |s| s.daemon.control() == Control::Idle);
    // Replaying the recorded observations through a fresh executor gives the recorded
    // nodes and actions: the daemon walked the graph with the shared executor.
    let mut executor = McviExecutor::new(policy());
    let mut engaged = 0;
    for r in sim.records.iter().filter(|r| r.passive.is_none()) {
        let command = executor.decide(observation_index(r.observation.as_deref().unwrap()));
        assert_eq!(executor.node(), r.node, "t = {}", r.t_s);
        assert_eq!(Some(command.name()), r.action, "t = {}", r.t_s);
        engaged += usize::from(r.node.is_some());
        if r.node.is_some() {
            assert!(
                r.setpoint.is_some(),
                "a setpoint for every step in the graph"
            );
        }
    }
    assert!(engaged >= 2, "walked {engaged} nodes");
}

#[test]
fn losing_sight_of_the_intruder_mid_manoeuvre_is_reported_and_the_stream_goes_on() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    sim.run_until_that(30.0, |s| s.daemon.control() == Control::Idle);
    let unseen: Vec<_> = sim
        .records
        .iter()
        .filter(|r| r.observation.as_deref() == Some("N") && r.node.is_some())
        .collect();
    assert!(!unseen.is_empty(), "the walk never followed an N edge");
    assert!(unseen.iter().all(|r| r.setpoint.is_some()));
    assert!(sim.noticed("unseen, manoeuvre goes on"));
}

#[test]
fn release_hands_back_to_auto_mission() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    let released_s = sim.run_until_that(30.0, |s| s.daemon.control() == Control::Idle);
    let commands = sim.set_mode_commands();
    assert_eq!(commands.last().unwrap().1, Px4Mode::MISSION);
    assert_eq!(sim.mode, Px4Mode::MISSION);
    assert!(sim.noticed("back to mission"));
    // The step streamed until PX4 confirmed; then, while the intruder is within
    // offboard.warm_range_m (15 m), "hold here" setpoints (no velocity) keep the stream
    // warm for a new engagement, and none once it is farther.
    let handed_back_s = commands.last().unwrap().0;
    assert!(sim
        .setpoint_times()
        .iter()
        .any(|t| (handed_back_s - 0.1..=handed_back_s).contains(t)));
    let warm_from = sim.sent.len();
    let apart_s = sim.run_until_that(30.0, |s| {
        let (n, e, _, _) = s.intruder.unwrap();
        (n - s.north_m).hypot(e - s.east_m) > 16.0
    });
    let warm: Vec<&SET_POSITION_TARGET_LOCAL_NED_DATA> = sim.sent[warm_from..]
        .iter()
        .filter_map(|s| match &s.message {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) => Some(p),
            _ => None,
        })
        .collect();
    assert!(!warm.is_empty());
    assert!(warm.iter().all(|p| (p.vx, p.vy) == (0.0, 0.0)));
    let last_setpoint = *sim.setpoint_times().last().unwrap();
    sim.run_until(apart_s + 3.0);
    assert_eq!(*sim.setpoint_times().last().unwrap(), last_setpoint);
    assert!(
        last_setpoint < apart_s,
        "no setpoint with the intruder beyond 15 m"
    );
    assert!(released_s < last_setpoint);
}

#[test]
fn a_warm_stream_lets_an_engagement_ask_for_offboard_at_once() {
    // The intruder comes within 15 m 4.5 s before it is detected at 10 m (it closes at
    // 1 m/s relative to a vehicle flying the mission North at 1 m/s: 2 m/s).
    let mut sim = Sim::new(Mode::Active);
    let first_setpoint_s = sim.run_until_that(20.0, |s| !s.setpoint_times().is_empty());
    let detected_s = sim.run_until_that(20.0, |s| s.daemon.control() == Control::Engaging);
    assert!(
        detected_s - first_setpoint_s >= 2.0,
        "warm {first_setpoint_s}, detected {detected_s}"
    );
    let request_s = sim.run_until_that(1.0, |s| !s.set_mode_commands().is_empty());
    assert!(
        request_s - detected_s <= 0.021,
        "OFFBOARD asked {:.2} s after the detection: no pre-stream",
        request_s - detected_s
    );
    // Without the warm stream, the pre-stream comes first.
    let mut config = DaemonConfig::default();
    config.offboard.warm_range_m = 0.0;
    let mut cold = Sim::with(config);
    let detected_s = cold.run_until_that(20.0, |s| s.daemon.control() == Control::Engaging);
    let request_s = cold.run_until_that(1.0, |s| !s.set_mode_commands().is_empty());
    assert!((request_s - detected_s - 0.5).abs() <= 0.021);
}

#[test]
fn mode_changes_are_known_from_current_mode_within_a_tenth_of_a_second() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, |s| !s.set_mode_commands().is_empty());
    let asked_s = sim.set_mode_commands()[0].0;
    let confirmed_s = sim.run_until_that(2.0, avoiding);
    assert!(
        confirmed_s - asked_s <= 0.12,
        "confirmed after {:.2} s",
        confirmed_s - asked_s
    );
    // An autopilot that streams no CURRENT_MODE: the HEARTBEAT, up to a second.
    let mut config = DaemonConfig::default();
    config.offboard.mode_rate_hz = 0.0;
    let mut slow = Sim::with(config);
    slow.run_until_that(20.0, |s| !s.set_mode_commands().is_empty());
    assert!(slow.current_mode.is_none(), "not asked");
    slow.run_until_that(1.1, avoiding);
}

#[test]
fn no_flip_back_to_offboard_within_the_holdoff_unless_a_threat_is_nearer() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    let released_s = sim.run_until_that(30.0, |s| s.daemon.control() == Control::Idle);
    let offboards = |s: &Sim| {
        s.set_mode_commands()
            .iter()
            .filter(|c| c.1 == Px4Mode::OFFBOARD)
            .count()
    };
    let before = offboards(&sim);
    // The same intruder, put back in front at 9 m: a first detection, but no nearer than
    // the intruder was at the hand-back.
    let d = {
        let (n, e, _, _) = sim.intruder.unwrap();
        (n - sim.north_m).hypot(e - sim.east_m)
    };
    assert!(d < 9.0, "released with the intruder {d:.1} m away");
    // It flies North with us at 1 m/s: as far as it is.
    sim.intruder = Some((sim.north_m + d + 0.5, sim.east_m + 1.0, 1.0, 0.0));
    sim.run_until(released_s + 1.9);
    assert_eq!(offboards(&sim), before, "{:?}", sim.notices);
    assert!(
        sim.noticed("after the hand-back, not nearer than"),
        "{:?}",
        sim.notices
    );
    // Nearer than at the hand-back: at once.
    sim.intruder = Some((sim.north_m + d - 1.0, sim.east_m + 1.0, 1.0, 0.0));
    sim.run_until_that(1.1, |s| offboards(s) > before);
}

#[test]
fn a_pilot_mode_change_means_hands_off() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    sim.mode = Px4Mode { main: 3, sub: 0 }; // POSCTL from the RC
    let t = sim.run_until_that(2.0, |s| {
        matches!(s.daemon.control(), Control::Holdoff { .. })
    });
    let sent = sim.commands_sent();
    sim.mode = Px4Mode::MISSION; // back in the mission, intruder still near
    sim.run_until(t + 10.0);
    assert_eq!(
        sim.commands_sent(),
        sent,
        "nothing sent during the hold-off"
    );
    assert!(sim.noticed("pilot took over (POSCTL), hands off 30 s"));
}

#[test]
fn stale_telemetry_falls_back_within_the_timeout() {
    for (fallback, expected) in [
        (Fallback::Mission, Px4Mode::MISSION),
        (Fallback::Loiter, Px4Mode::LOITER),
    ] {
        let mut config = DaemonConfig::default();
        config.offboard.fallback_mode = fallback;
        let timeout_s = config.watchdog.telemetry_stale_s;
        let mut sim = Sim::with(config);
        sim.run_until_that(20.0, avoiding);
        sim.run_until(sim.t_s + 0.5);
        let silent_from_s = sim.t_s;
        sim.telemetry = false;
        let t = sim.run_until_that(2.0, |s| {
            s.set_mode_commands().last().map(|c| c.1) == Some(expected)
        });
        assert!(
            t - silent_from_s <= timeout_s + 2.0 * DT_S + 1e-9,
            "fallback {:.2} s after the last sample",
            t - silent_from_s
        );
        let last_setpoint = *sim.setpoint_times().last().unwrap();
        assert!(last_setpoint <= t, "the stream stopped");
        sim.run_until(t + 2.0);
        assert_eq!(*sim.setpoint_times().last().unwrap(), last_setpoint);
        assert!(sim.noticed("watchdog: telemetry stale"));
    }
}

#[test]
fn telemetry_back_after_a_gap_means_monitoring_again_and_engaging_if_still_threatened() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    sim.telemetry = false;
    let fallback_s = sim.run_until_that(2.0, |s| {
        s.set_mode_commands().last().map(|c| c.1) == Some(Px4Mode::MISSION)
    });
    sim.run_until(fallback_s + 1.0);
    assert_eq!(sim.daemon.control(), Control::Idle, "fallback confirmed");
    let requests = sim.set_mode_commands().len();
    sim.telemetry = true; // the intruder is still ahead
    sim.run_until_that(3.0, avoiding);
    let again = &sim.set_mode_commands()[requests..];
    assert_eq!(
        again.first().map(|c| c.1),
        Some(Px4Mode::OFFBOARD),
        "{again:?}"
    );
    assert!(sim.noticed("watchdog: telemetry stale"));
}

#[test]
fn a_fallback_is_not_resent_into_a_dead_link_and_px4s_failsafe_wins_when_it_returns() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    let down_s = sim.t_s;
    (sim.telemetry, sim.heartbeats, sim.answer) = (false, false, Answer::Nothing);
    sim.run_until(down_s + 2.5);
    let sent = |s: &Sim| {
        s.set_mode_commands()
            .into_iter()
            .filter(|c| c.0 > down_s)
            .count()
    };
    assert_eq!(sent(&sim), 1, "the fallback once, no retries into the void");
    assert_eq!(
        sim.mode,
        Px4Mode { main: 3, sub: 0 },
        "PX4's offboard loss: POSCTL"
    );
    (sim.telemetry, sim.heartbeats, sim.answer) = (true, true, Answer::Px4);
    sim.run_until(down_s + 6.0);
    assert_eq!(sent(&sim), 1, "no stale fallback lands on PX4's failsafe");
    assert!(sim.noticed("pilot took over (POSCTL)"), "{:?}", sim.notices);
    assert_eq!(sim.mode, Px4Mode { main: 3, sub: 0 });
}

#[test]
fn a_rebooted_autopilot_is_forgotten_and_not_streamed_to() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    // PX4 reboots and is back at once (faster than the watchdog), disarmed in AUTO.LOITER.
    sim.boot_s = sim.t_s;
    sim.armed = false;
    sim.mode = Px4Mode::LOITER;
    let reboot_s = sim.t_s;
    sim.feed(MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: 5,
        ..Default::default()
    }));
    assert!(sim.noticed("CAS: autopilot rebooted"), "{:?}", sim.notices);
    assert_eq!(sim.daemon.control(), Control::Idle);
    assert!(
        sim.daemon.traffic.is_empty(),
        "tracks placed about the old origin are gone"
    );
    let sent = sim.commands_sent();
    sim.run_until(reboot_s + 10.0);
    assert_eq!(
        sim.commands_sent(),
        sent,
        "no setpoint or command after the reboot"
    );
    assert!(
        sim.daemon.vehicle.origin.is_some(),
        "the origin is learnt again"
    );
    let last = sim.records.last().unwrap();
    assert_eq!(last.passive.as_deref(), Some("disarmed"), "{last:?}");
}

#[test]
fn offboard_denied_holds_aside_and_resumes_the_mission_when_clear() {
    let mut sim = Sim::new(Mode::Active);
    sim.answer = Answer::DenyOffboard;
    let refused_s = sim.run_until_that(20.0, |s| s.noticed("OFFBOARD refused"));
    let (north_m, east_m) = (sim.north_m, sim.east_m);
    assert!(
        sim.noticed("CAS: OFFBOARD refused: holding in AUTO.LOITER, 5 m "),
        "{:?}",
        sim.notices
    );
    assert_eq!(sim.daemon.control(), Control::Holding);
    sim.run_until_that(0.5, |s| s.mode == Px4Mode::LOITER);
    // Once PX4 holds, DO_REPOSITION 5 m to the side (heading North: East or West).
    sim.run_until_that(0.5, |s| s.reposition.is_some());
    let (to_n, to_e) = sim.reposition.unwrap();
    assert!((to_n - north_m).abs() < 0.5, "{to_n} vs {north_m}");
    assert!(
        ((to_e - east_m).abs() - 5.0).abs() < 0.5,
        "{to_e} vs {east_m}"
    );
    // Clear: back to the mission, once.
    sim.run_until_that(30.0, |s| {
        s.mode == Px4Mode::MISSION && s.daemon.control() == Control::Idle
    });
    assert!(sim.noticed("back to mission"));
    let modes: Vec<Px4Mode> = sim.set_mode_commands().iter().map(|c| c.1).collect();
    assert_eq!(
        modes,
        [
            Px4Mode::OFFBOARD,
            Px4Mode::OFFBOARD,
            Px4Mode::OFFBOARD,
            Px4Mode::LOITER,
            Px4Mode::MISSION
        ]
    );
    // The intruder never came within 2 m.
    let closest_m = sim
        .records
        .iter()
        .filter(|r| r.t_s >= refused_s)
        .filter_map(|r| r.threat.as_ref().map(|t| t.distance_m))
        .fold(f64::INFINITY, f64::min);
    assert!(closest_m > 2.0, "{closest_m}");
}

#[test]
fn offboard_denied_stays_in_mission_when_configured_so_and_reports() {
    let mut config = DaemonConfig::default();
    config.offboard.denied_mode = Fallback::Mission;
    let mut sim = Sim::with(config);
    sim.answer = Answer::Deny;
    sim.run_until_that(20.0, |s| s.noticed("OFFBOARD refused"));
    let commands = sim.set_mode_commands();
    assert_eq!(commands.len(), 3, "bounded: max_attempts");
    assert!(commands.iter().all(|c| c.1 == Px4Mode::OFFBOARD));
    // Backoff grows: 0.5 s then 1 s.
    assert!(commands[1].0 - commands[0].0 >= 0.5 - 1e-9);
    assert!(commands[2].0 - commands[1].0 >= 1.0 - 1e-9);
    let sent = sim.commands_sent();
    sim.run_until(sim.t_s + 5.0);
    assert_eq!(
        sim.commands_sent(),
        sent,
        "gave up: no stream, no more requests"
    );
    assert_eq!(sim.mode, Px4Mode::MISSION);
    let rejections = sim
        .notices
        .iter()
        .filter(|(_, n)| n.contains("rejected (DENIED)"))
        .count();
    assert_eq!(rejections, 3, "one per attempt although PX4 acks twice");
    assert!(sim.noticed("rejected (DENIED) 1/3"));
    let statustexts = sim
        .sent
        .iter()
        .filter_map(|s| match &s.message {
            MavMessage::STATUSTEXT(t) => t.text.to_str().ok().map(str::to_string),
            _ => None,
        })
        .collect::<Vec<_>>();
    assert!(statustexts.iter().any(|t| t.contains("OFFBOARD refused")));
}

#[test]
fn advisory_mode_commands_nothing_but_reports() {
    let mut sim = Sim::new(Mode::Advisory);
    sim.run_until(30.0);
    assert_eq!(sim.commands_sent(), 0);
    assert!(sim.noticed("CAS advisory: ICAO 4840D6 RIGHT, would turn"));
    assert!(sim.records.iter().any(|r| r.setpoint.is_some()));
    assert!(sim
        .sent
        .iter()
        .any(|s| matches!(s.message, MavMessage::COLLISION(_))));
    assert!(sim.records.iter().all(|r| r.control == "idle"));
}

#[test]
fn adsb_with_invalid_flags_or_bad_fields_is_ignored() {
    let mut sim = Sim::new(Mode::Active);
    sim.adsb_flags = AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE | AdsbFlags::ADSB_FLAGS_VALID_CALLSIGN;
    sim.run_until(30.0);
    assert_eq!(sim.commands_sent(), 0, "no coordinates: no track");
    assert!(sim.daemon.traffic.is_empty());

    let mut sim = Sim::new(Mode::Active);
    sim.intruder = None;
    sim.run_until(3.0);
    let (lat, _) = Sim::geodetic(8.0, 0.0);
    for (lat, lon) in [(i32::MAX, i32::MAX), (lat, 1_900_000_000)] {
        sim.feed(MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA {
            ICAO_address: 1,
            lat,
            lon,
            flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS,
            ..Default::default()
        }));
    }
    // NaN telemetry is dropped too: it neither moves us nor refreshes the sample.
    sim.feed(MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: 3000,
        yaw: f32::NAN,
        ..Default::default()
    }));
    assert!(sim.daemon.vehicle.yaw.unwrap().value.is_finite());
    sim.run_until(6.0);
    assert!(sim.daemon.traffic.is_empty());
    assert_eq!(sim.commands_sent(), 0);
}

#[test]
fn own_heartbeat_at_one_hertz_as_an_onboard_controller() {
    let mut sim = Sim::new(Mode::Advisory);
    sim.run_until(10.0);
    let beats: Vec<&Sent> = sim
        .sent
        .iter()
        .filter(|s| matches!(s.message, MavMessage::HEARTBEAT(_)))
        .collect();
    assert_eq!(beats.len(), 10);
    let MavMessage::HEARTBEAT(h) = &beats[0].message else {
        unreachable!()
    };
    assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
}

/// SIGTERM mid-avoidance, the intruder still within the detection range: handing back at
/// once would fly the mission into it, so the manoeuvre goes on until the policy releases.
#[test]
fn shutdown_mid_avoidance_finishes_the_manoeuvre_then_hands_back() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    let mut out = Outputs::default();
    let plan = sim.daemon.shutdown(sim.now(), &mut out);
    sim.take(out);
    assert_eq!(plan, Shutdown::Finish { within_s: 20.0 });
    assert_eq!(plan.budget_s(3.0), 23.0);
    assert!(sim.noticed("CAS: stopping after this avoidance, <=20 s"));
    let stopped_s = sim.t_s;
    let settled_s = sim.run_until_that(20.0, |s| s.daemon.settled());
    let commands = sim.set_mode_commands();
    let (handed_back_s, mode) = *commands.last().unwrap();
    assert_eq!(mode, Px4Mode::MISSION, "the policy's release, not a hold");
    assert!(
        handed_back_s > stopped_s + 1.0,
        "went on avoiding: handed back {:.1} s after the SIGTERM",
        handed_back_s - stopped_s
    );
    assert!(sim.noticed("back to mission"), "{:?}", sim.notices);
    assert_eq!(sim.mode, Px4Mode::MISSION);
    assert!(settled_s <= stopped_s + 20.0);
}

/// The manoeuvre outlasts `offboard.shutdown_finish_s`: PX4 holds where it brought us.
#[test]
fn shutdown_holds_in_loiter_when_the_manoeuvre_outlasts_its_budget() {
    for (finish_s, expect) in [
        (0.5, Shutdown::Finish { within_s: 0.5 }),
        (0.0, Shutdown::HandBack),
    ] {
        let mut config = DaemonConfig::default();
        config.offboard.shutdown_finish_s = finish_s;
        let mut sim = Sim::with(config);
        sim.run_until_that(20.0, avoiding);
        let mut out = Outputs::default();
        assert_eq!(sim.daemon.shutdown(sim.now(), &mut out), expect);
        sim.take(out);
        sim.run_until_that(finish_s + 3.0, |s| s.daemon.settled());
        assert_eq!(sim.set_mode_commands().last().unwrap().1, Px4Mode::LOITER);
        assert!(sim.noticed("CAS: stopping, intruder"), "{:?}", sim.notices);
        assert!(sim.noticed("holding (LOITER)"));
    }
}

/// No intruder near (its track dropped while the policy walks on): back to the mission at
/// once, as before.
#[test]
fn shutdown_without_an_intruder_near_hands_back_to_the_mission_at_once() {
    let mut config = DaemonConfig::default();
    config.traffic.stale_s = 0.4;
    let mut sim = Sim::with(config);
    sim.run_until_that(20.0, avoiding);
    sim.intruder = None;
    sim.run_until(sim.t_s + 1.0);
    assert!(avoiding(&sim), "still walking the graph on N");
    let mut out = Outputs::default();
    assert_eq!(sim.daemon.shutdown(sim.now(), &mut out), Shutdown::HandBack);
    sim.take(out);
    assert!(sim.noticed("CAS: shutting down, back to mission"));
    sim.run_until_that(3.0, |s| s.daemon.settled());
    assert_eq!(sim.set_mode_commands().last().unwrap().1, Px4Mode::MISSION);
}

/// Each other watchdog input, tripped while avoiding: the stream stops and the fallback
/// mode is commanded.
#[test]
fn a_silent_link_or_a_late_loop_trip_the_watchdog() {
    type Fault = fn(&mut Sim);
    let faults: [(&str, Fault, f64); 2] = [
        (
            "link silent",
            |s| s.heartbeats = false,
            3.0 + 1.0 + 2.0 * DT_S,
        ),
        // stalled 0.3 s (> tick_overrun_s 0.25 s): caught at the first poll after
        ("tick overrun", |s| s.stalled = true, 0.3 + DT_S),
    ];
    for (name, fault, within_s) in faults {
        let mut sim = Sim::new(Mode::Active);
        sim.run_until_that(20.0, avoiding);
        let from_s = sim.t_s;
        fault(&mut sim);
        if sim.stalled {
            sim.run_until(from_s + 0.3);
            sim.stalled = false;
        }
        let t = sim.run_until_that(within_s + 1.0, |s| {
            s.set_mode_commands().last().map(|c| c.1) == Some(Px4Mode::MISSION)
        });
        assert!(t - from_s <= within_s + 1e-9, "{name}: {:.2} s", t - from_s);
        assert!(
            sim.noticed(&format!("watchdog: {name}")),
            "{name}: {:?}",
            sim.notices
        );
        sim.run_until(t + 1.0);
        // The stream stops at the trip and stays stopped until PX4 confirms the fallback
        // (after which a healthy daemon may engage again for a threat still there).
        let confirmed_s = sim
            .notices
            .iter()
            .find(|(at, text)| *at > t && text.contains("confirmed"))
            .map_or(t + 1.0, |(at, _)| *at);
        assert!(
            !sim.setpoint_times()
                .iter()
                .any(|s| *s > t && *s <= confirmed_s),
            "{name}: stream stopped until the fallback was confirmed at {confirmed_s:.2} s"
        );
    }
}

/// Forged reports of the threat's own address, half a kilometre East and a kilometre
/// West of it, are rejected and counted; the track keeps its last good state, the avoidance goes on
/// and the watchdog stays quiet (a spoofer cannot force the fallback).
#[test]
fn a_jumping_report_is_rejected_without_tripping_the_watchdog() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    let requests = sim.set_mode_commands().len();
    let from_s = sim.t_s;
    for east_m in [500.0, -1000.0] {
        let (n, e, ..) = sim.intruder.unwrap();
        let (lat, lon) = Sim::geodetic(n, e + east_m);
        sim.feed(MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA {
            ICAO_address: 0x4840D6,
            lat,
            lon,
            altitude: 499_000,
            flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS | AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE,
            ..Default::default()
        }));
    }
    let track = sim.daemon.traffic.get(0x4840D6).unwrap();
    assert!(track.x_m < 5.0, "last good state kept: {track:?}");
    sim.run_until(from_s + 2.0);
    assert_eq!(sim.daemon.traffic.rejected().jump, 2);
    assert!(
        sim.records
            .iter()
            .filter(|r| r.t_s > from_s)
            .all(|r| r.watchdog.tripped.is_none() && r.rejected.jump == 2),
        "quiet watchdog, counted in the recorder"
    );
    assert_eq!(sim.set_mode_commands().len(), requests, "no fallback");
    assert!(avoiding(&sim));
}

/// 10 000 one-off ADS-B addresses a second spread over 2 km around the vehicle, for the
/// whole of the paper's opposite-flight encounter (the intruder from the destination 30 m
/// North, 1 m East so that it is not on the sensor's boundary): the table stays within
/// `max_tracks`, nothing of the flood becomes a threat, and the daemon sees, decides and
/// flies exactly what it does without the flood.
#[test]
fn a_flood_of_ten_thousand_addresses_a_second_changes_nothing() {
    let run = |flood: Option<Flood>| {
        let mut sim = Sim::new(Mode::Active);
        sim.intruder = Some((30.0, 1.0, -1.0, 0.0));
        sim.flood = flood;
        let max_tracks = DaemonConfig::default().traffic.max_tracks;
        let mut engaged_s = None;
        while sim.t_s < 30.0 {
            sim.step();
            assert!(sim.daemon.traffic.len() <= max_tracks, "t = {}", sim.t_s);
            if avoiding(&sim) {
                engaged_s.get_or_insert(sim.t_s);
            }
        }
        (sim, engaged_s)
    };
    let (quiet, quiet_engaged_s) = run(None);
    let (flooded, flooded_engaged_s) = run(Some(Flood::new(10_000.0, 2_000.0, 1)));
    assert!(flooded.flood.as_ref().unwrap().sent() >= 299_900);

    // Within 10 m once (30 − 2t)² + 1 ≤ 100: at t = 10.025 s, on the RIGHT.
    let entered_s = (30.0 - 99f64.sqrt()) / 2.0;
    let detection = flooded
        .records
        .iter()
        .find(|r| r.observation.as_deref().is_some_and(|o| o != "N"))
        .unwrap();
    assert!(
        detection.t_s >= entered_s && detection.t_s <= entered_s + 2.0 * DT_S,
        "detected at {:.3} s",
        detection.t_s
    );
    assert_eq!(detection.observation.as_deref(), Some("R"));
    assert_eq!(detection.threat.as_ref().map(|t| t.icao), Some(0x4840D6));
    assert!(flooded_engaged_s.is_some(), "the daemon took OFFBOARD");
    assert_eq!(flooded_engaged_s, quiet_engaged_s);

    let decisions = |sim: &Sim| -> Vec<_> {
        sim.records
            .iter()
            .map(|r| {
                (
                    r.t_s,
                    r.observation.clone(),
                    r.threat.as_ref().map(|t| t.icao),
                    r.node,
                    r.action,
                    r.setpoint,
                    r.control,
                )
            })
            .collect()
    };
    assert_eq!(
        decisions(&flooded),
        decisions(&quiet),
        "the flood changed nothing"
    );
    let rejected = flooded.records.last().unwrap().rejected;
    assert!(rejected.table_full > 250_000, "{rejected:?}");
    assert!(rejected.first_sight_close > 0, "{rejected:?}");
    assert_eq!(quiet.records.last().unwrap().rejected, Default::default());
}

#[test]
fn only_the_autopilot_is_believed_about_the_vehicle() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until(1.0);
    let mut out = Outputs::default();
    let gcs = Sender {
        system_id: 255,
        component_id: 190,
    };
    let mut beat = sim.heartbeat();
    if let MavMessage::HEARTBEAT(h) = &mut beat {
        h.custom_mode = 0x0003_0000; // a ground station's HEARTBEAT saying POSCTL
        h.mavtype = MavType::MAV_TYPE_GCS;
    }
    sim.daemon.handle(sim.now(), gcs, &beat, &mut out);
    assert_eq!(sim.daemon.vehicle.mode, Some(Px4Mode::MISSION));
    // Nor one claiming to be a PX4 autopilot from another system, or from another component
    // of the vehicle's system: only [vehicle] 1/1 is believed, whatever the message says.
    if let MavMessage::HEARTBEAT(h) = &mut beat {
        h.mavtype = MavType::MAV_TYPE_QUADROTOR;
        h.autopilot = MavAutopilot::MAV_AUTOPILOT_PX4;
    }
    for (system_id, component_id) in [(2, 1), (1, 2), (1, 191)] {
        let forger = Sender {
            system_id,
            component_id,
        };
        sim.daemon.handle(sim.now(), forger, &beat, &mut out);
        assert_eq!(
            sim.daemon.vehicle.mode,
            Some(Px4Mode::MISSION),
            "{system_id}:{component_id}"
        );
    }
    sim.daemon.handle(sim.now(), PX4, &beat, &mut out);
    assert_eq!(
        sim.daemon.vehicle.mode,
        Some(Px4Mode::POSCTL),
        "the autopilot's own"
    );
}

/// The intruder enters the sensor's sector between two ticks of the decision clock: the
/// daemon acts at the next poll, not at the next tick, and streams the step as a reference
/// moving at mission speed with its velocity as feed-forward.
#[test]
fn a_first_detection_is_acted_on_at_once_and_the_step_streams_as_a_moving_reference() {
    let mut sim = Sim::new(Mode::Active);
    // Own flies North at 1 m/s from 0 m, the intruder South at 1 m/s from 20 m North and
    // 1 m East: within 10 m once (20 − 2t)² + 1 ≤ 100, at t = 5.025 s. The clock ticked at 5 s.
    let entered_s = (20.0 - 99f64.sqrt()) / 2.0;
    let t = sim.run_until_that(10.0, |s| {
        s.records
            .iter()
            .any(|r| r.observation.as_deref().is_some_and(|o| o != "N"))
    });
    assert!(
        t >= entered_s && t <= entered_s + 2.0 * DT_S,
        "first detection acted on at {t:.3} s, the intruder entered at {entered_s:.3} s"
    );
    sim.run_until(t + 0.9);
    let stream: Vec<SET_POSITION_TARGET_LOCAL_NED_DATA> = sim
        .sent
        .iter()
        .filter(|s| s.t_s >= t)
        .filter_map(|s| match &s.message {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => Some(sp.clone()),
            _ => None,
        })
        .collect();
    assert!(stream.len() >= 8, "≥ 10 Hz: {} setpoints", stream.len());
    for (a, b) in stream.iter().zip(&stream[1..]) {
        assert_eq!(b.type_mask.bits(), 0x09C0, "position + velocity + yaw");
        let speed = f64::from(b.vx).hypot(f64::from(b.vy));
        assert!(
            (speed - 1.0).abs() < 1e-3,
            "feed-forward at mission speed: {speed}"
        );
        let moved = f64::from(b.x - a.x).hypot(f64::from(b.y - a.y));
        assert!(
            (0.05..0.15).contains(&moved),
            "the reference moves 0.1 m per setpoint at 10 Hz and 1 m/s: {moved} m"
        );
    }
}

/// The ground station hears that the daemon is up (and whether passive, and why) once the
/// autopilot is heard, and every change between passive and monitoring after that.
#[test]
fn the_daemon_announces_itself_and_every_change_of_passivity() {
    let mut sim = Sim::new(Mode::Active);
    sim.mode = Px4Mode::LOITER;
    sim.intruder = None;
    sim.run_until(3.0);
    sim.mode = Px4Mode::MISSION;
    sim.run_until(6.0);
    let said: Vec<&str> = sim
        .notices
        .iter()
        .map(|(_, n)| n.as_str())
        .filter(|n| n.contains("px4-cas up") || n.contains("passive") || n.contains("monitoring"))
        .collect();
    assert_eq!(
        said,
        vec![
            "CAS: px4-cas up, passive: not in mission (AUTO.LOITER)",
            "CAS: monitoring"
        ]
    );
    // The recorder notes them on the line of the tick that said them.
    let recorded: Vec<&str> = sim
        .records
        .iter()
        .flat_map(|r| r.notices.iter().map(String::as_str))
        .filter(|n| n.contains("px4-cas up") || *n == "CAS: monitoring")
        .collect();
    assert_eq!(recorded, said);
    // The first text is longer than one STATUSTEXT: it goes out in chunks.
    let chunks: Vec<(u16, u8)> = sim
        .sent
        .iter()
        .filter_map(|s| match &s.message {
            MavMessage::STATUSTEXT(t) if t.id != 0 => Some((t.id, t.chunk_seq)),
            _ => None,
        })
        .collect();
    assert_eq!(chunks, vec![(1, 0), (1, 1)]);
    let mut out = Outputs::default();
    sim.daemon.farewell("SIGTERM", &mut out);
    assert_eq!(
        out.notices[0].text,
        "CAS: px4-cas stopped (SIGTERM), PX4 in AUTO.MISSION: no collision avoidance until it is restarted"
    );
}

fn requests_of(sim: &Sim, name: &str) -> usize {
    sim.sent
        .iter()
        .filter(|s| {
            matches!(&s.message, MavMessage::PARAM_REQUEST_READ(r)
                if r.param_id.to_str().unwrap() == name && r.param_index == -1
                    && r.target_system == 1 && r.target_component == 1)
        })
        .count()
}

#[test]
fn px4s_default_failsafe_without_an_rc_keeps_the_daemon_passive_until_it_is_fixed() {
    let mut sim = Sim::new(Mode::Active);
    sim.px4_params = Some([0.0, 1.0, 1.0]);
    sim.run_until(12.0);
    assert_eq!(requests_of(&sim, "COM_OBL_RC_ACT"), 1, "answered at once");
    assert!(sim.noticed(
        "CAS: PX4 COM_OBL_RC_ACT=0 (Position) without RC: losing px4-cas, PX4 descends blind and lands; set 5 (Hold); passive until then"
    ), "{:?}", sim.notices);
    assert!(sim.noticed("CAS: px4-cas up, passive: PX4 settings: COM_OBL_RC_ACT"));
    // The intruder came within range: nothing streamed, nothing commanded.
    assert!(sim
        .records
        .iter()
        .any(|r| r.observation.as_deref().is_some_and(|o| o != "N")));
    assert_eq!(sim.commands_sent(), 0);
    assert!(sim.records.iter().all(|r| r.control == "idle"));
    // The ground station sets 5: PX4 broadcasts it and the daemon monitors again.
    let mut again = Sim::new(Mode::Active);
    again.px4_params = Some([0.0, 1.0, 1.0]);
    again.run_until(1.5);
    assert!(again.noticed("CAS: px4-cas up, passive: PX4 settings: COM_OBL_RC_ACT"));
    again.set_param("COM_OBL_RC_ACT", 5.0);
    again.run_until(2.5);
    assert!(again.noticed("CAS: monitoring"), "{:?}", again.notices);
    again.run_until_that(20.0, avoiding);
}

#[test]
fn with_an_rc_position_is_safe_and_losing_the_rc_is_said() {
    let mut sim = Sim::new(Mode::Active);
    sim.px4_params = Some([0.0, 1.0, 1.0]);
    sim.rc = true;
    sim.run_until(3.0);
    assert!(!sim.noticed("COM_OBL_RC_ACT"), "{:?}", sim.notices);
    sim.rc = false;
    sim.run_until(4.1);
    assert!(sim.noticed("COM_OBL_RC_ACT=0 (Position) without RC"));
    assert!(sim.noticed("CAS: passive: PX4 settings: COM_OBL_RC_ACT"));
}

#[test]
fn an_accepted_hazard_is_said_at_start_and_flown() {
    let mut config = DaemonConfig::default();
    config.px4.accept = vec!["COM_OBL_RC_ACT".into()];
    let mut sim = Sim::with(config);
    sim.px4_params = Some([0.0, 1.0, 1.0]);
    sim.run_until_that(20.0, avoiding);
    assert!(sim.noticed("descends blind and lands; set 5 (Hold) (accepted in px4.accept)"));
    assert!(sim.noticed("CAS: px4-cas up, monitoring"));
}

#[test]
fn an_autopilot_that_does_not_answer_is_asked_three_times_and_blocks_nothing() {
    let mut sim = Sim::new(Mode::Active);
    sim.px4_params = None;
    let engaged_s = sim.run_until_that(20.0, avoiding);
    for name in ["COM_OBL_RC_ACT", "COM_OF_LOSS_T", "NAV_TRAFF_AVOID"] {
        assert_eq!(requests_of(&sim, name), 3, "{name}");
        assert!(sim.noticed(&format!(
            "CAS: PX4 did not give {name} (3 requests): cannot tell what it does if px4-cas stops"
        )));
    }
    let up = sim
        .notices
        .iter()
        .find(|(_, n)| n.contains("px4-cas up"))
        .unwrap();
    // Said at the first decision tick after the last request's 0.5 s.
    assert!(up.0 <= 2.1, "said at {} s", up.0);
    assert!(engaged_s > up.0);
}

#[test]
fn the_settings_are_read_in_advisory_mode_too_and_after_a_reboot_again() {
    let mut sim = Sim::new(Mode::Advisory);
    sim.px4_params = Some([3.0, 1.0, 2.0]);
    sim.run_until(2.0);
    assert_eq!(sim.commands_sent(), 0);
    assert!(sim.noticed("COM_OBL_RC_ACT=3 (Return): losing px4-cas, PX4 flies home"));
    assert!(
        sim.noticed("NAV_TRAFF_AVOID=2 (Return): PX4's own traffic avoidance takes the vehicle")
    );
    sim.boot_s = sim.t_s;
    sim.run_until(4.0);
    assert_eq!(requests_of(&sim, "COM_OBL_RC_ACT"), 2);
}

#[test]
fn the_hand_back_waits_until_no_intruder_near_is_closing_in() {
    let mut sim = Sim::new(Mode::Active);
    sim.run_until_that(20.0, avoiding);
    sim.run_until_that(30.0, |s| s.daemon.control() == Control::Idle);
    assert!(sim.noticed("away and closing in: holding until it is past"));
    // One engagement, one hand-back: no MISSION/OFFBOARD flapping in between.
    let modes: Vec<Px4Mode> = sim.set_mode_commands().iter().map(|c| c.1).collect();
    assert_eq!(
        modes,
        [Px4Mode::OFFBOARD, Px4Mode::MISSION],
        "{:?}",
        sim.notices
    );
    // At the hand-back the intruder was past: farther than 10 m, or drawing away.
    let (n, e, vn, ve) = sim.intruder.unwrap();
    let (pn, pe) = (n - sim.north_m, e - sim.east_m);
    let closing_mps = -(pn * vn + pe * ve) / pn.hypot(pe);
    assert!(
        pn.hypot(pe) > 10.0 || closing_mps <= 0.1,
        "{pn:.1}, {pe:.1}"
    );
    // Without the wait (release_clear_m = 0) the same encounter flips back and forth.
    let mut config = DaemonConfig::default();
    config.offboard.release_clear_m = 0.0;
    config.offboard.reengage_holdoff_s = 0.0;
    let mut flapping = Sim::with(config);
    flapping.run_until(30.0);
    assert!(
        flapping.set_mode_commands().len() > 2,
        "{:?}",
        flapping.notices
    );
}

/// Setpoints sent: (when, LOCAL_NED z, vz).
fn vertical_setpoints(sim: &Sim) -> Vec<(f64, f64, f64)> {
    sim.sent
        .iter()
        .filter_map(|s| match &s.message {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) => {
                Some((s.t_s, f64::from(p.z), f64::from(p.vz)))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn a_3d_policy_changes_altitude_says_so_and_is_back_on_the_missions_before_handing_back() {
    // The head-on intruder at our altitude (10 m above home): the shipped 3-D policy
    // descends under it (never under the floor, 5 m above home) and, once it is past, the
    // release flies back up to the mission's altitude before AUTO.MISSION is asked for.
    let mut sim = Sim::flying(DaemonConfig::default(), policy_3d());
    sim.run_until_that(20.0, avoiding);
    sim.run_until_that(40.0, |s| s.daemon.control() == Control::Idle);
    let setpoints = vertical_setpoints(&sim);
    // LOCAL_NED z is down: the lowest setpoint has the largest z.
    let lowest = setpoints.iter().map(|s| s.1).fold(f64::MIN, f64::max);
    assert!(lowest > -9.0, "no vertical manoeuvre: lowest z {lowest}");
    assert!(lowest <= -5.0 + 1e-6, "z {lowest}: below the floor");
    assert!(
        setpoints.iter().any(|s| (s.2 - 1.0).abs() < 1e-6),
        "a descent streams its 1 m/s as feed-forward (z down positive)"
    );
    for text in [
        "CAS: descending",
        "CAS: returning to the mission's altitude",
    ] {
        assert!(sim.noticed(text), "{text:?} not said: {:#?}", sim.notices);
    }
    let (handed_back_s, mode) = *sim.set_mode_commands().last().unwrap();
    assert_eq!(mode, Px4Mode::MISSION);
    let at_hand_back = sim
        .records
        .iter()
        .rfind(|r| r.t_s <= handed_back_s)
        .and_then(|r| r.own_local)
        .unwrap();
    assert!(
        (at_hand_back.down_m + 10.0).abs() <= 0.5,
        "handed back {:.2} m off the mission's altitude",
        at_hand_back.down_m + 10.0
    );
    assert_eq!(sim.mode, Px4Mode::MISSION);
}

#[test]
fn a_descent_the_floor_stops_is_said_once_and_never_flown() {
    // The same head-on encounter with the floor 8 m above home, 2 m under the mission: the
    // policy's descent under the intruder would go lower, and the daemon holds it there.
    let config = DaemonConfig {
        floor: Floor {
            min_height_m: 8.0,
            ..Floor::default()
        },
        ..DaemonConfig::default()
    };
    let mut sim = Sim::flying(config, policy_3d());
    sim.run_until_that(20.0, avoiding);
    sim.run_until_that(40.0, |s| s.daemon.control() == Control::Idle);
    let lowest = vertical_setpoints(&sim)
        .iter()
        .map(|s| s.1)
        .fold(f64::MIN, f64::max);
    assert!(
        (lowest + 8.0).abs() < 1e-6,
        "the lowest setpoint is the floor: z {lowest}"
    );
    let said = |text: &str| sim.notices.iter().filter(|(_, n)| n == text).count();
    assert_eq!(
        said("CAS: at the floor (8.0 m above home), not descending"),
        1,
        "{:#?}",
        sim.notices
    );
}

#[test]
fn a_3d_return_flies_towards_the_missions_waypoint() {
    // The same head-on encounter, the mission's waypoint (as PX4 reports it) 30 m North and
    // 10 m East: once the policy releases below the mission's altitude, the return's steps
    // head for the waypoint, not along the course (North) the mission was flying.
    let mut sim = Sim::flying(DaemonConfig::default(), policy_3d());
    sim.waypoint = Some((30.0, 10.0));
    sim.run_until_that(20.0, avoiding);
    let returned_s = sim.run_until_that(30.0, |s| s.noticed("returning to the mission's altitude"));
    sim.run_until(returned_s + 0.5);
    let (_, sp) = sim.last_setpoint.unwrap();
    let (north, east) = (30.0 - sim.north_m, 10.0 - sim.east_m);
    let heading_error = (sp.east_mps.atan2(sp.north_mps) - east.atan2(north)).abs();
    assert!(
        sp.north_mps.hypot(sp.east_mps) > 0.5 && heading_error < 0.05,
        "the return flies ({:.2}, {:.2}) m/s; the waypoint is at bearing {:.2} rad",
        sp.north_mps,
        sp.east_mps,
        east.atan2(north)
    );
}

#[test]
fn a_3d_policy_never_commands_below_the_floor() {
    // Random encounters: the mission 3–20 m above home, an intruder ahead within 12–20 m
    // closing at 0.5–2 m/s from any side of the nose, 0–4 m above or below, climbing or
    // descending at up to 1 m/s; the floor 5 m above home and at most 3 m under the mission.
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 40,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[14; 32]),
    );
    let encounters = (
        3.0..20.0f64,
        12.0..20.0f64,
        -1.0..1.0f64,
        0.5..2.0f64,
        -4.0..4.0f64,
        -1.0..1.0f64,
    );
    let descended = std::cell::Cell::new(0);
    runner
        .run(
            &encounters,
            |(mission_m, ahead_m, bearing, speed, above_m, vz)| {
                let mut config = DaemonConfig::default();
                config.floor.max_below_mission_m = 3.0;
                let floor_m = mission_m.min(5f64.max(mission_m - 3.0));
                let mut sim = Sim::flying(config, policy_3d());
                sim.down_m = -mission_m;
                let (n, e) = (ahead_m * bearing.cos(), ahead_m * bearing.sin());
                let (vn, ve) = (-speed * bearing.cos(), -speed * bearing.sin());
                sim.intruder = Some((n, e, vn, ve));
                sim.intruder_up = (mission_m + above_m, vz);
                sim.run_until(40.0);
                let z = vertical_setpoints(&sim);
                let deepest = z.iter().map(|s| s.1).fold(f64::MIN, f64::max);
                descended.set(descended.get() + usize::from(deepest > -mission_m + 0.5));
                // Within GLOBAL_POSITION_INT's millimetre, which the height above home comes from.
                prop_assert!(
                    deepest <= -floor_m + 1e-3,
                    "commanded {:.3} m above home, the floor is {floor_m:.3}",
                    -deepest
                );
                Ok(())
            },
        )
        .unwrap();
    let descended = descended.get();
    assert!(
        descended >= 5,
        "only {descended} of 40 encounters descended"
    );
}
