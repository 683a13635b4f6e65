//! Step 4 of the loop: every target's detector evolves again on the labelled frames so far that
//! the robot does not hold out, and its held-out frames choose what to keep.

use super::holdout;
use super::stored::{genome_hash, StoredFrames};
use super::{evolution_seed, JobError, Plan, Progress};
use anyhow::Context;
use cgp::{Checkpoint, EvolvedDetector, Genome, Sample, Scores};
use db::{DetectorRecord, EvalSet, Metric, MetricName, Phase, StepRecord, StoredCheckpoint};
use experiments::data::augment;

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

/// A target's detector as a retraining chose it: the choice, what evolved (none when nothing
/// new was learnt), the evolution's seed and the generations run before it.
struct Chosen<'a> {
    choice: &'a holdout::Choice,
    evolved: Option<Evolved>,
    seed: u64,
    offset: u64,
}

/// What a step's retraining learns from: per target (in the spec's order), its labelled frames
/// so far as the robot divides them ([`holdout::divide`]), and their samples to fit and judge.
pub(super) struct Labelled(Vec<(holdout::RobotSplit, Vec<Sample>, Vec<Sample>)>);

/// Step 4a: every target's labelled frames of steps `0..=step` (by the job's label source),
/// divided into those the robot fits and those it holds out.
pub(super) fn label(plan: &Plan, stored: &StoredFrames, step: usize) -> Result<Labelled, JobError> {
    let spec = plan.cx.spec;
    let frames = stored.of_steps(0..=step as i64);
    let mut labelled = Vec::new();
    for (ti, target) in spec.targets.iter().enumerate() {
        let split = spec.labels.split_kept(
            &plan.scene,
            target,
            spec.target_near,
            &frames,
            &mut plan.labels.borrow_mut(),
        )?;
        if split.is_empty() {
            return Err(anyhow::anyhow!(
                "target `{target}`: no labelled frames by step {step} ({} labels)",
                spec.labels
            )
            .into());
        }
        let robot = holdout::divide(split, step as i64, |name| stored.step_of(name))?;
        let (train, mut held) = (robot.fit.samples()?, robot.holdout.samples()?);
        if spec.evolution.holdout_variation > 0 && !held.is_empty() {
            let seed = evolution_seed(spec.seed, ti, step);
            let copies = augment::reposed(&robot.holdout, spec.evolution.holdout_variation, seed)?;
            held.extend(copies.samples()?);
        }
        labelled.push((robot, train, held));
    }
    plan.lap(Phase::Labels);
    Ok(Labelled(labelled))
}

/// What a step's retraining made: the new resume point (step, genomes, generations and
/// validation MCC updated), the step's record so far (metrics, detectors, fitness), and the
/// action's reward: the change it brought on the robot's held-out frames, averaged over
/// targets (see [`holdout`]).
pub(super) struct Retrained {
    pub next: Progress,
    pub record: StepRecord,
    pub reward: f64,
}

/// Step 4b: every target's detector retrained on `labelled`, from where `previous` left it.
pub(super) fn retrain(
    plan: &Plan,
    step: usize,
    labelled: &Labelled,
    previous: &Progress,
    mode: Retraining,
) -> Result<Retrained, JobError> {
    let mut next = previous.clone();
    next.step = step;
    let mut record = StepRecord {
        step: step as i64,
        ..Default::default()
    };
    let mut gain = 0.0;
    for (ti, (target, learnt)) in plan.cx.spec.targets.iter().zip(&labelled.0).enumerate() {
        gain += retrain_target(
            plan,
            ti,
            target,
            (step, mode),
            learnt,
            previous,
            &mut next,
            &mut record,
        )?;
    }
    Ok(Retrained {
        next,
        record,
        reward: gain / plan.cx.spec.targets.len().max(1) as f64,
    })
}

fn retrain_target(
    plan: &Plan,
    ti: usize,
    target: &str,
    (step, mode): (usize, Retraining),
    (robot, train, held): &(holdout::RobotSplit, Vec<Sample>, Vec<Sample>),
    previous: &Progress,
    next: &mut Progress,
    record: &mut StepRecord,
) -> Result<f64, JobError> {
    let spec = plan.cx.spec;
    let seed = evolution_seed(spec.seed, ti, step);
    let parent = previous.best.get(target);
    let offset = previous.generations.get(target).copied().unwrap_or(0);
    let (choice, evolved) = match parent {
        // Nothing new to learn from: the detector stays as it was.
        Some(parent) if robot.repeats_earlier => {
            next.generations.insert(target.to_string(), offset);
            (holdout::Choice::keep(parent, held), None)
        }
        _ => {
            let (choice, evolved) =
                evolve_target(plan, target, (step, mode), seed, robot, train, held, parent)?;
            record.fitness.extend(evolved.history.iter().map(|g| {
                (
                    target.to_string(),
                    (offset + g.generation) as i64,
                    g.fitness,
                )
            }));
            next.generations
                .insert(target.to_string(), offset + evolved.generations);
            next.committee
                .insert(target.to_string(), evolved.committee.clone());
            (choice, Some(evolved))
        }
    };
    plan.lap(Phase::Evolve);
    let detector = Chosen {
        choice: &choice,
        evolved,
        seed,
        offset,
    };
    record_detector(
        plan,
        ti,
        target,
        (step, mode),
        (train, held),
        detector,
        next,
        record,
    );
    plan.lap(Phase::Score);
    Ok(choice.gain())
}

/// Scores a target's chosen detector (on the fit, held-out and validation frames), records
/// it (with its Rust source, but not for a try), and moves it into `next`.
fn record_detector(
    plan: &Plan,
    ti: usize,
    target: &str,
    (step, mode): (usize, Retraining),
    (train, held): (&[Sample], &[Sample]),
    Chosen {
        choice,
        evolved,
        seed,
        offset,
    }: Chosen,
    next: &mut Progress,
    record: &mut StepRecord,
) {
    let best = choice.genome.clone();
    let train_scores = cgp::evaluate(&best, train).scores();
    let validation_scores = cgp::evaluate(&best, &plan.validation[ti]).scores();
    record
        .metrics
        .extend(metrics(target, EvalSet::Train, &train_scores));
    if !held.is_empty() {
        let scores = cgp::evaluate(&best, held).scores();
        record
            .metrics
            .extend(metrics(target, EvalSet::Holdout, &scores));
    }
    record
        .metrics
        .extend(metrics(target, EvalSet::Validation, &validation_scores));
    let settings = settings_of(plan, step);
    let detector = EvolvedDetector {
        evolution_secs: evolved.as_ref().map_or(0.0, |e| e.secs),
        ..EvolvedDetector::new(
            best.clone(),
            seed,
            evolved.as_ref().map_or(settings, |e| e.settings.clone()),
            offset + evolved.as_ref().map_or(0, |e| e.generations),
            evolved
                .as_ref()
                .map_or(cgp::StopReason::Generations, |e| e.stop),
            train_scores,
            Some(validation_scores),
            evolved.map(|e| e.history).unwrap_or_default(),
        )
    };
    let origin = format!("job {} target {target} step {step}", plan.cx.lease.job.id);
    record.detectors.push(DetectorRecord {
        target: target.to_string(),
        genome_hash: genome_hash(&best),
        genome: detector.to_json(),
        // A try is never stored: no one will read its source.
        rust: match mode {
            Retraining::Step => detectors::export::export_rust(
                &detector,
                &detectors::export::ExportOptions {
                    origin: &origin,
                    function_name: "detect",
                },
            ),
            Retraining::Try => String::new(),
        },
    });
    next.validation_mcc
        .insert(target.to_string(), validation_scores.mcc);
    match choice.holdout_mcc {
        Some(m) => next.holdout_mcc.insert(target.to_string(), m),
        None => next.holdout_mcc.remove(target),
    };
    next.best.insert(target.to_string(), best);
}

/// The evolver's settings of a retraining at `step`.
fn settings_of(plan: &Plan, step: usize) -> cgp::Settings {
    let (e, generations) = (&plan.cx.spec.evolution, generations_of(plan, step).max(1));
    if step == 0 {
        e.settings(generations)
    } else {
        e.retraining_settings(generations)
    }
}

/// The generations a retraining at `step` may use.
fn generations_of(plan: &Plan, step: usize) -> u64 {
    let e = &plan.cx.spec.evolution;
    if step == 0 {
        e.baseline_generations
    } else {
        e.generations_per_action
    }
}

/// Evolves a target's detector at `step` on the robot's fit frames (from its parent, a
/// stored checkpoint, or at the baseline the best simple baseline), checkpointing as it
/// goes, and chooses on the held-out frames.
fn evolve_target(
    plan: &Plan,
    target: &str,
    (step, mode): (usize, Retraining),
    seed: u64,
    robot: &holdout::RobotSplit,
    train: &[Sample],
    held: &[Sample],
    parent: Option<&Genome>,
) -> Result<(holdout::Choice, Evolved), JobError> {
    let spec = plan.cx.spec;
    let relit_samples;
    let fit: &[Sample] = if spec.evolution.augment == 0 {
        train
    } else {
        let relit = augment::relit(&robot.fit, spec.evolution.augment, seed)?;
        relit_samples = relit.samples()?;
        &relit_samples
    };
    let settings = settings_of(plan, step);
    let resumed = plan
        .checkpoints
        .iter()
        .filter(|_| mode == Retraining::Step)
        .find(|c| c.target == target && c.step == step as i64)
        .map(|c| serde_json::from_str::<Checkpoint>(&c.checkpoint))
        .transpose()
        .context("a stored checkpoint is not readable")?;
    let mut evolution =
        start_evolution(plan, target, (fit, train), settings, seed, resumed, parent)?;
    run_checkpointed(plan, &mut evolution, target, (step, mode))?;
    // Every island's final parent is a candidate, the fittest first; the robot's held-out
    // frames choose among them and decide whether the choice replaces the parent (on the
    // same data, neutral drift among genomes of equal fit would otherwise swing the
    // detector widely, and relit copies can reward one that generalises worse).
    let committee: Vec<Genome> = evolution.parents().map(|(g, _)| g.clone()).collect();
    let mut candidates: Vec<(&Genome, f64)> = evolution.parents().collect();
    candidates.sort_by(|a, b| b.1.total_cmp(&a.1));
    let candidates: Vec<&Genome> = candidates.into_iter().map(|(g, _)| g).collect();
    let choice = holdout::choose(
        &candidates,
        parent,
        fit,
        held,
        spec.evolution.min_improvement,
    );
    Ok((
        choice,
        Evolved {
            committee,
            history: evolution.history().to_vec(),
            generations: evolution.generation(),
            secs: evolution.elapsed_secs(),
            settings: evolution.settings().clone(),
            stop: evolution.finished().unwrap_or(cgp::StopReason::Generations),
        },
    ))
}

/// A target's evolution as a retraining starts it: resumed from a checkpoint, going on from
/// its parent (some islands restarted), or, for a first detector, from the best simple
/// baseline.
fn start_evolution<'s>(
    plan: &Plan,
    target: &str,
    (fit, train): (&'s [Sample], &[Sample]),
    settings: cgp::Settings,
    seed: u64,
    resumed: Option<Checkpoint>,
    parent: Option<&Genome>,
) -> Result<cgp::Evolution<'s>, JobError> {
    let spec = plan.cx.spec;
    match (resumed, parent) {
        (Some(c), _) => cgp::Evolution::resume(fit, c),
        // Going on from the detector, and (`restart_islands`) starting again from the best
        // simple baseline on the frames as they are now: a changed training set may want
        // another kind of program than the one the parent refined.
        (None, Some(parent)) => {
            let restarts = spec.evolution.restarts();
            let mut parents = vec![parent.clone(); settings.islands - restarts];
            if restarts > 0 {
                let start = baseline_start(target, train, &settings, seed)?
                    .unwrap_or_else(|| cgp::Training::first_genome(&settings, seed));
                parents.extend(std::iter::repeat_n(start, restarts));
            }
            cgp::Evolution::from_parents(fit, settings, seed, parents)
        }
        // A first detector starts island 0 from the best simple baseline on its frames
        // (a colour band or Otsu) written as a genome, so evolution starts from it.
        (None, None) => {
            let starts = baseline_start(target, train, &settings, seed)?
                .into_iter()
                .collect();
            cgp::Evolution::with_starts(fit, settings, seed, starts)
        }
    }
    .with_context(|| format!("target `{target}`"))
    .map_err(JobError::from)
}

/// Runs a target's evolution to its end, saving a checkpoint every so many generations (not
/// for a try) and stopping when the lease is lost.
fn run_checkpointed(
    plan: &Plan,
    evolution: &mut cgp::Evolution,
    target: &str,
    (step, mode): (usize, Retraining),
) -> Result<(), JobError> {
    let (cx, spec) = (plan.cx, plan.cx.spec);
    let mut write_error = None;
    let every = spec.evolution.checkpoint_every;
    evolution.run(|e| {
        if cx.check_lease().is_err() {
            return false;
        }
        if mode == Retraining::Step && e.generation() % every == 0 && e.finished().is_none() {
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
    Ok(())
}

/// The best simple baseline on `train` (a colour band or Otsu) written as a genome of
/// `settings`' shape, if it can be: where a first detector starts, and a restart.
fn baseline_start(
    target: &str,
    train: &[Sample],
    settings: &cgp::Settings,
    seed: u64,
) -> Result<Option<Genome>, JobError> {
    let base = cgp::Training::first_genome(settings, seed);
    let start = detectors::baseline::best_start(train, &base, settings.shape)
        .with_context(|| format!("target `{target}`: the baseline start"))?;
    Ok(start.map(|s| s.genome))
}

/// A retraining is the step's own (checkpointed as it goes, resumed from its checkpoints, its
/// detectors exported), or one of `hindsight`'s tries of an action, which writes nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Retraining {
    Step,
    Try,
}

/// What a retraining's evolution did, for the record.
struct Evolved {
    /// Every island's final parent, island by island.
    committee: Vec<Genome>,
    history: Vec<cgp::GenerationRecord>,
    generations: u64,
    secs: f64,
    settings: cgp::Settings,
    stop: cgp::StopReason,
}
