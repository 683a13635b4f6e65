//! Evolving a detector from labelled images: what `evovis evolve` and the Python package's
//! `evovis.evolve` both do, in one place, so that the same images, settings and seed give the
//! same detector whoever calls.
//!
//! A quarter of the training images are held out to choose the detector with; evolution fits the
//! rest, as they are and (a second arm) with relit copies; island 0 starts from the best simple
//! baseline written as a genome; and if the holdout prefers that baseline to every evolved
//! program, the detector is the baseline refitted on every training image. Progress, Ctrl-C,
//! checkpoints and pictures are the caller's: it drives [`cgp::Training::run`] itself.

use anyhow::Context;
use cgp::{Checks, EvolvedDetector, Mutation, Sample, StopReason, Training, TrainingData};
use experiments::Split;

/// The point mutation's rate unless one is given: the chance that a gene is redrawn.
pub const DEFAULT_MUTATION_RATE: f64 = 0.05;

/// Every setting of a run, with the defaults `evovis evolve` and `evovis.evolve` share.
#[derive(Clone, Debug, PartialEq)]
pub struct EvolveSettings {
    /// Seed of every random choice of the run (relit copies included).
    pub seed: u64,
    /// Generation budget.
    pub generations: u64,
    /// Nodes per genome.
    pub nodes: usize,
    /// How far back a connection may reach.
    pub levels_back: usize,
    /// The functions a node may be (see [`cgp::FunctionSet`]).
    pub functions: cgp::FunctionSet,
    /// Independent (1+λ) lineages evolved side by side.
    pub islands: usize,
    /// Every this many generations the best island's parent replaces the worst island's.
    pub migration_interval: u64,
    /// Offspring per island per generation (λ).
    pub lambda: usize,
    pub mutation: Mutation,
    /// Stop once training MCC reaches this.
    pub target_fitness: f64,
    /// Stop after this many seconds of evolution.
    pub time_budget_secs: Option<f64>,
    /// Relit copies of every fitted image (photometric augmentation; 0 for none).
    pub augment: usize,
    /// Hold a quarter of the training images out to choose the detector on (otherwise the
    /// fittest program on all of them is the detector).
    pub holdout: bool,
    /// Reposed copies (turned, scaled, mirrored and shifted) of every held-out image
    /// scored with it, so that choosing sees views the training views' layout does not fit
    /// (see [`experiments::data::augment::reposed`]; 0 for the held-out images alone).
    pub holdout_variation: usize,
    pub checks: Checks,
    /// Island 0 starts from the best simple baseline (colour band or Otsu) as a genome.
    pub baseline_start: bool,
    /// Stop evaluating an offspring once it cannot beat its parent (exact; off for measuring).
    pub early_rejection: bool,
}

impl Default for EvolveSettings {
    fn default() -> Self {
        EvolveSettings {
            seed: 1,
            generations: 2000,
            nodes: 50,
            levels_back: 50,
            functions: cgp::FunctionSet::Classic,
            islands: 4,
            migration_interval: 200,
            lambda: 4,
            mutation: Mutation::Point {
                rate: DEFAULT_MUTATION_RATE,
            },
            target_fitness: 1.0,
            time_budget_secs: None,
            augment: 3,
            holdout: true,
            holdout_variation: 0,
            checks: Checks::default(),
            baseline_start: true,
            early_rejection: true,
        }
    }
}

impl EvolveSettings {
    /// The evolver's own settings (checked when a run starts).
    pub fn evolver(&self) -> cgp::Settings {
        cgp::Settings {
            shape: cgp::Shape {
                nodes: self.nodes,
                levels_back: self.levels_back,
                functions: self.functions,
            },
            islands: self.islands,
            migration_interval: self.migration_interval,
            lambda: self.lambda,
            mutation: self.mutation,
            generations: self.generations,
            target_fitness: self.target_fitness,
            time_budget_secs: self.time_budget_secs,
            early_rejection: self.early_rejection,
            patience: None,
        }
    }
}

/// A training split as evolution uses it: the images it fits, their relit copies, and those
/// held out to choose on.
pub struct TrainingImages {
    /// Every training image (baselines are refitted on them, training scores are theirs).
    pub train: Vec<Sample>,
    /// Indices of the held-out images in the split.
    pub held_out: Vec<usize>,
    pub fit: Vec<Sample>,
    pub relit: Option<Vec<Sample>>,
    /// The held-out images, followed by their reposed copies.
    pub holdout: Vec<Sample>,
    /// Reposed copies of each held-out image in `holdout`.
    pub reposed_copies: usize,
}

impl TrainingImages {
    /// Splits `train` as `settings` say (the holdout, then `augment` relit copies of the rest
    /// drawn from the run's seed).
    pub fn new(train: &Split, settings: &EvolveSettings) -> anyhow::Result<TrainingImages> {
        anyhow::ensure!(!train.is_empty(), "no training images");
        let all = train.samples()?;
        let held_out = if settings.holdout {
            cgp::select::held_out(all.len())
        } else {
            Vec::new()
        };
        let fit_split = train.without(&held_out)?;
        let fit = fit_split.samples()?;
        let held = train.only(&held_out)?;
        let mut holdout = held.samples().context("a held-out image")?;
        let reposed_copies = if held.is_empty() {
            0
        } else {
            settings.holdout_variation
        };
        if reposed_copies > 0 {
            let copies = experiments::data::augment::reposed(&held, reposed_copies, settings.seed)?;
            holdout.extend(copies.samples().context("a reposed held-out image")?);
        }
        let relit = match settings.augment {
            0 => None,
            copies => Some(
                experiments::data::augment::relit(&fit_split, copies, settings.seed)?.samples()?,
            ),
        };
        Ok(TrainingImages {
            train: all,
            held_out,
            fit,
            relit,
            holdout,
            reposed_copies,
        })
    }

    /// What [`Training`] evolves on.
    pub fn data(&self) -> TrainingData<'_> {
        TrainingData {
            fit: &self.fit,
            relit: self.relit.as_deref(),
            holdout: &self.holdout,
        }
    }

    /// A new run, island 0 started from the best baseline unless the settings say not.
    pub fn start(&self, settings: &EvolveSettings) -> anyhow::Result<Training<'_>> {
        let evolver = settings.evolver();
        evolver.validate()?;
        let start = if settings.baseline_start {
            let base = Training::first_genome(&evolver, settings.seed);
            detectors::baseline::best_start(&self.fit, &base, evolver.shape)?
                .map(|s| (format!("{} (fit MCC {:.3})", s.name, s.train_mcc), s.genome))
        } else {
            None
        };
        Ok(Training::new(
            self.data(),
            evolver,
            settings.seed,
            start,
            self.held_out.clone(),
            settings.checks,
        )?)
    }

    /// The detector a run (stopped for `stop`) chose, scored on every training image and on
    /// `test` (if any), with how it was chosen.
    pub fn detector(
        &self,
        training: &Training,
        stop: StopReason,
        test: &[Sample],
    ) -> anyhow::Result<EvolvedDetector> {
        let (chosen, _) = training.chosen();
        let mut selection = training.selection();
        selection.reposed_copies = self.reposed_copies;
        // The holdout chose the baseline over every evolved program: the detector is that
        // baseline fitted on every training image, as a user fitting a threshold would.
        let refitted = if selection.chose_start() {
            let base = Training::first_genome(training.settings(), training.seed());
            detectors::baseline::best_start(&self.train, &base, training.settings().shape)?.map(
                |s| {
                    selection.refit = Some(format!(
                        "{} (MCC {:.3} on all {} training images)",
                        s.name,
                        s.train_mcc,
                        self.train.len()
                    ));
                    s.genome
                },
            )
        } else {
            None
        };
        let genome = refitted.unwrap_or_else(|| chosen.clone());
        let train_scores = cgp::evaluate(&genome, &self.train).scores();
        let test_scores = (!test.is_empty()).then(|| cgp::evaluate(&genome, test).scores());
        let detector = EvolvedDetector::new(
            genome,
            training.seed(),
            training.settings().clone(),
            training.generation(),
            stop,
            train_scores,
            test_scores,
            training.history().to_vec(),
        );
        Ok(EvolvedDetector {
            evolution_secs: training.elapsed_secs(),
            selection: Some(selection),
            ..detector
        })
    }
}

/// Where a run stands, for a progress line: each arm's fitness and the chosen candidate's
/// score (`fit MCC 0.9812 (Plain) 0.9790 (Relit)  chosen: holdout 0.9850`).
pub fn progress(training: &Training) -> String {
    let (_, chosen) = training.chosen();
    format!(
        "fit MCC {}  chosen: {}",
        training
            .arms()
            .map(|(arm, e)| format!("{:.4} ({arm:?})", e.fitness()))
            .collect::<Vec<_>>()
            .join(" "),
        match chosen.holdout_mcc {
            Some(h) => format!("holdout {h:.4}"),
            None => format!("fit {:.4}", chosen.fit_mcc),
        },
    )
}
