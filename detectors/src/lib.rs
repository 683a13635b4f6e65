//! Running detectors and showing what they see.
//!
//! - [`export`]: an evolved detector as a self-contained Rust module that needs only `opencv`.
//! - [`picture`]: mask overlays, contact sheets and fitness curves, drawn with OpenCV so that a
//!   researcher can look at masks rather than read numbers.
//!
//! Pictures and code are built in memory; writing them is the caller's job.

pub mod export;
pub mod picture;
