//! Where training data comes from, in four rooms whose dependencies point one way
//! (`papers` → `data` → `sim` → `perception`; the tidy test checks it):
//!
//! - [`perception`]: what the robot computes from what it senses, with no simulator and no
//!   oracle: the eyes as calibrated cameras, views as world points and optical flow, and the
//!   papers' methods (Schiebener's shapes and rigid motion, Patten's segmentation graph and
//!   pushes, Arsenio's events, Lyubova's self-identification).
//! - [`sim`]: MuJoCo through its official Python bindings (pyo3), scenes from TOML specs and
//!   their MJCF, the arm's inverse kinematics and its reactive grasp, the other agent.
//! - [`data`]: the interaction loop's data path: the repertoire of actions, performing one,
//!   the frames both eyes capture, the validation views, labels (oracle, box, motion,
//!   discovered, self-motion), MCAP recordings, datasets on disk, and the [`data::world::World`]
//!   the loop acts in.
//! - [`papers`]: the papers' experiments reproduced in MuJoCo and scored against its truth:
//!   Patten's trials, Schiebener's verification, Arsenio's touches, Lyubova's babbling.
//!
//! The loop's labels run the papers' methods (a `discovered` label is Patten's graph, a
//! `self_motion` label Lyubova's self-model), so the methods live below the data path, in
//! [`perception`], and only their experiments in [`papers`].
//!
//! This is the only crate that knows Python and MuJoCo, and within it only [`sim`].

pub mod data;
pub mod papers;
pub mod perception;
pub mod sim;

pub use data::dataset::{Dataset, DatasetError, LabelledImage, Split};
