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
//! The API is blocking: callers are plain threads and processes; a small Tokio runtime inside
//! drives sqlx.

mod query;
mod schema;

pub use query::{Table, Value};

use serde::{Deserialize, Serialize};
use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::{AnyPool, Row};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

#[derive(Debug, thiserror::Error)]
pub enum DbError {
    #[error("database {url}: {source}")]
    Connect { url: String, source: sqlx::Error },
    #[error("database {url}: migration failed: {source}")]
    Migrate {
        url: String,
        source: sqlx::migrate::MigrateError,
    },
    #[error("`{0}` is not a database URL: give sqlite://FILE or postgres://…, or a file path")]
    Url(String),
    #[error("job {0} does not exist")]
    NoJob(i64),
    #[error("detector {0} does not exist")]
    NoDetector(i64),
    #[error("experiment `{0}` does not exist (give its id or name)")]
    NoExperiment(String),
    #[error("job {job}: this worker's lease (epoch {epoch}) was lost: the job was taken over or cancelled")]
    LeaseLost { job: i64, epoch: i64 },
    #[error("the query connection is read-only; `{0}` would write. Use SELECT (or WITH … SELECT)")]
    ReadOnly(String),
    #[error("database: {0}")]
    Sql(#[from] sqlx::Error),
}

pub type Result<T> = std::result::Result<T, DbError>;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// A connection pool to the results database, with a runtime to drive it.
pub struct Database {
    runtime: tokio::runtime::Runtime,
    pool: AnyPool,
    backend: Backend,
    url: String,
}

/// Seconds since the Unix epoch.
pub fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// A database URL from what a user typed: a URL as it is, a plain path as a SQLite file.
pub fn url_of(location: &str) -> String {
    if location.contains("://") || location.starts_with("sqlite:") {
        location.to_string()
    } else {
        format!("sqlite://{location}")
    }
}

fn backend_of(url: &str) -> Result<Backend> {
    if url.starts_with("sqlite:") {
        Ok(Backend::Sqlite)
    } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Backend::Postgres)
    } else {
        Err(DbError::Url(url.to_string()))
    }
}

fn with_param(url: &str, param: &str) -> String {
    let sep = if url.contains('?') { '&' } else { '?' };
    format!("{url}{sep}{param}")
}

/// A job as submitted.
#[derive(Clone, Debug)]
pub struct NewJob {
    pub label: String,
    pub scene: String,
    pub strategy: String,
    pub label_source: String,
    pub seed: u64,
    /// The job's own spec (JSON).
    pub spec: String,
    pub priority: i64,
    pub max_attempts: i64,
}

/// A job as the queue holds it.
#[derive(Clone, Debug, Serialize)]
pub struct Job {
    pub id: i64,
    pub experiment_id: i64,
    pub label: String,
    pub scene: String,
    pub strategy: String,
    pub label_source: String,
    pub seed: i64,
    pub spec: String,
    pub priority: i64,
    pub state: String,
    pub attempts: i64,
    pub max_attempts: i64,
    pub epoch: i64,
    pub lease_owner: Option<String>,
    pub lease_expires: Option<f64>,
    pub progress: Option<String>,
    pub error: Option<String>,
    pub created_at: f64,
    pub finished_at: Option<f64>,
}

/// The right to work on one job, for as long as the lease is renewed.
#[derive(Clone, Debug)]
pub struct Lease {
    pub job: Job,
    pub epoch: i64,
    pub attempt_id: i64,
    pub worker: String,
    pub secs: f64,
}

/// One action performed, as recorded.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ActionRecord {
    pub step: i64,
    pub name: String,
    pub kind: String,
    pub parameters: String,
    pub succeeded: bool,
    pub detail: String,
    pub target_moved: f64,
    pub frames: i64,
    pub recording: Option<String>,
}

/// One collected frame: PNG bytes of the image and of its labels.
#[derive(Clone, Debug)]
pub struct FrameRecord {
    pub step: i64,
    pub name: String,
    pub image_png: Vec<u8>,
    pub labels_png: Vec<u8>,
    pub info: String,
}

/// One score.
#[derive(Clone, Debug)]
pub struct Metric {
    pub target: String,
    pub eval_set: String,
    pub name: String,
    pub value: f64,
}

/// A detector kept after a step.
#[derive(Clone, Debug)]
pub struct DetectorRecord {
    pub target: String,
    pub genome_hash: String,
    pub genome: String,
    pub rust: String,
}

/// Everything one finished step writes, in one transaction.
#[derive(Clone, Debug, Default)]
pub struct StepRecord {
    pub step: i64,
    pub metrics: Vec<Metric>,
    pub detectors: Vec<DetectorRecord>,
    /// (target, generation, fitness) of the step's evolution.
    pub fitness: Vec<(String, i64, f64)>,
    /// The loop's resume point after this step.
    pub progress: String,
}

/// A stored detector.
#[derive(Clone, Debug)]
pub struct StoredDetector {
    pub id: i64,
    pub job_id: i64,
    pub target: String,
    pub step: i64,
    pub genome: String,
    pub rust: String,
}

/// How an attempt ended.
#[derive(Clone, Debug)]
pub enum Outcome {
    Succeeded,
    /// Failed with this error; retried after `backoff_secs` × 2^(attempts − 1) while attempts
    /// remain.
    Failed {
        error: String,
        backoff_secs: f64,
    },
}

impl Database {
    /// Opens (creating a SQLite file if needed) and brings the schema up to date.
    pub fn open(location: &str) -> Result<Database> {
        let url = url_of(location);
        let backend = backend_of(&url)?;
        let connect_url = match backend {
            Backend::Sqlite => with_param(&url, "mode=rwc"),
            Backend::Postgres => url.clone(),
        };
        let db = Self::connect(&url, &connect_url, backend, false)?;
        db.migrate()?;
        Ok(db)
    }

    /// Opens for reading only: SQLite in read-only mode, PostgreSQL with read-only transactions.
    pub fn open_read_only(location: &str) -> Result<Database> {
        let url = url_of(location);
        let backend = backend_of(&url)?;
        let connect_url = match backend {
            Backend::Sqlite => with_param(&url, "mode=ro"),
            Backend::Postgres => url.clone(),
        };
        Self::connect(&url, &connect_url, backend, true)
    }

    fn connect(
        url: &str,
        connect_url: &str,
        backend: Backend,
        read_only: bool,
    ) -> Result<Database> {
        sqlx::any::install_default_drivers();
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(|e| DbError::Sql(sqlx::Error::Io(e)))?;
        let pool = runtime
            .block_on(
                AnyPoolOptions::new()
                    .max_connections(4)
                    .acquire_timeout(Duration::from_secs(120))
                    .after_connect(move |conn, _| {
                        Box::pin(async move {
                            use sqlx::Executor;
                            match backend {
                                Backend::Sqlite => {
                                    // WAL lets readers work while one writer writes; the busy
                                    // timeout makes a second writer wait instead of failing.
                                    if !read_only {
                                        conn.execute("PRAGMA journal_mode = WAL").await?;
                                    }
                                    conn.execute("PRAGMA busy_timeout = 60000").await?;
                                    conn.execute("PRAGMA foreign_keys = ON").await?;
                                    conn.execute("PRAGMA synchronous = NORMAL").await?;
                                }
                                Backend::Postgres => {
                                    if read_only {
                                        conn.execute(
                                            "SET SESSION CHARACTERISTICS AS TRANSACTION READ ONLY",
                                        )
                                        .await?;
                                    }
                                }
                            }
                            Ok(())
                        })
                    })
                    .connect(connect_url),
            )
            .map_err(|source| DbError::Connect {
                url: url.to_string(),
                source,
            })?;
        Ok(Database {
            runtime,
            pool,
            backend,
            url: url.to_string(),
        })
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub fn url(&self) -> &str {
        &self.url
    }

    fn migrate(&self) -> Result<()> {
        // Workers starting together on one SQLite file may race to create the schema (SQLite
        // migrations take no lock); the loser sees "already exists" and tries again, by which
        // time the winner's migration is recorded.
        let mut tries = 0;
        loop {
            let migrator = self
                .runtime
                .block_on(sqlx::migrate::Migrator::new(schema::Migrations(
                    self.backend,
                )))
                .map_err(|source| DbError::Migrate {
                    url: self.url.clone(),
                    source,
                })?;
            match self.runtime.block_on(migrator.run(&self.pool)) {
                Ok(()) => return Ok(()),
                Err(_) if tries < 5 => {
                    tries += 1;
                    std::thread::sleep(Duration::from_millis(200 * tries));
                }
                Err(source) => {
                    return Err(DbError::Migrate {
                        url: self.url.clone(),
                        source,
                    })
                }
            }
        }
    }

    fn begin_write(
        &self,
    ) -> impl std::future::Future<
        Output = std::result::Result<sqlx::Transaction<'static, sqlx::Any>, sqlx::Error>,
    > + '_ {
        let statement = match self.backend {
            Backend::Sqlite => "BEGIN IMMEDIATE",
            Backend::Postgres => "BEGIN",
        };
        self.pool.begin_with(statement)
    }

    /// Records an experiment and its jobs (queued), in one transaction.
    pub fn submit(&self, name: &str, spec: &str, jobs: &[NewJob]) -> Result<(i64, Vec<i64>)> {
        self.runtime.block_on(async {
            let mut tx = self.begin_write().await?;
            let now = now();
            let experiment: i64 = sqlx::query(
                "INSERT INTO experiments (name, spec, created_at) VALUES ($1, $2, $3) RETURNING id",
            )
            .bind(name)
            .bind(spec)
            .bind(now)
            .fetch_one(&mut *tx)
            .await?
            .try_get(0)?;
            let mut ids = Vec::new();
            for j in jobs {
                let id: i64 = sqlx::query(
                    "INSERT INTO jobs (experiment_id, label, scene, strategy, label_source, seed, \
                     spec, priority, state, max_attempts, not_before, created_at) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, 'queued', $9, $10, $10) RETURNING id",
                )
                .bind(experiment)
                .bind(&j.label)
                .bind(&j.scene)
                .bind(&j.strategy)
                .bind(&j.label_source)
                .bind(j.seed as i64)
                .bind(&j.spec)
                .bind(j.priority)
                .bind(j.max_attempts)
                .bind(now)
                .fetch_one(&mut *tx)
                .await?
                .try_get(0)?;
                ids.push(id);
            }
            tx.commit().await?;
            Ok((experiment, ids))
        })
    }

    /// Claims the most urgent job that is queued (and past its backoff) or whose lease has
    /// expired. The claim raises the job's epoch, which fences out any earlier holder.
    pub fn claim(&self, worker: &str, lease_secs: f64) -> Result<Option<Lease>> {
        self.runtime.block_on(async {
            loop {
                let mut tx = self.begin_write().await?;
                let now = now();
                let candidate = sqlx::query(
                    "SELECT id, epoch, attempts, max_attempts, state FROM jobs \
                     WHERE (state = 'queued' AND not_before <= $1) \
                        OR (state = 'running' AND lease_expires < $1) \
                     ORDER BY priority DESC, id LIMIT 1",
                )
                .bind(now)
                .fetch_optional(&mut *tx)
                .await?;
                let Some(row) = candidate else {
                    tx.commit().await?;
                    return Ok(None);
                };
                let id: i64 = row.try_get(0)?;
                let epoch: i64 = row.try_get(1)?;
                let attempts: i64 = row.try_get(2)?;
                let max_attempts: i64 = row.try_get(3)?;
                let state: String = row.try_get(4)?;
                if state == "running" {
                    // The holder died (or stalled past its lease): its attempt is lost.
                    sqlx::query(
                        "UPDATE attempts SET ended_at = $1, outcome = 'lost', \
                         error = 'the lease expired' WHERE job_id = $2 AND epoch = $3",
                    )
                    .bind(now)
                    .bind(id)
                    .bind(epoch)
                    .execute(&mut *tx)
                    .await?;
                    if attempts >= max_attempts {
                        sqlx::query(
                            "UPDATE jobs SET state = 'failed', epoch = epoch + 1, \
                             lease_owner = NULL, lease_expires = NULL, finished_at = $1, \
                             error = 'its worker stopped renewing the lease, and no attempts \
                             remain' WHERE id = $2 AND epoch = $3",
                        )
                        .bind(now)
                        .bind(id)
                        .bind(epoch)
                        .execute(&mut *tx)
                        .await?;
                        tx.commit().await?;
                        continue;
                    }
                }
                let updated = sqlx::query(
                    "UPDATE jobs SET state = 'running', epoch = epoch + 1, attempts = attempts + 1, \
                     lease_owner = $1, lease_expires = $2 WHERE id = $3 AND epoch = $4",
                )
                .bind(worker)
                .bind(now + lease_secs)
                .bind(id)
                .bind(epoch)
                .execute(&mut *tx)
                .await?;
                if updated.rows_affected() != 1 {
                    // Another worker (on PostgreSQL) claimed it first: look again.
                    tx.rollback().await?;
                    continue;
                }
                let attempt_id: i64 = sqlx::query(
                    "INSERT INTO attempts (job_id, epoch, worker, started_at) \
                     VALUES ($1, $2, $3, $4) RETURNING id",
                )
                .bind(id)
                .bind(epoch + 1)
                .bind(worker)
                .bind(now)
                .fetch_one(&mut *tx)
                .await?
                .try_get(0)?;
                let job = job_in(&mut *tx, id).await?;
                tx.commit().await?;
                return Ok(Some(Lease {
                    job,
                    epoch: epoch + 1,
                    attempt_id,
                    worker: worker.to_string(),
                    secs: lease_secs,
                }));
            }
        })
    }

    /// Renews the lease; `LeaseLost` if the job was taken over or cancelled.
    pub fn heartbeat(&self, lease: &Lease) -> Result<()> {
        self.fenced(lease, |_| Box::pin(async { Ok(()) }))
    }

    /// Runs `writes` in one write transaction after checking (and renewing) the lease.
    fn fenced<F>(&self, lease: &Lease, writes: F) -> Result<()>
    where
        F: for<'c> FnOnce(
            &'c mut sqlx::AnyConnection,
        ) -> std::pin::Pin<
            Box<dyn std::future::Future<Output = std::result::Result<(), sqlx::Error>> + Send + 'c>,
        >,
    {
        self.runtime.block_on(async {
            let mut tx = self.begin_write().await?;
            let fence = sqlx::query(
                "UPDATE jobs SET lease_expires = $1 \
                 WHERE id = $2 AND epoch = $3 AND state = 'running'",
            )
            .bind(now() + lease.secs)
            .bind(lease.job.id)
            .bind(lease.epoch)
            .execute(&mut *tx)
            .await?;
            if fence.rows_affected() != 1 {
                tx.rollback().await?;
                return Err(DbError::LeaseLost {
                    job: lease.job.id,
                    epoch: lease.epoch,
                });
            }
            writes(&mut *tx).await?;
            tx.commit().await?;
            Ok(())
        })
    }

    /// Records an action and the frames it yielded.
    pub fn record_action(
        &self,
        lease: &Lease,
        action: &ActionRecord,
        frames: &[FrameRecord],
    ) -> Result<()> {
        let attempt = lease.attempt_id;
        let job = lease.job.id;
        let action = action.clone();
        let frames = frames.to_vec();
        self.fenced(lease, move |c| {
            Box::pin(async move {
                sqlx::query(
                    "INSERT INTO actions (job_id, step, attempt_id, name, kind, parameters, \
                     succeeded, detail, target_moved, frames, recording) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11)",
                )
                .bind(job)
                .bind(action.step)
                .bind(attempt)
                .bind(&action.name)
                .bind(&action.kind)
                .bind(&action.parameters)
                .bind(action.succeeded as i64)
                .bind(&action.detail)
                .bind(action.target_moved)
                .bind(action.frames)
                .bind(&action.recording)
                .execute(&mut *c)
                .await?;
                insert_frames(c, job, &frames).await
            })
        })
    }

    /// Stores frames that no action row accounts for (the validation views).
    pub fn record_frames(&self, lease: &Lease, frames: &[FrameRecord]) -> Result<()> {
        let job = lease.job.id;
        let frames = frames.to_vec();
        self.fenced(lease, move |c| {
            Box::pin(async move { insert_frames(c, job, &frames).await })
        })
    }

    /// Keeps the evolver's checkpoint for one target in the step in progress.
    pub fn save_checkpoint(
        &self,
        lease: &Lease,
        target: &str,
        step: i64,
        generation: i64,
        checkpoint: &str,
    ) -> Result<()> {
        let job = lease.job.id;
        let (target, checkpoint) = (target.to_string(), checkpoint.to_string());
        self.fenced(lease, move |c| {
            Box::pin(async move {
                sqlx::query("DELETE FROM checkpoints WHERE job_id = $1 AND target = $2")
                    .bind(job)
                    .bind(&target)
                    .execute(&mut *c)
                    .await?;
                sqlx::query(
                    "INSERT INTO checkpoints (job_id, target, step, generation, checkpoint) \
                     VALUES ($1, $2, $3, $4, $5)",
                )
                .bind(job)
                .bind(&target)
                .bind(step)
                .bind(generation)
                .bind(&checkpoint)
                .execute(&mut *c)
                .await?;
                Ok(())
            })
        })
    }

    /// Records a finished step: its metrics, detectors, fitness history and the new resume
    /// point. Rows already there for this step are left as they are (a retried step writes
    /// nothing twice).
    pub fn record_step(&self, lease: &Lease, record: &StepRecord) -> Result<()> {
        let (job, attempt) = (lease.job.id, lease.attempt_id);
        let record = record.clone();
        let conflict = "ON CONFLICT DO NOTHING";
        self.fenced(lease, move |c| {
            Box::pin(async move {
                for m in &record.metrics {
                    sqlx::query(&format!(
                        "INSERT INTO metrics (job_id, target, eval_set, step, name, value, \
                         attempt_id) VALUES ($1, $2, $3, $4, $5, $6, $7) {conflict}"
                    ))
                    .bind(job)
                    .bind(&m.target)
                    .bind(&m.eval_set)
                    .bind(record.step)
                    .bind(&m.name)
                    .bind(m.value)
                    .bind(attempt)
                    .execute(&mut *c)
                    .await?;
                }
                for d in &record.detectors {
                    sqlx::query(&format!(
                        "INSERT INTO detectors (job_id, attempt_id, target, step, genome_hash, \
                         genome, rust) VALUES ($1, $2, $3, $4, $5, $6, $7) {conflict}"
                    ))
                    .bind(job)
                    .bind(attempt)
                    .bind(&d.target)
                    .bind(record.step)
                    .bind(&d.genome_hash)
                    .bind(&d.genome)
                    .bind(&d.rust)
                    .execute(&mut *c)
                    .await?;
                }
                for (target, generation, fitness) in &record.fitness {
                    sqlx::query(&format!(
                        "INSERT INTO fitness (job_id, target, step, generation, fitness) \
                         VALUES ($1, $2, $3, $4, $5) {conflict}"
                    ))
                    .bind(job)
                    .bind(target)
                    .bind(record.step)
                    .bind(generation)
                    .bind(fitness)
                    .execute(&mut *c)
                    .await?;
                }
                sqlx::query("DELETE FROM checkpoints WHERE job_id = $1")
                    .bind(job)
                    .execute(&mut *c)
                    .await?;
                sqlx::query("UPDATE jobs SET progress = $1 WHERE id = $2")
                    .bind(&record.progress)
                    .bind(job)
                    .execute(&mut *c)
                    .await?;
                Ok(())
            })
        })
    }

    /// Ends the attempt: the job succeeds, is queued again with backoff, or fails for good.
    pub fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<()> {
        let (job, attempt) = (lease.job.id, lease.attempt_id);
        let tried = lease.job.attempts;
        let attempts_left = tried < lease.job.max_attempts;
        let outcome = outcome.clone();
        self.fenced(lease, move |c| {
            Box::pin(async move {
                let now = now();
                let (state, attempt_outcome, error, not_before) = match &outcome {
                    Outcome::Succeeded => ("succeeded", "succeeded", None, now),
                    Outcome::Failed {
                        error,
                        backoff_secs,
                    } if attempts_left => {
                        let wait = backoff_secs * 2f64.powi((tried - 1).max(0) as i32);
                        ("queued", "retry", Some(error.clone()), now + wait)
                    }
                    Outcome::Failed { error, .. } => ("failed", "failed", Some(error.clone()), now),
                };
                // (No NULL float is bound: sqlx's Any driver sends PostgreSQL a wrong type.)
                sqlx::query(
                    "UPDATE jobs SET state = $1, error = $2, not_before = $3, \
                     finished_at = CASE WHEN $1 = 'queued' THEN NULL ELSE $4 END, \
                     lease_owner = NULL, lease_expires = NULL WHERE id = $5",
                )
                .bind(state)
                .bind(&error)
                .bind(not_before)
                .bind(now)
                .bind(job)
                .execute(&mut *c)
                .await?;
                sqlx::query(
                    "UPDATE attempts SET ended_at = $1, outcome = $2, error = $3 WHERE id = $4",
                )
                .bind(now)
                .bind(attempt_outcome)
                .bind(&error)
                .bind(attempt)
                .execute(&mut *c)
                .await?;
                Ok(())
            })
        })
    }

    /// Cancels a job: a queued one never starts, a running one loses its lease (its worker
    /// stops at its next write). Returns the state it was in.
    pub fn cancel(&self, job: i64) -> Result<String> {
        self.runtime.block_on(async {
            let mut tx = self.begin_write().await?;
            let state: Option<String> = sqlx::query("SELECT state FROM jobs WHERE id = $1")
                .bind(job)
                .fetch_optional(&mut *tx)
                .await?
                .map(|r| r.try_get(0))
                .transpose()?;
            let Some(state) = state else {
                return Err(DbError::NoJob(job));
            };
            if state == "queued" || state == "running" {
                let now = now();
                sqlx::query(
                    "UPDATE attempts SET ended_at = $1, outcome = 'cancelled' \
                     WHERE job_id = $2 AND ended_at IS NULL",
                )
                .bind(now)
                .bind(job)
                .execute(&mut *tx)
                .await?;
                sqlx::query(
                    "UPDATE jobs SET state = 'cancelled', epoch = epoch + 1, lease_owner = NULL, \
                     lease_expires = NULL, finished_at = $1 WHERE id = $2",
                )
                .bind(now)
                .bind(job)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
            Ok(state)
        })
    }

    pub fn job(&self, id: i64) -> Result<Job> {
        self.runtime.block_on(async {
            let mut c = self.pool.acquire().await?;
            job_in(&mut c, id).await
        })
    }

    /// All jobs, newest experiment first.
    pub fn jobs(&self) -> Result<Vec<Job>> {
        self.runtime.block_on(async {
            let rows = sqlx::query(&format!("{JOB_COLUMNS} ORDER BY id"))
                .fetch_all(&self.pool)
                .await?;
            rows.iter().map(job_from).collect::<Result<_>>()
        })
    }

    /// Job counts by state.
    pub fn counts(&self) -> Result<Vec<(String, i64)>> {
        self.rows(
            "SELECT state, COUNT(*) FROM jobs GROUP BY state ORDER BY state",
            |r| Ok((r.try_get(0)?, r.try_get(1)?)),
        )
    }

    /// The actions a job performed, in order.
    pub fn actions(&self, job: i64) -> Result<Vec<ActionRecord>> {
        self.runtime.block_on(async {
            let rows = sqlx::query(
                "SELECT step, name, kind, parameters, succeeded, detail, target_moved, frames, \
                 recording FROM actions WHERE job_id = $1 ORDER BY step",
            )
            .bind(job)
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| {
                    Ok(ActionRecord {
                        step: r.try_get(0)?,
                        name: r.try_get(1)?,
                        kind: r.try_get(2)?,
                        parameters: r.try_get(3)?,
                        succeeded: r.try_get::<i64, _>(4)? != 0,
                        detail: r.try_get(5)?,
                        target_moved: r.try_get(6)?,
                        frames: r.try_get(7)?,
                        recording: r.try_get(8)?,
                    })
                })
                .collect()
        })
    }

    /// The frames a job collected, in step order.
    pub fn frames(&self, job: i64) -> Result<Vec<FrameRecord>> {
        self.runtime.block_on(async {
            let rows = sqlx::query(
                "SELECT step, name, image, labels, info FROM frames WHERE job_id = $1 \
                 ORDER BY step, name",
            )
            .bind(job)
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| {
                    Ok(FrameRecord {
                        step: r.try_get(0)?,
                        name: r.try_get(1)?,
                        image_png: r.try_get(2)?,
                        labels_png: r.try_get(3)?,
                        info: r.try_get(4)?,
                    })
                })
                .collect()
        })
    }

    /// The checkpoints kept for a job's step in progress: (target, step, checkpoint JSON).
    pub fn checkpoints(&self, job: i64) -> Result<Vec<(String, i64, String)>> {
        self.runtime.block_on(async {
            let rows = sqlx::query(
                "SELECT target, step, checkpoint FROM checkpoints WHERE job_id = $1 ORDER BY target",
            )
            .bind(job)
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| Ok((r.try_get(0)?, r.try_get(1)?, r.try_get(2)?)))
                .collect()
        })
    }

    pub fn detector(&self, id: i64) -> Result<StoredDetector> {
        self.runtime.block_on(async {
            let row = sqlx::query(
                "SELECT id, job_id, target, step, genome, rust FROM detectors WHERE id = $1",
            )
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or(DbError::NoDetector(id))?;
            Ok(StoredDetector {
                id: row.try_get(0)?,
                job_id: row.try_get(1)?,
                target: row.try_get(2)?,
                step: row.try_get(3)?,
                genome: row.try_get(4)?,
                rust: row.try_get(5)?,
            })
        })
    }

    /// An experiment's id, from its id or its (latest) name.
    pub fn experiment(&self, key: &str) -> Result<(i64, String)> {
        self.runtime.block_on(async {
            let row =
                match key.parse::<i64>() {
                    Ok(id) => {
                        sqlx::query("SELECT id, name FROM experiments WHERE id = $1")
                            .bind(id)
                            .fetch_optional(&self.pool)
                            .await?
                    }
                    Err(_) => sqlx::query(
                        "SELECT id, name FROM experiments WHERE name = $1 ORDER BY id DESC LIMIT 1",
                    )
                    .bind(key)
                    .fetch_optional(&self.pool)
                    .await?,
                };
            let row = row.ok_or_else(|| DbError::NoExperiment(key.to_string()))?;
            Ok((row.try_get(0)?, row.try_get(1)?))
        })
    }

    /// (job, action, improvement) for every action an experiment's jobs performed, averaged
    /// over targets; see the `action_gains` view.
    pub fn action_gains(&self, experiment: i64) -> Result<Vec<(i64, String, f64)>> {
        self.rows_with(
            "SELECT job_id, action, AVG(improvement) FROM action_gains WHERE experiment_id = $1 \
             GROUP BY job_id, step, action ORDER BY job_id, step",
            experiment,
            |r| Ok((r.try_get(0)?, r.try_get(1)?, r.try_get(2)?)),
        )
    }

    /// (job, strategy, seed, step, validation MCC averaged over targets) of an experiment.
    pub fn validation_curves(&self, experiment: i64) -> Result<Vec<(i64, String, i64, i64, f64)>> {
        self.rows_with(
            "SELECT j.id, j.strategy, j.seed, m.step, AVG(m.value) FROM metrics m \
             JOIN jobs j ON j.id = m.job_id WHERE j.experiment_id = $1 \
             AND m.eval_set = 'validation' AND m.name = 'mcc' \
             GROUP BY j.id, j.strategy, j.seed, m.step ORDER BY j.id, m.step",
            experiment,
            |r| {
                Ok((
                    r.try_get(0)?,
                    r.try_get(1)?,
                    r.try_get(2)?,
                    r.try_get(3)?,
                    r.try_get(4)?,
                ))
            },
        )
    }

    /// (job, target, generation, fitness) of an experiment's evolution runs.
    pub fn fitness_curves(&self, experiment: i64) -> Result<Vec<(i64, String, i64, f64)>> {
        self.rows_with(
            "SELECT f.job_id, f.target, f.generation, f.fitness FROM fitness f \
             JOIN jobs j ON j.id = f.job_id WHERE j.experiment_id = $1 \
             ORDER BY f.job_id, f.target, f.generation",
            experiment,
            |r| Ok((r.try_get(0)?, r.try_get(1)?, r.try_get(2)?, r.try_get(3)?)),
        )
    }

    /// How many rows each table holds for one job (for checking that nothing was lost or
    /// written twice).
    pub fn row_counts(&self, job: i64) -> Result<Vec<(String, i64)>> {
        let mut out = Vec::new();
        for table in [
            "actions",
            "frames",
            "detectors",
            "fitness",
            "metrics",
            "attempts",
        ] {
            let n = self.rows_with(
                &format!("SELECT COUNT(*) FROM {table} WHERE job_id = $1"),
                job,
                |r| r.try_get::<i64, _>(0).map_err(DbError::from),
            )?;
            out.push((table.to_string(), n[0]));
        }
        Ok(out)
    }

    fn rows<T>(&self, sql: &str, f: impl Fn(&AnyRow) -> Result<T>) -> Result<Vec<T>> {
        self.runtime.block_on(async {
            let rows = sqlx::query(sql).fetch_all(&self.pool).await?;
            rows.iter().map(f).collect()
        })
    }

    fn rows_with<T>(&self, sql: &str, id: i64, f: impl Fn(&AnyRow) -> Result<T>) -> Result<Vec<T>> {
        self.runtime.block_on(async {
            let rows = sqlx::query(sql).bind(id).fetch_all(&self.pool).await?;
            rows.iter().map(f).collect()
        })
    }
}

async fn insert_frames(
    c: &mut sqlx::AnyConnection,
    job: i64,
    frames: &[FrameRecord],
) -> std::result::Result<(), sqlx::Error> {
    for f in frames {
        sqlx::query(
            "INSERT INTO frames (job_id, step, name, image, labels, info) \
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(job)
        .bind(f.step)
        .bind(&f.name)
        .bind(&f.image_png)
        .bind(&f.labels_png)
        .bind(&f.info)
        .execute(&mut *c)
        .await?;
    }
    Ok(())
}

const JOB_COLUMNS: &str = "SELECT id, experiment_id, label, scene, strategy, label_source, seed, \
     spec, priority, state, attempts, max_attempts, epoch, lease_owner, lease_expires, progress, \
     error, created_at, finished_at FROM jobs";

async fn job_in(c: &mut sqlx::AnyConnection, id: i64) -> Result<Job> {
    let row = sqlx::query(&format!("{JOB_COLUMNS} WHERE id = $1"))
        .bind(id)
        .fetch_optional(c)
        .await?
        .ok_or(DbError::NoJob(id))?;
    job_from(&row)
}

fn job_from(r: &AnyRow) -> Result<Job> {
    Ok(Job {
        id: r.try_get(0)?,
        experiment_id: r.try_get(1)?,
        label: r.try_get(2)?,
        scene: r.try_get(3)?,
        strategy: r.try_get(4)?,
        label_source: r.try_get(5)?,
        seed: r.try_get(6)?,
        spec: r.try_get(7)?,
        priority: r.try_get(8)?,
        state: r.try_get(9)?,
        attempts: r.try_get(10)?,
        max_attempts: r.try_get(11)?,
        epoch: r.try_get(12)?,
        lease_owner: r.try_get(13)?,
        lease_expires: r.try_get(14)?,
        progress: r.try_get(15)?,
        error: r.try_get(16)?,
        created_at: r.try_get(17)?,
        finished_at: r.try_get(18)?,
    })
}

/// A fresh, empty PostgreSQL database beside the one `base_url` names, for tests and trial
/// runs; returns its URL.
pub fn scratch_postgres(base_url: &str, name: &str) -> Result<String> {
    use sqlx::migrate::MigrateDatabase;
    sqlx::any::install_default_drivers();
    let (server, _) = base_url
        .rsplit_once('/')
        .ok_or_else(|| DbError::Url(base_url.to_string()))?;
    let url = format!("{server}/{name}");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| DbError::Sql(sqlx::Error::Io(e)))?;
    runtime.block_on(async {
        if sqlx::Any::database_exists(&url).await? {
            sqlx::Any::force_drop_database(&url).await?;
        }
        sqlx::Any::create_database(&url).await
    })?;
    Ok(url)
}

/// The databases a test suite should run against: a SQLite file in `dir`, and a scratch
/// PostgreSQL database when `EVOVIS_TEST_POSTGRES_URL` names a server. Without it the
/// PostgreSQL half says loudly that it did not run, and fails under CI (`CI` set), where it
/// must run.
pub fn test_databases(dir: &std::path::Path, name: &str) -> Vec<String> {
    let mut urls = vec![format!(
        "sqlite://{}",
        dir.join(format!("{name}.db")).display()
    )];
    match std::env::var("EVOVIS_TEST_POSTGRES_URL") {
        Ok(base) => {
            let scratch = format!("evovis_{name}_{}", std::process::id());
            urls.push(scratch_postgres(&base, &scratch).expect("a scratch PostgreSQL database"));
        }
        Err(_) => {
            eprintln!(
                "NOTE: the PostgreSQL half of `{name}` did NOT run: set EVOVIS_TEST_POSTGRES_URL \
                 (e.g. postgres://postgres@127.0.0.1:5432/test) to run it"
            );
            assert!(
                std::env::var_os("CI").is_none(),
                "under CI the PostgreSQL tests must run: EVOVIS_TEST_POSTGRES_URL is not set"
            );
        }
    }
    urls
}
