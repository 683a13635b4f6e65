//! The papers' experiments, reproduced in MuJoCo: each sets up what its paper did, runs the
//! method from [`crate::perception`] on what the simulated robot sees, and scores it against
//! the simulator's truth (which the methods never read).
//!
//! - [`pushing`]: a push where the robot chose, filmed when asked.
//! - [`trials`]: Patten's experiment: generated piles of touching objects, pushes chosen by a
//!   strategy, F1 after each.
//! - [`verification`]: Schiebener's discovery: hypotheses from the two eyes' matched features,
//!   pushed towards a central point and verified by rigid motion.
//! - [`touches`]: Arsenio's contact and release events on filmed pushes, against MuJoCo's
//!   contacts.
//! - [`babbling`]: Lyubova's self-identification: the arm babbling, another agent wandering,
//!   filmed and scored against the simulator's labels.

pub mod babbling;
pub mod pushing;
pub mod touches;
pub mod trials;
pub mod verification;
