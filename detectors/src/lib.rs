//! Running detectors and showing what they see.
//!
//! - [`detector`]: the `Detector` trait (image in, mask out, and the mask's area, centroid and
//!   bounding box).
//! - [`evolved`]: the evolved CGP-IP detector, loaded from the evolver's JSON.
//! - [`baseline`]: colour band, Otsu and random-forest detectors trained on the same split.
//! - [`export`]: an evolved detector as a self-contained Rust module that needs only `opencv`.
//! - [`show`]: an evolved detector's active graph as DOT and a strip of its intermediate images.
//! - [`picture`]: mask overlays and contact sheets, drawn with OpenCV so that a researcher can
//!   look at masks rather than read numbers.
//! - [`chart`]: line charts with interval bands (plotters).
//!
//! Pictures and code are built in memory; writing them is the caller's job.

pub mod baseline;
pub mod chart;
pub mod detector;
pub mod evolved;
pub mod export;
pub mod picture;
pub mod show;

pub use detector::{confusion_over, summarise, Detector, DetectorError, MaskSummary};
pub use evolved::EvolvedCgp;
