//! A worker: claims one job at a time, renews its lease from a heartbeat thread, and runs the
//! interaction loop on it until the queue is empty (or for ever).
//!
//! Whatever happens inside a job ends that job's attempt, never the worker: an error or a
//! panic is recorded on the job as its error (the attempt failed; it is retried while attempts
//! remain), the heartbeat stops with the job, and the worker goes on to the next. A job whose
//! stored spec does not read fails for good at once, with the field named. Several workers
//! (threads, processes or machines) can share one database: the queue's fencing keeps them
//! apart.

use crate::interaction::{self, JobContext, JobError, Reporter};
use crate::spec::JobSpec;
use db::{Database, DbError, Lease, Outcome};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How a worker works.
#[derive(Clone, Debug)]
pub struct WorkerSettings {
    /// Who is working (in leases and attempts), e.g. `host:pid`.
    pub name: String,
    /// Seconds a claim lasts unless renewed (the heartbeat renews it every third of that).
    pub lease_secs: f64,
    /// Seconds to wait before looking for work again when there is none.
    pub poll_secs: f64,
    /// Return once no job is queued or running, instead of waiting for more.
    pub until_idle: bool,
    /// Where the jobs' MCAP recordings go.
    pub runs: PathBuf,
    /// Seconds before a failed job is retried (doubled with every attempt).
    pub backoff_secs: f64,
}

impl WorkerSettings {
    pub fn new(name: impl Into<String>, runs: impl Into<PathBuf>) -> WorkerSettings {
        WorkerSettings {
            name: name.into(),
            lease_secs: 30.0,
            poll_secs: 2.0,
            until_idle: true,
            runs: runs.into(),
            backoff_secs: 5.0,
        }
    }
}

/// `host:pid`: who this process is, for leases.
pub fn default_name() -> String {
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "localhost".into());
    format!("{host}:{}", std::process::id())
}

/// What a worker tells the person watching, beyond each job's lines.
pub trait WorkerReporter: Reporter {
    /// A job was claimed; it will take `steps` steps.
    fn job_started(&self, _lease: &Lease, _steps: u64) {}
}

/// What a worker did before it returned.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WorkSummary {
    pub succeeded: usize,
    pub failed: usize,
    /// Attempts that lost their lease (taken over or cancelled).
    pub lost: usize,
}

/// What runs a claimed job: [`interaction::run`], or in tests anything else.
pub type JobRunner<'a> = dyn Fn(&JobContext) -> Result<(), JobError> + Sync + 'a;

/// Works on the queue until it is idle (with `until_idle`) or for ever.
pub fn work(
    db: &Database,
    settings: &WorkerSettings,
    reporter: &dyn WorkerReporter,
) -> anyhow::Result<WorkSummary> {
    work_with(db, settings, reporter, &interaction::run)
}

/// [`work`], with `run` doing each job.
pub fn work_with(
    db: &Database,
    settings: &WorkerSettings,
    reporter: &dyn WorkerReporter,
    run: &JobRunner,
) -> anyhow::Result<WorkSummary> {
    anyhow::ensure!(
        settings.lease_secs >= 1.0,
        "the lease must last at least 1 s (got {})",
        settings.lease_secs
    );
    let mut summary = WorkSummary::default();
    loop {
        let Some(lease) = db.claim(&settings.name, settings.lease_secs)? else {
            if settings.until_idle && crate::queue::idle(db)? {
                return Ok(summary);
            }
            std::thread::sleep(Duration::from_secs_f64(settings.poll_secs.max(0.05)));
            continue;
        };
        let outcome = attempt(db, settings, &lease, reporter, run);
        let name = &settings.name;
        let id = lease.job.id;
        let outcome = match outcome {
            Ok(()) => {
                summary.succeeded += 1;
                Outcome::Succeeded
            }
            Err(Ended::Lost) => {
                summary.lost += 1;
                reporter.line(format!(
                    "{name}: job {id}: lease lost (taken over or cancelled); stopped"
                ));
                continue;
            }
            Err(Ended::Failed(error)) => {
                summary.failed += 1;
                reporter.line(format!("{name}: job {id} failed: {error}"));
                Outcome::Failed {
                    error,
                    backoff_secs: settings.backoff_secs,
                }
            }
            Err(Ended::Unrunnable(error)) => {
                summary.failed += 1;
                reporter.line(format!("{name}: job {id} cannot run: {error}"));
                Outcome::Unrunnable { error }
            }
        };
        match db.finish(&lease, &outcome) {
            Ok(()) | Err(DbError::LeaseLost { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
}

/// How an attempt ended, other than in success.
enum Ended {
    Lost,
    Failed(String),
    Unrunnable(String),
}

/// Sets its flag when dropped, even while unwinding.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// The text of a panic's payload.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic with no message".into())
}

/// One attempt at a claimed job, with its heartbeat beside it.
fn attempt(
    db: &Database,
    settings: &WorkerSettings,
    lease: &Lease,
    reporter: &dyn WorkerReporter,
    run: &JobRunner,
) -> Result<(), Ended> {
    let job = &lease.job;
    let spec = JobSpec::from_stored(&job.spec)
        .map_err(|e| Ended::Unrunnable(format!("{:#}", anyhow::Error::from(e))))?;
    reporter.job_started(lease, spec.budget as u64 + 1);
    reporter.line(format!(
        "{}: job {} ({}) attempt {}",
        settings.name, job.id, job.label, job.attempts
    ));
    let lost = AtomicBool::new(false);
    let done = AtomicBool::new(false);
    let result = std::thread::scope(|scope| {
        scope.spawn(|| heartbeat(db, lease, &lost, &done));
        let _stop_heartbeat = SetOnDrop(&done);
        let cx = JobContext {
            db,
            lease,
            spec: &spec,
            runs: &settings.runs,
            lost: &lost,
            reporter,
        };
        catch_unwind(AssertUnwindSafe(|| run(&cx)))
    });
    match result {
        Ok(Ok(())) => Ok(()),
        Ok(Err(JobError::LeaseLost)) => Err(Ended::Lost),
        Ok(Err(JobError::Failed(e))) => Err(Ended::Failed(format!("{e:#}"))),
        Err(payload) => Err(Ended::Failed(format!(
            "the job panicked: {}",
            panic_message(payload.as_ref())
        ))),
    }
}

/// Renews the lease every third of its length until the job is done or the lease is lost.
fn heartbeat(db: &Database, lease: &Lease, lost: &AtomicBool, done: &AtomicBool) {
    let period = Duration::from_secs_f64(lease.secs / 3.0);
    let tick = Duration::from_millis(100);
    let mut waited = Duration::ZERO;
    while !done.load(Ordering::SeqCst) {
        std::thread::sleep(tick);
        waited += tick;
        if waited < period {
            continue;
        }
        waited = Duration::ZERO;
        match db.heartbeat(lease) {
            Ok(()) => {}
            Err(DbError::LeaseLost { .. }) => {
                lost.store(true, Ordering::SeqCst);
                return;
            }
            // A transient error: the next beat tries again; the lease has slack for it.
            Err(e) => eprintln!("heartbeat of job {}: {e}", lease.job.id),
        }
    }
}
