//! What PX4 would do without us: its failsafe settings, read at start and judged.
//!
//! While the daemon holds OFFBOARD, PX4 alone decides what happens if the daemon dies: after
//! `COM_OF_LOSS_T` without a setpoint it switches to what `COM_OBL_RC_ACT` says. On real PX4
//! SITL the default (0, Position) without an RC descended blind at 0.7 m/s and landed under
//! the intruder's path (docs/safety.md); `NAV_TRAFF_AVOID` 2–4 makes PX4 take the vehicle
//! away from us on the same traffic. So at start (and after an autopilot reboot) the daemon
//! reads the three parameters (PARAM_REQUEST_READ, retried) and learns from SYS_STATUS
//! whether an RC is connected, then names every setting under which losing it would make
//! PX4 descend blind, fly on or fight it. Each such [`Hazard`] is said on STATUSTEXT and in
//! the log, and keeps the daemon from taking control unless `px4.accept` lists the
//! parameter. A value PX4 does not give (no answer after the retries, or one we do not
//! know) is said too, but blocks nothing: the check must not make the daemon blind.
//!
//! PARAM_VALUE arriving later (PX4 broadcasts one when a ground station changes a
//! parameter) and every SYS_STATUS update the judgement at once.

use mavlink::dialects::common::{
    MavMessage, MavParamType, MavSysStatusSensor, PARAM_REQUEST_READ_DATA,
};

/// The parameters read, by their PX4 names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    /// What PX4 switches to when the offboard stream is lost.
    ComOblRcAct,
    /// How long the stream may be silent before PX4 calls it lost, s.
    ComOfLossT,
    /// What PX4's own traffic avoidance does on a conflict.
    NavTraffAvoid,
}

impl Param {
    pub const ALL: [Param; 3] = [Param::ComOblRcAct, Param::ComOfLossT, Param::NavTraffAvoid];

    pub fn name(self) -> &'static str {
        match self {
            Param::ComOblRcAct => "COM_OBL_RC_ACT",
            Param::ComOfLossT => "COM_OF_LOSS_T",
            Param::NavTraffAvoid => "NAV_TRAFF_AVOID",
        }
    }

    pub fn from_name(name: &str) -> Option<Param> {
        Param::ALL.into_iter().find(|p| p.name() == name)
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// PARAM_REQUEST_READ for one parameter at most this many times...
pub const REQUEST_ATTEMPTS: u32 = 3;
/// ...this far apart, s; then its value counts as unknown. SYS_STATUS (PX4 streams it at
/// 1 Hz or faster) has as long from the first request.
pub const REQUEST_INTERVAL_S: f64 = 0.5;

/// A setting under which losing the daemon mid-avoidance ends badly.
#[derive(Clone, Debug, PartialEq)]
pub struct Hazard {
    pub param: Param,
    /// What PX4 would do, for the STATUSTEXT and the log.
    pub text: String,
}

/// What the check found, for `run --json`: each value as PX4 gave it (`null`: not given).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SettingsReport {
    #[serde(rename = "COM_OBL_RC_ACT")]
    pub com_obl_rc_act: Option<f64>,
    #[serde(rename = "COM_OF_LOSS_T")]
    pub com_of_loss_t: Option<f64>,
    #[serde(rename = "NAV_TRAFF_AVOID")]
    pub nav_traff_avoid: Option<f64>,
    pub rc: Option<bool>,
    /// The parameters with a hazard.
    pub hazards: Vec<&'static str>,
}

/// One parameter's read state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Read {
    value: Option<f64>,
    sent: u32,
    next_s: f64,
}

/// The check's state: values and RC presence as PX4 last gave them.
#[derive(Clone, Debug, Default)]
pub struct Px4Settings {
    /// When the first requests went out; `None` until the autopilot is heard.
    started_s: Option<f64>,
    reads: [Read; 3],
    /// An RC (manual control) is present and healthy, from SYS_STATUS.
    rc: Option<bool>,
    /// The longest gap between setpoints the daemon itself lets pass (its loop-overrun
    /// watchdog plus one setpoint period), s: PX4 must wait longer before it calls the
    /// stream lost.
    tolerated_gap_s: f64,
}

impl Px4Settings {
    pub fn new(tolerated_gap_s: f64) -> Px4Settings {
        Px4Settings {
            tolerated_gap_s,
            ..Px4Settings::default()
        }
    }

    /// Forgets everything (the autopilot rebooted): the check runs again.
    pub fn restart(&mut self) {
        *self = Px4Settings::new(self.tolerated_gap_s);
    }

    /// The requests due at `now_s` (the first ones once called), for the autopilot
    /// `(system, component)`.
    pub fn requests(&mut self, now_s: f64, target: (u8, u8)) -> Vec<MavMessage> {
        self.started_s.get_or_insert(now_s);
        let mut due = Vec::new();
        for param in Param::ALL {
            let read = &mut self.reads[param.index()];
            if read.value.is_some() || read.sent >= REQUEST_ATTEMPTS || now_s < read.next_s {
                continue;
            }
            read.sent += 1;
            read.next_s = now_s + REQUEST_INTERVAL_S;
            due.push(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: target.0,
                target_component: target.1,
                param_id: param.name().into(),
            }));
        }
        due
    }

    /// Takes in a message from the autopilot; true if it changed what we know.
    pub fn update(&mut self, message: &MavMessage) -> bool {
        match message {
            MavMessage::PARAM_VALUE(p) => {
                let Some(param) = p.param_id.to_str().ok().and_then(Param::from_name) else {
                    return false;
                };
                let Some(value) = param_value(p.param_value, p.param_type) else {
                    return false;
                };
                let read = &mut self.reads[param.index()];
                let changed = read.value != Some(value);
                read.value = Some(value);
                changed
            }
            MavMessage::SYS_STATUS(s) => {
                let rc = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER;
                let present = s.onboard_control_sensors_present.contains(rc)
                    && s.onboard_control_sensors_health.contains(rc);
                let changed = self.rc != Some(present);
                self.rc = Some(present);
                changed
            }
            _ => false,
        }
    }

    /// True until every parameter is answered or given up on and RC presence is known or
    /// its time is up: what the daemon waits for before it first says where it stands.
    pub fn pending(&self, now_s: f64) -> bool {
        let Some(started_s) = self.started_s else {
            return true;
        };
        let given_up = |r: &Read| r.sent >= REQUEST_ATTEMPTS && now_s >= r.next_s;
        let rc_due = started_s + f64::from(REQUEST_ATTEMPTS) * REQUEST_INTERVAL_S;
        self.reads.iter().any(|r| r.value.is_none() && !given_up(r))
            || (self.rc.is_none() && now_s < rc_due)
    }

    pub fn value(&self, param: Param) -> Option<f64> {
        self.reads[param.index()].value
    }

    pub fn rc(&self) -> Option<bool> {
        self.rc
    }

    pub fn report(&self) -> SettingsReport {
        SettingsReport {
            com_obl_rc_act: self.value(Param::ComOblRcAct),
            com_of_loss_t: self.value(Param::ComOfLossT),
            nav_traff_avoid: self.value(Param::NavTraffAvoid),
            rc: self.rc,
            hazards: self.hazards().iter().map(|h| h.param.name()).collect(),
        }
    }

    /// The settings under which losing the daemon mid-avoidance would make PX4 descend
    /// blind, fly on or fight it.
    pub fn hazards(&self) -> Vec<Hazard> {
        let mut found = Vec::new();
        let mut hazard = |param: Param, text: String| found.push(Hazard { param, text });
        if let Some(v) = self.value(Param::ComOblRcAct) {
            let needs_rc = |name: &str| {
                format!("COM_OBL_RC_ACT={v} ({name}) without RC: losing px4-cas, PX4 descends blind and lands; set 5 (Hold)")
            };
            match (v as i64, self.rc) {
                (0, Some(false)) => hazard(Param::ComOblRcAct, needs_rc("Position")),
                (1, Some(false)) => hazard(Param::ComOblRcAct, needs_rc("Altitude")),
                (2, Some(false)) => hazard(Param::ComOblRcAct, needs_rc("Stabilized")),
                (3, _) => hazard(Param::ComOblRcAct, "COM_OBL_RC_ACT=3 (Return): losing px4-cas, PX4 flies home through the traffic; set 5 (Hold)".into()),
                (4, _) => hazard(Param::ComOblRcAct, "COM_OBL_RC_ACT=4 (Land): losing px4-cas, PX4 lands under the traffic; set 5 (Hold)".into()),
                (6, _) => hazard(Param::ComOblRcAct, "COM_OBL_RC_ACT=6 (Terminate): losing px4-cas, PX4 cuts the motors; set 5 (Hold)".into()),
                (7, _) => hazard(Param::ComOblRcAct, "COM_OBL_RC_ACT=7 (Disarm): losing px4-cas, PX4 disarms in the air; set 5 (Hold)".into()),
                _ => {}
            }
        }
        if let Some(v) = self.value(Param::ComOfLossT) {
            // The value came as an f32: 0.35 is 0.349999994.
            if v < self.tolerated_gap_s - 1e-6 {
                hazard(
                    Param::ComOfLossT,
                    format!(
                        "COM_OF_LOSS_T={v} s is under the {:.2} s gap px4-cas tolerates: PX4 can leave OFFBOARD mid-avoidance; set 1.0",
                        self.tolerated_gap_s
                    ),
                );
            }
        }
        if let Some(v) = self.value(Param::NavTraffAvoid) {
            let action = match v as i64 {
                2 => Some("Return"),
                3 => Some("Land"),
                4 => Some("Hold"),
                _ => None,
            };
            if let Some(action) = action {
                hazard(
                    Param::NavTraffAvoid,
                    format!("NAV_TRAFF_AVOID={v} ({action}): PX4's own traffic avoidance takes the vehicle from px4-cas; set 0 or 1"),
                );
            }
        }
        found
    }

    /// What the check could not tell (no answer, a value we do not know, RC presence
    /// unknown where it matters), once it is no longer pending; says so but blocks nothing.
    pub fn unknowns(&self, now_s: f64) -> Vec<String> {
        if self.pending(now_s) {
            return Vec::new();
        }
        let mut said = Vec::new();
        for param in Param::ALL {
            if self.value(param).is_none() {
                said.push(format!(
                    "PX4 did not give {} ({REQUEST_ATTEMPTS} requests): cannot tell what it does if px4-cas stops",
                    param.name()
                ));
            }
        }
        match (self.value(Param::ComOblRcAct).map(|v| v as i64), self.rc) {
            (Some(v @ 0..=2), None) => said.push(format!(
                "COM_OBL_RC_ACT={v} is safe only with an RC, and PX4 did not say whether one is connected"
            )),
            (Some(v), _) if !(0..=7).contains(&v) => {
                said.push(format!("COM_OBL_RC_ACT={v} is not a value px4-cas knows"))
            }
            _ => {}
        }
        said
    }
}

/// A PARAM_VALUE's value. PX4 sends integer parameters "bytewise" (the integer's bytes in
/// the float's place, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); autopilots that cast
/// instead (C-cast encoding) send the integer as a float. Both are read: a bytewise
/// reading that is not a small integer, of a float that is a whole number, is a C cast.
/// `None` for a non-finite float or a type that carries no number here.
fn param_value(value: f32, kind: MavParamType) -> Option<f64> {
    let bits = value.to_bits();
    let bytewise: i64 = match kind {
        MavParamType::MAV_PARAM_TYPE_REAL32 => {
            return value.is_finite().then_some(f64::from(value))
        }
        MavParamType::MAV_PARAM_TYPE_UINT8 => i64::from(bits as u8),
        MavParamType::MAV_PARAM_TYPE_INT8 => i64::from(bits as u8 as i8),
        MavParamType::MAV_PARAM_TYPE_UINT16 => i64::from(bits as u16),
        MavParamType::MAV_PARAM_TYPE_INT16 => i64::from(bits as u16 as i16),
        MavParamType::MAV_PARAM_TYPE_UINT32 => i64::from(bits),
        MavParamType::MAV_PARAM_TYPE_INT32 => i64::from(bits as i32),
        _ => return None,
    };
    const SMALL: i64 = 1 << 24;
    if bytewise.abs() < SMALL || !(value.is_finite() && value.fract() == 0.0) {
        Some(bytewise as f64)
    } else {
        Some(f64::from(value))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{PARAM_VALUE_DATA, SYS_STATUS_DATA};

    /// PARAM_VALUE as PX4 sends it: integers bytewise, COM_OF_LOSS_T as a float.
    fn px4_param(param: Param, value: f64) -> MavMessage {
        let (param_value, param_type) = match param {
            Param::ComOfLossT => (value as f32, MavParamType::MAV_PARAM_TYPE_REAL32),
            _ => (
                f32::from_bits(value as i32 as u32),
                MavParamType::MAV_PARAM_TYPE_INT32,
            ),
        };
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value,
            param_count: 916,
            param_index: 0,
            param_id: param.name().into(),
            param_type,
        })
    }

    /// SYS_STATUS as PX4 SITL sent it (../shared/fixtures, no RC: the receiver enabled but
    /// neither present nor healthy), with or without the RC bits set.
    fn sys_status(rc: bool) -> MavMessage {
        let bits = |word: u32| {
            let receiver = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_RC_RECEIVER.bits();
            MavSysStatusSensor::from_bits_retain(if rc { word | receiver } else { word })
        };
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: bits(0x0300_402f),
            onboard_control_sensors_enabled: bits(0x0301_402f),
            onboard_control_sensors_health: bits(0x0320_883f),
            ..SYS_STATUS_DATA::default()
        })
    }

    fn answered(com_obl_rc_act: f64, of_loss_s: f64, traff: f64, rc: bool) -> Px4Settings {
        let mut s = Px4Settings::new(0.35);
        assert_eq!(s.requests(0.0, (1, 1)).len(), 3);
        for (param, v) in [
            (Param::ComOblRcAct, com_obl_rc_act),
            (Param::ComOfLossT, of_loss_s),
            (Param::NavTraffAvoid, traff),
        ] {
            assert!(s.update(&px4_param(param, v)));
        }
        assert!(s.update(&sys_status(rc)));
        assert!(!s.pending(0.01));
        s
    }

    fn flagged(s: &Px4Settings) -> Vec<Param> {
        s.hazards().iter().map(|h| h.param).collect()
    }

    #[test]
    fn px4_defaults_without_rc_descend_blind() {
        let s = answered(0.0, 1.0, 1.0, false);
        let hazards = s.hazards();
        assert_eq!(flagged(&s), [Param::ComOblRcAct]);
        assert!(
            hazards[0].text.contains("descends blind"),
            "{}",
            hazards[0].text
        );
        assert!(s.unknowns(0.01).is_empty());
    }

    #[test]
    fn hold_is_silent_and_position_with_an_rc_is_too() {
        assert!(answered(5.0, 1.0, 1.0, false).hazards().is_empty());
        assert!(answered(0.0, 1.0, 0.0, true).hazards().is_empty());
    }

    #[test]
    fn every_action_that_flies_on_or_falls_is_named() {
        for v in [3.0, 4.0, 6.0, 7.0] {
            assert_eq!(
                flagged(&answered(v, 1.0, 1.0, true)),
                [Param::ComOblRcAct],
                "{v}"
            );
        }
    }

    #[test]
    fn a_short_loss_timeout_and_px4s_own_avoidance_are_hazards() {
        let s = answered(5.0, 0.2, 2.0, false);
        assert_eq!(flagged(&s), [Param::ComOfLossT, Param::NavTraffAvoid]);
        assert!(s.hazards()[1].text.contains("(Return)"));
        assert!(answered(5.0, 0.35, 1.0, false).hazards().is_empty());
    }

    #[test]
    fn unanswered_requests_are_retried_then_unknown_and_block_nothing() {
        let mut s = Px4Settings::new(0.35);
        let mut sent = 0;
        for tenth in 0..30 {
            sent += s.requests(f64::from(tenth) * 0.1, (1, 1)).len();
        }
        assert_eq!(sent, 3 * REQUEST_ATTEMPTS as usize);
        assert!(!s.pending(1.5));
        assert!(s.pending(1.4));
        assert!(s.hazards().is_empty());
        let unknowns = s.unknowns(1.5);
        assert_eq!(unknowns.len(), 3, "{unknowns:?}");
        assert!(unknowns[0].contains("COM_OBL_RC_ACT"));
    }

    #[test]
    fn an_answer_stops_its_requests_and_a_later_change_counts() {
        let mut s = answered(0.0, 1.0, 1.0, false);
        assert!(s.requests(5.0, (1, 1)).is_empty());
        assert!(s.update(&px4_param(Param::ComOblRcAct, 5.0)));
        assert!(s.hazards().is_empty());
        assert!(!s.update(&px4_param(Param::ComOblRcAct, 5.0)));
    }

    #[test]
    fn rc_presence_unknown_where_it_matters_is_said() {
        let mut s = Px4Settings::new(0.35);
        s.requests(0.0, (1, 1));
        s.update(&px4_param(Param::ComOblRcAct, 0.0));
        s.update(&px4_param(Param::ComOfLossT, 1.0));
        s.update(&px4_param(Param::NavTraffAvoid, 1.0));
        assert!(s.pending(1.0), "waits for SYS_STATUS");
        assert!(!s.pending(1.5));
        assert!(s.hazards().is_empty());
        assert!(s.unknowns(1.5)[0].contains("safe only with an RC"));
    }

    #[test]
    fn integers_are_read_bytewise_as_px4_sends_them_and_c_cast_too() {
        let int32 = MavParamType::MAV_PARAM_TYPE_INT32;
        assert_eq!(param_value(f32::from_bits(5), int32), Some(5.0));
        assert_eq!(param_value(f32::from_bits(-1i32 as u32), int32), Some(-1.0));
        assert_eq!(param_value(5.0, int32), Some(5.0), "C cast");
        assert_eq!(
            param_value(f32::from_bits(7), MavParamType::MAV_PARAM_TYPE_UINT8),
            Some(7.0)
        );
        assert_eq!(
            param_value(1.0, MavParamType::MAV_PARAM_TYPE_REAL32),
            Some(1.0)
        );
        assert_eq!(
            param_value(f32::NAN, MavParamType::MAV_PARAM_TYPE_REAL32),
            None
        );
    }

    #[test]
    fn other_parameters_are_ignored() {
        let mut s = Px4Settings::new(0.35);
        let mut other = px4_param(Param::ComOblRcAct, 0.0);
        if let MavMessage::PARAM_VALUE(p) = &mut other {
            p.param_id = "CAL_BARO0_ID".into();
        }
        assert!(!s.update(&other));
        assert_eq!(s.value(Param::ComOblRcAct), None);
    }
}
