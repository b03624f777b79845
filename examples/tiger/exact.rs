//! An exact solver for small finite POMDPs given as explicit matrices — the oracle that
//! MCVI's Tiger results are measured against (`examples/tiger/main.rs`,
//! `tests/suite/tiger_family.rs`). MCVI only ever reports bounds and simulated values; this file
//! says what the optimum actually is.
//!
//! It runs value iteration over α-vectors with exact pruning, and it only accepts
//! **two-state** problems. A belief is then p = P(state 0) ∈ [0, 1] and an α-vector is a
//! line over [0, 1], so
//!
//! * pruning a set of vectors to the ones that matter is the upper envelope of lines on
//!   [0, 1], computed exactly by a monotone hull (no linear programs, no sampled beliefs);
//! * the cross sum of two envelopes is their pointwise sum, a merge of breakpoints, so a
//!   backup costs O(n log n) in the number of vectors n rather than the n² sums of a pruned
//!   cross sum (the family's hardest variant needs about 2,300 vectors);
//! * the residual ‖V_{n+1} − V_n‖∞ is exact too: the difference of two piecewise-linear
//!   functions is largest at a breakpoint of one of them or at an end.
//!
//! Each backup is the exact Bellman operator on the piecewise-linear value function, so the
//! standard bound applies: once the residual is ε, V_{n+1} is within ε·γ/(1−γ) of V* at
//! every belief. [`FinitePomdp::solve`] iterates until that bound is below its tolerance.

use std::fmt;

/// How close to the optimum [`FinitePomdp::solve`] gets by default.
pub const TOLERANCE: f64 = 1e-6;

/// Value-iteration sweeps before [`FinitePomdp::solve`] gives up.
const MAX_SWEEPS: usize = 1_000_000;

/// A POMDP with finitely many states, actions and observations, given explicitly.
#[derive(Clone, Debug, PartialEq)]
pub struct FinitePomdp {
    pub num_states: usize,
    pub num_actions: usize,
    pub num_observations: usize,
    /// `transition[a][s][s']` = P(s' | s, a).
    pub transition: Vec<Vec<Vec<f64>>>,
    /// `observation[a][s'][o]` = P(o | s', a): the observation the next state emits.
    pub observation: Vec<Vec<Vec<f64>>>,
    /// `reward[a][s]`: the expected immediate reward of `a` in `s`.
    pub reward: Vec<Vec<f64>>,
    /// γ, in [0, 1).
    pub discount: f64,
}

/// Why a problem cannot be solved here.
#[derive(Clone, Debug, PartialEq)]
pub enum ExactError {
    /// Only two-state problems are supported (then pruning is exact and cheap).
    NotTwoStates(usize),
    /// A matrix does not have the declared dimensions, or the problem has no action or
    /// no observation.
    Shape(String),
    /// A row that should be a probability distribution is not one.
    NotADistribution(String),
    /// γ outside [0, 1).
    Discount(f64),
    /// The residual did not get small enough within the sweep budget.
    NoConvergence { sweeps: usize, residual: f64 },
}

impl fmt::Display for ExactError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExactError::NotTwoStates(n) => {
                write!(
                    f,
                    "the exact solver handles two-state POMDPs only, not {n} states"
                )
            }
            ExactError::Shape(what) => write!(f, "wrong shape: {what}"),
            ExactError::NotADistribution(what) => write!(f, "not a distribution: {what}"),
            ExactError::Discount(g) => write!(f, "discount {g} is not in [0, 1)"),
            ExactError::NoConvergence { sweeps, residual } => {
                write!(
                    f,
                    "no convergence after {sweeps} sweeps (residual {residual:e})"
                )
            }
        }
    }
}

impl std::error::Error for ExactError {}

/// One α-vector: the value, in each state, of a conditional plan that starts with
/// `action`. Over beliefs it is the line p ↦ p·values\[0\] + (1 − p)·values\[1\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Alpha {
    pub action: usize,
    pub values: [f64; 2],
}

impl Alpha {
    /// The plan's value at the belief P(state 0) = `p`.
    pub fn at(&self, p: f64) -> f64 {
        p * self.values[0] + (1.0 - p) * self.values[1]
    }
    fn intercept(&self) -> f64 {
        self.values[1]
    }
    fn slope(&self) -> f64 {
        self.values[0] - self.values[1]
    }
}

/// Where line `b` (the steeper) starts to beat line `a`.
fn crossing(a: &Alpha, b: &Alpha) -> f64 {
    (a.intercept() - b.intercept()) / (b.slope() - a.slope())
}

/// The upper envelope of `lines` over [0, 1]: the lines that are strictly best somewhere
/// in [0, 1], by increasing slope (so left to right).
fn envelope(mut lines: Vec<Alpha>) -> Vec<Alpha> {
    lines.sort_by(|a, b| {
        a.slope()
            .total_cmp(&b.slope())
            .then(b.intercept().total_cmp(&a.intercept()))
    });
    // Of lines with the same slope only the first (highest) can matter.
    lines.dedup_by(|later, kept| later.slope() == kept.slope());
    let mut hull: Vec<Alpha> = Vec::with_capacity(lines.len());
    for line in lines {
        // `line` is steeper than everything on the hull: it beats the last hull line from
        // their crossing on, so that line goes if the crossing is not after its own start.
        while let Some(last) = hull.last() {
            let start = match hull.len() {
                1 => 0.0,
                n => crossing(&hull[n - 2], last),
            };
            if crossing(last, &line) <= start {
                hull.pop();
            } else {
                break;
            }
        }
        if hull.last().is_none_or(|last| crossing(last, &line) < 1.0) {
            hull.push(line);
        }
    }
    hull
}

/// The breakpoints of an envelope, left to right.
fn breakpoints(hull: &[Alpha]) -> impl Iterator<Item = f64> + '_ {
    hull.windows(2).map(|w| crossing(&w[0], &w[1]))
}

/// The envelope `hull` at each of the increasing `points`, by one walk along it: the best
/// line only moves right as p grows, and along an envelope the lines' values at p rise to
/// the best one and fall after it.
fn along(hull: &[Alpha], points: &[f64]) -> Vec<f64> {
    let mut i = 0;
    points
        .iter()
        .map(|&p| {
            while i + 1 < hull.len() && hull[i + 1].at(p) >= hull[i].at(p) {
                i += 1;
            }
            hull[i].at(p)
        })
        .collect()
}

/// sup over p ∈ [0, 1] of |V_a(p) − V_b(p)| for two envelopes: attained at an end or at a
/// breakpoint of either, since the difference is linear in between.
fn sup_distance(a: &[Alpha], b: &[Alpha]) -> f64 {
    let mut points: Vec<f64> = [0.0, 1.0]
        .into_iter()
        .chain(breakpoints(a))
        .chain(breakpoints(b))
        .map(|p| p.clamp(0.0, 1.0))
        .collect();
    points.sort_by(f64::total_cmp);
    along(a, &points)
        .into_iter()
        .zip(along(b, &points))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The result of [`FinitePomdp::solve`]: a value function within `error_bound` of V*.
#[derive(Clone, Debug, PartialEq)]
pub struct ExactSolution {
    /// The envelope of V, left (p = 0) to right (p = 1).
    pub alphas: Vec<Alpha>,
    /// Bellman backups done.
    pub sweeps: usize,
    /// ‖V − V_previous‖∞ at the last sweep.
    pub residual: f64,
    /// residual·γ/(1−γ): the guaranteed distance of V from V* at every belief.
    pub error_bound: f64,
}

impl ExactSolution {
    /// The best plan at the belief P(state 0) = `p`: a binary search for the piece of the
    /// envelope that holds `p` (a simulated policy asks this every step).
    pub fn best(&self, p: f64) -> &Alpha {
        let hull = &self.alphas;
        // The first line whose right-hand breakpoint is at or after p.
        let (mut lo, mut hi) = (0, hull.len() - 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if crossing(&hull[mid], &hull[mid + 1]) < p {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        // Rounding may put a breakpoint on the wrong side of p: ask the neighbours too.
        hull[lo.saturating_sub(1)..(lo + 2).min(hull.len())]
            .iter()
            .max_by(|a, b| a.at(p).total_cmp(&b.at(p)))
            .expect("an envelope is never empty")
    }
    /// V at the belief P(state 0) = `p`.
    pub fn value(&self, p: f64) -> f64 {
        self.best(p).at(p)
    }
    /// The first action of the best plan at the belief P(state 0) = `p`.
    #[allow(dead_code)] // the example needs values only; tests/suite/tiger_family.rs runs the policy
    pub fn action(&self, p: f64) -> usize {
        self.best(p).action
    }
}

impl FinitePomdp {
    /// Checks the dimensions, that every row is a distribution and that γ ∈ [0, 1);
    /// two states only.
    pub fn validate(&self) -> Result<(), ExactError> {
        if self.num_states != 2 {
            return Err(ExactError::NotTwoStates(self.num_states));
        }
        if !(0.0..1.0).contains(&self.discount) {
            return Err(ExactError::Discount(self.discount));
        }
        let (ns, na, no) = (self.num_states, self.num_actions, self.num_observations);
        if na == 0 || no == 0 {
            return Err(ExactError::Shape(format!(
                "{na} actions, {no} observations"
            )));
        }
        let shape = |name: &str, ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(ExactError::Shape(name.to_string()))
            }
        };
        shape(
            "transition[a][s][s']",
            self.transition.len() == na
                && self
                    .transition
                    .iter()
                    .all(|t| t.len() == ns && t.iter().all(|row| row.len() == ns)),
        )?;
        shape(
            "observation[a][s'][o]",
            self.observation.len() == na
                && self
                    .observation
                    .iter()
                    .all(|z| z.len() == ns && z.iter().all(|row| row.len() == no)),
        )?;
        shape(
            "reward[a][s]",
            self.reward.len() == na
                && self
                    .reward
                    .iter()
                    .all(|r| r.len() == ns && r.iter().all(|x| x.is_finite())),
        )?;
        let rows = |name: &str, m: &[Vec<Vec<f64>>]| {
            for (a, rows) in m.iter().enumerate() {
                for (s, row) in rows.iter().enumerate() {
                    let sum: f64 = row.iter().sum();
                    if row.iter().any(|&x| !(0.0..=1.0).contains(&x)) || (sum - 1.0).abs() > 1e-9 {
                        return Err(ExactError::NotADistribution(format!(
                            "{name}[{a}][{s}] = {row:?}"
                        )));
                    }
                }
            }
            Ok(())
        };
        rows("transition", &self.transition)?;
        rows("observation", &self.observation)
    }

    /// The belief P(state 0) after taking `action` at belief `p` and observing
    /// `observation` (Bayes' rule; `p` itself if the observation is impossible there).
    #[allow(dead_code)] // the example needs values only; tests/suite/tiger_family.rs runs the policy
    pub fn update(&self, p: f64, action: usize, observation: usize) -> f64 {
        let b = [p, 1.0 - p];
        let joint: [f64; 2] = std::array::from_fn(|s2| {
            (0..2)
                .map(|s| b[s] * self.transition[action][s][s2])
                .sum::<f64>()
                * self.observation[action][s2][observation]
        });
        let total = joint[0] + joint[1];
        if total > 0.0 {
            joint[0] / total
        } else {
            p
        }
    }

    /// Value iteration from V = 0 until V is within `tolerance` of V* at every belief
    /// (use [`TOLERANCE`]). Two-state problems only: anything else is an error.
    pub fn solve(&self, tolerance: f64) -> Result<ExactSolution, ExactError> {
        self.validate()?;
        let gamma = self.discount;
        let mut v = vec![Alpha {
            action: 0,
            values: [0.0; 2],
        }];
        for sweep in 1..=MAX_SWEEPS {
            let next = self.backup(&v);
            let residual = sup_distance(&next, &v);
            v = next;
            let error_bound = if gamma == 0.0 {
                0.0
            } else {
                residual * gamma / (1.0 - gamma)
            };
            if error_bound <= tolerance {
                return Ok(ExactSolution {
                    alphas: v,
                    sweeps: sweep,
                    residual,
                    error_bound,
                });
            }
            if sweep == MAX_SWEEPS {
                return Err(ExactError::NoConvergence {
                    sweeps: sweep,
                    residual,
                });
            }
        }
        unreachable!("the last sweep returns")
    }

    /// One exact Bellman backup of the envelope `v`: for each action, the envelope of the
    /// reward plus the cross sum over observations of the back-projected vectors (a
    /// pointwise sum of envelopes, see [`sum`]); then the envelope of the union over
    /// actions.
    fn backup(&self, v: &[Alpha]) -> Vec<Alpha> {
        let gamma = self.discount;
        let mut all = Vec::new();
        for a in 0..self.num_actions {
            let mut plans = vec![Alpha {
                action: a,
                values: [self.reward[a][0], self.reward[a][1]],
            }];
            for o in 0..self.num_observations {
                let projected = envelope(
                    v.iter()
                        .map(|alpha| Alpha {
                            action: a,
                            values: std::array::from_fn(|s| {
                                gamma
                                    * (0..2)
                                        .map(|s2| {
                                            self.transition[a][s][s2]
                                                * self.observation[a][s2][o]
                                                * alpha.values[s2]
                                        })
                                        .sum::<f64>()
                            }),
                        })
                        .collect(),
                );
                plans = sum(&plans, &projected);
            }
            all.extend(plans);
        }
        envelope(all)
    }
}

/// The envelope of the cross sum {α + β : α ∈ `a`, β ∈ `b`} of two envelopes. Its upper
/// envelope is the pointwise sum max α + max β, whose pieces are the pairs active between
/// consecutive breakpoints of either: a merge of the two breakpoint lists, linear in their
/// lengths, instead of pruning all |a|·|b| sums. The result keeps `a`'s actions.
fn sum(a: &[Alpha], b: &[Alpha]) -> Vec<Alpha> {
    let add = |x: &Alpha, y: &Alpha| Alpha {
        action: x.action,
        values: [x.values[0] + y.values[0], x.values[1] + y.values[1]],
    };
    let next = |hull: &[Alpha], i: usize| match hull.get(i + 1) {
        Some(after) => crossing(&hull[i], after),
        None => f64::INFINITY,
    };
    let (mut i, mut j) = (0, 0);
    let mut pieces = vec![add(&a[0], &b[0])];
    while i + 1 < a.len() || j + 1 < b.len() {
        let (x, y) = (next(a, i), next(b, j));
        if x <= y {
            i += 1;
        }
        if y <= x {
            j += 1;
        }
        pieces.push(add(&a[i], &b[j]));
    }
    // Breakpoints that (nearly) coincide can leave an empty piece; the envelope drops it.
    envelope(pieces)
}
