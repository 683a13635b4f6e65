//! The (1+λ) evolution strategy with neutral drift, and its checkpoints.
//!
//! Several islands may evolve side by side, each its own (1+λ) lineage; every
//! `migration_interval` generations the best island's parent replaces the worst one's, so a
//! lineage stuck on a poor local optimum is restarted from the best found so far. A single run of
//! (1+λ) with one parent is prone to such optima; islands make results steadier across seeds.
//!
//! Each generation draws λ mutants of each parent (sequentially, from one seeded ChaCha stream),
//! evaluates them in parallel over (offspring, image) pairs, and lets the best replace the parent
//! if it is at least as fit. Fitness is the MCC over the summed pixel counts of all training
//! images. Counts are integers, so the result does not depend on how rayon splits the work: the
//! same seed gives the same run on any number of threads.
//!
//! Speed comes from not computing what is known: a mutant whose active graph equals the parent's
//! is not evaluated at all, and a mutant's step whose function, parameters and sources equal the
//! parent's step takes the parent's image (see [`crate::program`]).

use crate::genome::{Genome, Shape};
use crate::metrics::Confusion;
use crate::program::{NodeImages, Program};
use crate::sample::Sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of one evolution run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    #[serde(flatten)]
    pub shape: Shape,
    /// Independent (1+λ) lineages evolved side by side.
    pub islands: usize,
    /// Every this many generations the best island's parent replaces the worst island's.
    pub migration_interval: u64,
    /// Offspring per island per generation.
    pub lambda: usize,
    /// How offspring are made from a parent.
    pub mutation: Mutation,
    /// Stop after this many generations in all (a resumed run counts the earlier ones).
    pub generations: u64,
    /// Stop once the parent's fitness reaches this.
    pub target_fitness: f64,
    /// Stop after this much evolution time in all, in seconds (not reproducible: a run stopped
    /// by time records the generation it reached).
    pub time_budget_secs: Option<f64>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            shape: Shape::default(),
            islands: 4,
            migration_interval: 200,
            lambda: 4,
            mutation: Mutation::Point { rate: 0.05 },
            generations: 2000,
            target_fitness: 1.0,
            time_budget_secs: None,
        }
    }
}

/// Settings or data that cannot start a run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SettingsError {
    #[error("no training images")]
    NoSamples,
    #[error("`{field}` is {value}: {why}")]
    Invalid {
        field: &'static str,
        value: String,
        why: &'static str,
    },
    #[error("the starting genome has {found} nodes but the settings say {expected}")]
    ShapeMismatch { expected: usize, found: usize },
    #[error("the starting genome: {0}")]
    Genome(#[from] crate::genome::GeneError),
    #[error("checkpoint format `{0}` version {1} is not one this evolver reads")]
    Checkpoint(String, u32),
}

impl Settings {
    pub fn validate(&self) -> Result<(), SettingsError> {
        let invalid = |field, value: String, why| Err(SettingsError::Invalid { field, value, why });
        if self.shape.nodes == 0 {
            return invalid(
                "nodes",
                self.shape.nodes.to_string(),
                "a genome needs at least one node",
            );
        }
        if self.shape.levels_back == 0 {
            return invalid(
                "levels_back",
                "0".into(),
                "a node must be able to read something before it",
            );
        }
        if self.islands == 0 {
            return invalid("islands", "0".into(), "a run needs at least one island");
        }
        if self.migration_interval == 0 {
            return invalid(
                "migration_interval",
                "0".into(),
                "it must be at least one generation",
            );
        }
        if self.lambda == 0 {
            return invalid(
                "lambda",
                "0".into(),
                "a generation needs at least one offspring",
            );
        }
        if let Mutation::Point { rate } = self.mutation {
            if !(rate > 0.0 && rate <= 1.0) {
                return invalid("mutation_rate", rate.to_string(), "it must lie in (0, 1]");
            }
        }
        if self.target_fitness.is_nan() {
            return invalid("target_fitness", "NaN".into(), "it must be a number");
        }
        if let Some(t) = self.time_budget_secs {
            if !(t > 0.0) {
                return invalid("time_budget_secs", t.to_string(), "it must be positive");
            }
        }
        Ok(())
    }
}

/// How an offspring is made from its parent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mutation {
    /// Every gene is redrawn with probability `rate`.
    Point { rate: f64 },
    /// Genes are redrawn one at a time until one the output depends on has changed.
    SingleActive,
}

impl Mutation {
    /// An offspring of `parent`, drawn from `rng`.
    pub fn offspring(&self, parent: &Genome, shape: Shape, rng: &mut impl rand::Rng) -> Genome {
        match *self {
            Mutation::Point { rate } => parent.mutated(shape, rate, rng),
            // Single active mutation (Goldman & Punch 2013): every offspring computes something
            // new. The check is on the compiled program, not the genes: two pointer functions,
            // or two connections, can resolve to the same input.
            Mutation::SingleActive => {
                let active = parent.active();
                let program = Program::compile(parent);
                parent.mutated_until(shape, rng, |child, i| {
                    active[i] && Program::compile(child) != program
                })
            }
        }
    }
}

/// What one generation left behind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    pub generation: u64,
    /// The parent's fitness after selection.
    pub fitness: f64,
    /// The best offspring's fitness this generation.
    pub best_offspring: f64,
    /// Pixel steps in the parent's active graph.
    pub active_steps: usize,
    /// Individual×image evaluations so far (skipped identical offspring are not counted).
    pub evaluations: u64,
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    TargetReached,
    Generations,
    TimeBudget,
    Interrupted,
}

/// Everything needed to continue a run exactly where it stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub format: String,
    pub version: u32,
    pub settings: Settings,
    pub seed: u64,
    pub generation: u64,
    /// One parent per island.
    pub parents: Vec<Genome>,
    pub fitness: f64,
    /// Position in the seed's ChaCha8 stream, as a decimal string (it is a u128).
    pub rng_word_pos: String,
    pub evaluations: u64,
    pub elapsed_secs: f64,
    pub history: Vec<GenerationRecord>,
}

const CHECKPOINT_FORMAT: &str = "evovis-checkpoint";
const CHECKPOINT_VERSION: u32 = 1;

/// One (1+λ) lineage: a parent with its fitness and the images its nodes compute.
#[derive(Clone)]
struct Lineage {
    parent: Genome,
    program: Program,
    confusion: Confusion,
    /// The parent's node images, per sample: what offspring reuse.
    images: Vec<NodeImages>,
}

impl Lineage {
    fn new(parent: Genome, samples: &[Sample]) -> Lineage {
        let program = Program::compile(&parent);
        let evaluated: Vec<(Confusion, NodeImages)> = samples
            .par_iter()
            .map(|s| {
                let images = program.run(&s.inputs, None);
                (
                    s.confusion(program.output_image(&s.inputs, &images)),
                    images,
                )
            })
            .collect();
        let confusion = evaluated.iter().map(|(c, _)| *c).sum();
        let images = evaluated.into_iter().map(|(_, i)| i).collect();
        Lineage {
            parent,
            program,
            confusion,
            images,
        }
    }

    fn fitness(&self) -> f64 {
        self.confusion.mcc()
    }
}

/// A run of the (1+λ) strategy over a set of training samples: one lineage per island.
pub struct Evolution<'s> {
    samples: &'s [Sample],
    settings: Settings,
    seed: u64,
    rng: ChaCha8Rng,
    islands: Vec<Lineage>,
    generation: u64,
    evaluations: u64,
    elapsed_secs: f64,
    history: Vec<GenerationRecord>,
}

impl<'s> Evolution<'s> {
    /// Starts a run from random genomes (one per island) drawn from `seed`.
    pub fn new(
        samples: &'s [Sample],
        settings: Settings,
        seed: u64,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let parents = (0..settings.islands)
            .map(|_| Genome::random(settings.shape, &mut rng))
            .collect();
        Self::start(samples, settings, seed, rng, parents)
    }

    /// Starts a run from a given genome on every island (for retraining a detector on new data).
    pub fn from_parent(
        samples: &'s [Sample],
        settings: Settings,
        seed: u64,
        parent: Genome,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        parent.validate()?;
        if parent.nodes.len() != settings.shape.nodes {
            return Err(SettingsError::ShapeMismatch {
                expected: settings.shape.nodes,
                found: parent.nodes.len(),
            });
        }
        let parents = vec![parent; settings.islands];
        Self::start(
            samples,
            settings,
            seed,
            ChaCha8Rng::seed_from_u64(seed),
            parents,
        )
    }

    /// Continues a run from its checkpoint; the samples must be the ones it was trained on.
    pub fn resume(samples: &'s [Sample], checkpoint: Checkpoint) -> Result<Self, SettingsError> {
        if checkpoint.format != CHECKPOINT_FORMAT || checkpoint.version != CHECKPOINT_VERSION {
            return Err(SettingsError::Checkpoint(
                checkpoint.format,
                checkpoint.version,
            ));
        }
        let word_pos: u128 =
            checkpoint
                .rng_word_pos
                .parse()
                .map_err(|_| SettingsError::Invalid {
                    field: "rng_word_pos",
                    value: checkpoint.rng_word_pos.clone(),
                    why: "it must be a whole number",
                })?;
        let mut rng = ChaCha8Rng::seed_from_u64(checkpoint.seed);
        rng.set_word_pos(word_pos);
        checkpoint.settings.validate()?;
        if checkpoint.parents.len() != checkpoint.settings.islands {
            return Err(SettingsError::Invalid {
                field: "parents",
                value: checkpoint.parents.len().to_string(),
                why: "a checkpoint holds one parent per island",
            });
        }
        for parent in &checkpoint.parents {
            parent.validate()?;
        }
        let mut run = Self::start(
            samples,
            checkpoint.settings,
            checkpoint.seed,
            rng,
            checkpoint.parents,
        )?;
        run.generation = checkpoint.generation;
        run.evaluations = checkpoint.evaluations;
        run.elapsed_secs = checkpoint.elapsed_secs;
        run.history = checkpoint.history;
        Ok(run)
    }

    fn start(
        samples: &'s [Sample],
        settings: Settings,
        seed: u64,
        rng: ChaCha8Rng,
        parents: Vec<Genome>,
    ) -> Result<Self, SettingsError> {
        if samples.is_empty() {
            return Err(SettingsError::NoSamples);
        }
        // We parallelise over offspring and images ourselves; OpenCV's own pool would fight it.
        let _ = opencv::core::set_num_threads(0);
        let islands: Vec<Lineage> = parents
            .into_iter()
            .map(|p| Lineage::new(p, samples))
            .collect();
        Ok(Evolution {
            samples,
            seed,
            rng,
            generation: 0,
            evaluations: (samples.len() * islands.len()) as u64,
            islands,
            settings,
            elapsed_secs: 0.0,
            history: Vec::new(),
        })
    }

    /// The island holding the fittest parent (the first of equals).
    fn best_island(&self) -> usize {
        (0..self.islands.len()).fold(0, |b, i| {
            if self.islands[i].fitness() > self.islands[b].fitness() {
                i
            } else {
                b
            }
        })
    }

    /// One generation: mutate, evaluate, select on every island; then, every
    /// `migration_interval` generations, the best parent replaces the worst island's.
    pub fn step(&mut self) -> &GenerationRecord {
        let started = Instant::now();
        let (lambda, n) = (self.settings.lambda, self.samples.len());
        // Offspring are drawn island by island, in order, from the one stream.
        let offspring: Vec<Genome> = (0..self.islands.len() * lambda)
            .map(|o| {
                let parent = &self.islands[o / lambda].parent;
                self.settings
                    .mutation
                    .offspring(parent, self.settings.shape, &mut self.rng)
            })
            .collect();
        let programs: Vec<Program> = offspring.iter().map(Program::compile).collect();
        let reuse: Vec<Vec<bool>> = programs
            .iter()
            .enumerate()
            .map(|(o, p)| p.reuse_from(&self.islands[o / lambda].program))
            .collect();
        let identical: Vec<bool> = (0..programs.len())
            .map(|o| programs[o].same_as(&self.islands[o / lambda].program, &reuse[o]))
            .collect();

        let tasks: Vec<(usize, usize)> = (0..programs.len())
            .filter(|&o| !identical[o])
            .flat_map(|o| (0..n).map(move |j| (o, j)))
            .collect();
        let (samples, islands) = (self.samples, &self.islands);
        let mut results: Vec<Option<(Confusion, NodeImages)>> = tasks
            .par_iter()
            .map(|&(o, j)| {
                let sample = &samples[j];
                let images = programs[o].run(
                    &sample.inputs,
                    Some((&reuse[o], &islands[o / lambda].images[j])),
                );
                let confusion = sample.confusion(programs[o].output_image(&sample.inputs, &images));
                Some((confusion, images))
            })
            .collect();

        // Fitness per offspring; an identical one has its parent's.
        let mut confusions: Vec<Confusion> = (0..programs.len())
            .map(|o| {
                if identical[o] {
                    self.islands[o / lambda].confusion
                } else {
                    Confusion::default()
                }
            })
            .collect();
        for (&(o, _), result) in tasks.iter().zip(&results) {
            confusions[o] = confusions[o] + result.as_ref().expect("just computed").0;
        }
        let fitness: Vec<f64> = confusions.iter().map(Confusion::mcc).collect();
        let best_offspring = fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max);

        let mut offspring: Vec<Option<Genome>> = offspring.into_iter().map(Some).collect();
        let mut programs: Vec<Option<Program>> = programs.into_iter().map(Some).collect();
        for (i, island) in self.islands.iter_mut().enumerate() {
            let range = i * lambda..(i + 1) * lambda;
            let best = range.clone().fold(
                range.start,
                |b, o| if fitness[o] > fitness[b] { o } else { b },
            );
            // Neutral drift: an offspring as fit as the parent replaces it.
            if fitness[best] >= island.fitness() {
                if !identical[best] {
                    island.images = tasks
                        .iter()
                        .enumerate()
                        .filter(|(_, &(o, _))| o == best)
                        .map(|(t, _)| results[t].take().expect("each task is taken once").1)
                        .collect();
                }
                island.confusion = confusions[best];
                island.program = programs[best].take().expect("one winner per island");
                island.parent = offspring[best].take().expect("one winner per island");
            }
        }
        self.generation += 1;
        let interval = self.settings.migration_interval.max(1);
        if self.islands.len() > 1 && self.generation.is_multiple_of(interval) {
            let best = self.best_island();
            let worst = (0..self.islands.len()).fold(if best == 0 { 1 } else { 0 }, |w, i| {
                if i != best && self.islands[i].fitness() < self.islands[w].fitness() {
                    i
                } else {
                    w
                }
            });
            self.islands[worst] = self.islands[best].clone();
        }
        self.evaluations += tasks.len() as u64;
        self.elapsed_secs += started.elapsed().as_secs_f64();
        let best = &self.islands[self.best_island()];
        self.history.push(GenerationRecord {
            generation: self.generation,
            fitness: best.fitness(),
            best_offspring,
            active_steps: best.program.len(),
            evaluations: self.evaluations,
        });
        self.history.last().expect("just pushed")
    }

    /// Runs generations until a budget or the target stops it, or `keep_going` returns false
    /// (called after every generation; the CLI uses it for Ctrl-C and its progress bar).
    pub fn run(&mut self, mut keep_going: impl FnMut(&Evolution) -> bool) -> StopReason {
        loop {
            if let Some(reason) = self.finished() {
                return reason;
            }
            self.step();
            if !keep_going(self) {
                return self.finished().unwrap_or(StopReason::Interrupted);
            }
        }
    }

    /// Why the run is over, if it is.
    pub fn finished(&self) -> Option<StopReason> {
        if self.fitness() >= self.settings.target_fitness {
            Some(StopReason::TargetReached)
        } else if self.generation >= self.settings.generations {
            Some(StopReason::Generations)
        } else if self
            .settings
            .time_budget_secs
            .is_some_and(|t| self.elapsed_secs >= t)
        {
            Some(StopReason::TimeBudget)
        } else {
            None
        }
    }

    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            settings: self.settings.clone(),
            seed: self.seed,
            generation: self.generation,
            parents: self.islands.iter().map(|l| l.parent.clone()).collect(),
            fitness: self.fitness(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            evaluations: self.evaluations,
            elapsed_secs: self.elapsed_secs,
            history: self.history.clone(),
        }
    }

    /// The fittest parent over all islands.
    pub fn best(&self) -> &Genome {
        &self.islands[self.best_island()].parent
    }
    pub fn best_program(&self) -> &Program {
        &self.islands[self.best_island()].program
    }
    /// The best parent's training MCC.
    pub fn fitness(&self) -> f64 {
        self.islands[self.best_island()].fitness()
    }
    /// The best genome's pixel counts over all training images.
    pub fn confusion(&self) -> Confusion {
        self.islands[self.best_island()].confusion
    }
    pub fn generation(&self) -> u64 {
        self.generation
    }
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }
    pub fn elapsed_secs(&self) -> f64 {
        self.elapsed_secs
    }
    pub fn history(&self) -> &[GenerationRecord] {
        &self.history
    }
    pub fn settings(&self) -> &Settings {
        &self.settings
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

/// Confusion count of a genome over a set of samples (for reporting train and test scores).
pub fn evaluate(genome: &Genome, samples: &[Sample]) -> Confusion {
    let program = Program::compile(genome);
    samples
        .par_iter()
        .map(|s| {
            let images = program.run(&s.inputs, None);
            s.confusion(program.output_image(&s.inputs, &images))
        })
        .sum()
}
