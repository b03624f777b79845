//! The daemon's configuration (`config/px4-cas.toml`): every key, its default and its range.
//!
//! Parsing goes through [`crate::config::Source`], so an unknown key, a wrong type or a value
//! out of range stops start-up with `file:line: key `section.key`: what was expected`. Each
//! key is documented in `docs/daemon.md`; the defaults here are the shipped file's values.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::frames::Px4Mode;
use crate::config::{ConfigError, Source};
use crate::encounter::params::ModelParams;
use crate::encounter::policy::EncounterPolicy;

/// Fly the policy, or only say what it would do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Take OFFBOARD to avoid, hand back to the mission afterwards.
    Active,
    /// Compute and report everything, command nothing.
    Advisory,
}

/// The PX4 mode the watchdog commands when the daemon's inputs or loop go stale.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fallback {
    Mission,
    Loiter,
    Rtl,
}

impl Fallback {
    pub fn mode(self) -> Px4Mode {
        match self {
            Fallback::Mission => Px4Mode::MISSION,
            Fallback::Loiter => Px4Mode::LOITER,
            Fallback::Rtl => Px4Mode::RTL,
        }
    }
}

/// Human or machine log lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    Text,
    Json,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Links {
    /// The autopilot, in the mavlink crate's address syntax.
    pub autopilot: String,
    /// More links (ground station, traffic injector): traffic is read from them and reports
    /// are sent to them; commands go to the autopilot only.
    pub extra: Vec<String>,
}

/// A MAVLink system and component id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ids {
    pub system_id: u8,
    pub component_id: u8,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Policy {
    pub file: PathBuf,
    /// The model file the policy must have been solved for; empty: not compared.
    pub model: PathBuf,
    /// Start even when the policy's model differs from `model`.
    pub allow_model_mismatch: bool,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Decision {
    pub period_s: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Traffic {
    pub stale_s: f64,
    pub max_tracks: usize,
    pub vertical_window_m: f64,
    pub max_speed_mps: f64,
    /// A new track nearer than this is not a threat until confirmed (docs/safety.md).
    pub first_sight_min_m: f64,
    /// How long such a track must be reported consistently before it is believed.
    pub first_sight_confirm_s: f64,
    /// The band of plausible ADS-B altitudes (AMSL).
    pub min_altitude_m: f64,
    pub max_altitude_m: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Offboard {
    pub setpoint_rate_hz: f64,
    pub prestream_s: f64,
    pub mode_timeout_s: f64,
    pub max_attempts: u32,
    pub retry_backoff_s: f64,
    pub fallback_mode: Fallback,
    pub pilot_holdoff_s: f64,
    pub shutdown_timeout_s: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Watchdog {
    pub telemetry_stale_s: f64,
    pub link_silent_s: f64,
    pub tick_overrun_s: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recorder {
    pub path: PathBuf,
    pub max_bytes: u64,
    pub keep: u32,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Log {
    pub format: LogFormat,
}

/// Everything `px4-cas run` reads from its configuration file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    pub mode: Mode,
    pub links: Links,
    /// Our own ids: the vehicle's system, an onboard-computer component.
    pub identity: Ids,
    /// The autopilot's ids: commands go there, only its telemetry is believed.
    pub vehicle: Ids,
    pub policy: Policy,
    pub decision: Decision,
    pub traffic: Traffic,
    pub offboard: Offboard,
    pub watchdog: Watchdog,
    pub recorder: Recorder,
    pub log: Log,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            mode: Mode::Active,
            links: Links::default(),
            identity: Ids {
                system_id: 1,
                component_id: 191,
            },
            vehicle: Ids {
                system_id: 1,
                component_id: 1,
            },
            policy: Policy::default(),
            decision: Decision::default(),
            traffic: Traffic::default(),
            offboard: Offboard::default(),
            watchdog: Watchdog::default(),
            recorder: Recorder::default(),
            log: Log::default(),
        }
    }
}

impl Default for Links {
    fn default() -> Self {
        Links {
            autopilot: "udpin:127.0.0.1:14540".into(),
            extra: vec![],
        }
    }
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            file: "policies/flight.json".into(),
            model: "config/model-flight.toml".into(),
            allow_model_mismatch: false,
        }
    }
}

impl Default for Decision {
    fn default() -> Self {
        Decision { period_s: 1.0 }
    }
}

impl Default for Traffic {
    fn default() -> Self {
        Traffic {
            stale_s: 3.0,
            max_tracks: 128,
            vertical_window_m: 30.0,
            max_speed_mps: 100.0,
            first_sight_min_m: 15.0,
            first_sight_confirm_s: 1.0,
            min_altitude_m: -500.0,
            max_altitude_m: 20_000.0,
        }
    }
}

impl Default for Offboard {
    fn default() -> Self {
        Offboard {
            setpoint_rate_hz: 10.0,
            prestream_s: 0.5,
            mode_timeout_s: 1.5,
            max_attempts: 3,
            retry_backoff_s: 0.5,
            fallback_mode: Fallback::Mission,
            pilot_holdoff_s: 30.0,
            shutdown_timeout_s: 3.0,
        }
    }
}

impl Default for Watchdog {
    fn default() -> Self {
        Watchdog {
            telemetry_stale_s: 0.5,
            link_silent_s: 3.0,
            tick_overrun_s: 0.25,
        }
    }
}

impl Default for Recorder {
    fn default() -> Self {
        Recorder {
            path: "/tmp/px4-cas-flight.jsonl".into(),
            max_bytes: 64 * 1024 * 1024,
            keep: 4,
        }
    }
}

impl Default for Log {
    fn default() -> Self {
        Log {
            format: LogFormat::Text,
        }
    }
}

type Check = Result<(), (&'static str, &'static str, String)>;

fn positive(section: &'static str, key: &'static str, v: f64) -> Check {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((
            section,
            key,
            format!("{v} must be a positive, finite number"),
        ))
    }
}

fn within(section: &'static str, key: &'static str, v: f64, lo: f64, hi: f64) -> Check {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err((section, key, format!("{v} must be between {lo} and {hi}")))
    }
}

/// Checks a link address: `udpin:`/`udpout:`/`tcpin:`/`tcpout:` HOST:PORT, or
/// `serial:DEVICE:BAUD`.
pub fn check_address(address: &str) -> Result<(), String> {
    let expected = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD";
    let (protocol, rest) = address
        .split_once(':')
        .ok_or_else(|| format!("{address:?}: {expected}"))?;
    if !["udpin", "udpout", "tcpin", "tcpout", "serial"].contains(&protocol) {
        return Err(format!(
            "{address:?}: unknown protocol {protocol:?}; {expected}"
        ));
    }
    let (host, number) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("{address:?}: {expected}"))?;
    let valid_number = if protocol == "serial" {
        number.parse::<u32>().is_ok_and(|b| b > 0)
    } else {
        number.parse::<u16>().is_ok_and(|p| p > 0)
    };
    if host.is_empty() || !valid_number {
        return Err(format!("{address:?}: {expected}"));
    }
    Ok(())
}

impl DaemonConfig {
    /// Reads, parses and validates `path`.
    pub fn load(path: &Path) -> Result<DaemonConfig, ConfigError> {
        let source = Source::read(path)?;
        let config: DaemonConfig = source.parse()?;
        config
            .validate()
            .map_err(|(section, key, message)| source.invalid(section, key, message))?;
        Ok(config)
    }

    /// Loads the policy and checks it against `policy.model`. A mismatch is an error unless
    /// `policy.allow_model_mismatch`, when it is returned as a warning beside the policy.
    pub fn load_policy(&self) -> anyhow::Result<(EncounterPolicy, Option<String>)> {
        let policy = EncounterPolicy::load(&self.policy.file)?;
        if self.policy.model.as_os_str().is_empty() {
            return Ok((policy, None));
        }
        let params = ModelParams::load(&self.policy.model)?;
        match policy.check_model(&params, &self.policy.model) {
            Ok(()) => Ok((policy, None)),
            Err(e) if self.policy.allow_model_mismatch => Ok((policy, Some(e))),
            Err(e) => anyhow::bail!(
                "{}: {e}; to fly it anyway set [policy] allow_model_mismatch = true",
                self.policy.file.display()
            ),
        }
    }

    /// Checks every value's range; the first violation is returned as (section, key, message).
    pub fn validate(&self) -> Check {
        check_address(&self.links.autopilot).map_err(|m| ("links", "autopilot", m))?;
        for a in &self.links.extra {
            check_address(a).map_err(|m| ("links", "extra", m))?;
        }
        for (section, ids) in [("identity", self.identity), ("vehicle", self.vehicle)] {
            if ids.system_id == 0 {
                return Err((
                    section,
                    "system_id",
                    "0 is the broadcast id; use 1–255".into(),
                ));
            }
            if ids.component_id == 0 {
                return Err((
                    section,
                    "component_id",
                    "0 is the broadcast id; use 1–255".into(),
                ));
            }
        }
        if self.identity == self.vehicle {
            return Err((
                "identity",
                "component_id",
                "must differ from the vehicle's (we would read our own messages as the autopilot's)"
                    .into(),
            ));
        }
        if self.policy.file.as_os_str().is_empty() {
            return Err(("policy", "file", "a policy file is required".into()));
        }
        positive("decision", "period_s", self.decision.period_s)?;
        positive("traffic", "stale_s", self.traffic.stale_s)?;
        if !(1..=4096).contains(&self.traffic.max_tracks) {
            return Err((
                "traffic",
                "max_tracks",
                format!("{} must be between 1 and 4096", self.traffic.max_tracks),
            ));
        }
        positive(
            "traffic",
            "vertical_window_m",
            self.traffic.vertical_window_m,
        )?;
        positive("traffic", "max_speed_mps", self.traffic.max_speed_mps)?;
        let t = &self.traffic;
        within(
            "traffic",
            "first_sight_min_m",
            t.first_sight_min_m,
            0.0,
            10_000.0,
        )?;
        within(
            "traffic",
            "first_sight_confirm_s",
            t.first_sight_confirm_s,
            0.0,
            60.0,
        )?;
        within(
            "traffic",
            "min_altitude_m",
            t.min_altitude_m,
            -10_000.0,
            100_000.0,
        )?;
        within(
            "traffic",
            "max_altitude_m",
            t.max_altitude_m,
            t.min_altitude_m,
            100_000.0,
        )?;
        let o = &self.offboard;
        within(
            "offboard",
            "setpoint_rate_hz",
            o.setpoint_rate_hz,
            10.0,
            100.0,
        )?;
        within("offboard", "prestream_s", o.prestream_s, 0.1, 5.0)?;
        positive("offboard", "mode_timeout_s", o.mode_timeout_s)?;
        if !(1..=10).contains(&o.max_attempts) {
            return Err((
                "offboard",
                "max_attempts",
                format!("{} must be between 1 and 10", o.max_attempts),
            ));
        }
        within("offboard", "retry_backoff_s", o.retry_backoff_s, 0.0, 10.0)?;
        within(
            "offboard",
            "pilot_holdoff_s",
            o.pilot_holdoff_s,
            0.0,
            3600.0,
        )?;
        positive("offboard", "shutdown_timeout_s", o.shutdown_timeout_s)?;
        let w = &self.watchdog;
        positive("watchdog", "telemetry_stale_s", w.telemetry_stale_s)?;
        positive("watchdog", "link_silent_s", w.link_silent_s)?;
        positive("watchdog", "tick_overrun_s", w.tick_overrun_s)?;
        if self.recorder.path.as_os_str().is_empty() {
            return Err(("recorder", "path", "a file path is required".into()));
        }
        if self.recorder.max_bytes < 4096 {
            return Err((
                "recorder",
                "max_bytes",
                format!("{} must be at least 4096", self.recorder.max_bytes),
            ));
        }
        if !(1..=100).contains(&self.recorder.keep) {
            return Err((
                "recorder",
                "keep",
                format!("{} must be between 1 and 100", self.recorder.keep),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
        let source = Source {
            path: "px4-cas.toml".into(),
            text: text.into(),
        };
        let c: DaemonConfig = source.parse()?;
        c.validate().map_err(|(s, k, m)| source.invalid(s, k, m))?;
        Ok(c)
    }

    #[test]
    fn the_shipped_file_is_the_defaults() {
        let shipped = include_str!("../../config/px4-cas.toml");
        assert_eq!(parse(shipped).unwrap(), DaemonConfig::default());
    }

    #[test]
    fn bad_values_are_located() {
        let e = parse("mode = \"advisory\"\n[watchdog]\ntelemetry_stale_s = -1\n").unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert!(e.to_string().contains("watchdog.telemetry_stale_s"), "{e}");
        let e = parse("[links]\nautopilot = \"udp:1.2.3.4\"\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("unknown protocol"), "{e}");
        let e = parse("[offboard]\nfallback_mode = \"land\"\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        let e = parse("[traffic]\nstale = 3\n").unwrap_err();
        assert!(e.message.contains("unknown field `stale`"), "{e}");
    }

    #[test]
    fn addresses() {
        for ok in [
            "udpin:127.0.0.1:14540",
            "udpout:127.0.0.1:14580",
            "tcpout:127.0.0.1:5760",
            "serial:/dev/ttyAMA0:921600",
        ] {
            assert_eq!(check_address(ok), Ok(()), "{ok}");
        }
        for bad in [
            "udpin:127.0.0.1",
            "udpin::14540",
            "serial:/dev/ttyS0:fast",
            "file:x:1",
        ] {
            assert!(check_address(bad).is_err(), "{bad}");
        }
    }
}
