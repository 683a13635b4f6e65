//! What an experiment's numbers allow one to say: whether the learner kept what it learned,
//! how often the robot's actions failed, and which strategy differences are results.
//!
//! A difference between strategies is only worth reporting when the learner is stable (a
//! control that forgets makes any acting look good) and when enough paired seeds back it. So the
//! report prints, per strategy, the share of steps after which validation MCC fell by more than
//! [`FALL`] and the mean change from the job's own baseline; the share of failed actions; and,
//! as a reviewer of the field asks (Agarwal et al., 2021), the interquartile mean of the final
//! MCC and the probability of improvement over `random` and over the control, with stratified
//! bootstrap intervals (seeds resampled within each scene and label source), the p of the mean
//! paired difference by the sign-flip randomisation test (exact, so honest at a handful of
//! seeds) Holm-corrected over the strategies compared, and the number of seeds a difference of
//! [`DELTA`] needs with the spread measured.

use crate::stats::{
    holm, iqm, mean_sd, probability_of_improvement, seeds_needed, sign_flip_p,
    stratified_bootstrap, Estimate,
};
use crate::strategy::{Strategy, CONTROL};
use crate::table::table;
use db::{ActionOutcomeRow, Job, JobState, ValidationPoint};
use std::collections::BTreeMap;

/// A fall of validation MCC from one step to the next larger than this counts as forgetting.
pub const FALL: f64 = 0.02;
/// The difference the power line is stated for.
pub const DELTA: f64 = 0.03;
/// The level of every interval and of Holm's test.
const LEVEL: f64 = 0.95;

/// How one strategy's learner behaved over its jobs.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnerRow {
    pub strategy: String,
    pub jobs: usize,
    /// Steps after the baseline that were measured, and how many of them lowered validation
    /// MCC by more than [`FALL`].
    pub steps: usize,
    pub fell: usize,
    /// Mean over jobs of (last validation MCC − the job's baseline).
    pub from_baseline: f64,
    /// Actions after the baseline, and how many failed.
    pub actions: usize,
    pub failed: usize,
}

/// One strategy against a reference (`random` or the control), paired by seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Versus {
    /// The probability of improvement with its interval.
    pub improvement: Estimate,
    /// The two-sided p of the mean paired difference (sign-flip randomisation test).
    pub p: f64,
    /// `p` adjusted by Holm over every strategy compared with the same reference.
    pub holm_p: f64,
    /// The paired differences' standard deviation.
    pub sd: f64,
}

/// One strategy's final validation MCC, as a reviewer reads it.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    pub strategy: String,
    /// The interquartile mean of its jobs' final validation MCC.
    pub iqm: Option<Estimate>,
    pub vs_random: Option<Versus>,
    pub vs_control: Option<Versus>,
}

/// The spread of paired differences measured, and what it asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Power {
    /// The largest standard deviation of paired differences among the comparisons.
    pub sd: f64,
    pub seeds_needed: usize,
    /// The fewest pairs any comparison rests on.
    pub pairs: usize,
}

/// What choosing could gain at most: the ceiling (`hindsight`, which reads the validation
/// views) over `random`, and how much of it each strategy takes.
#[derive(Clone, Debug, PartialEq)]
pub struct Headroom {
    /// The mean paired difference (hindsight − random) of final validation MCC, with its
    /// stratified bootstrap interval.
    pub over_random: Estimate,
    /// Per strategy, its mean paired difference over `random` divided by the headroom, on the
    /// seeds where the strategy, `random` and the ceiling all finished.
    pub shares: Vec<(String, f64)>,
}

/// Under this headroom no strategy can show a win of [`DELTA`] over `random`.
pub const ROOM: f64 = 0.05;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Verdicts {
    pub learner: Vec<LearnerRow>,
    /// The strategies compared (never the ceiling).
    pub verdicts: Vec<Verdict>,
    pub power: Option<Power>,
    pub headroom: Option<Headroom>,
}

/// A job's (scene, label source) and seed: what pairs it with other strategies' jobs.
type Key = ((String, String), i64);

impl Verdicts {
    pub fn of(jobs: &[Job], curves: &[ValidationPoint], outcomes: &[ActionOutcomeRow]) -> Verdicts {
        let mut by_job: BTreeMap<i64, Vec<(i64, f64)>> = BTreeMap::new();
        for c in curves {
            by_job.entry(c.job_id).or_default().push((c.step, c.mcc));
        }
        for v in by_job.values_mut() {
            v.sort_by_key(|(s, _)| *s);
        }
        let learner = learner_rows(jobs, &by_job, outcomes);
        // strategy → key → final MCC, of succeeded jobs.
        let mut finals: BTreeMap<Strategy, BTreeMap<Key, f64>> = BTreeMap::new();
        for j in jobs.iter().filter(|j| j.state == JobState::Succeeded) {
            let Some(strategy) = Strategy::of_stored(&j.strategy) else {
                continue;
            };
            if let Some(&(_, last)) = by_job.get(&j.id).and_then(|v| v.last()) {
                let key = ((j.scene.clone(), j.label_source.clone()), j.seed);
                finals.entry(strategy).or_default().insert(key, last);
            }
        }
        // The ceiling is no strategy: it is measured against random, never compared.
        let ceiling = finals.remove(&Strategy::Hindsight);
        let strata = |values: &BTreeMap<Key, f64>| -> Vec<Vec<f64>> {
            let mut by: BTreeMap<&(String, String), Vec<f64>> = BTreeMap::new();
            for ((condition, _), v) in values {
                by.entry(condition).or_default().push(*v);
            }
            by.into_values().collect()
        };
        let versus = |mine: &BTreeMap<Key, f64>, reference: Strategy| {
            let theirs = finals.get(&reference)?;
            let differences: BTreeMap<Key, f64> = mine
                .iter()
                .filter_map(|(k, x)| theirs.get(k).map(|y| (k.clone(), x - y)))
                .collect();
            let all: Vec<f64> = differences.values().copied().collect();
            let improvement =
                stratified_bootstrap(&strata(&differences), probability_of_improvement, LEVEL)?;
            let p = sign_flip_p(&all);
            Some(Versus {
                improvement,
                p,
                holm_p: p,
                sd: mean_sd(&all).1,
            })
        };
        let mut verdicts: Vec<Verdict> = finals
            .iter()
            .map(|(strategy, mine)| Verdict {
                strategy: strategy.to_string(),
                iqm: stratified_bootstrap(&strata(mine), iqm, LEVEL),
                vs_random: (*strategy != Strategy::Random)
                    .then(|| versus(mine, Strategy::Random))
                    .flatten(),
                vs_control: (*strategy != CONTROL)
                    .then(|| versus(mine, CONTROL))
                    .flatten(),
            })
            .collect();
        for pick in [
            (|v: &mut Verdict| v.vs_random.as_mut()) as fn(&mut Verdict) -> Option<&mut Versus>,
            |v: &mut Verdict| v.vs_control.as_mut(),
        ] {
            let raw: Vec<f64> = verdicts
                .iter_mut()
                .filter_map(|v| pick(v).map(|x| x.p))
                .collect();
            let adjusted = holm(&raw);
            for (x, p) in verdicts.iter_mut().filter_map(pick).zip(adjusted) {
                x.holm_p = p;
            }
        }
        let compared: Vec<&Versus> = verdicts
            .iter()
            .flat_map(|v| v.vs_random.iter().chain(v.vs_control.iter()))
            .filter(|x| x.improvement.n > 1)
            .collect();
        let power = (!compared.is_empty()).then(|| {
            let sd = compared.iter().map(|x| x.sd).fold(0.0, f64::max);
            Power {
                sd,
                seeds_needed: seeds_needed(sd, DELTA),
                pairs: compared.iter().map(|x| x.improvement.n).min().unwrap_or(0),
            }
        });
        let headroom = ceiling
            .zip(finals.get(&Strategy::Random))
            .and_then(|(ceiling, random)| headroom(&ceiling, random, &finals, &strata));
        Verdicts {
            learner,
            verdicts,
            power,
            headroom,
        }
    }

    /// The tables and the power line.
    pub fn text(&self) -> String {
        let mut out = self.learner_text();
        if self.verdicts.is_empty() {
            return out;
        }
        out.push_str(&format!(
            "\nfinal validation MCC as a reviewer reads it: interquartile mean, and the probability \
             of improvement over random and over the control ({CONTROL}) paired by seed, {:.0}% \
             stratified bootstrap intervals, p of the mean difference (sign-flip test) \
             Holm-corrected over the strategies compared\n",
            100.0 * LEVEL
        ));
        let estimate = |e: &Option<Estimate>| {
            e.map_or("-".to_string(), |e| {
                format!("{:.3} [{:.3}, {:.3}]", e.value, e.lo, e.hi)
            })
        };
        let versus = |x: &Option<Versus>| match x {
            Some(x) => vec![
                estimate(&Some(x.improvement)),
                format!("{:.3}", x.holm_p),
                x.improvement.n.to_string(),
            ],
            None => vec!["-".into(), "-".into(), "-".into()],
        };
        let rows: Vec<Vec<String>> = self
            .verdicts
            .iter()
            .map(|v| {
                let mut row = vec![v.strategy.clone(), estimate(&v.iqm)];
                row.extend(versus(&v.vs_random));
                row.extend(versus(&v.vs_control));
                row
            })
            .collect();
        let columns = [
            "strategy",
            "IQM",
            "P(> random)",
            "Holm p",
            "pairs",
            &format!("P(> {CONTROL})"),
            "Holm p",
            "pairs",
        ];
        out.push_str(&table(&columns.map(String::from), &rows));
        out.push_str(&self.headroom_text());
        if let Some(p) = self.power {
            out.push_str(&format!(
                "power: with the spread measured here (sd of a paired difference up to {:.3}), a \
                 difference of {DELTA} needs {} paired seeds for 80% power at 5%; the fewest pairs \
                 compared here are {}{}\n",
                p.sd,
                p.seeds_needed,
                p.pairs,
                if p.pairs >= p.seeds_needed {
                    " (enough)"
                } else {
                    " (too few to show such a difference)"
                }
            ));
        }
        out
    }

    /// How the learner behaved per strategy: steps that fell, change from baseline, failures.
    fn learner_text(&self) -> String {
        if self.learner.is_empty() {
            return String::new();
        }
        let mut out = String::new();
        out.push_str(&format!(
            "\nthe learner: steps after which validation MCC fell by more than {FALL}, the mean \
             change from each job's own baseline, and failed actions\n"
        ));
        let share =
            |a: usize, n: usize| format!("{a}/{n} ({:.0}%)", 100.0 * a as f64 / n.max(1) as f64);
        let rows: Vec<Vec<String>> = self
            .learner
            .iter()
            .map(|r| {
                vec![
                    r.strategy.clone(),
                    r.jobs.to_string(),
                    share(r.fell, r.steps),
                    format!("{:+.3}", r.from_baseline),
                    share(r.failed, r.actions),
                ]
            })
            .collect();
        let columns = [
            "strategy",
            "jobs",
            "steps that fell",
            "from baseline",
            "failed actions",
        ];
        out.push_str(&table(&columns.map(String::from), &rows));
        out
    }

    /// The ceiling's headroom over random, and each strategy's share of it.
    fn headroom_text(&self) -> String {
        let Some(h) = &self.headroom else {
            return String::new();
        };
        let mut out = String::new();
        let e = h.over_random;
        out.push_str(&format!(
            "the ceiling (hindsight, which tries every action and reads the validation views): \
             headroom over random {:+.3} [{:+.3}, {:+.3}] over {} seeds{}\n",
            e.value,
            e.lo,
            e.hi,
            e.n,
            if e.value < ROOM {
                format!(
                    "; under {ROOM}, no strategy can show a win here: change the world or \
                     the repertoire until choosing has room"
                )
            } else {
                String::new()
            }
        ));
        if !h.shares.is_empty() {
            let shares: Vec<String> = h
                .shares
                .iter()
                .map(|(s, x)| format!("{s} {:.0}%", 100.0 * x))
                .collect();
            out.push_str(&format!(
                "each strategy's share of it: {}\n",
                shares.join(", ")
            ));
        }
        out
    }
}

/// The ceiling's headroom over `random` and each strategy's share of it, paired by seed.
fn headroom(
    ceiling: &BTreeMap<Key, f64>,
    random: &BTreeMap<Key, f64>,
    finals: &BTreeMap<Strategy, BTreeMap<Key, f64>>,
    strata: &dyn Fn(&BTreeMap<Key, f64>) -> Vec<Vec<f64>>,
) -> Option<Headroom> {
    let room: BTreeMap<Key, f64> = ceiling
        .iter()
        .filter_map(|(k, c)| random.get(k).map(|r| (k.clone(), c - r)))
        .collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| mean_sd(v).0);
    let over_random = stratified_bootstrap(&strata(&room), mean, LEVEL)?;
    let shares = finals
        .iter()
        .filter(|(s, _)| ![Strategy::Random, CONTROL].contains(s))
        .filter_map(|(s, mine)| {
            let (gain, room): (Vec<f64>, Vec<f64>) = mine
                .iter()
                .filter_map(|(k, x)| Some((x - random.get(k)?, *room.get(k)?)))
                .unzip();
            let room = mean(&room)?;
            let gain = mean(&gain)?;
            (room.abs() > 1e-9).then(|| (s.to_string(), gain / room))
        })
        .collect();
    Some(Headroom {
        over_random,
        shares,
    })
}

/// The learner's rows, per strategy, over every job with measured steps.
fn learner_rows(
    jobs: &[Job],
    by_job: &BTreeMap<i64, Vec<(i64, f64)>>,
    outcomes: &[ActionOutcomeRow],
) -> Vec<LearnerRow> {
    let mut rows: BTreeMap<Strategy, LearnerRow> = BTreeMap::new();
    let mut changes: BTreeMap<Strategy, Vec<f64>> = BTreeMap::new();
    let strategy_of: BTreeMap<i64, Strategy> = jobs
        .iter()
        .filter_map(|j| Some((j.id, Strategy::of_stored(&j.strategy)?)))
        .collect();
    for j in jobs {
        let Some(points) = by_job.get(&j.id).filter(|p| !p.is_empty()) else {
            continue;
        };
        let Some(&strategy) = strategy_of.get(&j.id) else {
            continue;
        };
        let row = rows.entry(strategy).or_insert_with(|| LearnerRow {
            strategy: j.strategy.clone(),
            jobs: 0,
            steps: 0,
            fell: 0,
            from_baseline: 0.0,
            actions: 0,
            failed: 0,
        });
        row.jobs += 1;
        row.steps += points.len() - 1;
        row.fell += points.windows(2).filter(|w| w[1].1 < w[0].1 - FALL).count();
        changes
            .entry(strategy)
            .or_default()
            .push(points[points.len() - 1].1 - points[0].1);
    }
    for o in outcomes {
        if let Some(row) = strategy_of.get(&o.job_id).and_then(|s| rows.get_mut(s)) {
            row.actions += 1;
            row.failed += usize::from(!o.succeeded);
        }
    }
    for (s, c) in changes {
        if let Some(row) = rows.get_mut(&s) {
            row.from_baseline = c.iter().sum::<f64>() / c.len().max(1) as f64;
        }
    }
    rows.into_values().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::job;

    #[test]
    fn the_ceiling_is_the_headroom_over_random_and_never_a_strategy_compared() {
        let (mut jobs, mut curves) = (Vec::new(), Vec::new());
        for seed in 1..=4 {
            let finals = [
                ("static_only", 0.5),
                ("random", 0.6),
                ("uncertainty", 0.65 + 0.01 * seed as f64),
                ("hindsight", 0.8 + 0.01 * seed as f64),
            ];
            for (strategy, mcc) in finals {
                let id = jobs.len() as i64 + 1;
                jobs.push(job(id, "a", "bbox", strategy, seed));
                for (step, m) in [(0, 0.5), (3, mcc)] {
                    curves.push(ValidationPoint {
                        job_id: id,
                        strategy: strategy.into(),
                        seed,
                        step,
                        mcc: m,
                    });
                }
            }
        }
        let v = Verdicts::of(&jobs, &curves, &[]);
        let compared: Vec<&str> = v.verdicts.iter().map(|v| v.strategy.as_str()).collect();
        assert_eq!(compared, ["random", "static_only", "uncertainty"]);
        let h = v.headroom.clone().expect("a headroom");
        // hindsight − random: 0.21 .. 0.24, mean 0.225; uncertainty − random: 0.06 .. 0.09.
        assert!((h.over_random.value - 0.225).abs() < 1e-9, "{h:?}");
        assert_eq!(h.over_random.n, 4);
        assert!(h.over_random.lo <= 0.225 && h.over_random.hi >= 0.225);
        assert_eq!(h.shares.len(), 1);
        let (name, share) = &h.shares[0];
        assert_eq!(name, "uncertainty");
        assert!((share - 0.075 / 0.225).abs() < 1e-9, "{share}");
        let text = v.text();
        assert!(text.contains("headroom over random +0.225"), "{text}");
        assert!(!text.contains("no strategy can show a win"), "{text}");
        // Without room, the report says so.
        let flat: Vec<ValidationPoint> = curves
            .iter()
            .map(|p| ValidationPoint {
                mcc: if p.strategy == "hindsight" && p.step == 3 {
                    0.61
                } else {
                    p.mcc
                },
                ..p.clone()
            })
            .collect();
        let text = Verdicts::of(&jobs, &flat, &[]).text();
        assert!(text.contains("no strategy can show a win here"), "{text}");
    }
}
