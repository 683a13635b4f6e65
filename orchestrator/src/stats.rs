//! Intervals for the report's means: the percentile bootstrap, with its resampling drawn from a
//! fixed seed so that the same database always gives the same report.
//!
//! Strategies are compared *paired*: two jobs that share a scene, a label source and a seed
//! start from the same layout, so the difference of their final scores cancels what the layout
//! alone does to them. The interval is over those differences.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// A mean with its bootstrap interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    /// How many values (seeds, for a paired difference) it rests on.
    pub n: usize,
}

impl Interval {
    /// Whether the whole interval lies above (or below) zero.
    pub fn excludes_zero(&self) -> bool {
        self.lo > 0.0 || self.hi < 0.0
    }
}

impl std::fmt::Display for Interval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:+.3} [{:+.3}, {:+.3}] n={}",
            self.mean, self.lo, self.hi, self.n
        )
    }
}

/// Resamples per interval: enough that the 2.5% and 97.5% points move by well under 0.001 MCC.
pub const RESAMPLES: usize = 4000;
const SEED: u64 = 0x000b_0075_77a7;

/// The mean of `values` with its `level` (e.g. 0.95) percentile-bootstrap interval; `None` for
/// no values. One value gives a zero-width interval (n says how little it rests on).
pub fn bootstrap_mean(values: &[f64], level: f64) -> Option<Interval> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    let tail = (1.0 - level.clamp(0.0, 1.0)) / 2.0;
    Some(Interval {
        mean,
        lo: at(tail),
        hi: at(1.0 - tail),
        n,
    })
}

/// `a − b` for every key both have (the pairs), in key order.
pub fn paired_differences<K: Ord>(a: &BTreeMap<K, f64>, b: &BTreeMap<K, f64>) -> Vec<f64> {
    a.iter()
        .filter_map(|(k, x)| b.get(k).map(|y| x - y))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_holds_the_mean_and_narrows_with_more_values() {
        // Differences around +0.05 with a spread of about 0.03.
        let wobble = |i: usize| ((i * 7919) % 13) as f64 / 12.0 - 0.5;
        let few: Vec<f64> = (0..5).map(|i| 0.05 + 0.06 * wobble(i)).collect();
        let many: Vec<f64> = (0..80).map(|i| 0.05 + 0.06 * wobble(i)).collect();
        let (a, b) = (
            bootstrap_mean(&few, 0.95).unwrap(),
            bootstrap_mean(&many, 0.95).unwrap(),
        );
        for i in [a, b] {
            assert!(i.lo <= i.mean && i.mean <= i.hi, "{i}");
        }
        assert!(b.hi - b.lo < a.hi - a.lo, "{a} vs {b}");
        assert!(b.excludes_zero(), "{b}");
        // A 95% interval of the mean of 80 values with sd s is about ±1.96 s/√80.
        let sd = (many.iter().map(|v| (v - b.mean).powi(2)).sum::<f64>() / 79.0).sqrt();
        let half = (b.hi - b.lo) / 2.0;
        let expected = 1.96 * sd / 80f64.sqrt();
        assert!(
            (half - expected).abs() < 0.25 * expected,
            "{half} vs {expected}"
        );
        // Seeded: the same values give the same interval.
        assert_eq!(bootstrap_mean(&few, 0.95), Some(a));
    }

    #[test]
    fn no_effect_straddles_zero_and_edge_cases_are_plain() {
        let noise = [0.02, -0.03, 0.01, -0.01, 0.015, -0.02, 0.005, -0.005];
        let i = bootstrap_mean(&noise, 0.95).unwrap();
        assert!(!i.excludes_zero(), "{i}");
        assert_eq!(bootstrap_mean(&[], 0.95), None);
        let one = bootstrap_mean(&[0.2], 0.95).unwrap();
        assert_eq!((one.lo, one.hi, one.n), (0.2, 0.2, 1));
    }

    #[test]
    fn differences_are_taken_only_where_both_have_the_seed() {
        let a: BTreeMap<u64, f64> = [(1, 0.9), (2, 0.8), (3, 0.7)].into();
        let b: BTreeMap<u64, f64> = [(1, 0.85), (3, 0.75), (4, 0.1)].into();
        let d = paired_differences(&a, &b);
        assert_eq!(d.len(), 2);
        assert!(
            (d[0] - 0.05).abs() < 1e-12 && (d[1] + 0.05).abs() < 1e-12,
            "{d:?}"
        );
    }
}
