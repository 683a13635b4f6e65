//! `evovis serve`: the results database over HTTP, for browsers and scripts.
//!
//! One axum router on the same tokio runtime as sqlx, over the same database the workers use
//! (SQLite or PostgreSQL). It calls the async core of `db` directly (never the blocking
//! facade, which would panic inside a handler) and the `orchestrator` library for what a user
//! may do: submit a spec (checked whole, exactly as `evovis submit` checks one), cancel a job,
//! query. Work that needs OpenCV (overlays, charts) runs on the blocking pool.
//!
//! - [`auth`]: the token, the dashboard's sessions, one-time login links and the
//!   cross-site-request check, private reads, and the rule that a non-loopback address needs a
//!   token file.
//! - [`api`]: the JSON API under `/api/v1`, and its OpenAPI document.
//! - [`media`]: frames and mask overlays as PNG, charts, detector files, MCAP recordings (HTTP
//!   Range and CORS, so Foxglove can open them by URL).
//! - [`events`]: Server-Sent Events from the database's event log, by id.
//! - [`pages`]: the server-rendered dashboard (askama) with its vendored scripts; [`login`]
//!   its login page.
//! - [`error`]: what a failed request answers: a status and a message that names the field,
//!   never a stack trace, a server path or the content of a file the request did not send.

pub mod api;
pub mod auth;
pub mod error;
pub mod event_stream;
pub mod login;
pub mod media;
pub mod pages;

use anyhow::Context;
use axum::Router;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

/// The largest request body accepted (a spec with an MJCF model sent with it).
pub const BODY_LIMIT: usize = 4 * 1024 * 1024;
/// At most this many rows come back from `/api/v1/query`.
pub const QUERY_ROW_LIMIT: usize = 10_000;
/// A query that runs longer is stopped.
pub const QUERY_TIME_LIMIT: std::time::Duration = std::time::Duration::from_secs(10);
/// The largest page of a listing.
pub const PAGE_LIMIT: i64 = 500;

/// How to serve.
#[derive(Clone, Debug)]
pub struct Config {
    pub bind: SocketAddr,
    /// The results database (a SQLite file or URL, or a PostgreSQL URL).
    pub db: String,
    /// The artifact store the workers write to (a folder or `s3://…`), where recordings are
    /// read from.
    pub store: String,
    /// A file holding the token that writes need. Without one, a fresh token is made and
    /// printed, and only a loopback address may be bound.
    pub token_file: Option<PathBuf>,
    /// Reads need the token or a session too (else they are open to whoever reaches `bind`).
    pub private: bool,
}

/// What every handler shares.
pub struct AppState {
    pub db: db::AsyncDatabase,
    /// Opened read-only, for users' SQL.
    pub reader: db::AsyncDatabase,
    /// The artifact store recordings are read from.
    pub store: orchestrator::store::Store,
    pub auth: auth::Auth,
    /// The newest event id, kept by one task for every event stream: a stream waits on this
    /// rather than on a PostgreSQL connection (or a poll) of its own.
    pub newest_event: tokio::sync::watch::Receiver<i64>,
    /// Experiments' reports, each with the id of the newest event it reflects.
    pub reports: std::sync::Mutex<std::collections::HashMap<i64, (i64, api::ExperimentDetail)>>,
}

pub type Shared = Arc<AppState>;

/// The whole application: API, media, events and dashboard.
pub fn router(state: Shared) -> Router {
    Router::new()
        .merge(api::routes())
        .merge(media::routes())
        .merge(event_stream::routes())
        .merge(pages::routes())
        .merge(login::routes())
        .layer(axum::middleware::from_fn_with_state(
            Arc::clone(&state),
            reads_need_login,
        ))
        .layer(axum::extract::DefaultBodyLimit::max(BODY_LIMIT))
        .layer(tower_http::limit::RequestBodyLimitLayer::new(BODY_LIMIT))
        .with_state(state)
}

/// On a private server, a request without the token or a session gets no further than the
/// login page and the pages' assets: the API answers 401, a page sends the browser to log in.
async fn reads_need_login(
    axum::extract::State(app): axum::extract::State<Shared>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let path = request.uri().path();
    if app.auth.may_read(request.headers()) || path == "/login" || path.starts_with("/assets/") {
        return next.run(request).await;
    }
    if path.starts_with("/api/") || path.starts_with("/fragments/") {
        error::ApiError::Unauthorized.into_response()
    } else {
        axum::response::Redirect::to("/login").into_response()
    }
}

/// Opens the database (both connections) and makes the state a router serves, with the
/// artifact store the workers write to.
pub async fn state(
    db_location: &str,
    store: orchestrator::store::Store,
    auth: auth::Auth,
) -> anyhow::Result<Shared> {
    let db = db::AsyncDatabase::open(db_location).await?;
    let reader = db::AsyncDatabase::open_read_only(db_location).await?;
    let newest_event = event_stream::follow(db.clone()).await?;
    Ok(Arc::new(AppState {
        db,
        reader,
        store,
        auth,
        newest_event,
        reports: Default::default(),
    }))
}

/// Serves `state` on `address` (port 0: a free one) in a task of the current runtime, until
/// `shutdown` completes; returns the address bound (tests, benchmarks, embedders).
pub async fn spawn(
    state: Shared,
    address: SocketAddr,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<SocketAddr> {
    let listener = tokio::net::TcpListener::bind(address)
        .await
        .with_context(|| format!("cannot listen on {address}"))?;
    let bound = listener.local_addr()?;
    tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, router(state))
            .with_graceful_shutdown(shutdown)
            .await
        {
            eprintln!("evovis serve: {e}");
        }
    });
    Ok(bound)
}

/// A bound server, not yet serving: its address (the port when 0 was asked for) and the
/// token writes need.
pub struct Server {
    listener: tokio::net::TcpListener,
    app: Router,
    pub address: SocketAddr,
    pub token: String,
    /// Whether the token was made here (and so must be shown to the user).
    pub token_generated: bool,
    /// A one-time login link's code (`/login?code=…`) to print.
    pub login_code: String,
}

impl Server {
    /// Checks the configuration, opens the database and binds.
    pub async fn bind(config: &Config) -> anyhow::Result<Server> {
        let (auth, generated) = auth::Auth::from_config(config)?;
        let token = auth.token().to_string();
        let login_code = auth.login_code();
        let store = orchestrator::store::Store::open(&config.store)?;
        let state = state(&config.db, store, auth).await?;
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .with_context(|| format!("--bind {}: cannot listen there", config.bind))?;
        let address = listener.local_addr()?;
        Ok(Server {
            listener,
            app: router(state),
            address,
            token,
            token_generated: generated,
            login_code,
        })
    }

    /// Serves until `shutdown` completes.
    pub async fn serve(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        axum::serve(self.listener, self.app)
            .with_graceful_shutdown(shutdown)
            .await
            .context("serving")
    }
}
