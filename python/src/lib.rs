//! The evovis Python package's native module, `evovis._native`: evovis's evolver, detectors,
//! datasets and results database for Python and NumPy, through pyo3 (the binding layer the
//! simulator uses the other way round, to drive MuJoCo).
//!
//! Why a crate of its own: it is the only place that knows Python's side (arrays, exceptions,
//! the GIL), as `orchestrator/cli` is the only one that knows the command line; both are thin
//! over the same library calls, so a detector evolved, run or saved here is the CLI's, bit for
//! bit. Nothing depends on it. maturin builds it (`pip install ./python`, pyproject.toml) into
//! an abi3 wheel for CPython ≥ 3.9; its tests are Python's (`python/tests`, pytest).
//!
//! - [`arrays`]: NumPy images and masks in and out, checked by argument and index.
//! - [`evolve`]: `evovis.evolve`, with progress, Ctrl-C and the GIL released.
//! - [`detector`]: `Detector` (detect, scores, save, to_rust, program, graph_dot), `load`, and
//!   the baselines with the same detect and scores.
//! - [`dataset`]: `Dataset` (a folder or a generated scene), `read_image`, `read_mask`.
//! - [`results`]: `Results`, the results database.
//! - [`errors`]: `EvovisError`, with the CLI's messages.

mod arrays;
mod dataset;
mod detector;
mod errors;
mod evolve;
mod results;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("EvovisError", m.py().get_type::<errors::EvovisError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(evolve::evolve, m)?)?;
    m.add_function(wrap_pyfunction!(evolve::defaults, m)?)?;
    m.add_function(wrap_pyfunction!(detector::load, m)?)?;
    m.add_function(wrap_pyfunction!(detector::colour_band, m)?)?;
    m.add_function(wrap_pyfunction!(detector::otsu, m)?)?;
    m.add_function(wrap_pyfunction!(detector::forest, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::read_mask, m)?)?;
    m.add_class::<detector::Detector>()?;
    m.add_class::<detector::Baseline>()?;
    m.add_class::<dataset::Dataset>()?;
    m.add_class::<dataset::Split>()?;
    m.add_class::<results::Results>()?;
    Ok(())
}
