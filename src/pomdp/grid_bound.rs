//! A fixed-grid upper bound on the optimal value of a finite-state problem.
//!
//! Bounds interpolated between the belief tree's points (HSVI's sawtooth, which the solver
//! used before) improve only where trials have been, and a trial's tree is at most
//! `max_belief_depth` deep: on a problem whose optimal policy gathers evidence for many
//! steps (noisy Tiger) the bound at b0 stayed at 1.5–3.3× the optimum. This one is
//! computed once, before any trial, on the solver's
//! sampled one-step model: value iteration over a regular grid of beliefs (Lovejoy 1991,
//! "Computationally feasible bounds for partially observed Markov decision processes"),
//! each successor belief's value interpolated from the grid points around it by
//! Freudenthal's triangulation.
//!
//! **Why it is an upper bound.** The optimal value V* is convex in the belief, so at any
//! belief it is at most the mix of its values at the vertices of the grid simplex that
//! contains it. Start every grid point at a value no run can exceed, max(r_max, 0)/(1 − γ),
//! and replace each point's value by the Bellman update with interpolated successors: if
//! every point's value is at least V* there, so is every interpolation, hence so is the
//! update (the Bellman operator is monotone and V* is its fixed point). Every sweep is
//! therefore valid, and the values only fall (the first sweep cannot raise the constant).
//! Mass that reaches a terminal state is worth 0 there, and V* of the mix is at most the
//! live part's share of V* at the live part (convexity again), which is what the update
//! counts. The model is sampled, so the bound is valid up to its sampling error, like the
//! tree's own Bellman updates.
//!
//! **What it costs.** The grid's resolution is the finest whose points fit a fixed budget
//! ([`MAX_POINTS`]): two states get 4,096 points (a spacing of 0.00024 in P(state)),
//! larger problems fewer per axis, and a problem with more live states than the budget gets
//! none. Successors' interpolation weights are computed once; a sweep is then a sparse
//! product, a few hundred thousand multiply-adds for Tiger, and the sweeps stop when none
//! moves a value by more than [`SWEEP_TOLERANCE`] (or after [`MAX_SWEEPS`]).

use std::collections::HashMap;

/// One (state, action) of a sampled model: the mean reward and the frequency of every
/// (next state, observation) pair.
#[derive(Debug)]
pub struct Transition {
    pub reward: f64,
    pub next: Vec<(usize, usize, f64)>,
}

/// What the model knows about a state index.
pub enum Row<'a> {
    /// The episode ends there: worth 0.
    Terminal,
    /// One sampled transition per action.
    Live(Vec<&'a Transition>),
    /// Never sampled (not reachable from the states the model was closed over).
    Unknown,
}

/// Most grid points kept (the resolution is the finest that fits).
pub const MAX_POINTS: usize = 4096;
/// Sweeps stop when no point moves by more than this.
pub const SWEEP_TOLERANCE: f64 = 1e-9;
/// And after this many in any case (each is valid; later ones are only tighter).
pub const MAX_SWEEPS: usize = 20_000;

/// The bound: a value per grid point, and how to interpolate between them.
#[derive(Debug)]
pub struct GridBound {
    /// Grid resolution: points are beliefs whose probabilities are multiples of 1/m.
    m: u32,
    /// Live (non-terminal, sampled) states: the grid's dimension.
    k: usize,
    /// Local index (among live states) of every state index; `None`: terminal.
    local: Vec<Option<usize>>,
    /// State indices the model never sampled: mass there has no bound.
    unknown: Vec<bool>,
    /// Grid point (in Freudenthal coordinates) → its index in `values`.
    index: HashMap<Vec<u32>, usize>,
    values: Vec<f64>,
    /// Sweeps run.
    pub sweeps: usize,
}

impl GridBound {
    /// Computes the bound for a model given by `rows` (one per state index), discounted by
    /// `discount`, with `num_observations` observations. `None` when the live states are
    /// too many for even the coarsest grid (the corners alone).
    pub fn new(rows: &[Row<'_>], num_observations: usize, discount: f64) -> Option<GridBound> {
        let mut local = vec![None; rows.len()];
        let mut live = Vec::new();
        for (s, row) in rows.iter().enumerate() {
            if let Row::Live(actions) = row {
                local[s] = Some(live.len());
                live.push(actions);
            }
        }
        let unknown: Vec<bool> = rows.iter().map(|r| matches!(r, Row::Unknown)).collect();
        let k = live.len();
        if k == 0 || k > MAX_POINTS {
            return None;
        }
        let mut m = 1u32;
        while k > 1 && grid_size(m + 1, k) <= MAX_POINTS {
            m += 1;
        }
        let points = enumerate(m, k);
        let index: HashMap<Vec<u32>, usize> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (p.clone(), i))
            .collect();
        let mut bound = GridBound {
            m,
            k,
            local,
            unknown,
            index,
            values: Vec::new(),
            sweeps: 0,
        };
        let num_actions = live.iter().map(|a| a.len()).min().unwrap_or(0);
        let r_max = live
            .iter()
            .flat_map(|a| a.iter().map(|t| t.reward))
            .fold(0.0f64, f64::max);
        // A live state stepping into one the model never sampled: nothing bounds it.
        let reaches_unknown = live
            .iter()
            .flat_map(|actions| actions.iter().flat_map(|t| &t.next))
            .any(|&(sn, _, _)| bound.unknown.get(sn).copied().unwrap_or(true));
        if reaches_unknown {
            return None;
        }
        let backups: Vec<Vec<Backup>> = points
            .iter()
            .map(|point| {
                let b = bound.belief_of(point);
                (0..num_actions)
                    .map(|a| bound.backup(&b, &live, a, num_observations))
                    .collect()
            })
            .collect();
        bound.values = vec![r_max / (1.0 - discount); points.len()];
        for _ in 0..MAX_SWEEPS {
            bound.sweeps += 1;
            let mut change = 0.0f64;
            for (i, per_action) in backups.iter().enumerate() {
                let best = per_action
                    .iter()
                    .map(|u| {
                        let future: f64 = u.terms.iter().map(|&(c, j)| c * bound.values[j]).sum();
                        u.reward + discount * future
                    })
                    .fold(f64::NEG_INFINITY, f64::max);
                // Never above the previous value: both are valid, and the update from a
                // valid bound only falls (rounding aside).
                let v = best.min(bound.values[i]);
                change = change.max(bound.values[i] - v);
                bound.values[i] = v;
            }
            if change <= SWEEP_TOLERANCE {
                break;
            }
        }
        Some(bound)
    }

    /// The bound at `h`, a distribution over state indices: `∞` where `h` weighs a state
    /// the model never sampled.
    pub fn at(&self, h: &[f64]) -> f64 {
        let mut b = vec![0.0; self.k];
        for (s, &p) in h.iter().enumerate().filter(|(_, &p)| p > 0.0) {
            match self.local.get(s).copied().flatten() {
                Some(l) => b[l] += p,
                None if self.unknown.get(s).copied().unwrap_or(true) => return f64::INFINITY,
                None => {}
            }
        }
        let live: f64 = b.iter().sum();
        if live <= 0.0 {
            return 0.0;
        }
        b.iter_mut().for_each(|x| *x /= live);
        live * self
            .vertices(&b)
            .into_iter()
            .map(|(v, w)| w * self.values[v])
            .sum::<f64>()
    }

    /// The Bellman update of action `a` at belief `b` (over the live states), as the
    /// expected reward and the successors' interpolation.
    fn backup(
        &self,
        b: &[f64],
        live: &[&Vec<&Transition>],
        a: usize,
        observations: usize,
    ) -> Backup {
        let mut reward = 0.0;
        let mut next = vec![vec![0.0; self.k]; observations];
        for (s, &p) in b.iter().enumerate().filter(|(_, &p)| p > 0.0) {
            let t = live[s][a];
            reward += p * t.reward;
            for &(sn, o, q) in &t.next {
                // Terminal successors are worth 0 and are left out.
                if let Some(l) = self.local.get(sn).copied().flatten() {
                    next[o][l] += p * q;
                }
            }
        }
        let mut terms = Vec::new();
        for w in &next {
            let total: f64 = w.iter().sum();
            if total <= 0.0 {
                continue;
            }
            let successor: Vec<f64> = w.iter().map(|x| x / total).collect();
            for (vertex, weight) in self.vertices(&successor) {
                terms.push((total * weight, vertex));
            }
        }
        Backup { reward, terms }
    }

    /// Grid points per live-state axis (the resolution m).
    pub fn resolution(&self) -> u32 {
        self.m
    }

    /// The belief at a grid point: b_i = (x_i − x_{i+1}) / m.
    fn belief_of(&self, x: &[u32]) -> Vec<f64> {
        let m = f64::from(self.m);
        (0..x.len())
            .map(|i| f64::from(x[i] - x.get(i + 1).copied().unwrap_or(0)) / m)
            .collect()
    }

    /// The grid points of Freudenthal's simplex that contains `b` (a distribution over the
    /// live states) and their interpolation weights, zero weights left out. In coordinates
    /// x_i = m·Σ_{j≥i} b_j (x_0 = m) the grid points are the non-increasing integer
    /// vectors; with v = ⌊x⌋ and d = x − v sorted decreasingly (ties by index, so every
    /// vertex stays non-increasing), the vertices are v plus the unit vectors of the first
    /// j sorted coordinates, weighted by the differences of consecutive d.
    fn vertices(&self, b: &[f64]) -> Vec<(usize, f64)> {
        let m = f64::from(self.m);
        let k = b.len();
        let mut x = vec![0.0; k];
        let mut tail = 0.0;
        for i in (1..k).rev() {
            tail += b[i];
            x[i] = (m * tail).clamp(0.0, m);
        }
        x[0] = m;
        for i in 1..k {
            x[i] = x[i].min(x[i - 1]);
        }
        let base: Vec<u32> = x.iter().map(|&xi| xi.floor() as u32).collect();
        let frac: Vec<f64> = x
            .iter()
            .zip(&base)
            .map(|(&xi, &v)| xi - f64::from(v))
            .collect();
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&i, &j| frac[j].total_cmp(&frac[i]).then(i.cmp(&j)));
        let mut out = Vec::with_capacity(k + 1);
        let mut vertex = base;
        let mut previous = 1.0;
        for step in 0..=k {
            let next = order.get(step).map_or(0.0, |&i| frac[i]);
            let weight = previous - next;
            if weight > 0.0 {
                let i = *self
                    .index
                    .get(&vertex)
                    .expect("a Freudenthal vertex with weight is a grid point");
                out.push((i, weight));
            }
            if let Some(&i) = order.get(step) {
                vertex[i] += 1;
            }
            previous = next;
        }
        out
    }
}

/// One action's Bellman update at one grid point: r(b, a), and the successors'
/// interpolation as (P(o | b, a) × vertex weight, grid point) pairs.
struct Backup {
    reward: f64,
    terms: Vec<(f64, usize)>,
}

/// Points of the grid of resolution `m` over `k` states: C(m + k − 1, k − 1), saturating.
fn grid_size(m: u32, k: usize) -> usize {
    let mut c: u128 = 1;
    for i in 1..k as u128 {
        c = c * (u128::from(m) + i) / i;
        if c > MAX_POINTS as u128 {
            return usize::MAX;
        }
    }
    c as usize
}

/// Every non-increasing integer vector of length `k` with x_0 = m and x_{k−1} ≥ 0.
fn enumerate(m: u32, k: usize) -> Vec<Vec<u32>> {
    let mut out = Vec::new();
    let mut x = vec![m; k];
    fn fill(x: &mut Vec<u32>, i: usize, out: &mut Vec<Vec<u32>>) {
        if i == x.len() {
            out.push(x.clone());
            return;
        }
        for v in 0..=x[i - 1] {
            x[i] = v;
            fill(x, i + 1, out);
        }
    }
    fill(&mut x, 1, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(reward: f64, next: &[(usize, usize, f64)]) -> Transition {
        Transition {
            reward,
            next: next.to_vec(),
        }
    }

    #[test]
    fn freudenthal_weights_reconstruct_the_belief() {
        for k in 1..=4usize {
            let rows: Vec<Transition> = (0..k).map(|s| t(0.0, &[(s, 0, 1.0)])).collect();
            let live: Vec<Row> = rows.iter().map(|r| Row::Live(vec![r])).collect();
            let grid = GridBound::new(&live, 1, 0.9).expect("small");
            let points: Vec<(Vec<u32>, usize)> =
                grid.index.iter().map(|(p, &i)| (p.clone(), i)).collect();
            for seed in 0..50u32 {
                let raw: Vec<f64> = (0..k)
                    .map(|i| f64::from((seed * 7919 + i as u32 * 104_729) % 1000) + 0.5)
                    .collect();
                let total: f64 = raw.iter().sum();
                let b: Vec<f64> = raw.iter().map(|x| x / total).collect();
                let vertices = grid.vertices(&b);
                let weights: f64 = vertices.iter().map(|(_, w)| w).sum();
                assert!(
                    (weights - 1.0).abs() < 1e-12,
                    "k {k}: weights sum to {weights}"
                );
                assert!(vertices.len() <= k, "k {k}: {} vertices", vertices.len());
                let mut mix = vec![0.0; k];
                for &(v, w) in &vertices {
                    let point = &points.iter().find(|(_, i)| *i == v).expect("a point").0;
                    for (s, p) in grid.belief_of(point).into_iter().enumerate() {
                        mix[s] += w * p;
                    }
                }
                for s in 0..k {
                    assert!((mix[s] - b[s]).abs() < 1e-9, "k {k}: {mix:?} vs {b:?}");
                }
            }
        }
    }

    #[test]
    fn a_grid_point_interpolates_to_itself_and_the_grid_fits_its_budget() {
        let rows: Vec<Transition> = (0..3).map(|s| t(0.0, &[(s, 0, 1.0)])).collect();
        let live: Vec<Row> = rows.iter().map(|r| Row::Live(vec![r])).collect();
        let grid = GridBound::new(&live, 1, 0.9).expect("small");
        let m = grid.resolution();
        assert!(grid_size(m, 3) <= MAX_POINTS && grid_size(m + 1, 3) > MAX_POINTS);
        assert_eq!(grid.index.len(), grid_size(m, 3));
        let x = vec![m, 50, 20];
        let mf = f64::from(m);
        let b = [f64::from(m - 50) / mf, 30.0 / mf, 20.0 / mf];
        let heaviest = grid
            .vertices(&b)
            .into_iter()
            .max_by(|p, q| p.1.total_cmp(&q.1))
            .expect("a vertex");
        assert_eq!(heaviest.0, grid.index[&x]);
        assert!(heaviest.1 > 1.0 - 1e-9, "{heaviest:?}");
    }

    /// Two states, each announcing itself: the problem is fully observed, and V* is the
    /// Markov decision process's value, linear between the corners.
    #[test]
    fn a_fully_observed_problem_gets_its_exact_value() {
        // State 0 pays 1 for action 0, state 1 pays 2 for action 1; both stay put.
        let (a00, a01) = (t(1.0, &[(0, 0, 1.0)]), t(0.0, &[(0, 0, 1.0)]));
        let (a10, a11) = (t(0.0, &[(1, 1, 1.0)]), t(2.0, &[(1, 1, 1.0)]));
        let rows = [Row::Live(vec![&a00, &a01]), Row::Live(vec![&a10, &a11])];
        let grid = GridBound::new(&rows, 2, 0.9).expect("small");
        // The first step is blind: max(p·1, (1 − p)·2), then each state is known.
        for p in [0.0, 0.2, 0.5, 0.7, 1.0] {
            let exact = (p * 1.0f64).max((1.0 - p) * 2.0) + 0.9 * (p * 10.0 + (1.0 - p) * 20.0);
            let got = grid.at(&[p, 1.0 - p]);
            assert!(
                got >= exact - 1e-6,
                "at {p}: {got} below the optimum {exact}"
            );
            assert!(got - exact < 1e-3, "at {p}: {got} against {exact}");
        }
    }

    #[test]
    fn terminal_mass_is_worth_nothing_and_unknown_mass_has_no_bound() {
        let stop = t(5.0, &[(1, 0, 1.0)]);
        let rows = [Row::Live(vec![&stop]), Row::Terminal, Row::Unknown];
        let grid = GridBound::new(&rows, 1, 0.9).expect("small");
        assert!((grid.at(&[1.0, 0.0, 0.0]) - 5.0).abs() < 1e-9);
        assert!((grid.at(&[0.5, 0.5, 0.0]) - 2.5).abs() < 1e-9);
        assert_eq!(grid.at(&[0.0, 1.0]), 0.0);
        assert_eq!(grid.at(&[0.5, 0.0, 0.5]), f64::INFINITY);
        // A live state stepping into an unknown one: no bound at all.
        let lost = t(1.0, &[(1, 0, 1.0)]);
        assert!(GridBound::new(&[Row::Live(vec![&lost]), Row::Unknown], 1, 0.9).is_none());
    }
}
