//! `evovis evolve`: evolve a detector with a progress bar, checkpoints and a clean Ctrl-C.

use anyhow::{bail, Context};
use cgp::{Checkpoint, Evolution, EvolvedDetector, Sample, Settings, Shape};
use detectors::chart::curve_chart;
use detectors::picture::{contact_sheet, Tile};
use experiments::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use orchestrator::files::{write_atomic, write_png};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// `--mutation`: which of the evolver's operators (its rate is a flag of its own).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MutationArg {
    Point,
    SingleActive,
}

#[derive(clap::Args)]
pub struct EvolveArgs {
    /// Dataset folder (train/ and test/, each images/ and masks/). Omit it with --synthetic.
    #[arg(required_unless_present = "synthetic")]
    dataset: Option<PathBuf>,
    /// Evolve on a generated tabletop dataset instead of a folder (see `evovis generate`).
    #[arg(long, conflicts_with = "dataset")]
    synthetic: bool,
    /// Seed of the generated dataset (with --synthetic).
    #[arg(long, default_value_t = 0)]
    data_seed: u64,
    /// Folder for detector.json, checkpoint.json, contact_sheet.png and fitness.png.
    #[arg(long, default_value = "runs/evolve")]
    out: PathBuf,
    /// Seed of every random choice of the run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Generation budget (in all, when resuming).
    #[arg(long, default_value_t = 2000)]
    generations: u64,
    /// Nodes per genome.
    #[arg(long, default_value_t = 50)]
    nodes: usize,
    /// How far back a connection may reach.
    #[arg(long, default_value_t = 50)]
    levels_back: usize,
    /// Independent (1+λ) lineages evolved side by side (islands).
    #[arg(long, default_value_t = 4)]
    islands: usize,
    /// Every this many generations the best island's parent replaces the worst island's.
    #[arg(long, default_value_t = 200)]
    migration_interval: u64,
    /// Offspring per island per generation.
    #[arg(long, default_value_t = 4)]
    lambda: usize,
    /// How offspring are made: `point` (every gene redrawn with --mutation-rate) or
    /// `single-active` (genes redrawn one at a time until one the output depends on changes).
    #[arg(long, value_enum, default_value_t = MutationArg::Point)]
    mutation: MutationArg,
    /// Probability that a gene is redrawn in an offspring (with --mutation point).
    #[arg(long, default_value_t = 0.05)]
    mutation_rate: f64,
    /// Stop once training MCC reaches this.
    #[arg(long, default_value_t = 1.0)]
    target_fitness: f64,
    /// Stop after this many seconds of evolution.
    #[arg(long)]
    time_budget: Option<f64>,
    /// Write checkpoint.json every this many generations (and always at the end).
    #[arg(long, default_value_t = 25)]
    checkpoint_every: u64,
    /// Relit copies of every training image to add (photometric augmentation; 0 for none).
    #[arg(long, default_value_t = 3)]
    augment: usize,
    /// Continue from OUT/checkpoint.json; --generations may raise the budget.
    #[arg(long)]
    resume: bool,
}

pub fn run(args: EvolveArgs) -> anyhow::Result<()> {
    let dataset = match (&args.dataset, args.synthetic) {
        (Some(dir), false) => Dataset::load(dir)?,
        (None, true) => experiments::synthetic::dataset(Default::default(), args.data_seed)?,
        _ => bail!("give a dataset folder or --synthetic"),
    };
    for w in &dataset.warnings {
        eprintln!("warning: {w}");
    }
    let train = dataset.train.samples()?;
    // Evolution sees the training images plus their relit copies; scores are reported on the
    // training images as they are.
    let relit = experiments::augment::relit(&dataset.train, args.augment, args.seed)?;
    let fit = if args.augment == 0 {
        Vec::new()
    } else {
        relit.samples()?
    };
    let fit: &[Sample] = if args.augment == 0 { &train } else { &fit };
    let test = dataset.test.samples()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let checkpoint_path = args.out.join("checkpoint.json");

    let mut evolution = if args.resume {
        let text = std::fs::read_to_string(&checkpoint_path).with_context(|| {
            format!(
                "{}: cannot read the checkpoint to resume",
                checkpoint_path.display()
            )
        })?;
        let mut checkpoint: Checkpoint = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a checkpoint", checkpoint_path.display()))?;
        checkpoint.settings.generations = checkpoint.settings.generations.max(args.generations);
        eprintln!(
            "resuming at generation {} (seed {})",
            checkpoint.generation, checkpoint.seed
        );
        Evolution::resume(fit, checkpoint).with_context(|| checkpoint_path.display().to_string())?
    } else {
        let settings = Settings {
            shape: Shape {
                nodes: args.nodes,
                levels_back: args.levels_back,
            },
            islands: args.islands,
            migration_interval: args.migration_interval,
            lambda: args.lambda,
            mutation: match args.mutation {
                MutationArg::SingleActive => cgp::Mutation::SingleActive,
                MutationArg::Point => cgp::Mutation::Point {
                    rate: args.mutation_rate,
                },
            },
            generations: args.generations,
            target_fitness: args.target_fitness,
            time_budget_secs: args.time_budget,
        };
        Evolution::new(fit, settings, args.seed)?
    };

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
            .context("cannot install the Ctrl-C handler")?;
    }
    let bar = ProgressBar::new(evolution.settings().generations);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] gen {pos}/{len} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_position(evolution.generation());
    let started = std::time::Instant::now();
    let start_evaluations = evolution.evaluations();
    let mut checkpoint_error = None;
    // Test MCC whenever the parent improves: for the fitness chart only, never for selection.
    let mut test_curve: Vec<(f64, f64)> = Vec::new();
    let mut last_fitness = f64::NAN;
    let stop = evolution.run(|e| {
        if !test.is_empty() && e.fitness() != last_fitness {
            last_fitness = e.fitness();
            test_curve.push((e.generation() as f64, cgp::evaluate(e.best(), &test).mcc()));
        }
        let rate = (e.evaluations() - start_evaluations) as f64
            / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_position(e.generation());
        bar.set_message(format!(
            "best MCC {:.4}  {:.0} evals/s  {} active",
            e.fitness(),
            rate,
            e.best_program().len()
        ));
        if e.generation() % args.checkpoint_every.max(1) == 0 {
            if let Err(err) = save_checkpoint(&checkpoint_path, &e.checkpoint()) {
                checkpoint_error = Some(err);
                return false;
            }
        }
        !interrupted.load(Ordering::SeqCst)
    });
    bar.finish_and_clear();
    if let Some(err) = checkpoint_error {
        return Err(err);
    }
    let wall = started.elapsed().as_secs_f64();
    save_checkpoint(&checkpoint_path, &evolution.checkpoint())?;

    let train_scores = cgp::evaluate(evolution.best(), &train).scores();
    let test_confusion = (!test.is_empty()).then(|| cgp::evaluate(evolution.best(), &test));
    let detector = EvolvedDetector::new(
        evolution.best().clone(),
        evolution.seed(),
        evolution.settings().clone(),
        evolution.generation(),
        stop,
        train_scores,
        test_confusion.map(|c| c.scores()),
        evolution.history().to_vec(),
    );
    let detector = EvolvedDetector {
        evolution_secs: evolution.elapsed_secs(),
        ..detector
    };
    write_atomic(
        &args.out.join("detector.json"),
        detector.to_json().as_bytes(),
    )?;
    let (sheet_split, sheet_samples, sheet_name) = if test.is_empty() {
        (&dataset.train, &train, "train")
    } else {
        (&dataset.test, &test, "test")
    };
    if let Some(last) = test_curve.last().copied() {
        test_curve.push((evolution.generation() as f64, last.1));
    }
    write_pictures(
        &args.out,
        &dataset.name,
        sheet_name,
        sheet_split,
        sheet_samples,
        &evolution,
        &test_curve,
    )?;

    println!(
        "dataset {} ({} train, {} test images), seed {}",
        dataset.name,
        train.len(),
        test.len(),
        evolution.seed()
    );
    println!(
        "stopped: {:?} after {} generations, {} evaluations in {:.1} s ({:.0} evaluations/s), {} active steps",
        stop,
        evolution.generation(),
        evolution.evaluations(),
        wall,
        (evolution.evaluations() - start_evaluations) as f64 / wall.max(1e-9),
        evolution.best_program().len()
    );
    println!("train  {train_scores}");
    match test_confusion {
        Some(c) => println!("test   {}", c.scores()),
        None => println!("test   (no test split)"),
    }
    println!(
        "wrote {}/detector.json, checkpoint.json, contact_sheet.png, fitness.png",
        args.out.display()
    );
    Ok(())
}

fn save_checkpoint(path: &Path, checkpoint: &Checkpoint) -> anyhow::Result<()> {
    write_atomic(
        path,
        serde_json::to_string(checkpoint)
            .expect("a checkpoint serialises")
            .as_bytes(),
    )
}

fn write_pictures(
    out: &Path,
    dataset: &str,
    split_name: &str,
    split: &experiments::Split,
    samples: &[Sample],
    evolution: &Evolution,
    test_curve: &[(f64, f64)],
) -> anyhow::Result<()> {
    let program = evolution.best_program();
    let masks: Vec<_> = samples.iter().map(|s| program.mask(&s.inputs)).collect();
    let tiles: Vec<Tile> = split
        .images
        .iter()
        .zip(samples)
        .zip(&masks)
        .map(|((li, s), m)| Tile {
            name: &li.name,
            image: &li.image,
            predicted: m,
            truth: s.truth.mat(),
            confusion: s.confusion_of_mask(m),
        })
        .collect();
    let total: cgp::Confusion = tiles.iter().map(|t| t.confusion).sum();
    let title = format!(
        "{dataset} {split_name}: MCC {:.3} (seed {}, {} generations)",
        total.mcc(),
        evolution.seed(),
        evolution.generation()
    );
    write_png(
        &out.join("contact_sheet.png"),
        &contact_sheet(&title, &tiles, 3)?,
    )?;
    let fitness: Vec<(f64, f64)> = evolution
        .history()
        .iter()
        .map(|r| (r.generation as f64, r.fitness))
        .collect();
    let mut series: Vec<(&str, &[(f64, f64)])> = vec![("fitness (train MCC)", &fitness)];
    if !test_curve.is_empty() {
        series.push(("test MCC", test_curve));
    }
    let chart = curve_chart(
        &format!("{dataset}: MCC over generations, seed {}", evolution.seed()),
        "generation",
        "MCC",
        &series,
    )?;
    write_png(&out.join("fitness.png"), &chart)
}
