//! The two controllers the paper's policy is compared with, as [`Controller`]s over the
//! encounter model: the rule-based controller of §4.1 and the unequipped aircraft.
//!
//! They see what the flight software sees: own pose (to fly towards the destination)
//! and the latest L/R/N observation, never the intruder's position.

use super::geometry::{Observation, Turn};
use super::{EncounterModel, EncounterState};
use crate::pomdp::evaluate::Controller;
use crate::pomdp::Pomdp;

/// §4.1: on L or R bank π/6 the other way (and fly 1 m); on N fly to the destination.
#[derive(Clone, Copy, Debug, Default)]
pub struct RuleBased;

/// No collision avoidance: always fly to the destination.
#[derive(Clone, Copy, Debug, Default)]
pub struct Unequipped;

impl Controller<EncounterModel> for RuleBased {
    type Memory = Observation;
    fn begin(&self, model: &EncounterModel, initial: &EncounterState) -> Observation {
        model.observation(initial)
    }
    fn act(&self, model: &EncounterModel, last: Observation, state: &EncounterState) -> usize {
        Turn::away_from(last)
            .unwrap_or_else(|| model.towards_destination(&state.own))
            .index()
    }
    fn observe(&self, _: &EncounterModel, _: Observation, observation: usize) -> Observation {
        Observation::from_index(observation).unwrap_or(Observation::None)
    }
}

impl Controller<EncounterModel> for Unequipped {
    type Memory = ();
    fn begin(&self, _: &EncounterModel, _: &EncounterState) {}
    fn act(&self, model: &EncounterModel, _: (), state: &EncounterState) -> usize {
        model.default_action(state)
    }
    fn observe(&self, _: &EncounterModel, _: (), _: usize) {}
}
