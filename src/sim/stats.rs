//! The statistics a campaign reports: exact binomial intervals for rare NMACs, the paired
//! risk ratio against the unequipped aircraft, and distribution summaries of the metrics.
//!
//! A million encounters with a handful of NMACs is exactly where normal approximations
//! fail, so the NMAC probability gets the Clopper–Pearson interval (exact, never below 0
//! or above 1, honest at zero events). Both controllers fly the *same* encounters, so the
//! risk ratio uses the matched-pairs variance, which is what makes small differences
//! visible at all.

use serde::Serialize;

/// ln Γ(x) for x > 0 (Lanczos, g = 7, n = 9; relative error ≈ 1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1−x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + G + 0.5;
    let sum = C[1..]
        .iter()
        .enumerate()
        .fold(C[0], |acc, (i, c)| acc + c / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// The continued fraction of the incomplete beta function (modified Lentz).
fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    d = 1.0 / if d.abs() < TINY { TINY } else { d };
    let mut h = d;
    for m in 1..=300 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        for aa in [
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ] {
            d = 1.0 + aa * d;
            d = 1.0 / if d.abs() < TINY { TINY } else { d };
            c = 1.0 + aa / c;
            if c.abs() < TINY {
                c = TINY;
            }
            h *= d * c;
            if (d * c - 1.0).abs() < 1e-15 {
                return h;
            }
        }
    }
    h
}

/// The regularised incomplete beta function I_x(a, b).
fn beta_cdf(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_fraction(b, a, 1.0 - x) / b
    }
}

/// The p-quantile of Beta(a, b), by bisection (the CDF is monotone; 200 halvings reach the
/// resolution of f64).
fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if beta_cdf(mid, a, b) < p {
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

/// Mean, median and 95th percentile of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Distribution {
    pub n: usize,
    pub mean: f64,
    pub median: f64,
    pub p95: f64,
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

impl Distribution {
    /// Summarises `values` (sorted in place). An empty sample gives NaNs, serialised as null.
    pub fn of(values: &mut [f64]) -> Distribution {
        values.sort_unstable_by(f64::total_cmp);
        let n = values.len();
        let mean = if n == 0 {
            f64::NAN
        } else {
            values.iter().sum::<f64>() / n as f64
        };
        Distribution {
            n,
            mean,
            median: quantile(values, 0.5),
            p95: quantile(values, 0.95),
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
        assert!(close(p.ci95[0], 6.187e-7, 2e-10) && close(p.ci95[1], 8.767e-6, 2e-9));
    }

    #[test]
    fn ln_gamma_is_exact_on_factorials() {
        for (n, fact) in [(1.0, 1.0f64), (5.0, 24.0), (11.0, 3_628_800.0)] {
            assert!(close(ln_gamma(n), fact.ln(), 1e-10));
        }
        assert!(close(
            ln_gamma(0.5),
            std::f64::consts::PI.sqrt().ln(),
            1e-10
        ));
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

    #[test]
    fn distribution_uses_interpolated_order_statistics() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        let d = Distribution::of(&mut v);
        assert_eq!((d.n, d.mean, d.median), (4, 2.5, 2.5));
        assert!(close(d.p95, 3.85, 1e-12));
        assert!(Distribution::of(&mut []).mean.is_nan());
    }
}
