//! The whole system under an ADS-B flood, in real time: `px4-cas run` (as deployed), the
//! bench vehicle and the injector as processes on loopback (`bench::rig`), flying the
//! paper's opposite-flight encounter twice at once — quiet, and with 10 000 reports a
//! second from one-off ICAO addresses spread over 2 km around the vehicle, relayed by the
//! vehicle on the daemon's autopilot link with its 50 Hz telemetry, as PX4 relays traffic.
//!
//! The real intruder must still be avoided (no NMAC, destination reached) and the daemon's
//! peak resident memory stay bounded (VmHWM < 64 MiB, ten times what it uses). Figures
//! (peak RSS of both flights, decision-tick lateness p50/p99/max) are printed, not asserted:
//! the machine is shared. About 40 s of wall time on two busy cores, so not in the default
//! suite:
//!
//! `cargo test --release --test suite flood:: -- --ignored --nocapture`

use std::path::Path;
use std::time::Duration;

use px4_cas::bench::analysis::{analyze, Analysis};
use px4_cas::bench::rig::{Finished, Ports, Rig, RigSpec};
use px4_cas::encounter::params::ModelParams;
use px4_cas::sim::scenario::Scenario;

/// Flies the opposite encounter with `flood_per_s` extra reports a second.
fn fly(dir: &Path, flood_per_s: f64) -> (Finished, Analysis) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let spec = RigSpec {
        exe: env!("CARGO_BIN_EXE_px4-cas").into(),
        config: root.join("config/px4-cas.toml"),
        out_dir: dir.to_path_buf(),
        scenario: Scenario::Opposite,
        seed: 2026,
        ports: Ports::choose(None).unwrap(),
        phase_s: 0.3,
        vehicle_args: vec![],
        injector_args: vec!["--flood-per-s".into(), flood_per_s.to_string()],
        max_s: 75.0,
        recorder: None,
    };
    let mut rig = Rig::start(&spec).unwrap();
    rig.wait_vehicle(Duration::from_secs(90), &|| false);
    let finished = rig.finish();
    let text = std::fs::read_to_string(&finished.log).unwrap();
    // Judged by the configuration's own model: the shipped 3-D policy's NMAC is a cylinder
    // (it passes under or over the intruder, horizontally close).
    let config = px4_cas::daemon::DaemonConfig::load(&spec.config).unwrap();
    let params = ModelParams::load(&root.join(&config.policy.model)).unwrap();
    let analysis = analyze(&text, &params).unwrap();
    (finished, analysis)
}

#[test]
#[ignore]
fn the_real_intruder_is_avoided_under_a_flood_of_ten_thousand_addresses_a_second() {
    let _flying = crate::common::flight::one_flying_test_at_a_time();
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let (quiet, flooded) = std::thread::scope(|s| {
        let quiet = s.spawn(|| fly(dirs[0].path(), 0.0));
        let flooded = s.spawn(|| fly(dirs[1].path(), 10_000.0));
        (quiet.join().unwrap(), flooded.join().unwrap())
    });
    for (name, (finished, a)) in [("quiet", &quiet), ("flooded", &flooded)] {
        let late = a.tick_late.as_ref().unwrap();
        eprintln!(
            "{name}: minDis {:.2} m, NMAC {}, reached {}; daemon peak RSS {:.1} MiB; \
             {} messages received, {} ADS-B shed; ticks late p50 {:.1} ms, p99 {:.1} ms, \
             max {:.1} ms; refused {:?}",
            a.metrics.min_dis_m,
            a.metrics.nmac,
            a.reached,
            finished.daemon_peak_rss_kib.unwrap_or(0) as f64 / 1024.0,
            finished.daemon["received"],
            finished.daemon["traffic_shed"],
            late.p50_s * 1e3,
            late.p99_s * 1e3,
            late.max_s * 1e3,
            a.rejected
        );
        assert!(a.reached && !a.metrics.nmac, "{name}: {:?}", a.metrics);
        let hwm_kib = finished.daemon_peak_rss_kib.unwrap();
        assert!(hwm_kib < 64 * 1024, "{name}: VmHWM {hwm_kib} KiB");
    }
    let flood_reports = flooded.0.injector["flood_reports"].as_u64().unwrap();
    assert!(flood_reports > 250_000, "{flood_reports} flood reports");
    assert!(flooded.1.rejected.unwrap().table_full > 100_000);
}
