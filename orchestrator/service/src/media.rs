//! What is not JSON: detector files and their Rust export, frames and mask overlays as PNG,
//! charts, a detector's graph, and MCAP recordings.
//!
//! Pictures are computed by `orchestrator::views` on the blocking pool (OpenCV is not async).
//! A recording is read from the artifact store (whole, checked against the hash the database
//! recorded, or the one range an HTTP Range header asks for) and served with CORS, so Foxglove
//! can open it by URL and seek in it; the client names a job and a step, never a key or path.

use crate::error::{ApiError, ApiResult};
use crate::Shared;
use axum::body::Body;
use axum::extract::{Path, Query, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use orchestrator::spec::JobSpec;
use serde::Deserialize;
use tower::ServiceExt;
use utoipa::IntoParams;

pub fn routes() -> Router<Shared> {
    let cors = tower_http::cors::CorsLayer::new()
        .allow_origin(tower_http::cors::Any)
        .allow_methods([axum::http::Method::GET, axum::http::Method::HEAD])
        .allow_headers([header::RANGE])
        .expose_headers([
            header::CONTENT_RANGE,
            header::ACCEPT_RANGES,
            header::CONTENT_LENGTH,
        ]);
    Router::new()
        .route("/api/v1/detectors/{id}", get(detector_file))
        .route("/api/v1/detectors/{id}/export.rs", get(detector_export))
        .route("/api/v1/detectors/{id}/graph.svg", get(detector_graph))
        .route("/api/v1/detectors/{id}/sheet.png", get(detector_sheet))
        .route(
            "/api/v1/detectors/{id}/mask/{step}/{name}",
            get(detector_mask_png),
        )
        .route("/api/v1/jobs/{id}/frames/{step}/{name}", get(frame_png))
        .route("/api/v1/jobs/{id}/labels/{step}/{name}", get(label_png))
        .route("/api/v1/jobs/{id}/validation.png", get(validation_chart))
        .route(
            "/api/v1/jobs/{id}/recordings/{step}",
            get(recording).layer(cors),
        )
}

fn png(bytes: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "max-age=60"),
        ],
        bytes,
    )
        .into_response()
}

fn download(content_type: &'static str, file_name: String, text: String) -> Response {
    let disposition = format!("attachment; filename=\"{file_name}\"");
    let mut r = ([(header::CONTENT_TYPE, content_type)], text).into_response();
    if let Ok(v) = HeaderValue::from_str(&disposition) {
        r.headers_mut().insert(header::CONTENT_DISPOSITION, v);
    }
    r
}

async fn spec_of(app: &Shared, job: i64) -> ApiResult<JobSpec> {
    let j = app.db.job(job).await?;
    JobSpec::from_stored(&j.spec).map_err(|e| ApiError::Conflict(format!("job {job}: {e}")))
}

/// PNG names end in `.png`; the frame's own name does not.
fn frame_name(name: &str) -> &str {
    name.strip_suffix(".png").unwrap_or(name)
}

/// The detector file (JSON): genome, settings, seed, scores.
#[utoipa::path(get, path = "/api/v1/detectors/{id}",
    responses((status = 200, description = "The detector file", content_type = "application/json"), (status = 404, description = "Not found")))]
pub async fn detector_file(State(app): State<Shared>, Path(id): Path<i64>) -> ApiResult<Response> {
    let d = app.db.detector(id).await?;
    Ok(download(
        "application/json",
        format!("detector_{id}_{}_step{}.json", d.target, d.step),
        d.genome,
    ))
}

/// The detector as a self-contained Rust module (needs only the opencv crate).
#[utoipa::path(get, path = "/api/v1/detectors/{id}/export.rs",
    responses((status = 200, description = "Rust source", content_type = "text/plain"), (status = 404, description = "Not found")))]
pub async fn detector_export(
    State(app): State<Shared>,
    Path(id): Path<i64>,
) -> ApiResult<Response> {
    let d = app.db.detector(id).await?;
    Ok(download(
        "text/plain; charset=utf-8",
        format!("detector_{id}.rs"),
        d.rust,
    ))
}

/// The detector's active graph, drawn by Graphviz.
async fn detector_graph(State(app): State<Shared>, Path(id): Path<i64>) -> ApiResult<Response> {
    let d = app.db.detector(id).await?;
    let title = format!("detector {id}: {} after step {}", d.target, d.step);
    let svg = tokio::task::spawn_blocking(move || -> ApiResult<Vec<u8>> {
        let (_, dot) = orchestrator::views::detector_program(&d.genome, &title)?;
        render_dot(&dot)
    })
    .await??;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

fn render_dot(dot: &str) -> ApiResult<Vec<u8>> {
    use std::io::Write;
    let mut child = std::process::Command::new("dot")
        .arg("-Tsvg")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|_| {
            ApiError::NotFound(
                "Graphviz `dot` is not installed on the server (./setup installs it)".into(),
            )
        })?;
    child
        .stdin
        .take()
        .ok_or_else(|| anyhow::anyhow!("dot's stdin"))?
        .write_all(dot.as_bytes())
        .map_err(anyhow::Error::from)?;
    let out = child.wait_with_output().map_err(anyhow::Error::from)?;
    if !out.status.success() {
        return Err(ApiError::Internal(anyhow::anyhow!(
            "dot failed: {}",
            out.status
        )));
    }
    Ok(out.stdout)
}

/// The detector on every validation view of its job, with each view's MCC.
async fn detector_sheet(State(app): State<Shared>, Path(id): Path<i64>) -> ApiResult<Response> {
    let d = app.db.detector(id).await?;
    let spec = spec_of(&app, d.job_id).await?;
    let frames = app
        .db
        .frames_of_step(d.job_id, db::FrameStep::Validation)
        .await?;
    let title = format!(
        "detector {id} ({}, step {}) on job {}'s validation views",
        d.target, d.step, d.job_id
    );
    let bytes = tokio::task::spawn_blocking(move || {
        orchestrator::views::detector_sheet(&spec, &d.genome, &d.target, &title, &frames)
    })
    .await??;
    Ok(png(bytes))
}

/// A frame as the eye saw it.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/frames/{step}/{name}",
    responses((status = 200, description = "PNG", content_type = "image/png"), (status = 404, description = "Not found")))]
pub async fn frame_png(
    State(app): State<Shared>,
    Path((id, step, name)): Path<(i64, i64, String)>,
) -> ApiResult<Response> {
    let f = app.db.frame(id, step, frame_name(&name)).await?;
    Ok(png(f.image_png))
}

#[derive(Deserialize, IntoParams)]
pub struct TargetQuery {
    /// Which of the job's targets (its first if absent).
    pub target: Option<String>,
}

fn target_of(spec: &JobSpec, q: &TargetQuery) -> ApiResult<String> {
    match &q.target {
        Some(t) if spec.targets.contains(t) => Ok(t.clone()),
        Some(t) => Err(ApiError::BadRequest(format!(
            "`target` `{t}` is not one of the job's targets ({})",
            spec.targets.join(", ")
        ))),
        None => spec
            .targets
            .first()
            .cloned()
            .ok_or_else(|| ApiError::Conflict("the job has no targets".into())),
    }
}

/// A frame with the training label the job learnt from painted over it (green right, red
/// claimed background, cyan missed). 404 when the label source gives the frame no label.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/labels/{step}/{name}", params(TargetQuery),
    responses((status = 200, description = "PNG", content_type = "image/png"), (status = 404, description = "Not found")))]
pub async fn label_png(
    State(app): State<Shared>,
    Path((id, step, name)): Path<(i64, i64, String)>,
    Query(q): Query<TargetQuery>,
) -> ApiResult<Response> {
    let spec = spec_of(&app, id).await?;
    let target = target_of(&spec, &q)?;
    // The URL's step is the column's: -1 the validation views.
    let at = db::FrameStep::try_from(step).map_err(ApiError::NotFound)?;
    let mut frames = app.db.frames_of_step(id, at).await?;
    let name = frame_name(&name).to_string();
    if !frames.iter().any(|f| f.name == name) {
        return Err(ApiError::NotFound(format!(
            "job {id} has no frame `{name}` at step {step}"
        )));
    }
    if let (true, Some(step)) = (spec.labels.follows_earlier_frames(), at.step()) {
        // A discovered label follows its object from the first action on.
        frames = app.db.frames(id).await?;
        frames.retain(|f| f.step.step().is_some_and(|s| s <= step));
    }
    let shown = name.clone();
    let bytes = tokio::task::spawn_blocking(move || {
        orchestrator::views::label_overlay(&spec, &frames, &name, &target)
    })
    .await??;
    bytes.map(png).ok_or_else(|| {
        ApiError::NotFound(format!(
            "the job's label source gives frame `{shown}` no training label"
        ))
    })
}

/// A stored detector's mask on one of its job's frames, against the exact mask.
#[utoipa::path(get, path = "/api/v1/detectors/{id}/mask/{step}/{name}",
    responses((status = 200, description = "PNG", content_type = "image/png"), (status = 404, description = "Not found")))]
pub async fn detector_mask_png(
    State(app): State<Shared>,
    Path((id, step, name)): Path<(i64, i64, String)>,
) -> ApiResult<Response> {
    let d = app.db.detector(id).await?;
    let spec = spec_of(&app, d.job_id).await?;
    let frame = app.db.frame(d.job_id, step, frame_name(&name)).await?;
    let bytes = tokio::task::spawn_blocking(move || {
        orchestrator::views::detector_overlay(&spec, &d.genome, &d.target, &frame)
    })
    .await??;
    Ok(png(bytes))
}

/// Validation MCC per target over a job's steps, drawn by plotters (for pages without script).
async fn validation_chart(State(app): State<Shared>, Path(id): Path<i64>) -> ApiResult<Response> {
    let metrics = app.db.metrics(id).await?;
    let mut series: std::collections::BTreeMap<String, Vec<(f64, f64)>> = Default::default();
    for m in metrics
        .iter()
        .filter(|m| m.eval_set == db::EvalSet::Validation && m.name == db::MetricName::Mcc)
    {
        series
            .entry(m.target.clone())
            .or_default()
            .push((m.step as f64, m.value));
    }
    let series: Vec<(String, Vec<(f64, f64)>)> = series.into_iter().collect();
    let bytes = tokio::task::spawn_blocking(move || {
        orchestrator::views::chart_png(
            &format!("job {id}: validation MCC per target"),
            "step",
            "validation MCC",
            &series,
        )
    })
    .await??;
    Ok(png(bytes))
}

/// A step's MCAP recording, with HTTP Range and CORS (open it in Foxglove by URL).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/recordings/{step}",
    responses((status = 200, description = "The MCAP file", content_type = "application/octet-stream"), (status = 206, description = "Part of it (HTTP Range)"), (status = 404, description = "Not found")))]
pub async fn recording(
    State(app): State<Shared>,
    Path((id, step)): Path<(i64, String)>,
    request: Request,
) -> ApiResult<Response> {
    let step: i64 = step
        .strip_suffix(".mcap")
        .unwrap_or(&step)
        .parse()
        .map_err(|_| ApiError::BadRequest("the step is not a whole number".into()))?;
    let recording =
        app.db.recording(id, step).await?.ok_or_else(|| {
            ApiError::NotFound(format!("job {id} has no recording of step {step}"))
        })?;
    let mut response = match recording {
        db::service::StoredRecording::Stored(artifact) => {
            let range = request.headers().get(header::RANGE).cloned();
            ranged(&app.store, &artifact, range, id, step).await?
        }
        // A database from before the store names a file on the worker's disk.
        db::service::StoredRecording::File(path) => {
            let not_there = || {
                ApiError::NotFound(format!(
                    "the recording of job {id}'s step {step} is not on this server"
                ))
            };
            if !std::path::Path::new(&path).is_file() {
                return Err(not_there());
            }
            tower_http::services::ServeFile::new(&path)
                .oneshot(request)
                .await
                .map_err(|_| not_there())?
                .map(Body::new)
        }
    };
    if response.status() == StatusCode::OK || response.status() == StatusCode::PARTIAL_CONTENT {
        response.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/octet-stream"),
        );
        if let Ok(v) =
            HeaderValue::from_str(&format!("inline; filename=\"job{id}_step{step:03}.mcap\""))
        {
            response
                .headers_mut()
                .insert(header::CONTENT_DISPOSITION, v);
        }
    }
    Ok(response)
}

/// An object of the store, whole or the one range a `Range` header asks for.
async fn ranged(
    store: &orchestrator::store::Store,
    artifact: &db::Artifact,
    range: Option<HeaderValue>,
    id: i64,
    step: i64,
) -> ApiResult<Response> {
    use orchestrator::store::StoreError;
    let missing = |e: StoreError| match e {
        StoreError::Missing { .. } => ApiError::NotFound(format!(
            "the recording of job {id}'s step {step} is not in the store"
        )),
        other => ApiError::Internal(other.into()),
    };
    let size = artifact.bytes as u64;
    let range = match range {
        None => None,
        Some(value) => {
            let ranges = value
                .to_str()
                .ok()
                .and_then(|v| http_range_header::parse_range_header(v).ok())
                .and_then(|r| r.validate(size).ok())
                .filter(|r| r.len() == 1);
            match ranges {
                Some(r) => Some(r[0].clone()),
                None => {
                    let mut response = Response::new(Body::empty());
                    *response.status_mut() = StatusCode::RANGE_NOT_SATISFIABLE;
                    if let Ok(v) = HeaderValue::from_str(&format!("bytes */{size}")) {
                        response.headers_mut().insert(header::CONTENT_RANGE, v);
                    }
                    return Ok(response);
                }
            }
        }
    };
    let mut response = match range {
        None => {
            let bytes = store.get_async(artifact).await.map_err(missing)?;
            Response::new(Body::from(bytes))
        }
        Some(r) => {
            let bytes = store
                .range_async(&artifact.key, *r.start()..*r.end() + 1)
                .await
                .map_err(missing)?;
            let mut response = Response::new(Body::from(bytes));
            *response.status_mut() = StatusCode::PARTIAL_CONTENT;
            if let Ok(v) = HeaderValue::from_str(&format!("bytes {}-{}/{size}", r.start(), r.end()))
            {
                response.headers_mut().insert(header::CONTENT_RANGE, v);
            }
            response
        }
    };
    response
        .headers_mut()
        .insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    Ok(response)
}
