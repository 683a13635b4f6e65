//! The interaction loop's data path: what the robot can do, what it sees when it does it, and
//! what its detectors learn from and are scored on.
//!
//! - [`repertoire`]: the actions the robot can perform: each kind of action in its own module
//!   (its parameters, how a repeat varies them, what it foresees against itself from the scene
//!   as it is, its motion in the simulator, a failure an outcome), and the named actions of a
//!   repertoire file.
//! - [`frame`]: one captured view (eye, phase, camera, object poses) with its image and labels.
//! - [`collect`]: the live session the robot acts in, episodes of actions and the labelled
//!   frames both eyes capture.
//! - [`world`]: the world the interaction loop acts in, as a trait (so that the loop's tests
//!   can fake it), and [`world::MuJoCo`], the simulated one.
//! - [`validation`]: the views detectors are scored on, under other lights and leans.
//! - [`watching`]: the robot watching itself act: a self-model per eye, filmed through every
//!   action, and the pixels it takes for the robot's at each capture.
//! - [`labels`]: a frame's training mask from the oracle, a projected box, motion, discovery or
//!   self-motion, and the one way labelled frames become a training split; [`discovered`]: the
//!   `discovered` label, the segment of Patten's graph, after the action as a push, nearest a
//!   point the user states.
//! - [`recording`]: episodes as MCAP with Foxglove schemas, and datasets rebuilt from them.
//! - [`dataset`]: the on-disk layout every source writes and every tool reads
//!   (`NAME/{train,test}/{images,masks}/*.png`), with errors that name the file at fault;
//!   [`synthetic`]: a generated tabletop scene, so that the tools and tests need no files;
//!   [`augment`]: relit copies of training images.

pub mod augment;
pub mod collect;
pub mod dataset;
pub mod discovered;
pub mod frame;
pub mod labels;
pub mod recording;
pub mod repertoire;
pub mod synthetic;
pub mod validation;
pub mod watching;
pub mod world;
