//! The product as a library: what `evovis` does, callable in process (by the CLI, by tests, by
//! a service).
//!
//! - [`evolving`]: a detector evolved from labelled images (the holdout, relit copies, a
//!   baseline start, the chosen detector's file), as `evovis evolve` and the Python package do.
//! - [`spec`]: experiment specs (TOML) and sweeps → checked [`spec::JobSpec`]s, with the scene
//!   and repertoire texts inlined so that a worker needs no files.
//! - [`strategy`]: which action the robot performs next, a pure function of what was measured.
//!   [`linucb`]: LinUCB's ridge regression and bonus.
//! - [`interaction`]: the loop of one job (resume, replay, act, retrain, measure).
//! - [`worker`]: claiming jobs, the heartbeat, and a job's failure or panic ending only its
//!   attempt.
//! - [`store`]: the artifact store (a folder, or S3) where recordings go under
//!   content-addressed keys, so workers on many machines share only it and the database.
//! - [`queue`]: submitting a spec's jobs, cancelling, whether the queue is idle.
//! - [`report`]: an experiment's tables and charts; [`stats`]: their bootstrap intervals, the
//!   interquartile mean, the probability of improvement, Holm and the power formula;
//!   [`verdicts`]: the learner's stability, failed actions, and which differences are results;
//!   [`table`]: the plain-text tables they print.
//! - [`finals`]: the report's paired comparison of jobs' finals, pooled from CSV files of
//!   `job_results` (one question run in chunks, on several databases or sessions).
//! - [`profile`]: where a job's time went, phase by phase, as the report and `evovis status`
//!   print it.
//! - [`views`]: pictures of what a job stored (frames with their training labels, a
//!   detector's masks, its program), for people to look at.
//! - [`discovered_detectors`]: detectors learned from a discovery trial's `discovered` labels, against
//!   the oracle's.
//! - [`files`]: atomic writes, so an interrupted command never leaves a half-written file.
//!
//! It prints nothing: what a job says goes through [`interaction::Reporter`], and the binary
//! (`orchestrator/cli`, the `evovis` command) decides how to show it.

pub mod discovered_detectors;
pub mod evolving;
pub mod files;
pub mod finals;
pub mod interaction;
pub mod linucb;
pub mod profile;
pub mod queue;
pub mod report;
pub mod spec;
pub mod stats;
pub mod store;
pub mod strategy;
pub mod table;
pub mod verdicts;
pub mod views;
pub mod worker;
