//! Remote ID traffic under a flood, through the traffic table's public API only (the
//! daemon's state machine hands OPEN_DRONE_ID_LOCATION and OPEN_DRONE_ID_BASIC_ID to it as
//! it hands ADSB_VEHICLE to `update`).
//!
//! The counterpart of `tests/suite/daemon_core.rs`'s
//! `a_flood_of_ten_thousand_addresses_a_second_changes_nothing`: 10 000 Remote ID locations
//! a second, each from a new transmitter, spread over 2 km around us, and as many Basic IDs
//! from yet other new transmitters, for 30 s, while a real Remote ID intruder (and in the
//! second test the same aircraft heard by ADS-B too) closes in. The table and the identity
//! map stay within `traffic.max_tracks`, nothing of the flood becomes a threat, and the
//! picture at every decision tick is the one without the flood.

use px4_cas::bench::flood::Flood;
use px4_cas::bench::injector::{
    adsb_report, remote_id_basic_id, remote_id_location, remote_id_mac,
};
use px4_cas::cas::classifier::Intruder;
use px4_cas::daemon::config::Traffic;
use px4_cas::daemon::frames::{reproject, LatLon};
use px4_cas::daemon::remote_id;
use px4_cas::daemon::traffic::TrafficTable;
use px4_cas::daemon::vehicle::Geodetic;

const ORIGIN: Geodetic = Geodetic {
    at: LatLon {
        lat_deg: 47.397_744_6,
        lon_deg: 8.545_593_7,
    },
    alt_m: 489.0,
};
const ALT_MM: i32 = 499_000;
/// The simulation's step, s (the shell polls at 50 Hz; reports arrive in between).
const DT_S: f64 = 0.01;

/// Flies us North at 1 m/s from the origin and an intruder from 30 m North, 1 m East,
/// South at 1 m/s, for 30 s, reported at 2 Hz as Remote ID (and as ADS-B with `adsb_too`),
/// under `flood`; returns the picture at each 1 s tick and the table at the end.
fn fly(mut flood: Option<Flood>, adsb_too: bool) -> (Vec<Vec<Intruder>>, TrafficTable) {
    let settings = Traffic::default();
    let mut table = TrafficTable::new(&settings);
    let mut ticks = vec![];
    let mut basic_ids_sent = 0u32;
    let mut k = 0u64;
    loop {
        let t_s = k as f64 * DT_S;
        if t_s > 30.0 {
            break;
        }
        let own = (0.0, t_s);
        let own_at = reproject(ORIGIN.at, own.0, own.1);
        if let Some(flood) = flood.as_mut() {
            let mut locations = vec![];
            flood.due_remote_id(t_s, own_at, ALT_MM, &mut locations);
            for l in &locations {
                let _ = table.update_remote_id(t_s, Some(ORIGIN), Some(own), l);
            }
            // As many Basic IDs, each from another new transmitter.
            for _ in 0..locations.len() {
                let mac = remote_id_mac(0x4000_0000 + basic_ids_sent);
                let _ = table.update_basic_id(t_s, &remote_id_basic_id(mac, "FLOOD"));
                basic_ids_sent += 1;
            }
        }
        if k.is_multiple_of(100) {
            table
                .update_basic_id(t_s, &remote_id_basic_id(remote_id_mac(0), "PX4C9BENCH0001"))
                .unwrap();
        }
        if k.is_multiple_of(50) {
            let at = reproject(ORIGIN.at, 1.0, 30.0 - t_s).to_e7();
            let l = remote_id_location(remote_id_mac(0), at, 499.0, 18_000, 1.0, t_s as f32);
            table
                .update_remote_id(t_s, Some(ORIGIN), Some(own), &l)
                .unwrap();
            if adsb_too {
                let r = adsb_report(0x4840D6, at, ALT_MM, 18_000, 1.0);
                table
                    .update(t_s + 0.005, Some(ORIGIN), Some(own), &r)
                    .unwrap();
            }
        }
        if k.is_multiple_of(100) {
            table.expire(t_s);
            ticks.push(table.intruders(t_s, Some(10.0)));
        }
        assert!(table.len() <= settings.max_tracks, "t = {t_s}");
        assert!(table.identities() <= settings.max_tracks, "t = {t_s}");
        k += 1;
    }
    (ticks, table)
}

#[test]
fn a_flood_of_ten_thousand_remote_id_transmitters_a_second_changes_nothing() {
    let (quiet, _) = fly(None, false);
    let (flooded, table) = fly(Some(Flood::new(10_000.0, 2_000.0, 1)), false);
    let real = remote_id::key(&remote_id_mac(0));
    assert_eq!(flooded, quiet, "the same picture at every tick");
    assert!(flooded[1..].iter().all(|i| i.len() == 1 && i[0].id == real));
    let rejected = table.rejected();
    assert!(rejected.table_full > 250_000, "{rejected:?}");
    assert_eq!(
        rejected.identities_full, 0,
        "the Basic ID flood displaced itself"
    );
    let identity = table
        .identity(real)
        .expect("the real aircraft's identity kept");
    assert_eq!(identity.ids[0].text(), "PX4C9BENCH0001");
}

#[test]
fn one_aircraft_heard_by_both_amid_the_flood_is_one_intruder() {
    let (quiet, _) = fly(None, true);
    let (flooded, table) = fly(Some(Flood::new(10_000.0, 2_000.0, 2)), true);
    assert_eq!(flooded, quiet);
    let real = remote_id::key(&remote_id_mac(0));
    // The Remote ID track was heard first (5 ms before the ADS-B one): it stands for both.
    assert!(flooded[1..].iter().all(|i| i.len() == 1 && i[0].id == real));
    assert_eq!(table.merged(30.0, Some(10.0)), vec![(real, 0x4840D6)]);
    assert!(
        table.get(0x4840D6).is_some(),
        "the ADS-B track is kept, left out"
    );
}
