//! The decision core: what the drone decides once per sensor period, shared unchanged by
//! the simulator and the flight daemon (ARCHITECTURE.md: "the decision core is shared").
//!
//! Plain synchronous code with no I/O and no clock: [`classifier`] turns own pose and
//! intruder tracks into the observation of the controller's sensor (L/R/N, eqs. 7–9, or the
//! informed one) and names the threat, an [`Avoidance`] controller turns the observation into
//! a [`Command`] (the MCVI [`executor`], or the paper's baselines), and [`guidance`] turns the
//! command into the next heading and position setpoint.

pub mod baselines;
pub mod classifier;
pub mod executor;
pub mod guidance;

pub use baselines::{RuleBased, Unequipped};

use crate::encounter::geometry::Turn;
use crate::encounter::sensor::SensorModel;
use crate::encounter::vertical::Manoeuvre;

/// What own aircraft does for the next step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Avoid: bank this way, then fly one step.
    Bank(Turn),
    /// Avoid (3-D policies): climb, descend or hover for one step.
    Manoeuvre(Manoeuvre),
    /// No avoidance in charge: fly towards the destination (in flight: PX4's mission).
    Release,
}

impl Command {
    /// The command of a policy node's action: a turn, a 3-D manoeuvre, or (any other index)
    /// release.
    pub fn of_action(action: usize) -> Command {
        match (Turn::from_index(action), Manoeuvre::from_index(action)) {
            (Some(turn), _) => Command::Bank(turn),
            (None, Some(m)) => Command::Manoeuvre(m),
            (None, None) => Command::Release,
        }
    }

    /// Whether the collision avoidance is in charge (anything but release).
    pub fn is_avoiding(self) -> bool {
        self != Command::Release
    }

    /// The command's name in logs: the action's, or "release".
    pub fn name(self) -> &'static str {
        match self {
            Command::Bank(t) => t.name(),
            Command::Manoeuvre(m) => m.name(),
            Command::Release => "release",
        }
    }
}

/// A controller fed one observation per sensor period.
pub trait Avoidance {
    /// The sensor whose observations this controller takes: the policy's for MCVI, `None`
    /// for the paper's baselines, which take the paper's L/R/N at the model's range.
    fn sensor(&self) -> Option<&SensorModel> {
        None
    }
    /// The command for this period, given this period's observation (an index of
    /// [`Avoidance::sensor`]'s model).
    fn decide(&mut self, observation: usize) -> Command;
    /// The policy-graph node the last decision stands at (`None`: released, or no graph).
    fn node(&self) -> Option<crate::pomdp::graph::NodeId> {
        None
    }
}
