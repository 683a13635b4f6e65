//! A job's profile: where each step's wall time went, phase by phase, so that what makes an
//! experiment slow is read from its own jobs rather than guessed.

use crate::{AsyncDatabase, Lease, Result};
use serde::Serialize;
use sqlx::FromRow;

/// A phase of a step of the loop. Stored as its snake_case name.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Serialize,
    strum::IntoStaticStr,
    strum::EnumString,
    strum::VariantArray,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Phase {
    /// Before a job's first step (or a resumed job's next): reading the scene, rendering the
    /// validation views, starting the simulator, replaying what was done.
    Setup,
    /// Simulating and rendering the action, and storing its frames and record.
    Act,
    /// The ceiling's (`hindsight`'s) tries of every action from the step's state.
    Tries,
    /// Making the training labels of every frame so far.
    Labels,
    /// Retraining each target's detector.
    Evolve,
    /// Scoring the detectors on the training, held-out and validation frames; exporting them.
    Score,
    /// The detectors' uncertainty on the latest views.
    Measure,
    /// Writing the step's results into the database.
    Write,
}

/// How long one phase of one step of a job took.
#[derive(Clone, Debug, PartialEq, Serialize, FromRow)]
pub struct PhaseTime {
    pub step: i64,
    pub phase: String,
    pub secs: f64,
}

impl AsyncDatabase {
    /// Keeps how long each phase of `step` took (fenced by the lease; a step whose profile is
    /// there already keeps the first).
    pub async fn record_phases(
        &self,
        lease: &Lease,
        step: i64,
        phases: &[(Phase, f64)],
    ) -> Result<()> {
        let mut tx = self.fence(lease).await?;
        for (phase, secs) in phases {
            sqlx::query(
                "INSERT INTO phases (job_id, step, phase, secs) VALUES ($1, $2, $3, $4) \
                 ON CONFLICT DO NOTHING",
            )
            .bind(lease.job.id)
            .bind(step)
            .bind(<&str>::from(*phase))
            .bind(secs)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// A job's profile, by step and then in the order of the phases in a step.
    pub async fn phases(&self, job: i64) -> Result<Vec<PhaseTime>> {
        let mut rows = sqlx::query_as::<_, PhaseTime>(
            "SELECT step, phase, secs FROM phases WHERE job_id = $1 ORDER BY step",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?;
        rows.sort_by_key(|r| (r.step, r.phase.parse::<Phase>().ok()));
        Ok(rows)
    }

    /// Seconds spent in each phase over all of an experiment's jobs, in the order of the phases.
    pub async fn experiment_phases(&self, experiment: i64) -> Result<Vec<(Phase, f64)>> {
        let rows: Vec<(String, f64)> = sqlx::query_as(
            "SELECT p.phase, SUM(p.secs) FROM phases p JOIN jobs j ON j.id = p.job_id \
             WHERE j.experiment_id = $1 GROUP BY p.phase",
        )
        .bind(experiment)
        .fetch_all(&self.pool)
        .await?;
        let mut out: Vec<(Phase, f64)> = rows
            .into_iter()
            .filter_map(|(phase, secs)| Some((phase.parse().ok()?, secs)))
            .collect();
        out.sort_by_key(|(phase, _)| *phase);
        Ok(out)
    }
}
