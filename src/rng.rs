//! Deterministic random streams.
//!
//! Every random number in px4-cas comes from a stream named by `(seed, purpose, index…)`.
//! A stream does not depend on which thread draws from it or in what order work is
//! scheduled, so a solve or a campaign gives the same bytes for any thread count
//! (ARCHITECTURE.md, rule 3). Two streams with different keys are statistically
//! independent; two uses of the same key are the *same* numbers, which is how common
//! random numbers are obtained when candidates are compared.

use rand_pcg::Pcg64Mcg;

/// The generator every stream uses: small, fast, and cheap to create per particle.
pub type Rng = Pcg64Mcg;

/// What a stream is used for; part of the stream's key so that purposes never collide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// Particles of the initial belief.
    InitialBelief = 1,
    /// Extra particles drawn to refill a child belief.
    BeliefRefill = 2,
    /// The one-step transition of a particle during a backup.
    BackupStep = 3,
    /// Rollouts that choose a backup's successor nodes.
    BackupSelect = 4,
    /// Rollouts that score a chosen node (independent of the selection).
    BackupScore = 5,
    /// Rollouts that give a new belief its first lower bound.
    BeliefLowerBound = 6,
    /// Independent evaluation runs (`policy eval`).
    Evaluation = 7,
    /// The one-step transitions that build a belief's children.
    Expansion = 8,
    /// A simulated encounter's geometry (offsets, angles, phases).
    Scenario = 9,
    /// A simulated intruder's turn draws, one per step.
    Intruder = 10,
    /// The bench's ADS-B flood (`px4-cas inject --flood-per-s`).
    Flood = 11,
    /// The solver's checks of its graph while solving (which graph it returns).
    SolverCheck = 12,
    /// The solver's final simulation of the graph it returns (its reported lower bound).
    SolverReport = 13,
    /// The simulations behind a finite-state problem's cached α-values (the solver).
    Alpha = 14,
    /// A simulated intruder's report errors (`sensor.position_sigma_m`), one pair per
    /// decision.
    ReportError = 15,
}

/// SplitMix64 finaliser: a bijective mixer with full avalanche.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stream for step `step` of an episode whose streams derive from `base`. Rollouts
/// draw each step's numbers from its own sub-stream, so two policies simulated from the same
/// episode key see the same randomness at step t even when their actions consumed different
/// amounts of it earlier: comparisons stay on common random numbers for the whole episode.
pub fn step_stream(base: u64, step: u64) -> Rng {
    let hi = mix(base ^ mix(step));
    let lo = mix(hi.wrapping_add(base));
    Pcg64Mcg::new((u128::from(hi) << 64) | u128::from(lo | 1))
}

/// The stream for `seed`, `purpose` and a path of indices (e.g. backup number, particle).
pub fn stream(seed: u64, purpose: Purpose, indices: &[u64]) -> Rng {
    let mut hi = mix(seed ^ mix(purpose as u64));
    let mut lo = mix(hi ^ 0x5851_F42D_4C95_7F2D);
    for &i in indices {
        hi = mix(hi ^ mix(i));
        lo = mix(lo.wrapping_add(hi) ^ i.rotate_left(17));
    }
    Pcg64Mcg::new((u128::from(hi) << 64) | u128::from(lo | 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn same_key_gives_same_numbers() {
        let a: Vec<u64> = (0..4).map(|_| 0).collect();
        let mut s1 = stream(7, Purpose::BackupStep, &[3, 9]);
        let mut s2 = stream(7, Purpose::BackupStep, &[3, 9]);
        let x: Vec<u64> = a.iter().map(|_| s1.gen()).collect();
        let y: Vec<u64> = a.iter().map(|_| s2.gen()).collect();
        assert_eq!(x, y);
    }

    #[test]
    fn different_keys_give_different_numbers() {
        let first = |seed, purpose, idx: &[u64]| stream(seed, purpose, idx).gen::<u64>();
        let base = first(7, Purpose::BackupStep, &[3, 9]);
        assert_ne!(base, first(8, Purpose::BackupStep, &[3, 9]));
        assert_ne!(base, first(7, Purpose::BackupSelect, &[3, 9]));
        assert_ne!(base, first(7, Purpose::BackupStep, &[9, 3]));
        assert_ne!(base, first(7, Purpose::BackupStep, &[3]));
    }
}
