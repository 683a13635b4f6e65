//! Where a job's time went, phase by phase ([`db::Phase`]), as people read it: the shares of an
//! experiment's time in its report, a job's steps in `evovis status`. What is slow is read from
//! the jobs themselves, so that speed work starts from the phase that costs most.

use db::{Phase, PhaseTime};
use std::collections::BTreeMap;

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
    crate::report::table(&columns, &cells)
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
}
