//! Training that chooses its detector by generalisation, not by training fit.
//!
//! Fitness on 5–20 images rewards whatever fits those images, quirks included, and the relit
//! copies that teach robustness to light can also make a simple solution that works look bad.
//! So a few of the training images (folds of the train split, never its test split) are held
//! out: evolution runs on the rest in one or two *arms* side by side — the fit images as they
//! are, and (when relit copies are given) the fit images with their relit copies — and every
//! `Checks::every` generations each island's parent is scored on the held-out images. The
//! detector is the simplest candidate (fewest pixel steps) whose holdout MCC is within
//! `Checks::tolerance` of the best (among equals, the better fit, then the earlier). A start
//! genome (a baseline written as a genome) is a candidate from generation 0, so relit copies
//! that make it look bad in training cannot take it out of the choice.
//!
//! With fewer than [`MIN_IMAGES_FOR_HOLDOUT`] training images nothing is held out and the
//! candidates are ranked by their fit on the plain images.

use crate::evolve::{Checkpoint, Evolution, Settings, SettingsError, Spared, StopReason};
use crate::genome::Genome;
use crate::program::Program;
use crate::sample::Sample;
use crate::{evaluate, GenerationRecord};
use serde::{Deserialize, Serialize};

/// Fewest training images from which some are held out: below it every image is needed to fit.
pub const MIN_IMAGES_FOR_HOLDOUT: usize = 4;

/// Which training images to hold out of `n`: a quarter (at least one), spread evenly over the
/// split (views are usually in order of viewpoint, so a block would hold out one side).
pub fn held_out(n: usize) -> Vec<usize> {
    if n < MIN_IMAGES_FOR_HOLDOUT {
        return Vec::new();
    }
    let h = (n / 4).max(1);
    (0..h).map(|k| (k + 1) * n / h - 1).collect()
}

/// What one arm of evolution trains on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arm {
    /// The fit images as they are.
    Plain,
    /// The fit images and their relit copies.
    Relit,
}

/// The images of a training run.
#[derive(Clone, Copy)]
pub struct TrainingData<'s> {
    /// The training images evolution fits.
    pub fit: &'s [Sample],
    /// The fit images followed by their relit copies, if relit copies are to be tried.
    pub relit: Option<&'s [Sample]>,
    /// The held-out training images that choose among candidates (may be empty).
    pub holdout: &'s [Sample],
}

/// One parent scored at a check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub arm: Arm,
    pub island: usize,
    pub generation: u64,
    /// MCC over the plain fit images.
    pub fit_mcc: f64,
    /// MCC over the held-out images (`None` when nothing was held out).
    pub holdout_mcc: Option<f64>,
    /// Pixel steps of its program: how complex it is.
    pub active_steps: usize,
}

impl Candidate {
    /// What candidates are ranked by: the holdout MCC, or the fit without a holdout.
    pub fn score(&self) -> f64 {
        self.holdout_mcc.unwrap_or(self.fit_mcc)
    }

    /// Whether this candidate is better than `other`: on the score, then on the fit.
    fn beats(&self, other: &Candidate) -> bool {
        (self.score(), self.fit_mcc) > (other.score(), other.fit_mcc)
    }
}

/// How candidates are checked and chosen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checks {
    /// Every island's parent is scored every this many generations (and at the end).
    pub every: u64,
    /// Candidates whose score is within this much of the best are as good as the best, and
    /// the simplest of them (fewest pixel steps) is chosen: Breiman's one-standard-error rule
    /// with a fixed tolerance, since a handful of held-out views cannot tell a small
    /// difference from chance and a simpler program generalises more often.
    pub tolerance: f64,
}

impl Default for Checks {
    fn default() -> Self {
        Checks {
            every: 50,
            tolerance: 0.005,
        }
    }
}

/// What was chosen and on what evidence: written into `detector.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Indices (in the train split) of the images held out to choose with.
    pub held_out: Vec<usize>,
    /// Images evolution fitted (without relit copies).
    pub fit_images: usize,
    /// What island 0 of each arm started from, if not a random genome.
    pub start: Option<String>,
    pub checks: Checks,
    /// Every candidate scored, check by check.
    pub candidates: Vec<Candidate>,
    pub chosen: Candidate,
    /// The best candidate of each arm, when there were two: whether relit copies helped here.
    pub best_of_arms: Vec<Candidate>,
    /// When the chosen candidate is the start (a baseline), the baseline refitted on every
    /// training image, held-out ones included, which is the detector (set by the caller, who
    /// knows the baselines; this crate does not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refit: Option<String>,
    /// Copies of each held-out image, turned, scaled, mirrored and shifted, that were
    /// scored with it (set by the caller, who made them; 0 when none were).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub reposed_copies: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Selection {
    /// Whether the chosen candidate is the start genome itself (island 0 before any
    /// generation; a later candidate with the same scores does not beat it).
    pub fn chose_start(&self) -> bool {
        self.start.is_some() && self.chosen.generation == 0 && self.chosen.island == 0
    }
}

/// A [`Training`] that can be continued exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingCheckpoint {
    pub format: String,
    pub version: u32,
    /// The run's settings as given (each arm's are in its checkpoint).
    pub settings: Settings,
    pub seed: u64,
    pub checks: Checks,
    pub start: Option<String>,
    pub held_out: Vec<usize>,
    pub arms: Vec<(Arm, Checkpoint)>,
    pub candidates: Vec<Candidate>,
    pub frontier: Vec<(Candidate, Genome)>,
}

const TRAINING_FORMAT: &str = "evovis-training";
const TRAINING_VERSION: u32 = 1;

/// Evolution in one or two arms, with candidates checked on held-out images.
pub struct Training<'s> {
    data: TrainingData<'s>,
    settings: Settings,
    seed: u64,
    checks: Checks,
    start: Option<String>,
    held_out: Vec<usize>,
    arms: Vec<(Arm, Evolution<'s>)>,
    candidates: Vec<Candidate>,
    /// The best candidate (with its genome) of each program size met so far: all a choice
    /// by score and simplicity needs.
    frontier: Vec<(Candidate, Genome)>,
}

impl<'s> Training<'s> {
    /// The random genome island 0 of the first arm would start from: a start written into it
    /// (see `Genome::with_channel_program`) keeps its other nodes, so the run stays a function of
    /// the seed.
    pub fn first_genome(settings: &Settings, seed: u64) -> Genome {
        use rand::SeedableRng;
        Genome::random(
            settings.shape,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        )
    }

    /// Starts a run. `start` (with its name for the record) is island 0's first parent in every
    /// arm. With relit copies the islands are shared out between the arms (at least one each).
    /// `held_out` are the indices of `data.holdout` in the train split, for the record.
    pub fn new(
        data: TrainingData<'s>,
        settings: Settings,
        seed: u64,
        start: Option<(String, Genome)>,
        held_out: Vec<usize>,
        checks: Checks,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        if checks.every == 0 {
            return Err(SettingsError::Invalid {
                field: "check_every",
                value: "0".into(),
                why: "candidates are checked every so many generations, at least one",
            });
        }
        if !(checks.tolerance >= 0.0 && checks.tolerance <= 2.0) {
            return Err(SettingsError::Invalid {
                field: "holdout_tolerance",
                value: checks.tolerance.to_string(),
                why: "it is an MCC difference, in 0..=2",
            });
        }
        let (start_name, start_genome) = match start {
            Some((name, genome)) => (Some(name), Some(genome)),
            None => (None, None),
        };
        let mut arms = Vec::new();
        // Without a holdout nothing could tell the arms apart: relit copies, if given, are used.
        let plans: Vec<(Arm, &'s [Sample], usize)> = match data.relit {
            None => vec![(Arm::Plain, data.fit, settings.islands)],
            Some(relit) if data.holdout.is_empty() => vec![(Arm::Relit, relit, settings.islands)],
            Some(relit) => vec![
                (Arm::Plain, data.fit, settings.islands.div_ceil(2)),
                (Arm::Relit, relit, (settings.islands / 2).max(1)),
            ],
        };
        // The first arm draws from the run's seed, the second from the next one.
        for (k, (arm, samples, islands)) in plans.into_iter().enumerate() {
            let arm_settings = Settings {
                islands,
                time_budget_secs: None,
                ..settings.clone()
            };
            let starts = start_genome.iter().cloned().collect();
            arms.push((
                arm,
                Evolution::with_starts(samples, arm_settings, seed.wrapping_add(k as u64), starts)?,
            ));
        }
        let mut training = Training {
            data,
            settings,
            seed,
            checks,
            start: start_name,
            held_out,
            arms,
            candidates: Vec::new(),
            frontier: Vec::new(),
        };
        training.check();
        Ok(training)
    }

    /// Continues a run from its checkpoint; the data must be the data it was trained on.
    pub fn resume(
        data: TrainingData<'s>,
        checkpoint: TrainingCheckpoint,
    ) -> Result<Self, SettingsError> {
        if checkpoint.format != TRAINING_FORMAT || checkpoint.version != TRAINING_VERSION {
            return Err(SettingsError::Checkpoint(
                checkpoint.format,
                checkpoint.version,
            ));
        }
        checkpoint.settings.validate()?;
        let mut arms = Vec::new();
        for (arm, mut c) in checkpoint.arms {
            let samples = match (arm, data.relit) {
                (Arm::Plain, _) => data.fit,
                (Arm::Relit, Some(relit)) => relit,
                (Arm::Relit, None) => {
                    return Err(SettingsError::Invalid {
                        field: "arms",
                        value: "relit".into(),
                        why: "the checkpoint has a relit arm but no relit copies were given",
                    })
                }
            };
            // The budget may have been raised since (a resumed run may go further).
            c.settings.generations = checkpoint.settings.generations;
            arms.push((arm, Evolution::resume(samples, c)?));
        }
        Ok(Training {
            data,
            settings: checkpoint.settings,
            seed: checkpoint.seed,
            checks: checkpoint.checks,
            start: checkpoint.start,
            held_out: checkpoint.held_out,
            arms,
            candidates: checkpoint.candidates,
            frontier: checkpoint.frontier,
        })
    }

    /// Scores every island's parent of every arm on the fit and held-out images.
    fn check(&mut self) {
        for (arm, evolution) in &self.arms {
            for (island, (genome, _)) in evolution.parents().enumerate() {
                let candidate = Candidate {
                    arm: *arm,
                    island,
                    generation: evolution.generation(),
                    fit_mcc: evaluate(genome, self.data.fit).mcc(),
                    holdout_mcc: (!self.data.holdout.is_empty())
                        .then(|| evaluate(genome, self.data.holdout).mcc()),
                    active_steps: Program::compile(genome).len(),
                };
                let same_size = self
                    .frontier
                    .iter_mut()
                    .find(|(c, _)| c.active_steps == candidate.active_steps);
                match same_size {
                    Some(entry) if candidate.beats(&entry.0) => {
                        *entry = (candidate.clone(), genome.clone())
                    }
                    Some(_) => {}
                    None => self.frontier.push((candidate.clone(), genome.clone())),
                }
                self.candidates.push(candidate);
            }
        }
    }

    /// One generation in every arm, and a check when one is due.
    pub fn step(&mut self) {
        for (_, evolution) in &mut self.arms {
            evolution.step();
        }
        if self.generation().is_multiple_of(self.checks.every) {
            self.check();
        }
    }

    /// Runs until a budget or the target stops it, or `keep_going` returns false. A finished
    /// run checks its last generation; an interrupted one does not (its choice is the last
    /// check's), so that resuming it gives what the uninterrupted run gives.
    pub fn run(&mut self, mut keep_going: impl FnMut(&Training) -> bool) -> StopReason {
        let reason = loop {
            if let Some(reason) = self.finished() {
                break reason;
            }
            self.step();
            if !keep_going(self) {
                match self.finished() {
                    Some(reason) => break reason,
                    None => return StopReason::Interrupted,
                }
            }
        };
        let generation = self.generation();
        if self
            .candidates
            .last()
            .is_none_or(|c| c.generation != generation)
        {
            self.check();
        }
        reason
    }

    /// Why the run is over, if it is.
    pub fn finished(&self) -> Option<StopReason> {
        if self
            .arms
            .iter()
            .any(|(_, e)| e.fitness() >= self.settings.target_fitness)
        {
            Some(StopReason::TargetReached)
        } else if self.generation() >= self.settings.generations {
            Some(StopReason::Generations)
        } else if self
            .settings
            .time_budget_secs
            .is_some_and(|t| self.elapsed_secs() >= t)
        {
            Some(StopReason::TimeBudget)
        } else if self.arms.iter().all(|(_, e)| e.stalled()) {
            Some(StopReason::Stalled)
        } else {
            None
        }
    }

    /// The chosen detector's genome and its candidate record: the simplest candidate whose
    /// score is within the tolerance of the best (see [`Checks`]).
    pub fn chosen(&self) -> (&Genome, &Candidate) {
        let best = self
            .frontier
            .iter()
            .map(|(c, _)| c.score())
            .fold(f64::NEG_INFINITY, f64::max);
        let (candidate, genome) = self
            .frontier
            .iter()
            .filter(|(c, _)| c.score() >= best - self.checks.tolerance)
            .min_by_key(|(c, _)| c.active_steps)
            .expect("a run checks when it starts");
        (genome, candidate)
    }

    pub fn selection(&self) -> Selection {
        let best_of = |arm: Arm| {
            self.candidates
                .iter()
                .filter(|c| c.arm == arm)
                .fold(None::<&Candidate>, |b, c| match b {
                    Some(b) if !c.beats(b) => Some(b),
                    _ => Some(c),
                })
                .cloned()
        };
        Selection {
            held_out: self.held_out.clone(),
            fit_images: self.data.fit.len(),
            start: self.start.clone(),
            checks: self.checks,
            candidates: self.candidates.clone(),
            chosen: self.chosen().1.clone(),
            best_of_arms: if self.arms.len() > 1 {
                self.arms
                    .iter()
                    .filter_map(|(arm, _)| best_of(*arm))
                    .collect()
            } else {
                Vec::new()
            },
            refit: None,
            reposed_copies: 0,
        }
    }

    pub fn checkpoint(&self) -> TrainingCheckpoint {
        TrainingCheckpoint {
            format: TRAINING_FORMAT.into(),
            version: TRAINING_VERSION,
            settings: self.settings.clone(),
            seed: self.seed,
            checks: self.checks,
            start: self.start.clone(),
            held_out: self.held_out.clone(),
            arms: self
                .arms
                .iter()
                .map(|(arm, e)| (*arm, e.checkpoint()))
                .collect(),
            candidates: self.candidates.clone(),
            frontier: self.frontier.clone(),
        }
    }

    /// The arms, each with its evolution.
    pub fn arms(&self) -> impl Iterator<Item = (Arm, &Evolution<'s>)> {
        self.arms.iter().map(|(arm, e)| (*arm, e))
    }
    /// The evolution of the arm the chosen detector came from.
    pub fn chosen_arm(&self) -> &Evolution<'s> {
        let arm = self.chosen().1.arm;
        self.arms
            .iter()
            .find(|(a, _)| *a == arm)
            .map(|(_, e)| e)
            .expect("the chosen candidate's arm exists")
    }
    pub fn generation(&self) -> u64 {
        self.arms[0].1.generation()
    }
    pub fn evaluations(&self) -> u64 {
        self.arms.iter().map(|(_, e)| e.evaluations()).sum()
    }
    pub fn spared(&self) -> Spared {
        self.arms.iter().fold(Spared::default(), |s, (_, e)| {
            let t = e.spared();
            Spared {
                identical: s.identical + t.identical,
                rejected: s.rejected + t.rejected,
                rejected_offspring: s.rejected_offspring + t.rejected_offspring,
            }
        })
    }
    pub fn elapsed_secs(&self) -> f64 {
        self.arms.iter().map(|(_, e)| e.elapsed_secs()).sum()
    }
    /// The chosen arm's generation records.
    pub fn history(&self) -> &[GenerationRecord] {
        self.chosen_arm().history()
    }
    pub fn settings(&self) -> &Settings {
        &self.settings
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
}
