//! What the service's tests share: a server on a free loopback port over a test database, a
//! worker thread, and the small scene and spec their jobs run.

#![allow(dead_code)]

use std::path::Path;

pub const TOKEN: &str = "test-token-0123456789abcdef";

/// A one-object scene at 80×60, so that a job takes seconds: sent with the spec as a file.
pub fn small_scene() -> String {
    format!(
        "{}\n[view]\nwidth = 80\nheight = 60\n",
        experiments::sim::scene::preset("one_object").unwrap()
    )
}

/// A spec over the small scene (sent with it as `small_scene.toml`).
pub fn spec(name: &str, extra: &str) -> String {
    format!(
        "name = \"{name}\"\nscene = \"small_scene.toml\"\nstrategy = \"round_robin\"\n{extra}\n[evolution]\nbaseline_generations = 40\ngenerations_per_action = 15\n"
    )
}

/// A server running on its own runtime (a thread), until dropped.
pub struct Running {
    pub base: String,
    pub db_url: String,
    /// The server's tokens and sessions (shared with it): a test asks it for a login code.
    pub auth: service::auth::Auth,
    runtime: Option<tokio::runtime::Runtime>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_secs(2));
        }
    }
}

/// The service over `db_url`, reading artifacts from the store folder `store`.
pub fn serve(db_url: &str, store: &Path) -> Running {
    serve_with(db_url, store, service::auth::Auth::with_token(TOKEN))
}

/// The same with `auth` (a private server, say).
pub fn serve_with(db_url: &str, store: &Path, auth: service::auth::Auth) -> Running {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let url = db_url.to_string();
    let store = orchestrator::store::Store::open(store.to_str().unwrap()).unwrap();
    let served = auth.clone();
    let address = runtime.block_on(async move {
        let state = service::state(&url, store, served).await.unwrap();
        let shutdown = async {
            let _ = stopped.await;
        };
        service::spawn(state, "127.0.0.1:0".parse().unwrap(), shutdown)
            .await
            .unwrap()
    });
    Running {
        base: format!("http://{address}"),
        db_url: db_url.to_string(),
        auth,
        runtime: Some(runtime),
        stop: Some(stop),
    }
}

/// Runs the queue's jobs on a thread until none is left, with the store folder `store`;
/// returns when it is done.
pub fn worker(
    db_url: &str,
    store: &Path,
) -> std::thread::JoinHandle<orchestrator::worker::WorkSummary> {
    let url = db_url.to_string();
    let store = store.to_str().unwrap().to_string();
    std::thread::spawn(move || {
        let db = db::Database::open(&url).unwrap();
        let store = orchestrator::store::Store::open(&store).unwrap();
        let mut settings = orchestrator::worker::WorkerSettings::new("test-worker");
        settings.until_idle = true;
        settings.poll_secs = 0.2;
        orchestrator::worker::work(&db, &store, &settings, &Quiet).unwrap()
    })
}

struct Quiet;
impl orchestrator::interaction::Reporter for Quiet {
    fn line(&self, _: String) {}
}
impl orchestrator::worker::WorkerReporter for Quiet {}

pub fn client() -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder()
        .timeout(std::time::Duration::from_secs(120))
        .build()
        .unwrap()
}

pub fn bearer() -> String {
    format!("Bearer {TOKEN}")
}
