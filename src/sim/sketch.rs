//! Streaming summaries of one campaign metric, in memory independent of the number of
//! encounters and mergeable across threads, shards and machines bit for bit.
//!
//! A campaign of 10⁹ encounters cannot keep every encounter's metrics to sort them, so each
//! metric is summarised as it is flown, in integers only — which is what makes any split of
//! a campaign, merged in any order, give exactly the single run's result:
//! - its count, and its sum and sum of squares in fixed point (2⁻³² of the unit, in
//!   `i128`), for the mean and standard deviation;
//! - an HdrHistogram (the `hdrhistogram` crate) of its values in steps of `resolution`,
//!   with 3 significant digits, for the quantiles.
//!
//! **Quantile error bound.** The reported q-quantile is within
//! [`RELATIVE_ERROR`] × x + one `resolution` step of x, the ⌈q·n⌉-th smallest value
//! (HdrHistogram's buckets are at most 1/1024 of their value wide and the report is the
//! bucket's midpoint; the step is the rounding to `resolution`). Means are exact to
//! 2⁻³² of the unit per value.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Significant decimal digits kept by the histograms.
const SIGNIFICANT_DIGITS: u8 = 3;
/// Fixed-point scale of the sums: 2³² steps per unit.
const SUM_SCALE: f64 = 4_294_967_296.0;
/// The quantiles' relative error bound (half of HdrHistogram's 1/1024 bucket width).
pub const RELATIVE_ERROR: f64 = 1.0 / 2048.0;

/// Mean, standard deviation, median and 95th percentile of a metric.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Distribution {
    pub n: u64,
    pub mean: f64,
    /// Sample standard deviation (n − 1); NaN (null) below two values.
    pub sd: f64,
    pub median: f64,
    pub p95: f64,
}

/// The streaming summary of one metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    /// The histogram's step, in the metric's unit (e.g. 0.001 for millimetres of metres).
    resolution: f64,
    n: u64,
    /// Σ round(x · 2³²).
    sum: i128,
    /// Σ round(x² · 2³²).
    sum_sq: i128,
    histogram: Histogram<u64>,
}

/// How a [`Column`] is written into a campaign part: integers only, the sums as decimal
/// strings (they do not fit a JSON reader's doubles), the histogram as `[value, count]`
/// pairs of its non-empty buckets in steps of `resolution`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColumnRecord {
    pub resolution: f64,
    pub n: u64,
    pub sum: String,
    pub sum_sq: String,
    pub histogram: Vec<[u64; 2]>,
}

impl Column {
    /// An empty summary whose quantiles are kept in steps of `resolution` (> 0).
    pub fn new(resolution: f64) -> Column {
        debug_assert!(resolution > 0.0);
        Column {
            resolution,
            n: 0,
            sum: 0,
            sum_sq: 0,
            histogram: Histogram::new(SIGNIFICANT_DIGITS).expect("3 significant digits are valid"),
        }
    }

    /// Adds one value (finite and ≥ 0, as every campaign metric is; a rounding residue
    /// below zero counts as zero in the histogram).
    pub fn record(&mut self, x: f64) {
        debug_assert!(x.is_finite(), "campaign metrics are finite: {x}");
        self.n += 1;
        self.sum += (x * SUM_SCALE).round() as i128;
        self.sum_sq += (x * x * SUM_SCALE).round() as i128;
        self.histogram
            .record((x / self.resolution).round().max(0.0) as u64)
            .expect("an auto-resizing histogram takes any u64");
    }

    /// Adds everything `other` summarised (of the same resolution).
    pub fn merge(&mut self, other: &Column) {
        debug_assert_eq!(self.resolution, other.resolution);
        self.n += other.n;
        self.sum += other.sum;
        self.sum_sq += other.sum_sq;
        self.histogram
            .add(&other.histogram)
            .expect("auto-resizing histograms of one precision add");
    }

    /// The summary's statistics; NaNs (serialised as null) when it is empty.
    pub fn distribution(&self) -> Distribution {
        let n = self.n as f64;
        let mean = self.sum as f64 / SUM_SCALE / n;
        let sd = if self.n < 2 {
            f64::NAN
        } else {
            let ss = self.sum_sq as f64 / SUM_SCALE - n * mean * mean;
            (ss.max(0.0) / (n - 1.0)).sqrt()
        };
        Distribution {
            n: self.n,
            mean,
            sd,
            median: self.quantile(0.5),
            p95: self.quantile(0.95),
        }
    }

    /// The q-quantile, within the bound in the module's documentation; NaN when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let h = &self.histogram;
        h.median_equivalent(h.value_at_quantile(q)) as f64 * self.resolution
    }

    pub fn record_of(&self) -> ColumnRecord {
        ColumnRecord {
            resolution: self.resolution,
            n: self.n,
            sum: self.sum.to_string(),
            sum_sq: self.sum_sq.to_string(),
            histogram: self
                .histogram
                .iter_recorded()
                .map(|v| [v.value_iterated_to(), v.count_at_value()])
                .collect(),
        }
    }

    /// Rebuilds a summary from its record, checking it against the `resolution` this
    /// metric is kept at and for consistency (the histogram holds exactly `n` values).
    pub fn from_record(record: &ColumnRecord, resolution: f64) -> Result<Column, String> {
        if record.resolution != resolution {
            return Err(format!(
                "resolution {} where this metric is kept at {resolution}",
                record.resolution
            ));
        }
        let int = |name: &str, s: &str| {
            s.parse::<i128>()
                .map_err(|_| format!("{name} {s:?} is not an integer"))
        };
        let mut column = Column::new(resolution);
        column.n = record.n;
        column.sum = int("sum", &record.sum)?;
        column.sum_sq = int("sum_sq", &record.sum_sq)?;
        for &[value, count] in &record.histogram {
            column
                .histogram
                .record_n(value, count)
                .map_err(|e| format!("histogram value {value} × {count}: {e:?}"))?;
        }
        if column.histogram.len() != record.n {
            return Err(format!(
                "the histogram holds {} values but n is {}",
                column.histogram.len(),
                record.n
            ));
        }
        Ok(column)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stats::quantile;
    use rand::{Rng as _, SeedableRng as _};

    fn column_of(values: &[f64]) -> Column {
        let mut c = Column::new(0.001);
        values.iter().for_each(|&x| c.record(x));
        c
    }

    /// Metre-like values over four decades, as minDis and incFltDis are.
    fn sample(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        (0..n)
            .map(|_| 10f64.powf(rng.gen_range(-1.0..3.0)))
            .collect()
    }

    #[test]
    fn any_split_merged_in_any_order_is_the_whole_bit_for_bit() {
        let values = sample(10_000, 1);
        let whole = column_of(&values);
        let (a, rest) = values.split_at(1234);
        let (b, c) = rest.split_at(5000);
        let mut merged = column_of(c);
        merged.merge(&column_of(a));
        merged.merge(&column_of(b));
        assert_eq!(merged, whole);
        let (d, w) = (merged.distribution(), whole.distribution());
        assert_eq!(
            (d.mean.to_bits(), d.sd.to_bits(), d.median, d.p95),
            (w.mean.to_bits(), w.sd.to_bits(), w.median, w.p95)
        );
    }

    #[test]
    fn quantiles_are_within_the_stated_bound_of_the_order_statistic() {
        let mut values = sample(100_000, 2);
        let column = column_of(&values);
        values.sort_unstable_by(f64::total_cmp);
        for q in [0.01, 0.25, 0.5, 0.95, 0.99, 1.0] {
            let rank = ((q * values.len() as f64).ceil() as usize).max(1);
            let exact = values[rank - 1];
            let got = column.quantile(q);
            let bound = RELATIVE_ERROR * exact + 0.001;
            assert!(
                (got - exact).abs() <= bound,
                "q {q}: {got} vs {exact} (±{bound})"
            );
        }
    }

    #[test]
    fn mean_and_sd_agree_with_the_two_pass_formulas() {
        let values = sample(50_000, 3);
        let d = column_of(&values).distribution();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!((d.mean - mean).abs() <= 1e-9 * mean, "{} vs {mean}", d.mean);
        assert!((d.sd - sd).abs() <= 1e-9 * sd, "{} vs {sd}", d.sd);
        assert_eq!(d.n, 50_000);
    }

    #[test]
    fn small_integers_are_exact() {
        let mut c = Column::new(1.0);
        for x in [0.0, 1.0, 1.0, 2.0, 7.0] {
            c.record(x);
        }
        let d = c.distribution();
        assert_eq!((d.mean, d.median, d.p95), (2.2, 1.0, 7.0));
        let sorted = [0.0, 1.0, 1.0, 2.0, 7.0];
        assert_eq!(d.median, quantile(&sorted, 0.5));
    }

    #[test]
    fn an_empty_summary_is_all_nan_and_one_value_has_no_sd() {
        let d = Column::new(0.001).distribution();
        assert!(d.mean.is_nan() && d.median.is_nan() && d.p95.is_nan() && d.sd.is_nan());
        let d = column_of(&[4.2]).distribution();
        assert!(d.sd.is_nan() && (d.mean - 4.2).abs() < 1e-9 && (d.median - 4.2).abs() < 0.003);
    }

    #[test]
    fn a_record_round_trips_and_an_inconsistent_one_is_refused() {
        let column = column_of(&sample(1000, 4));
        let record = column.record_of();
        assert_eq!(Column::from_record(&record, 0.001).unwrap(), column);
        assert!(Column::from_record(&record, 1.0)
            .unwrap_err()
            .contains("resolution 0.001 where this metric is kept at 1"));
        let mut short = record.clone();
        short.n += 1;
        assert!(Column::from_record(&short, 0.001)
            .unwrap_err()
            .contains("the histogram holds 1000 values but n is 1001"));
        let mut garbled = record;
        garbled.sum = "12x".into();
        assert!(Column::from_record(&garbled, 0.001)
            .unwrap_err()
            .contains("sum \"12x\" is not an integer"));
    }
}
