//! The dashboard: server-rendered pages (askama templates in `templates/`), tables first, a
//! page of jobs at a time; charts are drawn in the browser by uPlot from the JSON API once the
//! table is there, and rows update live from the event stream (`assets/app.js`), one fetch at
//! a time per row, so a busy queue cannot pile requests up.
//!
//! The scripts (htmx, uPlot) are vendored in `assets/vendor/`, copied once from their npm
//! packages, and compiled into the binary: building needs no node and serving no network.

use crate::api::{self, JobsQuery};
use crate::auth::Caller;
use crate::error::{ApiError, ApiResult};
use crate::Shared;
use askama::Template;
use axum::extract::{Multipart, Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{Html, IntoResponse, Redirect, Response};
use axum::routing::get;
use axum::{Form, Router};
use serde::Deserialize;
use std::collections::BTreeMap;

pub fn routes() -> Router<Shared> {
    Router::new()
        .route("/", get(experiments_page))
        .route("/experiments/{id}", get(experiment_page))
        .route("/jobs/{id}", get(job_page))
        .route("/detectors/{id}", get(detector_page))
        .route("/submit", get(submit_page).post(submit_form))
        .route("/query", get(query_page).post(query_form))
        .route("/workers", get(workers_page))
        .route("/fragments/jobs/{id}", get(job_row_fragment))
        .route("/fragments/experiments/{id}", get(experiment_row_fragment))
        .route(
            "/fragments/experiments/{id}/counts",
            get(experiment_counts_fragment),
        )
        .route("/fragments/check", axum::routing::post(check_fragment))
        .route("/assets/{*file}", get(asset))
}

/// What every page's frame shows: whether the browser is logged in, and its CSRF token.
pub struct Session {
    pub logged_in: bool,
    pub csrf: String,
}

pub(crate) fn session(app: &Shared, headers: &HeaderMap) -> Session {
    let logged_in = app.auth.caller(headers) != Caller::Anonymous;
    Session {
        logged_in,
        csrf: if logged_in {
            app.auth.csrf().to_string()
        } else {
            String::new()
        },
    }
}

pub(crate) fn render(t: &impl Template) -> ApiResult<Response> {
    let html = t
        .render()
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("a template: {e}")))?;
    Ok(Html(html).into_response())
}

/// Seconds since the Unix epoch, as a person reads them (UTC).
pub fn when(t: &f64) -> String {
    let secs = *t as i64;
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}

pub fn opt_when(t: &Option<f64>) -> String {
    t.as_ref().map(when).unwrap_or_default()
}

#[derive(Template)]
#[template(path = "experiments.html")]
struct ExperimentsPage {
    session: Session,
    experiments: Vec<db::service::ExperimentSummary>,
    next_before: Option<i64>,
}

#[derive(Deserialize)]
struct Before {
    before: Option<i64>,
}

async fn experiments_page(
    State(app): State<Shared>,
    headers: HeaderMap,
    Query(q): Query<Before>,
) -> ApiResult<Response> {
    let limit = 50;
    let experiments = app.db.experiments_page(q.before, limit).await?;
    let next_before = (experiments.len() as i64 == limit)
        .then(|| experiments.last().map(|e| e.id))
        .flatten();
    render(&ExperimentsPage {
        session: session(&app, &headers),
        experiments,
        next_before,
    })
}

#[derive(Template)]
#[template(path = "experiment_row.html")]
struct ExperimentRow {
    e: db::service::ExperimentSummary,
}

async fn experiment_row_fragment(
    State(app): State<Shared>,
    Path(id): Path<i64>,
) -> ApiResult<Response> {
    let (e, _) = app.db.experiment_summary(id).await?;
    render(&ExperimentRow { e })
}

#[derive(Template)]
#[template(path = "experiment_counts.html")]
struct ExperimentCounts {
    e: db::service::ExperimentSummary,
}

async fn experiment_counts_fragment(
    State(app): State<Shared>,
    Path(id): Path<i64>,
) -> ApiResult<Response> {
    let (e, _) = app.db.experiment_summary(id).await?;
    render(&ExperimentCounts { e })
}

#[derive(Template)]
#[template(path = "experiment.html")]
struct ExperimentPage {
    session: Session,
    detail: api::ExperimentDetail,
    jobs: api::JobPage,
    curves_json: String,
    state: String,
}

async fn experiment_page(
    State(app): State<Shared>,
    headers: HeaderMap,
    Path(id): Path<i64>,
    Query(mut q): Query<JobsQuery>,
) -> ApiResult<Response> {
    q.experiment = Some(id);
    let detail = api::experiment_detail(&app, id).await?;
    let jobs = api::jobs_page(&app, &q).await?;
    let curves_json = serde_json::to_string(&detail.curves).map_err(anyhow::Error::from)?;
    render(&ExperimentPage {
        session: session(&app, &headers),
        detail,
        jobs,
        curves_json,
        state: q.state.unwrap_or_default(),
    })
}

#[derive(Template)]
#[template(path = "job_row.html")]
struct JobRowFragment {
    j: db::service::JobRow,
}

async fn job_row_fragment(State(app): State<Shared>, Path(id): Path<i64>) -> ApiResult<Response> {
    render(&JobRowFragment {
        j: app.db.job_row(id).await?,
    })
}

/// One step of a job as its page shows it: the action and the frames of both eyes.
pub struct StepView {
    pub action: db::ActionRecord,
    pub frames: Vec<String>,
}

#[derive(Template)]
#[template(path = "job.html")]
struct JobPage {
    session: Session,
    detail: api::JobDetail,
    steps: Vec<StepView>,
    validation_frames: Vec<String>,
    target: String,
    metrics_json: String,
    /// Where each step's time went, as `evovis status` prints it; empty before a step ends.
    profile: String,
}

async fn job_page(
    State(app): State<Shared>,
    headers: HeaderMap,
    Path(id): Path<i64>,
) -> ApiResult<Response> {
    let detail = api::job_detail(&app, id).await?;
    let mut by_step: BTreeMap<i64, Vec<String>> = BTreeMap::new();
    for f in &detail.frames {
        by_step.entry(f.step).or_default().push(f.name.clone());
    }
    let steps = detail
        .steps
        .iter()
        .map(|a| StepView {
            action: a.clone(),
            frames: by_step.get(&a.step).cloned().unwrap_or_default(),
        })
        .collect();
    let target = detail.spec["targets"][0].as_str().unwrap_or("").to_string();
    let metrics_json = serde_json::to_string(&detail.metrics).map_err(anyhow::Error::from)?;
    let phases = app.db.phases(id).await?;
    let profile = if phases.is_empty() {
        String::new()
    } else {
        orchestrator::profile::table(&phases)
    };
    render(&JobPage {
        profile,
        session: session(&app, &headers),
        validation_frames: by_step.get(&-1).cloned().unwrap_or_default(),
        steps,
        target,
        metrics_json,
        detail,
    })
}

#[derive(Template)]
#[template(path = "detector.html")]
struct DetectorPage {
    session: Session,
    d: db::StoredDetector,
    program: Vec<String>,
    train_mcc: String,
}

async fn detector_page(
    State(app): State<Shared>,
    headers: HeaderMap,
    Path(id): Path<i64>,
) -> ApiResult<Response> {
    let d = app.db.detector(id).await?;
    let genome = d.genome.clone();
    let title = format!("detector {id}");
    let (program, train_mcc) = tokio::task::spawn_blocking(move || -> ApiResult<_> {
        let (program, _) = orchestrator::views::detector_program(&genome, &title)?;
        let file = cgp::EvolvedDetector::from_json(&genome).map_err(anyhow::Error::from)?;
        Ok((program, format!("{:.3}", file.train.mcc)))
    })
    .await??;
    render(&DetectorPage {
        session: session(&app, &headers),
        d,
        program,
        train_mcc,
    })
}

#[derive(Template)]
#[template(path = "submit.html")]
struct SubmitPage {
    session: Session,
    spec: String,
    error: Option<String>,
}

const EXAMPLE_SPEC: &str = "name = \"from_the_dashboard\"\nscene = \"sided_block\"\nactions = [\"rotate\", \"push\"]\nstrategy = \"round_robin\"\nbudget = 2\n\n[evolution]\nbaseline_generations = 150\ngenerations_per_action = 80\n";

async fn submit_page(State(app): State<Shared>, headers: HeaderMap) -> ApiResult<Response> {
    render(&SubmitPage {
        session: session(&app, &headers),
        spec: EXAMPLE_SPEC.into(),
        error: None,
    })
}

/// A spec from the submit form: the text area, or an uploaded spec file, and any other files
/// uploaded with it (by their names).
async fn spec_from_form(
    mut form: Multipart,
) -> ApiResult<(String, BTreeMap<String, String>, String)> {
    let (mut text, mut files, mut csrf) = (String::new(), BTreeMap::new(), String::new());
    let bad = |e: axum::extract::multipart::MultipartError| {
        ApiError::BadRequest(format!("the form: {}", e.body_text()))
    };
    while let Some(field) = form.next_field().await.map_err(bad)? {
        let name = field.name().unwrap_or("").to_string();
        let file_name = field.file_name().map(str::to_string);
        let value = field.text().await.map_err(bad)?;
        match (name.as_str(), file_name) {
            ("csrf", _) => csrf = value,
            ("spec", _) if !value.trim().is_empty() => text = value,
            ("spec_file", Some(_)) if !value.trim().is_empty() => text = value,
            ("files", Some(f)) if !f.is_empty() => {
                files.insert(f, value);
            }
            _ => {}
        }
    }
    Ok((text, files, csrf))
}

async fn submit_form(
    State(app): State<Shared>,
    headers: HeaderMap,
    form: Multipart,
) -> ApiResult<Response> {
    let (text, files, csrf) = spec_from_form(form).await?;
    app.auth.check_write(&headers, Some(&csrf))?;
    match api::submit(&app, &text, &files).await {
        Ok(s) => Ok(Redirect::to(&format!("/experiments/{}", s.experiment)).into_response()),
        Err(ApiError::BadRequest(error)) => {
            let mut r = render(&SubmitPage {
                session: session(&app, &headers),
                spec: text,
                error: Some(error),
            })?;
            *r.status_mut() = StatusCode::BAD_REQUEST;
            Ok(r)
        }
        Err(e) => Err(e),
    }
}

#[derive(Template)]
#[template(path = "check.html")]
struct CheckFragment {
    result: Result<api::Checked, String>,
}

/// The submit page's inline check: what the spec would queue, or its error.
async fn check_fragment(form: Multipart) -> ApiResult<Response> {
    let (text, files, _) = spec_from_form(form).await?;
    let result = match api::check(&text, &files) {
        Ok(c) => Ok(c),
        Err(ApiError::BadRequest(e)) => Err(e),
        Err(e) => return Err(e),
    };
    render(&CheckFragment { result })
}

#[derive(Template)]
#[template(path = "query.html")]
struct QueryPage {
    session: Session,
    sql: String,
    answer: Option<api::QueryAnswer>,
    error: Option<String>,
}

async fn query_page(State(app): State<Shared>, headers: HeaderMap) -> ApiResult<Response> {
    render(&QueryPage {
        session: session(&app, &headers),
        sql: "SELECT strategy, COUNT(*) AS jobs, AVG(final_mcc) AS final_mcc\nFROM job_results GROUP BY strategy".into(),
        answer: None,
        error: None,
    })
}

#[derive(Deserialize)]
struct QueryForm {
    sql: String,
    csrf: String,
    #[serde(default)]
    format: String,
}

async fn query_form(
    State(app): State<Shared>,
    headers: HeaderMap,
    Form(form): Form<QueryForm>,
) -> ApiResult<Response> {
    app.auth.check_write(&headers, Some(&form.csrf))?;
    let result = api::run_query(&app, &form.sql).await;
    if form.format == "csv" {
        let answer = result?;
        let table = db::Table {
            columns: answer.columns,
            rows: answer.rows,
        };
        let csv = table.to_csv().map_err(anyhow::Error::from)?;
        return Ok((
            [
                (header::CONTENT_TYPE, "text/csv; charset=utf-8"),
                (
                    header::CONTENT_DISPOSITION,
                    "attachment; filename=\"query.csv\"",
                ),
            ],
            csv,
        )
            .into_response());
    }
    let (answer, error) = match result {
        Ok(a) => (Some(a), None),
        Err(e @ (ApiError::BadRequest(_) | ApiError::Timeout(_))) => (None, Some(e.to_string())),
        Err(e) => return Err(e),
    };
    render(&QueryPage {
        session: session(&app, &headers),
        sql: form.sql,
        answer,
        error,
    })
}

#[derive(Template)]
#[template(path = "workers.html")]
struct WorkersPage {
    session: Session,
    leases: Vec<LeaseView>,
}

/// A lease as the workers page shows it.
struct LeaseView {
    lease: db::service::WorkerLease,
    heartbeat: String,
    expires: String,
    expired: bool,
}

async fn workers_page(State(app): State<Shared>, headers: HeaderMap) -> ApiResult<Response> {
    // Expiry is judged on the database's clock, as the workers' leases are.
    let now = app.db.clock().await?;
    let leases = app
        .db
        .workers()
        .await?
        .into_iter()
        .map(|lease| LeaseView {
            heartbeat: lease
                .heartbeat_at
                .map(|h| format!("{:.0} s ago", now - h))
                .unwrap_or_default(),
            expires: lease
                .lease_expires
                .map(|x| {
                    if x < now {
                        format!("expired {:.0} s ago", now - x)
                    } else {
                        format!("in {:.0} s", x - now)
                    }
                })
                .unwrap_or_default(),
            expired: lease.lease_expires.is_some_and(|x| x < now),
            lease,
        })
        .collect();
    render(&WorkersPage {
        session: session(&app, &headers),
        leases,
    })
}

/// The files under `assets/`, compiled in.
const ASSETS: &[(&str, &str, &[u8])] = &[
    (
        "app.js",
        "text/javascript",
        include_bytes!("../assets/app.js"),
    ),
    (
        "style.css",
        "text/css",
        include_bytes!("../assets/style.css"),
    ),
    (
        "vendor/htmx.min.js",
        "text/javascript",
        include_bytes!("../assets/vendor/htmx.min.js"),
    ),
    (
        "vendor/uPlot.iife.min.js",
        "text/javascript",
        include_bytes!("../assets/vendor/uPlot.iife.min.js"),
    ),
    (
        "vendor/uPlot.min.css",
        "text/css",
        include_bytes!("../assets/vendor/uPlot.min.css"),
    ),
];

async fn asset(Path(file): Path<String>) -> Response {
    match ASSETS.iter().find(|(name, _, _)| *name == file) {
        Some((_, kind, bytes)) => (
            [
                (header::CONTENT_TYPE, *kind),
                (header::CACHE_CONTROL, "max-age=3600"),
            ],
            *bytes,
        )
            .into_response(),
        None => ApiError::NotFound(format!("no asset `{file}`")).into_response(),
    }
}
