//! What a job records as it runs (its actions and their frames, the validation frames, the
//! evolver's checkpoints, each finished step's metrics, detectors and fitness) and reads back
//! when it resumes. Every write here is fenced by the job's lease.

use crate::{AsyncDatabase, DbError, Lease, Result};
use serde::{Deserialize, Serialize};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// One action performed, as recorded.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ActionRecord {
    pub step: i64,
    pub name: String,
    pub kind: ActionKind,
    /// The repertoire entry (JSON).
    pub parameters: String,
    pub succeeded: bool,
    pub detail: String,
    pub target_moved: f64,
    pub frames: i64,
    /// The step's MCAP recording: its key in the artifact store (a file's path in databases
    /// written before the store).
    pub recording: Option<String>,
    /// The grasp it made (JSON: its corrections and outcome), if it made one.
    #[serde(default)]
    pub grasp: Option<String>,
}

/// What kind of action a step performed, as the database keeps it (`look`, `lean`, `arm`):
/// the closed set of the repertoire's kinds, without their parameters (those are the row's
/// `parameters`). The orchestrator maps the repertoire's kinds onto it with one exhaustive
/// match, so that a new kind cannot be stored without a name here.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::EnumString,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum ActionKind {
    /// Looking again: nothing moves.
    Look,
    /// Leaning the head for another viewpoint.
    Lean,
    /// Moving the arm (a push, a poke, a grasp).
    Arm,
}

impl ActionKind {
    /// Its stored name.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// An object in the artifact store, as the database records it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Artifact {
    /// Its key in the store (content-addressed: `KIND/ab/SHA256.EXT`).
    pub key: String,
    /// The SHA-256 of its bytes, lowercase hex.
    pub sha256: String,
    pub bytes: i64,
    pub media_type: String,
}

// By hand for one column: `succeeded` is stored as 0/1 (BIGINT on both backends), which the
// `Any` driver does not decode as a bool.
impl FromRow<'_, AnyRow> for ActionRecord {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(ActionRecord {
            step: r.try_get("step")?,
            name: r.try_get("name")?,
            kind: ActionKind::try_from(r.try_get::<String, _>("kind")?).map_err(|e| {
                sqlx::Error::ColumnDecode {
                    index: "kind".into(),
                    source: Box::new(e),
                }
            })?,
            parameters: r.try_get("parameters")?,
            succeeded: r.try_get::<i64, _>("succeeded")? != 0,
            detail: r.try_get("detail")?,
            target_moved: r.try_get("target_moved")?,
            frames: r.try_get("frames")?,
            recording: r.try_get("recording")?,
            grasp: r.try_get("grasp")?,
        })
    }
}

/// Which of a job's steps a frame belongs to: the validation views, which belong to no action
/// (detectors are scored on them and never train on them), or the step whose action captured
/// it. The `step` column keeps the validation views as −1; that number stays in this crate
/// (and in the service's URLs and JSON, which show the column).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FrameStep {
    /// Orders before every step, as −1 does in the column.
    Validation,
    /// Step 0 (the baseline) and on.
    Step(i64),
}

impl FrameStep {
    /// The `step` column's value.
    pub fn stored(self) -> i64 {
        match self {
            FrameStep::Validation => -1,
            FrameStep::Step(step) => step,
        }
    }

    /// The step, for a frame an action captured.
    pub fn step(self) -> Option<i64> {
        match self {
            FrameStep::Validation => None,
            FrameStep::Step(step) => Some(step),
        }
    }
}

impl TryFrom<i64> for FrameStep {
    type Error = String;

    /// A `step` column's value (or a URL's): −1 the validation views, 0 and on a step.
    fn try_from(stored: i64) -> std::result::Result<FrameStep, String> {
        match stored {
            -1 => Ok(FrameStep::Validation),
            step if step >= 0 => Ok(FrameStep::Step(step)),
            other => Err(format!(
                "step {other}: a frame is of step 0 or later, or -1 (the validation views)"
            )),
        }
    }
}

/// One collected frame: PNG bytes of the image, of its labels and of its depth.
#[derive(Clone, Debug, FromRow)]
pub struct FrameRecord {
    #[sqlx(try_from = "i64")]
    pub step: FrameStep,
    pub name: String,
    #[sqlx(rename = "image")]
    pub image_png: Vec<u8>,
    #[sqlx(rename = "labels")]
    pub labels_png: Vec<u8>,
    /// 16-bit millimetres; none in frames collected before depth was kept.
    #[sqlx(rename = "depth")]
    pub depth_png: Option<Vec<u8>>,
    /// 0/255: the pixels the robot's self-model took for its own body; none where the job's
    /// session did not watch itself.
    #[sqlx(rename = "own_body")]
    pub own_body_png: Option<Vec<u8>>,
    /// The capture's description (JSON).
    pub info: String,
}

/// Which frames a detector is scored on. Stored as `train` / `holdout` / `validation`.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::EnumString,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum EvalSet {
    /// The frames it was trained on.
    Train,
    /// The robot's own held-out frames (one eye of each action's captures), scored against the
    /// job's own labels: what the loop chooses by.
    Holdout,
    /// Views it never trains on, scored against oracle masks.
    Validation,
}

/// A segmentation score. Stored as its snake_case name (`mcc`, `f1`, …).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::EnumString,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum MetricName {
    Mcc,
    F1,
    Iou,
    Precision,
    Recall,
}

/// One score.
#[derive(Clone, Debug)]
pub struct Metric {
    pub target: String,
    pub eval_set: EvalSet,
    pub name: MetricName,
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

/// The evolver's latest checkpoint for one target in the step in progress.
#[derive(Clone, Debug, FromRow)]
pub struct StoredCheckpoint {
    pub target: String,
    pub step: i64,
    pub generation: i64,
    /// The checkpoint (JSON).
    pub checkpoint: String,
}

/// A stored detector.
#[derive(Clone, Debug, FromRow)]
pub struct StoredDetector {
    pub id: i64,
    pub job_id: i64,
    pub target: String,
    pub step: i64,
    pub genome: String,
    pub rust: String,
}

async fn insert_frames(
    c: &mut sqlx::AnyConnection,
    job: i64,
    frames: &[FrameRecord],
) -> Result<()> {
    for f in frames {
        sqlx::query(
            "INSERT INTO frames (job_id, step, name, image, labels, depth, own_body, info) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(job)
        .bind(f.step.stored())
        .bind(&f.name)
        .bind(&f.image_png)
        .bind(&f.labels_png)
        .bind(&f.depth_png)
        .bind(&f.own_body_png)
        .bind(&f.info)
        .execute(&mut *c)
        .await?;
    }
    Ok(())
}

/// Records an object of the store (already put there); the same key again is the same object.
async fn insert_artifact(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    a: &Artifact,
) -> Result<()> {
    sqlx::query(
        "INSERT INTO artifacts (key, sha256, bytes, media_type) VALUES ($1, $2, $3, $4) \
         ON CONFLICT (key) DO NOTHING",
    )
    .bind(&a.key)
    .bind(&a.sha256)
    .bind(a.bytes)
    .bind(&a.media_type)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// What a named object of the store (anything but a step's recording) belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArtifactOwner {
    /// A report's charts (`validation_mcc.png`, `fitness.png`).
    Experiment(i64),
    /// A detector's exports (`detect.rs`).
    Detector(i64),
}

impl ArtifactOwner {
    /// The table that names the owner's objects, its owner column and the owner's id.
    fn table(self) -> (&'static str, &'static str, i64) {
        match self {
            ArtifactOwner::Experiment(id) => ("experiment_artifacts", "experiment_id", id),
            ArtifactOwner::Detector(id) => ("detector_artifacts", "detector_id", id),
        }
    }
}

impl AsyncDatabase {
    /// Names `artifact` (already put in the store) as `owner`'s `name`, replacing what had
    /// that name before.
    pub async fn record_artifact(
        &self,
        owner: ArtifactOwner,
        name: &str,
        artifact: &Artifact,
    ) -> Result<()> {
        let (table, column, id) = owner.table();
        let mut tx = self.begin_write().await?;
        insert_artifact(&mut tx, artifact).await?;
        sqlx::query(&format!(
            "INSERT INTO {table} ({column}, name, key) VALUES ($1, $2, $3) \
             ON CONFLICT ({column}, name) DO UPDATE SET key = excluded.key"
        ))
        .bind(id)
        .bind(name)
        .bind(&artifact.key)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// The objects named as `owner`'s, by name.
    pub async fn artifacts_of(&self, owner: ArtifactOwner) -> Result<Vec<(String, Artifact)>> {
        let (table, column, id) = owner.table();
        let rows: Vec<(String, String, String, i64, String)> = sqlx::query_as(&format!(
            "SELECT t.name, a.key, a.sha256, a.bytes, a.media_type FROM {table} t \
             JOIN artifacts a ON a.key = t.key WHERE t.{column} = $1 ORDER BY t.name"
        ))
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .into_iter()
            .map(|(name, key, sha256, bytes, media_type)| {
                (
                    name,
                    Artifact {
                        key,
                        sha256,
                        bytes,
                        media_type,
                    },
                )
            })
            .collect())
    }

    /// Records an action, the frames it yielded and the store's objects it names (already
    /// put in the store: the database never names a missing object).
    pub async fn record_action(
        &self,
        lease: &Lease,
        action: &ActionRecord,
        frames: &[FrameRecord],
        artifacts: &[Artifact],
    ) -> Result<()> {
        let mut tx = self.fence(lease).await?;
        for a in artifacts {
            insert_artifact(&mut tx, a).await?;
        }
        sqlx::query(
            "INSERT INTO actions (job_id, step, attempt_id, name, kind, parameters, \
             succeeded, detail, target_moved, frames, recording, grasp) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12)",
        )
        .bind(lease.job.id)
        .bind(action.step)
        .bind(lease.attempt_id)
        .bind(&action.name)
        .bind(action.kind.name())
        .bind(&action.parameters)
        .bind(action.succeeded as i64)
        .bind(&action.detail)
        .bind(action.target_moved)
        .bind(action.frames)
        .bind(&action.recording)
        .bind(&action.grasp)
        .execute(&mut *tx)
        .await?;
        insert_frames(&mut tx, lease.job.id, frames).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Stores frames that no action row accounts for (the validation views).
    pub async fn record_frames(&self, lease: &Lease, frames: &[FrameRecord]) -> Result<()> {
        let mut tx = self.fence(lease).await?;
        insert_frames(&mut tx, lease.job.id, frames).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Keeps the evolver's checkpoint for one target in the step in progress (replacing the
    /// one before).
    pub async fn save_checkpoint(
        &self,
        lease: &Lease,
        checkpoint: &StoredCheckpoint,
    ) -> Result<()> {
        let mut tx = self.fence(lease).await?;
        sqlx::query("DELETE FROM checkpoints WHERE job_id = $1 AND target = $2")
            .bind(lease.job.id)
            .bind(&checkpoint.target)
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "INSERT INTO checkpoints (job_id, target, step, generation, checkpoint) \
             VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(lease.job.id)
        .bind(&checkpoint.target)
        .bind(checkpoint.step)
        .bind(checkpoint.generation)
        .bind(&checkpoint.checkpoint)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Records a finished step: its metrics, detectors, fitness history and the new resume
    /// point. Rows already there for this step are left as they are (a retried step writes
    /// nothing twice).
    pub async fn record_step(&self, lease: &Lease, record: &StepRecord) -> Result<()> {
        let (job, attempt) = (lease.job.id, lease.attempt_id);
        let mut tx = self.fence(lease).await?;
        for m in &record.metrics {
            sqlx::query(
                "INSERT INTO metrics (job_id, target, eval_set, step, name, value, attempt_id) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT DO NOTHING",
            )
            .bind(job)
            .bind(&m.target)
            .bind(<&str>::from(m.eval_set))
            .bind(record.step)
            .bind(<&str>::from(m.name))
            .bind(m.value)
            .bind(attempt)
            .execute(&mut *tx)
            .await?;
        }
        for d in &record.detectors {
            sqlx::query(
                "INSERT INTO detectors (job_id, attempt_id, target, step, genome_hash, genome, \
                 rust) VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT DO NOTHING",
            )
            .bind(job)
            .bind(attempt)
            .bind(&d.target)
            .bind(record.step)
            .bind(&d.genome_hash)
            .bind(&d.genome)
            .bind(&d.rust)
            .execute(&mut *tx)
            .await?;
        }
        for (target, generation, fitness) in &record.fitness {
            sqlx::query(
                "INSERT INTO fitness (job_id, target, step, generation, fitness) \
                 VALUES ($1, $2, $3, $4, $5) ON CONFLICT DO NOTHING",
            )
            .bind(job)
            .bind(target)
            .bind(record.step)
            .bind(generation)
            .bind(fitness)
            .execute(&mut *tx)
            .await?;
        }
        sqlx::query("DELETE FROM checkpoints WHERE job_id = $1")
            .bind(job)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET progress = $1 WHERE id = $2")
            .bind(&record.progress)
            .bind(job)
            .execute(&mut *tx)
            .await?;
        crate::job_queue::log_event(&mut tx, self.backend(), job, Some(record.step)).await?;
        tx.commit().await?;
        Ok(())
    }

    /// The actions a job performed, in order.
    pub async fn actions(&self, job: i64) -> Result<Vec<ActionRecord>> {
        Ok(sqlx::query_as::<_, ActionRecord>(
            "SELECT step, name, kind, parameters, succeeded, detail, target_moved, frames, \
             recording, grasp FROM actions WHERE job_id = $1 ORDER BY step",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The frames a job collected, in step order.
    pub async fn frames(&self, job: i64) -> Result<Vec<FrameRecord>> {
        Ok(sqlx::query_as::<_, FrameRecord>(
            "SELECT step, name, image, labels, depth, own_body, info FROM frames WHERE job_id = $1 \
             ORDER BY step, name",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A job's frames of one step (or its validation views), by name.
    pub async fn step_frames(&self, job: i64, step: FrameStep) -> Result<Vec<FrameRecord>> {
        Ok(sqlx::query_as::<_, FrameRecord>(
            "SELECT step, name, image, labels, depth, own_body, info FROM frames \
             WHERE job_id = $1 AND step = $2 ORDER BY name",
        )
        .bind(job)
        .bind(step.stored())
        .fetch_all(&self.pool)
        .await?)
    }

    /// The checkpoints kept for a job's step in progress.
    pub async fn checkpoints(&self, job: i64) -> Result<Vec<StoredCheckpoint>> {
        Ok(sqlx::query_as::<_, StoredCheckpoint>(
            "SELECT target, step, generation, checkpoint FROM checkpoints WHERE job_id = $1 \
             ORDER BY target",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn detector(&self, id: i64) -> Result<StoredDetector> {
        sqlx::query_as::<_, StoredDetector>(
            "SELECT id, job_id, target, step, genome, rust FROM detectors WHERE id = $1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?
        .ok_or(DbError::NoDetector(id))
    }
}

#[cfg(test)]
mod tests {
    use super::FrameStep;

    #[test]
    fn a_frame_step_reads_back_as_it_is_stored_and_a_wrong_one_is_named() {
        for step in [
            FrameStep::Validation,
            FrameStep::Step(0),
            FrameStep::Step(7),
        ] {
            assert_eq!(FrameStep::try_from(step.stored()), Ok(step));
        }
        assert!(FrameStep::Validation < FrameStep::Step(0));
        let wrong = FrameStep::try_from(-2).unwrap_err();
        assert!(wrong.contains("step -2"), "{wrong}");
    }
}
