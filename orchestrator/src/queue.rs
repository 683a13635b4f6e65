//! The queue's operations over the results database: submitting an experiment spec's jobs,
//! what stands in the queue, cancelling.

use crate::spec::{self, ExperimentSpec, JobSpec};
use db::{Database, JobState};
use std::path::Path;

/// What a submit queued.
#[derive(Clone, Debug)]
pub struct Submitted {
    pub experiment: i64,
    pub jobs: Vec<i64>,
    pub spec: ExperimentSpec,
}

/// Reads and checks a spec (with `--sweep KEY=A,B` overrides) and queues one job per
/// combination, all or nothing.
pub fn submit(db: &Database, path: &Path, sweeps: &[String]) -> anyhow::Result<Submitted> {
    let (experiment, text, jobs) = spec::load(path, sweeps)?;
    queue(db, experiment, &text, &jobs)
}

/// Queues checked jobs, all or nothing, under their experiment.
fn queue(
    db: &Database,
    experiment: ExperimentSpec,
    text: &str,
    jobs: &[JobSpec],
) -> anyhow::Result<Submitted> {
    let new_jobs: Vec<db::NewJob> = jobs.iter().map(|j| new_job(&experiment, j)).collect();
    let (id, ids) = db.submit(&experiment.name, text, &new_jobs)?;
    Ok(Submitted {
        experiment: id,
        jobs: ids,
        spec: experiment,
    })
}

/// Queues the jobs of a spec given as TOML text (`name` for messages, say `the spec`), its
/// scene and repertoire files read relative to `base`; nothing is queued on error.
pub fn submit_text(
    db: &Database,
    text: &str,
    name: &str,
    base: &Path,
    sweeps: &[String],
) -> anyhow::Result<Submitted> {
    let (experiment, jobs) = spec::load_text(text, name, base, sweeps)?;
    queue(db, experiment, text, &jobs)
}

/// Why a spec sent to the service was not queued: the spec (the client's to mend, naming the
/// field) or the database.
#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    #[error(transparent)]
    Spec(anyhow::Error),
    #[error(transparent)]
    Database(#[from] db::DbError),
}

/// Checks a spec sent to the service (with the files sent with it) exactly as [`submit`]
/// checks a spec file, and queues its jobs, all or nothing; nothing is queued on error. It
/// reads no file on this machine. For callers on an async runtime.
pub async fn submit_sent(
    db: &db::AsyncDatabase,
    text: &str,
    files: &std::collections::BTreeMap<String, String>,
) -> Result<Submitted, SubmitError> {
    let (experiment, jobs) =
        spec::load_sent(text, "the spec", files, &[]).map_err(SubmitError::Spec)?;
    let new_jobs: Vec<db::NewJob> = jobs.iter().map(|j| new_job(&experiment, j)).collect();
    let (id, ids) = db.submit(&experiment.name, text, &new_jobs).await?;
    Ok(Submitted {
        experiment: id,
        jobs: ids,
        spec: experiment,
    })
}

fn new_job(experiment: &ExperimentSpec, j: &JobSpec) -> db::NewJob {
    db::NewJob {
        label: j.label(),
        scene: j.scene_name.clone(),
        strategy: j.strategy.name().into(),
        label_source: j.labels.name().into(),
        seed: j.seed,
        spec: j.to_stored(),
        priority: experiment.priority,
        max_attempts: experiment.max_attempts,
    }
}

/// Whether no job is queued or running.
pub fn idle(db: &Database) -> anyhow::Result<bool> {
    Ok(db
        .counts()?
        .iter()
        .all(|c| c.jobs == 0 || !c.state.is_open()))
}

/// How a cancel went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cancelled {
    /// It was queued or running (which it was), and is cancelled now.
    Now(JobState),
    /// It had already ended in this state: nothing to cancel.
    AlreadyEnded(JobState),
}

/// Cancels a job: a queued one never starts, a running one stops at its next write.
pub fn cancel(db: &Database, job: i64) -> anyhow::Result<Cancelled> {
    let was = db.cancel(job)?;
    Ok(if was.is_open() {
        Cancelled::Now(was)
    } else {
        Cancelled::AlreadyEnded(was)
    })
}
