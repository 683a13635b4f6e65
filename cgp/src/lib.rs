//! CGP-IP, Cartesian Genetic Programming for Image Processing (Harding, Leitner, Schmidhuber
//! 2013): detectors as small programs of OpenCV operations over an image's channels, evolved by a
//! (1+λ) strategy to turn images into binary masks.
//!
//! - [`functions`]: the function set, each function defined once for interpreter and exporter.
//! - [`genome`]: nodes, random genomes, mutation, validation of genomes read from files.
//! - [`program`]: a genome's active graph compiled into pixel steps; evaluation with reuse.
//! - [`plane`]: an image channel that threads share, read-only.
//! - [`sample`]: images prepared as input channels beside their true masks.
//! - [`metrics`]: MCC, F1, IoU, precision, recall from confusion counts.
//! - [`settings`]: a run's settings and the mutation operators.
//! - [`evolve`]: the evolution strategy, its checkpoints and early rejection.
//! - [`select`]: training that holds out images and chooses its detector on them.
//! - [`detector_file`]: the versioned file an evolved detector is saved as.
//!
//! This crate does no I/O: callers read images and write files. Evaluating a genome never fails:
//! every function is total on 8-bit images of any size.

pub mod detector_file;
pub mod evolve;
pub mod functions;
pub mod genome;
pub mod metrics;
pub mod plane;
pub mod program;
pub mod sample;
pub mod select;
pub mod settings;

pub use detector_file::{DetectorFileError, EvolvedDetector};
pub use evolve::{
    evaluate, Checkpoint, Evolution, GenerationRecord, Mutation, Settings, Spared, StopReason,
};
pub use functions::{Function, Params, INPUTS, INPUT_NAMES};
pub use genome::{FunctionSet, Genome, Node, Shape};
pub use metrics::{Confusion, Scores};
pub use plane::Plane;
pub use program::{Program, Source};
pub use sample::{prepare_inputs, Sample, SampleError};
pub use select::{Arm, Candidate, Checks, Selection, Training, TrainingCheckpoint, TrainingData};
