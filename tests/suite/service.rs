//! The shipped systemd unit stays hardened: `systemd-analyze security` rates it "OK" or
//! better (overall exposure ≤ 2.0 of 10), it runs as a dedicated unprivileged user, and the
//! only device it may open is the autopilot's serial port. The analysis is offline (the
//! unit file is read, nothing is installed or started), so this runs anywhere
//! systemd-analyze exists.

use std::path::Path;
use std::process::Command;

const UNIT: &str = "systemd/px4-cas.service";

fn unit_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(UNIT)
}

/// The values of every `key=` line of the unit.
fn values(key: &str) -> Vec<String> {
    let text = std::fs::read_to_string(unit_path()).unwrap();
    let prefix = format!("{key}=");
    text.lines()
        .filter_map(|l| l.trim().strip_prefix(&prefix))
        .map(str::to_string)
        .collect()
}

#[test]
fn systemd_analyze_rates_the_unit_ok_or_better() {
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=true", "--no-pager"])
        .arg(unit_path())
        .output()
        .expect("systemd-analyze is needed for this test (Debian/Ubuntu: apt install systemd)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| panic!("no overall exposure in:\n{stdout}"));
    // "→ Overall exposure level for px4-cas.service: 1.5 OK 🙂"
    let score: f64 = line
        .rsplit(':')
        .next()
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("cannot read the score in {line:?}"));
    eprintln!("{line}");
    assert!(score <= 2.0, "exposure {score} > 2.0: {line}");
}

#[test]
fn the_service_runs_as_a_dedicated_unprivileged_user() {
    assert_eq!(values("User"), ["px4-cas"]);
    assert_eq!(values("Group"), ["px4-cas"]);
    // dialout opens the serial ports; nothing else is added.
    assert_eq!(values("SupplementaryGroups"), ["dialout"]);
    assert_eq!(values("CapabilityBoundingSet"), [""]);
    assert_eq!(values("AmbientCapabilities"), [""]);
    assert_eq!(values("NoNewPrivileges"), ["yes"]);
}

#[test]
fn the_only_device_is_the_serial_port_and_ip_stays_on_this_machine() {
    assert_eq!(values("DevicePolicy"), ["closed"]);
    // The one serial port of the autopilot link, nothing else.
    assert_eq!(values("DeviceAllow"), ["/dev/ttyAMA0 rw"]);
    assert_eq!(values("IPAddressDeny"), ["any"]);
    assert_eq!(values("IPAddressAllow"), ["localhost"]);
}
