//! `evovis discover`'s paired comparisons of push strategies, the test of Patten's ordering.
//!
//! Trials of one level and seed share their pile and their static first look whatever the
//! strategy, so the difference of two strategies' F1 in the same seed cancels what the pile
//! alone does. The per-strategy intervals of the F1 table overlap even where one strategy is
//! better in most seeds; these intervals are over the paired differences. For each level and
//! each pair of strategies: the mean difference after the first and after the last push, with
//! its 95% bootstrap interval, the sign-flip p after the last push (Holm-adjusted over every
//! row), and the paired seeds a power calculation on the measured spread asks for to tell the
//! measured difference from zero (80% power, 5% two-sided). "Declines" rows compare how much
//! two strategies lose from the fewest objects to the most, paired by seed at both levels:
//! negative means the first strategy degrades more slowly.

use experiments::perception::push_strategy::PushStrategy;
use orchestrator::stats::{bootstrap_mean, holm, mean_sd, seeds_needed, sign_flip_p, Interval};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// What a comparison reads of one trial: its level, strategy, seed and F1 after each push.
pub struct Trial<'a> {
    pub objects: usize,
    pub strategy: PushStrategy,
    pub seed: u64,
    pub f1: &'a [f64],
}

/// One paired comparison: `first − second`, over the seeds both ran.
#[derive(Serialize)]
pub struct Comparison {
    /// The level ("4 objects"), or the two levels of a decline ("declines 2→5").
    pub what: String,
    pub first: PushStrategy,
    pub second: PushStrategy,
    /// Paired seeds.
    pub seeds: usize,
    /// Mean difference and 95% interval after the first push.
    pub after_first: Option<[f64; 3]>,
    /// After the last push.
    pub after_last: Option<[f64; 3]>,
    /// Sign-flip p of the last push's differences, and Holm's adjustment over every row.
    pub p: f64,
    pub p_holm: f64,
    /// Paired seeds that 80% power to detect the measured mean difference asks for.
    pub seeds_needed: Option<usize>,
}

/// Every level's pairs of strategies (in the spec's order), then the declines from the first
/// level to the last, with Holm's adjustment over them all.
pub fn comparisons(
    objects: &[usize],
    strategies: &[PushStrategy],
    trials: &[Trial],
) -> Vec<Comparison> {
    // (level, strategy) → seed → F1 after each push.
    let mut f1: BTreeMap<(usize, &str), BTreeMap<u64, &[f64]>> = BTreeMap::new();
    for t in trials {
        f1.entry((t.objects, t.strategy.name()))
            .or_default()
            .insert(t.seed, t.f1);
    }
    let series = |level: usize, s: PushStrategy| f1.get(&(level, s.name()));
    let mut rows = Vec::new();
    for (i, &a) in strategies.iter().enumerate() {
        for &b in &strategies[i + 1..] {
            for &level in objects {
                let (Some(x), Some(y)) = (series(level, a), series(level, b)) else {
                    continue;
                };
                let at = |k: Option<usize>| -> Vec<f64> {
                    x.iter()
                        .filter_map(|(seed, fx)| {
                            let fy = y.get(seed)?;
                            let k = k.unwrap_or(fx.len().min(fy.len()).checked_sub(1)?);
                            Some(fx.get(k)? - fy.get(k)?)
                        })
                        .collect()
                };
                rows.push(row(
                    format!("{level} objects"),
                    a,
                    b,
                    &at(Some(1)),
                    &at(None),
                ));
            }
            let (Some(&low), Some(&high)) = (objects.first(), objects.last()) else {
                continue;
            };
            if low == high {
                continue;
            }
            let decline = |s: PushStrategy, k: Option<usize>| -> BTreeMap<u64, f64> {
                let (Some(l), Some(h)) = (series(low, s), series(high, s)) else {
                    return BTreeMap::new();
                };
                l.iter()
                    .filter_map(|(seed, fl)| {
                        let fh = h.get(seed)?;
                        let k = k.unwrap_or(fl.len().min(fh.len()).checked_sub(1)?);
                        Some((*seed, fl.get(k)? - fh.get(k)?))
                    })
                    .collect()
            };
            let differences = |k: Option<usize>| {
                orchestrator::stats::paired_differences(&decline(a, k), &decline(b, k))
            };
            if !differences(None).is_empty() {
                rows.push(row(
                    format!("declines {low}→{high}"),
                    a,
                    b,
                    &differences(Some(1)),
                    &differences(None),
                ));
            }
        }
    }
    let adjusted = holm(&rows.iter().map(|r| r.p).collect::<Vec<_>>());
    for (r, p) in rows.iter_mut().zip(adjusted) {
        r.p_holm = p;
    }
    rows
}

fn row(
    what: String,
    first: PushStrategy,
    second: PushStrategy,
    after_first: &[f64],
    after_last: &[f64],
) -> Comparison {
    let triple = |i: Interval| [i.mean, i.lo, i.hi];
    let (mean, sd) = mean_sd(after_last);
    Comparison {
        what,
        first,
        second,
        seeds: after_last.len(),
        after_first: bootstrap_mean(after_first, 0.95).map(triple),
        after_last: bootstrap_mean(after_last, 0.95).map(triple),
        p: sign_flip_p(after_last),
        p_holm: 1.0,
        seeds_needed: (after_last.len() > 1 && mean.abs() > 1e-9).then(|| seeds_needed(sd, mean)),
    }
}

/// The comparisons as a table, and as `paired.json` in `out`.
pub fn print(
    objects: &[usize],
    strategies: &[PushStrategy],
    pushes: usize,
    trials: &[Trial],
    out: &Path,
) -> anyhow::Result<()> {
    let rows = comparisons(objects, strategies, trials);
    if rows.is_empty() {
        return Ok(());
    }
    println!(
        "paired differences of F1 (first − second, same pile and seed), mean [95% interval]; p: \
         sign-flip after {pushes} pushes, Holm over {} rows; seeds: for 80% power at the \
         measured difference",
        rows.len()
    );
    println!(
        "{:<14}  {:<33}  {:>5}  {:>24}  {:>24}  {:>6}  {:>6}  {:>6}",
        "",
        "first − second",
        "seeds",
        "after 1",
        format!("after {pushes}"),
        "p",
        "Holm",
        "needs"
    );
    let show = |t: Option<[f64; 3]>| {
        t.map_or("-".to_string(), |[m, lo, hi]| {
            format!("{m:+.3} [{lo:+.3}, {hi:+.3}]")
        })
    };
    for r in &rows {
        println!(
            "{:<14}  {:<33}  {:>5}  {:>24}  {:>24}  {:>6.3}  {:>6.3}  {:>6}",
            r.what,
            format!("{} − {}", r.first.name(), r.second.name()),
            r.seeds,
            show(r.after_first),
            show(r.after_last),
            r.p,
            r.p_holm,
            r.seeds_needed.map_or("-".to_string(), |n| if n > 9999 {
                ">9999".into()
            } else {
                n.to_string()
            })
        );
    }
    let file = out.join("paired.json");
    std::fs::write(&file, serde_json::to_string_pretty(&rows)?)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", file.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(objects: usize, strategy: PushStrategy, seed: u64, f1: [f64; 3]) -> Trial<'static> {
        Trial {
            objects,
            strategy,
            seed,
            f1: Box::leak(Box::new(f1)),
        }
    }

    #[test]
    fn differences_are_paired_by_seed_and_declines_by_seed_at_both_levels() {
        use PushStrategy::{Random, Uncertainty};
        let mut trials = Vec::new();
        for seed in 1..=12u64 {
            // The pile's own difficulty varies by seed far more than the strategies differ:
            // unpaired intervals would overlap, paired ones do not.
            let pile = 0.3 * ((seed * 7) % 5) as f64 / 4.0;
            trials.push(trial(2, Uncertainty, seed, [0.5, 0.6 + pile, 0.7 + pile]));
            trials.push(trial(2, Random, seed, [0.5, 0.55 + pile, 0.65 + pile]));
            // At 5 objects uncertainty loses 0.1 and random 0.2 (seed by seed).
            trials.push(trial(5, Uncertainty, seed, [0.4, 0.5 + pile, 0.6 + pile]));
            trials.push(trial(5, Random, seed, [0.4, 0.45 + pile, 0.45 + pile]));
        }
        // A seed only one strategy ran is no pair.
        trials.push(trial(2, Uncertainty, 99, [0.0, 1.0, 1.0]));
        let rows = comparisons(&[2, 5], &[Uncertainty, Random], &trials);
        assert_eq!(rows.len(), 3);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        let two = &rows[0];
        assert_eq!((two.what.as_str(), two.seeds), ("2 objects", 12));
        let [m, lo, hi] = two.after_last.unwrap();
        assert!(
            close(m, 0.05) && close(lo, 0.05) && close(hi, 0.05),
            "{m} [{lo}, {hi}]"
        );
        assert!(close(two.after_first.unwrap()[0], 0.05));
        let five = &rows[1];
        assert!(close(five.after_last.unwrap()[0], 0.15));
        assert!(five.p < 0.001, "12 differences of one sign: p {}", five.p);
        // Uncertainty declines by 0.1 after 2 pushes, random by 0.2: −0.1.
        let decline = &rows[2];
        assert_eq!(decline.what, "declines 2→5");
        assert!(close(decline.after_last.unwrap()[0], -0.1));
        assert!(close(decline.after_first.unwrap()[0], 0.0));
        assert!(rows.iter().all(|r| r.p_holm >= r.p));
    }

    #[test]
    fn the_seeds_needed_grow_with_the_spread() {
        use PushStrategy::{Random, Uncertainty};
        let rows = |spread: f64| {
            let trials: Vec<Trial> = (1..=10u64)
                .flat_map(|seed| {
                    let wobble = spread * (if seed % 2 == 0 { 1.0 } else { -1.0 });
                    [
                        trial(4, Uncertainty, seed, [0.5, 0.6, 0.62 + wobble]),
                        trial(4, Random, seed, [0.5, 0.6, 0.6]),
                    ]
                })
                .collect();
            comparisons(&[4], &[Uncertainty, Random], &trials)
        };
        let (narrow, wide) = (rows(0.01)[0].seeds_needed, rows(0.05)[0].seeds_needed);
        assert!(narrow.unwrap() < wide.unwrap(), "{narrow:?} vs {wide:?}");
    }
}
