//! Where a job's time went, phase by phase ([`db::Phase`]), as people read it: the shares of an
//! experiment's time in its report, a job's steps in `evovis status`. What is slow is read from
//! the jobs themselves, so that speed work starts from the phase that costs most.

use db::{FitnessPoint, Phase, PhaseTime};
use std::collections::BTreeMap;

/// How many generations the retrainings after an action used, per strategy: (strategy,
/// retrainings, mean generations), from the fitness history (one row per generation). With
/// `patience` a retraining stops where its detectors stopped improving, so this is its cost.
pub fn retraining_generations(
    strategy_of: &BTreeMap<i64, &str>,
    fitness: &[FitnessPoint],
) -> Vec<(String, usize, f64)> {
    let mut runs: BTreeMap<(i64, &str, i64), usize> = BTreeMap::new();
    for p in fitness.iter().filter(|p| p.step > 0) {
        *runs
            .entry((p.job_id, p.target.as_str(), p.step))
            .or_default() += 1;
    }
    let mut by_strategy: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for ((job, _, _), n) in runs {
        if let Some(s) = strategy_of.get(&job) {
            by_strategy.entry(s).or_default().push(n);
        }
    }
    by_strategy
        .into_iter()
        .map(|(s, n)| {
            let mean = n.iter().sum::<usize>() as f64 / n.len() as f64;
            (s.to_string(), n.len(), mean)
        })
        .collect()
}

/// `random 80 (36 retrainings), …`: [`retraining_generations`] as a line.
pub fn generations_line(rows: &[(String, usize, f64)]) -> String {
    let parts: Vec<String> = rows
        .iter()
        .map(|(s, n, mean)| format!("{s} {mean:.0} ({n} retrainings)"))
        .collect();
    parts.join(", ")
}

/// `setup 2%, act 14%, …` over the seconds of each phase, with the total.
pub fn shares(phases: &[(Phase, f64)]) -> String {
    let total: f64 = phases.iter().map(|(_, s)| s).sum();
    if total <= 0.0 {
        return "no phase was timed".into();
    }
    let parts: Vec<String> = phases
        .iter()
        .map(|(p, s)| format!("{} {:.0}%", <&str>::from(*p), 100.0 * s / total))
        .collect();
    format!("{} of {total:.0} s", parts.join(", "))
}

/// A job's profile as a table: one row per step, one column per phase that took time, seconds.
pub fn table(rows: &[PhaseTime]) -> String {
    let mut steps: BTreeMap<i64, BTreeMap<Phase, f64>> = BTreeMap::new();
    for r in rows {
        if let Ok(phase) = r.phase.parse::<Phase>() {
            *steps.entry(r.step).or_default().entry(phase).or_default() += r.secs;
        }
    }
    let used: Vec<Phase> = <Phase as strum::VariantArray>::VARIANTS
        .iter()
        .copied()
        .filter(|p| steps.values().any(|s| s.contains_key(p)))
        .collect();
    let mut columns = vec!["step".to_string()];
    columns.extend(used.iter().map(|p| <&str>::from(*p).to_string()));
    columns.push("total".into());
    let cells: Vec<Vec<String>> = steps
        .iter()
        .map(|(step, phases)| {
            let mut row = vec![step.to_string()];
            row.extend(
                used.iter()
                    .map(|p| phases.get(p).map_or("-".to_string(), |s| format!("{s:.2}"))),
            );
            row.push(format!("{:.2}", phases.values().sum::<f64>()));
            row
        })
        .collect();
    crate::table::table(&columns, &cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_and_the_table_name_every_phase_that_took_time() {
        let text = shares(&[(Phase::Act, 1.0), (Phase::Evolve, 3.0)]);
        assert_eq!(text, "act 25%, evolve 75% of 4 s");
        assert_eq!(shares(&[]), "no phase was timed");
        let row = |step, phase: &str, secs| PhaseTime {
            step,
            phase: phase.into(),
            secs,
        };
        let t = table(&[
            row(0, "setup", 2.0),
            row(0, "evolve", 1.5),
            row(1, "act", 0.25),
            row(1, "evolve", 0.5),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert!(
            lines[0].contains("setup") && lines[0].contains("act"),
            "{t}"
        );
        assert!(!t.contains("tries"), "{t}");
        assert!(lines.iter().any(|l| l.contains("3.50")), "{t}");
        assert!(lines.iter().any(|l| l.contains("0.75")), "{t}");
    }

    #[test]
    fn generations_are_counted_per_retraining_after_an_action() {
        let point = |job_id, target: &str, step, generation| FitnessPoint {
            job_id,
            target: target.into(),
            step,
            generation,
            fitness: 0.5,
        };
        // Job 1: a baseline of 3 (not counted), then 2 and 4 generations; job 2: 6; job 3 has
        // no strategy known and is left out.
        let mut fitness = vec![
            point(1, "a", 0, 1),
            point(1, "a", 0, 2),
            point(1, "a", 0, 3),
        ];
        fitness.extend((4..6).map(|g| point(1, "a", 1, g)));
        fitness.extend((6..10).map(|g| point(1, "a", 2, g)));
        fitness.extend((1..7).map(|g| point(2, "b", 1, g)));
        fitness.push(point(3, "a", 1, 1));
        let strategy_of = BTreeMap::from([(1, "random"), (2, "random")]);
        let rows = retraining_generations(&strategy_of, &fitness);
        assert_eq!(rows, vec![("random".to_string(), 3, 4.0)]);
        assert_eq!(generations_line(&rows), "random 4 (3 retrainings)");
    }
}
