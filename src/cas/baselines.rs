//! The two controllers the policy is compared with: the paper's rule-based controller
//! (§4.1) and the unequipped aircraft. Each is an [`Avoidance`] for the simulator and the
//! daemon, and a [`Controller`] for `policy eval`, with one decision rule serving both.

use super::{Avoidance, Command};
use crate::encounter::geometry::{Observation, Turn};
use crate::encounter::{EncounterModel, EncounterState};
use crate::pomdp::evaluate::Controller;
use crate::pomdp::Pomdp;

/// §4.1: on L or R bank π/6 the other way (and fly 1 m); on N fly to the destination.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RuleBased;

/// No collision avoidance: always fly the mission.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Unequipped;

impl RuleBased {
    /// §4.1's rule on the paper's observation.
    fn rule(observation: Observation) -> Command {
        Turn::away_from(observation).map_or(Command::Release, Command::Bank)
    }
}

impl Avoidance for RuleBased {
    /// `observation` is the paper's L/R/N ([`Avoidance::sensor`] is `None`).
    fn decide(&mut self, observation: usize) -> Command {
        RuleBased::rule(Observation::from_index(observation).unwrap_or(Observation::None))
    }
}

impl Avoidance for Unequipped {
    fn decide(&mut self, _: usize) -> Command {
        Command::Release
    }
}

/// The model's action for a command: a bank, or the default policy's turn on release.
fn action(model: &EncounterModel, command: Command, state: &EncounterState) -> usize {
    match command {
        Command::Bank(turn) => turn.index(),
        Command::Manoeuvre(m) => m.index(),
        Command::Release => model.default_action(state),
    }
}

impl Controller<EncounterModel> for RuleBased {
    /// Nothing: the paper's L/R/N is read off the state each step (the model's observation
    /// is the informed sensor's when the model has one), as the rule-based sensor would.
    type Memory = ();
    fn begin(&self, _: &EncounterModel, _: &EncounterState) {}
    fn act(&self, model: &EncounterModel, _: (), state: &EncounterState) -> usize {
        action(model, RuleBased::rule(model.lrn_observation(state)), state)
    }
    fn observe(&self, _: &EncounterModel, _: (), _: usize) {}
}

impl Controller<EncounterModel> for Unequipped {
    type Memory = ();
    fn begin(&self, _: &EncounterModel, _: &EncounterState) {}
    fn act(&self, model: &EncounterModel, _: (), state: &EncounterState) -> usize {
        action(model, Command::Release, state)
    }
    fn observe(&self, _: &EncounterModel, _: (), _: usize) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_based_banks_away_from_the_side_it_sees_and_releases_on_n() {
        let mut c = RuleBased;
        assert_eq!(
            c.decide(Observation::Left.index()),
            Command::Bank(Turn::Right)
        );
        assert_eq!(
            c.decide(Observation::Right.index()),
            Command::Bank(Turn::Left)
        );
        assert_eq!(c.decide(Observation::None.index()), Command::Release);
        assert_eq!(
            Unequipped.decide(Observation::Left.index()),
            Command::Release
        );
    }
}
