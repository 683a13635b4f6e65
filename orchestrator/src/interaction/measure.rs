//! Step 5 of the loop: what the action brought, how unsure the new detectors are, and the
//! step's record.

use super::{JobError, Progress, Run};
use anyhow::Context;
use cgp::Genome;
use db::StepRecord;
use opencv::core::Mat;
use opencv::prelude::*;
use std::collections::BTreeMap;

/// The detectors' uncertainty on one action's views: the share of pixels whose output lies near
/// the threshold, plus how much the two eyes disagree about the target's area (they stand 6 cm
/// apart, so a sure detector sees about the same area in both). Needs no labels.
pub fn uncertainty(genomes: &[&Genome], views: &[&Mat]) -> anyhow::Result<f64> {
    let mut total = 0.0;
    for genome in genomes {
        let program = cgp::Program::compile(genome);
        let mut areas = Vec::new();
        let mut near = 0.0;
        for image in views {
            let inputs = cgp::prepare_inputs(image)?;
            let images = program.run(&inputs, None);
            let out = program.output_image(&inputs, &images);
            let bytes = out.data_bytes()?;
            let n = bytes.len().max(1) as f64;
            near += bytes.iter().filter(|&&v| (64..=191).contains(&v)).count() as f64 / n;
            areas.push(bytes.iter().filter(|&&v| v > 127).count() as f64);
        }
        let (lo, hi) = areas
            .iter()
            .fold((f64::MAX, 0.0f64), |(lo, hi), &a| (lo.min(a), hi.max(a)));
        let disagreement = if hi > 0.0 { (hi - lo) / hi } else { 0.0 };
        total += near / views.len().max(1) as f64 + disagreement;
    }
    Ok(total / genomes.len().max(1) as f64)
}

impl Run<'_> {
    /// Each action's latest views (after-captures of steps after the baseline; a later step
    /// replaces an earlier one's).
    fn latest_views(&self) -> BTreeMap<&str, Vec<&Mat>> {
        let mut latest: BTreeMap<&str, (i64, Vec<&Mat>)> = BTreeMap::new();
        for (s, f) in self
            .stored
            .iter()
            .filter(|(s, f)| *s >= 1 && !f.info.is_before())
        {
            let entry = latest
                .entry(f.info.action.as_str())
                .or_insert((*s, Vec::new()));
            if *s > entry.0 {
                *entry = (*s, Vec::new());
            }
            if *s == entry.0 {
                entry.1.push(&f.image);
            }
        }
        latest.into_iter().map(|(a, (_, v))| (a, v)).collect()
    }

    /// Step 5: measures what the step's action brought, records the step and makes `next` the
    /// job's resume point.
    pub(super) fn measure(
        &mut self,
        step: usize,
        action: &str,
        previous: &Progress,
        mut next: Progress,
        mut record: StepRecord,
        reward: f64,
    ) -> Result<(), JobError> {
        let (cx, spec) = (self.cx, self.cx.spec);
        // Scored for the person watching; the strategies learn from `reward` only.
        let gain = spec
            .targets
            .iter()
            .map(|t| {
                next.validation_mcc[t] - previous.validation_mcc.get(t).copied().unwrap_or(0.0)
            })
            .sum::<f64>()
            / spec.targets.len() as f64;
        if step > 0 {
            next.history.push((action.to_string(), reward));
        }
        let genomes: Vec<&Genome> = spec.targets.iter().map(|t| &next.best[t]).collect();
        let mut unsure = BTreeMap::new();
        for (name, views) in self.latest_views() {
            unsure.insert(name.to_string(), uncertainty(&genomes, &views)?);
        }
        next.uncertainty = unsure;
        self.lap(db::Phase::Measure);
        record.progress = serde_json::to_string(&next).context("progress serialises")?;
        cx.db.record_step(cx.lease, &record)?;
        self.lap(db::Phase::Write);
        let mccs: Vec<String> = spec
            .targets
            .iter()
            .map(|t| format!("{t} {:.3}", next.validation_mcc[t]))
            .collect();
        cx.reporter.line(format!(
            "job {} step {step}/{}: {action:<10} validation MCC {}{}",
            cx.lease.job.id,
            spec.budget,
            mccs.join(", "),
            if step > 0 {
                format!(" ({gain:+.3}; on its own held-out frames {reward:+.3})")
            } else {
                String::new()
            }
        ));
        cx.reporter.step_done();
        self.progress = Some(next);
        Ok(())
    }
}
