//! `evovis.Detector` (an evolved detector: run, scored, saved, exported, drawn) and
//! `evovis.Baseline` (colour band, Otsu, pixel forest) with the same `detect` and `scores`.
//!
//! Both run the library's detectors: an evolved one is `detectors::EvolvedCgp`, the very program
//! `evovis detect` runs, so a mask from Python equals the CLI's bit for bit. Batches run in
//! parallel (rayon) with the GIL released.

use crate::arrays;
use crate::errors::error;
use cgp::{Confusion, Sample};
use detectors::baseline::{ColourBand, ForestSettings, OtsuThreshold, PixelForest};
use detectors::EvolvedCgp;
use opencv::core::Mat;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;
use std::path::PathBuf;

/// Masks of one image (a 2-D array back), a list of them (a list back) or an N×H×W×3 array
/// (an N×H×W array back).
fn detect_any<'py>(
    py: Python<'py>,
    detector: &dyn detectors::Detector,
    images: &Bound<'py, PyAny>,
    rgb: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let single = images
        .cast::<numpy::PyUntypedArray>()
        .is_ok_and(|a| numpy::PyUntypedArrayMethods::ndim(a) == 3);
    if single {
        let image = arrays::image(images, "image", rgb)?;
        let mask = py.detach(|| detector.mask(&image)).map_err(error)?;
        return Ok(arrays::mask_array(py, &mask)?.into_any());
    }
    let stacked = images
        .cast::<numpy::PyUntypedArray>()
        .is_ok_and(|a| numpy::PyUntypedArrayMethods::ndim(a) == 4);
    let mats = arrays::images(images, "images", rgb)?;
    let masks = masks_of(py, detector, &mats)?;
    let arrays_out = masks
        .iter()
        .map(|m| arrays::mask_array(py, m))
        .collect::<PyResult<Vec<_>>>()?;
    let list = PyList::new(py, arrays_out)?;
    if stacked {
        let numpy = py.import("numpy")?;
        return numpy.call_method1("stack", (list,));
    }
    Ok(list.into_any())
}

fn masks_of(
    py: Python<'_>,
    detector: &dyn detectors::Detector,
    mats: &[Mat],
) -> PyResult<Vec<Mat>> {
    py.detach(|| {
        mats.par_iter()
            .enumerate()
            .map(|(i, m)| {
                detector
                    .mask(m)
                    .map_err(|e| anyhow::Error::new(e).context(format!("images[{i}]")))
            })
            .collect::<anyhow::Result<Vec<Mat>>>()
    })
    .map_err(error)
}

/// MCC, F1, IoU, precision and recall over every pixel of the images, as `evovis evaluate`
/// sums them, with the confusion's counts.
fn scores_of<'py>(
    py: Python<'py>,
    detector: &dyn detectors::Detector,
    images: &Bound<'py, PyAny>,
    masks: &Bound<'py, PyAny>,
    rgb: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let split = arrays::split(images, masks, ("images", "masks"), rgb)?;
    let confusion: Confusion = py
        .detach(|| -> anyhow::Result<Confusion> {
            let samples = split.samples()?;
            let frames: Vec<&Mat> = split.images.iter().map(|li| &li.image).collect();
            detectors::confusion_over(detector, &frames, &samples)
                .map_err(|(i, e)| anyhow::Error::new(e).context(format!("images[{i}]")))
        })
        .map_err(error)?;
    scores_dict(py, &confusion)
}

pub fn scores_dict<'py>(py: Python<'py>, c: &Confusion) -> PyResult<Bound<'py, PyDict>> {
    let s = c.scores();
    let d = PyDict::new(py);
    d.set_item("mcc", s.mcc)?;
    d.set_item("f1", s.f1)?;
    d.set_item("iou", s.iou)?;
    d.set_item("precision", s.precision)?;
    d.set_item("recall", s.recall)?;
    d.set_item("tp", c.tp)?;
    d.set_item("fp", c.fp)?;
    d.set_item("tn", c.tn)?;
    d.set_item("fn", c.fn_)?;
    Ok(d)
}

/// An evolved CGP-IP detector: a small program of OpenCV operations on an image's channels.
#[pyclass(module = "evovis", name = "Detector", frozen)]
pub struct Detector {
    pub inner: EvolvedCgp,
    /// How the run that made it here went (None for a detector read from a file).
    pub run: Option<RunStats>,
}

/// What `evolve` measured of its run: what the CLI prints on its `stopped:` line.
#[derive(Clone, Copy, Debug)]
pub struct RunStats {
    pub evaluations: u64,
    pub wall_secs: f64,
    pub rejected: u64,
    pub identical: u64,
}

#[pymethods]
impl Detector {
    /// Its name: the folder of a `detector.json`, the file's stem, or what `evolve` was told.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// The active steps in evaluation order, one per line (`node 4 = gauss(G) ...`), last the
    /// image that becomes the mask.
    #[getter]
    fn program(&self) -> String {
        detectors::show::program_listing(&self.inner.file.genome).join("\n")
    }

    /// How many OpenCV operations run per image.
    #[getter]
    fn active_steps(&self) -> usize {
        self.inner.program().len()
    }

    #[getter]
    fn seed(&self) -> u64 {
        self.inner.file.seed
    }

    #[getter]
    fn generations(&self) -> u64 {
        self.inner.file.generations
    }

    /// Why evolution stopped: `TargetReached`, `Generations`, `TimeBudget` or `Interrupted`.
    #[getter]
    fn stop_reason(&self) -> String {
        format!("{:?}", self.inner.file.stop_reason)
    }

    /// Seconds of evolution that made it.
    #[getter]
    fn evolution_secs(&self) -> f64 {
        self.inner.file.evolution_secs
    }

    /// Scores on every training image, as the file records them.
    #[getter]
    fn train_scores<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(pythonize::pythonize(py, &self.inner.file.train)?)
    }

    /// Scores on the test images given to `evolve` (None if none were).
    #[getter]
    fn test_scores<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(pythonize::pythonize(py, &self.inner.file.test)?)
    }

    /// Fitness over generations: a dict of NumPy arrays `generation`, `fitness` (training MCC
    /// of the best parent) and `active_steps`.
    #[getter]
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let h = &self.inner.file.history;
        let d = PyDict::new(py);
        d.set_item(
            "generation",
            numpy::PyArray1::from_iter(py, h.iter().map(|r| r.generation)),
        )?;
        d.set_item(
            "fitness",
            numpy::PyArray1::from_iter(py, h.iter().map(|r| r.fitness)),
        )?;
        d.set_item(
            "active_steps",
            numpy::PyArray1::from_iter(py, h.iter().map(|r| r.active_steps as u64)),
        )?;
        Ok(d)
    }

    /// Of a detector `evolve` just made: `evaluations` (individual × image), `wall_secs`,
    /// `evaluations_per_sec`, and the evaluations `spared_by_early_rejection` and
    /// `spared_as_identical`; None for one read from a file.
    #[getter]
    fn run<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(r) = self.run else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("evaluations", r.evaluations)?;
        d.set_item("wall_secs", r.wall_secs)?;
        d.set_item(
            "evaluations_per_sec",
            r.evaluations as f64 / r.wall_secs.max(1e-9),
        )?;
        d.set_item("spared_by_early_rejection", r.rejected)?;
        d.set_item("spared_as_identical", r.identical)?;
        Ok(Some(d))
    }

    /// The mask of an image (H×W×3 `uint8`, BGR unless `rgb=True`) as an H×W `uint8` array of 0
    /// and 255; of a list of images, a list of masks; of an N×H×W×3 array, an N×H×W array.
    /// Several images run in parallel.
    #[pyo3(signature = (images, *, rgb = false))]
    fn detect<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        rgb: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        detect_any(py, &self.inner, images, rgb)
    }

    /// MCC, F1, IoU, precision, recall (and the counts tp, fp, tn, fn) over every pixel of the
    /// images against their masks.
    #[pyo3(signature = (images, masks, *, rgb = false))]
    fn scores<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        masks: &Bound<'py, PyAny>,
        rgb: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        scores_of(py, &self.inner, images, masks, rgb)
    }

    /// Writes the detector file (`detector.json`, the one `evovis evolve` writes and every
    /// command reads), atomically.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        orchestrator::files::write_atomic(&path, self.inner.file.to_json().as_bytes())
            .map_err(error)
    }

    /// The detector file's text.
    fn to_json(&self) -> String {
        self.inner.file.to_json()
    }

    /// The detector as a self-contained Rust module that needs only the opencv crate (what
    /// `evovis export` writes): `pub fn {function_name}(bgr: &Mat) -> opencv::Result<Mat>`.
    #[pyo3(signature = (function_name = "detect", origin = None))]
    fn to_rust(&self, function_name: &str, origin: Option<&str>) -> PyResult<String> {
        let valid = !function_name.is_empty()
            && function_name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !function_name.starts_with(|c: char| c.is_ascii_digit());
        if !valid {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "function_name {function_name:?} is not a Rust identifier"
            )));
        }
        Ok(detectors::export::export_rust(
            &self.inner.file,
            &detectors::export::ExportOptions {
                origin: origin.unwrap_or(&self.inner.name),
                function_name,
            },
        ))
    }

    /// The active graph in Graphviz DOT (what `evovis show` writes as graph.dot).
    #[pyo3(signature = (title = None))]
    fn graph_dot(&self, title: Option<&str>) -> String {
        let default = format!(
            "{} (seed {}, {} generations)",
            self.inner.name, self.inner.file.seed, self.inner.file.generations
        );
        detectors::show::graph_dot(&self.inner.file.genome, title.unwrap_or(&default))
    }

    fn __repr__(&self) -> String {
        format!(
            "<evovis.Detector {:?}: {} active steps, seed {}, {} generations, train MCC {:.3}>",
            self.inner.name,
            self.inner.program().len(),
            self.inner.file.seed,
            self.inner.file.generations,
            self.inner.file.train.mcc
        )
    }
}

/// Reads a `detector.json` (from `evovis evolve`, or `Detector.save`).
#[pyfunction]
pub fn load(py: Python<'_>, path: PathBuf) -> PyResult<Detector> {
    let inner = py.detach(|| EvolvedCgp::load(&path)).map_err(error)?;
    Ok(Detector { inner, run: None })
}

/// A simple detector trained on the same images, to compare with: `colour_band`, `otsu` or
/// `forest`.
#[pyclass(module = "evovis", name = "Baseline", frozen)]
pub struct Baseline {
    inner: Box<dyn detectors::Detector>,
}

#[pymethods]
impl Baseline {
    /// What it is and what it learned (e.g. the channel and band).
    #[getter]
    fn name(&self) -> String {
        self.inner.name()
    }

    /// As `Detector.detect`.
    #[pyo3(signature = (images, *, rgb = false))]
    fn detect<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        rgb: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        detect_any(py, self.inner.as_ref(), images, rgb)
    }

    /// As `Detector.scores`.
    #[pyo3(signature = (images, masks, *, rgb = false))]
    fn scores<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        masks: &Bound<'py, PyAny>,
        rgb: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        scores_of(py, self.inner.as_ref(), images, masks, rgb)
    }

    fn __repr__(&self) -> String {
        format!("<evovis.Baseline {}>", self.inner.name())
    }
}

fn train_baseline(
    py: Python<'_>,
    images: &Bound<'_, PyAny>,
    masks: &Bound<'_, PyAny>,
    rgb: bool,
    make: impl FnOnce(&[Sample]) -> Result<Box<dyn detectors::Detector>, detectors::DetectorError>
        + Send,
) -> PyResult<Baseline> {
    let split = arrays::split(images, masks, ("images", "masks"), rgb)?;
    let inner = py
        .detach(|| -> anyhow::Result<_> { Ok(make(&split.samples()?)?) })
        .map_err(error)?;
    Ok(Baseline { inner })
}

/// The best single channel (R, G, B, H, S, V, grey) and band of values, chosen on the images
/// (what `evovis evaluate --detector colour-band` trains).
#[pyfunction]
#[pyo3(signature = (images, masks, *, rgb = false))]
pub fn colour_band(
    py: Python<'_>,
    images: &Bound<'_, PyAny>,
    masks: &Bound<'_, PyAny>,
    rgb: bool,
) -> PyResult<Baseline> {
    train_baseline(py, images, masks, rgb, |s| {
        Ok(Box::new(ColourBand::train(s)?) as Box<dyn detectors::Detector>)
    })
}

/// Otsu's threshold on the best channel, chosen on the images.
#[pyfunction]
#[pyo3(signature = (images, masks, *, rgb = false))]
pub fn otsu(
    py: Python<'_>,
    images: &Bound<'_, PyAny>,
    masks: &Bound<'_, PyAny>,
    rgb: bool,
) -> PyResult<Baseline> {
    train_baseline(py, images, masks, rgb, |s| {
        Ok(Box::new(OtsuThreshold::train(s)?) as Box<dyn detectors::Detector>)
    })
}

/// An ilastik-style random forest on per-pixel filter features, trained on the images' pixels
/// (its pixel draw and trees from `seed`).
#[pyfunction]
#[pyo3(signature = (images, masks, *, seed = 0, rgb = false))]
pub fn forest(
    py: Python<'_>,
    images: &Bound<'_, PyAny>,
    masks: &Bound<'_, PyAny>,
    seed: u64,
    rgb: bool,
) -> PyResult<Baseline> {
    train_baseline(py, images, masks, rgb, move |s| {
        let settings = ForestSettings {
            seed,
            ..Default::default()
        };
        Ok(Box::new(PixelForest::train(s, settings)?) as Box<dyn detectors::Detector>)
    })
}
