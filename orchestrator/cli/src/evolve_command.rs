//! `evovis evolve`: evolve a detector with a progress bar, checkpoints and a clean Ctrl-C.

use anyhow::{bail, Context};
use cgp::{Sample, Training, TrainingCheckpoint};
use detectors::chart::curve_chart;
use detectors::picture::{contact_sheet, Tile};
use experiments::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use orchestrator::evolving::{self, EvolveSettings, TrainingImages, DEFAULT_MUTATION_RATE};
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

/// `--functions`: which function set the nodes draw from ([`cgp::FunctionSet`]).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FunctionsArg {
    Classic,
    Shape,
}

/// `--palette`: the colours of a generated dataset.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaletteArg {
    /// A red mug on wood among coloured distractors.
    RedMug,
    /// Low contrast: a grey-blue mug on a grey table among grey things.
    GreyOnGrey,
    /// Shape alone: a can among a ball and boxes of its exact colour.
    SameColour,
    /// Texture and shape: the same can, ball and boxes striped in the two colours of a
    /// checked table.
    Textured,
}

impl From<PaletteArg> for experiments::data::synthetic::Palette {
    fn from(p: PaletteArg) -> Self {
        match p {
            PaletteArg::RedMug => experiments::data::synthetic::Palette::RedMug,
            PaletteArg::GreyOnGrey => experiments::data::synthetic::Palette::GreyOnGrey,
            PaletteArg::SameColour => experiments::data::synthetic::Palette::SameColour,
            PaletteArg::Textured => experiments::data::synthetic::Palette::Textured,
        }
    }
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
    /// Colours of the generated dataset (with --synthetic).
    #[arg(long, value_enum, default_value_t = PaletteArg::RedMug, requires = "synthetic")]
    palette: PaletteArg,
    /// Folder for detector.json, checkpoint.json, contact_sheet.png and fitness.png.
    #[arg(long, default_value = "runs/evolve")]
    out: PathBuf,
    /// Seed of every random choice of the run.
    #[arg(long, default_value_t = defaults().seed)]
    seed: u64,
    /// Generation budget (in all, when resuming).
    #[arg(long, default_value_t = defaults().generations)]
    generations: u64,
    /// Nodes per genome.
    #[arg(long, default_value_t = defaults().nodes)]
    nodes: usize,
    /// How far back a connection may reach.
    #[arg(long, default_value_t = defaults().levels_back)]
    levels_back: usize,
    /// The functions a node may be: `classic` (CGP-IP's), or `shape`, which adds functions
    /// that keep regions by area, circularity, aspect or solidity, fill holes, measure
    /// distances, find Hough circles and lines, and grow regions by watershed.
    #[arg(long, value_enum, default_value_t = FunctionsArg::Classic)]
    functions: FunctionsArg,
    /// Independent (1+λ) lineages evolved side by side (islands).
    #[arg(long, default_value_t = defaults().islands)]
    islands: usize,
    /// Every this many generations the best island's parent replaces the worst island's.
    #[arg(long, default_value_t = defaults().migration_interval)]
    migration_interval: u64,
    /// Offspring per island per generation.
    #[arg(long, default_value_t = defaults().lambda)]
    lambda: usize,
    /// How offspring are made: `point` (every gene redrawn with --mutation-rate) or
    /// `single-active` (genes redrawn one at a time until one the output depends on changes).
    #[arg(long, value_enum, default_value_t = MutationArg::Point)]
    mutation: MutationArg,
    /// Probability that a gene is redrawn in an offspring (with --mutation point).
    #[arg(long, default_value_t = DEFAULT_MUTATION_RATE)]
    mutation_rate: f64,
    /// Stop once training MCC reaches this.
    #[arg(long, default_value_t = defaults().target_fitness)]
    target_fitness: f64,
    /// Stop after this many seconds of evolution.
    #[arg(long)]
    time_budget: Option<f64>,
    /// Write checkpoint.json every this many generations (and always at the end).
    #[arg(long, default_value_t = 25)]
    checkpoint_every: u64,
    /// Relit copies of every training image to add (photometric augmentation; 0 for none).
    #[arg(long, default_value_t = defaults().augment)]
    augment: usize,
    /// Continue from OUT/checkpoint.json; --generations may raise the budget.
    #[arg(long)]
    resume: bool,
    /// Fit every training image and take the fittest program, instead of holding a quarter of
    /// them out to choose the detector (and whether relit copies help) on.
    #[arg(long)]
    no_holdout: bool,
    /// Also score candidates on this many reposed copies of every held-out image (turned up to
    /// 10°, scaled up to 1.25× either way, mirrored, shifted up to a tenth), so that a
    /// program that fits the training views' layout loses to one that finds the object.
    #[arg(long, default_value_t = defaults().holdout_variation)]
    holdout_variation: usize,
    /// Score every island's parent on the held-out images every this many generations.
    #[arg(long, default_value_t = defaults().checks.every)]
    check_every: u64,
    /// Candidates within this much holdout MCC of the best count as equally good, and the
    /// simplest of them is the detector (0 takes the best, however complex).
    #[arg(long, default_value_t = defaults().checks.tolerance)]
    holdout_tolerance: f64,
    /// Start every island from a random genome, not island 0 from the best simple baseline
    /// (colour band or Otsu) written as a genome.
    #[arg(long)]
    no_baseline_start: bool,
    /// Evaluate every offspring on every image (early rejection is exact; this is for
    /// measuring it).
    #[arg(long)]
    no_early_rejection: bool,
}

/// The library's defaults are the command's (and the Python package's).
fn defaults() -> EvolveSettings {
    EvolveSettings::default()
}

impl EvolveArgs {
    fn settings(&self) -> EvolveSettings {
        EvolveSettings {
            seed: self.seed,
            generations: self.generations,
            nodes: self.nodes,
            levels_back: self.levels_back,
            functions: match self.functions {
                FunctionsArg::Classic => cgp::FunctionSet::Classic,
                FunctionsArg::Shape => cgp::FunctionSet::Shape,
            },
            islands: self.islands,
            migration_interval: self.migration_interval,
            lambda: self.lambda,
            mutation: match self.mutation {
                MutationArg::SingleActive => cgp::Mutation::SingleActive,
                MutationArg::Point => cgp::Mutation::Point {
                    rate: self.mutation_rate,
                },
            },
            target_fitness: self.target_fitness,
            time_budget_secs: self.time_budget,
            augment: self.augment,
            holdout: !self.no_holdout,
            holdout_variation: self.holdout_variation,
            checks: cgp::Checks {
                every: self.check_every,
                tolerance: self.holdout_tolerance,
            },
            baseline_start: !self.no_baseline_start,
            early_rejection: !self.no_early_rejection,
        }
    }
}

pub fn run(args: EvolveArgs) -> anyhow::Result<()> {
    let dataset = load_dataset(&args)?;
    let settings = args.settings();
    let images = TrainingImages::new(&dataset.train, &settings)?;
    let test = dataset.test.samples()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let checkpoint_path = args.out.join("checkpoint.json");
    let mut training = if args.resume {
        resume(&checkpoint_path, &images, args.generations)?
    } else {
        images.start(&settings)?
    };

    let interrupted = interrupt_flag()?;
    let bar = generations_bar(&training);
    let started = std::time::Instant::now();
    let start_evaluations = training.evaluations();
    let mut checkpoint_error = None;
    // Test MCC whenever the chosen detector changes: for the chart only, never for choosing.
    let mut test_curve: Vec<(f64, f64)> = Vec::new();
    let mut holdout_curve: Vec<(f64, f64)> = Vec::new();
    let mut last_chosen: Option<cgp::Candidate> = None;
    let mut follow = |t: &Training| {
        let (genome, candidate) = t.chosen();
        if last_chosen.as_ref() != Some(candidate) {
            last_chosen = Some(candidate.clone());
            let g = t.generation() as f64;
            if let Some(h) = candidate.holdout_mcc {
                holdout_curve.push((g, h));
            }
            if !test.is_empty() {
                test_curve.push((g, cgp::evaluate(genome, &test).mcc()));
            }
        }
    };
    follow(&training);
    let stop = training.run(|t| {
        follow(t);
        let rate = (t.evaluations() - start_evaluations) as f64
            / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_position(t.generation());
        bar.set_message(format!("{}  {rate:.0} evals/s", evolving::progress(t)));
        if t.generation() % args.checkpoint_every.max(1) == 0 {
            if let Err(err) = save_checkpoint(&checkpoint_path, &t.checkpoint()) {
                checkpoint_error = Some(err);
                return false;
            }
        }
        !interrupted.load(Ordering::SeqCst)
    });
    follow(&training);
    bar.finish_and_clear();
    if let Some(err) = checkpoint_error {
        return Err(err);
    }
    let wall = started.elapsed().as_secs_f64();
    save_checkpoint(&checkpoint_path, &training.checkpoint())?;

    let (_, chosen) = training.chosen();
    let chosen = chosen.clone();
    let detector = images.detector(&training, stop, &test)?;
    let best = &detector.genome;
    write_atomic(
        &args.out.join("detector.json"),
        detector.to_json().as_bytes(),
    )?;
    for curve in [&mut test_curve, &mut holdout_curve] {
        if let Some(last) = curve.last().copied() {
            curve.push((training.generation() as f64, last.1));
        }
    }
    let curves = [
        ("holdout MCC (chosen)", &holdout_curve[..]),
        ("test MCC (chosen)", &test_curve[..]),
    ];
    let (sheet_split, sheet_samples, sheet_name) = if test.is_empty() {
        (&dataset.train, &images.train, "train")
    } else {
        (&dataset.test, &test, "test")
    };
    let sheet = (sheet_name, sheet_split, &sheet_samples[..]);
    write_pictures(&args.out, &dataset.name, sheet, &training, best, &curves)?;

    print_run(
        &dataset,
        &images,
        test.len(),
        &training,
        stop,
        wall,
        start_evaluations,
    );
    print_choice(&detector, &chosen);
    println!(
        "wrote {}/detector.json, checkpoint.json, contact_sheet.png, fitness.png",
        args.out.display()
    );
    Ok(())
}

/// The dataset to evolve on: a folder, or a generated one; its warnings said on stderr.
fn load_dataset(args: &EvolveArgs) -> anyhow::Result<Dataset> {
    let dataset = match (&args.dataset, args.synthetic) {
        (Some(dir), false) => Dataset::load(dir)?,
        (None, true) => experiments::data::synthetic::dataset(
            experiments::data::synthetic::Recipe {
                palette: args.palette.into(),
                ..Default::default()
            },
            args.data_seed,
        )?,
        _ => bail!("give a dataset folder or --synthetic"),
    };
    for w in &dataset.warnings {
        eprintln!("warning: {w}");
    }
    Ok(dataset)
}

/// The run stored at `checkpoint_path` taken up again, now to `generations` if more.
fn resume<'a>(
    checkpoint_path: &Path,
    images: &'a TrainingImages,
    generations: u64,
) -> anyhow::Result<Training<'a>> {
    let text = std::fs::read_to_string(checkpoint_path).with_context(|| {
        format!(
            "{}: cannot read the checkpoint to resume",
            checkpoint_path.display()
        )
    })?;
    let mut checkpoint: TrainingCheckpoint = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a checkpoint", checkpoint_path.display()))?;
    if checkpoint.held_out != images.held_out {
        bail!(
            "{}: the checkpoint held out images {:?}, this run would hold out {:?} (same dataset and --no-holdout?)",
            checkpoint_path.display(),
            checkpoint.held_out,
            images.held_out
        );
    }
    checkpoint.settings.generations = checkpoint.settings.generations.max(generations);
    eprintln!(
        "resuming at generation {} (seed {})",
        checkpoint.arms.first().map_or(0, |(_, c)| c.generation),
        checkpoint.seed
    );
    Training::resume(images.data(), checkpoint)
        .with_context(|| checkpoint_path.display().to_string())
}

/// Set by Ctrl-C: the run stops at the next generation and keeps its best.
fn interrupt_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("cannot install the Ctrl-C handler")?;
    Ok(interrupted)
}

/// A bar of generations, where the run is now.
fn generations_bar(training: &Training) -> ProgressBar {
    let bar = ProgressBar::new(training.settings().generations);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] gen {pos}/{len} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_position(training.generation());
    bar
}

/// What was evolved on, and how the run went.
fn print_run(
    dataset: &Dataset,
    images: &TrainingImages,
    tests: usize,
    training: &Training,
    stop: cgp::StopReason,
    wall: f64,
    start_evaluations: u64,
) {
    println!(
        "dataset {} ({} train: {} fitted, {} held out; {} test images), seed {}",
        dataset.name,
        images.train.len(),
        images.fit.len(),
        images.holdout.len(),
        tests,
        training.seed()
    );
    let spared = training.spared();
    println!(
        "stopped: {:?} after {} generations, {} evaluations in {:.1} s ({:.0} evaluations/s; {} spared by early rejection, {} by identical offspring)",
        stop,
        training.generation(),
        training.evaluations(),
        wall,
        (training.evaluations() - start_evaluations) as f64 / wall.max(1e-9),
        spared.rejected,
        spared.identical,
    );
}

/// Which detector was chosen, and how it scores.
fn print_choice(detector: &cgp::EvolvedDetector, chosen: &cgp::Candidate) {
    let best = &detector.genome;
    let selection = detector
        .selection
        .as_ref()
        .expect("an evolved run records its selection");
    if let Some(start) = &selection.start {
        println!("island 0 started from {start}");
    }
    println!(
        "chosen: {:?} arm, island {}, generation {}: fit MCC {:.4}{}, {} active steps",
        chosen.arm,
        chosen.island,
        chosen.generation,
        chosen.fit_mcc,
        chosen
            .holdout_mcc
            .map(|h| match selection.reposed_copies {
                0 => format!(", holdout MCC {h:.4}"),
                n => format!(", holdout MCC {h:.4} (with {n} reposed copies of each)"),
            })
            .unwrap_or_default(),
        cgp::Program::compile(best).len()
    );
    if let Some(refit) = &selection.refit {
        println!("the baseline was chosen; refitted on every training image: {refit}");
    }
    println!("train  {}", detector.train);
    match &detector.test {
        Some(s) => println!("test   {s}"),
        None => println!("test   (no test split)"),
    }
}

fn save_checkpoint(path: &Path, checkpoint: &TrainingCheckpoint) -> anyhow::Result<()> {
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
    (split_name, split, samples): (&str, &experiments::Split, &[Sample]),
    training: &Training,
    detector: &cgp::Genome,
    curves: &[(&str, &[(f64, f64)])],
) -> anyhow::Result<()> {
    let program = cgp::Program::compile(detector);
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
        training.seed(),
        training.generation()
    );
    write_png(
        &out.join("contact_sheet.png"),
        &contact_sheet(&title, &tiles, 3)?,
    )?;
    let fitness: Vec<(String, Vec<(f64, f64)>)> = training
        .arms()
        .map(|(arm, e)| {
            let curve = e
                .history()
                .iter()
                .map(|r| (r.generation as f64, r.fitness))
                .collect();
            (format!("fit MCC ({arm:?} arm)"), curve)
        })
        .collect();
    let mut series: Vec<(&str, &[(f64, f64)])> = fitness
        .iter()
        .map(|(name, curve)| (name.as_str(), curve.as_slice()))
        .collect();
    series.extend(curves.iter().filter(|(_, c)| !c.is_empty()).copied());
    let chart = curve_chart(
        &format!("{dataset}: MCC over generations, seed {}", training.seed()),
        "generation",
        "MCC",
        &series,
    )?;
    write_png(&out.join("fitness.png"), &chart)
}
