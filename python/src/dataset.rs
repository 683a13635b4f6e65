//! `evovis.Dataset`: a dataset folder (`train/` and `test/`, each `images/` and `masks/`) or a
//! generated tabletop scene, as NumPy arrays; and reading single images and masks.
//!
//! The folder is read by `experiments::Dataset::load`, the CLI's reader, so its checks and
//! warnings are the CLI's.

use crate::arrays;
use crate::errors::error;
use experiments::data::synthetic::{Palette, Recipe};
use opencv::imgcodecs;
use opencv::prelude::*;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyList;
use std::path::PathBuf;

/// One split's images (H×W×3 `uint8`, BGR), masks (H×W `uint8`, non-zero on the object) and
/// file names, in file-name order.
#[pyclass(module = "evovis", name = "Split", frozen)]
pub struct Split {
    #[pyo3(get)]
    images: Py<PyList>,
    #[pyo3(get)]
    masks: Py<PyList>,
    #[pyo3(get)]
    names: Vec<String>,
}

#[pymethods]
impl Split {
    fn __len__(&self) -> usize {
        self.names.len()
    }
    fn __repr__(&self) -> String {
        format!("<evovis.Split of {} images>", self.names.len())
    }
}

fn split(py: Python<'_>, s: &experiments::Split) -> PyResult<Split> {
    let images = s
        .images
        .iter()
        .map(|li| arrays::image_array(py, &li.image, false))
        .collect::<PyResult<Vec<_>>>()?;
    let masks = s
        .images
        .iter()
        .map(|li| arrays::mask_array(py, &li.mask))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(Split {
        images: PyList::new(py, images)?.unbind(),
        masks: PyList::new(py, masks)?.unbind(),
        names: s.images.iter().map(|li| li.name.clone()).collect(),
    })
}

/// A dataset: `train` and `test` splits, its `name`, and `warnings` (an empty mask, no test
/// split) that do not stop a run.
#[pyclass(module = "evovis", name = "Dataset", frozen)]
pub struct Dataset {
    #[pyo3(get)]
    name: String,
    #[pyo3(get)]
    train: Py<Split>,
    #[pyo3(get)]
    test: Py<Split>,
    #[pyo3(get)]
    warnings: Vec<String>,
    inner: experiments::Dataset,
}

impl Dataset {
    fn of(py: Python<'_>, inner: experiments::Dataset) -> PyResult<Dataset> {
        Ok(Dataset {
            name: inner.name.clone(),
            train: Py::new(py, split(py, &inner.train)?)?,
            test: Py::new(py, split(py, &inner.test)?)?,
            warnings: inner.warnings.clone(),
            inner,
        })
    }
}

#[pymethods]
impl Dataset {
    /// Reads a dataset folder, as `evovis evolve DATASET` does.
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Dataset> {
        let inner = py
            .detach(|| experiments::Dataset::load(&path))
            .map_err(error)?;
        Dataset::of(py, inner)
    }

    /// A generated tabletop scene (a mug among distractors; 8 train, 12 test images), as
    /// `evovis generate` writes it: `palette` is "red_mug", "grey_on_grey", "same_colour" or "textured".
    #[staticmethod]
    #[pyo3(signature = (*, seed = 0, width = 160, height = 120, palette = "red_mug"))]
    fn generated(
        py: Python<'_>,
        seed: u64,
        width: i32,
        height: i32,
        palette: &str,
    ) -> PyResult<Dataset> {
        if !(16..=4096).contains(&width) || !(16..=4096).contains(&height) {
            return Err(PyValueError::new_err(format!(
                "width and height must lie in 16..=4096 (got {width}x{height})"
            )));
        }
        let palette = match palette {
            "red_mug" | "red-mug" => Palette::RedMug,
            "grey_on_grey" | "grey-on-grey" => Palette::GreyOnGrey,
            "same_colour" | "same-colour" => Palette::SameColour,
            "textured" => Palette::Textured,
            other => {
                return Err(PyValueError::new_err(format!(
                    "palette {other:?}: one of \"red_mug\", \"grey_on_grey\", \"same_colour\", \"textured\""
                )))
            }
        };
        let recipe = Recipe {
            width,
            height,
            palette,
            ..Default::default()
        };
        let inner = py
            .detach(|| experiments::data::synthetic::dataset(recipe, seed))
            .map_err(error)?;
        Dataset::of(py, inner)
    }

    /// Writes the dataset in the folder layout (what `evovis generate` writes).
    fn write(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.inner.write(&path)).map_err(error)
    }

    fn __repr__(&self) -> String {
        format!(
            "<evovis.Dataset {:?}: {} train, {} test images>",
            self.name,
            self.inner.train.len(),
            self.inner.test.len()
        )
    }
}

fn read(path: &std::path::Path, flags: i32) -> PyResult<opencv::core::Mat> {
    imgcodecs::imread(path, flags)
        .ok()
        .filter(|m| !m.empty())
        .ok_or_else(|| {
            error(anyhow::anyhow!(
                "{}: cannot be read as an image",
                path.display()
            ))
        })
}

/// Reads an image file (PNG, JPEG, ...) as H×W×3 `uint8`, BGR unless `rgb=True`.
#[pyfunction]
#[pyo3(signature = (path, *, rgb = false))]
pub fn read_image<'py>(
    py: Python<'py>,
    path: PathBuf,
    rgb: bool,
) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
    let m = read(&path, imgcodecs::IMREAD_COLOR)?;
    arrays::image_array(py, &m, rgb)
}

/// Reads a mask file as H×W `uint8` (its grey values; non-zero is the object).
#[pyfunction]
pub fn read_mask(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, numpy::PyArray2<u8>>> {
    let m = read(&path, imgcodecs::IMREAD_GRAYSCALE)?;
    arrays::mask_array(py, &m)
}
