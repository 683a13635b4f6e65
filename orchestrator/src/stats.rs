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

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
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
    let means: Vec<f64> = (0..RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    let (lo, hi) = percentile_interval(means, level);
    Some(Interval { mean, lo, hi, n })
}

/// The central `level` interval of resampled statistics (sorted here), by the nearest rank.
fn percentile_interval(mut stats: Vec<f64>, level: f64) -> (f64, f64) {
    stats.sort_by(f64::total_cmp);
    let k = stats.len();
    let at = |q: f64| stats[((q * (k - 1) as f64).round() as usize).min(k - 1)];
    let tail = (1.0 - level.clamp(0.0, 1.0)) / 2.0;
    (at(tail), at(1.0 - tail))
}

/// `a − b` for every key both have (the pairs), in key order.
pub fn paired_differences<K: Ord>(a: &BTreeMap<K, f64>, b: &BTreeMap<K, f64>) -> Vec<f64> {
    a.iter()
        .filter_map(|(k, x)| b.get(k).map(|y| x - y))
        .collect()
}

/// The interquartile mean: the mean of the middle half of `values` (a quarter, rounded down,
/// cut from each end, as `scipy.stats.trim_mean(values, 0.25)`). Robust to a few runs that
/// went wrong, and far less noisy than the median at small n (Agarwal et al., 2021).
pub fn iqm(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    let middle = &sorted[cut..sorted.len() - cut];
    Some(middle.iter().sum::<f64>() / middle.len() as f64)
}

/// The probability that a run of one strategy beats the paired run of the other: the share of
/// paired differences above zero, a tie counting half.
pub fn probability_of_improvement(differences: &[f64]) -> Option<f64> {
    if differences.is_empty() {
        return None;
    }
    let wins: f64 = differences
        .iter()
        .map(|&d| match d.partial_cmp(&0.0) {
            Some(std::cmp::Ordering::Greater) => 1.0,
            Some(std::cmp::Ordering::Equal) => 0.5,
            _ => 0.0,
        })
        .sum();
    Some(wins / differences.len() as f64)
}

/// A statistic with its stratified percentile-bootstrap interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
}

/// `statistic` of the values in every stratum pooled, with its `level` interval from
/// resampling each stratum's values within the stratum (a condition's seeds are resampled only
/// among themselves, so conditions keep their weight), seeded.
pub fn stratified_bootstrap(
    strata: &[Vec<f64>],
    statistic: impl Fn(&[f64]) -> Option<f64>,
    level: f64,
) -> Option<Estimate> {
    let pooled: Vec<f64> = strata.iter().flatten().copied().collect();
    let value = statistic(&pooled)?;
    let mut rng = ChaCha8Rng::seed_from_u64(SEED ^ 0x57A7);
    let mut stats = Vec::with_capacity(RESAMPLES);
    let mut sample = Vec::with_capacity(pooled.len());
    for _ in 0..RESAMPLES {
        sample.clear();
        for stratum in strata.iter().filter(|s| !s.is_empty()) {
            let n = stratum.len();
            sample.extend((0..n).map(|_| stratum[rng.random_range(0..n)]));
        }
        if let Some(x) = statistic(&sample) {
            stats.push(x);
        }
    }
    let (lo, hi) = percentile_interval(stats, level);
    Some(Estimate {
        value,
        lo,
        hi,
        n: pooled.len(),
    })
}

/// The two-sided p of "the paired differences' mean is zero" by the sign-flip randomisation
/// test: the share of sign assignments whose mean is at least as far from zero as the observed
/// one. Exact (every assignment) up to 16 pairs, else seeded random flips. Honest at small n:
/// three differences of one sign give 0.25, not the 0 a bootstrap gives.
pub fn sign_flip_p(differences: &[f64]) -> f64 {
    let n = differences.len();
    if n == 0 {
        return 1.0;
    }
    let observed = differences.iter().sum::<f64>().abs() - 1e-12;
    let far = |signs: &mut dyn FnMut(usize) -> bool| {
        let sum: f64 = (0..n)
            .map(|i| {
                if signs(i) {
                    -differences[i]
                } else {
                    differences[i]
                }
            })
            .sum();
        sum.abs() >= observed
    };
    if n <= 16 {
        let all = 1u32 << n;
        let count = (0..all).filter(|m| far(&mut |i| m & (1 << i) != 0)).count();
        return count as f64 / all as f64;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SEED ^ 0xF11F);
    let count = (0..RESAMPLES)
        .filter(|_| far(&mut |_| rng.random_bool(0.5)))
        .count();
    (count + 1) as f64 / (RESAMPLES + 1) as f64
}

/// Holm's step-down adjustment of `p` (in the given order): the i-th smallest of m is
/// multiplied by m − i, and the adjusted values never fall as the raw ones rise. A comparison
/// is a result at level α when its adjusted p is below α, whatever the number compared.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut adjusted = vec![0.0; m];
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

/// Paired seeds needed to detect a mean difference `delta` at 5% (two-sided) with 80% power
/// when paired differences have standard deviation `sd`: n ≈ 7.85 (sd/δ)² + 2.
pub fn seeds_needed(sd: f64, delta: f64) -> usize {
    (7.85 * (sd / delta).powi(2) + 2.0).ceil() as usize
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

    #[test]
    fn the_interquartile_mean_drops_a_quarter_from_each_end() {
        assert_eq!(iqm(&[]), None);
        assert_eq!(iqm(&[0.4]), Some(0.4));
        // 8 values: two cut from each end, the mean of the middle four.
        let v = [0.9, -5.0, 0.5, 0.6, 9.0, 0.7, 0.8, -1.0];
        assert!((iqm(&v).unwrap() - 0.65).abs() < 1e-12, "{:?}", iqm(&v));
        // 7 values: one from each end.
        let w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0];
        assert!((iqm(&w).unwrap() - 4.0).abs() < 1e-12);
    }

    #[test]
    fn improvement_counts_wins_and_half_the_ties() {
        assert_eq!(probability_of_improvement(&[]), None);
        assert_eq!(
            probability_of_improvement(&[0.1, -0.2, 0.0, 0.3]),
            Some(0.625)
        );
    }

    #[test]
    fn holm_multiplies_in_steps_and_never_falls() {
        let adjusted = holm(&[0.01, 0.04, 0.03, 0.2]);
        // Sorted 0.01, 0.03, 0.04, 0.2 times 4, 3, 2, 1: 0.04, 0.09, 0.08 -> 0.09, 0.2.
        let expected = [0.04, 0.09, 0.09, 0.2];
        for (a, e) in adjusted.iter().zip(expected) {
            assert!((a - e).abs() < 1e-12, "{adjusted:?}");
        }
        assert_eq!(holm(&[0.6, 0.9]), vec![1.0, 1.0]);
        assert!(holm(&[]).is_empty());
    }

    #[test]
    fn a_clear_difference_has_a_small_p_and_noise_does_not() {
        let clear: Vec<f64> = (0..30)
            .map(|i| 0.05 + 0.02 * ((i % 5) as f64 - 2.0))
            .collect();
        let e =
            stratified_bootstrap(&[clear[..15].to_vec(), clear[15..].to_vec()], iqm, 0.95).unwrap();
        assert!(e.lo > 0.0 && e.lo <= e.value && e.value <= e.hi, "{e:?}");
        assert_eq!(e.n, 30);
        assert!(sign_flip_p(&clear) < 0.001, "{}", sign_flip_p(&clear));
        let noise = [0.02, -0.03, 0.01, -0.01, 0.015, -0.02, 0.005, -0.005];
        let e = stratified_bootstrap(&[noise.to_vec()], iqm, 0.95).unwrap();
        assert!(e.lo < 0.0 && e.hi > 0.0, "{e:?}");
        assert!(sign_flip_p(&noise) > 0.5, "{}", sign_flip_p(&noise));
        // Three differences of one sign: 2 of the 8 sign assignments are as far from zero.
        assert!((sign_flip_p(&[0.1, 0.2, 0.3]) - 0.25).abs() < 1e-12);
        assert_eq!(sign_flip_p(&[]), 1.0);
        assert_eq!(stratified_bootstrap(&[vec![]], iqm, 0.95), None);
    }

    #[test]
    fn seeds_needed_follows_the_power_formula() {
        // The figures: sd 0.05 and 0.10 for a difference of 0.03.
        assert_eq!(seeds_needed(0.05, 0.03), 24);
        assert_eq!(seeds_needed(0.10, 0.03), 90);
    }
}
