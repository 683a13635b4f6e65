//! The job queue: submitting jobs, claiming them under a lease, renewing it, the fence every
//! write of a job passes, and how an attempt ends.

use crate::jobs::{AttemptOutcome, Job, JobState, Lease, NewJob, Outcome};
use crate::{AsyncDatabase, Backend, DbError, Result};
use sqlx::Row;

/// A [`Job`]'s columns, for a SELECT or a RETURNING.
macro_rules! job_fields {
    () => {
        "id, experiment_id, label, scene, strategy, label_source, seed, spec, priority, state, \
         attempts, max_attempts, epoch, lease_owner, lease_expires, progress, error, created_at, \
         finished_at"
    };
}

const JOB_COLUMNS: &str = concat!("SELECT ", job_fields!(), " FROM jobs");

#[derive(sqlx::FromRow)]
struct Candidate {
    id: i64,
    epoch: i64,
    attempts: i64,
    max_attempts: i64,
    #[sqlx(try_from = "String")]
    state: JobState,
    /// The database's clock when the candidate was chosen ([`now_sql`]).
    now: f64,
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
/// can be read. One statement: every round trip counts when many workers claim.
pub(crate) async fn log_event(
    c: &mut sqlx::AnyConnection,
    backend: crate::Backend,
    job: i64,
    step: Option<i64>,
) -> Result<()> {
    // A reader follows the log by id, and concurrent transactions on PostgreSQL can commit id
    // 11 before id 10. Writers do not take turns for it (one lock for every event made claims
    // stop scaling past a few workers); instead the writer has a transaction id before it takes
    // an event id, so a reader can tell which ids may still commit
    // (`AsyncDatabase::events_after`): `x` is read before the row that takes the id is made.
    // The notification is sent at the commit.
    let (columns, values) = match step {
        None => ("", "'state', state"),
        Some(_) => (", step", "'step', state, $2"),
    };
    let (with, from) = match backend {
        // The channel is the parameter after the job and the step.
        crate::Backend::Postgres => (
            format!(
                "WITH x AS (SELECT pg_current_xact_id() AS x, pg_notify(${}, '') AS n) ",
                if step.is_some() { 3 } else { 2 }
            ),
            "jobs, x",
        ),
        crate::Backend::Sqlite => (String::new(), "jobs"),
    };
    let now = now_sql(backend);
    let insert = format!(
        "{with}INSERT INTO events (job_id, experiment_id, kind, state{columns}, at) \
         SELECT id, experiment_id, {values}, {now} FROM {from} WHERE id = $1"
    );
    let mut q = sqlx::query(&insert).bind(job);
    if let Some(step) = step {
        q = q.bind(step);
    }
    if backend == crate::Backend::Postgres {
        q = q.bind(crate::service::CHANNEL);
    }
    q.execute(&mut *c).await?;
    Ok(())
}

/// The statement that chooses a claim's job: the most urgent of each kind (queued and past its
/// backoff; running with its lease expired), each read from `jobs_claim_order` rather than by
/// sorting every claimable job, then the more urgent of the two, with the database's clock
/// read in the same statement. On PostgreSQL a row another claim has locked is skipped, not
/// waited for, so many workers claiming at once each take a different job; both halves' rows
/// stay locked until the commit (the second is rarely there: an expired lease).
fn candidate_sql(backend: Backend) -> String {
    let skip_locked = match backend {
        Backend::Postgres => " FOR UPDATE OF j SKIP LOCKED",
        Backend::Sqlite => "",
    };
    let most_urgent = |kind: &str| {
        format!(
            "SELECT * FROM (SELECT j.id, j.epoch, j.attempts, j.max_attempts, j.state, \
             j.priority FROM jobs j, c WHERE {kind} \
             ORDER BY j.priority DESC, j.id LIMIT 1{skip_locked}) AS k"
        )
    };
    format!(
        "WITH c AS MATERIALIZED (SELECT {} AS t) \
         SELECT u.id, u.epoch, u.attempts, u.max_attempts, u.state, c.t AS now \
         FROM ({} UNION ALL {}) AS u, c ORDER BY u.priority DESC, u.id LIMIT 1",
        now_sql(backend),
        most_urgent("j.state = 'queued' AND j.not_before <= c.t"),
        most_urgent("j.state = 'running' AND j.lease_expires < c.t"),
    )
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
            let candidate = sqlx::query_as::<_, Candidate>(&candidate_sql(self.backend()))
                .fetch_optional(&mut *tx)
                .await?;
            let Some(c) = candidate else {
                tx.commit().await?;
                return Ok(None);
            };
            let now = c.now;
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
            // The job as the claim leaves it comes back with the update (no read after it).
            let claimed = sqlx::query_as::<_, Job>(concat!(
                "UPDATE jobs SET state = $1, epoch = epoch + 1, attempts = attempts + 1, \
                 lease_owner = $2, lease_expires = $3, heartbeat_at = $6 \
                 WHERE id = $4 AND epoch = $5 RETURNING ",
                job_fields!()
            ))
            .bind(JobState::Running.as_str())
            .bind(worker)
            .bind(now + lease_secs)
            .bind(c.id)
            .bind(c.epoch)
            .bind(now)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(job) = claimed else {
                // Another worker (on PostgreSQL) claimed it first: look again.
                tx.rollback().await?;
                continue;
            };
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
        Ok(self.fence_at(lease).await?.0)
    }

    /// [`fence`](Self::fence), with the database's clock at the renewal. The clock is read in
    /// the renewal's statement (one round trip fewer): the renewal's own time comes back.
    async fn fence_at(
        &self,
        lease: &Lease,
    ) -> Result<(sqlx::Transaction<'static, sqlx::Any>, f64)> {
        let mut tx = self.begin_write().await?;
        let renewed: Option<(f64,)> = sqlx::query_as(&format!(
            "UPDATE jobs SET lease_expires = c.t + $1, heartbeat_at = c.t \
             FROM (SELECT {} AS t) c \
             WHERE id = $2 AND epoch = $3 AND state = 'running' RETURNING heartbeat_at",
            now_sql(self.backend())
        ))
        .bind(lease.secs)
        .bind(lease.job.id)
        .bind(lease.epoch)
        .fetch_optional(&mut *tx)
        .await?;
        let Some((now,)) = renewed else {
            tx.rollback().await?;
            return Err(DbError::LeaseLost {
                job: lease.job.id,
                epoch: lease.epoch,
            });
        };
        Ok((tx, now))
    }

    /// Ends the attempt: the job succeeds, is queued again with backoff, or fails for good.
    pub async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<()> {
        let tried = lease.job.attempts;
        let attempts_left = tried < lease.job.max_attempts;
        let (mut tx, now) = self.fence_at(lease).await?;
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
        let (mut tx, now) = self.fence_at(lease).await?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A claim costs the same however many jobs are queued: each half of its choice reads its
    /// first entry of `jobs_claim_order` (a `LIMIT 1` subquery), and the one sort is of the
    /// two halves' candidates, as SQLite plans it. (The choice written as one `OR` reads the
    /// same index, but sorts every claimable job.)
    #[test]
    fn a_claim_reads_the_claim_order_instead_of_sorting_the_queue() {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("plan.db").display());
        // (id, parent, detail) of each step of the plan.
        let plan: Vec<(i64, i64, String)> = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
            .block_on(async {
                let db = AsyncDatabase::open(&url).await.unwrap();
                let sql = format!("EXPLAIN QUERY PLAN {}", candidate_sql(Backend::Sqlite));
                let rows = sqlx::query(&sql).fetch_all(&db.pool).await.unwrap();
                rows.iter()
                    .map(|r| (r.get("id"), r.get("parent"), r.get("detail")))
                    .collect()
            });
        let parent_of = |id: i64| plan.iter().find(|p| p.0 == id).map(|p| p.1);
        let in_a_half = |mut id: i64| {
            while let Some(parent) = parent_of(id) {
                let detail = plan.iter().find(|p| p.0 == parent).map(|p| p.2.as_str());
                if detail == Some("CO-ROUTINE k") {
                    return true;
                }
                id = parent;
            }
            false
        };
        // `j` is `jobs`.
        let reads: Vec<_> = plan
            .iter()
            .filter(|p| p.2.starts_with("SCAN j") || p.2.starts_with("SEARCH j"))
            .collect();
        assert_eq!(reads.len(), 2, "{plan:#?}");
        for read in &reads {
            assert!(read.2.contains("USING INDEX jobs_claim_order"), "{plan:#?}");
            assert!(in_a_half(read.0), "{plan:#?}");
        }
        let sorts: Vec<_> = plan
            .iter()
            .filter(|p| p.2.contains("TEMP B-TREE"))
            .collect();
        assert_eq!(sorts.len(), 1, "{plan:#?}");
        assert!(
            plan.iter().any(|p| p.1 == sorts[0].1 && p.2 == "SCAN u"),
            "the sort is not of the halves' candidates: {plan:#?}"
        );
    }
}
