//! The JSON API under `/api/v1`, and its OpenAPI document (generated from these handlers by
//! utoipa and served as JSON at `/api/v1/openapi.json`).
//!
//! Listings are paginated by id (`after`, `before`) with a `limit` of at most
//! [`crate::PAGE_LIMIT`]; each answer says where the next page starts.

use crate::error::{ApiError, ApiResult};
use crate::{Shared, PAGE_LIMIT, QUERY_ROW_LIMIT, QUERY_TIME_LIMIT};
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use db::service::{
    AttemptRow, DetectorRow, ExperimentSummary, FrameName, JobRow, MetricRow, WorkerLease,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use utoipa::{IntoParams, OpenApi, ToSchema};

pub fn routes() -> Router<Shared> {
    Router::new()
        .route("/api/v1/openapi.json", get(openapi))
        .route(
            "/api/v1/experiments",
            get(list_experiments).post(create_experiment),
        )
        .route("/api/v1/specs/check", post(check_spec))
        .route("/api/v1/experiments/{id}", get(get_experiment))
        .route("/api/v1/jobs", get(list_jobs))
        .route("/api/v1/jobs/{id}", get(get_job))
        .route("/api/v1/jobs/{id}/cancel", post(cancel_job))
        .route("/api/v1/workers", get(workers))
        .route("/api/v1/query", post(query))
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "evovis",
        description = "Experiments, jobs, detectors and results of the evovis interaction-learning loop. Writes need `Authorization: Bearer TOKEN`."
    ),
    paths(
        list_experiments,
        create_experiment,
        check_spec,
        get_experiment,
        list_jobs,
        get_job,
        cancel_job,
        workers,
        query,
        crate::media::detector_file,
        crate::media::detector_export,
        crate::media::frame_png,
        crate::media::label_png,
        crate::media::detector_mask_png,
        crate::media::recording,
        crate::event_stream::events
    ),
    components(schemas(
        ExperimentSummary, JobRow, AttemptRow, MetricRow, DetectorRow, FrameName, WorkerLease,
        db::JobState, db::ActionRecord, db::service::Event,
        ExperimentPage, Submitted, SpecBody, Checked, ExperimentDetail, ActionGainRow,
        JobPage, JobDetail, Cancelled, QueryBody, QueryAnswer, ErrorBody
    )),
    modifiers(&BearerScheme)
)]
pub struct ApiDoc;

/// Declares the `bearer` scheme the writes name.
struct BearerScheme;

impl utoipa::Modify for BearerScheme {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme(
                "bearer",
                SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
            );
    }
}

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

/// Every error's body.
#[derive(Serialize, ToSchema)]
pub struct ErrorBody {
    pub error: String,
}

fn limit_of(limit: Option<i64>, default: i64) -> ApiResult<i64> {
    let limit = limit.unwrap_or(default);
    if !(1..=PAGE_LIMIT).contains(&limit) {
        return Err(ApiError::BadRequest(format!(
            "`limit` must lie in 1..={PAGE_LIMIT} (got {limit})"
        )));
    }
    Ok(limit)
}

#[derive(Deserialize, IntoParams)]
pub struct ExperimentsQuery {
    /// Only experiments with ids below this (the previous page's `next_before`).
    pub before: Option<i64>,
    pub limit: Option<i64>,
}

#[derive(Serialize, ToSchema)]
pub struct ExperimentPage {
    pub experiments: Vec<ExperimentSummary>,
    /// Where the next (older) page starts, if there is one.
    pub next_before: Option<i64>,
}

/// Experiments, newest first, with their jobs counted by state.
#[utoipa::path(get, path = "/api/v1/experiments", params(ExperimentsQuery),
    responses((status = 200, body = ExperimentPage)))]
pub async fn list_experiments(
    State(app): State<Shared>,
    Query(q): Query<ExperimentsQuery>,
) -> ApiResult<Json<ExperimentPage>> {
    let limit = limit_of(q.limit, 50)?;
    let experiments = app.db.experiments_page(q.before, limit).await?;
    let next_before = (experiments.len() as i64 == limit)
        .then(|| experiments.last().map(|e| e.id))
        .flatten();
    Ok(Json(ExperimentPage {
        experiments,
        next_before,
    }))
}

/// A spec as JSON: its TOML text (or the spec itself as an object), and the files it names
/// (a scene, a repertoire, an MJCF model) by the names it uses. No file on the server is read.
#[derive(Deserialize, ToSchema)]
pub struct SpecBody {
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
    #[serde(default)]
    pub files: BTreeMap<String, String>,
}

/// The spec's TOML text and files, from a TOML body or a JSON one.
pub fn spec_of(headers: &HeaderMap, body: &[u8]) -> ApiResult<(String, BTreeMap<String, String>)> {
    let text = std::str::from_utf8(body)
        .map_err(|_| ApiError::BadRequest("the request body is not UTF-8 text".into()))?;
    let json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|t| t.starts_with("application/json"));
    if !json {
        return Ok((text.to_string(), BTreeMap::new()));
    }
    let body: SpecBody = serde_json::from_str(text)
        .map_err(|e| ApiError::BadRequest(format!("the JSON body: {e}")))?;
    let toml_text = match body.spec {
        serde_json::Value::String(s) => s,
        serde_json::Value::Object(_) => {
            let value: toml::Value = serde_json::from_value(body.spec).map_err(|e| {
                ApiError::BadRequest(format!("field `spec`: not a spec TOML can hold: {e}"))
            })?;
            toml::to_string(&value).map_err(|e| {
                ApiError::BadRequest(format!("field `spec`: not a spec TOML can hold: {e}"))
            })?
        }
        _ => {
            return Err(ApiError::BadRequest(
                "field `spec`: give the spec's TOML text or the spec as an object".into(),
            ))
        }
    };
    Ok((toml_text, body.files))
}

/// What a submit queued.
#[derive(Serialize, ToSchema)]
pub struct Submitted {
    pub experiment: i64,
    pub name: String,
    pub jobs: Vec<i64>,
}

/// Checks a spec whole, exactly as `evovis submit` does, and queues its jobs (all or nothing).
#[utoipa::path(post, path = "/api/v1/experiments",
    request_body(content = SpecBody, description = "The spec: TOML text (`application/toml`) or JSON", content_type = "application/json"),
    responses((status = 201, body = Submitted), (status = 400, body = ErrorBody, description = "The spec is wrong: the message names the field; nothing was queued"), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn create_experiment(
    State(app): State<Shared>,
    headers: HeaderMap,
    body: axum::body::Bytes,
) -> ApiResult<Response> {
    app.auth.check_write(&headers, None)?;
    let (text, files) = spec_of(&headers, &body)?;
    let submitted = submit(&app, &text, &files).await?;
    Ok((StatusCode::CREATED, Json(submitted)).into_response())
}

/// Checks and queues a spec with its files; a spec error is the client's.
pub async fn submit(
    app: &Shared,
    text: &str,
    files: &BTreeMap<String, String>,
) -> ApiResult<Submitted> {
    use orchestrator::queue::SubmitError;
    let s = orchestrator::queue::submit_sent(&app.db, text, files)
        .await
        .map_err(|e| match e {
            SubmitError::Spec(e) => ApiError::BadRequest(format!("{e:#}")),
            SubmitError::Database(e) => ApiError::from(e),
        })?;
    Ok(Submitted {
        experiment: s.experiment,
        name: s.spec.name,
        jobs: s.jobs,
    })
}

/// What a spec would queue.
#[derive(Serialize, ToSchema)]
pub struct Checked {
    pub name: String,
    /// One label per job (`scene=… labels=… strategy=… seed=…`).
    pub jobs: Vec<String>,
}

/// Checks a spec as a submit would, and queues nothing.
pub fn check(text: &str, files: &BTreeMap<String, String>) -> ApiResult<Checked> {
    let (spec, jobs) = orchestrator::spec::load_sent(text, "the spec", files, &[])
        .map_err(|e| ApiError::BadRequest(format!("{e:#}")))?;
    Ok(Checked {
        name: spec.name,
        jobs: jobs.iter().map(|j| j.label()).collect(),
    })
}

/// Checks a spec exactly as a submit would, and queues nothing.
#[utoipa::path(post, path = "/api/v1/specs/check", request_body = SpecBody,
    responses((status = 200, body = Checked), (status = 400, body = ErrorBody)))]
pub async fn check_spec(headers: HeaderMap, body: axum::body::Bytes) -> ApiResult<Json<Checked>> {
    let (text, files) = spec_of(&headers, &body)?;
    Ok(Json(check(&text, &files)?))
}

/// One action's gains over an experiment's jobs.
#[derive(Clone, Serialize, ToSchema)]
pub struct ActionGainRow {
    pub action: String,
    pub taken: usize,
    pub mean_change: f64,
    pub sd: f64,
    pub helped: usize,
    /// The mean change's 95% bootstrap interval.
    pub low: Option<f64>,
    pub high: Option<f64>,
}

/// One strategy's validation MCC after k actions: mean and 95% interval per k.
#[derive(Clone, Serialize, ToSchema)]
pub struct CurveRow {
    pub strategy: String,
    pub steps: Vec<f64>,
    pub mean: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

#[derive(Clone, Serialize, ToSchema)]
pub struct ExperimentDetail {
    pub experiment: ExperimentSummary,
    /// The spec as submitted (TOML).
    pub spec: String,
    pub actions: Vec<ActionGainRow>,
    pub curves: Vec<CurveRow>,
    /// The report's tables of the learner's stability, failed actions and the reviewer's
    /// statistics (interquartile mean, probability of improvement, Holm, power), as text.
    pub verdicts: String,
}

/// The data of an experiment's page: its report's per-action gains and curves. The report's
/// bootstrap intervals cost time in proportion to the experiment's size, so a report is
/// computed once per change: it is kept with the id of the experiment's newest event, and
/// computed anew only when a newer one exists.
pub async fn experiment_detail(app: &Shared, id: i64) -> ApiResult<ExperimentDetail> {
    let version = app.db.last_event_of(id).await?;
    if let Some((v, detail)) = app
        .reports
        .lock()
        .map_err(|_| anyhow::anyhow!("the report cache"))?
        .get(&id)
    {
        if *v == version {
            return Ok(detail.clone());
        }
    }
    let detail = compute_detail(app, id).await?;
    let mut cache = app
        .reports
        .lock()
        .map_err(|_| anyhow::anyhow!("the report cache"))?;
    if cache.len() > 256 {
        cache.clear();
    }
    cache.insert(id, (version, detail.clone()));
    Ok(detail)
}

async fn compute_detail(app: &Shared, id: i64) -> ApiResult<ExperimentDetail> {
    let (experiment, spec) = app.db.experiment_summary(id).await?;
    let report = orchestrator::report::Report::of_async(&app.db, &id.to_string()).await?;
    Ok(ExperimentDetail {
        experiment,
        spec,
        verdicts: report.verdicts.text(),
        actions: report
            .actions
            .iter()
            .map(|a| ActionGainRow {
                action: a.action.clone(),
                taken: a.taken,
                mean_change: a.mean_change,
                sd: a.sd,
                helped: a.helped,
                low: a.interval.map(|i| i.lo),
                high: a.interval.map(|i| i.hi),
            })
            .collect(),
        curves: report
            .validation_curves
            .iter()
            .map(|c| CurveRow {
                strategy: c.strategy.clone(),
                steps: c.mean.iter().map(|p| p.0).collect(),
                mean: c.mean.iter().map(|p| p.1).collect(),
                low: c.band.iter().map(|p| p.1).collect(),
                high: c.band.iter().map(|p| p.2).collect(),
            })
            .collect(),
    })
}

/// An experiment: its spec, its jobs by state, per-action gains and validation curves.
#[utoipa::path(get, path = "/api/v1/experiments/{id}",
    responses((status = 200, body = ExperimentDetail), (status = 404, body = ErrorBody)))]
pub async fn get_experiment(
    State(app): State<Shared>,
    Path(id): Path<i64>,
) -> ApiResult<Json<ExperimentDetail>> {
    Ok(Json(experiment_detail(&app, id).await?))
}

#[derive(Deserialize, IntoParams)]
pub struct JobsQuery {
    pub experiment: Option<i64>,
    /// queued, running, succeeded, failed or cancelled.
    pub state: Option<String>,
    /// Jobs with ids above this (the previous page's `next_after`).
    pub after: Option<i64>,
    pub limit: Option<i64>,
}

#[derive(Serialize, ToSchema)]
pub struct JobPage {
    pub jobs: Vec<JobRow>,
    pub next_after: Option<i64>,
}

/// Jobs in id order, by experiment and state, a page at a time.
#[utoipa::path(get, path = "/api/v1/jobs", params(JobsQuery),
    responses((status = 200, body = JobPage), (status = 400, body = ErrorBody)))]
pub async fn list_jobs(
    State(app): State<Shared>,
    Query(q): Query<JobsQuery>,
) -> ApiResult<Json<JobPage>> {
    Ok(Json(jobs_page(&app, &q).await?))
}

pub async fn jobs_page(app: &Shared, q: &JobsQuery) -> ApiResult<JobPage> {
    let limit = limit_of(q.limit, 100)?;
    let state = match q.state.as_deref().filter(|s| !s.is_empty()) {
        None => None,
        Some(s) => Some(s.parse::<db::JobState>().map_err(|_| {
            ApiError::BadRequest(format!(
                "`state` `{s}` is not one of queued, running, succeeded, failed, cancelled"
            ))
        })?),
    };
    let jobs = app
        .db
        .jobs_page(q.experiment, state, q.after.unwrap_or(0), limit)
        .await?;
    let next_after = (jobs.len() as i64 == limit)
        .then(|| jobs.last().map(|j| j.id))
        .flatten();
    Ok(JobPage { jobs, next_after })
}

#[derive(Serialize, ToSchema)]
pub struct JobDetail {
    pub job: JobRow,
    /// The job's own spec (JSON), as the worker reads it.
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
    pub steps: Vec<db::ActionRecord>,
    pub attempts: Vec<AttemptRow>,
    pub metrics: Vec<MetricRow>,
    pub detectors: Vec<DetectorRow>,
    pub frames: Vec<FrameName>,
    /// Said plainly when the job ended without any recorded metric.
    pub note: Option<String>,
}

pub async fn job_detail(app: &Shared, id: i64) -> ApiResult<JobDetail> {
    let whole = app.db.job(id).await?;
    let job = app.db.job_row(id).await?;
    let metrics = app.db.metrics(id).await?;
    let note = (!job.state.is_open() && metrics.is_empty()).then(|| {
        format!(
            "this job {} without recording any metric",
            match job.state {
                db::JobState::Succeeded => "succeeded",
                db::JobState::Failed => "failed",
                _ => "ended",
            }
        )
    });
    Ok(JobDetail {
        spec: serde_json::from_str(&whole.spec).unwrap_or(serde_json::Value::Null),
        steps: app.db.actions(id).await?,
        attempts: app.db.attempts(id).await?,
        detectors: app.db.detectors_of(id).await?,
        frames: app.db.frame_names(id).await?,
        metrics,
        job,
        note,
    })
}

/// A job: its steps, attempts (with their errors), metrics, detectors and frames.
#[utoipa::path(get, path = "/api/v1/jobs/{id}",
    responses((status = 200, body = JobDetail), (status = 404, body = ErrorBody)))]
pub async fn get_job(State(app): State<Shared>, Path(id): Path<i64>) -> ApiResult<Json<JobDetail>> {
    Ok(Json(job_detail(&app, id).await?))
}

#[derive(Serialize, ToSchema)]
pub struct Cancelled {
    pub job: i64,
    /// The state it was in.
    pub was: db::JobState,
    /// Whether it was still queued or running (and so is cancelled now).
    pub cancelled: bool,
}

/// Cancels a job: a queued one never starts, a running one stops at its next write.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/cancel",
    responses((status = 200, body = Cancelled), (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn cancel_job(
    State(app): State<Shared>,
    headers: HeaderMap,
    Path(id): Path<i64>,
) -> ApiResult<Json<Cancelled>> {
    app.auth.check_write(&headers, None)?;
    let was = app.db.cancel(id).await?;
    Ok(Json(Cancelled {
        job: id,
        was,
        cancelled: was.is_open(),
    }))
}

/// The leases held now: which worker holds which job, and its last heartbeat.
#[utoipa::path(get, path = "/api/v1/workers", responses((status = 200, body = Vec<WorkerLease>)))]
pub async fn workers(State(app): State<Shared>) -> ApiResult<Json<Vec<WorkerLease>>> {
    Ok(Json(app.db.workers().await?))
}

#[derive(Deserialize, ToSchema)]
pub struct QueryBody {
    pub sql: String,
}

#[derive(Serialize, ToSchema)]
pub struct QueryAnswer {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<db::Value>>,
    /// More rows matched than the limit returns.
    pub truncated: bool,
    pub row_limit: usize,
}

/// Runs users' SQL as `evovis query` does (read-only; views `job_results`, `action_gains`),
/// with a row limit and a time limit.
pub async fn run_query(app: &Shared, sql: &str) -> ApiResult<QueryAnswer> {
    if sql.trim().is_empty() {
        return Err(ApiError::BadRequest("field `sql` is empty".into()));
    }
    let (table, truncated) = app
        .reader
        .query_limited(sql, QUERY_ROW_LIMIT, QUERY_TIME_LIMIT)
        .await?;
    Ok(QueryAnswer {
        columns: table.columns,
        rows: table.rows,
        truncated,
        row_limit: QUERY_ROW_LIMIT,
    })
}

/// Read-only SQL, with a row limit and a time limit.
#[utoipa::path(post, path = "/api/v1/query", request_body = QueryBody,
    responses((status = 200, body = QueryAnswer), (status = 400, body = ErrorBody, description = "Not read-only, or the database refused it"), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn query(
    State(app): State<Shared>,
    headers: HeaderMap,
    Json(body): Json<QueryBody>,
) -> ApiResult<Json<QueryAnswer>> {
    app.auth.check_write(&headers, None)?;
    Ok(Json(run_query(&app, &body.sql).await?))
}
