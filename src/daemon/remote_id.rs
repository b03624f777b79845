//! Remote ID as a traffic source: what a Remote ID receiver (on the companion, or behind a
//! link) heard from other aircraft, as MAVLink carries it — OPEN_DRONE_ID_LOCATION and
//! OPEN_DRONE_ID_BASIC_ID (ASTM F3411 / ASD-STAN prEN 4709-002), the transmitter named by
//! `id_or_mac` — decoded and judged here, so that the traffic table takes it by the same
//! rules as ADS-B.
//!
//! It is a module of its own because the encodings are not ADSB_VEHICLE's: "unknown" is a
//! sentinel value, not a missing validity flag; altitudes are metres above other references;
//! the transmitter is a 20-byte id, not a 24-bit address. Field by field, as the common
//! dialect defines OPEN_DRONE_ID_LOCATION ([`location`]):
//!
//! | field | unit | unknown | refused when | used |
//! |---|---|---|---|---|
//! | `id_or_mac` | 20 bytes | all 0: not heard from another aircraft (our own Remote ID, on its way to our transmitter) | all 0 (`own_remote_id`) | the track key ([`key`]) |
//! | `latitude`, `longitude` | 1e-7° | both 0 | outside ±90° / ±180° | position |
//! | `direction` | cdeg, clockwise from true North | 36100 | ≥ 36000 but not 36100 | course, with the speed |
//! | `speed_horizontal` | cm/s | 25500 | above 25425 (the encoding's maximum) or `traffic.max_speed_mps` | speed, with the direction |
//! | `speed_vertical` | cm/s, up positive | 6300 | magnitude above 6200 or `traffic.max_speed_mps` | no |
//! | `altitude_geodetic` | m above the WGS84 ellipsoid | −1000 | not a number; outside −1000…31767.5 m (the encoding); outside `traffic.min_altitude_m`…`max_altitude_m` widened by [`GEOID_SEPARATION_MAX_M`] | no (below) |
//! | `altitude_barometric`, `height` | m | −1000 | not a number; outside −1000…31767.5 m | no |
//! | `timestamp` | s after the full UTC hour | 0xFFFF (65535) | not a number; outside 0…3600 | tells a new report from an echo |
//! | `status`, accuracies, `height_reference` | enums | — | a value outside the enum: the frame does not decode (the gate's `undecodable`) | no |
//!
//! The height is not used: `altitude_geodetic` is above the WGS84 ellipsoid, while ADS-B
//! altitudes and our reference point are above mean sea level; the two differ by the geoid
//! undulation, −106 to +85 m over the Earth (about +48 m in Zurich), more than the vertical
//! window. A Remote ID track has no height, so the vertical window never leaves it out
//! (without a height an intruder is taken to be at ours: the conservative choice). The
//! barometric altitude (a standard-atmosphere pressure altitude) and `height` (above the
//! other aircraft's take-off point or the ground under it) do not compare with ours either.
//!
//! OPEN_DRONE_ID_BASIC_ID ([`basic_id`]) names the aircraft of an `id_or_mac`: its UAS id
//! (serial number, CAA registration, UTM UUID or session id) and type; an aircraft may send
//! two (F3411-22a), one per id type. Only for people (logs, notices): no rule depends on it.

use mavlink::dialects::common::{
    MavOdidIdType, MavOdidUaType, OPEN_DRONE_ID_BASIC_ID_DATA, OPEN_DRONE_ID_LOCATION_DATA,
};

use super::config::Traffic as Settings;
use super::frames::LatLon;
use super::traffic::{Rejected, Report};

/// Remote ID track keys have this bit set; ICAO addresses (24 bits) never do, so the two
/// key spaces of the traffic table cannot meet.
pub const KEY_BIT: u32 = 0x8000_0000;

/// `direction` when unknown, cdeg.
pub const UNKNOWN_DIRECTION_CDEG: u16 = 36_100;
/// `speed_horizontal` when unknown, and the largest speed it can carry, cm/s.
pub const UNKNOWN_SPEED_HORIZONTAL_CMPS: u16 = 25_500;
pub const MAX_SPEED_HORIZONTAL_CMPS: u16 = 25_425;
/// `speed_vertical` when unknown, and the largest magnitude it can carry, cm/s.
pub const UNKNOWN_SPEED_VERTICAL_CMPS: i16 = 6_300;
pub const MAX_SPEED_VERTICAL_CMPS: i16 = 6_200;
/// Every altitude field when unknown, m.
pub const UNKNOWN_ALTITUDE_M: f32 = -1000.0;
/// The altitudes F3411 can encode (0.5 m steps from −1000 m in 16 bits), m.
pub const MAX_ALTITUDE_M: f32 = 31_767.5;
/// `timestamp` when unknown, s.
pub const UNKNOWN_TIMESTAMP_S: f32 = 65_535.0;
/// How far the WGS84 ellipsoid and mean sea level can be apart (the geoid undulation lies
/// within −106…+85 m), m: the AMSL altitude band, widened by this, bounds `altitude_geodetic`.
pub const GEOID_SEPARATION_MAX_M: f64 = 110.0;

/// The UAS ids one aircraft may send (F3411-22a: up to two Basic ID messages).
pub const MAX_UAS_IDS: usize = 2;

/// The track key of the transmitter `id_or_mac`: bit 31 set ([`KEY_BIT`]), the other 31
/// bits FNV-1a (32-bit) of the 20 bytes. Stable across runs and releases, so logs of
/// different flights name an aircraft alike. Two transmitters may share a key (about one
/// pair in 2³¹): the table keeps each track's `id_or_mac` and refuses the second one's
/// reports while the first is tracked (`key_collision`).
pub fn key(id_or_mac: &[u8; 20]) -> u32 {
    KEY_BIT | (fnv1a_32(id_or_mac) & !KEY_BIT)
}

/// The 32-bit FNV-1a hash.
fn fnv1a_32(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0x811c_9dc5, |h, b| {
        (h ^ u32::from(*b)).wrapping_mul(0x0100_0193)
    })
}

/// Whether a track key is a Remote ID key (else an ICAO address).
pub fn is_key(key: u32) -> bool {
    key & KEY_BIT != 0
}

/// An altitude field: `Ok(None)` when unknown, `Err` when no transmitter could have sent it.
fn altitude_m(value: f32) -> Result<Option<f64>, Rejected> {
    if value == UNKNOWN_ALTITUDE_M {
        return Ok(None);
    }
    if !value.is_finite() || !(UNKNOWN_ALTITUDE_M..=MAX_ALTITUDE_M).contains(&value) {
        return Err(Rejected::OutOfRange);
    }
    Ok(Some(f64::from(value)))
}

/// An OPEN_DRONE_ID_LOCATION as the table takes it, or why not (the table in the module
/// comment): the position, and the course and speed when both are known. The report is
/// refused whole when any field is out of its range, as an ADS-B report is.
pub fn location(l: &OPEN_DRONE_ID_LOCATION_DATA, settings: &Settings) -> Result<Report, Rejected> {
    if l.id_or_mac == [0; 20] {
        return Err(Rejected::OwnRemoteId);
    }
    if l.latitude == 0 && l.longitude == 0 {
        return Err(Rejected::NoValidCoordinates);
    }
    let at = LatLon::from_e7(l.latitude, l.longitude).ok_or(Rejected::OutOfRange)?;
    let max_cmps = settings.max_speed_mps * 100.0;
    let direction_known = l.direction != UNKNOWN_DIRECTION_CDEG;
    let speed_known = l.speed_horizontal != UNKNOWN_SPEED_HORIZONTAL_CMPS;
    let vertical_known = l.speed_vertical != UNKNOWN_SPEED_VERTICAL_CMPS;
    let geodetic_band_m = (settings.min_altitude_m - GEOID_SEPARATION_MAX_M)
        ..=(settings.max_altitude_m + GEOID_SEPARATION_MAX_M);
    let timestamp_known = l.timestamp != UNKNOWN_TIMESTAMP_S;
    let fine = (!direction_known || l.direction < 36_000)
        && (!speed_known
            || (l.speed_horizontal <= MAX_SPEED_HORIZONTAL_CMPS
                && f64::from(l.speed_horizontal) <= max_cmps))
        && (!vertical_known
            || (l.speed_vertical.unsigned_abs() <= MAX_SPEED_VERTICAL_CMPS.unsigned_abs()
                && f64::from(l.speed_vertical).abs() <= max_cmps))
        && altitude_m(l.altitude_geodetic)?.is_none_or(|a| geodetic_band_m.contains(&a))
        && altitude_m(l.altitude_barometric).is_ok()
        && altitude_m(l.height).is_ok()
        && (!timestamp_known || (0.0..=3600.0).contains(&l.timestamp));
    if !fine {
        return Err(Rejected::OutOfRange);
    }
    Ok(Report {
        key: key(&l.id_or_mac),
        id_or_mac: Some(l.id_or_mac),
        at,
        altitude_amsl_m: None,
        course: (direction_known && speed_known)
            .then(|| (l.direction, f64::from(l.speed_horizontal) / 100.0)),
        // Its altitude is not used (above the ellipsoid), so neither is its vertical rate.
        vertical_mps: None,
        // A hovering aircraft repeats its position; its timestamp still moves on.
        raw: (l.latitude, l.longitude, l.timestamp.to_bits() as i32),
    })
}

/// One UAS id of an aircraft.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UasId {
    pub id_type: MavOdidIdType,
    /// As sent: the id, then nulls.
    pub uas_id: [u8; 20],
}

impl UasId {
    /// For people: the text of a serial number or CAA registration, the bytes in hex for
    /// the binary ids (UTM UUID, session id).
    pub fn text(&self) -> String {
        let len = self.uas_id.iter().position(|b| *b == 0).unwrap_or(20);
        match self.id_type {
            MavOdidIdType::MAV_ODID_ID_TYPE_SERIAL_NUMBER
            | MavOdidIdType::MAV_ODID_ID_TYPE_CAA_REGISTRATION_ID => {
                String::from_utf8_lossy(&self.uas_id[..len]).into_owned()
            }
            _ => self.uas_id.iter().map(|b| format!("{b:02X}")).collect(),
        }
    }
}

/// What the Basic ID messages of one transmitter say about its aircraft.
#[derive(Clone, Debug, PartialEq)]
pub struct Identity {
    pub ua_type: MavOdidUaType,
    /// At most [`MAX_UAS_IDS`], one per id type, the latest first.
    pub ids: Vec<UasId>,
}

impl Identity {
    /// Takes in a Basic ID: it replaces the one of the same id type, else goes first (the
    /// oldest of another type goes when there are [`MAX_UAS_IDS`]).
    pub fn learn(&mut self, ua_type: MavOdidUaType, id: UasId) {
        self.ua_type = ua_type;
        self.ids.retain(|known| known.id_type != id.id_type);
        self.ids.insert(0, id);
        self.ids.truncate(MAX_UAS_IDS);
    }
}

/// An OPEN_DRONE_ID_BASIC_ID as (transmitter, aircraft type, UAS id), or why not: refused
/// when `id_or_mac` is all 0 (`own_remote_id`, as for the location), and when a serial
/// number or CAA registration is not printable ASCII followed by nulls only, or is empty
/// (`out_of_range`). The binary ids are not judged.
pub fn basic_id(
    b: &OPEN_DRONE_ID_BASIC_ID_DATA,
) -> Result<([u8; 20], MavOdidUaType, UasId), Rejected> {
    if b.id_or_mac == [0; 20] {
        return Err(Rejected::OwnRemoteId);
    }
    let text = matches!(
        b.id_type,
        MavOdidIdType::MAV_ODID_ID_TYPE_SERIAL_NUMBER
            | MavOdidIdType::MAV_ODID_ID_TYPE_CAA_REGISTRATION_ID
    );
    if text {
        let len = b.uas_id.iter().position(|c| *c == 0).unwrap_or(20);
        let (id, rest) = b.uas_id.split_at(len);
        let fine = !id.is_empty()
            && id.iter().all(|c| (0x20..=0x7E).contains(c))
            && rest.iter().all(|c| *c == 0);
        if !fine {
            return Err(Rejected::OutOfRange);
        }
    }
    Ok((
        b.id_or_mac,
        b.ua_type,
        UasId {
            id_type: b.id_type,
            uas_id: b.uas_id,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_have_bit_31_set_are_stable_and_spread() {
        // FNV-1a's published test vectors: the key must never change (logs name tracks by it).
        assert_eq!(fnv1a_32(b"a"), 0xE40C_292C);
        assert_eq!(fnv1a_32(b"foobar"), 0xBF9C_F968);
        let mac = |last: u8| {
            let mut m = [0u8; 20];
            m[..6].copy_from_slice(&[0x02, 0x58, 0, 0, 0, last]);
            m
        };
        assert_eq!(
            key(&mac(0)),
            0xFB41_CD3F,
            "the bench's first Remote ID intruder"
        );
        let keys: std::collections::BTreeSet<u32> = (0..=255).map(|b| key(&mac(b))).collect();
        assert_eq!(keys.len(), 256, "no collision among neighbouring MACs");
        assert!(keys.iter().all(|k| is_key(*k) && *k > 0x00FF_FFFF));
        assert!(!is_key(0x00FF_FFFF) && !is_key(0x4840D6));
    }

    #[test]
    fn uas_ids_read_as_text_or_hex_and_an_aircraft_keeps_one_per_type() {
        let mut serial = [0u8; 20];
        serial[..9].copy_from_slice(b"1596A1234");
        let s = UasId {
            id_type: MavOdidIdType::MAV_ODID_ID_TYPE_SERIAL_NUMBER,
            uas_id: serial,
        };
        assert_eq!(s.text(), "1596A1234");
        let session = UasId {
            id_type: MavOdidIdType::MAV_ODID_ID_TYPE_SPECIFIC_SESSION_ID,
            uas_id: [0xAB; 20],
        };
        assert_eq!(session.text().len(), 40);
        let mut identity = Identity {
            ua_type: MavOdidUaType::MAV_ODID_UA_TYPE_NONE,
            ids: vec![],
        };
        let multirotor = MavOdidUaType::MAV_ODID_UA_TYPE_HELICOPTER_OR_MULTIROTOR;
        identity.learn(multirotor, s);
        identity.learn(multirotor, session);
        identity.learn(multirotor, s);
        assert_eq!(identity.ids, vec![s, session]);
        let caa = UasId {
            id_type: MavOdidIdType::MAV_ODID_ID_TYPE_CAA_REGISTRATION_ID,
            uas_id: serial,
        };
        identity.learn(multirotor, caa);
        assert_eq!(identity.ids, vec![caa, s], "two at most, the oldest goes");
    }
}
