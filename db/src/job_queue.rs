//! The job queue: submitting jobs, claiming them under a lease, renewing it, the fence every
//! write of a job passes, and how an attempt ends.

use crate::{AsyncDatabase, Backend, DbError, Result};
use serde::{Deserialize, Serialize};
use sqlx::Row;

/// Where a job is in its life. Stored as its snake_case name.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    strum::EnumString,
    strum::IntoStaticStr,
    strum::Display,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobState {
    pub fn as_str(self) -> &'static str {
        self.into()
    }
    /// Queued or running: work remains.
    pub fn is_open(self) -> bool {
        matches!(self, JobState::Queued | JobState::Running)
    }
}

/// How one attempt at a job ended. Stored as its snake_case name.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::EnumString,
    strum::IntoStaticStr,
    strum::Display,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum AttemptOutcome {
    Succeeded,
    Failed,
    /// Failed, and the job was queued again.
    Retry,
    /// Its worker stopped renewing the lease, and another took the job over.
    Lost,
    Cancelled,
    /// Its worker was asked to stop and handed the job back; the attempt does not count.
    Released,
}

impl AttemptOutcome {
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// A stored name that is not one of its enum's.
#[derive(Debug, thiserror::Error)]
#[error("`{value}` is not a {what}")]
pub struct UnknownName {
    what: &'static str,
    value: String,
}

/// `TryFrom<String>` by the enum's stored names, for rows that carry the enum (`#[sqlx(try_from
/// = "String")]`): a name that is not the enum's is an error naming it.
macro_rules! stored_name {
    ($($enum:ty: $what:literal),* $(,)?) => {$(
        impl TryFrom<String> for $enum {
            type Error = UnknownName;
            fn try_from(value: String) -> std::result::Result<Self, UnknownName> {
                value.parse().map_err(|_| UnknownName { what: $what, value })
            }
        }
    )*};
}

stored_name!(
    JobState: "job state",
    AttemptOutcome: "attempt outcome",
    crate::EvalSet: "set of frames scored",
    crate::MetricName: "metric",
    crate::ActionKind: "action kind",
);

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
#[derive(Clone, Debug, Serialize, sqlx::FromRow)]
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
    #[sqlx(try_from = "String")]
    pub state: JobState,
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

/// How an attempt ended, as its worker reports it.
#[derive(Clone, Debug)]
pub enum Outcome {
    Succeeded,
    /// Failed with this error; retried after `backoff_secs` × 2^(attempts − 1) while attempts
    /// remain.
    Failed {
        error: String,
        backoff_secs: f64,
    },
    /// The job cannot run as stored (its spec does not read): failed for good, whatever
    /// attempts remain.
    Unrunnable {
        error: String,
    },
}

const JOB_COLUMNS: &str = "SELECT id, experiment_id, label, scene, strategy, label_source, seed, \
     spec, priority, state, attempts, max_attempts, epoch, lease_owner, lease_expires, progress, \
     error, created_at, finished_at FROM jobs";

#[derive(sqlx::FromRow)]
struct Candidate {
    id: i64,
    epoch: i64,
    attempts: i64,
    max_attempts: i64,
    #[sqlx(try_from = "String")]
    state: JobState,
}

#[derive(sqlx::FromRow)]
struct StateOf {
    #[sqlx(try_from = "String")]
    state: JobState,
}

pub(crate) async fn job_in(c: &mut sqlx::AnyConnection, id: i64) -> Result<Job> {
    sqlx::query_as::<_, Job>(&format!("{JOB_COLUMNS} WHERE id = $1"))
        .bind(id)
        .fetch_optional(c)
        .await?
        .ok_or(DbError::NoJob(id))
}

/// The database server's clock, in seconds since the Unix epoch. Every lease, heartbeat,
/// expiry and backoff time is on it, never on a worker's clock: two machines whose clocks
/// differ by more than a lease still agree on who holds a job.
pub(crate) async fn clock(c: &mut sqlx::AnyConnection, backend: Backend) -> Result<f64> {
    let sql = format!("SELECT {} AS t", now_sql(backend));
    Ok(sqlx::query(&sql).fetch_one(c).await?.try_get("t")?)
}

/// The database server's clock as an SQL expression (seconds since the Unix epoch).
fn now_sql(backend: Backend) -> &'static str {
    match backend {
        Backend::Sqlite => "CAST((julianday('now') - 2440587.5) * 86400.0 AS REAL)",
        Backend::Postgres => "CAST(EXTRACT(EPOCH FROM clock_timestamp()) AS DOUBLE PRECISION)",
    }
}

/// Appends to the event log, in the transaction that changed the job: the job's state as that
/// transaction leaves it (`step` for a finished step), at the database's time. On PostgreSQL
/// the same transaction notifies listeners, so the notification arrives only once the event
/// can be read. Two statements at most: a claim writes one, and every round trip counts when
/// many workers claim.
pub(crate) async fn log_event(
    c: &mut sqlx::AnyConnection,
    backend: crate::Backend,
    job: i64,
    step: Option<i64>,
) -> Result<()> {
    if backend == crate::Backend::Postgres {
        // A reader follows the log by id, and concurrent transactions on PostgreSQL can commit
        // id 11 before id 10. Writers do not take turns for it (one lock for every event made
        // claims stop scaling past a few workers); instead the writer has a transaction id
        // before it takes an event id, so a reader can tell which ids may still commit
        // (`AsyncDatabase::events_after`). The notification is sent at the commit.
        sqlx::query("SELECT pg_current_xact_id()::text AS x, pg_notify($1, '') AS n")
            .bind(crate::service::CHANNEL)
            .execute(&mut *c)
            .await?;
    }
    let now = now_sql(backend);
    let insert = match step {
        None => format!(
            "INSERT INTO events (job_id, experiment_id, kind, state, at) \
             SELECT id, experiment_id, 'state', state, {now} FROM jobs WHERE id = $1"
        ),
        Some(_) => format!(
            "INSERT INTO events (job_id, experiment_id, kind, state, step, at) \
             SELECT id, experiment_id, 'step', state, $2, {now} FROM jobs WHERE id = $1"
        ),
    };
    let mut q = sqlx::query(&insert).bind(job);
    if let Some(step) = step {
        q = q.bind(step);
    }
    q.execute(&mut *c).await?;
    Ok(())
}

impl AsyncDatabase {
    /// The database server's clock (seconds since the Unix epoch), which leases are on.
    pub async fn clock(&self) -> Result<f64> {
        let mut c = self.pool.acquire().await?;
        clock(&mut c, self.backend()).await
    }

    /// Records an experiment and its jobs (queued), in one transaction.
    pub async fn submit(&self, name: &str, spec: &str, jobs: &[NewJob]) -> Result<(i64, Vec<i64>)> {
        let mut tx = self.begin_write().await?;
        let now = clock(&mut tx, self.backend()).await?;
        let experiment: i64 = sqlx::query(
            "INSERT INTO experiments (name, spec, created_at) VALUES ($1, $2, $3) RETURNING id",
        )
        .bind(name)
        .bind(spec)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?
        .try_get("id")?;
        let mut ids = Vec::new();
        for j in jobs {
            let id: i64 = sqlx::query(
                "INSERT INTO jobs (experiment_id, label, scene, strategy, label_source, seed, \
                 spec, priority, state, max_attempts, not_before, created_at) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $11) RETURNING id",
            )
            .bind(experiment)
            .bind(&j.label)
            .bind(&j.scene)
            .bind(&j.strategy)
            .bind(&j.label_source)
            .bind(j.seed as i64)
            .bind(&j.spec)
            .bind(j.priority)
            .bind(JobState::Queued.as_str())
            .bind(j.max_attempts)
            .bind(now)
            .fetch_one(&mut *tx)
            .await?
            .try_get("id")?;
            log_event(&mut tx, self.backend(), id, None).await?;
            ids.push(id);
        }
        tx.commit().await?;
        Ok((experiment, ids))
    }

    /// Claims the most urgent job that is queued (and past its backoff) or whose lease has
    /// expired. The claim raises the job's epoch, which fences out any earlier holder.
    pub async fn claim(&self, worker: &str, lease_secs: f64) -> Result<Option<Lease>> {
        loop {
            let mut tx = self.begin_write().await?;
            let now = clock(&mut tx, self.backend()).await?;
            // On PostgreSQL a row another claim has locked is skipped, not waited for, so
            // many workers claiming at once each take a different job.
            let skip_locked = match self.backend() {
                Backend::Postgres => " FOR UPDATE SKIP LOCKED",
                Backend::Sqlite => "",
            };
            let candidate = sqlx::query_as::<_, Candidate>(&format!(
                "SELECT id, epoch, attempts, max_attempts, state FROM jobs \
                 WHERE (state = 'queued' AND not_before <= $1) \
                    OR (state = 'running' AND lease_expires < $1) \
                 ORDER BY priority DESC, id LIMIT 1{skip_locked}"
            ))
            .bind(now)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(c) = candidate else {
                tx.commit().await?;
                return Ok(None);
            };
            if c.state == JobState::Running {
                // The holder died (or stalled past its lease): its attempt is lost.
                sqlx::query(
                    "UPDATE attempts SET ended_at = $1, outcome = $2, \
                     error = 'the lease expired' WHERE job_id = $3 AND epoch = $4",
                )
                .bind(now)
                .bind(AttemptOutcome::Lost.as_str())
                .bind(c.id)
                .bind(c.epoch)
                .execute(&mut *tx)
                .await?;
                if c.attempts >= c.max_attempts {
                    sqlx::query(
                        "UPDATE jobs SET state = $1, epoch = epoch + 1, \
                         lease_owner = NULL, lease_expires = NULL, finished_at = $2, \
                         error = 'its worker stopped renewing the lease, and no attempts \
                         remain' WHERE id = $3 AND epoch = $4",
                    )
                    .bind(JobState::Failed.as_str())
                    .bind(now)
                    .bind(c.id)
                    .bind(c.epoch)
                    .execute(&mut *tx)
                    .await?;
                    log_event(&mut tx, self.backend(), c.id, None).await?;
                    tx.commit().await?;
                    continue;
                }
            }
            let updated = sqlx::query(
                "UPDATE jobs SET state = $1, epoch = epoch + 1, attempts = attempts + 1, \
                 lease_owner = $2, lease_expires = $3, heartbeat_at = $6 \
                 WHERE id = $4 AND epoch = $5",
            )
            .bind(JobState::Running.as_str())
            .bind(worker)
            .bind(now + lease_secs)
            .bind(c.id)
            .bind(c.epoch)
            .bind(now)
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
            .bind(c.id)
            .bind(c.epoch + 1)
            .bind(worker)
            .bind(now)
            .fetch_one(&mut *tx)
            .await?
            .try_get("id")?;
            log_event(&mut tx, self.backend(), c.id, None).await?;
            let job = job_in(&mut tx, c.id).await?;
            tx.commit().await?;
            return Ok(Some(Lease {
                job,
                epoch: c.epoch + 1,
                attempt_id,
                worker: worker.to_string(),
                secs: lease_secs,
            }));
        }
    }

    /// Whether the lease still holds (the job running under its epoch): a read, so a worker
    /// can ask often and learn of a cancel or a takeover within a second, writing nothing.
    pub async fn holds(&self, lease: &Lease) -> Result<bool> {
        let mut c = self.pool.acquire().await?;
        let (n,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM jobs WHERE id = $1 AND epoch = $2 AND state = 'running'",
        )
        .bind(lease.job.id)
        .bind(lease.epoch)
        .fetch_one(&mut *c)
        .await?;
        Ok(n == 1)
    }

    /// Renews the lease; `LeaseLost` if the job was taken over or cancelled.
    pub async fn heartbeat(&self, lease: &Lease) -> Result<()> {
        self.fence(lease).await?.commit().await?;
        Ok(())
    }

    /// A write transaction in which the lease has been checked (and renewed): the job's writes
    /// go in it, then it is committed. `LeaseLost` if the job was taken over or cancelled.
    pub(crate) async fn fence(
        &self,
        lease: &Lease,
    ) -> Result<sqlx::Transaction<'static, sqlx::Any>> {
        let mut tx = self.begin_write().await?;
        let now = clock(&mut tx, self.backend()).await?;
        let fence = sqlx::query(
            "UPDATE jobs SET lease_expires = $1, heartbeat_at = $4 \
             WHERE id = $2 AND epoch = $3 AND state = 'running'",
        )
        .bind(now + lease.secs)
        .bind(lease.job.id)
        .bind(lease.epoch)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        if fence.rows_affected() != 1 {
            tx.rollback().await?;
            return Err(DbError::LeaseLost {
                job: lease.job.id,
                epoch: lease.epoch,
            });
        }
        Ok(tx)
    }

    /// Ends the attempt: the job succeeds, is queued again with backoff, or fails for good.
    pub async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<()> {
        let tried = lease.job.attempts;
        let attempts_left = tried < lease.job.max_attempts;
        let mut tx = self.fence(lease).await?;
        let now = clock(&mut tx, self.backend()).await?;
        let (state, attempt_outcome, error, not_before) = match outcome {
            Outcome::Succeeded => (JobState::Succeeded, AttemptOutcome::Succeeded, None, now),
            Outcome::Failed {
                error,
                backoff_secs,
            } if attempts_left => {
                let wait = backoff_secs * 2f64.powi((tried - 1).max(0) as i32);
                (
                    JobState::Queued,
                    AttemptOutcome::Retry,
                    Some(error.clone()),
                    now + wait,
                )
            }
            Outcome::Failed { error, .. } | Outcome::Unrunnable { error } => (
                JobState::Failed,
                AttemptOutcome::Failed,
                Some(error.clone()),
                now,
            ),
        };
        // (No NULL float is bound: sqlx's Any driver sends PostgreSQL a wrong type.)
        sqlx::query(
            "UPDATE jobs SET state = $1, error = $2, not_before = $3, \
             finished_at = CASE WHEN $1 = 'queued' THEN NULL ELSE $4 END, \
             lease_owner = NULL, lease_expires = NULL WHERE id = $5",
        )
        .bind(state.as_str())
        .bind(&error)
        .bind(not_before)
        .bind(now)
        .bind(lease.job.id)
        .execute(&mut *tx)
        .await?;
        sqlx::query("UPDATE attempts SET ended_at = $1, outcome = $2, error = $3 WHERE id = $4")
            .bind(now)
            .bind(attempt_outcome.as_str())
            .bind(&error)
            .bind(lease.attempt_id)
            .execute(&mut *tx)
            .await?;
        log_event(&mut tx, self.backend(), lease.job.id, None).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Hands a running job back unfinished (its worker is stopping): it is queued again at once,
    /// the attempt ends as `released` and does not count against the job's attempts, and the
    /// epoch is raised, so anything the old holder still tries to write is refused.
    pub async fn release(&self, lease: &Lease) -> Result<()> {
        self.hand_back(lease, None).await
    }

    /// [`release`](Self::release), saying why in the job's and the attempt's error (a worker
    /// that cannot do the job, for a fault of its own machine, gives it to another).
    pub async fn hand_back(&self, lease: &Lease, why: Option<&str>) -> Result<()> {
        let mut tx = self.fence(lease).await?;
        let now = clock(&mut tx, self.backend()).await?;
        sqlx::query(
            "UPDATE jobs SET state = $1, epoch = epoch + 1, attempts = attempts - 1, \
             not_before = $2, lease_owner = NULL, lease_expires = NULL, \
             error = COALESCE($3, error) WHERE id = $4",
        )
        .bind(JobState::Queued.as_str())
        .bind(now)
        .bind(why)
        .bind(lease.job.id)
        .execute(&mut *tx)
        .await?;
        sqlx::query("UPDATE attempts SET ended_at = $1, outcome = $2, error = $3 WHERE id = $4")
            .bind(now)
            .bind(AttemptOutcome::Released.as_str())
            .bind(why)
            .bind(lease.attempt_id)
            .execute(&mut *tx)
            .await?;
        log_event(&mut tx, self.backend(), lease.job.id, None).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Cancels a job: a queued one never starts, a running one loses its lease (its worker
    /// stops at its next write). Returns the state it was in.
    pub async fn cancel(&self, job: i64) -> Result<JobState> {
        let mut tx = self.begin_write().await?;
        let state = sqlx::query_as::<_, StateOf>("SELECT state FROM jobs WHERE id = $1")
            .bind(job)
            .fetch_optional(&mut *tx)
            .await?
            .ok_or(DbError::NoJob(job))?
            .state;
        if state.is_open() {
            let now = clock(&mut tx, self.backend()).await?;
            sqlx::query(
                "UPDATE attempts SET ended_at = $1, outcome = $2 \
                 WHERE job_id = $3 AND ended_at IS NULL",
            )
            .bind(now)
            .bind(AttemptOutcome::Cancelled.as_str())
            .bind(job)
            .execute(&mut *tx)
            .await?;
            sqlx::query(
                "UPDATE jobs SET state = $1, epoch = epoch + 1, lease_owner = NULL, \
                 lease_expires = NULL, finished_at = $2 WHERE id = $3",
            )
            .bind(JobState::Cancelled.as_str())
            .bind(now)
            .bind(job)
            .execute(&mut *tx)
            .await?;
            log_event(&mut tx, self.backend(), job, None).await?;
        }
        tx.commit().await?;
        Ok(state)
    }

    pub async fn job(&self, id: i64) -> Result<Job> {
        let mut c = self.pool.acquire().await?;
        job_in(&mut c, id).await
    }

    /// An experiment's jobs, in the order they were submitted.
    pub async fn jobs_of(&self, experiment: i64) -> Result<Vec<Job>> {
        Ok(sqlx::query_as::<_, Job>(&format!(
            "{JOB_COLUMNS} WHERE experiment_id = $1 ORDER BY id"
        ))
        .bind(experiment)
        .fetch_all(&self.pool)
        .await?)
    }

    /// All jobs, in the order they were submitted.
    pub async fn jobs(&self) -> Result<Vec<Job>> {
        Ok(
            sqlx::query_as::<_, Job>(&format!("{JOB_COLUMNS} ORDER BY id"))
                .fetch_all(&self.pool)
                .await?,
        )
    }
}
