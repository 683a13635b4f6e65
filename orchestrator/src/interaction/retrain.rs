//! Step 4 of the loop: every target's detector evolves again on all labelled frames so far.

use super::stored::genome_hash;
use super::{evolution_seed, JobError, Progress, Run};
use anyhow::Context;
use cgp::{Checkpoint, EvolvedDetector, Sample, Scores};
use db::{DetectorRecord, EvalSet, Metric, MetricName, StepRecord, StoredCheckpoint};

/// Every score of `scores` on `set`, as metric rows of `target`.
fn metrics<'a>(
    target: &'a str,
    set: EvalSet,
    scores: &Scores,
) -> impl Iterator<Item = Metric> + 'a {
    [
        (MetricName::Mcc, scores.mcc),
        (MetricName::F1, scores.f1),
        (MetricName::Iou, scores.iou),
        (MetricName::Precision, scores.precision),
        (MetricName::Recall, scores.recall),
    ]
    .into_iter()
    .map(move |(name, value)| Metric {
        target: target.to_string(),
        eval_set: set,
        name,
        value,
    })
}

impl Run<'_> {
    /// Step 4: retrains every target; returns the new resume point (step, genomes, generations and
    /// validation MCC updated) and the step's record so far (metrics, detectors, fitness).
    pub(super) fn retrain(
        &self,
        step: usize,
        previous: &Progress,
    ) -> Result<(Progress, StepRecord), JobError> {
        let mut next = previous.clone();
        next.step = step;
        let mut record = StepRecord {
            step: step as i64,
            ..Default::default()
        };
        let frames = self.stored.of_steps(0..=step as i64);
        for (ti, target) in self.cx.spec.targets.iter().enumerate() {
            self.retrain_target(ti, target, step, &frames, previous, &mut next, &mut record)?;
        }
        Ok((next, record))
    }

    fn retrain_target(
        &self,
        ti: usize,
        target: &str,
        step: usize,
        frames: &[&experiments::collect::Frame],
        previous: &Progress,
        next: &mut Progress,
        record: &mut StepRecord,
    ) -> Result<(), JobError> {
        let (cx, spec) = (self.cx, self.cx.spec);
        let split = spec
            .labels
            .split(&self.scene, target, spec.target_near, frames)?;
        if split.is_empty() {
            return Err(anyhow::anyhow!(
                "target `{target}`: no labelled frames by step {step} ({} labels)",
                spec.labels
            )
            .into());
        }
        let seed = evolution_seed(spec.seed, ti, step);
        let train = split.samples()?;
        let relit_samples;
        let fit: &[Sample] = if spec.evolution.augment == 0 {
            &train
        } else {
            let relit = experiments::augment::relit(&split, spec.evolution.augment, seed)?;
            relit_samples = relit.samples()?;
            &relit_samples
        };
        let generations = if step == 0 {
            spec.evolution.baseline_generations
        } else {
            spec.evolution.generations_per_action
        };
        let settings = spec.evolution.settings(generations.max(1));
        let resumed = self
            .checkpoints
            .iter()
            .find(|c| c.target == target && c.step == step as i64)
            .map(|c| serde_json::from_str::<Checkpoint>(&c.checkpoint))
            .transpose()
            .context("a stored checkpoint is not readable")?;
        let mut evolution = match (resumed, previous.best.get(target)) {
            (Some(c), _) => cgp::Evolution::resume(fit, c),
            (None, Some(parent)) => {
                cgp::Evolution::from_parent(fit, settings, seed, parent.clone())
            }
            // A first detector starts island 0 from the best simple baseline on its frames
            // (a colour band or Otsu) written as a genome, so evolution starts from it.
            (None, None) => {
                let base = cgp::Training::first_genome(&settings, seed);
                let start = detectors::baseline::best_start(&train, &base, settings.shape)
                    .with_context(|| format!("target `{target}`: the baseline start"))?;
                let starts = start.into_iter().map(|s| s.genome).collect();
                cgp::Evolution::with_starts(fit, settings, seed, starts)
            }
        }
        .with_context(|| format!("target `{target}`"))?;
        let mut write_error = None;
        let every = spec.evolution.checkpoint_every;
        evolution.run(|e| {
            if cx.check_lease().is_err() {
                return false;
            }
            if e.generation() % every == 0 && e.finished().is_none() {
                let checkpoint = StoredCheckpoint {
                    target: target.to_string(),
                    step: step as i64,
                    generation: e.generation() as i64,
                    checkpoint: serde_json::to_string(&e.checkpoint())
                        .expect("a checkpoint serialises"),
                };
                if let Err(err) = cx.db.save_checkpoint(cx.lease, &checkpoint) {
                    write_error = Some(err);
                    return false;
                }
            }
            true
        });
        if let Some(err) = write_error {
            return Err(err.into());
        }
        cx.check_lease()?;
        let offset = previous.generations.get(target).copied().unwrap_or(0);
        record.fitness.extend(evolution.history().iter().map(|g| {
            (
                target.to_string(),
                (offset + g.generation) as i64,
                g.fitness,
            )
        }));
        next.generations
            .insert(target.to_string(), offset + evolution.generation());
        // Retraining that does not forget: the child replaces its parent only if it fits the
        // frames so far clearly better. On the same data, neutral drift among genomes of equal
        // training fitness would otherwise swing validation MCC widely.
        let best = match previous.best.get(target) {
            Some(parent)
                if evolution.fitness()
                    < cgp::evaluate(parent, fit).mcc() + spec.evolution.min_improvement =>
            {
                parent.clone()
            }
            _ => evolution.best().clone(),
        };
        let train_scores = cgp::evaluate(&best, &train).scores();
        let validation_scores = cgp::evaluate(&best, &self.validation[ti]).scores();
        record
            .metrics
            .extend(metrics(target, EvalSet::Train, &train_scores));
        record
            .metrics
            .extend(metrics(target, EvalSet::Validation, &validation_scores));
        let detector = EvolvedDetector {
            evolution_secs: evolution.elapsed_secs(),
            ..EvolvedDetector::new(
                best.clone(),
                seed,
                evolution.settings().clone(),
                offset + evolution.generation(),
                evolution.finished().unwrap_or(cgp::StopReason::Generations),
                train_scores,
                Some(validation_scores),
                evolution.history().to_vec(),
            )
        };
        let origin = format!("job {} target {target} step {step}", cx.lease.job.id);
        record.detectors.push(DetectorRecord {
            target: target.to_string(),
            genome_hash: genome_hash(&best),
            genome: detector.to_json(),
            rust: detectors::export::export_rust(
                &detector,
                &detectors::export::ExportOptions {
                    origin: &origin,
                    function_name: "detect",
                },
            ),
        });
        next.validation_mcc
            .insert(target.to_string(), validation_scores.mcc);
        next.best.insert(target.to_string(), best);
        Ok(())
    }
}
