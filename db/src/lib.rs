//! The results database: experiments and their specs, the job queue with its leases, every
//! action the robot performed, the frames it collected, detectors, fitness histories and metrics.
//!
//! Only this crate knows SQL. The same statements run on SQLite (the default: one file, nothing
//! to install) and PostgreSQL (when workers on several machines share one queue), through sqlx's
//! `Any` driver; the schema is one text rendered for each backend (`migrations/`).
//!
//! Two rules keep the queue safe when workers die or several share one SQLite file:
//! - Every write transaction starts with `BEGIN IMMEDIATE` on SQLite, so it takes the write lock
//!   up front and waits (busy timeout) rather than failing half-way with "database is locked".
//! - Every write a job's worker makes is *fenced*: it first re-checks, in the same transaction,
//!   that the job is still running under the epoch the worker claimed it with. A claim raises the
//!   epoch, so a worker whose lease expired and was taken over (or whose job was cancelled) can
//!   no longer write anything; its transaction fails with [`DbError::LeaseLost`].
//!
//! The core is async ([`AsyncDatabase`]): an HTTP service calls it from its handlers on its own
//! runtime. [`Database`] is the blocking facade for the CLI and the workers (plain threads and
//! processes): the same methods, each driven to completion on a small runtime of its own. There
//! is one set of SQL statements, in the async methods.
//!
//! - [`connection`]: opening, the backends, migrations, the write transaction.
//! - [`queue`]: submit, claim, heartbeat, the fence, finish, cancel.
//! - [`results`]: what a job records (actions, frames, checkpoints, steps) and reads back.
//! - [`reports`]: experiments, job listings and the aggregates reports are drawn from.
//! - [`profile`]: where each step's time went, phase by phase.
//! - [`query`]: users' read-only SQL.
//! - [`service`]: what the HTTP service reads: pages, one job's parts, workers, the event log.
//! - `testing` (feature `testing`): scratch databases for test suites.

pub mod connection;
pub mod job_queue;
pub mod jobs;
pub mod phases;
pub mod query;
pub mod reports;
pub mod results;
mod schema;
pub mod service;
#[cfg(feature = "testing")]
pub mod testing;

pub use connection::{url_of, AsyncDatabase, Backend};
pub use jobs::{AttemptOutcome, Job, JobState, Lease, NewJob, Outcome};
pub use phases::{Phase, PhaseTime};
pub use query::{Table, Value};
pub use reports::{ActionGain, ActionOutcomeRow, FitnessPoint, StateCount, ValidationPoint};
pub use results::{
    ActionKind, ActionRecord, Artifact, ArtifactOwner, DetectorRecord, EvalSet, FrameRecord,
    FrameStep, Metric, MetricName, StepRecord, StoredCheckpoint, StoredDetector,
};

#[derive(Debug, thiserror::Error)]
pub enum DbError {
    #[error("database {url}")]
    Connect {
        url: String,
        #[source]
        source: sqlx::Error,
    },
    #[error("{path}: not a SQLite database (give a new file name, or an evovis results database)")]
    NotADatabase { path: String },
    #[error("database {url}: migration failed")]
    Migrate {
        url: String,
        #[source]
        source: sqlx::migrate::MigrateError,
    },
    #[error("`{0}` is not a database URL: give sqlite://FILE or postgres://…, or a file path")]
    Url(String),
    #[error("job {0} does not exist")]
    NoJob(i64),
    #[error("detector {0} does not exist")]
    NoDetector(i64),
    #[error("job {job} has no frame `{name}` at step {step}")]
    NoFrame { job: i64, step: i64, name: String },
    /// The database ended the statement at its time limit.
    #[error("the query ran past its time limit of {0} s and the database ended it")]
    TimeLimit(f64),
    /// The database did not answer a while after the limit: the statement may still run.
    #[error("the database did not end the query within 5 s of its time limit of {0} s")]
    NoAnswer(f64),
    #[error("experiment `{0}` does not exist (give its id or name)")]
    NoExperiment(String),
    #[error("job {job}: this worker's lease (epoch {epoch}) was lost: the job was taken over or cancelled")]
    LeaseLost { job: i64, epoch: i64 },
    #[error("the query connection is read-only; `{0}` would write. Use SELECT (or WITH … SELECT)")]
    ReadOnly(String),
    /// What the database said when it refused a statement: its own message, once.
    #[error("database")]
    Refused(#[source] Box<dyn sqlx::error::DatabaseError>),
    #[error("database")]
    Sql(#[source] sqlx::Error),
    #[error("cannot start the database's runtime")]
    Runtime(#[source] std::io::Error),
}

impl From<sqlx::Error> for DbError {
    fn from(e: sqlx::Error) -> Self {
        match e {
            // sqlx's own text repeats the database's message ("error returned from database:
            // X", with X as its source); keep only the database's words.
            sqlx::Error::Database(d) => DbError::Refused(d),
            other => DbError::Sql(other),
        }
    }
}

pub type Result<T> = std::result::Result<T, DbError>;

/// The blocking facade over [`AsyncDatabase`], for the CLI and workers (never call it from
/// inside an async runtime: use [`Database::core`] there).
pub struct Database {
    runtime: tokio::runtime::Runtime,
    core: AsyncDatabase,
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(DbError::Runtime)
}

impl Database {
    /// Opens (creating a SQLite file if needed) and brings the schema up to date.
    pub fn open(location: &str) -> Result<Database> {
        let runtime = runtime()?;
        let core = runtime.block_on(AsyncDatabase::open(location))?;
        Ok(Database { runtime, core })
    }

    /// Opens for reading only: SQLite in read-only mode, PostgreSQL with read-only transactions.
    pub fn open_read_only(location: &str) -> Result<Database> {
        let runtime = runtime()?;
        let core = runtime.block_on(AsyncDatabase::open_read_only(location))?;
        Ok(Database { runtime, core })
    }

    /// The async core this facade drives.
    pub fn core(&self) -> &AsyncDatabase {
        &self.core
    }

    pub fn backend(&self) -> Backend {
        self.core.backend()
    }

    pub fn url(&self) -> &str {
        self.core.url()
    }
}

/// Each listed async method of [`AsyncDatabase`], as a blocking method of [`Database`].
macro_rules! blocking {
    ($( $(#[$meta:meta])* fn $name:ident(&self $(, $arg:ident: $ty:ty)*) -> $ret:ty; )*) => {
        impl Database {
            $(
                $(#[$meta])*
                pub fn $name(&self $(, $arg: $ty)*) -> Result<$ret> {
                    self.runtime.block_on(self.core.$name($($arg),*))
                }
            )*
        }
    };
}

blocking! {
    /// See [`AsyncDatabase::submit`].
    fn submit(&self, name: &str, spec: &str, jobs: &[NewJob]) -> (i64, Vec<i64>);
    /// See [`AsyncDatabase::claim`].
    fn claim(&self, worker: &str, lease_secs: f64) -> Option<Lease>;
    /// See [`AsyncDatabase::heartbeat`].
    fn heartbeat(&self, lease: &Lease) -> ();
    /// See [`AsyncDatabase::holds`].
    fn holds(&self, lease: &Lease) -> bool;
    /// See [`AsyncDatabase::finish`].
    fn finish(&self, lease: &Lease, outcome: &Outcome) -> ();
    /// See [`AsyncDatabase::release`].
    fn release(&self, lease: &Lease) -> ();
    /// See [`AsyncDatabase::clock`].
    fn clock(&self) -> f64;
    /// See [`AsyncDatabase::hand_back`].
    fn hand_back(&self, lease: &Lease, why: Option<&str>) -> ();
    /// See [`AsyncDatabase::cancel`].
    fn cancel(&self, job: i64) -> JobState;
    /// See [`AsyncDatabase::job`].
    fn job(&self, id: i64) -> Job;
    /// See [`AsyncDatabase::jobs`].
    fn jobs(&self) -> Vec<Job>;
    /// See [`AsyncDatabase::jobs_of`].
    fn jobs_of(&self, experiment: i64) -> Vec<Job>;
    /// See [`AsyncDatabase::record_action`].
    fn record_action(&self, lease: &Lease, action: &ActionRecord, frames: &[FrameRecord], artifacts: &[Artifact]) -> ();
    /// See [`AsyncDatabase::record_frames`].
    fn record_frames(&self, lease: &Lease, frames: &[FrameRecord]) -> ();
    /// See [`AsyncDatabase::save_checkpoint`].
    fn save_checkpoint(&self, lease: &Lease, checkpoint: &StoredCheckpoint) -> ();
    /// See [`AsyncDatabase::record_step`].
    fn record_step(&self, lease: &Lease, record: &StepRecord) -> ();
    /// See [`AsyncDatabase::record_phases`].
    fn record_phases(&self, lease: &Lease, step: i64, phases: &[(Phase, f64)]) -> ();
    /// See [`AsyncDatabase::phases`].
    fn phases(&self, job: i64) -> Vec<PhaseTime>;
    /// See [`AsyncDatabase::experiment_phases`].
    fn experiment_phases(&self, experiment: i64) -> Vec<(Phase, f64)>;
    /// See [`AsyncDatabase::actions`].
    fn actions(&self, job: i64) -> Vec<ActionRecord>;
    /// See [`AsyncDatabase::frames`].
    fn frames(&self, job: i64) -> Vec<FrameRecord>;
    /// See [`AsyncDatabase::step_frames`].
    fn step_frames(&self, job: i64, step: FrameStep) -> Vec<FrameRecord>;
    /// See [`AsyncDatabase::checkpoints`].
    fn checkpoints(&self, job: i64) -> Vec<StoredCheckpoint>;
    /// See [`AsyncDatabase::detector`].
    fn detector(&self, id: i64) -> StoredDetector;
    /// See [`AsyncDatabase::counts`].
    fn counts(&self) -> Vec<StateCount>;
    /// See [`AsyncDatabase::experiment`].
    fn experiment(&self, key: &str) -> (i64, String);
    /// See [`AsyncDatabase::action_gains`].
    fn action_gains(&self, experiment: i64) -> Vec<ActionGain>;
    /// See [`AsyncDatabase::validation_curves`].
    fn validation_curves(&self, experiment: i64) -> Vec<ValidationPoint>;
    /// See [`AsyncDatabase::action_outcomes`].
    fn action_outcomes(&self, experiment: i64) -> Vec<ActionOutcomeRow>;
    /// See [`AsyncDatabase::fitness_curves`].
    fn fitness_curves(&self, experiment: i64) -> Vec<FitnessPoint>;
    /// See [`AsyncDatabase::generations`].
    fn generations(&self, job: i64) -> Vec<(String, i64, i64)>;
    /// See [`AsyncDatabase::row_counts`].
    fn row_counts(&self, job: i64) -> Vec<(String, i64)>;
    /// See [`AsyncDatabase::query`].
    fn query(&self, sql: &str) -> Table;
    /// See [`AsyncDatabase::query_limited`].
    fn query_limited(&self, sql: &str, max_rows: usize, time_limit: std::time::Duration) -> (Table, bool);
    /// See [`AsyncDatabase::record_artifact`].
    fn record_artifact(&self, owner: ArtifactOwner, name: &str, artifact: &Artifact) -> ();
    /// See [`AsyncDatabase::artifacts_of`].
    fn artifacts_of(&self, owner: ArtifactOwner) -> Vec<(String, Artifact)>;
    /// See [`AsyncDatabase::named_artifacts`].
    fn named_artifacts(&self) -> Vec<service::NamedArtifact>;
}

#[cfg(feature = "testing")]
blocking! {
    /// See [`AsyncDatabase::execute_unchecked`].
    fn execute_unchecked(&self, sql: &str) -> u64;
}
