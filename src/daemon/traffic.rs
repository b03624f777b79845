//! The traffic picture: ADSB_VEHICLE reports turned into tracks in the paper frame.
//!
//! A report is used only for the fields its `ADSB_FLAGS_VALID_*` bits vouch for, and not at
//! all without valid coordinates or with coordinates out of range. Tracks are keyed by ICAO
//! address (the same report may arrive twice: from the injector and echoed by PX4), expire
//! when stale, and the table is bounded: when it is full the track farthest from us goes.
//! A report implying an impossible speed marks the input inconsistent (the watchdog acts on
//! that) and drops the track. At decision time each track is propagated to "now" with its
//! reported velocity, so a 2 Hz report rate does not blur the 1 Hz observation.

use std::collections::BTreeMap;

use mavlink::dialects::common::{AdsbFlags, ADSB_VEHICLE_DATA};

use super::config::Traffic as Settings;
use super::frames::{heading_from_course_cdeg, project, LatLon};
use super::vehicle::Geodetic;
use crate::cas::classifier::Intruder;

/// One intruder as last reported.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Track {
    pub icao: u32,
    /// Position at the report, paper frame.
    pub x_m: f64,
    pub y_m: f64,
    /// Height above the reference point, if the altitude was valid.
    pub up_m: Option<f64>,
    /// Velocity (east, north), if heading and speed were valid.
    pub velocity_mps: Option<(f64, f64)>,
    pub seen_s: f64,
    #[serde(skip)]
    raw: (i32, i32, i32),
}

/// Why a report was not taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// ADSB_FLAGS_VALID_COORDS is not set.
    NoValidCoordinates,
    /// Latitude or longitude out of range.
    BadCoordinates,
    /// No reference point yet: cannot place it.
    NoOrigin,
    /// The track jumped faster than `max_speed_mps`.
    Inconsistent,
    /// Table full and this one is the farthest.
    TableFull,
}

/// The bounded track table.
#[derive(Clone, Debug)]
pub struct TrafficTable {
    settings: Settings,
    tracks: BTreeMap<u32, Track>,
    /// When a report last failed the consistency check.
    pub inconsistent_s: Option<f64>,
}

/// Shortest interval over which a jump is judged (reports can arrive in bursts).
const MIN_JUMP_INTERVAL_S: f64 = 0.1;

impl TrafficTable {
    pub fn new(settings: &Settings) -> TrafficTable {
        TrafficTable {
            settings: settings.clone(),
            tracks: BTreeMap::new(),
            inconsistent_s: None,
        }
    }

    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    pub fn tracks(&self) -> impl Iterator<Item = &Track> {
        self.tracks.values()
    }

    pub fn get(&self, icao: u32) -> Option<&Track> {
        self.tracks.get(&icao)
    }

    /// Takes in one report; `own` (paper frame) decides evictions when the table is full.
    pub fn update(
        &mut self,
        now_s: f64,
        origin: Option<Geodetic>,
        own: Option<(f64, f64)>,
        report: &ADSB_VEHICLE_DATA,
    ) -> Result<(), Rejected> {
        if !report.flags.contains(AdsbFlags::ADSB_FLAGS_VALID_COORDS) {
            return Err(Rejected::NoValidCoordinates);
        }
        let at = LatLon::from_e7(report.lat, report.lon).ok_or(Rejected::BadCoordinates)?;
        let origin = origin.ok_or(Rejected::NoOrigin)?;
        let raw = (report.lat, report.lon, report.altitude);
        if let Some(t) = self.tracks.get(&report.ICAO_address) {
            if t.raw == raw && now_s - t.seen_s < 1.0 {
                return Ok(()); // the same report again (echoed by PX4)
            }
        }
        let (x_m, y_m) = project(origin.at, at);
        let up_m = report
            .flags
            .contains(AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE)
            .then(|| f64::from(report.altitude) / 1000.0 - origin.alt_m);
        let moving = report.flags.contains(AdsbFlags::ADSB_FLAGS_VALID_HEADING)
            && report.flags.contains(AdsbFlags::ADSB_FLAGS_VALID_VELOCITY)
            && report.heading < 36_000
            && report.hor_velocity != u16::MAX;
        let velocity_mps = moving.then(|| {
            let (s, c) = heading_from_course_cdeg(report.heading).sin_cos();
            let speed = f64::from(report.hor_velocity) / 100.0;
            (speed * c, speed * s)
        });
        let track = Track {
            icao: report.ICAO_address,
            x_m,
            y_m,
            up_m,
            velocity_mps,
            seen_s: now_s,
            raw,
        };
        if let Some(old) = self.tracks.get(&track.icao) {
            let dt_s = (now_s - old.seen_s).max(MIN_JUMP_INTERVAL_S);
            let jump_m = (x_m - old.x_m).hypot(y_m - old.y_m);
            if jump_m > self.settings.max_speed_mps * dt_s {
                self.tracks.remove(&track.icao);
                self.inconsistent_s = Some(now_s);
                return Err(Rejected::Inconsistent);
            }
        } else if self.tracks.len() >= self.settings.max_tracks {
            let distance = |x: f64, y: f64| own.map_or(0.0, |(ox, oy)| (x - ox).hypot(y - oy));
            let (far_icao, far_m) = self
                .tracks
                .values()
                .map(|t| (t.icao, distance(t.x_m, t.y_m)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .ok_or(Rejected::TableFull)?;
            if distance(x_m, y_m) >= far_m {
                return Err(Rejected::TableFull);
            }
            self.tracks.remove(&far_icao);
        }
        self.tracks.insert(track.icao, track);
        Ok(())
    }

    /// Drops the tracks not reported for `stale_s`.
    pub fn expire(&mut self, now_s: f64) {
        let stale_s = self.settings.stale_s;
        self.tracks.retain(|_, t| now_s - t.seen_s <= stale_s);
    }

    /// The intruders at `now_s` (propagated with their velocity), leaving out those more
    /// than the vertical window above or below `own_up_m` when both heights are known.
    pub fn intruders(&self, now_s: f64, own_up_m: Option<f64>) -> Vec<Intruder> {
        let window = self.settings.vertical_window_m;
        self.tracks
            .values()
            .filter(|t| match (t.up_m, own_up_m) {
                (Some(a), Some(b)) => (a - b).abs() <= window,
                _ => true,
            })
            .map(|t| {
                let dt_s = (now_s - t.seen_s).clamp(0.0, self.settings.stale_s);
                let (vx, vy) = t.velocity_mps.unwrap_or((0.0, 0.0));
                Intruder {
                    id: t.icao,
                    x_m: t.x_m + vx * dt_s,
                    y_m: t.y_m + vy * dt_s,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn origin() -> Option<Geodetic> {
        Some(Geodetic {
            at: LatLon {
                lat_deg: 47.3977446,
                lon_deg: 8.5455937,
            },
            alt_m: 489.0,
        })
    }

    fn report(icao: u32, north_e7: i32, flags: AdsbFlags) -> ADSB_VEHICLE_DATA {
        ADSB_VEHICLE_DATA {
            ICAO_address: icao,
            lat: 473_977_446 + north_e7,
            lon: 85_455_937,
            altitude: 499_000,
            heading: 18_000,
            hor_velocity: 100,
            flags,
            ..Default::default()
        }
    }

    fn all() -> AdsbFlags {
        AdsbFlags::ADSB_FLAGS_VALID_COORDS
            | AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE
            | AdsbFlags::ADSB_FLAGS_VALID_HEADING
            | AdsbFlags::ADSB_FLAGS_VALID_VELOCITY
    }

    fn settings(max_tracks: usize) -> Settings {
        Settings {
            max_tracks,
            ..Settings::default()
        }
    }

    #[test]
    fn a_report_becomes_a_track_that_moves_south_and_expires() {
        let mut t = TrafficTable::new(&settings(8));
        t.update(10.0, origin(), None, &report(7, 900, all()))
            .unwrap();
        let i = t.intruders(11.0, Some(10.0));
        assert!((i[0].y_m - (10.007 - 1.0)).abs() < 0.01, "{i:?}");
        assert!(i[0].x_m.abs() < 1e-6);
        t.expire(13.0);
        assert_eq!(t.len(), 1);
        t.expire(13.1);
        assert!(t.is_empty());
    }

    #[test]
    fn invalid_flags_and_out_of_range_fields_are_ignored() {
        let mut t = TrafficTable::new(&settings(8));
        assert_eq!(
            t.update(0.0, origin(), None, &report(1, 0, AdsbFlags::empty())),
            Err(Rejected::NoValidCoordinates)
        );
        let mut r = report(1, 0, all());
        r.lat = i32::MAX;
        assert_eq!(
            t.update(0.0, origin(), None, &r),
            Err(Rejected::BadCoordinates)
        );
        let mut r = report(2, 0, AdsbFlags::ADSB_FLAGS_VALID_COORDS);
        r.heading = 65_535;
        t.update(0.0, origin(), None, &r).unwrap();
        let track = t.get(2).unwrap();
        assert_eq!((track.up_m, track.velocity_mps), (None, None));
        assert_eq!(
            t.update(0.0, None, None, &report(3, 0, all())),
            Err(Rejected::NoOrigin)
        );
    }

    #[test]
    fn jumps_are_inconsistent_and_the_table_is_bounded() {
        let mut t = TrafficTable::new(&settings(2));
        t.update(0.0, origin(), None, &report(1, 0, all())).unwrap();
        // 0.01° (1.1 km) in 0.5 s
        assert_eq!(
            t.update(0.5, origin(), None, &report(1, 100_000, all())),
            Err(Rejected::Inconsistent)
        );
        assert_eq!((t.len(), t.inconsistent_s), (0, Some(0.5)));
        let own = Some((0.0, 0.0));
        t.update(1.0, origin(), own, &report(1, 100, all()))
            .unwrap();
        t.update(1.0, origin(), own, &report(2, 5_000, all()))
            .unwrap();
        assert_eq!(
            t.update(1.0, origin(), own, &report(3, 9_000, all())),
            Err(Rejected::TableFull)
        );
        t.update(1.0, origin(), own, &report(3, 200, all()))
            .unwrap();
        assert!(
            t.get(2).is_none() && t.get(3).is_some(),
            "the farthest went"
        );
    }
}
