//! The flight recorder's line: everything one decision tick saw and did, as one JSON object.
//!
//! This is the contract `px4-cas analyze` reads (docs/daemon.md lists the fields), so it is
//! a plain struct with stable field names rather than whatever the state machine holds.

use serde::Serialize;

use super::messages::Setpoint;
use super::traffic::Rejections;
use super::vehicle::Ned;
use crate::encounter::geometry::Pose;
use crate::pomdp::graph::NodeId;

/// One track as the tick saw it (position propagated to the tick's time).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackRecord {
    pub icao: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub up_m: Option<f64>,
    pub age_s: f64,
}

/// The intruder the observation is about.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ThreatRecord {
    pub icao: u32,
    pub distance_m: f64,
}

/// The watchdog's view at the tick.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WatchdogRecord {
    pub telemetry_age_s: Option<f64>,
    pub link_age_s: Option<f64>,
    /// Why it tripped, if it did.
    pub tripped: Option<&'static str>,
}

/// One line of the flight recorder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TickRecord {
    /// Daemon time (seconds since start; the log's clock in a replay).
    pub t_s: f64,
    /// How long after its schedule the tick ran: up to one shell poll (20 ms) by
    /// construction, more only if the daemon's loop was late; 0 for a first detection,
    /// which is acted on before its schedule.
    pub late_s: f64,
    pub advisory: bool,
    /// PX4's mode, e.g. "AUTO.MISSION".
    pub mode: Option<String>,
    pub armed: bool,
    /// MISSION_CURRENT.seq: the mission item PX4 is flying to, when it reports one.
    pub mission_item: Option<u16>,
    /// Own pose in the paper frame (x East, y North, heading from East CCW).
    pub own: Option<Pose>,
    /// Own position in PX4's LOCAL_NED.
    pub own_local: Option<Ned>,
    /// Own height above the reference point, as the tracks' `up_m` are, m.
    pub own_up_m: Option<f64>,
    pub tracks: Vec<TrackRecord>,
    pub threat: Option<ThreatRecord>,
    /// The policy sensor's observation, by name ("L", "R", "N", or e.g. "b045/r5-10/in").
    pub observation: Option<String>,
    /// The policy-graph node in charge (None: released).
    pub node: Option<NodeId>,
    /// "left", "straight", "right", a 3-D policy's "climb", "descend", "hold", or "release"
    /// (with a setpoint: a 3-D policy's return to the mission's altitude).
    pub action: Option<&'static str>,
    /// The setpoint streamed (active) or that would be (advisory).
    pub setpoint: Option<Setpoint>,
    /// The daemon's control state: idle, engaging, avoiding, releasing, holdoff.
    pub control: &'static str,
    /// Why the daemon is not allowed to act, if it is not.
    pub passive: Option<String>,
    pub watchdog: WatchdogRecord,
    /// ADS-B reports refused since start, by reason (cumulative).
    pub rejected: Rejections,
    /// What the daemon told the ground station (STATUSTEXT) since the previous line, in
    /// order; absent when nothing.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub notices: Vec<String>,
}
