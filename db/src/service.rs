//! What the HTTP service reads: pages of experiments and jobs, one job's attempts, metrics and
//! detectors, single frames, the workers' leases, the event log and how to wait for it, and
//! users' SQL with a row limit and a time limit.
//!
//! Every listing is a page found through an index (`migrations/0002_service.sql`), keyed by id
//! (`after`), never by offset: a page costs the same with ten jobs or ten thousand.

use crate::{
    AsyncDatabase, AttemptOutcome, Backend, DbError, EvalSet, JobState, MetricName, Result, Table,
};
use serde::Serialize;
use sqlx::FromRow;
use std::time::Duration;

/// The PostgreSQL channel every event is announced on.
pub const CHANNEL: &str = "evovis_events";
/// How many times a reader of the event log on PostgreSQL looks again for the writers in
/// flight it waits on (1, 2, 4 … at most `HORIZON_PAUSE_MS` milliseconds apart: about twelve
/// seconds in all) before it answers with no event (`AsyncDatabase::events_after`).
const HORIZON_LOOKS: u32 = 600;
const HORIZON_PAUSE_MS: u64 = 20;

/// An experiment with its jobs counted by state.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct ExperimentSummary {
    pub id: i64,
    pub name: String,
    pub created_at: f64,
    pub queued: i64,
    pub running: i64,
    pub succeeded: i64,
    pub failed: i64,
    pub cancelled: i64,
}

/// A job as a listing shows it: no spec, no progress.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct JobRow {
    pub id: i64,
    pub experiment_id: i64,
    pub label: String,
    pub scene: String,
    pub strategy: String,
    pub label_source: String,
    pub seed: i64,
    #[sqlx(try_from = "String")]
    pub state: JobState,
    pub attempts: i64,
    pub max_attempts: i64,
    pub lease_owner: Option<String>,
    pub error: Option<String>,
    pub created_at: f64,
    pub finished_at: Option<f64>,
    /// Steps with recorded metrics (0 for a job that finished without any).
    pub steps_measured: i64,
}

/// One attempt at a job.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize)]
pub struct AttemptRow {
    pub id: i64,
    pub epoch: i64,
    pub worker: String,
    pub started_at: f64,
    pub ended_at: Option<f64>,
    /// None while the attempt runs.
    pub outcome: Option<AttemptOutcome>,
    pub error: Option<String>,
}

// By hand: sqlx's `try_from` has no form for an optional column.
impl<'r> FromRow<'r, sqlx::any::AnyRow> for AttemptRow {
    fn from_row(row: &'r sqlx::any::AnyRow) -> sqlx::Result<Self> {
        use sqlx::Row;
        let outcome = row
            .try_get::<Option<String>, _>("outcome")?
            .map(AttemptOutcome::try_from)
            .transpose()
            .map_err(|e| sqlx::Error::ColumnDecode {
                index: "outcome".into(),
                source: Box::new(e),
            })?;
        Ok(AttemptRow {
            id: row.try_get("id")?,
            epoch: row.try_get("epoch")?,
            worker: row.try_get("worker")?,
            started_at: row.try_get("started_at")?,
            ended_at: row.try_get("ended_at")?,
            outcome,
            error: row.try_get("error")?,
        })
    }
}

/// One stored score.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct MetricRow {
    pub target: String,
    #[sqlx(try_from = "String")]
    pub eval_set: EvalSet,
    pub step: i64,
    #[sqlx(try_from = "String")]
    pub name: MetricName,
    pub value: f64,
}

/// A detector as a listing shows it (the file itself is [`crate::StoredDetector`]).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct DetectorRow {
    pub id: i64,
    pub job_id: i64,
    pub target: String,
    pub step: i64,
    pub genome_hash: String,
}

/// A frame's name and step, without its pictures.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct FrameName {
    pub step: i64,
    pub name: String,
}

/// A lease a worker holds.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct WorkerLease {
    pub worker: String,
    pub job_id: i64,
    pub experiment_id: i64,
    pub label: String,
    pub heartbeat_at: Option<f64>,
    pub lease_expires: Option<f64>,
}

/// One entry of the event log.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct Event {
    pub id: i64,
    pub job_id: i64,
    pub experiment_id: i64,
    /// `state` (the job's state changed) or `step` (a step's results were recorded).
    pub kind: String,
    pub state: String,
    pub step: Option<i64>,
    pub at: f64,
}

const JOB_ROW: &str = "SELECT j.id, j.experiment_id, j.label, j.scene, j.strategy, \
    j.label_source, j.seed, j.state, j.attempts, j.max_attempts, j.lease_owner, j.error, \
    j.created_at, j.finished_at, \
    (SELECT COUNT(DISTINCT m.step) FROM metrics m WHERE m.job_id = j.id \
       AND m.eval_set = 'validation' AND m.name = 'mcc') AS steps_measured FROM jobs j";

/// Wakes a waiting event stream: PostgreSQL's notifications, or on SQLite a short sleep (it
/// has no notifications; the stream then reads the log by id).
pub enum EventWaiter {
    Postgres(Box<sqlx::postgres::PgListener>),
    Poll(Duration),
}

impl EventWaiter {
    /// Waits until an event may have arrived, or `at_most` has passed.
    pub async fn wait(&mut self, at_most: Duration) -> Result<()> {
        match self {
            EventWaiter::Postgres(listener) => {
                match tokio::time::timeout(at_most, listener.recv()).await {
                    Ok(Ok(_)) | Err(_) => Ok(()),
                    Ok(Err(e)) => Err(e.into()),
                }
            }
            EventWaiter::Poll(every) => {
                tokio::time::sleep((*every).min(at_most)).await;
                Ok(())
            }
        }
    }
}

impl AsyncDatabase {
    /// Experiments, newest first, `limit` of them with ids below `before` (all if `None`).
    pub async fn experiments_page(
        &self,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<ExperimentSummary>> {
        let count = |s: &str| {
            format!(
                "(SELECT COUNT(*) FROM jobs j WHERE j.experiment_id = e.id AND j.state = '{s}') AS {s}"
            )
        };
        let sql = format!(
            "SELECT e.id, e.name, e.created_at, {}, {}, {}, {}, {} FROM experiments e \
             WHERE e.id < $1 ORDER BY e.id DESC LIMIT $2",
            count("queued"),
            count("running"),
            count("succeeded"),
            count("failed"),
            count("cancelled")
        );
        Ok(sqlx::query_as::<_, ExperimentSummary>(&sql)
            .bind(before.unwrap_or(i64::MAX))
            .bind(limit)
            .fetch_all(&self.pool)
            .await?)
    }

    /// One experiment with its counts and its spec as submitted.
    pub async fn experiment_summary(&self, id: i64) -> Result<(ExperimentSummary, String)> {
        let page = self.experiments_page(Some(id + 1), 1).await?;
        let summary = page
            .into_iter()
            .find(|e| e.id == id)
            .ok_or_else(|| DbError::NoExperiment(id.to_string()))?;
        let (spec,): (String,) = sqlx::query_as("SELECT spec FROM experiments WHERE id = $1")
            .bind(id)
            .fetch_one(&self.pool)
            .await?;
        Ok((summary, spec))
    }

    /// Jobs in id order after `after`, at most `limit`, of one experiment and in one state
    /// when given.
    pub async fn jobs_page(
        &self,
        experiment: Option<i64>,
        state: Option<JobState>,
        after: i64,
        limit: i64,
    ) -> Result<Vec<JobRow>> {
        let mut sql = format!("{JOB_ROW} WHERE j.id > $1");
        if experiment.is_some() {
            sql.push_str(" AND j.experiment_id = $3");
        }
        if state.is_some() {
            sql.push_str(if experiment.is_some() {
                " AND j.state = $4"
            } else {
                " AND j.state = $3"
            });
        }
        sql.push_str(" ORDER BY j.id LIMIT $2");
        let mut q = sqlx::query_as::<_, JobRow>(&sql).bind(after).bind(limit);
        if let Some(e) = experiment {
            q = q.bind(e);
        }
        if let Some(s) = state {
            q = q.bind(s.as_str());
        }
        Ok(q.fetch_all(&self.pool).await?)
    }

    /// One job as a listing shows it.
    pub async fn job_row(&self, id: i64) -> Result<JobRow> {
        sqlx::query_as::<_, JobRow>(&format!("{JOB_ROW} WHERE j.id = $1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or(DbError::NoJob(id))
    }

    pub async fn attempts(&self, job: i64) -> Result<Vec<AttemptRow>> {
        Ok(sqlx::query_as::<_, AttemptRow>(
            "SELECT id, epoch, worker, started_at, ended_at, outcome, error FROM attempts \
             WHERE job_id = $1 ORDER BY id",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn metrics(&self, job: i64) -> Result<Vec<MetricRow>> {
        Ok(sqlx::query_as::<_, MetricRow>(
            "SELECT target, eval_set, step, name, value FROM metrics WHERE job_id = $1 \
             ORDER BY target, eval_set, step, name",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn detectors_of(&self, job: i64) -> Result<Vec<DetectorRow>> {
        Ok(sqlx::query_as::<_, DetectorRow>(
            "SELECT id, job_id, target, step, genome_hash FROM detectors WHERE job_id = $1 \
             ORDER BY step, target",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn frame_names(&self, job: i64) -> Result<Vec<FrameName>> {
        Ok(sqlx::query_as::<_, FrameName>(
            "SELECT step, name FROM frames WHERE job_id = $1 ORDER BY step, name",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    /// One frame, with its pictures.
    pub async fn frame(&self, job: i64, step: i64, name: &str) -> Result<crate::FrameRecord> {
        sqlx::query_as::<_, crate::FrameRecord>(
            "SELECT step, name, image, labels, depth, own_body, info FROM frames \
             WHERE job_id = $1 AND step = $2 AND name = $3",
        )
        .bind(job)
        .bind(step)
        .bind(name)
        .fetch_optional(&self.pool)
        .await?
        .ok_or_else(|| DbError::NoFrame {
            job,
            step,
            name: name.to_string(),
        })
    }

    /// The frames of one step of a job (or its validation views), with their pictures.
    pub async fn frames_of_step(
        &self,
        job: i64,
        step: crate::FrameStep,
    ) -> Result<Vec<crate::FrameRecord>> {
        Ok(sqlx::query_as::<_, crate::FrameRecord>(
            "SELECT step, name, image, labels, depth, own_body, info FROM frames WHERE job_id = $1 AND step = $2 \
             ORDER BY name",
        )
        .bind(job)
        .bind(step.stored())
        .fetch_all(&self.pool)
        .await?)
    }

    /// The recording of a job's step, if one was written: an object in the store, or (in a
    /// database written before the store) a file on the disk of the worker that wrote it.
    pub async fn recording(&self, job: i64, step: i64) -> Result<Option<StoredRecording>> {
        let row: Option<(Option<String>, Option<String>, Option<i64>, Option<String>)> =
            sqlx::query_as(
                "SELECT actions.recording, artifacts.sha256, artifacts.bytes, \
                 artifacts.media_type FROM actions \
                 LEFT JOIN artifacts ON artifacts.key = actions.recording \
                 WHERE actions.job_id = $1 AND actions.step = $2",
            )
            .bind(job)
            .bind(step)
            .fetch_optional(&self.pool)
            .await?;
        Ok(match row {
            Some((Some(key), Some(sha256), Some(bytes), Some(media_type))) => {
                Some(StoredRecording::Stored(crate::Artifact {
                    key,
                    sha256,
                    bytes,
                    media_type,
                }))
            }
            Some((Some(path), ..)) => Some(StoredRecording::File(path)),
            _ => None,
        })
    }

    /// Every object an action names (its recording), with what the artifacts table records of
    /// it (nothing, for a name that predates the store): what a check of the store against
    /// the database reads.
    pub async fn named_artifacts(&self) -> Result<Vec<NamedArtifact>> {
        Ok(sqlx::query_as::<_, NamedArtifact>(
            "SELECT actions.job_id, actions.step, actions.recording AS key, artifacts.sha256, \
             artifacts.bytes FROM actions LEFT JOIN artifacts ON artifacts.key = actions.recording \
             WHERE actions.recording IS NOT NULL ORDER BY actions.job_id, actions.step",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    /// The leases held now: who works on which job, and when it last renewed.
    pub async fn workers(&self) -> Result<Vec<WorkerLease>> {
        Ok(sqlx::query_as::<_, WorkerLease>(
            "SELECT lease_owner AS worker, id AS job_id, experiment_id, label, heartbeat_at, \
             lease_expires FROM jobs WHERE state = 'running' AND lease_owner IS NOT NULL \
             ORDER BY lease_owner, id",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    /// Events after `after`, oldest first, at most `limit`, up to the event horizon: every
    /// event at or below the last one returned that will ever commit has committed, so a
    /// reader that asks again after the last id it got misses none.
    ///
    /// SQLite's writers take turns, so its newest event is final. On PostgreSQL concurrent
    /// writers commit in any order (id 11 before id 10), and they do not take turns: one lock
    /// for every event made claims stop scaling past a few workers. Instead every writer has a
    /// transaction id before it takes an event id (`log_event`), and the reader reads the
    /// newest id given (`h`, from the sequence) and then a snapshot: an event at or below `h`
    /// that has not committed belongs to a transaction in flight in that snapshot, below its
    /// `xmax`. Once the oldest transaction in flight is at or past that `xmax`, all of them
    /// have ended and `h` is final. The wait is as long as the longest transaction then in
    /// flight on the server, any database's (milliseconds for the queue's); if one stays open
    /// for about twelve seconds, this answers with no event, and the next call looks again: a
    /// session left idle in a transaction holds the stream back until it ends (PostgreSQL's
    /// `idle_in_transaction_session_timeout` ends such sessions).
    pub async fn events_after(&self, after: i64, limit: i64) -> Result<Vec<Event>> {
        let Some(horizon) = self.event_horizon().await? else {
            return Ok(Vec::new());
        };
        Ok(sqlx::query_as::<_, Event>(
            "SELECT id, job_id, experiment_id, kind, state, step, at FROM events \
             WHERE id > $1 AND id <= $2 ORDER BY id LIMIT $3",
        )
        .bind(after)
        .bind(horizon)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The id of the newest event (0 if none).
    pub async fn last_event(&self) -> Result<i64> {
        let (id,): (Option<i64>,) = sqlx::query_as("SELECT MAX(id) FROM events")
            .fetch_one(&self.pool)
            .await?;
        Ok(id.unwrap_or(0))
    }

    /// The newest event id up to which the log is final (see [`Self::events_after`]), or
    /// `None` when a transaction in flight stayed open past the wait.
    async fn event_horizon(&self) -> Result<Option<i64>> {
        if self.backend() == Backend::Sqlite {
            return Ok(Some(self.last_event().await?));
        }
        let mut c = self.pool.acquire().await?;
        // The sequence first, then the snapshot: a writer that took an id the sequence
        // reports had its transaction id before, so the snapshot counts it if it is in flight.
        let (newest,): (Option<i64>,) = sqlx::query_as(
            "SELECT pg_sequence_last_value(pg_get_serial_sequence('events', 'id')::regclass)",
        )
        .fetch_one(&mut *c)
        .await?;
        let (oldest, next): (i64, i64) = sqlx::query_as(
            "SELECT pg_snapshot_xmin(s)::text::bigint, pg_snapshot_xmax(s)::text::bigint \
             FROM pg_current_snapshot() AS s",
        )
        .fetch_one(&mut *c)
        .await?;
        let mut oldest = oldest;
        let mut pause = 1;
        for _ in 0..HORIZON_LOOKS {
            if oldest >= next {
                return Ok(Some(newest.unwrap_or(0)));
            }
            tokio::time::sleep(Duration::from_millis(pause)).await;
            pause = (pause * 2).min(HORIZON_PAUSE_MS);
            (oldest,) =
                sqlx::query_as("SELECT pg_snapshot_xmin(pg_current_snapshot())::text::bigint")
                    .fetch_one(&mut *c)
                    .await?;
        }
        Ok((oldest >= next).then_some(newest.unwrap_or(0)))
    }

    /// The id of the newest event of an experiment (0 if none): what changes whenever
    /// anything a report of it is drawn from changes.
    pub async fn last_event_of(&self, experiment: i64) -> Result<i64> {
        let (id,): (Option<i64>,) =
            sqlx::query_as("SELECT MAX(id) FROM events WHERE experiment_id = $1")
                .bind(experiment)
                .fetch_one(&self.pool)
                .await?;
        Ok(id.unwrap_or(0))
    }

    /// What an event stream waits on: a PostgreSQL listener on [`CHANNEL`], or polling.
    pub async fn event_waiter(&self) -> Result<EventWaiter> {
        match self.backend() {
            Backend::Postgres => {
                let mut listener = sqlx::postgres::PgListener::connect(self.url())
                    .await
                    .map_err(|source| DbError::Connect {
                        url: self.url().to_string(),
                        source,
                    })?;
                listener.listen(CHANNEL).await?;
                Ok(EventWaiter::Postgres(Box::new(listener)))
            }
            Backend::Sqlite => Ok(EventWaiter::Poll(Duration::from_millis(250))),
        }
    }

    /// Read-only SQL as [`AsyncDatabase::query`] runs it, stopping after `max_rows` rows
    /// (`truncated` says so) and failing after `time_limit`, ended by the database itself
    /// (`statement_timeout` on PostgreSQL, a progress handler on SQLite): the statement stops,
    /// not only the wait for it. The wait has a fence of its own a little later, for a
    /// PostgreSQL server that does not answer.
    pub async fn query_limited(
        &self,
        sql: &str,
        max_rows: usize,
        time_limit: Duration,
    ) -> Result<(Table, bool)> {
        let run = self.query_rows(sql, max_rows, time_limit);
        if time_limit.is_zero() {
            return run.await;
        }
        match tokio::time::timeout(time_limit + Duration::from_secs(5), run).await {
            Ok(result) => result,
            Err(_) => Err(DbError::NoAnswer(time_limit.as_secs_f64())),
        }
    }
}

/// Where a step's recording is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StoredRecording {
    /// An object in the artifact store.
    Stored(crate::Artifact),
    /// A file on the disk of the worker that wrote it (databases from before the store).
    File(String),
}

/// An object an action names, and what the artifacts table records of it.
#[derive(Clone, Debug, PartialEq, Eq, sqlx::FromRow)]
pub struct NamedArtifact {
    pub job_id: i64,
    pub step: i64,
    pub key: String,
    /// `None` when the artifacts table has no row for the key.
    pub sha256: Option<String>,
    pub bytes: Option<i64>,
}
