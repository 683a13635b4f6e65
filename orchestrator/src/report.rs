//! An experiment's report: which actions helped, which strategies got furthest, as tables
//! (text) and charts (PNG). Computed here, printed by whoever asks.

use crate::files::{png, write_atomic};
use crate::stats::{bootstrap_mean, mean_sd, paired_differences, Interval};
use crate::strategy::{Strategy, CONTROL};
use crate::table::table;
use crate::verdicts::Verdicts;
use anyhow::Context;
use db::{Database, Job, JobState};
use detectors::chart::{banded_chart, curve_chart};
use std::collections::BTreeMap;
use std::path::Path;

/// What one action brought, over every time an experiment's jobs took it.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionRow {
    pub action: String,
    pub taken: usize,
    pub mean_change: f64,
    pub sd: f64,
    /// How often validation MCC rose.
    pub helped: usize,
    /// The mean change's 95% bootstrap interval.
    pub interval: Option<Interval>,
}

/// One strategy's final validation MCC, and its paired differences from the control and from
/// `random` (jobs paired by scene, label source and seed).
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// `all`, or one scene and label source (`clutter_5 bbox`) when the experiment has several.
    pub condition: String,
    pub strategy: String,
    /// Mean final validation MCC over its finished jobs.
    pub final_mcc: f64,
    pub jobs: usize,
    pub vs_control: Option<Interval>,
    pub vs_random: Option<Interval>,
}

/// One strategy's validation MCC after k actions, over seeds: (k, mean) and (k, low, high), the
/// 95% bootstrap interval of the mean.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidationCurve {
    pub strategy: String,
    pub mean: Vec<(f64, f64)>,
    pub band: Vec<(f64, f64, f64)>,
}

/// Validation MCC after k actions of one strategy: (mean, sd, jobs) per k, over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct StrategyRow {
    pub strategy: String,
    pub jobs: usize,
    /// Indexed by k (0 is the baseline); `None` where no job got that far.
    pub after: Vec<Option<(f64, f64, usize)>>,
}

/// What a report is computed from.
struct ReportData {
    id: i64,
    name: String,
    jobs: Vec<Job>,
    gains: Vec<db::ActionGain>,
    curves: Vec<db::ValidationPoint>,
    outcomes: Vec<db::ActionOutcomeRow>,
    fitness: Vec<db::FitnessPoint>,
    phases: Vec<(db::Phase, f64)>,
}

/// An experiment's report.
#[derive(Clone, Debug)]
pub struct Report {
    pub id: i64,
    pub name: String,
    pub jobs: usize,
    pub states: BTreeMap<JobState, usize>,
    pub actions: Vec<ActionRow>,
    pub strategies: Vec<StrategyRow>,
    /// Final validation MCC per strategy, paired against the control and `random`.
    pub comparisons: Vec<Comparison>,
    /// Validation MCC over the actions taken, per strategy, for the chart.
    pub validation_curves: Vec<ValidationCurve>,
    /// (job and target, (generation, training MCC)) for the chart, the first twelve runs.
    pub fitness_series: Vec<(String, Vec<(f64, f64)>)>,
    /// The learner's stability, failed actions, and the reviewer's statistics.
    pub verdicts: Verdicts,
    /// Seconds spent in each phase over the experiment's jobs ([`crate::profile`]).
    pub phases: Vec<(db::Phase, f64)>,
    /// (strategy, retrainings after an action, mean generations they used).
    pub generations: Vec<(String, usize, f64)>,
}

impl Report {
    /// The report of an experiment, by id or name.
    pub fn of(db: &Database, experiment: &str) -> anyhow::Result<Report> {
        let (id, name) = db.experiment(experiment)?;
        Ok(Report::from_data(ReportData {
            id,
            name,
            jobs: db.jobs_of(id)?,
            gains: db.action_gains(id)?,
            curves: db.validation_curves(id)?,
            outcomes: db.action_outcomes(id)?,
            fitness: db.fitness_curves(id)?,
            phases: db.experiment_phases(id)?,
        }))
    }

    /// The same, for callers on an async runtime (the service), without the fitness curves
    /// (a page draws those per job).
    pub async fn of_async(db: &db::AsyncDatabase, experiment: &str) -> anyhow::Result<Report> {
        let (id, name) = db.experiment(experiment).await?;
        Ok(Report::from_data(ReportData {
            id,
            name,
            jobs: db.jobs_of(id).await?,
            gains: db.action_gains(id).await?,
            curves: db.validation_curves(id).await?,
            outcomes: db.action_outcomes(id).await?,
            fitness: Vec::new(),
            phases: db.experiment_phases(id).await?,
        }))
    }

    fn from_data(data: ReportData) -> Report {
        let ReportData {
            id,
            name,
            jobs,
            gains,
            curves,
            outcomes,
            fitness: fitness_points,
            phases,
        } = data;
        let mut states = BTreeMap::new();
        for j in &jobs {
            *states.entry(j.state).or_default() += 1;
        }
        let actions = action_rows(gains);
        let strategy_of: BTreeMap<i64, &str> =
            jobs.iter().map(|j| (j.id, j.strategy.as_str())).collect();
        let mut by_strategy: BTreeMap<&str, BTreeMap<i64, Vec<f64>>> = BTreeMap::new();
        for c in &curves {
            if let Some(s) = strategy_of.get(&c.job_id) {
                by_strategy
                    .entry(s)
                    .or_default()
                    .entry(c.step)
                    .or_default()
                    .push(c.mcc);
            }
        }
        let max_step = curves.iter().map(|c| c.step).max().unwrap_or(0);
        let strategies = by_strategy
            .iter()
            .map(|(s, steps)| StrategyRow {
                strategy: s.to_string(),
                jobs: steps.get(&0).map_or(0, |v| v.len()),
                after: (0..=max_step)
                    .map(|k| {
                        steps.get(&k).map(|v| {
                            let (m, sd) = mean_sd(v);
                            (m, sd, v.len())
                        })
                    })
                    .collect(),
            })
            .collect();
        let validation_curves = by_strategy
            .iter()
            .map(|(s, steps)| {
                let mut curve = ValidationCurve {
                    strategy: s.to_string(),
                    mean: Vec::new(),
                    band: Vec::new(),
                };
                for (k, v) in steps {
                    if let Some(i) = bootstrap_mean(v, 0.95) {
                        curve.mean.push((*k as f64, i.mean));
                        curve.band.push((*k as f64, i.lo, i.hi));
                    }
                }
                curve
            })
            .collect();
        let generations = crate::profile::retraining_generations(&strategy_of, &fitness_points);
        let mut fitness: BTreeMap<(i64, String), Vec<(f64, f64)>> = BTreeMap::new();
        for p in fitness_points {
            fitness
                .entry((p.job_id, p.target))
                .or_default()
                .push((p.generation as f64, p.fitness));
        }
        let comparisons = compare(&jobs, &curves);
        let verdicts = Verdicts::of(&jobs, &curves, &outcomes);
        let fitness_series = fitness
            .into_iter()
            .take(12)
            .map(|((job, target), s)| (format!("job {job} {target}"), s))
            .collect();
        Report {
            id,
            name,
            jobs: jobs.len(),
            states,
            actions,
            strategies,
            comparisons,
            validation_curves,
            fitness_series,
            verdicts,
            phases,
            generations,
        }
    }

    /// The report as text: the jobs' states, the per-action and the per-strategy tables.
    pub fn text(&self) -> String {
        let states: Vec<String> = self
            .states
            .iter()
            .map(|(s, n)| format!("{n} {s}"))
            .collect();
        let mut out = format!(
            "\nexperiment {} `{}`: {} jobs ({})\n",
            self.id,
            self.name,
            self.jobs,
            states.join(", ")
        );
        out.push_str(&self.actions_text());
        out.push_str(&self.strategies_text());
        out.push_str(&comparisons_text(&self.comparisons));
        out.push_str(&self.verdicts.text());
        out.push_str(&format!(
            "\nwhere the jobs' time went: {}\n",
            crate::profile::shares(&self.phases)
        ));
        if !self.generations.is_empty() {
            out.push_str(&format!(
                "generations a retraining after an action used, mean: {}\n",
                crate::profile::generations_line(&self.generations)
            ));
        }
        out
    }

    /// The per-action table: how validation MCC changed each time an action was taken.
    fn actions_text(&self) -> String {
        let mut out = String::new();
        out.push_str(
            "\nvalidation MCC change per action (mean and sd over every time it was taken, all seeds)\n",
        );
        let rows: Vec<Vec<String>> = self
            .actions
            .iter()
            .map(|a| {
                vec![
                    a.action.clone(),
                    a.taken.to_string(),
                    format!("{:+.4}", a.mean_change),
                    format!("{:.4}", a.sd),
                    format!("{}/{}", a.helped, a.taken),
                    a.interval
                        .map_or("-".into(), |i| format!("[{:+.4}, {:+.4}]", i.lo, i.hi)),
                ]
            })
            .collect();
        out.push_str(&table(
            &strings(&["action", "n", "mean change", "sd", "helped", "95% interval"]),
            &rows,
        ));
        out
    }

    /// The per-strategy table: validation MCC after k actions.
    fn strategies_text(&self) -> String {
        let mut out = String::new();
        let steps = self
            .strategies
            .iter()
            .map(|s| s.after.len())
            .max()
            .unwrap_or(1);
        let mut columns = strings(&["strategy", "jobs"]);
        columns.extend((0..steps).map(|k| format!("k={k}")));
        let rows: Vec<Vec<String>> = self
            .strategies
            .iter()
            .map(|s| {
                let mut row = vec![s.strategy.clone(), s.jobs.to_string()];
                row.extend(s.after.iter().map(|cell| match cell {
                    Some((m, sd, n)) if *n > 1 => format!("{m:.3}±{sd:.3}"),
                    Some((m, _, _)) => format!("{m:.3}"),
                    None => "-".into(),
                }));
                row
            })
            .collect();
        out.push_str(
            "\nvalidation MCC after k actions (mean±sd over seeds; k=0 is the baseline)\n",
        );
        out.push_str(&table(&columns, &rows));
        out
    }
}

/// The final validation MCC of each strategy, paired by seed with the control's and random's.
pub(crate) fn comparisons_text(comparisons: &[Comparison]) -> String {
    if comparisons.is_empty() {
        return String::new();
    }
    let mut out = String::new();
    out.push_str(&format!(
        "\nfinal validation MCC, paired by seed: mean difference from the control \
             ({CONTROL}) and from random, 95% bootstrap interval, pairs\n"
    ));
    let cell = |i: &Option<Interval>| i.map_or("-".to_string(), |i| i.to_string());
    let rows: Vec<Vec<String>> = comparisons
        .iter()
        .map(|c| {
            vec![
                c.condition.clone(),
                // The ceiling reads the test: its row is no strategy's.
                if c.strategy == crate::strategy::Strategy::Hindsight.name() {
                    format!("{} (ceiling)", c.strategy)
                } else {
                    c.strategy.clone()
                },
                c.jobs.to_string(),
                format!("{:.3}", c.final_mcc),
                cell(&c.vs_control),
                cell(&c.vs_random),
            ]
        })
        .collect();
    out.push_str(&table(
        &strings(&[
            "condition",
            "strategy",
            "jobs",
            "final",
            &format!("vs {CONTROL}"),
            "vs random",
        ]),
        &rows,
    ));
    out
}

impl Report {
    /// The charts as PNG files by name: `validation_mcc.png` (mean and band per strategy) and
    /// `fitness.png`.
    pub fn charts(&self) -> anyhow::Result<Vec<(&'static str, Vec<u8>)>> {
        let banded: Vec<(&str, &[(f64, f64)], &[(f64, f64, f64)])> = self
            .validation_curves
            .iter()
            .map(|c| (c.strategy.as_str(), c.mean.as_slice(), c.band.as_slice()))
            .collect();
        let validation = banded_chart(
            &format!(
                "{}: validation MCC, mean and 95% band over seeds",
                self.name
            ),
            "actions taken",
            "validation MCC",
            &banded,
        )?;
        let fitness: Vec<(&str, &[(f64, f64)])> = self
            .fitness_series
            .iter()
            .map(|(n, s)| (n.as_str(), s.as_slice()))
            .collect();
        let fitness = curve_chart(
            &format!("{}: training MCC per generation", self.name),
            "generation",
            "training MCC",
            &fitness,
        )?;
        Ok(vec![
            ("validation_mcc.png", png(&validation)?),
            ("fitness.png", png(&fitness)?),
        ])
    }

    /// Writes [`Report::charts`] into `dir`; returns them.
    pub fn write_charts(&self, dir: &Path) -> anyhow::Result<Vec<(&'static str, Vec<u8>)>> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        let charts = self.charts()?;
        for (name, bytes) in &charts {
            write_atomic(&dir.join(name), bytes)?;
        }
        Ok(charts)
    }

    /// Puts `charts` into the store and names them in the database as this experiment's (the
    /// newest of each name replaces the one before); returns what was recorded.
    pub fn store_charts(
        &self,
        charts: Vec<(&'static str, Vec<u8>)>,
        db: &db::Database,
        store: &crate::store::Store,
    ) -> anyhow::Result<Vec<(String, db::Artifact)>> {
        let mut stored = Vec::new();
        for (name, bytes) in charts {
            let artifact = store.put(crate::store::ArtifactKind::Chart, bytes)?;
            db.record_artifact(db::ArtifactOwner::Experiment(self.id), name, &artifact)?;
            stored.push((name.to_string(), artifact));
        }
        Ok(stored)
    }
}

/// Each strategy's final validation MCC (the last step of its succeeded jobs), paired with the
/// control's and random's on the same scene, label source and seed.
/// With several scenes or label sources, over all of them first, then within each.
pub(crate) fn compare(jobs: &[Job], curves: &[db::ValidationPoint]) -> Vec<Comparison> {
    let mut last: BTreeMap<i64, (i64, f64)> = BTreeMap::new();
    for c in curves {
        let entry = last.entry(c.job_id).or_insert((c.step, c.mcc));
        if c.step >= entry.0 {
            *entry = (c.step, c.mcc);
        }
    }
    let conditions: std::collections::BTreeSet<(&str, &str)> = jobs
        .iter()
        .map(|j| (j.scene.as_str(), j.label_source.as_str()))
        .collect();
    let mut out = compare_within(jobs.iter(), &last, "all");
    if conditions.len() > 1 {
        for (scene, labels) in conditions {
            let within = jobs
                .iter()
                .filter(|j| j.scene == scene && j.label_source == labels);
            out.extend(compare_within(within, &last, &format!("{scene} {labels}")));
        }
    }
    out
}

/// The comparisons among `jobs`, from each job's last validation MCC.
fn compare_within<'a>(
    jobs: impl Iterator<Item = &'a Job>,
    last: &BTreeMap<i64, (i64, f64)>,
    condition: &str,
) -> Vec<Comparison> {
    let jobs: Vec<&Job> = jobs.collect();
    // strategy → (scene, label source, seed) → final MCC
    type Pairing = BTreeMap<(String, String, i64), f64>;
    let mut finals: BTreeMap<Strategy, Pairing> = BTreeMap::new();
    for j in jobs.iter().filter(|j| j.state == JobState::Succeeded) {
        let Some(strategy) = Strategy::of_stored(&j.strategy) else {
            continue;
        };
        if let Some(&(_, mcc)) = last.get(&j.id) {
            finals
                .entry(strategy)
                .or_default()
                .insert((j.scene.clone(), j.label_source.clone(), j.seed), mcc);
        }
    }
    let against = |mine: &Pairing, other: Strategy| {
        finals
            .get(&other)
            .and_then(|theirs| bootstrap_mean(&paired_differences(mine, theirs), 0.95))
    };
    finals
        .iter()
        .map(|(strategy, mine)| Comparison {
            condition: condition.to_string(),
            strategy: strategy.to_string(),
            final_mcc: mine.values().sum::<f64>() / mine.len().max(1) as f64,
            jobs: mine.len(),
            vs_control: (*strategy != CONTROL)
                .then(|| against(mine, CONTROL))
                .flatten(),
            vs_random: (*strategy != Strategy::Random)
                .then(|| against(mine, Strategy::Random))
                .flatten(),
        })
        .collect()
}

/// Per action: how validation MCC changed each time it was taken.
fn action_rows(gains: Vec<db::ActionGain>) -> Vec<ActionRow> {
    let mut by_action: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for g in gains {
        by_action.entry(g.action).or_default().push(g.improvement);
    }
    by_action
        .into_iter()
        .map(|(action, g)| {
            let (mean_change, sd) = mean_sd(&g);
            ActionRow {
                action,
                taken: g.len(),
                mean_change,
                sd,
                helped: g.iter().filter(|&&x| x > 0.0).count(),
                interval: bootstrap_mean(&g, 0.95),
            }
        })
        .collect()
}

fn strings(cells: &[&str]) -> Vec<String> {
    cells.iter().map(|s| s.to_string()).collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) use crate::finals::succeeded_job as job;

    #[test]
    fn several_scenes_are_compared_over_all_and_within_each() {
        // Two scenes, two seeds each: acting gains 0.1 in `a` and 0.3 in `b`.
        let mut jobs = Vec::new();
        let mut curves = Vec::new();
        let mut id = 0;
        for (scene, gain) in [("a", 0.1), ("b", 0.3)] {
            for seed in [1, 2] {
                for (strategy, mcc) in [("static_only", 0.5), ("round_robin", 0.5 + gain)] {
                    id += 1;
                    jobs.push(job(id, scene, "bbox", strategy, seed));
                    for (step, m) in [(0, 0.4), (3, mcc)] {
                        curves.push(db::ValidationPoint {
                            job_id: id,
                            strategy: strategy.into(),
                            seed,
                            step,
                            mcc: m,
                        });
                    }
                }
            }
        }
        let c = compare(&jobs, &curves);
        let gain = |condition: &str| {
            c.iter()
                .find(|c| c.condition == condition && c.strategy == "round_robin")
                .and_then(|c| c.vs_control)
                .map(|i| (i.mean, i.n))
                .unwrap()
        };
        let close = |(m, n): (f64, usize), (want, pairs): (f64, usize)| {
            (m - want).abs() < 1e-9 && n == pairs
        };
        assert!(close(gain("all"), (0.2, 4)), "{:?}", gain("all"));
        assert!(close(gain("a bbox"), (0.1, 2)), "{:?}", gain("a bbox"));
        assert!(close(gain("b bbox"), (0.3, 2)), "{:?}", gain("b bbox"));
        // One scene and label source: only `all`.
        let one: Vec<Job> = jobs.iter().filter(|j| j.scene == "a").cloned().collect();
        assert!(compare(&one, &curves).iter().all(|c| c.condition == "all"));
    }
}
