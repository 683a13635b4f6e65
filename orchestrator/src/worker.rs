//! A worker: claims one job at a time, renews its lease from a heartbeat thread, and runs the
//! interaction loop on it until the queue is empty (or for ever).
//!
//! Whatever happens inside a job ends that job's attempt, never the worker: an error or a
//! panic is recorded on the job as its error (the attempt failed; it is retried while attempts
//! remain), the heartbeat stops with the job, and the worker goes on to the next. A job whose
//! stored spec does not read fails for good at once, with the field named. Several workers
//! (threads, processes or machines) can share one database: the queue's fencing keeps them
//! apart.
//!
//! A worker keeps nothing of its own between jobs: what a job makes goes to the database and the
//! artifact store ([`Store`]), so workers on many machines share only those two. Asked to stop
//! (`WorkerSettings::stop`, set on SIGTERM by the binary), a worker claims nothing more; the job
//! in hand stops at its next step boundary (or evolution's next generation) and is handed back
//! (`release`: queued again, the attempt not counted against it). If it has not stopped within
//! `stop_within`, the lease is released anyway, so the next worker need not wait for it to
//! expire, and the fence refuses whatever the stopping job still tries to write.

use crate::interaction::{self, JobContext, JobError, Reporter};
use crate::spec::JobSpec;
use crate::store::Store;
use db::{Database, DbError, Lease, Outcome};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    /// Seconds before a failed job is retried (doubled with every attempt).
    pub backoff_secs: f64,
    /// Set to ask the worker to stop: it claims no more jobs and hands back the one in hand.
    pub stop: Arc<AtomicBool>,
    /// How long the job in hand has, once `stop` is set, to reach a point where it can stop
    /// before its lease is released regardless.
    pub stop_within: Duration,
}

impl WorkerSettings {
    pub fn new(name: impl Into<String>) -> WorkerSettings {
        WorkerSettings {
            name: name.into(),
            lease_secs: 30.0,
            poll_secs: 2.0,
            until_idle: true,
            backoff_secs: 5.0,
            stop: Arc::new(AtomicBool::new(false)),
            stop_within: Duration::from_secs(20),
        }
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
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
    /// Jobs handed back unfinished because the worker was asked to stop.
    pub released: usize,
}

/// What runs a claimed job: [`interaction::run`], or in tests anything else.
pub type JobRunner<'a> = dyn Fn(&JobContext) -> Result<(), JobError> + Sync + 'a;

/// Works on the queue until it is idle (with `until_idle`) or for ever.
pub fn work(
    db: &Database,
    store: &Store,
    settings: &WorkerSettings,
    reporter: &dyn WorkerReporter,
) -> anyhow::Result<WorkSummary> {
    work_with(db, store, settings, reporter, &interaction::run)
}

/// [`work`], with `run` doing each job.
pub fn work_with(
    db: &Database,
    store: &Store,
    settings: &WorkerSettings,
    reporter: &dyn WorkerReporter,
    run: &JobRunner,
) -> anyhow::Result<WorkSummary> {
    anyhow::ensure!(
        settings.lease_secs >= 1.0,
        "the lease must last at least 1 s (got {})",
        settings.lease_secs
    );
    if let Ok(database) = db.clock() {
        if let Some(warning) = clock_warning(local_clock(), database) {
            reporter.line(format!("{}: {warning}", settings.name));
        }
    }
    let mut summary = WorkSummary::default();
    let mut unreachable = 0;
    loop {
        if settings.stopping() {
            return Ok(summary);
        }
        // The database out of reach (a restart, a cut link) is waited out, with backoff; only
        // a long outage ends the worker.
        let claimed = (|| -> anyhow::Result<(Option<Lease>, bool)> {
            let lease = db.claim(&settings.name, settings.lease_secs)?;
            let idle = lease.is_none() && settings.until_idle && crate::queue::idle(db)?;
            Ok((lease, idle))
        })();
        let (lease, idle) = match claimed {
            Ok(claimed) => {
                unreachable = 0;
                claimed
            }
            Err(e) if unreachable < MAX_UNREACHABLE => {
                unreachable += 1;
                reporter.line(format!(
                    "{}: the database is out of reach ({e:#}); trying again",
                    settings.name
                ));
                sleep_unless_stopped(settings, Duration::from_secs(1 << unreachable.min(4)));
                continue;
            }
            Err(e) => return Err(e),
        };
        let Some(lease) = lease else {
            if idle {
                return Ok(summary);
            }
            sleep_unless_stopped(
                settings,
                Duration::from_secs_f64(settings.poll_secs.max(0.05)),
            );
            continue;
        };
        let outcome = attempt(db, store, settings, &lease, reporter, run);
        let name = &settings.name;
        let id = lease.job.id;
        let outcome = match outcome {
            Ok(()) => Outcome::Succeeded,
            Err(Ended::Stopped) => {
                summary.released += 1;
                match db.release(&lease) {
                    Ok(()) => reporter.line(format!("{name}: job {id}: handed back (stopping)")),
                    // The stop deadline released it already, or it was taken over.
                    Err(DbError::LeaseLost { .. }) => {}
                    // Not handed back: its lease runs out and another worker takes it.
                    Err(e) => reporter.line(format!("{name}: job {id}: not handed back ({e})")),
                }
                return Ok(summary);
            }
            Err(Ended::Lost) if settings.stopping() => {
                // Released at the stop deadline while the job was still running.
                summary.released += 1;
                return Ok(summary);
            }
            Err(Ended::Lost) => {
                summary.lost += 1;
                reporter.line(format!(
                    "{name}: job {id}: lease lost (taken over or cancelled); stopped"
                ));
                continue;
            }
            Err(Ended::Failed(error)) => {
                reporter.line(format!("{name}: job {id} failed: {error}"));
                Outcome::Failed {
                    error,
                    backoff_secs: settings.backoff_secs,
                }
            }
            Err(Ended::Unrunnable(error)) => {
                reporter.line(format!("{name}: job {id} cannot run: {error}"));
                Outcome::Unrunnable { error }
            }
            Err(Ended::ClockSkew(error)) => return Err(skewed(db, &lease, name, &error, reporter)),
        };
        record_end(db, &lease, &outcome, &mut summary, reporter, name);
    }
}

/// A job ended by the store refusing this worker's clock: every job would fail here the same
/// way, so it is given to another worker (its attempt not counted), and the worker stops with
/// the error returned, saying why.
fn skewed(
    db: &Database,
    lease: &Lease,
    name: &str,
    error: &str,
    reporter: &dyn WorkerReporter,
) -> anyhow::Error {
    let id = lease.job.id;
    let skew = match db.clock().map(|database| local_clock() - database) {
        Ok(skew) if skew.abs() > CLOCK_WARN_SECS => {
            format!(" (it is {skew:+.0} s off the database's)")
        }
        // Then it is likely the store's clock that is off.
        Ok(_) => " (it agrees with the database's within a minute: the store's \
                       clock may be the one that is off)"
            .to_string(),
        Err(_) => String::new(),
    };
    let why = format!("{error}{skew}; worker {name} handed the job back");
    let handed = match db.hand_back(lease, Some(&why)) {
        Ok(()) => "handed back",
        Err(_) => "left for its lease to run out",
    };
    reporter.line(format!("{name}: job {id}: {why}"));
    anyhow::anyhow!("{name}: {error}{skew}: job {id} {handed}, and this worker stops")
}

/// Records how an attempt ended, counting it in `summary`.
fn record_end(
    db: &Database,
    lease: &Lease,
    outcome: &Outcome,
    summary: &mut WorkSummary,
    reporter: &dyn WorkerReporter,
    name: &str,
) {
    let id = lease.job.id;
    match db.finish(lease, outcome) {
        Ok(()) if matches!(outcome, Outcome::Succeeded) => summary.succeeded += 1,
        Ok(()) => summary.failed += 1,
        // The attempt's end came too late: another worker has the job (the fence refused
        // this one's write), or it was cancelled.
        Err(DbError::LeaseLost { .. }) => {
            summary.lost += 1;
            reporter.line(format!(
                "{name}: job {id}: its end was refused (the lease was lost)"
            ));
        }
        // Unrecorded: the lease runs out and the job is claimed again.
        Err(e) => {
            summary.lost += 1;
            reporter.line(format!("{name}: job {id}: its end was not recorded ({e})"));
        }
    }
}

/// Consecutive failed claims (about a minute and a half of backoff) after which a worker gives
/// up.
const MAX_UNREACHABLE: u32 = 8;

/// Sleeps for `total`, or until the worker is asked to stop.
fn sleep_unless_stopped(settings: &WorkerSettings, total: Duration) {
    let until = Instant::now() + total;
    while !settings.stopping() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(50).min(until - Instant::now()));
    }
}

/// How an attempt ended, other than in success.
enum Ended {
    /// The worker is stopping and the job stopped at a boundary: hand it back.
    Stopped,
    Lost,
    Failed(String),
    Unrunnable(String),
    /// The store refused this machine's clock: no job can succeed here until it is set right.
    ClockSkew(String),
}

/// Past this many seconds between this machine's clock and the database's, a worker says so at
/// start (an S3 store refuses requests signed 15 minutes off; leases are on the database's
/// clock and do not mind).
pub const CLOCK_WARN_SECS: f64 = 60.0;

/// This machine's clock, in seconds since the Unix epoch.
fn local_clock() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// What a worker says at start when its clock (`local`) is more than [`CLOCK_WARN_SECS`] off
/// the database's (`database`), both in seconds since the Unix epoch.
pub fn clock_warning(local: f64, database: f64) -> Option<String> {
    let skew = local - database;
    (skew.abs() > CLOCK_WARN_SECS).then(|| {
        format!(
            "this machine's clock is {skew:+.0} s off the database's; an S3 store refuses \
             requests signed more than 15 minutes off, so set the clock right (NTP)"
        )
    })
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
    store: &Store,
    settings: &WorkerSettings,
    lease: &Lease,
    reporter: &dyn WorkerReporter,
    run: &JobRunner,
) -> Result<(), Ended> {
    let job = &lease.job;
    let mut spec = JobSpec::from_stored(&job.spec)
        .map_err(|e| Ended::Unrunnable(format!("{:#}", anyhow::Error::from(e))))?;
    reporter.job_started(lease, spec.budget as u64 + 1);
    reporter.line(format!(
        "{}: job {} ({}) attempt {}",
        settings.name, job.id, job.label, job.attempts
    ));
    // Shared with the simulator, which looks at it between physics steps.
    let lost = Arc::new(AtomicBool::new(false));
    // Dropped when the job ends (even while unwinding), which wakes the heartbeat at once.
    let (job_running, job_ended) = std::sync::mpsc::channel::<()>();
    let result = std::thread::scope(|scope| {
        let lost = &lost;
        scope.spawn(move || heartbeat(db, settings, lease, lost, job_ended, reporter));
        let _stop_heartbeat = job_running;
        // The files its scene reads, from the store (under the lease: they may be large).
        if let Err(e) = spec.fetch_scene_files(store) {
            return Ok(Err(JobError::Failed(e)));
        }
        let cx = JobContext {
            db,
            lease,
            spec: &spec,
            store,
            lost,
            stop: &settings.stop,
            reporter,
        };
        catch_unwind(AssertUnwindSafe(|| run(&cx)))
    });
    match result {
        Ok(Ok(())) => Ok(()),
        Ok(Err(JobError::Stopped)) => Err(Ended::Stopped),
        Ok(Err(JobError::LeaseLost)) => Err(Ended::Lost),
        Ok(Err(JobError::Failed(e)))
            if e.chain().any(|c| {
                matches!(
                    c.downcast_ref::<crate::store::StoreError>(),
                    Some(crate::store::StoreError::ClockSkew { .. })
                )
            }) =>
        {
            Err(Ended::ClockSkew(format!("{e:#}")))
        }
        Ok(Err(JobError::Failed(e))) => Err(Ended::Failed(format!("{e:#}"))),
        Err(payload) => Err(Ended::Failed(format!(
            "the job panicked: {}",
            panic_message(payload.as_ref())
        ))),
    }
}

/// Renews the lease every third of its length until the job is done or the lease is lost, and
/// between renewals asks every second whether it still holds (a read), so that a cancel stops
/// the job within about a second (the job looks at `lost` between generations and physics
/// steps); once the worker is stopping and `stop_within` has passed, releases it.
fn heartbeat(
    db: &Database,
    settings: &WorkerSettings,
    lease: &Lease,
    lost: &AtomicBool,
    job_ended: std::sync::mpsc::Receiver<()>,
    reporter: &dyn WorkerReporter,
) {
    let period = Duration::from_secs_f64(lease.secs / 3.0);
    let (tick, ask_every) = (Duration::from_millis(100), Duration::from_secs(1));
    let (mut waited, mut unasked) = (Duration::ZERO, Duration::ZERO);
    let mut stop_asked: Option<Instant> = None;
    while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = job_ended.recv_timeout(tick) {
        waited += tick;
        if settings.stopping() {
            let asked = *stop_asked.get_or_insert_with(Instant::now);
            if asked.elapsed() >= settings.stop_within {
                // Whatever the job still writes is refused by the fence from now on.
                let _ = db.release(lease);
                lost.store(true, Ordering::SeqCst);
                return;
            }
        }
        if waited < period {
            unasked += tick;
            if unasked >= ask_every {
                unasked = Duration::ZERO;
                // A transient error is the renewal's to meet.
                if let Ok(false) = db.holds(lease) {
                    lost.store(true, Ordering::SeqCst);
                    return;
                }
            }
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
            Err(e) => reporter.line(format!(
                "{}: heartbeat of job {}: {e}",
                settings.name, lease.job.id
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clock_more_than_a_minute_off_the_database_s_is_named_with_its_skew() {
        assert_eq!(clock_warning(1_000.0, 1_000.0), None);
        assert_eq!(clock_warning(1_000.0 + CLOCK_WARN_SECS, 1_000.0), None);
        let ahead = clock_warning(1_000.0 + 1_200.0, 1_000.0).unwrap();
        assert!(ahead.contains("+1200 s off the database's"), "{ahead}");
        let behind = clock_warning(1_000.0, 1_000.0 + 90.5).unwrap();
        assert!(
            behind.contains("-90 s") || behind.contains("-91 s"),
            "{behind}"
        );
    }
}
