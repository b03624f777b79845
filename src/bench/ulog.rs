//! PX4's own flight log (ULog, what PX4 writes to its SD card or `log/` folder) read into
//! the few topics `px4-cas analyze` needs, as plain rows with times in PX4 boot seconds.
//!
//! It exists so that a flight can be judged from the autopilot's side as well as from the
//! daemon's flight recorder: PX4 logs where it was, the ADS-B traffic it relayed, its mode
//! changes, the commands that asked for them and the setpoints it received. The parsing is
//! `yule_log`'s (a streaming ULog parser); this module picks the topics and fields, checks
//! that the file is complete and turns every problem into a message that says what and where.
//!
//! yule_log reads a message cut by the end of the file as if its missing bytes were zeros,
//! so before the rows are trusted the file's message framing (a 16-byte header, then
//! `[size: u16][type: u8][size bytes]` per message) is walked to check that the last
//! message is whole.

use std::collections::BTreeSet;

use yule_log::builder::ULogParserBuilder;
use yule_log::model::inst::{FieldValue, Format};
use yule_log::model::msg::UlogMessage;
use yule_log::model::CCharSlice as _;

/// A ULog starts with these bytes ("ULog", then 0x01 0x12 0x35), then a version byte.
pub const MAGIC: [u8; 7] = [b'U', b'L', b'o', b'g', 0x01, 0x12, 0x35];
/// The ULog file header: the magic, the version byte, the u64 start time.
const HEADER_LEN: usize = 16;

/// Whether `bytes` start like a ULog.
pub fn is_ulog(bytes: &[u8]) -> bool {
    bytes.starts_with(&MAGIC)
}

/// The topics read; the parser skips every other topic's data without decoding it.
const TOPICS: [&str; 10] = [
    "vehicle_global_position",
    "vehicle_local_position",
    "transponder_report",
    "vehicle_status",
    "vehicle_command",
    "vehicle_command_ack",
    "trajectory_setpoint",
    "home_position",
    "navigator_mission_item",
    "offboard_control_mode",
];

/// Own position from `vehicle_global_position`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlobalPosition {
    pub t_s: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Above mean sea level, m.
    pub alt_m: f64,
}

/// Own position and velocity from `vehicle_local_position` (PX4's NED about the EKF origin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalPosition {
    pub t_s: f64,
    pub north_m: f64,
    pub east_m: f64,
    pub down_m: f64,
    pub north_mps: f64,
    pub east_mps: f64,
}

/// One ADS-B report PX4 relayed (`transponder_report`).
#[derive(Clone, Debug, PartialEq)]
pub struct TransponderReport {
    pub t_s: f64,
    pub icao: u32,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// The reported altitude, m (geometric or barometric, as `altitude_type` says).
    pub altitude_m: f64,
    /// Course over ground, rad from North, clockwise.
    pub heading_rad: f64,
    pub callsign: String,
}

/// `vehicle_status.nav_state` at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavState {
    pub t_s: f64,
    pub nav_state: u8,
}

/// A command PX4's commander received or issued (`vehicle_command`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleCommand {
    pub t_s: f64,
    pub command: u32,
    pub param1: f64,
    pub param2: f64,
    pub param3: f64,
    pub source_system: u8,
    pub source_component: u16,
    /// Came in over MAVLink (or uXRCE-DDS), not from PX4's own modules.
    pub from_external: bool,
}

/// PX4's answer to a command (`vehicle_command_ack`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandAck {
    pub t_s: f64,
    pub command: u32,
    pub result: u8,
    pub target_system: u8,
    pub target_component: u16,
}

/// A `trajectory_setpoint`: what the position controller was asked to fly (from an offboard
/// controller while in OFFBOARD, from PX4's flight tasks otherwise). NaN where unused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectorySetpoint {
    pub t_s: f64,
    /// NED, m.
    pub position_m: [f64; 3],
    /// NED, m/s.
    pub velocity_mps: [f64; 3],
    pub yaw_rad: f64,
}

/// `home_position`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Home {
    pub t_s: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub valid: bool,
}

/// The mission item the navigator is flying (`navigator_mission_item`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MissionItem {
    pub t_s: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// MAV_CMD of the item (16: NAV_WAYPOINT).
    pub nav_cmd: u16,
}

/// A text PX4 logged (its own modules' messages and the STATUSTEXTs it received).
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedText {
    pub t_s: f64,
    pub text: String,
}

/// The rows of the topics `analyze` needs, each in log order.
#[derive(Clone, Debug, Default)]
pub struct FlightLog {
    pub global: Vec<GlobalPosition>,
    pub local: Vec<LocalPosition>,
    pub transponders: Vec<TransponderReport>,
    pub status: Vec<NavState>,
    pub commands: Vec<VehicleCommand>,
    pub acks: Vec<CommandAck>,
    pub setpoints: Vec<TrajectorySetpoint>,
    /// Times of `offboard_control_mode` messages: PX4 publishes one per offboard setpoint it
    /// receives, in any mode, so they show the stream as PX4 saw it.
    pub offboard_stream_s: Vec<f64>,
    pub homes: Vec<Home>,
    pub mission_items: Vec<MissionItem>,
    pub texts: Vec<LoggedText>,
    /// Data messages of the topics above that were read.
    pub messages: usize,
    /// Topics the log subscribed to, all of them.
    pub topics: BTreeSet<String>,
    /// Last timestamp seen, s.
    pub end_s: f64,
}

/// One logged message's fields, by name.
struct Row<'a> {
    topic: &'a str,
    data: &'a Format,
}

fn scalar(value: &FieldValue) -> Option<f64> {
    use FieldValue::*;
    Some(match *value {
        ScalarU8(x) => x.into(),
        ScalarU16(x) => x.into(),
        ScalarU32(x) => x.into(),
        ScalarU64(x) => x as f64,
        ScalarI8(x) => x.into(),
        ScalarI16(x) => x.into(),
        ScalarI32(x) => x.into(),
        ScalarI64(x) => x as f64,
        ScalarF32(x) => x.into(),
        ScalarF64(x) => x,
        ScalarBool(x) => u8::from(x).into(),
        _ => return None,
    })
}

impl Row<'_> {
    fn value(&self, field: &str) -> Option<&FieldValue> {
        self.data
            .fields
            .iter()
            .find(|f| &*f.name == field)
            .map(|f| &f.value)
    }

    fn missing(&self, field: &str, what: &str) -> String {
        format!(
            "topic {} has no {what} field {field:?} (a PX4 version whose messages differ?)",
            self.topic
        )
    }

    /// A numeric field that must be there.
    fn num(&self, field: &str) -> Result<f64, String> {
        self.value(field)
            .and_then(scalar)
            .ok_or_else(|| self.missing(field, "numeric"))
    }

    /// A numeric field that older PX4 versions lack.
    fn opt(&self, field: &str) -> Option<f64> {
        self.value(field).and_then(scalar)
    }

    fn vec3(&self, field: &str) -> Result<[f64; 3], String> {
        match self.value(field) {
            Some(FieldValue::ArrayF32(v)) if v.len() == 3 => {
                Ok([v[0].into(), v[1].into(), v[2].into()])
            }
            _ => Err(self.missing(field, "float[3]")),
        }
    }

    fn text(&self, field: &str) -> String {
        match self.value(field) {
            Some(FieldValue::ArrayChar(chars)) => chars.to_string_lossy_trimmed(),
            _ => String::new(),
        }
    }
}

/// `x` as an integer type, saturating (fields are read as f64 whatever their type).
fn int<T: TryFrom<u64> + Default>(x: f64) -> T {
    T::try_from(x as u64).unwrap_or_default()
}

/// PX4's log texts carry ANSI colours and trailing tabs; the timeline wants the words.
fn plain_text(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            // CSI: ESC '[' parameters, ended by a letter.
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else if !c.is_control() || c == ' ' {
            out.push(c);
        }
    }
    out.trim().to_string()
}

/// Where the last whole message ends, walking the framing from the header up to `limit`;
/// an error says where the file was cut.
fn check_framing(bytes: &[u8], limit: usize) -> Result<(), String> {
    let mut at = HEADER_LEN;
    while at < limit {
        let Some(head) = bytes.get(at..at + 3) else {
            return Err(cut_message(at, limit));
        };
        let size = usize::from(u16::from_le_bytes([head[0], head[1]]));
        if at + 3 + size > limit {
            return Err(cut_message(at, limit));
        }
        at += 3 + size;
    }
    Ok(())
}

fn cut_message(at: usize, len: usize) -> String {
    format!(
        "the ULog is truncated: its last message, at byte {at}, runs past the end of the file \
         ({len} bytes); expected a complete ULog (was the log still being written, or the \
         copy cut short?)"
    )
}

impl FlightLog {
    fn add(&mut self, t_s: f64, row: &Row, multi_id: Option<u8>) -> Result<(), String> {
        let first_instance = multi_id.is_none_or(|m| m == 0);
        match row.topic {
            "vehicle_global_position" if first_instance => {
                let valid = row.opt("lat_lon_valid").is_none_or(|v| v != 0.0);
                let (lat_deg, lon_deg) = (row.num("lat")?, row.num("lon")?);
                if valid && lat_deg.is_finite() && lon_deg.is_finite() {
                    self.global.push(GlobalPosition {
                        t_s,
                        lat_deg,
                        lon_deg,
                        alt_m: row.num("alt")?,
                    });
                }
            }
            "vehicle_local_position" if first_instance => {
                let valid = row.opt("xy_valid").is_none_or(|v| v != 0.0);
                let p = LocalPosition {
                    t_s,
                    north_m: row.num("x")?,
                    east_m: row.num("y")?,
                    down_m: row.num("z")?,
                    north_mps: row.num("vx")?,
                    east_mps: row.num("vy")?,
                };
                if valid && p.north_m.is_finite() && p.east_m.is_finite() {
                    self.local.push(p);
                }
            }
            "transponder_report" => {
                let report = TransponderReport {
                    t_s,
                    icao: int(row.num("icao_address")?),
                    lat_deg: row.num("lat")?,
                    lon_deg: row.num("lon")?,
                    altitude_m: row.num("altitude")?,
                    heading_rad: row.num("heading")?,
                    callsign: row.text("callsign"),
                };
                // PX4 logs an all-zero placeholder at t = 0.
                let placeholder = report.icao == 0
                    || (report.lat_deg == 0.0 && report.lon_deg == 0.0)
                    || !report.lat_deg.is_finite()
                    || !report.lon_deg.is_finite();
                if !placeholder {
                    self.transponders.push(report);
                }
            }
            "vehicle_status" if first_instance => self.status.push(NavState {
                t_s,
                nav_state: int(row.num("nav_state")?),
            }),
            "vehicle_command" if first_instance => {
                let source_component: u16 = int(row.num("source_component")?);
                self.commands.push(VehicleCommand {
                    t_s,
                    command: int(row.num("command")?),
                    param1: row.num("param1")?,
                    param2: row.num("param2")?,
                    param3: row.num("param3")?,
                    source_system: int(row.num("source_system")?),
                    source_component,
                    // Before the field existed, PX4's own modules sent as component 1.
                    from_external: row
                        .opt("from_external")
                        .map_or(source_component != 1, |v| v != 0.0),
                });
            }
            "vehicle_command_ack" if first_instance => self.acks.push(CommandAck {
                t_s,
                command: int(row.num("command")?),
                result: int(row.num("result")?),
                target_system: int(row.num("target_system")?),
                target_component: int(row.num("target_component")?),
            }),
            "trajectory_setpoint" if first_instance => self.setpoints.push(TrajectorySetpoint {
                t_s,
                position_m: row.vec3("position")?,
                velocity_mps: row.vec3("velocity")?,
                yaw_rad: row.num("yaw")?,
            }),
            "offboard_control_mode" if first_instance => self.offboard_stream_s.push(t_s),
            "home_position" if first_instance => self.homes.push(Home {
                t_s,
                lat_deg: row.num("lat")?,
                lon_deg: row.num("lon")?,
                alt_m: row.num("alt")?,
                valid: row.opt("valid_hpos").is_none_or(|v| v != 0.0),
            }),
            "navigator_mission_item" if first_instance => self.mission_items.push(MissionItem {
                t_s,
                lat_deg: row.num("latitude")?,
                lon_deg: row.num("longitude")?,
                nav_cmd: int(row.num("nav_cmd")?),
            }),
            _ => return Ok(()),
        }
        self.messages += 1;
        Ok(())
    }
}

/// Reads the topics `analyze` needs from the bytes of a ULog file.
///
/// yule_log unwraps on some malformed files (a format definition whose array size does not
/// fit a `usize`); such a panic is caught here and returned as an error like any other, so a
/// broken file never ends the program (the binary also keeps the panic hook quiet meanwhile).
pub fn read(bytes: &[u8]) -> Result<FlightLog, String> {
    std::panic::catch_unwind(|| read_topics(bytes)).unwrap_or_else(|payload| {
        let why = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("no reason given");
        Err(format!(
            "not a readable ULog: the ULog parser gave up on it ({why})"
        ))
    })
}

fn read_topics(bytes: &[u8]) -> Result<FlightLog, String> {
    if !is_ulog(bytes) {
        return Err("not a ULog: it does not start with the ULog magic bytes".into());
    }
    if bytes.len() < HEADER_LEN {
        return Err(cut_message(0, bytes.len()));
    }
    let parser = ULogParserBuilder::new(bytes)
        .set_subscription_allow_list(TOPICS)
        .build()
        .map_err(|e| format!("not a readable ULog: {e}"))?;
    let mut log = FlightLog::default();
    // A crash dump appended to the log starts at the first non-zero offset.
    let mut limit = bytes.len();
    for message in parser {
        let message = message.map_err(|e| {
            // A cut file makes the parser read garbage: say what happened, not what it read.
            check_framing(bytes, limit).err().unwrap_or_else(|| {
                format!(
                    "not a readable ULog after {} data messages: {e}",
                    log.messages
                )
            })
        })?;
        match message {
            UlogMessage::FlagBits(flags) if flags.has_data_appended() => {
                if let Some(&offset) = flags.appended_data_offsets.iter().find(|&&o| o > 0) {
                    limit = limit.min(usize::try_from(offset).unwrap_or(usize::MAX));
                }
            }
            UlogMessage::AddSubscription(sub) => {
                log.topics.insert(sub.message_name);
            }
            UlogMessage::LoggedData(data) => {
                let t_s = data.timestamp as f64 / 1e6;
                log.end_s = log.end_s.max(t_s);
                let row = Row {
                    topic: &data.data.name,
                    data: &data.data,
                };
                log.add(t_s, &row, data.data.multi_id_index).map_err(|e| {
                    check_framing(bytes, limit)
                        .err()
                        .unwrap_or(format!("at {t_s:.3} s: {e}"))
                })?;
            }
            UlogMessage::LoggedString(s) | UlogMessage::TaggedLoggedString(s) => {
                let t_s = s.timestamp as f64 / 1e6;
                log.texts.push(LoggedText {
                    t_s,
                    text: plain_text(&s.msg),
                });
            }
            _ => {}
        }
    }
    check_framing(bytes, limit)?;
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_and_tabs_leave_the_logged_texts() {
        assert_eq!(
            plain_text("\u{1b}[32mReady for takeoff!\u{1b}[0m"),
            "Ready for takeoff!"
        );
        assert_eq!(
            plain_text("[navigator] Executing Mission\t"),
            "[navigator] Executing Mission"
        );
    }

    #[test]
    fn framing_finds_a_message_cut_by_the_end_of_the_file() {
        let mut bytes = MAGIC.to_vec();
        bytes.resize(HEADER_LEN, 0);
        // One whole message: 2 bytes of payload.
        bytes.extend([2, 0, b'B', 7, 7]);
        assert_eq!(check_framing(&bytes, bytes.len()), Ok(()));
        // A second whose payload is cut, then one whose header is.
        bytes.extend([4, 0, b'D', 1]);
        let e = check_framing(&bytes, bytes.len()).unwrap_err();
        assert!(e.contains("truncated") && e.contains("byte 21"), "{e}");
        bytes.truncate(22);
        assert!(check_framing(&bytes, bytes.len()).is_err());
    }

    #[test]
    fn what_is_not_a_ulog_is_refused_by_name() {
        assert!(read(b"{\"t_s\":0}").unwrap_err().contains("magic"));
        assert!(read(&MAGIC).unwrap_err().contains("truncated"));
    }
}
