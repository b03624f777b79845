//! `px4-cas run` as a process, over real UDP sockets on 127.0.0.1, against a scripted
//! MAVLink peer playing PX4 (a test-side loop using the mavlink crate's codec on a plain
//! socket, so every wait is bounded by a read timeout and a deadline).
//!
//! The peer talks first, as PX4 does on its onboard link; the daemon must answer on the
//! same socket with its HEARTBEAT, see the intruder, stream setpoints, take OFFBOARD, and on
//! SIGTERM, the intruder still near, finish the avoidance, hand back to AUTO.MISSION and
//! exit 0 with its recorder flushed. Two more
//! runs check the links' gate from outside: a `require` link counting unsigned, forged and
//! replayed frames exactly, and senders not trusted for telemetry or commands ignored.

use std::io::Read as _;
use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion};
use px4_cas::bench::injector::adsb_report;
use px4_cas::daemon::signing::{self, timestamp_10us, Check, Key, Signer, Verifier};

const LAT0_DEG: f64 = 47.3977446;
const LON0_DEG: f64 = 8.5455937;
const R_M: f64 = 6_371_000.0;

/// Kills and reaps the daemon if the test fails half-way.
struct Reaped(Option<Child>);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn geodetic(north_m: f64, east_m: f64) -> (i32, i32) {
    let lat = LAT0_DEG + (north_m / R_M).to_degrees();
    let lon = LON0_DEG + (east_m / (R_M * LAT0_DEG.to_radians().cos())).to_degrees();
    ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
}

struct Peer {
    socket: UdpSocket,
    mode: (u8, u8),
    north_m: f64,
    east_m: f64,
    yaw_rad: f32,
    setpoint: Option<(Instant, f32, f32, f32)>,
    setpoints: usize,
    received: Vec<(MavHeader, MavMessage)>,
}

/// The wall time since the Unix epoch (signatures count from it).
fn wall_time() -> Duration {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
}

/// `message` from `system_id`/`component_id` as a MAVLink 2 frame's bytes, signed by
/// `signer` at the wall time if there is one.
fn frame(
    system_id: u8,
    component_id: u8,
    message: &MavMessage,
    signer: Option<&mut Signer>,
) -> Vec<u8> {
    let header = MavHeader {
        system_id: system_id.into(),
        component_id,
        sequence: 0,
    };
    let signer = signer.map(|s| (s, timestamp_10us(wall_time())));
    signing::frame(header, message, signer).raw_bytes().to_vec()
}

impl Peer {
    fn send(&self, message: &MavMessage) {
        // Refused until the daemon has bound its port: PX4 keeps sending too.
        let _ = self.socket.send(&frame(1, 1, message, None));
    }

    fn heartbeat(&self) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: (u32::from(self.mode.1) << 24) | (u32::from(self.mode.0) << 16),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// Reads what the daemon sent (up to the socket's 5 ms timeout) and answers as PX4.
    fn receive(&mut self) {
        let mut buf = [0u8; 2048];
        let Ok(n) = self.socket.recv(&mut buf) else {
            return;
        };
        let mut reader = MavlinkReader::new(&buf[..n]);
        while let Ok((h, m)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            match &m {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
                    self.setpoint = Some((Instant::now(), s.x, s.y, s.yaw));
                    self.setpoints += 1;
                }
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                    let target = (c.param2 as u8, c.param3 as u8);
                    let streaming = self
                        .setpoint
                        .is_some_and(|(t, ..)| t.elapsed() < Duration::from_millis(500));
                    if target != (6, 0) || (streaming && self.setpoints >= 3) {
                        self.mode = target;
                    }
                    self.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: MavCmd::MAV_CMD_DO_SET_MODE,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                        progress: 0,
                        result_param2: 0,
                        target_system: h.system_id as u8,
                        target_component: h.component_id,
                    }));
                }
                _ => {}
            }
            self.received.push((h, m));
        }
    }

    /// The 50 Hz messages: position (global and local) and attitude, from the peer's state.
    fn telemetry(&self) {
        let (lat, lon) = geodetic(self.north_m, self.east_m);
        self.send(&MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            lat,
            lon,
            alt: 499_000,
            ..Default::default()
        }));
        self.send(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x: self.north_m as f32,
            y: self.east_m as f32,
            z: -10.0,
            ..Default::default()
        }));
        self.send(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            yaw: self.yaw_rad,
            ..Default::default()
        }));
    }

    /// The 50 Hz telemetry now, and the 1 Hz messages when `next_beat` is due (then a
    /// second later).
    fn stream(&self, now: Instant, next_beat: &mut Instant) {
        self.telemetry();
        if now >= *next_beat {
            *next_beat += Duration::from_secs(1);
            self.beat();
        }
    }

    /// The 1 Hz messages: HEARTBEAT and HOME_POSITION.
    fn beat(&self) {
        self.send(&self.heartbeat());
        let (latitude, longitude) = geodetic(0.0, 0.0);
        self.send(&MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude,
            longitude,
            altitude: 489_000,
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }));
    }

    /// A peer in AUTO.MISSION talking to the daemon listening on `port`.
    fn connect(port: u16) -> Peer {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.connect(("127.0.0.1", port)).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(5)))
            .unwrap();
        Peer {
            socket,
            mode: (4, 4),
            north_m: 0.0,
            east_m: 0.0,
            yaw_rad: 0.0,
            setpoint: None,
            setpoints: 0,
            received: vec![],
        }
    }

    fn fly(&mut self, dt_s: f64) {
        match (self.mode, self.setpoint) {
            ((4, 4), _) => {
                self.north_m += dt_s;
                self.yaw_rad = 0.0;
            }
            ((6, 0), Some((_, n, e, yaw))) => {
                let (dn, de) = (f64::from(n) - self.north_m, f64::from(e) - self.east_m);
                let d = dn.hypot(de);
                if d > 1e-6 {
                    let step = dt_s.min(d);
                    self.north_m += dn / d * step;
                    self.east_m += de / d * step;
                }
                self.yaw_rad = yaw;
            }
            _ => {}
        }
    }
}

/// The shipped configuration flying the L/R/N flight policy (whose L/R observations and
/// "on RIGHT" these tests read) listening on `port`, recording into `dir`, with `edits`
/// (text replacements) applied, written to `dir/px4-cas.toml`.
fn config_file(dir: &Path, port: u16, edits: &[(&str, &str)]) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut config = std::fs::read_to_string(root.join("config/px4-cas-flight.toml"))
        .unwrap()
        .replace("udpin:127.0.0.1:14540", &format!("udpin:127.0.0.1:{port}"))
        .replace(
            "/tmp/px4-cas-flight.jsonl",
            dir.join("flight.jsonl").to_str().unwrap(),
        );
    for (from, to) in edits {
        assert!(config.contains(from), "{from}");
        config = config.replace(from, to);
    }
    let path = dir.join("px4-cas.toml");
    std::fs::write(&path, config).unwrap();
    path
}

/// Waits (at most 10 s) until the daemon logging to `stderr` has opened its links.
fn wait_running(daemon: &mut Reaped, stderr: &Path) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let text = std::fs::read_to_string(stderr).unwrap_or_default();
        if text.contains("px4-cas running") {
            return;
        }
        let exited = daemon.0.as_mut().unwrap().try_wait().unwrap();
        assert!(
            exited.is_none() && Instant::now() < deadline,
            "the daemon did not start: {text}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A daemon running the flight policy's configuration ([`config_file`]) with `edits` on a free port, logging into
/// its own directory.
struct Running {
    dir: tempfile::TempDir,
    port: u16,
    daemon: Reaped,
    stderr: std::path::PathBuf,
}

fn start(edits: &[(&str, &str)]) -> Running {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let config_path = config_file(dir.path(), port, edits);
    let stderr = dir.path().join("stderr.log");
    let log = std::fs::File::create(&stderr).unwrap();
    let mut daemon = Reaped(Some(daemon(&config_path, log.into()).spawn().unwrap()));
    wait_running(&mut daemon, &stderr);
    Running {
        dir,
        port,
        daemon,
        stderr,
    }
}

/// SIGTERM, then the daemon's `run --json` summary (it must exit 0).
fn stop(mut daemon: Reaped, stderr: &Path) -> serde_json::Value {
    let child = daemon.0.take().unwrap();
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let log = std::fs::read_to_string(stderr).unwrap();
    assert!(out.status.success(), "exit {}; stderr:\n{log}", out.status);
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `px4-cas run --json --config config_path` from the repository root, stderr to `stderr`.
fn daemon(config_path: &Path, stderr: Stdio) -> Command {
    let mut run = Command::new(env!("CARGO_BIN_EXE_px4-cas"));
    run.args(["run", "--json", "--config", config_path.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(stderr);
    run
}

#[test]
fn the_daemon_flies_over_udp_and_hands_back_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let recorder = dir.path().join("flight.jsonl");
    let config_path = config_file(dir.path(), port, &[]);
    let stderr = std::fs::File::create(dir.path().join("stderr.log")).unwrap();
    // systemd's side of sd_notify: a datagram socket named by NOTIFY_SOCKET.
    let notify_path = dir.path().join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify.set_nonblocking(true).unwrap();
    let mut run = daemon(&config_path, stderr.into());
    run.env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "1000000");
    let child = run.spawn().unwrap();
    let pid = child.id();
    let mut daemon = Reaped(Some(child));
    let mut peer = Peer::connect(port);
    let start = Instant::now();
    let deadline = start + Duration::from_secs(40);
    let (mut next_beat, mut next_adsb, mut last) = (start, start, start);
    let mut intruder_north_m = 16.0;
    let mut sigterm_at: Option<Instant> = None;
    let mut offboard_steps = 0;
    // READY once up, WATCHDOG at half of WATCHDOG_USEC, STOPPING on SIGTERM; read as they
    // come, as systemd does (a full socket would block the daemon's sd_notify).
    let mut states = String::new();
    let mut buf = [0u8; 512];
    let status = loop {
        while let Ok(n) = notify.recv(&mut buf) {
            states.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
        assert!(
            Instant::now() < deadline,
            "timed out; stderr:\n{}",
            std::fs::read_to_string(dir.path().join("stderr.log")).unwrap()
        );
        let now = Instant::now();
        let dt_s = (now - last).as_secs_f64();
        last = now;
        peer.fly(dt_s);
        intruder_north_m -= dt_s;
        peer.stream(now, &mut next_beat);
        if now >= next_adsb {
            next_adsb += Duration::from_millis(500);
            // Southbound at 1 m/s.
            let mut report = adsb_report(
                0x4840D6,
                geodetic(intruder_north_m, 1.0),
                499_000,
                18_000,
                1.0,
            );
            report.callsign = "INTRUDR1".into();
            peer.send(&MavMessage::ADSB_VEHICLE(report));
        }
        // ~50 Hz: receive for up to 15 ms (three 5 ms reads).
        for _ in 0..3 {
            peer.receive();
        }
        if peer.mode == (6, 0) {
            offboard_steps += 1;
        }
        if sigterm_at.is_none() && peer.mode == (6, 0) && offboard_steps > 10 {
            let killed = Command::new("kill")
                .args(["-TERM", &pid.to_string()])
                .status()
                .unwrap();
            assert!(killed.success());
            sigterm_at = Some(Instant::now());
        }
        if let Some(status) = daemon.0.as_mut().unwrap().try_wait().unwrap() {
            break status;
        }
    };
    let mut child = daemon.0.take().unwrap();
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    assert_eq!(child.wait().unwrap(), status, "reaped");
    let stderr = std::fs::read_to_string(dir.path().join("stderr.log")).unwrap();
    assert!(status.success(), "exit {status}; stderr:\n{stderr}");
    let sigterm_at = sigterm_at.expect("the daemon took OFFBOARD");
    // Bounded by offboard.shutdown_finish_s (20 s) + shutdown_timeout_s (3 s).
    assert!(
        sigterm_at.elapsed() < Duration::from_secs(23),
        "exit bounded"
    );
    assert_eq!(
        peer.mode,
        (4, 4),
        "handed back to AUTO.MISSION before exiting"
    );

    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(summary["settled_on_exit"], true, "{summary}");

    // Its HEARTBEAT, as an onboard controller of system 1, component 191.
    assert!(peer.received.iter().any(|(h, m)| h.system_id == 1
        && h.component_id == 191
        && matches!(m, MavMessage::HEARTBEAT(b) if b.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER)));
    let texts: Vec<String> = peer
        .received
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(t) => t.text.to_str().ok().map(str::to_string),
            _ => None,
        })
        .collect();
    assert!(
        texts
            .iter()
            .any(|t| t == "CAS: intruder ICAO 4840D6 on RIGHT, avoiding"),
        "{texts:?}"
    );
    assert!(
        texts
            .iter()
            .any(|t| t == "CAS: stopping after this avoidance, <=20 s"),
        "{texts:?}"
    );

    let lines = std::fs::read_to_string(&recorder).unwrap();
    let records: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(records.len() >= 2);
    assert!(
        records
            .iter()
            .any(|r| r["observation"] == "R" && r["setpoint"].is_object()),
        "{lines}"
    );
    assert!(stderr.contains("policy loaded"), "{stderr}");

    while let Ok(n) = notify.recv(&mut buf) {
        states.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    for s in ["READY=1", "WATCHDOG=1", "STOPPING=1"] {
        assert!(states.contains(s), "{s} not in {states:?}");
    }
}

/// Resident memory of the daemon after `PX4_CAS_SOAK_S` seconds (default 600) of 50 Hz
/// telemetry and 100 ADS-B tracks over UDP. Slow, so not part of the suite:
/// `cargo test --release --test suite daemon_udp:: -- --ignored --nocapture`.
#[test]
#[ignore]
fn soak_resident_memory_with_100_tracks() {
    let soak_s: u64 = std::env::var("PX4_CAS_SOAK_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let config_path = config_file(
        dir.path(),
        port,
        &[("mode = \"active\"", "mode = \"advisory\"")],
    );
    let child = daemon(&config_path, Stdio::null()).spawn().unwrap();
    let pid = child.id();
    let mut daemon = Reaped(Some(child));
    let mut peer = Peer::connect(port);
    let start = Instant::now();
    let end = start + Duration::from_secs(soak_s);
    let (mut next_beat, mut next_telemetry, mut track) = (start, start, 0u32);
    let mut sent = 0u64;
    while Instant::now() < end {
        let now = Instant::now();
        if now >= next_telemetry {
            next_telemetry += Duration::from_millis(20);
            let t_s = (now - start).as_secs_f64();
            let north_m = t_s % 100.0;
            peer.north_m = north_m;
            peer.telemetry();
            // 100 tracks at 1 Hz each: two reports per 20 ms.
            for _ in 0..2 {
                track = (track + 1) % 100;
                let angle = f64::from(track) * 0.0628 + t_s * 0.01;
                let (lat, lon) = geodetic(north_m + 30.0 * angle.sin(), 30.0 * angle.cos());
                peer.send(&MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA {
                    ICAO_address: 0x100000 + track,
                    lat,
                    lon,
                    altitude: 499_000,
                    flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS
                        | AdsbFlags::ADSB_FLAGS_VALID_ALTITUDE,
                    ..Default::default()
                }));
            }
            sent += 5;
        }
        if now >= next_beat {
            next_beat += Duration::from_secs(1);
            peer.beat();
        }
        peer.receive();
        peer.received.clear();
    }
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap()
    };
    let (rss_kib, hwm_kib) = (field("VmRSS:"), field("VmHWM:"));
    Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    let child = daemon.0.take().unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!(
        "after {soak_s} s ({sent} messages sent, {} received by the daemon, {} ticks): VmRSS {:.1} MiB, VmHWM {:.1} MiB",
        summary["received"],
        summary["ticks"],
        rss_kib as f64 / 1024.0,
        hwm_kib as f64 / 1024.0
    );
    assert!(rss_kib <= 16 * 1024, "RSS {rss_kib} KiB");
}

const KEY: [u8; 32] = *b"px4-cas test key, not for flight";

/// On a `require` link a PX4 peer sends signed HEARTBEATs among unsigned ones, forged ones
/// (another key), replays of signed ones and one signed earlier than the last accepted;
/// only the genuine ones reach the daemon, every other is counted under its reason, and
/// the daemon's own frames are signed with the key.
#[test]
fn a_require_link_drops_unsigned_forged_and_replayed_frames_and_counts_them() {
    let keys = tempfile::tempdir().unwrap();
    let key_file = keys.path().join("mavlink-key");
    std::fs::write(&key_file, KEY).unwrap();
    std::fs::set_permissions(
        &key_file,
        std::os::unix::fs::PermissionsExt::from_mode(0o600),
    )
    .unwrap();
    let running = start(&[
        ("mode = \"active\"", "mode = \"advisory\""),
        ("signing = \"off\"", "signing = \"require\""),
        (
            "key_file = \"\"",
            &format!("key_file = {:?}", key_file.to_str().unwrap()),
        ),
    ]);
    let peer = Peer::connect(running.port);
    let beat = peer.heartbeat();
    let mut px4 = Signer::new(Key::new(KEY), 0);
    let mut forger = Signer::new(Key::new([0x5a; 32]), 0);
    let mut genuine = vec![];
    let pace = || std::thread::sleep(Duration::from_millis(2));
    // Signed before the others, sent after them: older than the last accepted.
    let early = frame(1, 1, &beat, Some(&mut px4));
    for i in 0..10 {
        let f = frame(1, 1, &beat, Some(&mut px4));
        peer.socket.send(&f).unwrap();
        genuine.push(f);
        pace();
        if i < 5 {
            peer.socket.send(&frame(1, 1, &beat, None)).unwrap();
            pace();
        }
        if i < 4 {
            peer.socket
                .send(&frame(1, 1, &beat, Some(&mut forger)))
                .unwrap();
            pace();
        }
    }
    for f in &genuine[..3] {
        peer.socket.send(f).unwrap();
        pace();
    }
    peer.socket.send(&early).unwrap();
    let sent_10us = timestamp_10us(wall_time());

    // The daemon's HEARTBEAT (1 Hz) comes signed with the key. Wait for one signed 0.1 s
    // after our last frame: by then the daemon has taken in every frame (its loop polls
    // every 20 ms), so the SIGTERM does not race the last of them.
    let mut verifier = Verifier::new(Key::new(KEY));
    let deadline = Instant::now() + Duration::from_secs(4);
    let mut buf = [0u8; 2048];
    let signed_heartbeat = loop {
        assert!(Instant::now() < deadline, "no HEARTBEAT from the daemon");
        let Ok(n) = peer.socket.recv(&mut buf) else {
            continue;
        };
        let mut reader = MavlinkReader::new(&buf[..n]);
        let mut found = None;
        while let Ok(MAVLinkMessageRaw::V2(f)) =
            reader.read_raw_message::<MavMessage>(MavlinkVersion::V2)
        {
            if f.message_id() == 0
                && f.component_id() == 191
                && f.signature_timestamp() >= sent_10us + 10_000
            {
                found = Some(f);
            }
        }
        if let Some(f) = found {
            break f;
        }
    };
    assert_eq!(
        verifier.check(timestamp_10us(wall_time()), &signed_heartbeat),
        Check::Accepted
    );

    let summary = stop(running.daemon, &running.stderr);
    let link = &summary["links"][0];
    let counts: Vec<(&str, u64)> = [
        "received",
        "accepted",
        "unsigned",
        "bad_signature",
        "replayed",
        "streams_full",
        "undecodable",
        "ignored_telemetry",
    ]
    .iter()
    .map(|k| (*k, link[k].as_u64().unwrap()))
    .collect();
    eprintln!("require link: {counts:?}");
    assert_eq!(
        counts,
        [
            ("received", 23),
            ("accepted", 10),
            ("unsigned", 5),
            ("bad_signature", 4),
            ("replayed", 4),
            ("streams_full", 0),
            ("undecodable", 0),
            ("ignored_telemetry", 0),
        ],
        "{summary}"
    );
    assert_eq!(link["signing"], "require");
    assert_eq!(
        summary["received"], 10,
        "only the genuine ones reach the core"
    );
    let log = std::fs::read_to_string(&running.stderr).unwrap();
    assert!(log.contains("frames dropped or unsigned: link 0"), "{log}");
}

/// Telemetry from senders not on `telemetry_from` (a HEARTBEAT claiming POSCTL from system
/// 2 and from component 1:2) and a COMMAND_ACK from system 2 are ignored and counted; the
/// daemon keeps believing the autopilot's AUTO.MISSION.
#[test]
fn telemetry_and_commands_from_untrusted_senders_are_ignored_and_counted() {
    let running = start(&[("mode = \"active\"", "mode = \"advisory\"")]);
    let mut peer = Peer::connect(running.port);
    let mut forged = peer.heartbeat();
    if let MavMessage::HEARTBEAT(h) = &mut forged {
        h.custom_mode = 0x0003_0000; // POSCTL
    }
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        result: MavResult::MAV_RESULT_DENIED,
        progress: 0,
        result_param2: 0,
        target_system: 1,
        target_component: 191,
    });
    let start = Instant::now();
    let (mut next_beat, mut next_forged) = (start, start);
    let mut sent_forged = 0u64;
    while start.elapsed() < Duration::from_millis(3200) {
        let now = Instant::now();
        peer.stream(now, &mut next_beat);
        if now >= next_forged {
            next_forged += Duration::from_millis(100);
            for (system_id, component_id) in [(2, 1), (1, 2)] {
                let _ = peer
                    .socket
                    .send(&frame(system_id, component_id, &forged, None));
                sent_forged += 1;
            }
        }
        peer.receive();
        std::thread::sleep(Duration::from_millis(15));
    }
    peer.socket.send(&frame(2, 1, &ack, None)).unwrap();
    // Frames are taken in the order sent: once a HEARTBEAT of the daemon's arrives that it
    // sent 0.1 s after the ack, the daemon has taken in everything (its loop polls every
    // 20 ms), and the SIGTERM does not race the ack.
    let settle = Instant::now() + Duration::from_millis(100);
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        assert!(Instant::now() < deadline, "no HEARTBEAT from the daemon");
        let after_settle = Instant::now() >= settle;
        if !after_settle {
            peer.received.clear();
        }
        peer.receive();
        if after_settle
            && peer
                .received
                .iter()
                .any(|(h, m)| h.component_id == 191 && matches!(m, MavMessage::HEARTBEAT(_)))
        {
            break;
        }
    }
    let summary = stop(running.daemon, &running.stderr);
    let link = &summary["links"][0];
    eprintln!("forged HEARTBEATs sent: {sent_forged}; link: {link}");
    assert_eq!(link["ignored_telemetry"], sent_forged, "{summary}");
    assert_eq!(link["ignored_commands"], 1, "{summary}");
    assert_eq!(
        link["unsigned"], 0,
        "signing off counts nothing of signatures"
    );
    assert_eq!(
        link["received"].as_u64().unwrap(),
        link["accepted"].as_u64().unwrap() + sent_forged + 1
    );
    let lines = std::fs::read_to_string(running.dir.path().join("flight.jsonl")).unwrap();
    let modes: Vec<String> = lines
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter_map(|r| r["mode"].as_str().map(str::to_string))
        .collect();
    assert!(modes.len() >= 2, "{lines}");
    assert!(modes.iter().all(|m| m == "AUTO.MISSION"), "{modes:?}");
}
