//! Step 5 of the loop: what the action brought, how unsure the new detectors are, and the
//! step's record.

use super::act::Done;
use super::retrain::Retrained;
use super::stored::StoredFrames;
use super::{JobError, Plan, Progress};
use anyhow::Context;
use cgp::Genome;
use opencv::core::Mat;
use opencv::prelude::*;
use std::collections::BTreeMap;

/// The detectors' uncertainty on one action's views, averaged over targets. A target's
/// `committee` (the islands' detectors of its last retraining, which grew from different starts
/// and streams) is unsure where its members disagree about which pixels are the target:
/// 1 − |pixels all call target| / |pixels any calls target|, averaged over the views (0 on a view
/// where none sees it). A target whose committee has fewer than two different members falls
/// back to one detector's doubt: the share of pixels whose output lies near the threshold, plus
/// how much the two eyes disagree about the target's area (they stand 6 cm apart, so a sure
/// detector sees about the same area in both). Needs no labels.
pub fn uncertainty(committees: &[Vec<&Genome>], views: &[&Mat]) -> anyhow::Result<f64> {
    let inputs = views
        .iter()
        .map(|image| cgp::prepare_inputs(image))
        .collect::<Result<Vec<_>, _>>()?;
    // Each member's output on each view, as bytes (0..=255; above 127 is the target).
    let outputs = |genome: &Genome| -> anyhow::Result<Vec<Vec<u8>>> {
        let program = cgp::Program::compile(genome);
        inputs
            .iter()
            .map(|inputs| {
                let images = program.run(inputs, None);
                Ok(program.output_image(inputs, &images).data_bytes()?.to_vec())
            })
            .collect()
    };
    let mut total = 0.0;
    for committee in committees {
        let mut members: Vec<&Genome> = Vec::new();
        for &g in committee {
            if !members.contains(&g) {
                members.push(g);
            }
        }
        total += match members.as_slice() {
            [] => 0.0,
            [one] => doubt(&outputs(one)?),
            many => {
                let outs = many
                    .iter()
                    .map(|g| outputs(g))
                    .collect::<Result<Vec<_>, _>>()?;
                disagreement(&outs)
            }
        };
    }
    Ok(total / committees.len().max(1) as f64)
}

/// A committee's disagreement: `outs[member][view]` are its members' outputs.
fn disagreement(outs: &[Vec<Vec<u8>>]) -> f64 {
    let views = outs.first().map_or(0, Vec::len);
    let mut sum = 0.0;
    for v in 0..views {
        let (mut any, mut all) = (0usize, 0usize);
        for p in 0..outs[0][v].len() {
            let votes = outs.iter().filter(|o| o[v][p] > 127).count();
            any += usize::from(votes > 0);
            all += usize::from(votes == outs.len());
        }
        if any > 0 {
            sum += 1.0 - all as f64 / any as f64;
        }
    }
    sum / views.max(1) as f64
}

/// One detector's doubt: `outs[view]` its outputs.
fn doubt(outs: &[Vec<u8>]) -> f64 {
    let mut areas = Vec::new();
    let mut near = 0.0;
    for bytes in outs {
        let n = bytes.len().max(1) as f64;
        near += bytes.iter().filter(|&&v| (64..=191).contains(&v)).count() as f64 / n;
        areas.push(bytes.iter().filter(|&&v| v > 127).count() as f64);
    }
    let (lo, hi) = areas
        .iter()
        .fold((f64::MAX, 0.0f64), |(lo, hi), &a| (lo.min(a), hi.max(a)));
    let disagreement = if hi > 0.0 { (hi - lo) / hi } else { 0.0 };
    near / outs.len().max(1) as f64 + disagreement
}

/// Each action's latest views among `frames` (after-captures of steps after the baseline; a
/// later step replaces an earlier one's).
fn latest_views(frames: &StoredFrames) -> BTreeMap<&str, Vec<&Mat>> {
    let mut latest: BTreeMap<&str, (i64, Vec<&Mat>)> = BTreeMap::new();
    for (s, f) in frames
        .iter()
        .filter_map(|(s, f)| Some((s.step()?, f)))
        .filter(|(s, f)| *s >= 1 && !f.info.is_before())
    {
        let entry = latest
            .entry(f.info.action.as_str())
            .or_insert((s, Vec::new()));
        if s > entry.0 {
            *entry = (s, Vec::new());
        }
        if s == entry.0 {
            entry.1.push(&f.image);
        }
    }
    latest.into_iter().map(|(a, (_, v))| (a, v)).collect()
}

/// Step 5: what the step's action (`done`) brought and how unsure the retrained detectors are
/// on the robot's `frames`; records the step, and returns the job's new resume point.
pub(super) fn measure(
    plan: &Plan,
    frames: &StoredFrames,
    step: usize,
    done: &Done,
    previous: &Progress,
    Retrained {
        mut next,
        mut record,
        reward,
    }: Retrained,
) -> Result<Progress, JobError> {
    let (cx, spec) = (plan.cx, plan.cx.spec);
    let action = done.name.as_str();
    if step > 0 {
        done.update(&mut next.infeasible);
        next.contexts.push(done.context.clone());
    }
    if !done.tried.is_empty() {
        next.tried.insert(step, done.tried.clone());
    }
    // Scored for the person watching; the strategies learn from `reward` only.
    let gain = spec
        .targets
        .iter()
        .map(|t| next.validation_mcc[t] - previous.validation_mcc.get(t).copied().unwrap_or(0.0))
        .sum::<f64>()
        / spec.targets.len() as f64;
    if step > 0 {
        next.history.push((action.to_string(), reward));
    }
    let committees: Vec<Vec<&Genome>> = spec
        .targets
        .iter()
        .map(|t| match next.committee.get(t) {
            Some(c) if !c.is_empty() => c.iter().collect(),
            _ => vec![&next.best[t]],
        })
        .collect();
    let mut unsure = BTreeMap::new();
    for (name, views) in latest_views(frames) {
        unsure.insert(name.to_string(), uncertainty(&committees, &views)?);
    }
    next.uncertainty = unsure;
    plan.lap(db::Phase::Measure);
    record.progress = serde_json::to_string(&next).context("progress serialises")?;
    cx.db.record_step(cx.lease, &record)?;
    plan.lap(db::Phase::Write);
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
    Ok(next)
}

#[cfg(test)]
mod tests {
    use super::{disagreement, doubt};

    #[test]
    fn a_committee_is_unsure_where_its_members_call_different_pixels_the_target() {
        let view = |on: &[usize]| {
            (0..8)
                .map(|p| if on.contains(&p) { 255 } else { 0 })
                .collect()
        };
        // Members that agree, on both views: sure.
        let same = vec![
            vec![view(&[1, 2]), view(&[3])],
            vec![view(&[1, 2]), view(&[3])],
        ];
        assert_eq!(disagreement(&same), 0.0);
        // One view agreed (0), one where they share 1 of 3 pixels called target (2/3).
        let split = vec![
            vec![view(&[1, 2]), view(&[3, 4])],
            vec![view(&[1, 2]), view(&[4, 5])],
        ];
        assert!((disagreement(&split) - (2.0 / 3.0) / 2.0).abs() < 1e-12);
        // A view none calls target is no doubt; outputs at 127 or below are not target.
        let none = vec![vec![vec![0, 127, 100]], vec![vec![127, 0, 0]]];
        assert_eq!(disagreement(&none), 0.0);
    }

    #[test]
    fn one_detector_doubts_by_its_pixels_near_the_threshold_and_its_eyes_disagreeing() {
        // Left eye: 2 of 4 pixels target, one near the threshold; right eye: 1 of 4.
        let outs = vec![vec![255, 255, 128, 0], vec![255, 0, 0, 0]];
        // Near: (1/4 + 0/4) / 2; areas 3 and 1: (3 - 1) / 3.
        assert!((doubt(&outs) - (0.125 + 2.0 / 3.0)).abs() < 1e-12);
        assert_eq!(doubt(&[vec![0, 0], vec![0, 0]]), 0.0);
    }
}
