//! Where training data comes from.
//!
//! - [`dataset`]: the on-disk layout every source writes and every tool reads
//!   (`NAME/{train,test}/{images,masks}/*.png`), with errors that name the file at fault.
//! - [`synthetic`]: a generated tabletop scene, so that the tools and tests need no files.
//!
//! - [`sim`]: MuJoCo through its official Python bindings (pyo3), scenes from TOML specs.
//! - [`collect`]: episodes of actions and the labelled frames both eyes capture.
//! - [`labels`]: a frame's training mask from the oracle, a projected box, or motion.
//! - [`recording`]: episodes as MCAP with Foxglove schemas, and datasets rebuilt from them.
//!
//! This is the only crate that knows Python and MuJoCo.

pub mod augment;
pub mod collect;
pub mod dataset;
pub mod labels;
pub mod recording;
pub mod repertoire;
pub mod sim;
pub mod synthetic;

pub use dataset::{Dataset, DatasetError, LabelledImage, Split};
