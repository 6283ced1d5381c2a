//! Exact distributions of measured times and the ratios between two of them.
//!
//! Every comparison in the benchmark computes both sides' figures from their raw samples with
//! this one piece of code (nearest-rank percentiles on the sorted samples), so that a ratio
//! compares like with like.

use serde::Serialize;

/// p50 / p99 / p99.9 / max and the mean of a set of times [us], with the sample count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distribution {
    /// Number of samples.
    pub n: u64,
    /// Median [us].
    pub p50_us: f64,
    /// 99th percentile [us].
    pub p99_us: f64,
    /// 99.9th percentile [us].
    pub p999_us: f64,
    /// Maximum [us].
    pub max_us: f64,
    /// Mean [us].
    pub mean_us: f64,
}

impl Distribution {
    /// The distribution of `samples_ns` [ns] (sorted in place); all zero when empty.
    pub fn from_ns(samples_ns: &mut [u64]) -> Self {
        if samples_ns.is_empty() {
            return Self {
                n: 0,
                p50_us: 0.0,
                p99_us: 0.0,
                p999_us: 0.0,
                max_us: 0.0,
                mean_us: 0.0,
            };
        }
        samples_ns.sort_unstable();
        let n = samples_ns.len();
        // Nearest rank: the smallest sample with at least q of the samples at or below it.
        let at = |q: f64| {
            let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
            samples_ns[rank - 1] as f64 / 1e3
        };
        let sum: u128 = samples_ns.iter().map(|&v| u128::from(v)).sum();
        Self {
            n: n as u64,
            p50_us: at(0.5),
            p99_us: at(0.99),
            p999_us: at(0.999),
            max_us: samples_ns[n - 1] as f64 / 1e3,
            mean_us: sum as f64 / n as f64 / 1e3,
        }
    }

    /// Per-figure ratios `self / other` (p50, p99, p99.9, max); `None` where `other` is 0.
    pub fn ratio_to(&self, other: &Distribution) -> Ratios {
        let r = |a: f64, b: f64| (b > 0.0).then(|| a / b);
        Ratios {
            p50: r(self.p50_us, other.p50_us),
            p99: r(self.p99_us, other.p99_us),
            p999: r(self.p999_us, other.p999_us),
            max: r(self.max_us, other.max_us),
        }
    }
}

/// Ratios of two [`Distribution`]s, figure by figure (`None`: the denominator was 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ratios {
    /// Ratio of the medians.
    pub p50: Option<f64>,
    /// Ratio of the 99th percentiles.
    pub p99: Option<f64>,
    /// Ratio of the 99.9th percentiles.
    pub p999: Option<f64>,
    /// Ratio of the maxima.
    pub max: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_of_one_to_a_thousand_are_the_ranks_themselves() {
        let mut v: Vec<u64> = (1..=1000u64).rev().map(|i| i * 1_000).collect();
        let d = Distribution::from_ns(&mut v);
        assert_eq!(d.n, 1000);
        assert_eq!(
            (d.p50_us, d.p99_us, d.p999_us, d.max_us),
            (500.0, 990.0, 999.0, 1000.0)
        );
        assert_eq!(d.mean_us, 500.5);
    }

    #[test]
    fn a_single_sample_is_every_percentile_and_an_empty_set_is_all_zero() {
        let d = Distribution::from_ns(&mut [7_000]);
        assert_eq!((d.p50_us, d.p999_us, d.max_us), (7.0, 7.0, 7.0));
        let e = Distribution::from_ns(&mut []);
        assert_eq!((e.n, e.max_us), (0, 0.0));
    }

    #[test]
    fn ratios_divide_figure_by_figure_and_refuse_a_zero_denominator() {
        let a = Distribution::from_ns(&mut [2_000, 4_000]);
        let b = Distribution::from_ns(&mut [1_000, 1_000]);
        let r = a.ratio_to(&b);
        assert_eq!(r.p50, Some(2.0));
        assert_eq!(r.max, Some(4.0));
        assert_eq!(a.ratio_to(&Distribution::from_ns(&mut [])).p50, None);
    }
}
