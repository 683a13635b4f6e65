//! The interaction-learning loop: one job.
//!
//! 1. Collect the validation views (other lighting, other viewpoints, objects re-jittered),
//!    which the detectors never train on, and the static baseline (step 0).
//! 2. Evolve a detector per target on the baseline; score it on the validation views.
//! 3. For steps 1..=budget: the strategy picks an action, the robot performs it, its frames
//!    (labelled by the job's label source) join the training set, each detector is retrained
//!    from its current best genome, and the change in validation MCC is recorded against the
//!    action.
//!
//! Crash safety: the frames of each action are stored with the action in one transaction, the
//! evolver's checkpoint every few generations, and each finished step (metrics, detectors,
//! fitness, the resume point) in one more. A job taken over by another worker replays the
//! recorded actions in a fresh simulator (same seed, same physics), reads the frames back from
//! the database, and resumes evolution from the checkpoint, so no step is done twice and no row
//! is written twice. Every write is fenced by the lease's epoch.

use crate::spec::JobSpec;
use anyhow::Context;
use cgp::{Checkpoint, EvolvedDetector, Genome, Sample};
use db::{ActionRecord, Database, DbError, DetectorRecord, FrameRecord, Lease, Metric, StepRecord};
use experiments::collect::{before_of, validation_episode, Episode, Frame, FrameInfo, Session};
use experiments::labels::LabelSource;
use experiments::repertoire::{Action, ActionKind};
use experiments::sim::SceneSpec;
use experiments::{LabelledImage, Split};
use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// Where a job stands after its last finished step (stored as the job's `progress`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Progress {
    /// The last finished step (0 is the baseline).
    pub step: usize,
    pub best: BTreeMap<String, Genome>,
    /// Generations evolved so far, per target.
    pub generations: BTreeMap<String, u64>,
    /// Validation MCC per target after the last step.
    pub validation_mcc: BTreeMap<String, f64>,
    /// (action, change in validation MCC averaged over targets) of steps 1..=step.
    pub history: Vec<(String, f64)>,
    /// The detectors' uncertainty on each action's latest views.
    pub uncertainty: BTreeMap<String, f64>,
}

/// Why a job stopped early.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("the lease was lost (taken over or cancelled)")]
    LeaseLost,
    #[error(transparent)]
    Failed(#[from] anyhow::Error),
}

impl From<opencv::Error> for JobError {
    fn from(e: opencv::Error) -> Self {
        JobError::Failed(e.into())
    }
}

impl From<experiments::DatasetError> for JobError {
    fn from(e: experiments::DatasetError) -> Self {
        JobError::Failed(e.into())
    }
}

impl From<DbError> for JobError {
    fn from(e: DbError) -> Self {
        match e {
            DbError::LeaseLost { .. } => JobError::LeaseLost,
            other => JobError::Failed(other.into()),
        }
    }
}

const VALIDATION_STEP: i64 = -1;

fn png(image: &Mat) -> anyhow::Result<Vec<u8>> {
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode(".png", image, &mut buf, &Vector::new())?;
    Ok(buf.to_vec())
}

fn unpng(bytes: &[u8], flags: i32, what: &str) -> anyhow::Result<Mat> {
    let m = imgcodecs::imdecode(&Vector::<u8>::from_slice(bytes), flags)
        .with_context(|| format!("{what}: not a PNG"))?;
    anyhow::ensure!(!m.empty(), "{what}: not a PNG");
    Ok(m)
}

fn frame_records(step: i64, frames: &[Frame]) -> anyhow::Result<Vec<FrameRecord>> {
    frames
        .iter()
        .map(|(info, image, labels)| {
            Ok(FrameRecord {
                step,
                name: info.name.clone(),
                image_png: png(image)?,
                labels_png: png(labels)?,
                info: serde_json::to_string(info)?,
            })
        })
        .collect()
}

fn frames_from(records: &[FrameRecord]) -> anyhow::Result<Vec<(i64, Frame)>> {
    records
        .iter()
        .map(|r| {
            let info: FrameInfo = serde_json::from_str(&r.info)
                .with_context(|| format!("frame {}: its info is not readable", r.name))?;
            Ok((
                r.step,
                (
                    info,
                    unpng(&r.image_png, imgcodecs::IMREAD_COLOR, &r.name)?,
                    unpng(&r.labels_png, imgcodecs::IMREAD_UNCHANGED, &r.name)?,
                ),
            ))
        })
        .collect()
}

/// A stable 64-bit FNV-1a hash, hex: names a genome in the database.
fn genome_hash(genome: &Genome) -> String {
    let text = serde_json::to_string(genome).expect("a genome serialises");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Seeds of the evolver per target and step, drawn from the job's seed.
fn evolution_seed(seed: u64, target: usize, step: usize) -> u64 {
    seed.wrapping_mul(1_000_003)
        .wrapping_add((target as u64) << 32)
        .wrapping_add(step as u64)
}

/// What one job tells the person watching.
pub trait Reporter: Sync {
    fn line(&self, text: String);
    fn step_done(&self) {}
}

pub struct JobContext<'a> {
    pub db: &'a Database,
    pub lease: &'a Lease,
    /// Where MCAP recordings go (`DIR/job_ID/step_NNN.mcap`).
    pub runs: &'a Path,
    /// Set by the heartbeat when the lease is lost: stop at once.
    pub lost: &'a AtomicBool,
    pub reporter: &'a dyn Reporter,
}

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

/// The training split of one target: every frame with its label (with motion labels, only the
/// frames of actions that moved something: those with a frame from just before).
fn split_of(
    spec: &JobSpec,
    scene: &SceneSpec,
    target: &str,
    frames: &[&Frame],
    befores: &[&Frame],
) -> anyhow::Result<Split> {
    let mut images = Vec::new();
    for frame in frames {
        let before = before_of(&frame.0, befores.iter().copied());
        if let Some(mask) = spec.labels.mask(scene, target, frame, before)? {
            images.push(LabelledImage {
                name: frame.0.name.clone(),
                image: frame.1.try_clone()?,
                mask,
            });
        }
    }
    Ok(Split { images })
}

/// The oracle masks of the validation views: always exact, whatever the training labels.
fn validation_samples(
    scene: &SceneSpec,
    target: &str,
    frames: &[&Frame],
) -> anyhow::Result<Vec<Sample>> {
    let label = scene.label_of(target).context("target checked at submit")?;
    frames
        .iter()
        .map(|(_, image, labels)| {
            Ok(Sample::new(
                image,
                &experiments::collect::mask_of(labels, label)?,
            )?)
        })
        .collect()
}

/// Runs (or resumes) one job to its end.
pub fn run(cx: &JobContext) -> Result<(), JobError> {
    let job = &cx.lease.job;
    let spec: JobSpec = serde_json::from_str(&job.spec)
        .with_context(|| format!("job {}: its spec is not readable", job.id))?;
    let scene = spec.scene()?;
    let repertoire = spec.repertoire()?;
    let actions = repertoire
        .select(&spec.actions, "the job's repertoire")
        .map_err(anyhow::Error::from)?;
    let strategy = spec.strategy();
    let mut progress: Option<Progress> = match &job.progress {
        Some(p) => Some(serde_json::from_str(p).context("the job's progress is not readable")?),
        None => None,
    };
    let recorded = cx.db.actions(job.id)?;
    let mut stored = frames_from(&cx.db.frames(job.id)?)?;
    let checkpoints = cx.db.checkpoints(job.id)?;

    // Validation views: collected once, kept with the job.
    if !stored.iter().any(|(s, _)| *s == VALIDATION_STEP) {
        let episode = validation_episode(&scene, spec.seed).map_err(anyhow::Error::from)?;
        cx.db
            .record_frames(cx.lease, &frame_records(VALIDATION_STEP, &episode.frames)?)?;
        stored.extend(episode.frames.into_iter().map(|f| (VALIDATION_STEP, f)));
    }
    let validation_frames: Vec<&Frame> = stored
        .iter()
        .filter(|(s, _)| *s == VALIDATION_STEP)
        .map(|(_, f)| f)
        .collect();
    let validation: Vec<Vec<Sample>> = spec
        .targets
        .iter()
        .map(|t| validation_samples(&scene, t, &validation_frames))
        .collect::<anyhow::Result<_>>()?;

    // The training scene, brought to where the job left it by replaying its recorded actions.
    let mut session = Session::new(&scene, spec.seed).map_err(anyhow::Error::from)?;
    // The baseline: a static look, or with motion labels the first action that moves things
    // (a look yields no motion label to learn from).
    let baseline = match spec.labels {
        LabelSource::Motion => actions
            .iter()
            .find(|a| matches!(a.kind, ActionKind::Arm { .. }))
            .cloned()
            .context("a motion job needs an arm action (checked at submit)")?,
        _ => Action {
            name: "static".into(),
            kind: ActionKind::Look,
        },
    };
    let action_named = |name: &str| -> anyhow::Result<Action> {
        if name == baseline.name && !actions.iter().any(|a| a.name == name) {
            return Ok(baseline.clone());
        }
        actions
            .iter()
            .find(|a| a.name == name)
            .cloned()
            .with_context(|| format!("recorded action `{name}` is not in the job's repertoire"))
    };
    if !recorded.is_empty() {
        cx.reporter.line(format!(
            "job {}: resuming after step {} (replaying {} actions)",
            job.id,
            progress.as_ref().map_or(-1, |p| p.step as i64),
            recorded.len()
        ));
    }
    for r in &recorded {
        session
            .act(&action_named(&r.name)?, r.step as usize, false)
            .map_err(anyhow::Error::from)?;
    }

    let first = progress.as_ref().map_or(0, |p| p.step + 1);
    for step in first..=spec.budget {
        if cx.lost.load(Ordering::SeqCst) {
            return Err(JobError::LeaseLost);
        }
        let previous = progress.clone().unwrap_or_default();
        // 1. The action: performed now, or already recorded before a takeover.
        let action_name = match recorded.iter().find(|r| r.step == step as i64) {
            Some(r) => r.name.clone(),
            None => {
                let action = if step == 0 {
                    baseline.clone()
                } else {
                    let names: Vec<String> = actions.iter().map(|a| a.name.clone()).collect();
                    let i = strategy.choose(
                        &names,
                        &previous.history,
                        &previous.uncertainty,
                        step,
                        spec.seed,
                    );
                    actions[i].clone()
                };
                let acted = session
                    .act(&action, step, true)
                    .map_err(anyhow::Error::from)?;
                let (outcome, frames) = (acted.outcome, acted.frames);
                let dir = cx.runs.join(format!("job_{}", job.id));
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("{}: cannot create", dir.display()))?;
                let recording = dir.join(format!("step_{step:03}.mcap"));
                let episode = Episode {
                    frames,
                    outcomes: vec![outcome.clone()],
                    before: acted.before,
                    target_label: scene.target_label(),
                    state_hash: session.state_hash().map_err(anyhow::Error::from)?,
                };
                experiments::recording::write_episode(
                    &recording,
                    &episode,
                    &scene,
                    &spec.scene_toml,
                )
                .map_err(anyhow::Error::from)?;
                let record = ActionRecord {
                    step: step as i64,
                    name: action.name.clone(),
                    kind: match action.kind {
                        ActionKind::Look => "look",
                        ActionKind::Lean { .. } => "lean",
                        ActionKind::Arm { .. } => "arm",
                    }
                    .into(),
                    parameters: serde_json::to_string(&action).context("an action serialises")?,
                    succeeded: outcome.succeeded,
                    detail: outcome.detail.clone(),
                    target_moved: outcome.target_moved,
                    frames: episode.frames.len() as i64,
                    recording: Some(recording.display().to_string()),
                };
                let mut records = frame_records(step as i64, &episode.frames)?;
                records.extend(frame_records(step as i64, &episode.before)?);
                cx.db.record_action(cx.lease, &record, &records)?;
                stored.extend(episode.frames.into_iter().map(|f| (step as i64, f)));
                stored.extend(episode.before.into_iter().map(|f| (step as i64, f)));
                action.name
            }
        };

        // 2. Retrain every target on all frames so far.
        let (befores, training): (Vec<&Frame>, Vec<&Frame>) = stored
            .iter()
            .filter(|(s, _)| (0..=step as i64).contains(s))
            .map(|(_, f)| f)
            .partition(|f| f.0.is_before());
        let mut next = previous.clone();
        next.step = step;
        let mut record = StepRecord {
            step: step as i64,
            ..Default::default()
        };
        for (ti, target) in spec.targets.iter().enumerate() {
            let split = split_of(&spec, &scene, target, &training, &befores)?;
            if split.is_empty() {
                return Err(anyhow::anyhow!(
                    "target `{target}`: no labelled frames by step {step} ({} labels)",
                    spec.labels.name()
                )
                .into());
            }
            let seed = evolution_seed(spec.seed, ti, step);
            let relit = experiments::augment::relit(&split, spec.evolution.augment, seed)?;
            let train = split.samples()?;
            let relit_samples;
            let fit: &[Sample] = if spec.evolution.augment == 0 {
                &train
            } else {
                relit_samples = relit.samples()?;
                &relit_samples
            };
            let generations = if step == 0 {
                spec.evolution.baseline_generations
            } else {
                spec.evolution.generations_per_action
            };
            let settings = spec.evolution.settings(generations.max(1));
            let resumed = checkpoints
                .iter()
                .find(|(t, s, _)| t == target && *s == step as i64)
                .map(|(_, _, c)| serde_json::from_str::<Checkpoint>(c))
                .transpose()
                .context("a stored checkpoint is not readable")?;
            let mut evolution = match (resumed, previous.best.get(target)) {
                (Some(c), _) => cgp::Evolution::resume(fit, c),
                (None, Some(parent)) => {
                    cgp::Evolution::from_parent(fit, settings, seed, parent.clone())
                }
                (None, None) => cgp::Evolution::new(fit, settings, seed),
            }
            .map_err(|e| anyhow::anyhow!("target `{target}`: {e}"))?;
            let mut write_error = None;
            let every = spec.evolution.checkpoint_every;
            evolution.run(|e| {
                if cx.lost.load(Ordering::SeqCst) {
                    return false;
                }
                if e.generation() % every == 0 && e.finished().is_none() {
                    let c =
                        serde_json::to_string(&e.checkpoint()).expect("a checkpoint serialises");
                    if let Err(err) = cx.db.save_checkpoint(
                        cx.lease,
                        target,
                        step as i64,
                        e.generation() as i64,
                        &c,
                    ) {
                        write_error = Some(err);
                        return false;
                    }
                }
                true
            });
            if let Some(err) = write_error {
                return Err(err.into());
            }
            if cx.lost.load(Ordering::SeqCst) {
                return Err(JobError::LeaseLost);
            }
            let offset = previous.generations.get(target).copied().unwrap_or(0);
            record.fitness.extend(
                evolution
                    .history()
                    .iter()
                    .map(|g| (target.clone(), (offset + g.generation) as i64, g.fitness)),
            );
            next.generations
                .insert(target.clone(), offset + evolution.generation());
            let best = evolution.best().clone();
            let train_scores = cgp::evaluate(&best, &train).scores();
            let validation_scores = cgp::evaluate(&best, &validation[ti]).scores();
            for (set, s) in [("train", &train_scores), ("validation", &validation_scores)] {
                for (name, value) in [
                    ("mcc", s.mcc),
                    ("f1", s.f1),
                    ("iou", s.iou),
                    ("precision", s.precision),
                    ("recall", s.recall),
                ] {
                    record.metrics.push(Metric {
                        target: target.clone(),
                        eval_set: set.into(),
                        name: name.into(),
                        value,
                    });
                }
            }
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
            let origin = format!("job {} target {target} step {step}", job.id);
            record.detectors.push(DetectorRecord {
                target: target.clone(),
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
                .insert(target.clone(), validation_scores.mcc);
            next.best.insert(target.clone(), best);
        }

        // 3. What the action brought, and how unsure the new detectors are of each action's views.
        let gain = if step == 0 {
            0.0
        } else {
            spec.targets
                .iter()
                .map(|t| {
                    next.validation_mcc[t] - previous.validation_mcc.get(t).copied().unwrap_or(0.0)
                })
                .sum::<f64>()
                / spec.targets.len() as f64
        };
        if step > 0 {
            next.history.push((action_name.clone(), gain));
        }
        let genomes: Vec<&Genome> = spec.targets.iter().map(|t| &next.best[t]).collect();
        // Each action's latest views (steps after the baseline; later steps overwrite).
        let mut latest: BTreeMap<&str, (i64, Vec<&Mat>)> = BTreeMap::new();
        for (s, (info, image, _)) in stored.iter().filter(|(s, f)| *s >= 1 && !f.0.is_before()) {
            let entry = latest
                .entry(info.action.as_str())
                .or_insert((*s, Vec::new()));
            if *s > entry.0 {
                *entry = (*s, Vec::new());
            }
            if *s == entry.0 {
                entry.1.push(image);
            }
        }
        next.uncertainty.clear();
        for (name, (_, views)) in &latest {
            next.uncertainty
                .insert(name.to_string(), uncertainty(&genomes, views)?);
        }
        record.progress = serde_json::to_string(&next).context("progress serialises")?;
        cx.db.record_step(cx.lease, &record)?;
        let mccs: Vec<String> = spec
            .targets
            .iter()
            .map(|t| format!("{t} {:.3}", next.validation_mcc[t]))
            .collect();
        cx.reporter.line(format!(
            "job {} step {step}/{}: {action_name:<10} validation MCC {}{}",
            job.id,
            spec.budget,
            mccs.join(", "),
            if step > 0 {
                format!(" ({gain:+.3})")
            } else {
                String::new()
            }
        ));
        cx.reporter.step_done();
        progress = Some(next);
    }
    Ok(())
}
