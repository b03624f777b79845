//! The traffic picture: ADSB_VEHICLE and Remote ID (OPEN_DRONE_ID_LOCATION, decoded and
//! judged in [`super::remote_id`]) reports turned into tracks in the paper frame, with every
//! implausible report rejected and counted by reason.
//!
//! An ADS-B report is used only for the fields its `ADSB_FLAGS_VALID_*` bits vouch for, not
//! at all without valid coordinates, and not at all when a field it vouches for is out of
//! the ranges of the common dialect's ADSB_VEHICLE ([`plausible`]); a Remote ID report
//! likewise for the fields that are not at their "unknown" value. Tracks are keyed by ICAO
//! address, or for Remote ID by a key derived from the transmitter's `id_or_mac` with bit 31
//! set ([`super::remote_id::key`]), which no 24-bit ICAO address has (the same report may
//! arrive twice: from the injector and echoed by PX4), and expire when stale.
//!
//! Plausibility, against spoofed and flooded traffic (docs/safety.md), the same for both
//! sources:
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
//! One aircraft heard by both ADS-B and Remote ID is one intruder ([`TrafficTable::merged`]):
//! each source keeps its own track, judged by its own reports only, and the picture leaves
//! the Remote ID or ADS-B duplicate out while the two agree. OPEN_DRONE_ID_BASIC_ID names
//! the aircraft of a transmitter ([`TrafficTable::update_basic_id`]), in a map as bounded as
//! the table.
//!
//! At decision time each threat is propagated to "now" with its reported velocity, so a
//! 2 Hz report rate does not blur the 1 Hz observation.

use std::collections::{BTreeMap, BTreeSet};

use mavlink::dialects::common::{
    AdsbFlags, ADSB_VEHICLE_DATA, OPEN_DRONE_ID_BASIC_ID_DATA, OPEN_DRONE_ID_LOCATION_DATA,
};

use super::config::Traffic as Settings;
use super::frames::{heading_from_course_cdeg, project, LatLon};
use super::remote_id::{self, Identity};
use super::vehicle::Geodetic;
use crate::cas::classifier::Intruder;

/// Which receiver heard a track.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// ADSB_VEHICLE; the key is the ICAO address.
    Adsb,
    /// OPEN_DRONE_ID_LOCATION; the key is [`remote_id::key`] of `id_or_mac`.
    RemoteId,
}

/// One intruder as last reported.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Track {
    /// The track's key: the ICAO address for ADS-B, [`remote_id::key`] (bit 31 set) for
    /// Remote ID.
    pub icao: u32,
    pub source: Source,
    /// Remote ID's transmitter id (None for ADS-B).
    pub id_or_mac: Option<[u8; 20]>,
    /// Position at the report, paper frame.
    pub x_m: f64,
    pub y_m: f64,
    /// Height above the reference point, if the altitude was valid (never for Remote ID:
    /// its altitude is above the WGS84 ellipsoid, see [`remote_id`]).
    pub up_m: Option<f64>,
    /// Velocity (east, north), if heading and speed were valid.
    pub velocity_mps: Option<(f64, f64)>,
    /// Vertical rate, up positive, if the report vouched for it (ADS-B only), m/s.
    pub vz_mps: Option<f64>,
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

/// A track's key for people: `ICAO 4840D6`, or `Remote ID 8A1B2C3D`.
pub fn track_name(key: u32) -> String {
    if remote_id::is_key(key) {
        format!("Remote ID {key:08X}")
    } else {
        format!("ICAO {key:06X}")
    }
}

/// Why a report was not taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// ADSB_FLAGS_VALID_COORDS is not set; Remote ID latitude and longitude both 0
    /// (unknown).
    NoValidCoordinates,
    /// A field is out of its range ([`plausible`], [`remote_id::location`],
    /// [`remote_id::basic_id`]).
    OutOfRange,
    /// No reference point for `stale_s` after it arrived, or too many waiting for one.
    NoOrigin,
    /// The track jumped faster than `max_speed_mps`.
    Jump,
    /// Table full and this one is farther than every track it could replace.
    TableFull,
    /// Remote ID with `id_or_mac` all 0: not heard from another aircraft (our own Remote
    /// ID on its way to our transmitter).
    OwnRemoteId,
    /// Remote ID from a transmitter whose key another transmitter's track (or held
    /// report) has.
    KeyCollision,
    /// A Basic ID from a new transmitter while the identity map is full of transmitters
    /// tracked with a history.
    IdentitiesFull,
}

/// Cumulative counts of what the table refused, by reason (the recorder's `rejected`), both
/// sources together.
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
    /// OPEN_DRONE_ID messages with `id_or_mac` all 0 ([`Rejected::OwnRemoteId`]): our own
    /// vehicle's Remote ID on its way to its transmitter (PX4 SITL sends LOCATION and SYSTEM
    /// at 1 Hz), not traffic; counted apart from what was refused. (Absent from logs
    /// written before Remote ID: 0.)
    #[serde(default)]
    pub own_remote_id: u64,
    #[serde(default)]
    pub key_collision: u64,
    #[serde(default)]
    pub identities_full: u64,
}

impl Rejections {
    fn count(&mut self, why: Rejected) {
        let counter = match why {
            Rejected::NoValidCoordinates => &mut self.no_coordinates,
            Rejected::OutOfRange => &mut self.out_of_range,
            Rejected::NoOrigin => &mut self.no_origin,
            Rejected::Jump => &mut self.jump,
            Rejected::TableFull => &mut self.table_full,
            Rejected::OwnRemoteId => &mut self.own_remote_id,
            Rejected::KeyCollision => &mut self.key_collision,
            Rejected::IdentitiesFull => &mut self.identities_full,
        };
        *counter += 1;
    }
}

/// One plausible report in the table's terms, whichever message brought it.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    pub key: u32,
    /// Remote ID's transmitter id (None for ADS-B).
    pub id_or_mac: Option<[u8; 20]>,
    pub at: LatLon,
    /// Altitude above mean sea level (the reference point's datum), m, when known.
    pub altitude_amsl_m: Option<f64>,
    /// Course over ground (cdeg clockwise from true North) and ground speed (m/s), when
    /// both are known.
    pub course: Option<(u16, f64)>,
    /// Vertical rate, up positive, m/s, when known.
    pub vertical_mps: Option<f64>,
    /// What tells an echo of the same report from a new one.
    pub raw: (i32, i32, i32),
}

impl Report {
    fn source(&self) -> Source {
        if self.id_or_mac.is_some() {
            Source::RemoteId
        } else {
            Source::Adsb
        }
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

/// An ADSB_VEHICLE as the table takes it: without valid coordinates or with a field out of
/// range ([`plausible`]) it is refused; only the fields its flags vouch for are used.
fn adsb(report: &ADSB_VEHICLE_DATA, settings: &Settings) -> Result<Report, Rejected> {
    let f = report.flags;
    if !f.contains(AdsbFlags::ADSB_FLAGS_VALID_COORDS) {
        return Err(Rejected::NoValidCoordinates);
    }
    let at = plausible(report, settings).ok_or(Rejected::OutOfRange)?;
    let moving = f.contains(AdsbFlags::ADSB_FLAGS_VALID_HEADING)
        && f.contains(AdsbFlags::ADSB_FLAGS_VALID_VELOCITY);
    Ok(Report {
        key: report.ICAO_address,
        id_or_mac: None,
        at,
        altitude_amsl_m: f
            .contains(AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE)
            .then(|| f64::from(report.altitude) / 1000.0),
        course: moving.then(|| (report.heading, f64::from(report.hor_velocity) / 100.0)),
        vertical_mps: f
            .contains(AdsbFlags::ADSB_FLAGS_VERTICAL_VELOCITY_VALID)
            .then(|| f64::from(report.ver_velocity) / 100.0),
        raw: (report.lat, report.lon, report.altitude),
    })
}

/// Tracks of the two sources closer than this (both propagated to now) may be one
/// aircraft, m: two GNSS receivers' errors (a few metres each at worst in the open) and
/// up to one report interval of latency, propagated; well under the 10 m sensor range, so
/// two aircraft this close are one threat to the classifier anyway.
pub const MERGE_DISTANCE_M: f64 = 5.0;
/// … whose velocities differ by at most this, m/s (both must be known; two GNSS receivers'
/// velocities agree within a few tenths, Remote ID's course is in whole degrees) …
pub const MERGE_SPEED_MPS: f64 = 1.0;
/// … and whose last reports came at most this far apart, s.
pub const MERGE_WINDOW_S: f64 = 1.0;
/// At most this many ADS-B tracks around a Remote ID track are tried as its partner: the
/// pairing stays O(n log n) in a flood stacked on one spot (which then stays unmerged:
/// duplicates are harmless, see [`TrafficTable::merged`]).
const MERGE_CANDIDATES: usize = 16;

/// The identities from OPEN_DRONE_ID_BASIC_ID: the latest per transmitter, and when it was
/// heard.
#[derive(Clone, Debug, Default)]
struct Identities {
    by_mac: BTreeMap<[u8; 20], (f64, Identity)>,
    /// The same, by when heard (bits of a non-negative f64 order as the number does): the
    /// eviction's order.
    by_heard: BTreeSet<(u64, [u8; 20])>,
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
    held: BTreeMap<u32, (f64, Report)>,
    identities: Identities,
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
            identities: Identities::default(),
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

    /// Transmitters whose Basic ID is known (at most `max_tracks`).
    pub fn identities(&self) -> usize {
        self.identities.by_mac.len()
    }

    /// What the Basic ID messages say about the aircraft of the Remote ID track `key`.
    pub fn identity(&self, key: u32) -> Option<&Identity> {
        let mac = self.tracks.get(&key)?.id_or_mac?;
        self.identities
            .by_mac
            .get(&mac)
            .map(|(_, identity)| identity)
    }

    /// Now that the reference point is known: takes the held reports in the order they
    /// arrived, each at its arrival time; one older than `stale_s` is refused (NoOrigin).
    pub fn take_held(&mut self, now_s: f64, origin: Geodetic, own: Option<(f64, f64)>) {
        let mut held: Vec<(f64, Report)> = std::mem::take(&mut self.held).into_values().collect();
        held.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (at_s, report) in held {
            if now_s - at_s > self.settings.stale_s {
                self.rejected.count(Rejected::NoOrigin);
            } else {
                let _ = self.enter(at_s, Some(origin), own, Ok(report));
            }
        }
    }

    /// Takes in one ADS-B report; `own` (paper frame) judges first sightings and evictions.
    /// Without a reference point (`origin` None) a plausible report is held instead.
    pub fn update(
        &mut self,
        now_s: f64,
        origin: Option<Geodetic>,
        own: Option<(f64, f64)>,
        report: &ADSB_VEHICLE_DATA,
    ) -> Result<(), Rejected> {
        let report = adsb(report, &self.settings);
        self.enter(now_s, origin, own, report)
    }

    /// Takes in one Remote ID location ([`remote_id::location`] judges it), by the same
    /// rules as [`TrafficTable::update`].
    pub fn update_remote_id(
        &mut self,
        now_s: f64,
        origin: Option<Geodetic>,
        own: Option<(f64, f64)>,
        location: &OPEN_DRONE_ID_LOCATION_DATA,
    ) -> Result<(), Rejected> {
        let report = remote_id::location(location, &self.settings);
        self.enter(now_s, origin, own, report)
    }

    /// Takes in one Remote ID Basic ID ([`remote_id::basic_id`] judges it): the identity of
    /// its transmitter's aircraft. The map holds at most `max_tracks` transmitters: a new
    /// one, when it is full, replaces the one heard longest ago that has no track with a
    /// history, else it is refused (`identities_full`) — a flood of Basic IDs from one-off
    /// transmitters only ever displaces its own kind. An identity goes when neither it nor
    /// its track was heard for `stale_s` ([`TrafficTable::expire`]).
    pub fn update_basic_id(
        &mut self,
        now_s: f64,
        basic_id: &OPEN_DRONE_ID_BASIC_ID_DATA,
    ) -> Result<(), Rejected> {
        let learnt = self.learn(now_s.max(0.0), basic_id);
        if let Err(why) = learnt {
            self.rejected.count(why);
        }
        learnt
    }

    fn learn(
        &mut self,
        now_s: f64,
        basic_id: &OPEN_DRONE_ID_BASIC_ID_DATA,
    ) -> Result<(), Rejected> {
        let (mac, ua_type, id) = remote_id::basic_id(basic_id)?;
        let known = self
            .identities
            .by_mac
            .get(&mac)
            .map(|(heard_s, _)| *heard_s);
        match known {
            Some(heard_s) => {
                self.identities.by_heard.remove(&(heard_s.to_bits(), mac));
            }
            None if self.identities.by_mac.len() >= self.settings.max_tracks => {
                let tracks = &self.tracks;
                let victim = self
                    .identities
                    .by_heard
                    .iter()
                    .find(|(_, mac)| !tracked_with_history(tracks, mac))
                    .copied()
                    .ok_or(Rejected::IdentitiesFull)?;
                self.identities.by_heard.remove(&victim);
                self.identities.by_mac.remove(&victim.1);
            }
            None => {}
        }
        let entry = self.identities.by_mac.entry(mac).or_insert((
            now_s,
            Identity {
                ua_type,
                ids: vec![],
            },
        ));
        entry.0 = now_s;
        entry.1.learn(ua_type, id);
        self.identities.by_heard.insert((now_s.to_bits(), mac));
        Ok(())
    }

    /// Judges and takes a report, counting a refusal by its reason.
    fn enter(
        &mut self,
        now_s: f64,
        origin: Option<Geodetic>,
        own: Option<(f64, f64)>,
        report: Result<Report, Rejected>,
    ) -> Result<(), Rejected> {
        let taken = report.and_then(|r| self.take(now_s, origin, own, r));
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
        report: Report,
    ) -> Result<(), Rejected> {
        let Some(origin) = origin else {
            match self.held.get(&report.key) {
                Some((_, waiting)) if waiting.id_or_mac != report.id_or_mac => {
                    return Err(Rejected::KeyCollision)
                }
                None if self.held.len() >= self.settings.max_tracks => {
                    return Err(Rejected::NoOrigin)
                }
                _ => {}
            }
            self.held.insert(report.key, (now_s, report));
            return Ok(());
        };
        if let Some(t) = self.tracks.get(&report.key) {
            if t.id_or_mac != report.id_or_mac {
                return Err(Rejected::KeyCollision);
            }
            if t.raw == report.raw && now_s - t.seen_s < 1.0 {
                return Ok(()); // the same report again (echoed by PX4)
            }
        }
        let (x_m, y_m) = project(origin.at, report.at);
        let up_m = report.altitude_amsl_m.map(|a| a - origin.alt_m);
        let velocity_mps = report.course.map(|(course_cdeg, speed_mps)| {
            let (s, c) = heading_from_course_cdeg(course_cdeg).sin_cos();
            (speed_mps * c, speed_mps * s)
        });
        let distance_m = own.map(|(ox, oy)| (x_m - ox).hypot(y_m - oy));
        let max_speed_mps = self.settings.max_speed_mps;
        if let Some(old) = self.tracks.get_mut(&report.key) {
            let dt_s = (now_s - old.seen_s).max(MIN_JUMP_INTERVAL_S);
            if (x_m - old.x_m).hypot(y_m - old.y_m) > max_speed_mps * dt_s {
                return Err(Rejected::Jump); // the last good state stays, unrefreshed
            }
            (old.x_m, old.y_m, old.up_m, old.velocity_mps) = (x_m, y_m, up_m, velocity_mps);
            old.vz_mps = report.vertical_mps;
            (old.seen_s, old.raw) = (now_s, report.raw);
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
            icao: report.key,
            source: report.source(),
            id_or_mac: report.id_or_mac,
            x_m,
            y_m,
            up_m,
            velocity_mps,
            vz_mps: report.vertical_mps,
            seen_s: now_s,
            first_seen_s: now_s,
            reports: 1,
            first_seen_close,
            first_seen_m: distance_m.unwrap_or(0.0),
            raw: report.raw,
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

    /// Drops the tracks not reported for `stale_s`, and the identities of transmitters
    /// neither heard nor tracked for as long.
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
        let tracks = &self.tracks;
        let by_heard = &mut self.identities.by_heard;
        self.identities.by_mac.retain(|mac, (heard_s, _)| {
            let keep = now_s - *heard_s <= stale_s
                || tracks
                    .get(&remote_id::key(mac))
                    .is_some_and(|t| t.id_or_mac == Some(*mac));
            if !keep {
                by_heard.remove(&(heard_s.to_bits(), *mac));
            }
            keep
        });
    }

    /// The confirmed intruders at `now_s` (propagated with their velocity), leaving out
    /// those more than the vertical window above or below `own_up_m` when both heights are
    /// known, and one of each pair of tracks that are one aircraft heard by both sources
    /// ([`TrafficTable::merged`]).
    pub fn intruders(&self, now_s: f64, own_up_m: Option<f64>) -> Vec<Intruder> {
        let seen = self.seen(now_s, own_up_m);
        let pairs = pairs(&seen);
        let hidden: BTreeSet<u32> = pairs.iter().map(|(_, hidden)| *hidden).collect();
        seen.into_iter()
            .map(|(i, _)| i)
            .filter(|i| !hidden.contains(&i.id))
            .collect()
    }

    /// The tracks that stand for one aircraft heard by both ADS-B and Remote ID at `now_s`,
    /// as (the key shown, the key left out of [`TrafficTable::intruders`]).
    ///
    /// The rule: a Remote ID track and an ADS-B track are one aircraft when both are
    /// confirmed threats inside the vertical window, their last reports came within
    /// [`MERGE_WINDOW_S`] of each other, their positions propagated to `now_s` agree within
    /// [`MERGE_DISTANCE_M`] and both velocities are known and agree within
    /// [`MERGE_SPEED_MPS`]. The track seen first stands for the aircraft (the ADS-B one when
    /// both were first seen at once), so the threat keeps the key it had; the other is left
    /// out of the picture for as long as they agree, and comes back the moment they do not.
    /// A Remote ID track pairs with at most one ADS-B track (the nearest that agrees).
    ///
    /// Why this rule and not the other obvious ones:
    /// - *Neither source's reports ever update the other's track.* Each track is judged by
    ///   its own reports only (jumps, first sight, history, expiry), so a forged Remote ID
    ///   stream cannot move, refresh or keep alive a real ADS-B track, nor the reverse. A
    ///   merged track fed by both would have to choose which report to believe every time
    ///   they disagree, and a spoofer feeding one side could pull it (or split it off,
    ///   leaving the real aircraft a fresh track without a history, not a threat).
    /// - *The merge only ever hides a track that has a confirmed twin within a few metres*
    ///   moving the same way: whichever is shown, the classifier sees a threat where the
    ///   aircraft is (to within [`MERGE_DISTANCE_M`], half the sensor range). A single
    ///   forged or unconfirmed report never hides anything.
    /// - *Not by identity* (a Basic ID `uas_id` equal to the ADS-B callsign or ICAO
    ///   address): the two are different numbering schemes (a serial number or
    ///   registration vs a 24-bit address and a flight callsign), rarely equal for a real
    ///   aircraft, and anyone can send any id, so an identity match would be both
    ///   unreliable and forgeable; where they do agree, so do the positions.
    /// - *When in doubt, not merged*: an unknown velocity, a stale twin, a crowd on one
    ///   spot. Two tracks of one aircraft cost a slot and may swap as the threat between
    ///   ticks, but they give the classifier the same observation, so a missed merge is
    ///   harmless where a wrong one could hide an aircraft.
    pub fn merged(&self, now_s: f64, own_up_m: Option<f64>) -> Vec<(u32, u32)> {
        pairs(&self.seen(now_s, own_up_m))
    }

    /// The confirmed tracks inside the vertical window, each as the intruder it is at
    /// `now_s`, in key order.
    fn seen(&self, now_s: f64, own_up_m: Option<f64>) -> Vec<(Intruder, &Track)> {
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
                // An unknown velocity is at rest: closing or opening is then own motion's.
                let vz = t.vz_mps.unwrap_or(0.0);
                let intruder = Intruder {
                    id: t.icao,
                    x_m: t.x_m + vx * dt_s,
                    y_m: t.y_m + vy * dt_s,
                    vx_mps: vx,
                    vy_mps: vy,
                    // Height above the reference point, as own's. An unknown altitude is
                    // ours: a 3-D policy then takes it for co-altitude traffic.
                    z_m: t.up_m.or(own_up_m).unwrap_or(0.0) + vz * dt_s,
                    vz_mps: vz,
                };
                (intruder, t)
            })
            .collect()
    }
}

/// Whether `mac`'s transmitter has a track with a history in `tracks`.
fn tracked_with_history(tracks: &BTreeMap<u32, Track>, mac: &[u8; 20]) -> bool {
    tracks
        .get(&remote_id::key(mac))
        .is_some_and(|t| t.id_or_mac == Some(*mac) && t.has_history())
}

/// Whether two seen tracks of different sources are one aircraft (the rule of
/// [`TrafficTable::merged`]).
fn same_aircraft(a: &(Intruder, &Track), b: &(Intruder, &Track)) -> bool {
    let ((ia, ta), (ib, tb)) = (a, b);
    let velocities_agree = match (ta.velocity_mps, tb.velocity_mps) {
        (Some((ax, ay)), Some((bx, by))) => (ax - bx).hypot(ay - by) <= MERGE_SPEED_MPS,
        _ => false,
    };
    ta.source != tb.source
        && (ta.seen_s - tb.seen_s).abs() <= MERGE_WINDOW_S
        && (ia.x_m - ib.x_m).hypot(ia.y_m - ib.y_m) <= MERGE_DISTANCE_M
        && velocities_agree
}

/// The (shown, left out) pairs among `seen` ([`TrafficTable::merged`]). The ADS-B tracks go
/// into a grid of [`MERGE_DISTANCE_M`] cells; each Remote ID track tries the ADS-B tracks of
/// its cell and the eight around it, at most [`MERGE_CANDIDATES`] of them.
fn pairs(seen: &[(Intruder, &Track)]) -> Vec<(u32, u32)> {
    let cell = |v: f64| (v / MERGE_DISTANCE_M).floor() as i64;
    let of = |source| {
        seen.iter()
            .enumerate()
            .filter(move |(_, (_, t))| t.source == source)
    };
    if of(Source::RemoteId).next().is_none() {
        return vec![]; // ADS-B only: nothing to pair, and no grid to build
    }
    let mut grid: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (k, (i, _)) in of(Source::Adsb) {
        grid.entry((cell(i.x_m), cell(i.y_m))).or_default().push(k);
    }
    if grid.is_empty() {
        return vec![];
    }
    let mut paired = vec![false; seen.len()];
    let mut pairs = vec![];
    for (r, (ri, rt)) in of(Source::RemoteId) {
        let (cx, cy) = (cell(ri.x_m), cell(ri.y_m));
        let distance = |a: usize| (seen[a].0.x_m - ri.x_m).hypot(seen[a].0.y_m - ri.y_m);
        let twin = (cx - 1..=cx + 1)
            .flat_map(|gx| (cy - 1..=cy + 1).map(move |gy| (gx, gy)))
            .filter_map(|c| grid.get(&c))
            .flatten()
            .copied()
            .take(MERGE_CANDIDATES)
            .filter(|&a| !paired[a] && same_aircraft(&seen[a], &seen[r]))
            .min_by(|&a, &b| distance(a).total_cmp(&distance(b)));
        let Some(a) = twin else { continue };
        paired[a] = true;
        let at = seen[a].1;
        let (shown, hidden) = if rt.first_seen_s < at.first_seen_s {
            (rt.icao, at.icao)
        } else {
            (at.icao, rt.icao)
        };
        pairs.push((shown, hidden));
    }
    pairs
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

    // ---- Remote ID ----

    use mavlink::dialects::common::{MavOdidIdType, MavOdidStatus, MavOdidUaType};

    /// Transmitter `n`'s id: a 6-byte MAC, nulls after it.
    fn mac(n: u32) -> [u8; 20] {
        let mut m = [0u8; 20];
        m[..2].copy_from_slice(&[0x02, 0x58]);
        m[2..6].copy_from_slice(&n.to_be_bytes());
        m
    }

    /// A Remote ID location `north_m` North of the origin, flying South at 1 m/s, every
    /// field known, `timestamp` `at_s` after the hour.
    fn location(n: u32, north_m: f64, at_s: f32) -> OPEN_DRONE_ID_LOCATION_DATA {
        OPEN_DRONE_ID_LOCATION_DATA {
            id_or_mac: mac(n),
            latitude: 473_977_446 + (north_m / M_PER_E7).round() as i32,
            longitude: 85_455_937,
            altitude_geodetic: 547.0,
            altitude_barometric: 505.0,
            height: 10.0,
            timestamp: at_s,
            direction: 18_000,
            speed_horizontal: 100,
            speed_vertical: 0,
            status: MavOdidStatus::MAV_ODID_STATUS_AIRBORNE,
            ..Default::default()
        }
    }

    fn basic_id(n: u32, serial: &[u8]) -> OPEN_DRONE_ID_BASIC_ID_DATA {
        let mut uas_id = [0u8; 20];
        uas_id[..serial.len()].copy_from_slice(serial);
        OPEN_DRONE_ID_BASIC_ID_DATA {
            id_or_mac: mac(n),
            id_type: MavOdidIdType::MAV_ODID_ID_TYPE_SERIAL_NUMBER,
            ua_type: MavOdidUaType::MAV_ODID_UA_TYPE_HELICOPTER_OR_MULTIROTOR,
            uas_id,
            ..Default::default()
        }
    }

    #[test]
    fn a_remote_id_track_follows_the_adsb_rules_in_its_own_key_space() {
        let mut t = TrafficTable::new(&settings(8));
        let key = remote_id::key(&mac(1));
        assert!(key > MAX_ICAO && remote_id::is_key(key));
        t.update_remote_id(10.0, origin(), OWN, &location(1, 20.0, 10.0))
            .unwrap();
        assert!(t.intruders(10.0, Some(10.0)).is_empty(), "no history yet");
        // An echo (same position, same timestamp) is not a second report.
        t.update_remote_id(10.2, origin(), OWN, &location(1, 20.0, 10.0))
            .unwrap();
        assert_eq!(t.get(key).unwrap().reports, 1);
        t.update_remote_id(10.5, origin(), OWN, &location(1, 19.5, 10.5))
            .unwrap();
        let i = t.intruders(11.5, Some(10.0));
        assert_eq!(i.len(), 1);
        assert_eq!(i[0].id, key);
        assert!((i[0].y_m - (19.5 - 1.0)).abs() < 0.01, "moves South: {i:?}");
        let track = t.get(key).unwrap();
        assert_eq!(
            (track.source, track.id_or_mac),
            (Source::RemoteId, Some(mac(1)))
        );
        assert_eq!(track.up_m, None, "the WGS84 altitude is not used");
        // Beside an ADS-B track whose ICAO address is the key's low 24 bits.
        t.update(10.5, origin(), OWN, &report(key & MAX_ICAO, 50.0, all()))
            .unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.get(key & MAX_ICAO).unwrap().source, Source::Adsb);
        assert_eq!(track_name(key & MAX_ICAO).len(), "ICAO 123456".len());
        assert!(
            track_name(key).starts_with("Remote ID 8") || track_name(key).starts_with("Remote ID ")
        );
        // The jump rule: 1 km in 0.5 s is refused, the track keeps its state.
        let good = t.get(key).unwrap().clone();
        assert_eq!(
            t.update_remote_id(11.0, origin(), OWN, &location(1, 1_019.5, 11.0)),
            Err(Rejected::Jump)
        );
        assert_eq!(t.get(key), Some(&good));
        t.expire(13.6);
        assert!(t.is_empty());
        assert_eq!(t.rejected().jump, 1);
    }

    #[test]
    fn remote_id_fields_out_of_range_are_rejected_and_counted_never_a_panic() {
        let mut t = TrafficTable::new(&settings(8));
        type Spoil = fn(&mut OPEN_DRONE_ID_LOCATION_DATA);
        let spoiled: [(&str, Spoil); 21] = [
            ("latitude 91°", |l| l.latitude = 910_000_000),
            ("latitude −91°", |l| l.latitude = -910_000_000),
            ("longitude 181°", |l| l.longitude = 1_810_000_000),
            ("PX4's INT32_MAX", |l| l.latitude = i32::MAX),
            ("direction 360.00°", |l| l.direction = 36_000),
            ("direction 400°", |l| l.direction = 40_000),
            ("direction 361.01°", |l| l.direction = 36_101),
            ("speed above max_speed_mps", |l| l.speed_horizontal = 10_001),
            ("speed above the encoding", |l| l.speed_horizontal = 25_426),
            ("speed u16::MAX", |l| l.speed_horizontal = u16::MAX),
            ("climbing at 62.01 m/s", |l| l.speed_vertical = 6_201),
            ("sinking at 62.01 m/s", |l| l.speed_vertical = -6_201),
            ("i16::MIN vertical", |l| l.speed_vertical = i16::MIN),
            ("geodetic NaN", |l| l.altitude_geodetic = f32::NAN),
            ("geodetic +∞", |l| l.altitude_geodetic = f32::INFINITY),
            ("geodetic below the encoding", |l| {
                l.altitude_geodetic = -1_000.5
            }),
            ("geodetic above the band", |l| {
                l.altitude_geodetic = 20_200.0
            }),
            ("barometric NaN", |l| l.altitude_barometric = f32::NAN),
            ("height above the encoding", |l| l.height = 32_000.0),
            ("timestamp after the hour", |l| l.timestamp = 3_600.5),
            ("timestamp NaN", |l| l.timestamp = f32::NAN),
        ];
        for (what, spoil) in spoiled {
            let mut l = location(2, 20.0, 0.0);
            spoil(&mut l);
            assert_eq!(
                t.update_remote_id(0.0, origin(), OWN, &l),
                Err(Rejected::OutOfRange),
                "{what}"
            );
        }
        // Unknown position; our own Remote ID (no transmitter id) on its way out.
        let mut unknown = location(2, 0.0, 0.0);
        (unknown.latitude, unknown.longitude) = (0, 0);
        assert_eq!(
            t.update_remote_id(0.0, origin(), OWN, &unknown),
            Err(Rejected::NoValidCoordinates)
        );
        let mut ours = location(2, 20.0, 0.0);
        ours.id_or_mac = [0; 20];
        assert_eq!(
            t.update_remote_id(0.0, origin(), OWN, &ours),
            Err(Rejected::OwnRemoteId)
        );
        let counts = t.rejected();
        assert_eq!(
            (
                counts.out_of_range,
                counts.no_coordinates,
                counts.own_remote_id
            ),
            (21, 1, 1)
        );
        assert!(t.is_empty());
        // On the equator or the prime meridian is a place, not "unknown".
        let mut equator = location(3, 0.0, 0.0);
        equator.latitude = 0;
        t.update_remote_id(0.0, origin(), None, &equator).unwrap();
        // Every field at its edge is plausible.
        let mut edge = location(4, 20.0, 3_600.0);
        (edge.direction, edge.speed_horizontal, edge.speed_vertical) = (35_999, 10_000, -6_200);
        (
            edge.altitude_geodetic,
            edge.altitude_barometric,
            edge.height,
        ) = (-610.0, 31_767.5, -999.5);
        t.update_remote_id(0.0, origin(), OWN, &edge).unwrap();
    }

    #[test]
    fn remote_id_unknown_fields_are_not_used_and_not_judged() {
        let mut t = TrafficTable::new(&settings(8));
        let mut l = location(5, 20.0, 65_535.0);
        (l.altitude_geodetic, l.altitude_barometric, l.height) = (-1000.0, -1000.0, -1000.0);
        l.speed_vertical = 6_300;
        l.direction = 36_100;
        t.update_remote_id(0.0, origin(), OWN, &l).unwrap();
        let key = remote_id::key(&mac(5));
        assert_eq!(t.get(key).unwrap().velocity_mps, None, "direction unknown");
        // Speed unknown, direction known: no velocity either.
        let mut l = location(6, 30.0, 1.0);
        l.speed_horizontal = 25_500;
        t.update_remote_id(0.0, origin(), OWN, &l).unwrap();
        assert_eq!(t.get(remote_id::key(&mac(6))).unwrap().velocity_mps, None);
        assert_eq!(t.rejected(), Rejections::default());
        // Without a timestamp, a repeated position within 1 s is an echo, as for ADS-B.
        let mut l = location(7, 40.0, 65_535.0);
        t.update_remote_id(0.0, origin(), OWN, &l).unwrap();
        t.update_remote_id(0.5, origin(), OWN, &l).unwrap();
        assert_eq!(t.get(remote_id::key(&mac(7))).unwrap().reports, 1);
        // With one, a hovering aircraft's reports are new reports.
        l.timestamp = 0.5;
        t.update_remote_id(0.5, origin(), OWN, &l).unwrap();
        assert_eq!(t.get(remote_id::key(&mac(7))).unwrap().reports, 2);
    }

    #[test]
    fn remote_id_waits_for_the_origin_and_is_held_when_first_seen_close() {
        let s = settings(8);
        let mut t = TrafficTable::new(&s);
        t.update_remote_id(0.0, None, OWN, &location(8, 30.0, 0.0))
            .unwrap();
        t.update_remote_id(0.5, None, OWN, &location(8, 29.5, 0.5))
            .unwrap();
        assert_eq!((t.held(), t.len()), (1, 0), "the latest per transmitter");
        t.take_held(0.6, origin().unwrap(), OWN);
        let key = remote_id::key(&mac(8));
        assert_eq!(t.get(key).unwrap().seen_s, 0.5);
        // First seen 5 m away: a threat only after first_sight_confirm_s.
        t.update_remote_id(1.0, origin(), OWN, &location(9, 5.0, 1.0))
            .unwrap();
        t.update_remote_id(1.5, origin(), OWN, &location(9, 4.5, 1.5))
            .unwrap();
        let close = remote_id::key(&mac(9));
        assert!(t.intruders(1.5, None).iter().all(|i| i.id != close));
        t.update_remote_id(2.0, origin(), OWN, &location(9, 4.0, 2.0))
            .unwrap();
        assert!(t.intruders(2.0, None).iter().any(|i| i.id == close));
        assert_eq!(t.rejected().first_sight_close, 1);
    }

    /// Two transmitter ids with the same key, found by search among pseudo-random 6-byte
    /// MACs (a 31-bit key: a pair among some 10⁵ ids).
    fn colliding_macs() -> ([u8; 20], [u8; 20]) {
        let random_mac = |n: u64| {
            // splitmix64
            let mut z = n.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            let mut m = [0u8; 20];
            m[..6].copy_from_slice(&z.to_be_bytes()[..6]);
            m
        };
        let mut seen = std::collections::HashMap::new();
        for n in 0..2_000_000u64 {
            let m = random_mac(n);
            if let Some(first) = seen.insert(remote_id::key(&m), m) {
                return (first, m);
            }
        }
        panic!("no collision among 2·10⁶ ids");
    }

    #[test]
    fn a_second_transmitter_on_a_taken_key_is_refused_as_a_key_collision() {
        let (a, b) = colliding_macs();
        assert_ne!(a, b);
        let mut t = TrafficTable::new(&settings(8));
        let with = |id_or_mac, north_m| OPEN_DRONE_ID_LOCATION_DATA {
            id_or_mac,
            ..location(0, north_m, 0.0)
        };
        t.update_remote_id(0.0, None, OWN, &with(a, 30.0)).unwrap();
        assert_eq!(
            t.update_remote_id(0.1, None, OWN, &with(b, 40.0)),
            Err(Rejected::KeyCollision),
            "held"
        );
        t.take_held(0.2, origin().unwrap(), OWN);
        assert_eq!(
            t.update_remote_id(0.3, origin(), OWN, &with(b, 40.0)),
            Err(Rejected::KeyCollision),
            "tracked"
        );
        let track = t.get(remote_id::key(&a)).unwrap();
        assert_eq!((track.id_or_mac, track.reports), (Some(a), 1));
        assert_eq!(t.rejected().key_collision, 2);
    }

    #[test]
    fn basic_ids_name_the_tracked_aircraft_and_bad_ones_are_refused() {
        let mut t = TrafficTable::new(&settings(8));
        t.update_basic_id(0.0, &basic_id(1, b"1596A1234")).unwrap();
        t.update_remote_id(0.0, origin(), OWN, &location(1, 30.0, 0.0))
            .unwrap();
        let identity = t.identity(remote_id::key(&mac(1))).unwrap();
        assert_eq!(identity.ids[0].text(), "1596A1234");
        assert_eq!(
            identity.ua_type,
            MavOdidUaType::MAV_ODID_UA_TYPE_HELICOPTER_OR_MULTIROTOR
        );
        let mut ours = basic_id(2, b"X");
        ours.id_or_mac = [0; 20];
        assert_eq!(t.update_basic_id(0.0, &ours), Err(Rejected::OwnRemoteId));
        for bad in [&b""[..], b"CTRL\x07", b"NON\xffASCII"] {
            assert_eq!(
                t.update_basic_id(0.0, &basic_id(3, bad)),
                Err(Rejected::OutOfRange),
                "{bad:?}"
            );
        }
        let mut trailing = basic_id(3, b"AB");
        trailing.uas_id[5] = b'C';
        assert_eq!(t.update_basic_id(0.0, &trailing), Err(Rejected::OutOfRange));
        // Binary ids are not judged.
        let mut session = basic_id(4, &[0xFF; 20]);
        session.id_type = MavOdidIdType::MAV_ODID_ID_TYPE_SPECIFIC_SESSION_ID;
        t.update_basic_id(0.0, &session).unwrap();
        assert_eq!(t.rejected().out_of_range, 4);
        assert_eq!(t.rejected().own_remote_id, 1);
        assert_eq!(t.identities(), 2);
        // An identity goes when neither it nor its track was heard for stale_s.
        t.expire(3.5);
        assert_eq!(t.identities(), 0);
    }

    #[test]
    fn the_identity_map_is_bounded_and_a_flood_never_displaces_a_tracked_transmitter() {
        let mut t = TrafficTable::new(&settings(8));
        // The real aircraft: its Basic ID, then two location reports (a history).
        t.update_basic_id(0.0, &basic_id(1, b"REAL")).unwrap();
        t.update_remote_id(0.0, origin(), OWN, &location(1, 40.0, 0.0))
            .unwrap();
        t.update_remote_id(0.5, origin(), OWN, &location(1, 39.5, 0.5))
            .unwrap();
        // 10 000 Basic IDs from new transmitters, after it.
        for n in 0..10_000 {
            let _ = t.update_basic_id(1.0 + f64::from(n) * 1e-4, &basic_id(1_000 + n, b"FLOOD"));
            assert!(t.identities() <= 8);
        }
        assert_eq!(t.identities(), 8);
        let real = t.identity(remote_id::key(&mac(1))).unwrap();
        assert_eq!(real.ids[0].text(), "REAL", "kept");
        assert_eq!(
            t.rejected().identities_full,
            0,
            "the flood displaced itself"
        );
        // A table of transmitters all tracked with a history refuses a new one.
        let mut t = TrafficTable::new(&settings(2));
        for n in 1..=2 {
            t.update_basic_id(0.0, &basic_id(n, b"TRACKED")).unwrap();
            for (at_s, north_m) in [(0.0, 40.0), (0.5, 39.5)] {
                let l = location(n, north_m + f64::from(n) * 10.0, at_s as f32);
                t.update_remote_id(at_s, origin(), OWN, &l).unwrap();
            }
        }
        assert_eq!(
            t.update_basic_id(1.0, &basic_id(3, b"NEW")),
            Err(Rejected::IdentitiesFull)
        );
        assert_eq!(t.rejected().identities_full, 1);
    }

    /// ADS-B and Remote ID of one aircraft flying South at 1 m/s, `north_m` from the
    /// origin, the Remote ID `offset_m` East of the ADS-B position.
    fn both(t: &mut TrafficTable, at_s: f64, north_m: f64, offset_m: f64, adsb_first: bool) {
        let mut l = location(1, north_m, at_s as f32);
        l.longitude += (offset_m / (M_PER_E7 * 47.3977446_f64.to_radians().cos())).round() as i32;
        let r = report(0x4840D6, north_m, all());
        if adsb_first {
            t.update(at_s, origin(), OWN, &r).unwrap();
            t.update_remote_id(at_s + 0.1, origin(), OWN, &l).unwrap();
        } else {
            t.update_remote_id(at_s, origin(), OWN, &l).unwrap();
            t.update(at_s + 0.1, origin(), OWN, &r).unwrap();
        }
    }

    #[test]
    fn one_aircraft_heard_by_both_is_one_intruder_whichever_was_heard_first() {
        let rid = remote_id::key(&mac(1));
        for adsb_first in [true, false] {
            let mut t = TrafficTable::new(&settings(8));
            both(&mut t, 0.0, 40.0, 1.0, adsb_first);
            both(&mut t, 0.5, 39.5, 1.0, adsb_first);
            assert_eq!(t.len(), 2, "each source keeps its own track");
            let shown = if adsb_first { 0x4840D6 } else { rid };
            let hidden = if adsb_first { rid } else { 0x4840D6 };
            assert_eq!(t.merged(0.7, Some(10.0)), vec![(shown, hidden)]);
            let i = t.intruders(0.7, Some(10.0));
            assert_eq!(i.iter().map(|i| i.id).collect::<Vec<_>>(), vec![shown]);
            // The one seen first keeps standing for it, report after report.
            both(&mut t, 1.0, 39.0, 1.0, !adsb_first);
            assert_eq!(t.merged(1.2, Some(10.0)), vec![(shown, hidden)]);
        }
    }

    #[test]
    fn tracks_that_disagree_are_two_intruders() {
        let rid = remote_id::key(&mac(1));
        let two = |t: &TrafficTable, now_s| {
            let ids: Vec<u32> = t
                .intruders(now_s, Some(10.0))
                .iter()
                .map(|i| i.id)
                .collect();
            ids == vec![0x4840D6, rid] && t.merged(now_s, Some(10.0)).is_empty()
        };
        // 8 m apart.
        let mut t = TrafficTable::new(&settings(8));
        both(&mut t, 0.0, 40.0, 8.0, true);
        both(&mut t, 0.5, 39.5, 8.0, true);
        assert!(two(&t, 0.7));
        // Together, then apart: they come apart in the picture at once.
        let mut t = TrafficTable::new(&settings(8));
        both(&mut t, 0.0, 40.0, 1.0, true);
        both(&mut t, 0.5, 39.5, 1.0, true);
        assert!(!two(&t, 0.7));
        both(&mut t, 1.0, 39.0, 6.0, true);
        assert!(two(&t, 1.2));
        // Same place, opposite ways (the Remote ID one flying North).
        let mut t = TrafficTable::new(&settings(8));
        for (at_s, north_m) in [(0.0, 40.0), (0.5, 39.5)] {
            t.update(at_s, origin(), OWN, &report(0x4840D6, north_m, all()))
                .unwrap();
            let mut l = location(1, north_m, at_s as f32);
            l.direction = 0;
            t.update_remote_id(at_s, origin(), OWN, &l).unwrap();
        }
        assert!(two(&t, 0.5));
        // Reported more than 1 s apart: the ADS-B track last heard at 0.5 s, the Remote ID
        // one at 1.6 s where the ADS-B one is propagated to.
        let mut t = TrafficTable::new(&settings(8));
        both(&mut t, 0.0, 40.0, 0.0, true);
        both(&mut t, 0.4, 39.6, 0.0, true);
        t.update_remote_id(1.6, origin(), OWN, &location(1, 38.4, 1.6))
            .unwrap();
        assert!(two(&t, 1.6));
        // No velocity on one side: not merged.
        let mut t = TrafficTable::new(&settings(8));
        for (at_s, north_m) in [(0.0, 40.0), (0.5, 39.5)] {
            t.update(at_s, origin(), OWN, &report(0x4840D6, north_m, all()))
                .unwrap();
            let mut l = location(1, north_m, at_s as f32);
            l.direction = remote_id::UNKNOWN_DIRECTION_CDEG;
            t.update_remote_id(at_s, origin(), OWN, &l).unwrap();
        }
        assert!(two(&t, 0.5));
    }

    #[test]
    fn a_single_forged_report_on_a_remote_id_track_hides_nothing() {
        let rid = remote_id::key(&mac(1));
        let mut t = TrafficTable::new(&settings(8));
        for (at_s, north_m) in [(0.0, 40.0), (0.5, 39.5)] {
            t.update_remote_id(at_s, origin(), OWN, &location(1, north_m, at_s as f32))
                .unwrap();
        }
        // One ADS-B report right on it: unconfirmed, so it neither shows nor hides.
        t.update(0.6, origin(), OWN, &report(0x123456, 39.4, all()))
            .unwrap();
        let ids: Vec<u32> = t.intruders(0.6, None).iter().map(|i| i.id).collect();
        assert_eq!(ids, vec![rid]);
        assert!(t.merged(0.6, None).is_empty());
    }

    #[test]
    fn an_adsb_track_outside_the_vertical_window_does_not_hide_a_remote_id_one() {
        let rid = remote_id::key(&mac(1));
        let mut t = TrafficTable::new(&settings(8));
        for (at_s, north_m) in [(0.0, 40.0), (0.5, 39.5)] {
            let mut r = report(0x4840D6, north_m, all());
            r.altitude = 600_000; // 111 m above the origin
            t.update(at_s, origin(), OWN, &r).unwrap();
            t.update_remote_id(at_s, origin(), OWN, &location(1, north_m, at_s as f32))
                .unwrap();
        }
        let ids: Vec<u32> = t.intruders(0.5, Some(10.0)).iter().map(|i| i.id).collect();
        assert_eq!(ids, vec![rid]);
    }
}
