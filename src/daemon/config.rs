//! The daemon's configuration (`config/px4-cas.toml`): every key, its default and its range.
//!
//! Parsing goes through [`crate::config::Source`], so an unknown key, a wrong type or a value
//! out of range stops start-up with `file:line: key `section.key`: what was expected`. Each
//! key is documented in `docs/daemon.md`; the defaults here are the shipped file's values.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::frames::Px4Mode;
use super::px4_settings::Param;
use super::signing::Key;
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

/// What a link does with MAVLink 2 signatures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Signing {
    /// Neither sign nor check.
    #[default]
    Off,
    /// Sign what we send; accept unsigned frames (counted), drop badly signed and replayed ones.
    Sign,
    /// Sign what we send; drop every unsigned, badly signed or replayed frame.
    Require,
}

/// Senders allowed for one class of messages: `"sys:comp"`, each an id 1–255 or `*`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(try_from = "String", into = "String")]
pub struct Allow {
    /// `None`: any.
    pub system_id: Option<u8>,
    pub component_id: Option<u8>,
}

impl Allow {
    /// Any sender.
    pub const ANY: Allow = Allow {
        system_id: None,
        component_id: None,
    };

    pub fn exactly(ids: Ids) -> Allow {
        Allow {
            system_id: Some(ids.system_id),
            component_id: Some(ids.component_id),
        }
    }

    pub fn admits(&self, system_id: u8, component_id: u8) -> bool {
        self.system_id.is_none_or(|s| s == system_id)
            && self.component_id.is_none_or(|c| c == component_id)
    }
}

impl TryFrom<String> for Allow {
    type Error = String;

    fn try_from(text: String) -> Result<Allow, String> {
        let expected = "expected \"SYS:COMP\" with each an id 1–255 or *, e.g. \"1:1\" or \"*:*\"";
        let id = |part: &str| -> Result<Option<u8>, String> {
            match part.trim() {
                "*" => Ok(None),
                p => match p.parse::<u8>() {
                    Ok(0) => Err(format!(
                        "{text:?}: 0 is the broadcast id, never a sender; {expected}"
                    )),
                    Ok(v) => Ok(Some(v)),
                    Err(_) => Err(format!("{text:?}: {expected}")),
                },
            }
        };
        let (system, component) = text
            .split_once(':')
            .ok_or_else(|| format!("{text:?}: {expected}"))?;
        Ok(Allow {
            system_id: id(system)?,
            component_id: id(component)?,
        })
    }
}

impl From<Allow> for String {
    fn from(a: Allow) -> String {
        let id = |v: Option<u8>| v.map_or("*".to_string(), |v| v.to_string());
        format!("{}:{}", id(a.system_id), id(a.component_id))
    }
}

/// One MAVLink link: where, how it is signed, and whom it believes for what.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(
    deny_unknown_fields,
    default,
    expecting = "a link table: [links.autopilot] or [[links.extra]] with address = \"udpin:HOST:PORT\" (docs/daemon.md)"
)]
pub struct Link {
    /// The mavlink crate's address syntax; required in every link table.
    pub address: String,
    pub signing: Signing,
    /// The shared secret (docs/safety.md); required unless `signing = "off"`.
    pub key_file: PathBuf,
    /// Senders believed about the vehicle (every message but the two classes below).
    pub telemetry_from: Vec<Allow>,
    /// Senders of COMMAND_ACK, COMMAND_LONG and COMMAND_INT.
    pub commands_from: Vec<Allow>,
    /// Senders of traffic: ADSB_VEHICLE, OPEN_DRONE_ID_LOCATION, OPEN_DRONE_ID_BASIC_ID.
    pub traffic_from: Vec<Allow>,
    /// The key read from `key_file` by [`DaemonConfig::load`].
    #[serde(skip)]
    pub key: Option<Key>,
}

impl Default for Link {
    fn default() -> Self {
        let autopilot = Allow::exactly(Ids {
            system_id: 1,
            component_id: 1,
        });
        Link {
            address: String::new(),
            signing: Signing::Off,
            key_file: PathBuf::new(),
            telemetry_from: vec![autopilot],
            commands_from: vec![autopilot],
            traffic_from: vec![Allow::ANY],
            key: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Links {
    /// The autopilot: commands and setpoints go here.
    pub autopilot: Link,
    /// More links (ground station, traffic injector): reports are sent to them; commands go
    /// to the autopilot only.
    pub extra: Vec<Link>,
}

impl Links {
    /// Every link, the autopilot's first (the shell's link index).
    pub fn all(&self) -> impl Iterator<Item = &Link> {
        std::iter::once(&self.autopilot).chain(&self.extra)
    }

    /// The config section of link `index` (0: the autopilot).
    pub fn section(index: usize) -> Cow<'static, str> {
        match index {
            0 => "links.autopilot".into(),
            i => format!("links.extra[{}]", i - 1).into(),
        }
    }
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
    /// On SIGTERM/SIGINT with an intruder within the detection range while avoiding: go on
    /// avoiding at most this long, handing back to the mission when the policy releases,
    /// else hold (AUTO.LOITER) where the manoeuvre brought us. 0: hold at once.
    pub shutdown_finish_s: f64,
    pub shutdown_timeout_s: f64,
    /// Ask PX4 to stream CURRENT_MODE this often, Hz (0: rely on the 1 Hz HEARTBEAT).
    pub mode_rate_hz: f64,
    /// When PX4 refuses OFFBOARD (every attempt): hand PX4 to this mode instead of leaving
    /// the mission to fly on into the intruder; back to the mission when clear.
    pub denied_mode: Fallback,
    /// With `denied_mode = "loiter"`, move this far sideways (DO_REPOSITION), to the side
    /// the policy was turning, m (0: hover where it is).
    pub denied_sidestep_m: f64,
    /// The policy's release hands back only once no intruder within this range is closing
    /// in; until then the vehicle holds the end of its last step, m (0: hand back at once).
    pub release_clear_m: f64,
    /// After handing back, do not take control again for this long unless a threat is
    /// nearer than the nearest intruder was at the hand-back, s.
    pub reengage_holdoff_s: f64,
    /// Stream "hold here" setpoints (ignored by PX4 outside OFFBOARD) while an intruder is
    /// this near, so that an engagement needs no pre-stream, m (0: never).
    pub warm_range_m: f64,
}

/// The altitude a 3-D policy's descent stops at (plane policies never change altitude):
/// never below `min_height_m` above home, and never more than `max_below_mission_m` below
/// the altitude the mission flew at when the daemon took over. A mission flown lower than
/// `min_height_m` is never descended from: the floor is then the mission's altitude.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Floor {
    /// Height above home (HOME_POSITION; PX4's local origin until it is heard), m.
    pub min_height_m: f64,
    /// How far below the mission's altitude a descent may go, m.
    pub max_below_mission_m: f64,
}

impl Default for Floor {
    fn default() -> Self {
        Floor {
            min_height_m: 5.0,
            max_below_mission_m: 10.0,
        }
    }
}

impl Floor {
    /// The floor's height above home for a mission flown `mission_m` above home.
    pub fn height_m(&self, mission_m: f64) -> f64 {
        mission_m.min(self.min_height_m.max(mission_m - self.max_below_mission_m))
    }
}

/// What the start-up check of PX4's failsafe settings lets pass (docs/safety.md).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Px4 {
    /// PX4 parameters whose hazard the operator accepts (`COM_OBL_RC_ACT`, `COM_OF_LOSS_T`,
    /// `NAV_TRAFF_AVOID`): the daemon still says it at every start, but takes control.
    pub accept: Vec<String>,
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
    pub floor: Floor,
    pub px4: Px4,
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
            floor: Floor::default(),
            px4: Px4::default(),
            watchdog: Watchdog::default(),
            recorder: Recorder::default(),
            log: Log::default(),
        }
    }
}

impl Default for Links {
    fn default() -> Self {
        Links {
            autopilot: Link {
                address: "udpin:127.0.0.1:14540".into(),
                ..Link::default()
            },
            extra: vec![],
        }
    }
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            file: "policies/3d.json".into(),
            model: "config/model-3d.toml".into(),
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
            shutdown_finish_s: 20.0,
            shutdown_timeout_s: 3.0,
            mode_rate_hz: 10.0,
            denied_mode: Fallback::Loiter,
            denied_sidestep_m: 5.0,
            release_clear_m: 10.0,
            reengage_holdoff_s: 2.0,
            warm_range_m: 15.0,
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

type Check = Result<(), (Cow<'static, str>, &'static str, String)>;

fn positive(section: &'static str, key: &'static str, v: f64) -> Check {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((
            section.into(),
            key,
            format!("{v} must be a positive, finite number"),
        ))
    }
}

fn within(section: &'static str, key: &'static str, v: f64, lo: f64, hi: f64) -> Check {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err((
            section.into(),
            key,
            format!("{v} must be between {lo} and {hi}"),
        ))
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

/// The host a `udpin:`/`tcpin:` address listens on (`None` for the other kinds).
fn listen_host(address: &str) -> Option<&str> {
    let (protocol, rest) = address.split_once(':')?;
    let (host, _) = rest.rsplit_once(':')?;
    matches!(protocol, "udpin" | "tcpin").then_some(host)
}

fn is_wildcard(host: &str) -> bool {
    matches!(host, "0.0.0.0" | "::" | "[::]")
}

fn is_loopback(host: &str) -> bool {
    host == "localhost"
        || host
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

impl DaemonConfig {
    /// Reads, parses and validates `path`, and reads the key file of every link that signs.
    pub fn load(path: &Path) -> Result<DaemonConfig, ConfigError> {
        let source = Source::read(path)?;
        let mut config: DaemonConfig = source.parse()?;
        config
            .validate()
            .map_err(|(section, key, message)| source.invalid(&section, key, message))?;
        let links = std::iter::once(&mut config.links.autopilot).chain(&mut config.links.extra);
        for (index, link) in links.enumerate() {
            if link.signing != Signing::Off {
                let key = Key::read(&link.key_file)
                    .map_err(|m| source.invalid(&Links::section(index), "key_file", m))?;
                link.key = Some(key);
            }
        }
        Ok(config)
    }

    /// What is allowed but probably not meant: listening beyond this machine without
    /// requiring signatures, a key file that is not used.
    pub fn warnings(&self) -> Vec<String> {
        let mut warnings = vec![];
        for (index, link) in self.links.all().enumerate() {
            let section = Links::section(index);
            if let Some(host) = listen_host(&link.address) {
                if !is_loopback(host) && link.signing != Signing::Require {
                    warnings.push(format!(
                        "{section}.address: {} listens beyond this machine and signing is not \"require\": \
                         anyone on that network can send to the daemon (docs/safety.md)",
                        link.address
                    ));
                }
            }
            if link.signing == Signing::Off && !link.key_file.as_os_str().is_empty() {
                warnings.push(format!("{section}.key_file: ignored, signing is \"off\""));
            }
        }
        warnings
    }

    fn validate_link(&self, section: Cow<'static, str>, link: &Link) -> Check {
        let fail = |key, message: String| Err((section.clone(), key, message));
        if link.address.is_empty() {
            return fail(
                "address",
                "a link address is required, e.g. \"udpin:127.0.0.1:14541\"".into(),
            );
        }
        if let Err(m) = check_address(&link.address) {
            return fail("address", m);
        }
        if listen_host(&link.address).is_some_and(is_wildcard) && link.signing != Signing::Require {
            return fail(
                "address",
                format!(
                    "{:?} listens on every interface: anyone on any network this computer joins \
                     could send as the autopilot; listen on 127.0.0.1 (or one interface's address), \
                     or set signing = \"require\"",
                    link.address
                ),
            );
        }
        if link.signing != Signing::Off && link.key_file.as_os_str().is_empty() {
            return fail(
                "key_file",
                format!(
                    "signing = {:?} needs a key file (32 bytes shared with the autopilot: docs/safety.md)",
                    link.signing
                )
                .to_lowercase(),
            );
        }
        if section == Links::section(0) {
            let (s, c) = (self.vehicle.system_id, self.vehicle.component_id);
            for (key, list) in [
                ("telemetry_from", &link.telemetry_from),
                ("commands_from", &link.commands_from),
            ] {
                if !list.iter().any(|a| a.admits(s, c)) {
                    return fail(
                        key,
                        format!("must admit the autopilot [vehicle] {s}:{c}, or the daemon never believes it"),
                    );
                }
            }
        }
        Ok(())
    }

    /// Loads the policy and checks it against `policy.model`. A mismatch is an error unless
    /// `policy.allow_model_mismatch`, when it is returned as a warning beside the policy.
    pub fn load_policy(&self) -> anyhow::Result<(EncounterPolicy, Option<String>)> {
        let policy = EncounterPolicy::load(&self.policy.file)?;
        if self.policy.model.as_os_str().is_empty() {
            return Ok((policy, None));
        }
        let params = ModelParams::load(&self.policy.model)?;
        // Tuning may differ with allow_model_mismatch, the sensor may not: the policy's
        // observations are indices of its own sensor model.
        let (theirs, ours) = (&policy.model.params().sensor, &params.sensor);
        if theirs.observations != ours.observations {
            anyhow::bail!(
                "{}: the policy observes \"{}\" ([sensor] observations), {} says \"{}\"; a policy \
                 only flies with the sensor it was solved for (allow_model_mismatch does not \
                 cover the sensor): set [policy] model to the policy's model file",
                self.policy.file.display(),
                theirs.observations.name(),
                self.policy.model.display(),
                ours.observations.name()
            );
        }
        let dimensions = |three_d: bool| {
            if three_d {
                "3-D ([vertical]: climb, descend, hold)"
            } else {
                "plane (no [vertical])"
            }
        };
        let (theirs, ours) = (policy.model.is_3d(), params.vertical.is_some());
        if theirs != ours {
            anyhow::bail!(
                "{}: the policy was solved for a {} model, {} is a {} model; its actions only \
                 mean what they were solved for (allow_model_mismatch does not cover this): set \
                 [policy] model to the policy's model file",
                self.policy.file.display(),
                dimensions(theirs),
                self.policy.model.display(),
                dimensions(ours)
            );
        }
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
        for (index, link) in self.links.all().enumerate() {
            self.validate_link(Links::section(index), link)?;
        }
        for (section, ids) in [("identity", self.identity), ("vehicle", self.vehicle)] {
            if ids.system_id == 0 {
                return Err((
                    section.into(),
                    "system_id",
                    "0 is the broadcast id; use 1–255".into(),
                ));
            }
            if ids.component_id == 0 {
                return Err((
                    section.into(),
                    "component_id",
                    "0 is the broadcast id; use 1–255".into(),
                ));
            }
        }
        if self.identity == self.vehicle {
            return Err((
                "identity".into(),
                "component_id",
                "must differ from the vehicle's (we would read our own messages as the autopilot's)"
                    .into(),
            ));
        }
        if self.policy.file.as_os_str().is_empty() {
            return Err(("policy".into(), "file", "a policy file is required".into()));
        }
        positive("decision", "period_s", self.decision.period_s)?;
        positive("traffic", "stale_s", self.traffic.stale_s)?;
        if !(1..=4096).contains(&self.traffic.max_tracks) {
            return Err((
                "traffic".into(),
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
                "offboard".into(),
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
        within(
            "offboard",
            "shutdown_finish_s",
            o.shutdown_finish_s,
            0.0,
            300.0,
        )?;
        positive("offboard", "shutdown_timeout_s", o.shutdown_timeout_s)?;
        within("offboard", "mode_rate_hz", o.mode_rate_hz, 0.0, 50.0)?;
        within(
            "offboard",
            "release_clear_m",
            o.release_clear_m,
            0.0,
            1000.0,
        )?;
        within(
            "offboard",
            "reengage_holdoff_s",
            o.reengage_holdoff_s,
            0.0,
            60.0,
        )?;
        within("offboard", "warm_range_m", o.warm_range_m, 0.0, 1000.0)?;
        within(
            "offboard",
            "denied_sidestep_m",
            o.denied_sidestep_m,
            0.0,
            50.0,
        )?;
        let f = &self.floor;
        within("floor", "min_height_m", f.min_height_m, 0.5, 1000.0)?;
        within(
            "floor",
            "max_below_mission_m",
            f.max_below_mission_m,
            0.0,
            1000.0,
        )?;
        if let Some(unknown) = self
            .px4
            .accept
            .iter()
            .find(|name| Param::from_name(name).is_none())
        {
            let known: Vec<&str> = Param::ALL.iter().map(|p| p.name()).collect();
            return Err((
                "px4".into(),
                "accept",
                format!(
                    "`{unknown}` is not a PX4 parameter the start-up check judges; use {}",
                    known.join(", ")
                ),
            ));
        }
        let w = &self.watchdog;
        positive("watchdog", "telemetry_stale_s", w.telemetry_stale_s)?;
        positive("watchdog", "link_silent_s", w.link_silent_s)?;
        positive("watchdog", "tick_overrun_s", w.tick_overrun_s)?;
        if self.recorder.path.as_os_str().is_empty() {
            return Err(("recorder".into(), "path", "a file path is required".into()));
        }
        if self.recorder.max_bytes < 4096 {
            return Err((
                "recorder".into(),
                "max_bytes",
                format!("{} must be at least 4096", self.recorder.max_bytes),
            ));
        }
        if !(1..=100).contains(&self.recorder.keep) {
            return Err((
                "recorder".into(),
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
        c.validate().map_err(|(s, k, m)| source.invalid(&s, k, m))?;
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
        let e = parse("[links.autopilot]\naddress = \"udp:1.2.3.4\"\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("unknown protocol"), "{e}");
        let e = parse("[offboard]\nfallback_mode = \"land\"\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        let e = parse("[traffic]\nstale = 3\n").unwrap_err();
        assert!(e.message.contains("unknown field `stale`"), "{e}");
        let e = parse("[px4]\naccept = [\"COM_OBL_RC_ACTS\"]\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(
            e.message
                .contains("`COM_OBL_RC_ACTS` is not a PX4 parameter"),
            "{e}"
        );
        assert!(
            e.message
                .contains("COM_OBL_RC_ACT, COM_OF_LOSS_T, NAV_TRAFF_AVOID"),
            "{e}"
        );
        let e = parse("[offboard]\nshutdown_finish_s = 301.0\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("must be between 0 and 300"), "{e}");
    }

    #[test]
    fn links_are_checked_and_located() {
        let two = "[[links.extra]]\naddress = \"udpin:127.0.0.1:14541\"\n\
                   [[links.extra]]\naddress = \"udpin:127.0.0.1:14542\"\n";
        let c = parse(two).unwrap();
        assert_eq!(c.links.extra[1].address, "udpin:127.0.0.1:14542");
        assert_eq!(c.links.extra[1].traffic_from, vec![Allow::ANY]);
        let e = parse(&format!("{two}signing = \"always\"\n")).unwrap_err();
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(5), Some("links.extra[1].signing")),
            "{e}"
        );
        let e = parse(&format!("{two}signing = \"sign\"\n")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("links.extra[1].key_file"), "{e}");
        assert!(e.message.contains("signing = sign needs a key file"), "{e}");
        let e = parse(&format!("{two}adress = \"udpin:127.0.0.1:1\"\n")).unwrap_err();
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(5), Some("links.extra[1].adress")),
            "{e}"
        );
        assert!(e.message.contains("unknown field `adress`"), "{e}");
        let e = parse("[[links.extra]]\ntraffic_from = [\"*:*\"]\n").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("links.extra[0].address"), "{e}");
        assert!(e.message.contains("a link address is required"), "{e}");
        let e = parse("[links.autopilot]\naddress = \"udpin:0.0.0.0:14540\"\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("every interface"), "{e}");
        let e = parse(
            "[links.autopilot]\naddress = \"udpin:127.0.0.1:14540\"\ntelemetry_from = [\"2:1\"]\n",
        )
        .unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert!(
            e.message.contains("must admit the autopilot [vehicle] 1:1"),
            "{e}"
        );
        // The old single-string form is refused where it stands, saying what is expected.
        let e = parse("[links]\nautopilot = \"udpin:127.0.0.1:14540\"\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(
            e.message
                .contains("expected a link table: [links.autopilot]"),
            "{e}"
        );
    }

    #[test]
    fn allow_lists() {
        let parse_one = |t: &str| Allow::try_from(t.to_string());
        assert_eq!(parse_one("*:*"), Ok(Allow::ANY));
        let a = parse_one("1:*").unwrap();
        assert!(a.admits(1, 1) && a.admits(1, 191) && !a.admits(2, 1));
        assert_eq!(String::from(a), "1:*");
        for bad in ["1", "0:1", "1:256", "x:1", ""] {
            let e = parse_one(bad).unwrap_err();
            assert!(e.contains("expected \"SYS:COMP\""), "{bad}: {e}");
        }
        let e =
            parse("[links.autopilot]\naddress = \"udpin:127.0.0.1:1\"\ntraffic_from = [\"*\"]\n")
                .unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
    }

    #[test]
    fn listening_beyond_this_machine_is_a_warning_unless_signed() {
        let c = parse("[links.autopilot]\naddress = \"udpin:10.41.10.1:14540\"\n").unwrap();
        let w = c.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with("links.autopilot.address: udpin:10.41.10.1:14540 listens beyond"));
        assert!(DaemonConfig::default().warnings().is_empty());
        let mut signed = c.clone();
        signed.links.autopilot.signing = Signing::Require;
        signed.links.autopilot.key_file = "k".into();
        assert!(signed.warnings().is_empty());
        assert_eq!(signed.validate(), Ok(()));
        signed.links.autopilot.address = "udpin:0.0.0.0:14540".into();
        assert_eq!(
            signed.validate(),
            Ok(()),
            "a wildcard bind is allowed when signed"
        );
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
