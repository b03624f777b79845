//! A traffic flood: `per_s` reports a second, each from a new ICAO address ([`Flood::due`],
//! ADSB_VEHICLE) or a new Remote ID transmitter ([`Flood::due_remote_id`],
//! OPEN_DRONE_ID_LOCATION), at random positions spread over a disc of `radius_m` around the
//! vehicle, at its altitude (inside the vertical window: the worst case), flying random
//! courses. Sans-IO and deterministic (one random stream per seed), so the in-process tests
//! (`tests/suite/daemon_core.rs`, `tests/suite/remote_id.rs`) and `px4-cas inject --flood-per-s` send
//! the same kind of flood.

use mavlink::dialects::common::{ADSB_VEHICLE_DATA, OPEN_DRONE_ID_LOCATION_DATA};
use rand::Rng as _;

use super::injector::{adsb_report, remote_id_location, remote_id_mac, seconds_after_the_hour};
use crate::daemon::frames::{reproject, LatLon};
use crate::rng::{stream, Purpose, Rng};

/// The flood's first ICAO address; the bench's real intruders use 0x4840D6 and up.
pub const FLOOD_ICAO_BASE: u32 = 0x80_0000;

/// Distinct addresses before they repeat (the upper half of the 24-bit space): 838 s at
/// 10 000 a second.
const FLOOD_ICAOS: u64 = 0x80_0000;

/// The flood's first Remote ID transmitter ([`remote_id_mac`]); the bench's real intruders
/// are 0 and up. Distinct for 2³¹ reports (2.5 days at 10 000 a second).
pub const FLOOD_MAC_BASE: u32 = 0x8000_0000;

/// Fastest flooded track, m/s (below `traffic.max_speed_mps`, so the speed is plausible).
const FLOOD_MAX_SPEED_MPS: f64 = 50.0;

pub struct Flood {
    per_s: f64,
    radius_m: f64,
    rng: Rng,
    start_s: Option<f64>,
    sent: u64,
}

impl Flood {
    pub fn new(per_s: f64, radius_m: f64, seed: u64) -> Flood {
        Flood {
            per_s,
            radius_m,
            rng: stream(seed, Purpose::Flood, &[]),
            start_s: None,
            sent: 0,
        }
    }

    /// Reports sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Appends the ADSB_VEHICLE reports due by `now_s` (the flood starts at the first call)
    /// around `centre` at `altitude_mm` AMSL.
    pub fn due(
        &mut self,
        now_s: f64,
        centre: LatLon,
        altitude_mm: i32,
        out: &mut Vec<ADSB_VEHICLE_DATA>,
    ) {
        self.draw(now_s, centre, |n, at, course_cdeg, speed_mps| {
            let mut report = adsb_report(
                FLOOD_ICAO_BASE + (n % FLOOD_ICAOS) as u32,
                at.to_e7(),
                altitude_mm,
                course_cdeg,
                speed_mps,
            );
            report.callsign = "FLOOD".into();
            out.push(report);
        });
    }

    /// The same flood as OPEN_DRONE_ID_LOCATION, each report from a new transmitter
    /// (`id_or_mac` from [`FLOOD_MAC_BASE`]).
    pub fn due_remote_id(
        &mut self,
        now_s: f64,
        centre: LatLon,
        altitude_mm: i32,
        out: &mut Vec<OPEN_DRONE_ID_LOCATION_DATA>,
    ) {
        let timestamp_s = seconds_after_the_hour(now_s);
        self.draw(now_s, centre, |n, at, course_cdeg, speed_mps| {
            out.push(remote_id_location(
                remote_id_mac(FLOOD_MAC_BASE.wrapping_add(n as u32)),
                at.to_e7(),
                altitude_mm as f32 / 1000.0,
                course_cdeg,
                speed_mps,
                timestamp_s,
            ));
        });
    }

    /// Draws the aircraft due by `now_s`: (its number in the flood, where, course in cdeg,
    /// speed in m/s).
    fn draw(&mut self, now_s: f64, centre: LatLon, mut emit: impl FnMut(u64, LatLon, u16, f64)) {
        let start_s = *self.start_s.get_or_insert(now_s);
        let due = ((now_s - start_s).max(0.0) * self.per_s) as u64;
        while self.sent < due {
            let r_m = self.radius_m * self.rng.gen::<f64>().sqrt();
            let (s, c) = self.rng.gen_range(0.0..std::f64::consts::TAU).sin_cos();
            let at = reproject(centre, r_m * c, r_m * s);
            let course_cdeg = self.rng.gen_range(0..36_000);
            let speed_mps = self.rng.gen::<f64>() * FLOOD_MAX_SPEED_MPS;
            emit(self.sent, at, course_cdeg, speed_mps);
            self.sent += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::frames::project;

    #[test]
    fn reports_arrive_at_the_rate_from_new_addresses_within_the_radius() {
        let centre = LatLon {
            lat_deg: 47.397_744_6,
            lon_deg: 8.545_593_7,
        };
        let mut flood = Flood::new(10_000.0, 2_000.0, 7);
        let mut out = vec![];
        flood.due(5.0, centre, 499_000, &mut out);
        assert!(out.is_empty(), "starts at the first call");
        flood.due(5.5, centre, 499_000, &mut out);
        assert_eq!(out.len(), 5_000);
        let mut icaos: Vec<u32> = out.iter().map(|r| r.ICAO_address).collect();
        icaos.dedup();
        assert_eq!(icaos.len(), 5_000, "all distinct");
        for r in &out {
            let (x, y) = project(centre, LatLon::from_e7(r.lat, r.lon).unwrap());
            assert!(x.hypot(y) <= 2_000.0 + 1e-3);
        }
    }

    #[test]
    fn the_remote_id_flood_is_the_same_flood_from_new_transmitters() {
        let centre = LatLon {
            lat_deg: 47.397_744_6,
            lon_deg: 8.545_593_7,
        };
        let (mut adsb, mut remote_id) = (
            Flood::new(10_000.0, 2_000.0, 7),
            Flood::new(10_000.0, 2_000.0, 7),
        );
        let (mut a, mut r) = (vec![], vec![]);
        for now_s in [5.0, 5.5] {
            adsb.due(now_s, centre, 499_000, &mut a);
            remote_id.due_remote_id(now_s, centre, 499_000, &mut r);
        }
        assert_eq!(r.len(), 5_000);
        let macs: std::collections::BTreeSet<[u8; 20]> = r.iter().map(|l| l.id_or_mac).collect();
        assert_eq!(macs.len(), 5_000, "all distinct");
        for (a, r) in a.iter().zip(&r) {
            assert_eq!(
                (a.lat, a.lon, a.heading),
                (r.latitude, r.longitude, r.direction)
            );
            assert_eq!(a.hor_velocity, r.speed_horizontal);
        }
    }
}
