//! Running detectors and showing what they see.
//!
//! - [`detector`]: the `Detector` trait (image in, mask out, and the mask's area, centroid and
//!   bounding box).
//! - [`evolved`]: the evolved CGP-IP detector, loaded from the evolver's JSON.
//! - [`baseline`]: colour band, Otsu and random-forest detectors trained on the same split.
//! - [`export`]: an evolved detector as a self-contained Rust module that needs only `opencv`.
//! - [`show`]: an evolved detector's active graph as DOT and a strip of its intermediate images.
//! - [`picture`]: mask overlays, contact sheets and fitness curves, drawn with OpenCV so that a
//!   researcher can look at masks rather than read numbers.
//!
//! Pictures and code are built in memory; writing them is the caller's job.

pub mod baseline;
pub mod detector;
pub mod evolved;
pub mod export;
pub mod picture;
pub mod show;

pub use detector::{summarise, Detector, DetectorError, MaskSummary};
pub use evolved::EvolvedCgp;
