//! Running detectors and showing what they see.
//!
//! - [`picture`]: mask overlays, contact sheets and fitness curves, drawn with OpenCV so that a
//!   researcher can look at masks rather than read numbers.
//!
//! Baselines, the `Detector` trait, Rust export and localisation will live here. Pictures are
//! built in memory; writing them is the caller's job.

pub mod picture;
