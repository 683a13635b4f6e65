//! Reading across jobs: experiments by id or name, job counts, and the aggregates the report's
//! tables and charts are drawn from, each as a named row.

use crate::{AsyncDatabase, DbError, JobState, Result};
use serde::Serialize;
use sqlx::FromRow;

/// How many jobs are in one state.
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct StateCount {
    #[sqlx(try_from = "String")]
    pub state: JobState,
    pub jobs: i64,
}

/// What one action a job performed changed in validation MCC, averaged over its targets.
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct ActionGain {
    pub job_id: i64,
    pub step: i64,
    pub action: String,
    pub improvement: f64,
}

/// Validation MCC (averaged over targets) of one job after one step.
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct ValidationPoint {
    pub job_id: i64,
    pub strategy: String,
    pub seed: i64,
    pub step: i64,
    pub mcc: f64,
}

/// Whether one action of a job (after its baseline) did what it was asked.
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct ActionOutcomeRow {
    pub job_id: i64,
    pub step: i64,
    pub succeeded: bool,
}

/// Training fitness of one target's evolution at one generation (counted over the whole job).
#[derive(Clone, Debug, Serialize, FromRow)]
pub struct FitnessPoint {
    pub job_id: i64,
    pub target: String,
    /// The step whose retraining the generation belongs to.
    pub step: i64,
    pub generation: i64,
    pub fitness: f64,
}

#[derive(FromRow)]
struct ExperimentRow {
    id: i64,
    name: String,
}

impl AsyncDatabase {
    /// Job counts by state.
    pub async fn counts(&self) -> Result<Vec<StateCount>> {
        Ok(sqlx::query_as::<_, StateCount>(
            "SELECT state, COUNT(*) AS jobs FROM jobs GROUP BY state ORDER BY state",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    /// An experiment's id and name, from its id or its (latest) name.
    pub async fn experiment(&self, key: &str) -> Result<(i64, String)> {
        let row = match key.parse::<i64>() {
            Ok(id) => {
                sqlx::query_as::<_, ExperimentRow>("SELECT id, name FROM experiments WHERE id = $1")
                    .bind(id)
                    .fetch_optional(&self.pool)
                    .await?
            }
            Err(_) => {
                sqlx::query_as::<_, ExperimentRow>(
                    "SELECT id, name FROM experiments WHERE name = $1 ORDER BY id DESC LIMIT 1",
                )
                .bind(key)
                .fetch_optional(&self.pool)
                .await?
            }
        };
        let row = row.ok_or_else(|| DbError::NoExperiment(key.to_string()))?;
        Ok((row.id, row.name))
    }

    /// Every action an experiment's jobs performed with the change it brought (see the
    /// `action_gains` view), in job and step order.
    pub async fn action_gains(&self, experiment: i64) -> Result<Vec<ActionGain>> {
        Ok(sqlx::query_as::<_, ActionGain>(
            "SELECT job_id, step, action, AVG(improvement) AS improvement FROM action_gains \
             WHERE experiment_id = $1 GROUP BY job_id, step, action ORDER BY job_id, step",
        )
        .bind(experiment)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Validation MCC after every step of an experiment's jobs.
    pub async fn validation_curves(&self, experiment: i64) -> Result<Vec<ValidationPoint>> {
        Ok(sqlx::query_as::<_, ValidationPoint>(
            "SELECT j.id AS job_id, j.strategy, j.seed, m.step, AVG(m.value) AS mcc \
             FROM metrics m JOIN jobs j ON j.id = m.job_id WHERE j.experiment_id = $1 \
             AND m.eval_set = 'validation' AND m.name = 'mcc' \
             GROUP BY j.id, j.strategy, j.seed, m.step ORDER BY j.id, m.step",
        )
        .bind(experiment)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Whether each action after the baseline of an experiment's jobs succeeded, in job and step
    /// order.
    pub async fn action_outcomes(&self, experiment: i64) -> Result<Vec<ActionOutcomeRow>> {
        let rows: Vec<(i64, i64, i64)> = sqlx::query_as(
            "SELECT a.job_id, a.step, a.succeeded FROM actions a JOIN jobs j ON j.id = a.job_id \
             WHERE j.experiment_id = $1 AND a.step > 0 ORDER BY a.job_id, a.step",
        )
        .bind(experiment)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .into_iter()
            .map(|(job_id, step, succeeded)| ActionOutcomeRow {
                job_id,
                step,
                succeeded: succeeded != 0,
            })
            .collect())
    }

    /// The fitness histories of an experiment's evolution runs.
    pub async fn fitness_curves(&self, experiment: i64) -> Result<Vec<FitnessPoint>> {
        Ok(sqlx::query_as::<_, FitnessPoint>(
            "SELECT f.job_id, f.target, f.step, f.generation, f.fitness FROM fitness f \
             JOIN jobs j ON j.id = f.job_id WHERE j.experiment_id = $1 \
             ORDER BY f.job_id, f.target, f.generation",
        )
        .bind(experiment)
        .fetch_all(&self.pool)
        .await?)
    }

    /// How many generations each of a job's retrainings ran, by target and step: (target, step,
    /// generations), one fitness row each; a step that retrained nothing has none.
    pub async fn generations(&self, job: i64) -> Result<Vec<(String, i64, i64)>> {
        Ok(sqlx::query_as(
            "SELECT target, step, COUNT(*) FROM fitness WHERE job_id = $1 \
             GROUP BY target, step ORDER BY target, step",
        )
        .bind(job)
        .fetch_all(&self.pool)
        .await?)
    }

    /// How many rows each table holds for one job (for checking that nothing was lost or
    /// written twice).
    pub async fn row_counts(&self, job: i64) -> Result<Vec<(String, i64)>> {
        let mut out = Vec::new();
        for table in [
            "actions",
            "frames",
            "detectors",
            "fitness",
            "metrics",
            "attempts",
        ] {
            let (n,): (i64,) =
                sqlx::query_as(&format!("SELECT COUNT(*) FROM {table} WHERE job_id = $1"))
                    .bind(job)
                    .fetch_one(&self.pool)
                    .await?;
            out.push((table.to_string(), n));
        }
        Ok(out)
    }
}
