//! `evovis.evolve`: a detector evolved from images and masks, by the library's
//! [`orchestrator::evolving`], the very path `evovis evolve` takes, so the same images, settings
//! and seed give the same genome as the CLI.
//!
//! Evolution runs with the GIL released. Every fifth of a second it takes the GIL back for a
//! moment to look for Ctrl-C (Python's signal handlers run only when asked) and to update the
//! progress line on `sys.stderr` (a notebook shows that stream too).

use crate::arrays;
use crate::detector::{Detector, RunStats};
use crate::errors::error;
use detectors::EvolvedCgp;
use orchestrator::evolving::{EvolveSettings, TrainingImages, DEFAULT_MUTATION_RATE};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::time::{Duration, Instant};

const TICK: Duration = Duration::from_millis(200);

fn mutation(kind: &str, rate: f64) -> PyResult<cgp::Mutation> {
    match kind {
        "point" => Ok(cgp::Mutation::Point { rate }),
        "single_active" | "single-active" => Ok(cgp::Mutation::SingleActive),
        other => Err(PyValueError::new_err(format!(
            "mutation {other:?}: one of \"point\", \"single_active\""
        ))),
    }
}

/// `functions=`: the function set, by the name `evovis evolve --functions` takes.
fn functions(name: &str) -> PyResult<cgp::FunctionSet> {
    match name {
        "classic" => Ok(cgp::FunctionSet::Classic),
        "shape" => Ok(cgp::FunctionSet::Shape),
        other => Err(PyValueError::new_err(format!(
            "functions {other:?}: one of \"classic\", \"shape\""
        ))),
    }
}

fn write_stderr(py: Python<'_>, text: &str) {
    // A progress line that cannot be written is not worth stopping evolution for.
    if let Ok(err) = py.import("sys").and_then(|s| s.getattr("stderr")) {
        let _ = err.call_method1("write", (text,));
        let _ = err.call_method0("flush");
    }
}

/// Evolves a CGP-IP detector from images (H×W×3 `uint8`, BGR unless `rgb=True`) and their
/// masks (H×W, `uint8` non-zero or `bool` True on the object). The settings are
/// `evovis evolve`'s, with its defaults; see the stubs for each.
#[pyfunction]
#[pyo3(signature = (
    images, masks, *, rgb = false, seed = 1, generations = 2000, nodes = 50, levels_back = 50,
    functions = "classic",
    islands = 4, migration_interval = 200, lambda_ = 4, mutation = "point",
    mutation_rate = 0.05, target_fitness = 1.0, time_budget = None, augment = 3,
    holdout = true, holdout_variation = 0, check_every = 50, holdout_tolerance = 0.005, baseline_start = true,
    early_rejection = true, test_images = None, test_masks = None, progress = true,
    name = "evolved"
))]
pub fn evolve(
    py: Python<'_>,
    images: &Bound<'_, PyAny>,
    masks: &Bound<'_, PyAny>,
    rgb: bool,
    seed: u64,
    generations: u64,
    nodes: usize,
    levels_back: usize,
    functions: &str,
    islands: usize,
    migration_interval: u64,
    lambda_: usize,
    mutation: &str,
    mutation_rate: f64,
    target_fitness: f64,
    time_budget: Option<f64>,
    augment: usize,
    holdout: bool,
    holdout_variation: usize,
    check_every: u64,
    holdout_tolerance: f64,
    baseline_start: bool,
    early_rejection: bool,
    test_images: Option<&Bound<'_, PyAny>>,
    test_masks: Option<&Bound<'_, PyAny>>,
    progress: bool,
    name: &str,
) -> PyResult<Detector> {
    let settings = EvolveSettings {
        seed,
        generations,
        nodes,
        levels_back,
        functions: self::functions(functions)?,
        islands,
        migration_interval,
        lambda: lambda_,
        mutation: self::mutation(mutation, mutation_rate)?,
        target_fitness,
        time_budget_secs: time_budget,
        augment,
        holdout,
        holdout_variation,
        checks: cgp::Checks {
            every: check_every,
            tolerance: holdout_tolerance,
        },
        baseline_start,
        early_rejection,
    };
    settings.evolver().validate().map_err(error)?;
    let train = arrays::split(images, masks, ("images", "masks"), rgb)?;
    let test = match (test_images, test_masks) {
        (Some(i), Some(m)) => arrays::split(i, m, ("test_images", "test_masks"), rgb)?,
        (None, None) => experiments::Split::default(),
        _ => {
            return Err(PyValueError::new_err(
                "test_images and test_masks go together: give both or neither",
            ))
        }
    };
    let (file, run) = py
        .detach(|| train_detached(&train, &test, &settings, progress))
        .map_err(error)?;
    Ok(Detector {
        inner: EvolvedCgp::new(name, file),
        run: Some(run),
    })
}

/// The training run of [`evolve`], outside the GIL: it takes the GIL back only to look for
/// Ctrl-C and to write progress, every [`TICK`].
fn train_detached(
    train: &experiments::Split,
    test: &experiments::Split,
    settings: &EvolveSettings,
    progress: bool,
) -> anyhow::Result<(cgp::EvolvedDetector, RunStats)> {
    let mut interrupted = false;
    let images = TrainingImages::new(train, settings)?;
    let test = test.samples()?;
    let mut training = images.start(settings)?;
    let started = Instant::now();
    let mut last = started;
    let stop = training.run(|t| {
        if last.elapsed() < TICK {
            return true;
        }
        last = Instant::now();
        Python::attach(|py| {
            if py.check_signals().is_err() {
                // Ctrl-C (or another signal whose handler raised): stop here and
                // return the best so far, as the CLI does.
                interrupted = true;
                return false;
            }
            if progress {
                write_stderr(py, &format!("\r{}", line(t, started)));
            }
            true
        })
    });
    let wall_secs = started.elapsed().as_secs_f64();
    let detector = images.detector(&training, stop, &test)?;
    let spared = training.spared();
    let run = RunStats {
        evaluations: training.evaluations(),
        wall_secs,
        rejected: spared.rejected,
        identical: spared.identical,
    };
    if progress || interrupted {
        let rate = run.evaluations as f64 / wall_secs.max(1e-9);
        Python::attach(|py| {
            write_stderr(
                py,
                &format!(
                    "\r{}\nevovis.evolve: {}{:?} after {} generations, {} evaluations in {:.1} s ({:.0} evaluations/s); train {}{}\n",
                    line(&training, started),
                    if interrupted { "interrupted, returning the best so far: " } else { "" },
                    stop,
                    training.generation(),
                    run.evaluations,
                    wall_secs,
                    rate,
                    detector.train,
                    detector.test.map(|s| format!("; test {s}")).unwrap_or_default(),
                ),
            )
        });
    }
    Ok((detector, run))
}

fn line(t: &cgp::Training, started: Instant) -> String {
    format!(
        "evovis.evolve: gen {}/{}  {}  {:.0} evals/s   ",
        t.generation(),
        t.settings().generations,
        orchestrator::evolving::progress(t),
        t.evaluations() as f64 / started.elapsed().as_secs_f64().max(1e-9),
    )
}

/// `evovis evolve`'s defaults (the library's), by `evolve`'s keyword names.
#[pyfunction]
pub fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let s = EvolveSettings::default();
    let d = PyDict::new(py);
    d.set_item("seed", s.seed)?;
    d.set_item("generations", s.generations)?;
    d.set_item("nodes", s.nodes)?;
    d.set_item("levels_back", s.levels_back)?;
    d.set_item(
        "functions",
        match s.functions {
            cgp::FunctionSet::Classic => "classic",
            cgp::FunctionSet::Shape => "shape",
        },
    )?;
    d.set_item("islands", s.islands)?;
    d.set_item("migration_interval", s.migration_interval)?;
    d.set_item("lambda_", s.lambda)?;
    let (kind, rate) = match s.mutation {
        cgp::Mutation::Point { rate } => ("point", rate),
        cgp::Mutation::SingleActive => ("single_active", DEFAULT_MUTATION_RATE),
    };
    d.set_item("mutation", kind)?;
    d.set_item("mutation_rate", rate)?;
    d.set_item("target_fitness", s.target_fitness)?;
    d.set_item("time_budget", s.time_budget_secs)?;
    d.set_item("augment", s.augment)?;
    d.set_item("holdout", s.holdout)?;
    d.set_item("holdout_variation", s.holdout_variation)?;
    d.set_item("check_every", s.checks.every)?;
    d.set_item("holdout_tolerance", s.checks.tolerance)?;
    d.set_item("baseline_start", s.baseline_start)?;
    d.set_item("early_rejection", s.early_rejection)?;
    Ok(d)
}
