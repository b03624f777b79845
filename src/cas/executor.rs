//! The MCVI executor: the paper's protocol (§4.1) for walking a policy graph in flight.
//!
//! On the first detection (L or R; any informed observation but N) it enters the graph at that side's entry node and follows its edges,
//! N included; reaching the release node, or more than `protocol.max_unseen_steps` N in a
//! row (0: the paper's "N releases"), hands control back to "fly to the destination"; a new
//! detection re-enters at the entry. These rules are not re-implemented here: the executor
//! calls [`PolicyGraph::advance`], the function the solver's rollouts and
//! `policy eval` use, so the policy flies exactly as it was optimised and evaluated.

use std::sync::Arc;

use super::{Avoidance, Command};
use crate::encounter::policy::EncounterPolicy;
use crate::encounter::sensor::SensorModel;
use crate::pomdp::graph::{Cursor, NodeId};

/// Walks a checked encounter policy, one observation per sensor period.
#[derive(Clone, Debug)]
pub struct McviExecutor {
    policy: Arc<EncounterPolicy>,
    cursor: Cursor,
}

impl McviExecutor {
    /// An executor that starts released (no intruder seen yet).
    pub fn new(policy: Arc<EncounterPolicy>) -> McviExecutor {
        McviExecutor {
            policy,
            cursor: Cursor::Default,
        }
    }

    /// The node in charge, if the graph is engaged.
    pub fn node(&self) -> Option<NodeId> {
        self.cursor.node()
    }

    /// The policy's sensor model: what [`Avoidance::decide`] takes observations of.
    pub fn sensor_model(&self) -> &SensorModel {
        self.policy.model.sensor()
    }

    /// Forgets the walk (e.g. when the pilot takes over): the next detection enters afresh.
    pub fn reset(&mut self) {
        self.cursor = Cursor::Default;
    }
}

impl Avoidance for McviExecutor {
    fn sensor(&self) -> Option<&SensorModel> {
        Some(self.sensor_model())
    }

    fn node(&self) -> Option<NodeId> {
        McviExecutor::node(self)
    }

    fn decide(&mut self, observation: usize) -> Command {
        let p = &self.policy;
        self.cursor = p.graph.advance(&p.model, self.cursor, observation);
        match self.cursor {
            Cursor::Node(id, _) => p
                .graph
                .node(id)
                .map_or(Command::Release, |n| Command::of_action(n.action)),
            Cursor::Default => Command::Release,
        }
    }
}
