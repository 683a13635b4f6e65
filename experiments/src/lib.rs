//! Where training data comes from.
//!
//! - [`dataset`]: the on-disk layout every source writes and every tool reads
//!   (`NAME/{train,test}/{images,masks}/*.png`), with errors that name the file at fault.
//! - [`synthetic`]: a generated tabletop scene, so that the tools and tests need no files.
//! - [`augment`]: relit copies of training images.
//! - [`sim`]: MuJoCo through its official Python bindings (pyo3), scenes from TOML specs, the
//!   arm's inverse kinematics.
//! - [`repertoire`]: the actions the robot can perform, as data.
//! - [`frame`]: one captured view (eye, phase, camera, object poses) with its image and labels.
//! - [`camera`]: the eyes as calibrated pinhole cameras (MuJoCo's conventions turned into
//!   computer vision's, once), projection and triangulation.
//! - [`collect`]: episodes of actions and the labelled frames both eyes capture; [`perform`]:
//!   one action in the simulator, a failure an outcome.
//! - [`feasibility`]: whether an arm action can work from the scene as it is, foreseen from
//!   the arm's kinematics and the table before acting, and the move that brings the target back.
//! - [`validation`]: the views detectors are scored on, under other lights and leans.
//! - [`labels`]: a frame's training mask from the oracle, a projected box, motion, or
//!   discovery, and the one way labelled frames become a training split.
//! - [`discovered`]: the `discovered` label: the segment of Patten's graph, after the action
//!   as a push, nearest a point the user states.
//! - [`recording`]: episodes as MCAP with Foxglove schemas, and datasets rebuilt from them.
//! - [`view`]: what an eye sees in colour and depth, as world points, and how points moved
//!   between views (dense optical flow).
//! - [`pushing`]: a push where the robot chose, filmed when asked.
//! - [`trials`]: Patten's experiment in MuJoCo: generated piles of touching objects, pushes
//!   chosen by a strategy, F1 after each.
//! - [`verification`]: Schiebener's discovery in MuJoCo: hypotheses from the two eyes'
//!   matched features, pushed towards a central point and verified by rigid motion.
//! - [`touches`]: Arsenio's contact and release events on filmed pushes, against MuJoCo's
//!   contacts.
//! - [`self_identification`]: which moving things are the robot's own body, from the images
//!   and its joint angles (Lyubova's mutual information), and what the others are.
//! - [`babbling`]: self-identification in MuJoCo: the arm babbling, another agent wandering,
//!   filmed and scored against the simulator's labels.
//! - [`watching`]: the robot watching itself act: a self-model per eye, filmed through every
//!   action, and the pixels it takes for the robot's at each capture.
//! - [`discovery`]: finding objects by acting on them (hypotheses from shapes, verification
//!   by rigid motion, Patten's segmentation graph and its score), with no object list.
//!
//! This is the only crate that knows Python and MuJoCo, and within it only [`sim`].

pub mod augment;
pub mod babbling;
pub mod camera;
pub mod collect;
pub mod dataset;
pub mod discovered;
pub mod discovery;
pub mod feasibility;
pub mod frame;
pub mod grasping;
pub mod labels;
pub mod perform;
pub mod pushing;
pub mod recording;
pub mod repertoire;
pub mod self_identification;
pub mod sim;
pub mod synthetic;
pub mod touches;
pub mod trials;
pub mod validation;
pub mod verification;
pub mod view;
pub mod watching;

pub use dataset::{Dataset, DatasetError, LabelledImage, Split};
