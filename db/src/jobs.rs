//! What a job is to the queue: its states, how an attempt ends, the job as stored, the lease a
//! worker holds on it, and the outcome a worker reports. The queue's statements are in
//! `job_queue.rs`.

use serde::{Deserialize, Serialize};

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
