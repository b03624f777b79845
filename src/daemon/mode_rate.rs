//! Knowing PX4's mode within a tenth of a second instead of a second.
//!
//! The daemon confirms every mode change it asks for from PX4's report of the mode. PX4
//! sends HEARTBEAT at 1 Hz and CURRENT_MODE every 2 s, neither on a change (both real SITL
//! recordings in ../shared/fixtures: CURRENT_MODE showed each change about a second *after*
//! the HEARTBEAT), although it switches 16–24 ms after a DO_SET_MODE. Its COMMAND_ACK is no
//! proof: PX4 ACKs OFFBOARD as ACCEPTED even when it refuses to switch without a setpoint
//! stream. So once per autopilot boot the daemon asks PX4 (MAV_CMD_SET_MESSAGE_INTERVAL)
//! to stream CURRENT_MODE at `offboard.mode_rate_hz`, and takes its `custom_mode` as it
//! takes the HEARTBEAT's. A refusal or no answer is said once; the HEARTBEAT then remains
//! the only source, as before. Advisory mode sends nothing (it is a command).

use mavlink::dialects::common::{MavMessage, MavResult};

use super::config::Ids;
use super::messages;

/// CURRENT_MODE's message id.
pub const CURRENT_MODE_ID: u32 = 436;
/// Requests sent at most this many times...
pub const ATTEMPTS: u32 = 3;
/// ...this far apart, s, until PX4 answers.
pub const RETRY_S: f64 = 0.5;

/// The state of the request for a faster CURRENT_MODE.
#[derive(Clone, Debug, Default)]
pub struct ModeRate {
    rate_hz: f64,
    sent: u32,
    next_s: f64,
    answered: bool,
    said: bool,
}

impl ModeRate {
    /// `rate_hz` 0: never asked.
    pub fn new(rate_hz: f64) -> ModeRate {
        ModeRate {
            rate_hz,
            ..ModeRate::default()
        }
    }

    /// The autopilot rebooted: its stream rates are back to its defaults.
    pub fn restart(&mut self) {
        *self = ModeRate::new(self.rate_hz);
    }

    /// The request due at `now_s`, if one is.
    pub fn due(&mut self, now_s: f64, vehicle: Ids) -> Option<MavMessage> {
        if self.rate_hz <= 0.0 || self.answered || self.sent >= ATTEMPTS || now_s < self.next_s {
            return None;
        }
        self.sent += 1;
        self.next_s = now_s + RETRY_S;
        let interval_us = (1e6 / self.rate_hz).round() as f32;
        Some(messages::message_interval(
            vehicle,
            CURRENT_MODE_ID,
            interval_us,
            (self.sent - 1) as u8,
        ))
    }

    /// PX4's answer; the text to say if it refused.
    pub fn on_ack(&mut self, result: MavResult) -> Option<String> {
        if self.sent == 0 || self.answered {
            return None;
        }
        self.answered = true;
        (result != MavResult::MAV_RESULT_ACCEPTED).then(|| {
            self.said = true;
            format!(
                "CAS: PX4 refused CURRENT_MODE at {:.0} Hz ({}): mode changes known from its 1 Hz HEARTBEAT",
                self.rate_hz,
                format!("{result:?}").replace("MAV_RESULT_", "")
            )
        })
    }

    /// Once every attempt went unanswered: the text to say, once.
    pub fn unanswered(&mut self, now_s: f64) -> Option<String> {
        let given_up = self.sent >= ATTEMPTS && now_s >= self.next_s;
        (given_up && !self.answered && !self.said).then(|| {
            self.said = true;
            format!(
                "CAS: PX4 did not answer the CURRENT_MODE rate request ({ATTEMPTS} tries): mode changes known from its 1 Hz HEARTBEAT"
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavCmd;

    const PX4: Ids = Ids {
        system_id: 1,
        component_id: 1,
    };

    #[test]
    fn it_asks_for_current_mode_at_the_rate_until_px4_answers() {
        let mut r = ModeRate::new(10.0);
        let Some(MavMessage::COMMAND_LONG(c)) = r.due(0.0, PX4) else {
            panic!("no request");
        };
        assert_eq!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
        assert_eq!((c.param1, c.param2), (436.0, 100_000.0));
        assert_eq!((c.target_system, c.target_component), (1, 1));
        assert!(r.due(0.4, PX4).is_none(), "not before the retry interval");
        assert!(r.due(0.5, PX4).is_some());
        assert_eq!(r.on_ack(MavResult::MAV_RESULT_ACCEPTED), None);
        assert!(r.due(1.0, PX4).is_none(), "answered");
        assert!(r.unanswered(5.0).is_none());
    }

    #[test]
    fn a_refusal_or_silence_is_said_once() {
        let mut r = ModeRate::new(10.0);
        r.due(0.0, PX4);
        let said = r.on_ack(MavResult::MAV_RESULT_UNSUPPORTED).unwrap();
        assert!(said.contains("(UNSUPPORTED)"), "{said}");
        assert!(r.on_ack(MavResult::MAV_RESULT_UNSUPPORTED).is_none());
        let mut silent = ModeRate::new(10.0);
        for t in [0.0, 0.5, 1.0, 1.5] {
            silent.due(t, PX4);
        }
        assert!(silent.unanswered(1.4).is_none());
        assert!(silent.unanswered(1.5).unwrap().contains("3 tries"));
        assert!(silent.unanswered(2.0).is_none());
    }

    #[test]
    fn rate_zero_never_asks() {
        assert!(ModeRate::new(0.0).due(0.0, PX4).is_none());
    }
}
