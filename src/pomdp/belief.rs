//! Particle beliefs and the belief tree that MCVI explores.
//!
//! A belief is a set of equally weighted particles (states). Its children, one per action
//! and observation, are built by stepping every particle and grouping the results by the
//! observation they emit; observations here are sampled with the transition, so no
//! reweighting is needed. A child whose group is small is refilled by stepping more
//! parent particles, so deep beliefs keep enough particles to be backed up.
//!
//! Upper bounds start at the problem's per-state bound and are tightened by Bellman updates
//! over the children. For a problem with finitely many states ([`Pomdp::num_states`]) every
//! belief is also a distribution over them, and its bound is the fixed-grid bound at that
//! distribution (`grid_bound`), computed once on the solver's sampled model: a fixed point
//! of the Bellman operator over the whole belief simplex, which the tree's updates, made
//! with particle estimates, could only blur.

use rand::Rng as _;
use rayon::prelude::*;

use super::graph::{NodeId, Streak};
use super::grid_bound::GridBound;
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
    /// The grid bound at the particles' distribution over states (finite-state problems
    /// with a grid, where it is finite): this belief's bound, never updated from its children.
    pub grid_upper: Option<f64>,
    /// One branch per action, once expanded.
    pub branches: Option<Vec<Branch>>,
}

/// The tree of beliefs reachable from b0, stored flat.
#[derive(Debug)]
pub struct BeliefTree<S> {
    beliefs: Vec<Belief<S>>,
    /// Finite-state problems small enough: the fixed-grid bound, which caps every belief's.
    grid: Option<GridBound>,
}

impl<S: Clone + Send + Sync> BeliefTree<S> {
    pub fn new() -> Self {
        BeliefTree {
            beliefs: Vec::new(),
            grid: None,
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
    /// Puts `node` in charge at belief `id`, worth `lower` there (measured on a stream no
    /// choice used); the bound is raised to it if it was below.
    pub fn set_best(&mut self, id: BeliefId, node: NodeId, lower: f64) {
        let belief = &mut self.beliefs[id];
        belief.best = node;
        belief.lower = lower;
        belief.upper = belief.upper.max(lower);
    }
    pub fn iter(&self) -> impl Iterator<Item = &Belief<S>> {
        self.beliefs.iter()
    }

    /// Adds a belief whose lower bound is `lower`, the value of node `best` there, and whose
    /// upper bound is the mean of the problem's per-state bound, or the grid bound where
    /// that is tighter.
    pub fn add<P: Pomdp<State = S>>(
        &mut self,
        pomdp: &P,
        particles: Vec<S>,
        depth: usize,
        streak: Streak,
        (lower, best): (f64, NodeId),
    ) -> BeliefId {
        let upper = particles.iter().map(|s| pomdp.upper_bound(s)).sum::<f64>()
            / particles.len().max(1) as f64;
        let grid_upper = match (pomdp.num_states(), &self.grid) {
            (Some(n), Some(grid)) => {
                let mut h = vec![0.0; n];
                for s in &particles {
                    h[pomdp.state_index(s)] += 1.0;
                }
                let total = particles.len().max(1) as f64;
                h.iter_mut().for_each(|x| *x /= total);
                Some(grid.at(&h)).filter(|u| u.is_finite())
            }
            _ => None,
        };
        self.beliefs.push(Belief {
            particles,
            depth,
            streak,
            upper: grid_upper.map_or(upper, |g| upper.min(g)),
            lower,
            best,
            grid_upper,
            branches: None,
        });
        self.beliefs.len() - 1
    }

    /// Bounds every belief added from now on by `grid`, a fixed point of the Bellman
    /// operator on the sampled model: such a belief's bound is then never updated from its
    /// children, whose particle estimates (branch
    /// probabilities, children's distributions) would only add their sampling error, and
    /// with a bound this tight that error pushed it below the optimum (Tiger `myopic`:
    /// 29.4 against 30.04).
    pub fn set_grid(&mut self, grid: GridBound) {
        self.grid = Some(grid);
    }

    /// The upper bound at `id`.
    pub fn upper(&self, id: BeliefId) -> f64 {
        self.beliefs[id].upper
    }

    /// Upper minus lower bound at `id`.
    pub fn gap(&self, id: BeliefId) -> f64 {
        self.upper(id) - self.beliefs[id].lower
    }

    /// Q-value of `action` at `id` from the children's upper bounds.
    pub fn upper_q(&self, id: BeliefId, action: usize, discount: f64) -> f64 {
        let branch = &self.beliefs[id].branches.as_ref().expect("expanded belief")[action];
        let future: f64 = branch
            .probability
            .iter()
            .zip(&branch.child)
            .map(|(p, c)| c.map_or(0.0, |c| p * self.upper(c)))
            .sum();
        branch.reward + discount * future
    }

    /// Bellman update of the upper bound at an expanded belief (never loosens it); for a
    /// belief the grid bounds, its grid value raised to its current lower bound.
    pub fn update_upper(&mut self, id: BeliefId, discount: f64, num_actions: usize) {
        let b = &mut self.beliefs[id];
        // A belief the grid bounds keeps the grid's value, raised only to its current lower
        // bound (a backup may have raised the bound to an estimate since fallen); one whose
        // distribution the grid cannot bound (a state the sampled model never reached) is
        // updated from its children like any other.
        if let Some(grid) = b.grid_upper {
            b.upper = grid.max(b.lower);
            return;
        }
        if b.branches.is_none() {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::grid_bound::{Row, Transition};
    use crate::pomdp::Rng;

    /// Three states that never change, observed by nothing: state 0 pays 1 a step, state 1
    /// nothing, state 2 is never sampled. γ = 0.5, so V*(state 0) = 2.
    struct Still;

    impl Pomdp for Still {
        type State = usize;
        fn num_actions(&self) -> usize {
            1
        }
        fn num_observations(&self) -> usize {
            1
        }
        fn action_name(&self, _: usize) -> String {
            "stay".into()
        }
        fn observation_name(&self, _: usize) -> String {
            "nothing".into()
        }
        fn discount(&self) -> f64 {
            0.5
        }
        fn max_abs_reward(&self) -> f64 {
            1.0
        }
        fn sample_initial_state(&self, _: &mut Rng) -> usize {
            0
        }
        fn step(&self, s: &usize, _: usize, _: &mut Rng) -> Step<usize> {
            Step {
                state: *s,
                observation: 0,
                reward: if *s == 0 { 1.0 } else { 0.0 },
            }
        }
        fn is_terminal(&self, _: &usize) -> bool {
            false
        }
        fn upper_bound(&self, _: &usize) -> f64 {
            10.0
        }
        fn default_action(&self, _: &usize) -> usize {
            0
        }
        fn num_states(&self) -> Option<usize> {
            Some(3)
        }
        fn state_index(&self, s: &usize) -> usize {
            *s
        }
    }

    fn tree() -> BeliefTree<usize> {
        let pays = Transition {
            reward: 1.0,
            next: vec![(0, 0, 1.0)],
        };
        let nothing = Transition {
            reward: 0.0,
            next: vec![(1, 0, 1.0)],
        };
        let rows = [
            Row::Live(vec![&pays]),
            Row::Live(vec![&nothing]),
            Row::Unknown,
        ];
        let mut tree = BeliefTree::new();
        tree.set_grid(GridBound::new(&rows, 1, 0.5).expect("two live states"));
        tree
    }

    #[test]
    fn a_gridded_bound_returns_to_the_grid_once_a_noisy_lower_bound_falls() {
        let mut tree = tree();
        let id = tree.add(&Still, vec![0, 0, 1, 1], 0, Streak::NONE, (0.5, 0));
        // Half the particles in the paying state: ½·2 + ½·0.
        assert!((tree.upper(id) - 1.0).abs() < 1e-6, "{}", tree.upper(id));
        // A backup's estimate above the bound raises it (upper ≥ lower) ...
        tree.get_mut(id).lower = 5.0;
        tree.get_mut(id).upper = 5.0;
        tree.update_upper(id, 0.5, 1);
        assert_eq!(tree.upper(id), 5.0);
        // ... and once the estimate falls the grid's value is back.
        tree.get_mut(id).lower = 0.5;
        tree.update_upper(id, 0.5, 1);
        assert!((tree.upper(id) - 1.0).abs() < 1e-6, "{}", tree.upper(id));
    }

    #[test]
    fn a_belief_the_grid_cannot_bound_keeps_the_per_state_bound() {
        let mut tree = tree();
        // A particle in the state the model never sampled: no grid value there.
        let id = tree.add(&Still, vec![0, 2], 0, Streak::NONE, (0.5, 0));
        assert_eq!(tree.upper(id), 10.0);
        tree.update_upper(id, 0.5, 1);
        assert_eq!(tree.upper(id), 10.0, "unexpanded: nothing to update from");
    }
}
