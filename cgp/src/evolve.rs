//! The (1+λ) evolution strategy with neutral drift, and its checkpoints.
//!
//! Several islands may evolve side by side, each its own (1+λ) lineage; every
//! `migration_interval` generations the best island's parent replaces the worst one's, so a
//! lineage stuck on a poor local optimum is restarted from the best found so far. A single run of
//! (1+λ) with one parent is prone to such optima; islands make results steadier across seeds.
//!
//! Each generation draws λ mutants of each parent (sequentially, from one seeded ChaCha stream),
//! evaluates them over (offspring, image) pairs, and lets the best replace the parent
//! if it is at least as fit. Fitness is the MCC over the summed pixel counts of all training
//! images. Counts are integers, so the result does not depend on how rayon splits the work: the
//! same seed gives the same run on any number of threads.
//!
//! Speed comes from not computing what is known: a mutant whose active graph equals the parent's
//! is not evaluated at all, a mutant's step whose function, parameters and sources equal the
//! parent's step takes the parent's image (see [`crate::program`]), and a mutant stops being
//! evaluated once it cannot reach its parent's fitness (early rejection: an offspring only
//! replaces a parent it equals or beats, so one that cannot is no loss). Evaluation runs in
//! rounds of a fixed number of (offspring, image) pairs, in parallel within a round.

use crate::genome::Genome;
pub use crate::metrics::best_reachable;
use crate::metrics::Confusion;
pub use crate::program::evaluate;
use crate::program::{NodeImages, Program};
use crate::sample::Sample;
pub use crate::settings::{Mutation, Settings, SettingsError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

mod checkpoint;
pub use checkpoint::Checkpoint;

/// What one generation left behind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    pub generation: u64,
    /// The parent's fitness after selection.
    pub fitness: f64,
    /// The best offspring's fitness this generation, among those evaluated to the end (`None`
    /// when early rejection stopped every one: each is then known only to be below its parent).
    pub best_offspring: Option<f64>,
    /// Pixel steps in the parent's active graph.
    pub active_steps: usize,
    /// Individual×image evaluations so far (skipped identical offspring are not counted).
    pub evaluations: u64,
}

/// Individual×image evaluations a run did not have to do, by why.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Spared {
    /// Offspring whose program equals their parent's: they have its fitness.
    pub identical: u64,
    /// Images left unevaluated by early rejection.
    pub rejected: u64,
    /// Offspring rejected early (each counted once).
    pub rejected_offspring: u64,
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    TargetReached,
    Generations,
    TimeBudget,
    /// No island's parent became fitter for [`Settings::patience`] generations.
    Stalled,
    Interrupted,
}

/// One (1+λ) lineage: a parent with its fitness and the images its nodes compute.
#[derive(Clone)]
struct Lineage {
    parent: Genome,
    program: Program,
    confusion: Confusion,
    /// The order its offspring evaluate the samples in (see [`worst_first`]).
    order: Vec<usize>,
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
        let per_image: Vec<Confusion> = evaluated.iter().map(|(c, _)| *c).collect();
        let images = evaluated.into_iter().map(|(_, i)| i).collect();
        Lineage {
            parent,
            program,
            confusion: per_image.iter().copied().sum(),
            order: worst_first(&per_image),
            images,
        }
    }

    fn fitness(&self) -> f64 {
        self.confusion.mcc()
    }
}

/// The order a parent's offspring evaluate images in: the parent's worst first (most wrong
/// pixels), since an offspring tends to fail where its parent does, and early rejection needs
/// errors early. Ties keep the samples' order, so the order is a function of the parent; it
/// is computed when a parent takes its place, not every generation.
fn worst_first(per_image: &[Confusion]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..per_image.len()).collect();
    order.sort_by_key(|&j| std::cmp::Reverse(per_image[j].fp + per_image[j].fn_));
    order
}

/// How far below the parent's fitness the bound must fall before an offspring is rejected:
/// far more than the rounding of an MCC, far less than one pixel's difference in it.
const REJECTION_MARGIN: f64 = 1e-12;

/// Offspring×image evaluations per round of an early-rejecting generation: enough parallel
/// work per round for a few cores. A constant, so rejections do not depend on the thread count.
const TASKS_PER_ROUND: usize = 4;

/// One generation's offspring as evaluated, by offspring index.
struct Evaluated {
    /// Pixel counts over all images (an identical offspring has its parent's); `None` for an
    /// offspring rejected early.
    confusion: Vec<Option<Confusion>>,
    /// Counts and node images per sample, for offspring that were evaluated.
    per_image: Vec<Vec<Option<Confusion>>>,
    images: Vec<Vec<Option<NodeImages>>>,
}

/// Whether `genome` may start a run of `settings`: valid genes, and the run's shape.
fn fits(genome: &Genome, settings: &Settings) -> Result<(), SettingsError> {
    genome.validate()?;
    if genome.nodes.len() != settings.shape.nodes {
        return Err(SettingsError::ShapeMismatch {
            expected: settings.shape.nodes,
            found: genome.nodes.len(),
        });
    }
    Ok(())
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
    spared: Spared,
    elapsed_secs: f64,
    history: Vec<GenerationRecord>,
    /// The generation at which an island's parent last became fitter (0: the start).
    improved_at: u64,
}

impl<'s> Evolution<'s> {
    /// Starts a run from random genomes (one per island) drawn from `seed`.
    pub fn new(
        samples: &'s [Sample],
        settings: Settings,
        seed: u64,
    ) -> Result<Self, SettingsError> {
        Self::with_starts(samples, settings, seed, Vec::new())
    }

    /// Starts a run as [`Evolution::new`] does, except that island `i` starts from `starts[i]`
    /// (a baseline written as a genome, say) for as many islands as `starts` has genomes. The
    /// random genomes are drawn for every island all the same, so the other islands start as
    /// they would in `new`.
    pub fn with_starts(
        samples: &'s [Sample],
        settings: Settings,
        seed: u64,
        starts: Vec<Genome>,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut parents: Vec<Genome> = (0..settings.islands)
            .map(|_| Genome::random(settings.shape, &mut rng))
            .collect();
        for (parent, start) in parents.iter_mut().zip(starts) {
            fits(&start, &settings)?;
            *parent = start;
        }
        Self::start(samples, settings, seed, rng, parents)
    }

    /// Starts a run with island `i` from `parents[i]` (one genome per island): a retraining
    /// that goes on from its detector on every island (`vec![parent; islands]`), or on some
    /// and restarts the others from elsewhere.
    pub fn from_parents(
        samples: &'s [Sample],
        settings: Settings,
        seed: u64,
        parents: Vec<Genome>,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        if parents.len() != settings.islands {
            return Err(SettingsError::Invalid {
                field: "parents",
                value: parents.len().to_string(),
                why: "a run starts one parent per island",
            });
        }
        for parent in &parents {
            fits(parent, &settings)?;
        }
        Self::start(
            samples,
            settings,
            seed,
            ChaCha8Rng::seed_from_u64(seed),
            parents,
        )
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
            spared: Spared::default(),
            islands,
            settings,
            elapsed_secs: 0.0,
            history: Vec::new(),
            improved_at: 0,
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
        let lambda = self.settings.lambda;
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

        let mut evaluated = self.evaluate_offspring(&programs, &reuse, &identical);
        let fitness: Vec<Option<f64>> = evaluated
            .confusion
            .iter()
            .map(|c| c.map(|c| c.mcc()))
            .collect();
        let best_offspring = fitness.iter().flatten().copied().reduce(f64::max);

        let mut offspring: Vec<Option<Genome>> = offspring.into_iter().map(Some).collect();
        let mut programs: Vec<Option<Program>> = programs.into_iter().map(Some).collect();
        let mut improved = false;
        for (i, island) in self.islands.iter_mut().enumerate() {
            let range = i * lambda..(i + 1) * lambda;
            // An offspring rejected early has no fitness: it is known to be below its parent.
            let fit = |o: usize| fitness[o].unwrap_or(f64::NEG_INFINITY);
            let best = range
                .clone()
                .fold(range.start, |b, o| if fit(o) > fit(b) { o } else { b });
            // Neutral drift: an offspring as fit as the parent replaces it.
            if let Some(f) = fitness[best].filter(|&f| f >= island.fitness()) {
                improved |= f > island.fitness();
                if !identical[best] {
                    let whole = "a winner was evaluated on every image";
                    island.images = evaluated.images[best]
                        .iter_mut()
                        .map(|i| i.take().expect(whole))
                        .collect();
                    let per_image: Vec<Confusion> = evaluated.per_image[best]
                        .iter()
                        .map(|c| c.expect(whole))
                        .collect();
                    island.order = worst_first(&per_image);
                }
                island.confusion = evaluated.confusion[best].expect("checked");
                island.program = programs[best].take().expect("one winner per island");
                island.parent = offspring[best].take().expect("one winner per island");
            }
        }
        self.generation += 1;
        if improved {
            self.improved_at = self.generation;
        }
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

    /// Evaluates the offspring that differ from their parents, image by image in rounds, each
    /// in its parent's evaluation order. After every round an offspring whose best reachable
    /// MCC has fallen below its parent's fitness is dropped (with early rejection on); it could
    /// not have replaced the parent, so the run is the same as with every image evaluated.
    /// Rounds have a fixed size, so what is evaluated does not depend on the thread count.
    fn evaluate_offspring(
        &mut self,
        programs: &[Program],
        reuse: &[Vec<bool>],
        identical: &[bool],
    ) -> Evaluated {
        let (lambda, n) = (self.settings.lambda, self.samples.len());
        let count = programs.len();
        let mut out = Evaluated {
            confusion: (0..count)
                .map(|o| {
                    Some(if identical[o] {
                        self.islands[o / lambda].confusion
                    } else {
                        Confusion::default()
                    })
                })
                .collect(),
            per_image: vec![vec![None; n]; count],
            images: (0..count).map(|_| vec![None; n]).collect(),
        };
        let mut live: Vec<usize> = (0..count).filter(|&o| !identical[o]).collect();
        self.spared.identical += ((count - live.len()) * n) as u64;
        let per_round = if self.settings.early_rejection {
            TASKS_PER_ROUND.div_ceil(live.len().max(1)).max(1)
        } else {
            n
        };
        let (samples, islands) = (self.samples, &self.islands);
        let mut done = 0;
        while done < n && !live.is_empty() {
            let round = done..(done + per_round).min(n);
            let tasks: Vec<(usize, usize)> = live
                .iter()
                .flat_map(|&o| {
                    round
                        .clone()
                        .map(move |k| (o, islands[o / lambda].order[k]))
                })
                .collect();
            let results: Vec<(Confusion, NodeImages)> = tasks
                .par_iter()
                .map(|&(o, j)| {
                    let sample = &samples[j];
                    let images = programs[o].run(
                        &sample.inputs,
                        Some((&reuse[o], &islands[o / lambda].images[j])),
                    );
                    let confusion =
                        sample.confusion(programs[o].output_image(&sample.inputs, &images));
                    (confusion, images)
                })
                .collect();
            self.evaluations += tasks.len() as u64;
            for (&(o, j), (confusion, images)) in tasks.iter().zip(results) {
                let total = out.confusion[o]
                    .as_mut()
                    .expect("live offspring have counts");
                *total = *total + confusion;
                out.per_image[o][j] = Some(confusion);
                out.images[o][j] = Some(images);
            }
            done = round.end;
            if self.settings.early_rejection && done < n {
                live.retain(|&o| {
                    let parent = &islands[o / lambda];
                    let so_far = out.confusion[o].expect("live offspring have counts");
                    let hopeless = best_reachable(so_far, parent.confusion)
                        < parent.fitness() - REJECTION_MARGIN;
                    if hopeless {
                        out.confusion[o] = None;
                        out.images[o].clear();
                        self.spared.rejected += (n - done) as u64;
                        self.spared.rejected_offspring += 1;
                    }
                    !hopeless
                });
            }
        }
        out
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
        } else if self.stalled() {
            Some(StopReason::Stalled)
        } else {
            None
        }
    }

    /// Whether no island's parent has become fitter for [`Settings::patience`] generations.
    pub fn stalled(&self) -> bool {
        self.settings
            .patience
            .is_some_and(|n| self.generation - self.improved_at >= n)
    }

    /// The fittest parent over all islands.
    pub fn best(&self) -> &Genome {
        &self.islands[self.best_island()].parent
    }
    pub fn best_program(&self) -> &Program {
        &self.islands[self.best_island()].program
    }
    /// Every island's parent with its training MCC, island by island.
    pub fn parents(&self) -> impl Iterator<Item = (&Genome, f64)> {
        self.islands.iter().map(|l| (&l.parent, l.fitness()))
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
    /// Evaluations the run did not do: identical offspring, and images early rejection spared.
    pub fn spared(&self) -> Spared {
        self.spared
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
