//! Where training data comes from.
//!
//! - [`dataset`]: the on-disk layout every source writes and every tool reads
//!   (`NAME/{train,test}/{images,masks}/*.png`), with errors that name the file at fault.
//! - [`synthetic`]: a generated tabletop scene, so that the tools and tests need no files.
//!
//! The MuJoCo scene, the robot's actions and the label sources will live here too; this is the
//! only crate that will know Python and MuJoCo.

pub mod augment;
pub mod dataset;
pub mod synthetic;

pub use dataset::{Dataset, DatasetError, LabelledImage, Split};
