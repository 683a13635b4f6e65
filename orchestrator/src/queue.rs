//! The queue's operations over the results database: submitting an experiment spec's jobs,
//! what stands in the queue, cancelling.

use crate::spec::{self, ExperimentSpec, JobSpec};
use crate::store::{ArtifactKind, Store};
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
/// combination, all or nothing. A scene whose own MJCF reads files (meshes, textures) needs a
/// store to send them to: [`submit_with_store`].
pub fn submit(db: &Database, path: &Path, sweeps: &[String]) -> anyhow::Result<Submitted> {
    submit_into(db, None, path, sweeps)
}

/// [`submit`], the files the scene's MJCF reads put into the store at `store` first
/// (content-hashed), so that workers fetch them from there and need no file of this machine's.
/// The store is opened only if there are such files.
pub fn submit_with_store(
    db: &Database,
    store: &str,
    path: &Path,
    sweeps: &[String],
) -> anyhow::Result<Submitted> {
    submit_into(db, Some(store), path, sweeps)
}

fn submit_into(
    db: &Database,
    store: Option<&str>,
    path: &Path,
    sweeps: &[String],
) -> anyhow::Result<Submitted> {
    let (experiment, text, mut jobs) = spec::load(path, sweeps)?;
    send_scene_files(&mut jobs, store, &path.display().to_string())?;
    queue(db, experiment, &text, &jobs)
}

/// Puts every job's scene files into the store, each distinct file once, and names them in
/// the jobs. Before anything is queued: a file the store refuses queues nothing.
fn send_scene_files(jobs: &mut [JobSpec], store: Option<&str>, spec: &str) -> anyhow::Result<()> {
    let mut sent: Vec<(String, Vec<u8>, db::Artifact)> = Vec::new();
    let mut opened: Option<Store> = None;
    for job in jobs {
        for (name, bytes) in &job.scene_file_bytes {
            let artifact = match sent.iter().find(|(n, b, _)| n == name && b == bytes) {
                Some((_, _, a)) => a.clone(),
                None => {
                    let Some(location) = store else {
                        anyhow::bail!(
                            "{spec}: field `scene`: its mjcf reads `{name}`, which workers on \
                             other machines cannot read: submit with a store for it \
                             (evovis submit --store, or EVOVIS_STORE)"
                        );
                    };
                    let store = match &mut opened {
                        Some(s) => s,
                        None => opened.insert(Store::open(location)?),
                    };
                    let a = store
                        .put(ArtifactKind::SceneFile, bytes.clone())
                        .map_err(anyhow::Error::from)
                        .map_err(|e| e.context(format!("{spec}: the scene's file `{name}`")))?;
                    sent.push((name.clone(), bytes.clone(), a.clone()));
                    a
                }
            };
            job.scene_files.insert(name.clone(), artifact);
        }
    }
    Ok(())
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
    store: Option<&str>,
    text: &str,
    name: &str,
    base: &Path,
    sweeps: &[String],
) -> anyhow::Result<Submitted> {
    let (experiment, mut jobs) = spec::load_text(text, name, base, sweeps)?;
    send_scene_files(&mut jobs, store, name)?;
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
