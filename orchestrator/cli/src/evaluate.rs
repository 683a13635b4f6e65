//! `evovis evaluate`: every detector scored on the same test split, in one table.

use anyhow::bail;
use cgp::{Confusion, Sample};
use detectors::baseline::{ColourBand, ForestSettings, OtsuThreshold, PixelForest};
use detectors::{Detector, EvolvedCgp};
use experiments::Dataset;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// Dataset folder; baselines train on its train/, everything is scored on its test/.
    dataset: PathBuf,
    /// A detector: a detector.json from `evovis evolve`, or a baseline to train here:
    /// `colour-band`, `otsu` or `forest`. Repeat for several. Default: the three baselines.
    #[arg(long = "detector")]
    detectors: Vec<String>,
    /// Seed of the forest's training-pixel draw and trees.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// One row of the table.
pub struct Scored {
    pub name: String,
    pub confusion: Confusion,
    pub train_secs: f64,
    pub ms_per_frame: f64,
}

/// Builds a detector from its command-line name, training baselines on `train`.
pub fn make_detector(
    spec: &str,
    train: &[Sample],
    seed: u64,
) -> anyhow::Result<(Box<dyn Detector>, f64)> {
    let started = Instant::now();
    let detector: Box<dyn Detector> = match spec {
        "colour-band" => Box::new(ColourBand::train(train)?),
        "otsu" => Box::new(OtsuThreshold::train(train)?),
        "forest" => Box::new(PixelForest::train(train, ForestSettings { seed, ..Default::default() })?),
        path if path.ends_with(".json") => {
            // An evolved detector's training time is the evolution recorded in its file.
            let evolved = EvolvedCgp::load(std::path::Path::new(path))?;
            let secs = evolved.file.evolution_secs;
            return Ok((Box::new(evolved), secs));
        }
        other => bail!("--detector {other:?}: not a detector file (*.json) nor one of colour-band, otsu, forest"),
    };
    Ok((detector, started.elapsed().as_secs_f64()))
}

/// Scores a detector on labelled images, timing its frames.
pub fn score(
    detector: &dyn Detector,
    images: &experiments::Split,
    samples: &[Sample],
) -> anyhow::Result<(Confusion, f64)> {
    let started = Instant::now();
    let frames: Vec<&opencv::core::Mat> = images.images.iter().map(|li| &li.image).collect();
    let confusion = detectors::confusion_over(detector, &frames, samples)
        .map_err(|(i, e)| anyhow::Error::new(e).context(images.images[i].name.clone()))?;
    let ms = 1e3 * started.elapsed().as_secs_f64() / images.len().max(1) as f64;
    Ok((confusion, ms))
}

pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let dataset = Dataset::load(&args.dataset)?;
    for w in &dataset.warnings {
        eprintln!("warning: {w}");
    }
    if dataset.test.is_empty() {
        bail!("{}: no test split to evaluate on", args.dataset.display());
    }
    let train = dataset.train.samples()?;
    let test = dataset.test.samples()?;
    let specs = if args.detectors.is_empty() {
        vec!["colour-band".to_string(), "otsu".into(), "forest".into()]
    } else {
        args.detectors.clone()
    };
    let mut rows = Vec::new();
    for spec in &specs {
        let (detector, train_secs) = make_detector(spec, &train, args.seed)?;
        let (confusion, ms_per_frame) = score(detector.as_ref(), &dataset.test, &test)?;
        rows.push(Scored {
            name: detector.name(),
            confusion,
            train_secs,
            ms_per_frame,
        });
    }
    println!(
        "{} test split: {} images (trained on {} train images)",
        dataset.name,
        test.len(),
        train.len()
    );
    print_table(&rows);
    Ok(())
}

pub fn print_table(rows: &[Scored]) {
    let width = rows.iter().map(|r| r.name.len()).max().unwrap_or(8).max(8);
    println!(
        "{:<width$}  {:>6} {:>6} {:>6} {:>9} {:>6}  {:>8} {:>9}",
        "detector", "MCC", "F1", "IoU", "precision", "recall", "train s", "ms/frame"
    );
    for r in rows {
        let s = r.confusion.scores();
        println!(
            "{:<width$}  {:>6.3} {:>6.3} {:>6.3} {:>9.3} {:>6.3}  {:>8.2} {:>9.2}",
            r.name, s.mcc, s.f1, s.iou, s.precision, s.recall, r.train_secs, r.ms_per_frame
        );
    }
}
