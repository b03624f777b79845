//! The ground station's synthetic intruder (`px4-cas inject`) as a sans-IO core.
//!
//! It follows the vehicle's telemetry on the ground-station link (HOME_POSITION for home,
//! GLOBAL_POSITION_INT for own position, HEARTBEAT for the mode), places the intruders of
//! encounter 0 of the simulator's campaign for the scenario and seed
//! ([`crate::sim::campaign::campaign_encounter`]) relative to home, and flies them with the
//! simulator's own intruder code ([`Flying`]: one turn decision per decision period from
//! the same random streams, positions interpolated in between). Each intruder goes out as
//! ADSB_VEHICLE at `rate_hz`. With `flood_per_s` it adds a [`Flood`] of one-off addresses
//! spread over [`FLOOD_RADIUS_M`] around the vehicle from the encounter's start, to show
//! that the real intruder is still avoided under it (docs/safety.md).
//!
//! The encounter's clock is the vehicle's progress: in the simulator own aircraft is at
//! home at t = 0 and cruises North at the mission speed, so once the vehicle is seen
//! cruising in AUTO.MISSION (it starts from a hover, and accelerating takes it about half
//! a metre behind a vehicle that was cruising all along) the clock is set to (metres flown
//! North) / (mission speed). The intruders then meet the vehicle where the simulator's meet
//! its own aircraft, whatever the telemetry's rate.

use std::time::Duration;

use mavlink::dialects::common::{
    AdsbAltitudeType, AdsbEmitterType, AdsbFlags, MavMessage, ADSB_VEHICLE_DATA,
};
use serde::Serialize;

use super::flood::Flood;
use crate::daemon::frames::{
    heading_from_yaw, project, reproject, yaw_from_heading, LatLon, Px4Mode,
};
use crate::daemon::Sender;
use crate::encounter::geometry::Pose;
use crate::encounter::params::ModelParams;
use crate::sim::campaign::{campaign_encounter, intruder_draws};
use crate::sim::flight::Flying;
use crate::sim::scenario::{Encounter, Scenario};

/// The first intruder's ICAO address (the one in the real PX4 SITL recording); intruder j
/// has this + j.
pub const ICAO_BASE: u32 = 0x4840D6;

/// An ADS-B report of an aircraft at `lat_lon_e7`, `altitude_mm` AMSL, on `course_cdeg` at
/// `speed_mps`, flying level, every one of those fields flagged valid — what the bench's
/// intruders, its flood and the daemon's tests send. No callsign.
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
    /// One-off ADS-B addresses a second added from the encounter's start (0: none).
    pub flood_per_s: f64,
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
    /// Injector time at which the encounter clock read 0, s.
    pub encounter_start_s: Option<f64>,
    pub reports: u64,
    /// Flood reports sent (`flood_per_s`).
    pub flood_reports: u64,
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
    mode: Option<Px4Mode>,
    clock0_s: Option<f64>,
    decisions: u64,
    next_report_s: f64,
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
            .map(|(j, s)| Flying::new(*s, intruder_draws(params.scenario, params.seed, 0, j)))
            .collect();
        let report = InjectorReport {
            scenario: params.scenario.name().into(),
            seed: params.seed,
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
            mode: None,
            clock0_s: None,
            decisions: 0,
            next_report_s: 0.0,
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
            self.report.encounter_start_s = Some(clock0_s);
            self.next_report_s = now_s;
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
        // Decision k is taken at k periods; the one for the step under way is due.
        while (self.decisions as f64) * period_s <= t_s {
            for i in &mut self.intruders {
                i.decide(&own.pose, bank, period_s);
            }
            self.decisions += 1;
        }
        if t_s > self.params.duration_s {
            return;
        }
        if now_s >= self.next_report_s {
            self.next_report_s = (self.next_report_s + 1.0 / self.params.rate_hz).max(now_s);
            self.report_intruders(t_s, own, home, out);
        }
        // The flood goes after the intruders' reports: a burst that overflows a socket
        // buffer loses its tail, and the bench is to measure the daemon, not that.
        if let Some(flood) = self.flood.as_mut() {
            let mut reports = vec![];
            let around = reproject(home, own.pose.x_m, own.pose.y_m);
            flood.due(now_s, around, own.alt_mm, &mut reports);
            let link = self.params.report_link;
            out.extend(
                reports
                    .into_iter()
                    .map(|r| (link, MavMessage::ADSB_VEHICLE(r))),
            );
            self.report.flood_reports = flood.sent();
        }
    }

    /// One ADSB_VEHICLE per intruder, at encounter time `t_s`.
    fn report_intruders(
        &mut self,
        t_s: f64,
        own: Own,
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
            let mut report = adsb_report(
                ICAO_BASE + j as u32,
                at.to_e7(),
                // Same altitude as own vehicle: the paper's encounters are horizontal.
                own.alt_mm,
                (course_deg * 100.0).round() as u16,
                i.speed_mps(),
            );
            report.flags |= AdsbFlags::ADSB_FLAGS_VALID_CALLSIGN | AdsbFlags::ADSB_FLAGS_SIMULATED;
            report.callsign = format!("INTRUDR{}", j + 1).as_str().into();
            out.push((self.params.report_link, MavMessage::ADSB_VEHICLE(report)));
            self.report.reports += 1;
        }
    }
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
            home: LatLon {
                lat_deg: 47.397_744_6,
                lon_deg: 8.545_593_7,
            },
            home_alt_m: 489.109,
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
    fn nothing_is_sent_before_the_mission() {
        let mut inj = Injector::new(InjectorParams {
            scenario: Scenario::Random,
            seed: 1,
            model: ModelParams::default(),
            rate_hz: 2.0,
            duration_s: 60.0,
            report_link: 0,
            flood_per_s: 0.0,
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
