//! The decision core: what the drone decides once per sensor period, shared unchanged by
//! the simulator and the flight daemon (ARCHITECTURE.md: "the decision core is shared").
//!
//! Plain synchronous code with no I/O and no clock: [`classifier`] turns own pose and
//! intruder tracks into L/R/N (eqs. 7–9) and names the threat, an [`Avoidance`] controller
//! turns the observation into a [`Command`] (the MCVI [`executor`], or the paper's baselines),
//! and [`guidance`] turns the command into the next heading and position setpoint.

pub mod baselines;
pub mod classifier;
pub mod executor;
pub mod guidance;

pub use baselines::{RuleBased, Unequipped};

use crate::encounter::geometry::{Observation, Turn};

/// What own aircraft does for the next step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Avoid: bank this way, then fly one step.
    Bank(Turn),
    /// No avoidance in charge: fly towards the destination (in flight: PX4's mission).
    Release,
}

/// A controller fed one observation per sensor period.
pub trait Avoidance {
    /// The command for this period, given this period's observation.
    fn decide(&mut self, observation: Observation) -> Command;
}
