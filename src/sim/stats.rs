//! The statistics a campaign reports: exact binomial intervals for rare NMACs, the paired
//! risk ratio against the unequipped aircraft, and order-statistic quantiles of small samples
//! (a campaign's metrics are summarised by [`super::sketch`]).
//!
//! A million encounters with a handful of NMACs is exactly where normal approximations
//! fail, so the NMAC probability gets the Clopper–Pearson interval (exact, never below 0
//! or above 1, honest at zero events). Both controllers fly the *same* encounters, so the
//! risk ratio uses the matched-pairs variance, which is what makes small differences
//! visible at all. The Beta distribution behind Clopper–Pearson is `statrs`'s; its
//! quantile is found here by bisection on `statrs`'s CDF, because `statrs`'s own inverse
//! (AS 64 with Newton steps) misses by 0.15% at the shapes of a rare event in a big campaign
//! (3 in 10⁶: 6.196e-7 where the exact bound is 6.187e-7).

use serde::Serialize;
use statrs::distribution::{Beta, ContinuousCDF};

/// The p-quantile of Beta(a, b), for a, b > 0 (which Clopper–Pearson guarantees), by
/// bisection (the CDF is monotone; 200 halvings reach the resolution of f64).
fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let beta = Beta::new(a, b).expect("Clopper–Pearson's Beta shapes are positive");
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if beta.cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// An estimated probability with its 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Proportion {
    pub count: u64,
    pub trials: u64,
    pub rate: f64,
    pub ci95: [f64; 2],
}

impl Proportion {
    /// `count` events in `trials` with the exact (Clopper–Pearson) 95% interval.
    pub fn clopper_pearson(count: u64, trials: u64) -> Proportion {
        let (k, n) = (count as f64, trials as f64);
        let alpha = 0.05;
        let lower = if count == 0 {
            0.0
        } else {
            beta_quantile(alpha / 2.0, k, n - k + 1.0)
        };
        let upper = if count == trials {
            1.0
        } else {
            beta_quantile(1.0 - alpha / 2.0, k + 1.0, n - k)
        };
        Proportion {
            count,
            trials,
            rate: if trials == 0 { 0.0 } else { k / n },
            ci95: [lower, upper],
        }
    }
}

/// The ratio of two event rates measured on the same trials, with a 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RiskRatio {
    /// `None` when the reference had no events (the ratio is undefined).
    pub value: Option<f64>,
    /// `None` when either side had no events (the log-scale interval is undefined).
    pub ci95: Option<[f64; 2]>,
}

impl RiskRatio {
    /// From matched pairs: `both` trials with an event under both controllers, `only_a`
    /// with one only under A (the controller), `only_b` with one only under B (the
    /// reference). RR = (both + only_a) / (both + only_b); var ln RR = (only_a + only_b) /
    /// ((both + only_a)(both + only_b)).
    pub fn paired(both: u64, only_a: u64, only_b: u64) -> RiskRatio {
        let (a, b) = ((both + only_a) as f64, (both + only_b) as f64);
        if b == 0.0 {
            return RiskRatio {
                value: None,
                ci95: None,
            };
        }
        let value = a / b;
        let ci95 = (a > 0.0).then(|| {
            let se = (((only_a + only_b) as f64) / (a * b)).sqrt();
            [value * (-1.96 * se).exp(), value * (1.96 * se).exp()]
        });
        RiskRatio {
            value: Some(value),
            ci95,
        }
    }
}

/// The q-quantile of sorted values, interpolating between order statistics (type 7).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = q * (n - 1) as f64;
            let i = h.floor() as usize;
            let frac = h - i as f64;
            if i + 1 < n {
                sorted[i] + frac * (sorted[i + 1] - sorted[i])
            } else {
                sorted[n - 1]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn clopper_pearson_matches_closed_forms_and_tables() {
        // Zero events in 10: upper = 1 − 0.025^(1/10).
        let p = Proportion::clopper_pearson(0, 10);
        assert_eq!(p.ci95[0], 0.0);
        assert!(close(p.ci95[1], 1.0 - 0.025f64.powf(0.1), 1e-9), "{p:?}");
        // All events: lower = 0.025^(1/n).
        let p = Proportion::clopper_pearson(20, 20);
        assert!(close(p.ci95[0], 0.025f64.powf(1.0 / 20.0), 1e-9));
        assert_eq!(p.ci95[1], 1.0);
        // 5 of 10: the textbook [0.1871, 0.8129].
        let p = Proportion::clopper_pearson(5, 10);
        assert!(close(p.ci95[0], 0.187_086, 1e-5) && close(p.ci95[1], 0.812_914, 1e-5));
        // A rare event in a big campaign: 3 in 1,000,000 → [6.19e-7, 8.77e-6].
        let p = Proportion::clopper_pearson(3, 1_000_000);
        assert!(
            close(p.ci95[0], 6.187e-7, 2e-10) && close(p.ci95[1], 8.767e-6, 2e-9),
            "{p:?}"
        );
    }

    #[test]
    fn paired_risk_ratio_counts_discordant_pairs() {
        // 10 NMACs under the controller, 40 under the reference, 5 in common.
        let rr = RiskRatio::paired(5, 5, 35);
        assert!(close(rr.value.unwrap(), 0.25, 1e-12));
        let [lo, hi] = rr.ci95.unwrap();
        let se = (40.0f64 / (10.0 * 40.0)).sqrt();
        assert!(close(lo, 0.25 * (-1.96 * se).exp(), 1e-12) && hi > 0.25);
        assert_eq!(RiskRatio::paired(0, 0, 0).value, None);
        assert_eq!(RiskRatio::paired(0, 0, 7).value, Some(0.0));
        assert_eq!(RiskRatio::paired(0, 0, 7).ci95, None);
    }
}
