//! The ground station's synthetic intruder (`px4-cas inject`) as a sans-IO core.
//!
//! It follows the vehicle's telemetry on the ground-station link (HOME_POSITION for home,
//! GLOBAL_POSITION_INT for own position, HEARTBEAT for the mode), places the intruders of
//! encounter 0 of the simulator's campaign for the scenario and seed
//! ([`crate::sim::campaign::campaign_encounter`]) relative to home, and flies them with the
//! simulator's own intruder code ([`Flying`]: one turn decision per decision period from
//! the same random streams, positions interpolated in between). Each intruder goes out at
//! `rate_hz` as ADSB_VEHICLE, or with [`Broadcast::RemoteId`] as OPEN_DRONE_ID_LOCATION
//! (and its OPEN_DRONE_ID_BASIC_ID once a second), as a Remote ID receiver would report a
//! drone without ADS-B. With `flood_per_s` it adds a [`Flood`] of one-off addresses (or
//! Remote ID transmitters) spread over [`FLOOD_RADIUS_M`] around the vehicle from the
//! encounter's start, to show that the real intruder is still avoided under it
//! (docs/safety.md).
//!
//! The encounter's clock is the vehicle's progress: in the simulator own aircraft is at
//! home at t = 0 and cruises North at the mission speed, so once the vehicle is seen
//! cruising in AUTO.MISSION (it starts from a hover, and accelerating takes it about half
//! a metre behind a vehicle that was cruising all along) the clock is set to (metres flown
//! North) / (mission speed). The intruders then meet the vehicle where the simulator's meet
//! its own aircraft, whatever the telemetry's rate.

use std::str::FromStr;
use std::time::Duration;

use mavlink::dialects::common::{
    AdsbAltitudeType, AdsbEmitterType, AdsbFlags, MavMessage, MavOdidHeightRef, MavOdidHorAcc,
    MavOdidIdType, MavOdidSpeedAcc, MavOdidStatus, MavOdidTimeAcc, MavOdidUaType, MavOdidVerAcc,
    ADSB_VEHICLE_DATA, OPEN_DRONE_ID_BASIC_ID_DATA, OPEN_DRONE_ID_LOCATION_DATA,
};
use serde::Serialize;

use super::flood::Flood;
use crate::daemon::frames::{
    heading_from_yaw, project, reproject, yaw_from_heading, LatLon, Px4Mode,
};
use crate::daemon::Sender;
use crate::encounter::geometry::Pose;
use crate::encounter::params::ModelParams;
use crate::rng::Purpose;
use crate::sim::campaign::{campaign_encounter, intruder_stream};
use crate::sim::flight::Flying;
use crate::sim::scenario::{Encounter, Scenario};

/// The first intruder's ICAO address (the one in the real PX4 SITL recording); intruder j
/// has this + j.
pub const ICAO_BASE: u32 = 0x4840D6;

/// An ADS-B report of an aircraft at `lat_lon_e7`, `altitude_mm` AMSL, on `course_cdeg` at
/// `speed_mps`, flying level (set `ver_velocity` for a climb), every one of those fields
/// flagged valid — what the bench's intruders, its flood and the daemon's tests send. No
/// callsign.
pub fn adsb_report(
    icao: u32,
    (lat, lon): (i32, i32),
    altitude_mm: i32,
    course_cdeg: u16,
    speed_mps: f64,
) -> ADSB_VEHICLE_DATA {
    ADSB_VEHICLE_DATA {
        ICAO_address: icao,
        lat,
        lon,
        altitude: altitude_mm,
        heading: course_cdeg % 36_000,
        hor_velocity: (speed_mps * 100.0).round() as u16,
        ver_velocity: 0,
        flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS
            | AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE
            | AdsbFlags::ADSB_FLAGS_VALID_HEADING
            | AdsbFlags::ADSB_FLAGS_VALID_VELOCITY,
        squawk: 0,
        altitude_type: AdsbAltitudeType::ADSB_ALTITUDE_TYPE_GEOMETRIC,
        callsign: "".into(),
        emitter_type: AdsbEmitterType::ADSB_EMITTER_TYPE_UAV,
        tslc: 0,
    }
}

/// The transmitter id (`id_or_mac`) of bench Remote ID aircraft `n`: a locally
/// administered MAC 02:58:nn:nn:nn:nn, nulls after it, as a Bluetooth or Wi-Fi receiver
/// reports the transmitter. The intruders are 0, 1, …; the flood starts at
/// [`super::flood::FLOOD_MAC_BASE`].
pub fn remote_id_mac(n: u32) -> [u8; 20] {
    let mut mac = [0u8; 20];
    mac[..2].copy_from_slice(&[0x02, 0x58]);
    mac[2..6].copy_from_slice(&n.to_be_bytes());
    mac
}

/// A Remote ID location of an aircraft at `lat_lon_e7`, on `course_cdeg` at `speed_mps`,
/// level, `timestamp_s` after the full hour, airborne — what the bench's Remote ID
/// intruders and flood send. The bench has no geoid model: `altitude_geodetic` is
/// `altitude_m` (AMSL) as it is (the daemon does not use it); barometric altitude and height
/// are unknown (−1000).
pub fn remote_id_location(
    id_or_mac: [u8; 20],
    (latitude, longitude): (i32, i32),
    altitude_m: f32,
    course_cdeg: u16,
    speed_mps: f64,
    timestamp_s: f32,
) -> OPEN_DRONE_ID_LOCATION_DATA {
    OPEN_DRONE_ID_LOCATION_DATA {
        latitude,
        longitude,
        altitude_barometric: -1000.0,
        altitude_geodetic: altitude_m,
        height: -1000.0,
        timestamp: timestamp_s,
        direction: course_cdeg % 36_000,
        speed_horizontal: ((speed_mps * 100.0).round() as u16).min(25_425),
        speed_vertical: 0,
        target_system: 0,
        target_component: 0,
        id_or_mac,
        status: MavOdidStatus::MAV_ODID_STATUS_AIRBORNE,
        height_reference: MavOdidHeightRef::MAV_ODID_HEIGHT_REF_OVER_TAKEOFF,
        horizontal_accuracy: MavOdidHorAcc::MAV_ODID_HOR_ACC_3_METER,
        vertical_accuracy: MavOdidVerAcc::MAV_ODID_VER_ACC_UNKNOWN,
        barometer_accuracy: MavOdidVerAcc::MAV_ODID_VER_ACC_UNKNOWN,
        speed_accuracy: MavOdidSpeedAcc::MAV_ODID_SPEED_ACC_1_METERS_PER_SECOND,
        timestamp_accuracy: MavOdidTimeAcc::MAV_ODID_TIME_ACC_0_1_SECOND,
    }
}

/// The Basic ID of a bench Remote ID aircraft: serial number `serial` (ASCII, at most 20
/// characters), a multirotor.
pub fn remote_id_basic_id(id_or_mac: [u8; 20], serial: &str) -> OPEN_DRONE_ID_BASIC_ID_DATA {
    let mut uas_id = [0u8; 20];
    let len = serial.len().min(20);
    uas_id[..len].copy_from_slice(&serial.as_bytes()[..len]);
    OPEN_DRONE_ID_BASIC_ID_DATA {
        target_system: 0,
        target_component: 0,
        id_or_mac,
        id_type: MavOdidIdType::MAV_ODID_ID_TYPE_SERIAL_NUMBER,
        ua_type: MavOdidUaType::MAV_ODID_UA_TYPE_HELICOPTER_OR_MULTIROTOR,
        uas_id,
    }
}

/// How the injector reports its aircraft (`px4-cas inject --as`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Broadcast {
    /// ADSB_VEHICLE.
    #[default]
    Adsb,
    /// OPEN_DRONE_ID_LOCATION, and each intruder's OPEN_DRONE_ID_BASIC_ID once a second.
    RemoteId,
}

impl Broadcast {
    pub const ALL: [Broadcast; 2] = [Broadcast::Adsb, Broadcast::RemoteId];

    pub fn name(self) -> &'static str {
        match self {
            Broadcast::Adsb => "adsb",
            Broadcast::RemoteId => "remote-id",
        }
    }
}

impl FromStr for Broadcast {
    type Err = String;
    fn from_str(s: &str) -> Result<Broadcast, String> {
        Broadcast::ALL
            .into_iter()
            .find(|b| b.name() == s)
            .ok_or_else(|| format!("unknown broadcast {s:?}: expected adsb or remote-id"))
    }
}

/// How often the Remote ID intruders' Basic ID goes out, s.
pub const BASIC_ID_PERIOD_S: f64 = 1.0;

/// The fraction of the mission speed at which the vehicle counts as cruising.
const CRUISING: f64 = 0.95;

/// How far around the vehicle the flood spreads, m.
pub const FLOOD_RADIUS_M: f64 = 2_000.0;

#[derive(Clone, Debug)]
pub struct InjectorParams {
    pub scenario: Scenario,
    pub seed: u64,
    pub model: ModelParams,
    pub rate_hz: f64,
    /// The encounter ends (and the injector with it) this long after it began, s.
    pub duration_s: f64,
    /// Which link the reports go out on (0: the vehicle's GCS link; 1: straight to the
    /// daemon).
    pub report_link: usize,
    /// One-off ADS-B addresses (or Remote ID transmitters) a second added from the
    /// encounter's start (0: none).
    pub flood_per_s: f64,
    /// ADS-B or Remote ID, for the intruders and the flood.
    pub broadcast: Broadcast,
}

/// Own vehicle as the ground station sees it.
#[derive(Clone, Copy, Debug)]
struct Own {
    pose: Pose,
    speed_mps: f64,
    alt_mm: i32,
}

/// What the injector did, for `--json`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct InjectorReport {
    pub scenario: String,
    pub seed: u64,
    /// "adsb" or "remote-id".
    pub broadcast: &'static str,
    /// Injector time at which the encounter clock read 0, s.
    pub encounter_start_s: Option<f64>,
    pub reports: u64,
    /// Flood reports sent (`flood_per_s`).
    pub flood_reports: u64,
    /// OPEN_DRONE_ID_BASIC_ID sent (Remote ID only).
    pub basic_ids: u64,
    /// Where each intruder started (paper frame, from home).
    pub starts: Vec<Pose>,
}

pub struct Injector {
    params: InjectorParams,
    encounter: Encounter,
    intruders: Vec<Flying>,
    flood: Option<Flood>,
    home: Option<(LatLon, i32)>,
    own: Option<Own>,
    /// Own altitude when the encounter started (the mission's), AMSL, mm: the scenario's
    /// altitudes are above it.
    mission_alt_mm: Option<i32>,
    mode: Option<Px4Mode>,
    clock0_s: Option<f64>,
    decisions: u64,
    next_report_s: f64,
    next_basic_id_s: f64,
    last_poll_s: f64,
    report: InjectorReport,
}

impl Injector {
    pub fn new(params: InjectorParams) -> Injector {
        let encounter = campaign_encounter(&params.model, params.scenario, params.seed, 0);
        let intruders = encounter
            .intruders
            .iter()
            .enumerate()
            .map(|(j, s)| {
                Flying::new(
                    *s,
                    intruder_stream(params.scenario, params.seed, 0, j, Purpose::Intruder),
                )
            })
            .collect();
        let report = InjectorReport {
            scenario: params.scenario.name().into(),
            seed: params.seed,
            broadcast: params.broadcast.name(),
            starts: encounter.intruders.iter().map(|i| i.pose).collect(),
            ..InjectorReport::default()
        };
        let flood = (params.flood_per_s > 0.0)
            .then(|| Flood::new(params.flood_per_s, FLOOD_RADIUS_M, params.seed));
        Injector {
            params,
            encounter,
            intruders,
            flood,
            home: None,
            own: None,
            mission_alt_mm: None,
            mode: None,
            clock0_s: None,
            decisions: 0,
            next_report_s: 0.0,
            next_basic_id_s: 0.0,
            last_poll_s: 0.0,
            report,
        }
    }

    pub fn report(&self) -> InjectorReport {
        self.report.clone()
    }

    pub fn encounter(&self) -> &Encounter {
        &self.encounter
    }

    /// Takes in the vehicle's telemetry (system 1, component 1 only).
    pub fn handle(&mut self, now: Duration, from: Sender, message: &MavMessage) {
        if from.system_id != 1 || from.component_id != 1 {
            return;
        }
        match message {
            MavMessage::HEARTBEAT(h) => self.mode = Some(Px4Mode::from_custom_mode(h.custom_mode)),
            MavMessage::HOME_POSITION(h) => {
                if let Some(at) = LatLon::from_e7(h.latitude, h.longitude) {
                    self.home = Some((at, h.altitude));
                }
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                let (Some((home, _)), Some(at)) = (self.home, LatLon::from_e7(g.lat, g.lon)) else {
                    return;
                };
                let (x_m, y_m) = project(home, at);
                let heading = if g.hdg < 36_000 {
                    heading_from_yaw((f64::from(g.hdg) / 100.0).to_radians())
                } else {
                    self.own.map_or(0.0, |o| o.pose.heading_rad)
                };
                let speed_mps = f64::from(g.vx).hypot(f64::from(g.vy)) / 100.0;
                self.own = Some(Own {
                    pose: Pose::new(x_m, y_m, heading),
                    speed_mps,
                    alt_mm: g.alt,
                });
                self.maybe_start(now.as_secs_f64());
            }
            _ => {}
        }
    }

    fn maybe_start(&mut self, now_s: f64) {
        let Some(own) = self.own else { return };
        if self.clock0_s.is_none()
            && self.mode == Some(Px4Mode::MISSION)
            && own.speed_mps >= CRUISING * self.params.model.dynamics.speed_mps
        {
            let speed = self.params.model.dynamics.speed_mps;
            let clock0_s = now_s - own.pose.y_m.max(0.0) / speed;
            self.clock0_s = Some(clock0_s);
            self.mission_alt_mm = Some(own.alt_mm);
            self.report.encounter_start_s = Some(clock0_s);
            self.next_report_s = now_s;
            self.next_basic_id_s = now_s;
        }
    }

    /// Encounter time at `now_s`, once started.
    fn encounter_s(&self, now_s: f64) -> Option<f64> {
        self.clock0_s.map(|c| now_s - c)
    }

    /// Flies the intruders to `now` and sends the reports that are due.
    pub fn poll(&mut self, now: Duration, out: &mut Vec<(usize, MavMessage)>) {
        let now_s = now.as_secs_f64();
        self.last_poll_s = now_s;
        let (Some(t_s), Some(own), Some((home, _))) =
            (self.encounter_s(now_s), self.own, self.home)
        else {
            return;
        };
        let period_s = self.params.model.dynamics.decision_period_s;
        let bank = self.params.model.dynamics.bank_angle_rad;
        let mission_alt_mm = self.mission_alt_mm.unwrap_or(own.alt_mm);
        let own_z_m = f64::from(own.alt_mm - mission_alt_mm) / 1000.0;
        // Decision k is taken at k periods; the one for the step under way is due.
        while (self.decisions as f64) * period_s <= t_s {
            for i in &mut self.intruders {
                i.decide(&own.pose, own_z_m, bank, period_s);
            }
            self.decisions += 1;
        }
        if t_s > self.params.duration_s {
            return;
        }
        if self.params.broadcast == Broadcast::RemoteId && now_s >= self.next_basic_id_s {
            self.next_basic_id_s = (self.next_basic_id_s + BASIC_ID_PERIOD_S).max(now_s);
            for j in 0..self.intruders.len() {
                let basic_id = remote_id_basic_id(remote_id_mac(j as u32), &serial(j));
                out.push((
                    self.params.report_link,
                    MavMessage::OPEN_DRONE_ID_BASIC_ID(basic_id),
                ));
                self.report.basic_ids += 1;
            }
        }
        if now_s >= self.next_report_s {
            self.next_report_s = (self.next_report_s + 1.0 / self.params.rate_hz).max(now_s);
            self.report_intruders(now_s, t_s, mission_alt_mm, home, out);
        }
        // The flood goes after the intruders' reports: a burst that overflows a socket
        // buffer loses its tail, and the bench is to measure the daemon, not that.
        if let Some(flood) = self.flood.as_mut() {
            let around = reproject(home, own.pose.x_m, own.pose.y_m);
            let link = self.params.report_link;
            let messages: Vec<MavMessage> = match self.params.broadcast {
                Broadcast::Adsb => {
                    let mut reports = vec![];
                    flood.due(now_s, around, own.alt_mm, &mut reports);
                    reports.into_iter().map(MavMessage::ADSB_VEHICLE).collect()
                }
                Broadcast::RemoteId => {
                    let mut reports = vec![];
                    flood.due_remote_id(now_s, around, own.alt_mm, &mut reports);
                    reports
                        .into_iter()
                        .map(MavMessage::OPEN_DRONE_ID_LOCATION)
                        .collect()
                }
            };
            out.extend(messages.into_iter().map(|m| (link, m)));
            self.report.flood_reports = flood.sent();
        }
    }

    /// One ADSB_VEHICLE (or OPEN_DRONE_ID_LOCATION) per intruder, at encounter time `t_s`.
    fn report_intruders(
        &mut self,
        now_s: f64,
        t_s: f64,
        mission_alt_mm: i32,
        home: LatLon,
        out: &mut Vec<(usize, MavMessage)>,
    ) {
        let period_s = self.params.model.dynamics.decision_period_s;
        let f = (t_s / period_s - (self.decisions - 1) as f64).clamp(0.0, 1.0);
        for (j, i) in self.intruders.iter().enumerate() {
            let (x_m, y_m) = i.at(f);
            let at = reproject(home, x_m, y_m);
            let course_deg = yaw_from_heading(i.next().heading_rad)
                .to_degrees()
                .rem_euclid(360.0);
            let course_cdeg = (course_deg * 100.0).round() as u16;
            // The scenario's altitude above the mission's (own altitude at the encounter's
            // start, whatever own does since), 0 in the paper's horizontal encounters.
            let (z_m, vz_mps) = (i.altitude_at(f), i.next_altitude().1);
            let alt_mm = mission_alt_mm.saturating_add((z_m * 1000.0).round() as i32);
            let message = match self.params.broadcast {
                Broadcast::Adsb => {
                    let mut report = adsb_report(
                        ICAO_BASE + j as u32,
                        at.to_e7(),
                        alt_mm,
                        course_cdeg,
                        i.speed_mps(),
                    );
                    // Up positive, cm/s.
                    report.ver_velocity = (vz_mps * 100.0).round() as i16;
                    report.flags |=
                        AdsbFlags::ADSB_FLAGS_VALID_CALLSIGN | AdsbFlags::ADSB_FLAGS_SIMULATED;
                    report.callsign = format!("INTRUDR{}", j + 1).as_str().into();
                    MavMessage::ADSB_VEHICLE(report)
                }
                Broadcast::RemoteId => MavMessage::OPEN_DRONE_ID_LOCATION(remote_id_location(
                    remote_id_mac(j as u32),
                    at.to_e7(),
                    alt_mm as f32 / 1000.0,
                    course_cdeg,
                    i.speed_mps(),
                    seconds_after_the_hour(now_s),
                )),
            };
            out.push((self.params.report_link, message));
            self.report.reports += 1;
        }
    }
}

/// The serial number of Remote ID intruder `j` (ANSI/CTA-2063-A form: manufacturer code,
/// length, serial).
fn serial(j: usize) -> String {
    format!("PX4C9BENCH{:04}", j + 1)
}

/// Remote ID's `timestamp`: seconds after the full hour of `now_s`, to 0.1 s.
pub fn seconds_after_the_hour(now_s: f64) -> f32 {
    ((now_s.rem_euclid(3600.0) * 10.0).floor() / 10.0) as f32
}

impl super::udp::Core for Injector {
    fn handle(
        &mut self,
        now: Duration,
        _link: usize,
        from: Sender,
        message: &MavMessage,
        _out: &mut Vec<(usize, MavMessage)>,
    ) {
        Injector::handle(self, now, from, message);
    }

    fn poll(&mut self, now: Duration, out: &mut Vec<(usize, MavMessage)>) {
        Injector::poll(self, now, out);
    }

    /// The encounter has run its course.
    fn finished(&self) -> bool {
        self.encounter_s(self.last_poll_s)
            .is_some_and(|t| t > self.params.duration_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::telemetry::{message, Kind, State};
    use crate::daemon::frames::heading_from_course_cdeg;
    use crate::sim::vehicle::PointMass;

    const VEHICLE: Sender = Sender {
        system_id: 1,
        component_id: 1,
    };

    fn state(y_m: f64, mode: Px4Mode) -> State {
        State {
            time_boot_ms: 0,
            mode,
            armed: true,
            body: PointMass::cruising(0.0, y_m, std::f64::consts::FRAC_PI_2, 1.0),
            up_m: 10.0,
            up_mps: 0.0,
            home: LatLon {
                lat_deg: 47.397_744_6,
                lon_deg: 8.545_593_7,
            },
            home_alt_m: 489.109,
            target: (0.0, 30.0, 10.0),
            mission_item: 0,
            rc: false,
        }
    }

    #[test]
    fn the_opposite_intruder_flies_the_simulators_track_on_the_vehicles_clock() {
        let mut inj = Injector::new(InjectorParams {
            scenario: Scenario::Opposite,
            seed: 2026,
            model: ModelParams::default(),
            rate_hz: 2.0,
            duration_s: 60.0,
            report_link: 0,
            flood_per_s: 0.0,
            broadcast: Broadcast::Adsb,
        });
        let home = state(0.0, Px4Mode::MISSION).home;
        let feed = |inj: &mut Injector, t_s: f64, y_m: f64| {
            let s = state(y_m, Px4Mode::MISSION);
            for kind in [Kind::Heartbeat, Kind::HomePosition, Kind::GlobalPosition] {
                inj.handle(Duration::from_secs_f64(t_s), VEHICLE, &message(kind, &s));
            }
        };
        let mut out = vec![];
        // Cruising 2 m North of home at t = 10 s: the encounter clock reads 2 s.
        feed(&mut inj, 10.0, 2.0);
        inj.poll(Duration::from_secs_f64(10.0), &mut out);
        // (to the centimetre of GLOBAL_POSITION_INT's 1e-7°)
        let start_s = inj.report().encounter_start_s.unwrap();
        assert!((start_s - 8.0).abs() < 0.01, "{start_s}");
        feed(&mut inj, 12.5, 4.5);
        out.clear();
        inj.poll(Duration::from_secs_f64(12.5), &mut out);
        let [(0, MavMessage::ADSB_VEHICLE(a))] = out.as_slice() else {
            panic!("{out:?}")
        };
        let (x_m, y_m) = project(home, LatLon::from_e7(a.lat, a.lon).unwrap());
        // 4.5 s into the encounter: 30 − 4.5 m North, on the track.
        assert!(x_m.abs() < 0.02 && (y_m - 25.5).abs() < 0.02, "{x_m} {y_m}");
        assert!((heading_from_course_cdeg(a.heading) + std::f64::consts::FRAC_PI_2).abs() < 1e-3);
        assert_eq!(a.hor_velocity, 100);
        assert_eq!(a.altitude, 499_109, "own altitude");
        assert_eq!(a.ICAO_address, ICAO_BASE);
        assert!(a.flags.contains(AdsbFlags::ADSB_FLAGS_VALID_HEADING));
    }

    #[test]
    fn a_3d_intruder_is_reported_at_its_altitude_above_the_missions_with_its_vertical_rate() {
        let model = ModelParams::default();
        let start =
            crate::sim::campaign::campaign_encounter(&model, Scenario::ClimbingThrough, 2026, 0)
                .intruders[0];
        let mut inj = Injector::new(InjectorParams {
            scenario: Scenario::ClimbingThrough,
            seed: 2026,
            model,
            rate_hz: 2.0,
            duration_s: 60.0,
            report_link: 0,
            flood_per_s: 0.0,
            broadcast: Broadcast::Adsb,
        });
        let mut out = vec![];
        // Own vehicle climbs 3 m after the start: the intruder does not follow.
        for (t_s, y_m, up_m) in [(10.0, 2.0, 10.0), (12.5, 4.5, 13.0)] {
            let s = State {
                up_m,
                ..state(y_m, Px4Mode::MISSION)
            };
            for kind in [Kind::Heartbeat, Kind::HomePosition, Kind::GlobalPosition] {
                inj.handle(Duration::from_secs_f64(t_s), VEHICLE, &message(kind, &s));
            }
            out.clear();
            inj.poll(Duration::from_secs_f64(t_s), &mut out);
        }
        let [(0, MavMessage::ADSB_VEHICLE(a))] = out.as_slice() else {
            panic!("{out:?}")
        };
        // 4.5 s into the encounter (to GLOBAL_POSITION_INT's centimetre), at a constant rate.
        let z_m = start.z_m + start.vz_mps * 4.5;
        assert!(
            start.vz_mps.abs() >= 0.5,
            "a climbing-through intruder climbs"
        );
        assert!(
            (f64::from(a.altitude - 499_109) / 1000.0 - z_m).abs() < 0.02,
            "{}",
            a.altitude
        );
        assert_eq!(a.ver_velocity, (start.vz_mps * 100.0).round() as i16);
    }

    #[test]
    fn as_remote_id_the_intruder_goes_out_as_open_drone_id_the_daemon_takes() {
        let mut inj = Injector::new(InjectorParams {
            scenario: Scenario::Opposite,
            seed: 2026,
            model: ModelParams::default(),
            rate_hz: 2.0,
            duration_s: 60.0,
            report_link: 0,
            flood_per_s: 100.0,
            broadcast: Broadcast::RemoteId,
        });
        let home = state(0.0, Px4Mode::MISSION).home;
        let mut out = vec![];
        for (t_s, y_m) in [(10.0, 2.0), (10.5, 2.5), (11.0, 3.0), (12.5, 4.5)] {
            let s = state(y_m, Px4Mode::MISSION);
            for kind in [Kind::Heartbeat, Kind::HomePosition, Kind::GlobalPosition] {
                inj.handle(Duration::from_secs_f64(t_s), VEHICLE, &message(kind, &s));
            }
            inj.poll(Duration::from_secs_f64(t_s), &mut out);
        }
        let settings = crate::daemon::config::Traffic::default();
        let mut basic_ids = 0;
        let (mut ours, mut flood) = (vec![], 0);
        for (link, m) in &out {
            assert_eq!(*link, 0);
            match m {
                MavMessage::OPEN_DRONE_ID_BASIC_ID(b) => {
                    basic_ids += 1;
                    assert_eq!(b.id_or_mac, remote_id_mac(0));
                    let (_, _, id) = crate::daemon::remote_id::basic_id(b).unwrap();
                    assert_eq!(id.text(), "PX4C9BENCH0001");
                }
                MavMessage::OPEN_DRONE_ID_LOCATION(l) => {
                    let report = crate::daemon::remote_id::location(l, &settings).unwrap();
                    if l.id_or_mac == remote_id_mac(0) {
                        ours.push((l.clone(), report));
                    } else {
                        flood += 1;
                    }
                }
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(basic_ids, 3, "once a second: at 10, 11 and 12.5 s");
        assert_eq!(ours.len(), 4, "at 2 Hz");
        assert!(flood > 0 && flood == inj.report().flood_reports as usize);
        let (l, report) = ours.last().unwrap();
        let (x_m, y_m) = project(home, report.at);
        // 4.5 s into the encounter: 30 − 4.5 m North, on the track, South at 1 m/s.
        assert!(x_m.abs() < 0.02 && (y_m - 25.5).abs() < 0.02, "{x_m} {y_m}");
        assert_eq!((l.direction, l.speed_horizontal), (18_000, 100));
        assert_eq!(l.timestamp, 12.5, "seconds after the hour");
        assert_eq!(inj.report().broadcast, "remote-id");
        assert_eq!("remote-id".parse::<Broadcast>(), Ok(Broadcast::RemoteId));
        assert!("adsb-b".parse::<Broadcast>().is_err());
    }

    #[test]
    fn nothing_is_sent_before_the_mission() {
        let mut inj = Injector::new(InjectorParams {
            scenario: Scenario::Random,
            seed: 1,
            model: ModelParams::default(),
            rate_hz: 2.0,
            duration_s: 60.0,
            report_link: 0,
            flood_per_s: 0.0,
            broadcast: Broadcast::Adsb,
        });
        let s = state(0.0, Px4Mode::LOITER);
        for kind in [Kind::Heartbeat, Kind::HomePosition, Kind::GlobalPosition] {
            inj.handle(Duration::ZERO, VEHICLE, &message(kind, &s));
        }
        let mut out = vec![];
        inj.poll(Duration::from_secs(1), &mut out);
        assert!(out.is_empty() && inj.report().encounter_start_s.is_none());
    }
}
