//! Several "hosts" on one machine, for the fleet test and the soak: worker processes (this
//! binary again, in the worker role), each in a folder of its own, reaching PostgreSQL
//! directly or through a proxy that can be cut, one of them with its clock off (libfaketime),
//! and the queries the checks ask.

use super::{short_job, S3Server, BUCKET};
use db::Database;
use orchestrator::interaction::{JobContext, JobError, Reporter};
use orchestrator::store::Store;
use orchestrator::worker::{self, WorkerReporter, WorkerSettings};
use std::io::{BufRead, BufReader};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The variable that makes the binary a worker: the worker's name.
pub const WORKER_ROLE: &str = "EVOVIS_FLEET_WORKER";
/// Where every host's workers keep their objects in the store.
pub const STORE_PREFIX: &str = "fleet";

/// How a worker process works: its lease, the pause in each of a short job's steps, and
/// which jobs fail on purpose (every `fail_every`-th seed, if any), so that a run ends
/// with failures that have a cause.
#[derive(Clone, Copy, Debug)]
pub struct WorkerPlan {
    pub lease_secs: f64,
    pub step_pause: Duration,
    pub fail_every: Option<i64>,
}

impl WorkerPlan {
    fn env(&self) -> Vec<(&'static str, String)> {
        vec![
            ("EVOVIS_FLEET_LEASE", self.lease_secs.to_string()),
            (
                "EVOVIS_FLEET_PAUSE_MS",
                self.step_pause.as_millis().to_string(),
            ),
            (
                "EVOVIS_FLEET_FAIL_EVERY",
                self.fail_every.map_or(String::new(), |n| n.to_string()),
            ),
        ]
    }

    fn from_env() -> WorkerPlan {
        let var = |k: &str| std::env::var(k).unwrap();
        WorkerPlan {
            lease_secs: var("EVOVIS_FLEET_LEASE").parse().unwrap(),
            step_pause: Duration::from_millis(var("EVOVIS_FLEET_PAUSE_MS").parse().unwrap()),
            fail_every: var("EVOVIS_FLEET_FAIL_EVERY").parse().ok(),
        }
    }
}

/// The text a job that fails on purpose fails with.
pub const PLANNED_FAILURE: &str = "a planned failure (the seed is a multiple of fail_every)";

/// A worker's lines, to its log file (its stderr).
struct ToLog;
impl Reporter for ToLog {
    fn line(&self, text: String) {
        eprintln!("{text}");
    }
}
impl WorkerReporter for ToLog {}

/// One worker: the database, store and plan from the environment, short jobs until the queue
/// is idle; prints its summary.
pub fn worker_process() {
    let name = std::env::var(WORKER_ROLE).unwrap();
    let plan = WorkerPlan::from_env();
    let db = Database::open(&std::env::var("EVOVIS_DB").unwrap()).unwrap();
    let store = Store::open(&std::env::var("EVOVIS_STORE").unwrap()).unwrap();
    let settings = WorkerSettings {
        lease_secs: plan.lease_secs,
        poll_secs: 0.1,
        backoff_secs: 0.2,
        ..WorkerSettings::new(name)
    };
    let run = |cx: &JobContext| -> Result<(), JobError> {
        if plan.fail_every.is_some_and(|n| cx.lease.job.seed % n == 0) {
            return Err(JobError::Failed(anyhow::anyhow!(PLANNED_FAILURE)));
        }
        short_job(cx, plan.step_pause)
    };
    let summary = worker::work_with(&db, &store, &settings, &ToLog, &run).unwrap();
    println!(
        "summary {} {} {} {}",
        summary.succeeded, summary.failed, summary.lost, summary.released
    );
}

/// A TCP proxy to PostgreSQL that the test can cut (every connection closed, new ones
/// refused) and restore.
pub struct Proxy {
    pub port: u16,
    cut: Arc<AtomicBool>,
    open: Arc<Mutex<Vec<TcpStream>>>,
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Proxy {
    pub fn start(upstream: u16) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let cut = Arc::new(AtomicBool::new(false));
        let open: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let (c, o) = (cut.clone(), open.clone());
        std::thread::spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { continue };
                if c.load(Ordering::SeqCst) {
                    drop(client);
                    continue;
                }
                let Ok(server) = TcpStream::connect(("127.0.0.1", upstream)) else {
                    continue;
                };
                let mut open = o.lock().unwrap();
                open.push(client.try_clone().unwrap());
                open.push(server.try_clone().unwrap());
                for (mut from, mut to) in [
                    (client.try_clone().unwrap(), server.try_clone().unwrap()),
                    (server, client),
                ] {
                    std::thread::spawn(move || {
                        let _ = std::io::copy(&mut from, &mut to);
                        let _ = to.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Proxy { port, cut, open }
    }

    pub fn cut(&self) {
        self.cut.store(true, Ordering::SeqCst);
        for s in self.open.lock().unwrap().drain(..) {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
    }

    pub fn restore(&self) {
        self.cut.store(false, Ordering::SeqCst);
    }
}

/// A worker process of a host, and what it printed.
pub struct Worker {
    pub name: String,
    pub child: Child,
    pub summary: Arc<Mutex<Option<[usize; 4]>>>,
}

/// Starts worker `name` in its own `folder` (its stderr in `logs/NAME.log`), its clock `skew`
/// off this machine's if given (a libfaketime offset such as `+10m`).
pub fn spawn_worker(
    name: &str,
    plan: &WorkerPlan,
    folder: &Path,
    logs: &Path,
    db_url: &str,
    s3: &S3Server,
    skew: Option<&str>,
) -> Worker {
    std::fs::create_dir_all(folder).unwrap();
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    if let Some(skew) = skew {
        // libfaketime in the worker's own process (not the `faketime` wrapper, whose child a
        // kill would miss).
        cmd.env("LD_PRELOAD", faketime_library().unwrap())
            .env("FAKETIME", skew);
    }
    cmd.current_dir(folder)
        .env(WORKER_ROLE, name)
        .envs(plan.env())
        .env("EVOVIS_DB", db_url)
        .env("EVOVIS_STORE", format!("s3://{BUCKET}/{STORE_PREFIX}"))
        .envs(s3.env())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(logs.join(format!("{name}.log"))).unwrap());
    let mut child = cmd.spawn().expect("a worker process starts");
    let summary: Arc<Mutex<Option<[usize; 4]>>> = Arc::default();
    let out = child.stdout.take().unwrap();
    let s = summary.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(rest) = line.strip_prefix("summary ") {
                let n: Vec<usize> = rest.split(' ').map(|x| x.parse().unwrap()).collect();
                *s.lock().unwrap() = Some([n[0], n[1], n[2], n[3]]);
            }
        }
    });
    Worker {
        name: name.to_string(),
        child,
        summary,
    }
}

/// Queues `jobs` short jobs of two steps (seeds 1..=jobs) from a submitter's folder `dir`,
/// each with `max_attempts`.
pub fn submit_short_jobs(db: &Database, dir: &Path, jobs: usize, max_attempts: u32) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("scene.toml"),
        experiments::sim::scene::preset("one_object").unwrap(),
    )
    .unwrap();
    let spec = dir.join("short.toml");
    std::fs::write(
        &spec,
        format!(
            "name = \"short\"\nscene = \"scene.toml\"\nbudget = 1\nmax_attempts = {max_attempts}\n"
        ),
    )
    .unwrap();
    let seeds: Vec<String> = (1..=jobs).map(|s| s.to_string()).collect();
    let submitted =
        orchestrator::queue::submit(db, &spec, &[format!("seed={}", seeds.join(","))]).unwrap();
    assert_eq!(submitted.jobs.len(), jobs);
}

pub fn rows(db: &Database, sql: &str) -> Vec<Vec<String>> {
    db.query(sql)
        .unwrap()
        .rows
        .iter()
        .map(|r| r.iter().map(|v| v.to_string()).collect())
        .collect()
}

pub fn count(db: &Database, sql: &str) -> i64 {
    rows(db, sql)[0][0].parse().unwrap()
}

/// A small deterministic stream for which worker to kill.
pub fn next(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state >> 33
}

/// libfaketime (multi-threaded), as Debian's `faketime` package installs it.
pub fn faketime_library() -> Option<PathBuf> {
    std::fs::read_dir("/usr/lib")
        .ok()?
        .flatten()
        .map(|e| e.path().join("faketime/libfaketimeMT.so.1"))
        .find(|p| p.is_file())
}

pub fn url_port(url: &str) -> u16 {
    let after = url.rsplit_once('@').map_or(url, |(_, a)| a);
    let host_port = after.split('/').next().unwrap();
    host_port
        .rsplit_once(':')
        .map_or(5432, |(_, p)| p.parse().unwrap())
}

pub fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                found.extend(walk(&p));
            } else {
                found.push(p);
            }
        }
    }
    found
}
