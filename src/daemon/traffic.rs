//! The traffic picture: ADSB_VEHICLE reports turned into tracks in the paper frame, with
//! every implausible report rejected and counted by reason.
//!
//! A report is used only for the fields its `ADSB_FLAGS_VALID_*` bits vouch for, not at all
//! without valid coordinates, and not at all when a field it vouches for is out of the
//! ranges of the common dialect's ADSB_VEHICLE ([`plausible`]). Tracks are keyed by ICAO
//! address (the same report may arrive twice: from the injector and echoed by PX4) and
//! expire when stale.
//!
//! Plausibility, against spoofed and flooded traffic (docs/safety.md):
//! - a report implying a jump faster than `max_speed_mps` is rejected and the track keeps
//!   its last good state (it is not refreshed, so a spoofer cannot keep it alive);
//! - a track is a threat only once it has a history: a second report, and when it was first
//!   seen closer than `first_sight_min_m` (real traffic is heard by ADS-B from far away),
//!   reports spanning `first_sight_confirm_s`;
//! - the table is bounded: when full, a new track replaces the farthest track without a
//!   history if it is nearer, else the farthest one if it is nearer, else it is refused. A
//!   flood of one-off addresses therefore only ever displaces itself, never a track that has
//!   been reported twice (the real intruder). The one-off tracks are indexed by their
//!   distance when seen, so a flood costs O(log n) per report at any `max_tracks`.
//!
//! A plausible report that arrives before the reference point (just after a start or an
//! autopilot reboot) is held, the latest per address, and taken when the reference point
//! comes ([`TrafficTable::take_held`]); only one that waits longer than `stale_s`, or finds
//! `max_tracks` addresses already waiting, is refused for want of an origin.
//!
//! At decision time each threat is propagated to "now" with its reported velocity, so a
//! 2 Hz report rate does not blur the 1 Hz observation.

use std::collections::{BTreeMap, BTreeSet};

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
    /// When the first report arrived.
    pub first_seen_s: f64,
    /// Reports taken (echoes of the same report not counted).
    pub reports: u32,
    /// First seen closer than `first_sight_min_m` (or before our own position was known).
    pub first_seen_close: bool,
    /// Distance from us when first seen (0 if our position was not known yet).
    pub first_seen_m: f64,
    #[serde(skip)]
    raw: (i32, i32, i32),
}

impl Track {
    /// Reported more than once: what a one-off (forged or flooded) address never is.
    fn has_history(&self) -> bool {
        self.reports >= 2
    }

    /// A threat the classifier may see.
    fn confirmed(&self, settings: &Settings) -> bool {
        self.has_history()
            && (!self.first_seen_close
                || self.seen_s - self.first_seen_s >= settings.first_sight_confirm_s)
    }
}

/// Why a report was not taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// ADSB_FLAGS_VALID_COORDS is not set.
    NoValidCoordinates,
    /// A field is out of its range ([`plausible`]).
    OutOfRange,
    /// No reference point for `stale_s` after it arrived, or too many waiting for one.
    NoOrigin,
    /// The track jumped faster than `max_speed_mps`.
    Jump,
    /// Table full and this one is farther than every track it could replace.
    TableFull,
}

/// Cumulative counts of what the table refused, by reason (the recorder's `rejected`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Rejections {
    pub no_coordinates: u64,
    pub out_of_range: u64,
    pub no_origin: u64,
    pub jump: u64,
    pub table_full: u64,
    /// New tracks first seen closer than `first_sight_min_m`: taken, but not a threat
    /// until confirmed (most never are: a one-off forged report).
    pub first_sight_close: u64,
}

impl Rejections {
    fn count(&mut self, why: Rejected) {
        let counter = match why {
            Rejected::NoValidCoordinates => &mut self.no_coordinates,
            Rejected::OutOfRange => &mut self.out_of_range,
            Rejected::NoOrigin => &mut self.no_origin,
            Rejected::Jump => &mut self.jump,
            Rejected::TableFull => &mut self.table_full,
        };
        *counter += 1;
    }
}

/// ICAO addresses are 24 bits; 0 is no address.
const MAX_ICAO: u32 = 0x00FF_FFFF;

/// Whether each field the report vouches for is within the ADSB_VEHICLE definition and
/// `settings`: ICAO address 1..=0xFFFFFF, lat ±90°, lon ±180° (which also refuses PX4's
/// INT32_MAX "unknown"), altitude (VALID_ALTITUDE) within [`min_altitude_m`,
/// `max_altitude_m`], heading (VALID_HEADING) below 36000 cdeg, horizontal speed
/// (VALID_VELOCITY) and vertical speed (VALID_VELOCITY or VERTICAL_VELOCITY_VALID) at most
/// `max_speed_mps`, and `tslc` (seconds since the receiver last heard it) at most `stale_s`.
///
/// [`min_altitude_m`]: Settings::min_altitude_m
/// [`max_altitude_m`]: Settings::max_altitude_m
pub fn plausible(report: &ADSB_VEHICLE_DATA, settings: &Settings) -> Option<LatLon> {
    let f = report.flags;
    let at = LatLon::from_e7(report.lat, report.lon)?;
    let altitude_m = f64::from(report.altitude) / 1000.0;
    let max_cmps = settings.max_speed_mps * 100.0;
    let fine = (1..=MAX_ICAO).contains(&report.ICAO_address)
        && (!f.contains(AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE)
            || (settings.min_altitude_m..=settings.max_altitude_m).contains(&altitude_m))
        && (!f.contains(AdsbFlags::ADSB_FLAGS_VALID_HEADING) || report.heading < 36_000)
        && (!f.contains(AdsbFlags::ADSB_FLAGS_VALID_VELOCITY)
            || f64::from(report.hor_velocity) <= max_cmps)
        && (!f.intersects(
            AdsbFlags::ADSB_FLAGS_VALID_VELOCITY | AdsbFlags::ADSB_FLAGS_VERTICAL_VELOCITY_VALID,
        ) || f64::from(report.ver_velocity).abs() <= max_cmps)
        && f64::from(report.tslc) <= settings.stale_s;
    fine.then_some(at)
}

/// The bounded track table.
#[derive(Clone, Debug)]
pub struct TrafficTable {
    settings: Settings,
    tracks: BTreeMap<u32, Track>,
    /// The tracks without a history, by distance when seen (the bits of a non-negative
    /// f64 order as the number does) then address: the eviction's first candidates.
    one_off: BTreeSet<(u64, u32)>,
    /// Plausible reports that came before the reference point, latest per address, with
    /// their arrival time.
    held: BTreeMap<u32, (f64, ADSB_VEHICLE_DATA)>,
    rejected: Rejections,
}

/// `track`'s key in [`TrafficTable::one_off`].
fn one_off_key(track: &Track) -> (u64, u32) {
    (track.first_seen_m.to_bits(), track.icao)
}

/// Shortest interval over which a jump is judged (reports can arrive in bursts).
const MIN_JUMP_INTERVAL_S: f64 = 0.1;

impl TrafficTable {
    pub fn new(settings: &Settings) -> TrafficTable {
        TrafficTable {
            settings: settings.clone(),
            tracks: BTreeMap::new(),
            one_off: BTreeSet::new(),
            held: BTreeMap::new(),
            rejected: Rejections::default(),
        }
    }

    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    pub fn get(&self, icao: u32) -> Option<&Track> {
        self.tracks.get(&icao)
    }

    /// What was refused so far, by reason.
    pub fn rejected(&self) -> Rejections {
        self.rejected
    }

    /// Reports waiting for the reference point.
    pub fn held(&self) -> usize {
        self.held.len()
    }

    /// Now that the reference point is known: takes the held reports in the order they
    /// arrived, each at its arrival time; one older than `stale_s` is refused (NoOrigin).
    pub fn take_held(&mut self, now_s: f64, origin: Geodetic, own: Option<(f64, f64)>) {
        let mut held: Vec<(f64, ADSB_VEHICLE_DATA)> =
            std::mem::take(&mut self.held).into_values().collect();
        held.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (at_s, report) in held {
            if now_s - at_s > self.settings.stale_s {
                self.rejected.count(Rejected::NoOrigin);
            } else {
                let _ = self.update(at_s, Some(origin), own, &report);
            }
        }
    }

    /// Takes in one report; `own` (paper frame) judges first sightings and evictions.
    /// Without a reference point (`origin` None) a plausible report is held instead.
    pub fn update(
        &mut self,
        now_s: f64,
        origin: Option<Geodetic>,
        own: Option<(f64, f64)>,
        report: &ADSB_VEHICLE_DATA,
    ) -> Result<(), Rejected> {
        let taken = self.take(now_s, origin, own, report);
        if let Err(why) = taken {
            self.rejected.count(why);
        }
        taken
    }

    fn take(
        &mut self,
        now_s: f64,
        origin: Option<Geodetic>,
        own: Option<(f64, f64)>,
        report: &ADSB_VEHICLE_DATA,
    ) -> Result<(), Rejected> {
        if !report.flags.contains(AdsbFlags::ADSB_FLAGS_VALID_COORDS) {
            return Err(Rejected::NoValidCoordinates);
        }
        let at = plausible(report, &self.settings).ok_or(Rejected::OutOfRange)?;
        let Some(origin) = origin else {
            let full = self.held.len() >= self.settings.max_tracks
                && !self.held.contains_key(&report.ICAO_address);
            if full {
                return Err(Rejected::NoOrigin);
            }
            self.held
                .insert(report.ICAO_address, (now_s, report.clone()));
            return Ok(());
        };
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
            && report.flags.contains(AdsbFlags::ADSB_FLAGS_VALID_VELOCITY);
        let velocity_mps = moving.then(|| {
            let (s, c) = heading_from_course_cdeg(report.heading).sin_cos();
            let speed = f64::from(report.hor_velocity) / 100.0;
            (speed * c, speed * s)
        });
        let distance_m = own.map(|(ox, oy)| (x_m - ox).hypot(y_m - oy));
        let max_speed_mps = self.settings.max_speed_mps;
        if let Some(old) = self.tracks.get_mut(&report.ICAO_address) {
            let dt_s = (now_s - old.seen_s).max(MIN_JUMP_INTERVAL_S);
            if (x_m - old.x_m).hypot(y_m - old.y_m) > max_speed_mps * dt_s {
                return Err(Rejected::Jump); // the last good state stays, unrefreshed
            }
            (old.x_m, old.y_m, old.up_m, old.velocity_mps) = (x_m, y_m, up_m, velocity_mps);
            (old.seen_s, old.raw) = (now_s, raw);
            if !old.has_history() {
                self.one_off.remove(&one_off_key(old));
            }
            old.reports = old.reports.saturating_add(1);
            return Ok(());
        }
        if self.tracks.len() >= self.settings.max_tracks {
            self.make_room(own, distance_m.unwrap_or(0.0))?;
        }
        // Without our own position a first sighting cannot be placed: treat it as close.
        let first_seen_close = distance_m.is_none_or(|d| d < self.settings.first_sight_min_m);
        self.rejected.first_sight_close += u64::from(first_seen_close);
        let track = Track {
            icao: report.ICAO_address,
            x_m,
            y_m,
            up_m,
            velocity_mps,
            seen_s: now_s,
            first_seen_s: now_s,
            reports: 1,
            first_seen_close,
            first_seen_m: distance_m.unwrap_or(0.0),
            raw,
        };
        self.one_off.insert(one_off_key(&track));
        self.tracks.insert(track.icao, track);
        Ok(())
    }

    /// Frees one slot for a new track `new_m` from `own`: the farthest track without a
    /// history goes if there is one (from the index: O(log n)), else the farthest track (a
    /// pass over the table: only when it is full of tracks reported more than once) — in
    /// either case only if it is farther than the new one.
    fn make_room(&mut self, own: Option<(f64, f64)>, new_m: f64) -> Result<(), Rejected> {
        let (victim, victim_m) = match self.one_off.last() {
            Some(&(bits, icao)) => (icao, f64::from_bits(bits)),
            None => {
                let distance =
                    |t: &Track| own.map_or(0.0, |(ox, oy)| (t.x_m - ox).hypot(t.y_m - oy));
                self.tracks
                    .values()
                    .map(|t| (t.icao, distance(t)))
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .ok_or(Rejected::TableFull)?
            }
        };
        if new_m >= victim_m {
            return Err(Rejected::TableFull);
        }
        self.remove(victim);
        Ok(())
    }

    fn remove(&mut self, icao: u32) {
        if let Some(t) = self.tracks.remove(&icao) {
            self.one_off.remove(&one_off_key(&t));
        }
    }

    /// Drops the tracks not reported for `stale_s`.
    pub fn expire(&mut self, now_s: f64) {
        let stale_s = self.settings.stale_s;
        let one_off = &mut self.one_off;
        self.tracks.retain(|_, t| {
            let fresh = now_s - t.seen_s <= stale_s;
            if !fresh {
                one_off.remove(&one_off_key(t));
            }
            fresh
        });
    }

    /// The confirmed intruders at `now_s` (propagated with their velocity), leaving out
    /// those more than the vertical window above or below `own_up_m` when both heights are
    /// known.
    pub fn intruders(&self, now_s: f64, own_up_m: Option<f64>) -> Vec<Intruder> {
        let window = self.settings.vertical_window_m;
        self.tracks
            .values()
            .filter(|t| t.confirmed(&self.settings))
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

    /// 1e-7° of latitude, in metres (PX4's projection, R = 6 371 000 m).
    const M_PER_E7: f64 = 0.011_119_5;

    /// A report `north_m` North of the origin, flying South at 1 m/s.
    fn report(icao: u32, north_m: f64, flags: AdsbFlags) -> ADSB_VEHICLE_DATA {
        ADSB_VEHICLE_DATA {
            ICAO_address: icao,
            lat: 473_977_446 + (north_m / M_PER_E7).round() as i32,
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

    const OWN: Option<(f64, f64)> = Some((0.0, 0.0));

    #[test]
    fn a_track_is_a_threat_from_its_second_report_moves_south_and_expires() {
        let mut t = TrafficTable::new(&settings(8));
        t.update(10.0, origin(), OWN, &report(7, 20.0, all()))
            .unwrap();
        assert!(t.intruders(10.0, Some(10.0)).is_empty(), "no history yet");
        t.update(10.5, origin(), OWN, &report(7, 19.5, all()))
            .unwrap();
        let i = t.intruders(11.5, Some(10.0));
        assert!((i[0].y_m - (19.5 - 1.0)).abs() < 0.01, "{i:?}");
        assert!(i[0].x_m.abs() < 1e-6);
        t.expire(13.5);
        assert_eq!(t.len(), 1);
        t.expire(13.6);
        assert!(t.is_empty());
        assert_eq!(t.rejected(), Rejections::default());
    }

    #[test]
    fn fields_out_of_the_dialects_ranges_are_rejected_and_counted() {
        let mut t = TrafficTable::new(&settings(8));
        assert_eq!(
            t.update(0.0, origin(), OWN, &report(1, 20.0, AdsbFlags::empty())),
            Err(Rejected::NoValidCoordinates)
        );
        type Spoil = fn(&mut ADSB_VEHICLE_DATA);
        let spoiled: [(&str, Spoil); 9] = [
            ("ICAO 0", |r| r.ICAO_address = 0),
            ("ICAO beyond 24 bits", |r| r.ICAO_address = 0x0100_0000),
            ("PX4's unknown latitude", |r| r.lat = i32::MAX),
            ("longitude beyond 180°", |r| r.lon = 1_900_000_000),
            ("altitude 25 km", |r| r.altitude = 25_000_000),
            ("heading 360.00°", |r| r.heading = 36_000),
            ("speed 655.35 m/s", |r| r.hor_velocity = u16::MAX),
            ("climbing at 200 m/s", |r| r.ver_velocity = 20_000),
            ("last heard 10 s ago", |r| r.tslc = 10),
        ];
        for (what, spoil) in spoiled {
            let mut r = report(2, 20.0, all());
            spoil(&mut r);
            assert_eq!(
                t.update(0.0, origin(), OWN, &r),
                Err(Rejected::OutOfRange),
                "{what}"
            );
        }
        // Fields the flags do not vouch for are not judged, and not used.
        let mut r = report(3, 20.0, AdsbFlags::ADSB_FLAGS_VALID_COORDS);
        (r.heading, r.hor_velocity, r.altitude) = (65_535, 65_535, i32::MIN);
        t.update(0.0, origin(), OWN, &r).unwrap();
        let track = t.get(3).unwrap();
        assert_eq!((track.up_m, track.velocity_mps), (None, None));
        let counts = t.rejected();
        assert_eq!(
            (counts.no_coordinates, counts.out_of_range, counts.no_origin),
            (1, 9, 0)
        );
    }

    #[test]
    fn reports_before_the_origin_wait_for_it_and_only_stale_ones_are_refused() {
        let mut t = TrafficTable::new(&Settings {
            max_tracks: 2,
            ..Settings::default()
        });
        t.update(0.0, None, OWN, &report(1, 20.0, all())).unwrap();
        t.update(0.5, None, OWN, &report(1, 19.5, all())).unwrap();
        t.update(0.5, None, OWN, &report(2, 30.0, all())).unwrap();
        // A third address finds the waiting room full.
        assert_eq!(
            t.update(0.6, None, OWN, &report(3, 40.0, all())),
            Err(Rejected::NoOrigin)
        );
        assert_eq!((t.held(), t.len()), (2, 0));
        t.take_held(0.7, origin().unwrap(), OWN);
        assert_eq!((t.held(), t.len()), (0, 2));
        let first = t.get(1).unwrap();
        assert_eq!(
            (first.seen_s, first.reports),
            (0.5, 1),
            "the latest report, at its time"
        );
        // One that waited longer than stale_s (3 s) is refused.
        t.update(10.0, None, OWN, &report(4, 20.0, all())).unwrap();
        t.take_held(13.5, origin().unwrap(), OWN);
        assert!(t.get(4).is_none());
        assert_eq!(t.rejected().no_origin, 2);
    }

    #[test]
    fn a_jump_is_rejected_and_the_track_keeps_its_last_good_state() {
        let mut t = TrafficTable::new(&settings(8));
        t.update(0.0, origin(), OWN, &report(1, 30.0, all()))
            .unwrap();
        t.update(0.5, origin(), OWN, &report(1, 29.5, all()))
            .unwrap();
        let good = t.get(1).unwrap().clone();
        // 1.1 km in 0.05 s, then a forged report right next to us
        for (at_s, north_m) in [(0.55, 1_130.0), (0.6, 2.0)] {
            assert_eq!(
                t.update(at_s, origin(), OWN, &report(1, north_m, all())),
                Err(Rejected::Jump)
            );
        }
        assert_eq!(t.get(1), Some(&good), "unchanged and not refreshed");
        assert_eq!(t.rejected().jump, 2);
        t.update(1.5, origin(), OWN, &report(1, 28.5, all()))
            .unwrap();
        assert_eq!(t.get(1).unwrap().reports, 3);
    }

    #[test]
    fn a_track_first_seen_close_is_a_threat_only_after_first_sight_confirm_s() {
        let s = settings(8);
        let mut t = TrafficTable::new(&s);
        // A single forged report 5 m away, repeated within the confirmation time.
        t.update(0.0, origin(), OWN, &report(9, 5.0, all()))
            .unwrap();
        t.update(0.5, origin(), OWN, &report(9, 4.5, all()))
            .unwrap();
        assert!(t.intruders(0.5, None).is_empty(), "held");
        assert_eq!(t.rejected().first_sight_close, 1);
        // Reported consistently for first_sight_confirm_s: believed.
        t.update(
            s.first_sight_confirm_s,
            origin(),
            OWN,
            &report(9, 4.0, all()),
        )
        .unwrap();
        assert_eq!(t.intruders(s.first_sight_confirm_s, None).len(), 1);
        // Before our own position is known every first sighting counts as close.
        t.update(0.0, origin(), None, &report(10, 500.0, all()))
            .unwrap();
        assert!(t.get(10).unwrap().first_seen_close);
    }

    #[test]
    fn a_flood_of_one_off_addresses_never_displaces_a_track_with_history() {
        let mut t = TrafficTable::new(&settings(8));
        t.update(0.0, origin(), OWN, &report(1, 40.0, all()))
            .unwrap();
        t.update(0.5, origin(), OWN, &report(1, 39.5, all()))
            .unwrap();
        // 1000 one-off addresses between 16 m and 2 km, most nearer than 39.5 m at first.
        for k in 0..1000u32 {
            let north_m = 16.0 + f64::from(k * 7919 % 1000) * 2.0;
            let _ = t.update(0.6, origin(), OWN, &report(0x10_0000 + k, north_m, all()));
            assert!(t.len() <= 8);
        }
        assert!(t.get(1).is_some(), "the real intruder stays");
        assert_eq!(t.one_off.len(), 7, "the index holds the one-off tracks");
        assert!(t.rejected().table_full > 900, "{:?}", t.rejected());
        // The seven flood slots hold the nearest of the flood.
        let flood_max_m = (0x10_0000..0x10_0000 + 1000)
            .filter_map(|i| t.get(i))
            .map(|f| f.y_m)
            .fold(0.0, f64::max);
        assert!(flood_max_m < 30.0, "{flood_max_m}");
        t.expire(10.0);
        assert!(t.is_empty() && t.one_off.is_empty(), "expired, index too");
    }

    #[test]
    fn a_full_table_of_tracks_with_history_gives_way_to_a_nearer_newcomer_only() {
        let mut t = TrafficTable::new(&settings(2));
        for (icao, north_m) in [(1, 100.0), (2, 50.0)] {
            for at_s in [0.0, 0.5] {
                t.update(at_s, origin(), OWN, &report(icao, north_m - at_s, all()))
                    .unwrap();
            }
        }
        assert_eq!(
            t.update(1.0, origin(), OWN, &report(3, 200.0, all())),
            Err(Rejected::TableFull)
        );
        t.update(1.0, origin(), OWN, &report(3, 20.0, all()))
            .unwrap();
        assert!(t.get(1).is_none() && t.get(2).is_some() && t.get(3).is_some());
    }
}
