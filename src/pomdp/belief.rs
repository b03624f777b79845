//! Particle beliefs and the belief tree that MCVI explores.
//!
//! A belief is a set of equally weighted particles (states). Its children, one per action
//! and observation, are built by stepping every particle and grouping the results by the
//! observation they emit; observations here are sampled with the transition, so no
//! reweighting is needed. A child whose group is small is refilled by stepping more
//! parent particles, so deep beliefs keep enough particles to be backed up.

use rand::Rng as _;
use rayon::prelude::*;

use super::graph::{NodeId, Streak, RELEASE};
use super::{Pomdp, Step};
use crate::rng::{stream, Purpose};

/// Index of a belief in a [`BeliefTree`].
pub type BeliefId = usize;

/// The result of one action from a belief.
#[derive(Clone, Debug)]
pub struct Branch {
    /// Mean immediate reward over the parent's particles.
    pub reward: f64,
    /// Fraction of parent particles that emitted each observation and did not terminate.
    pub probability: Vec<f64>,
    /// The child belief for each observation (`None` where no particle went).
    pub child: Vec<Option<BeliefId>>,
}

/// One belief point.
#[derive(Clone, Debug)]
pub struct Belief<S> {
    pub particles: Vec<S>,
    /// Depth below the initial belief.
    pub depth: usize,
    /// The streak of observations that led here, as a graph walk counts it: a node chosen
    /// for this belief is in charge after exactly this streak.
    pub streak: Streak,
    /// Upper bound on the optimal value here.
    pub upper: f64,
    /// Value of the best graph node known for this belief (an unbiased estimate).
    pub lower: f64,
    /// That node.
    pub best: NodeId,
    /// One branch per action, once expanded.
    pub branches: Option<Vec<Branch>>,
}

impl<S> Belief<S> {
    pub fn gap(&self) -> f64 {
        self.upper - self.lower
    }
}

/// The tree of beliefs reachable from b0, stored flat.
#[derive(Debug)]
pub struct BeliefTree<S> {
    beliefs: Vec<Belief<S>>,
}

impl<S: Clone + Send + Sync> BeliefTree<S> {
    pub fn new() -> Self {
        BeliefTree {
            beliefs: Vec::new(),
        }
    }
    pub fn len(&self) -> usize {
        self.beliefs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.beliefs.is_empty()
    }
    pub fn get(&self, id: BeliefId) -> &Belief<S> {
        &self.beliefs[id]
    }
    pub fn get_mut(&mut self, id: BeliefId) -> &mut Belief<S> {
        &mut self.beliefs[id]
    }
    pub fn iter(&self) -> impl Iterator<Item = &Belief<S>> {
        self.beliefs.iter()
    }

    /// Adds a belief whose lower bound is `lower` (the release node's value) and whose
    /// upper bound is the mean of the problem's heuristic.
    pub fn add<P: Pomdp<State = S>>(
        &mut self,
        pomdp: &P,
        particles: Vec<S>,
        depth: usize,
        streak: Streak,
        lower: f64,
    ) -> BeliefId {
        let upper = particles.iter().map(|s| pomdp.upper_bound(s)).sum::<f64>()
            / particles.len().max(1) as f64;
        self.beliefs.push(Belief {
            particles,
            depth,
            streak,
            upper,
            lower,
            best: RELEASE,
            branches: None,
        });
        self.beliefs.len() - 1
    }

    /// Q-value of `action` at `id` from the children's upper bounds.
    pub fn upper_q(&self, id: BeliefId, action: usize, discount: f64) -> f64 {
        let branch = &self.beliefs[id].branches.as_ref().expect("expanded belief")[action];
        let future: f64 = branch
            .probability
            .iter()
            .zip(&branch.child)
            .map(|(p, c)| c.map_or(0.0, |c| p * self.beliefs[c].upper))
            .sum();
        branch.reward + discount * future
    }

    /// Bellman update of the upper bound at an expanded belief (never loosens it).
    pub fn update_upper(&mut self, id: BeliefId, discount: f64, num_actions: usize) {
        if self.beliefs[id].branches.is_none() {
            return;
        }
        let best = (0..num_actions)
            .map(|a| self.upper_q(id, a, discount))
            .fold(f64::NEG_INFINITY, f64::max);
        let b = &mut self.beliefs[id];
        b.upper = b.upper.min(best).max(b.lower);
    }
}

impl<S: Clone + Send + Sync> Default for BeliefTree<S> {
    fn default() -> Self {
        Self::new()
    }
}

/// How a belief's children are made.
pub struct Expansion {
    pub seed: u64,
    /// Particles per child belief: larger groups are truncated, smaller ones refilled.
    pub particles: usize,
    /// Refill draws per missing particle before giving up on a rare observation.
    pub refill_factor: usize,
}

/// The particles of each child of `parent` under `action`: (reward mean, per-observation
/// probability, per-observation particles).
pub fn split<P: Pomdp>(
    pomdp: &P,
    parent: &[P::State],
    parent_id: BeliefId,
    action: usize,
    how: &Expansion,
) -> (f64, Vec<f64>, Vec<Vec<P::State>>) {
    let no = pomdp.num_observations();
    let steps: Vec<Step<P::State>> = parent
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            pomdp.step(
                s,
                action,
                &mut stream(
                    how.seed,
                    Purpose::Expansion,
                    &[parent_id as u64, action as u64, i as u64],
                ),
            )
        })
        .collect();
    let k = parent.len().max(1) as f64;
    let reward = steps.iter().map(|s| s.reward).sum::<f64>() / k;
    let mut groups: Vec<Vec<P::State>> = vec![Vec::new(); no];
    for s in steps {
        if !pomdp.is_terminal(&s.state) {
            groups[s.observation].push(s.state);
        }
    }
    let probability: Vec<f64> = groups.iter().map(|g| g.len() as f64 / k).collect();
    for (o, group) in groups.iter_mut().enumerate() {
        group.truncate(how.particles);
        if group.is_empty() || group.len() >= how.particles {
            continue;
        }
        let mut rng = stream(
            how.seed,
            Purpose::BeliefRefill,
            &[parent_id as u64, action as u64, o as u64],
        );
        let budget = how.refill_factor * (how.particles - group.len());
        for _ in 0..budget {
            let j = rng.gen_range(0..parent.len());
            let s = pomdp.step(&parent[j], action, &mut rng);
            if s.observation == o && !pomdp.is_terminal(&s.state) {
                group.push(s.state);
                if group.len() >= how.particles {
                    break;
                }
            }
        }
    }
    (reward, probability, groups)
}
