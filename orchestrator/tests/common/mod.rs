//! What the store and fleet tests share: a real S3 API on loopback (s3s-fs, which `./setup`
//! builds into `.tools/`), and a short job that writes what a real one does (an object in the
//! store, then the action row naming it, under the fence) without a simulator.

#![allow(dead_code)]

pub mod hosts;
pub mod jobs;
pub mod painted;

use db::ActionRecord;
use orchestrator::interaction::{JobContext, JobError};
use orchestrator::store::{ArtifactKind, StoreOptions};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const ACCESS_KEY: &str = "evovis-test";
pub const SECRET_KEY: &str = "evovis-test-secret";
pub const BUCKET: &str = "evovis";

/// The s3s-fs binary: `EVOVIS_S3S_FS`, or the checkout's `.tools/bin/s3s-fs`.
fn s3s_fs() -> Option<PathBuf> {
    let path = std::env::var_os("EVOVIS_S3S_FS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.tools/bin/s3s-fs"));
    path.is_file().then_some(path)
}

/// An S3 server on loopback over a folder, which keeps its objects across a restart.
pub struct S3Server {
    child: Option<Child>,
    root: PathBuf,
    pub port: u16,
    /// The server's clock offset from this machine's, as libfaketime reads it (`-20m`), if any.
    clock: Option<String>,
}

impl S3Server {
    /// Starts one over `root` with the bucket [`BUCKET`]. Without s3s-fs, says loudly that
    /// `what` did not run (and fails under CI, where `./setup` has built it).
    pub fn start(root: &Path, what: &str) -> Option<S3Server> {
        S3Server::start_with_clock(root, what, None)
    }

    /// [`S3Server::start`], its clock `offset` from this machine's (libfaketime's, e.g.
    /// `-20m`), so that this machine's clock is off the store's.
    pub fn start_with_clock(root: &Path, what: &str, offset: Option<&str>) -> Option<S3Server> {
        let Some(_) = s3s_fs() else {
            eprintln!("NOTE: {what} did NOT run: s3s-fs is not built (run ./setup)");
            assert!(
                std::env::var_os("CI").is_none(),
                "under CI the S3 tests must run: s3s-fs is missing (./setup builds it)"
            );
            return None;
        };
        std::fs::create_dir_all(root.join(BUCKET)).unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut server = S3Server {
            child: None,
            root: root.to_path_buf(),
            port,
            clock: offset.map(str::to_string),
        };
        server.restart();
        Some(server)
    }

    pub fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// The settings a store needs to reach it (as `object_store` names them).
    pub fn options(&self, retry: Duration) -> StoreOptions {
        StoreOptions {
            retry,
            s3: self
                .env()
                .into_iter()
                .map(|(k, v)| (k.to_ascii_lowercase(), v))
                .collect(),
        }
    }

    /// The same, as the environment variables a worker process reads.
    pub fn env(&self) -> Vec<(String, String)> {
        [
            ("AWS_ACCESS_KEY_ID", ACCESS_KEY.to_string()),
            ("AWS_SECRET_ACCESS_KEY", SECRET_KEY.to_string()),
            ("AWS_REGION", "us-east-1".to_string()),
            ("AWS_ENDPOINT", self.endpoint()),
            ("AWS_ALLOW_HTTP", "true".to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    pub fn stop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// (Re)starts the server on the same port and folder, and waits until it accepts.
    pub fn restart(&mut self) {
        self.stop();
        let mut command = Command::new(s3s_fs().unwrap());
        if let Some(offset) = &self.clock {
            // libfaketime (./setup installs it) in the server's own process: through the
            // `faketime` wrapper, killing the wrapper left its child serving after the tests.
            let library = hosts::faketime_library().expect("libfaketime (./setup installs it)");
            command.env("LD_PRELOAD", library).env("FAKETIME", offset);
        }
        let child = command
            .args(["--host", "127.0.0.1", "--port", &self.port.to_string()])
            .args(["--access-key", ACCESS_KEY, "--secret-key", SECRET_KEY])
            .arg(&self.root)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("s3s-fs starts");
        self.child = Some(child);
        let until = Instant::now() + Duration::from_secs(20);
        while TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < until, "s3s-fs did not start listening");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for S3Server {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The bytes the short job stores for a step: the same for every attempt at it.
pub fn step_bytes(job: i64, step: i64) -> Vec<u8> {
    format!("job {job} step {step}\n").repeat(64).into_bytes()
}

/// A job without a simulator: for each step not yet recorded, the object, then the action
/// naming it (under the fence), `pause` apart.
pub fn short_job(cx: &JobContext, pause: Duration) -> Result<(), JobError> {
    write_steps(cx, cx.spec.budget as i64 + 1, pause)
}

/// [`short_job`]'s steps not yet recorded before step `end`.
pub fn write_steps(cx: &JobContext, end: i64, pause: Duration) -> Result<(), JobError> {
    let job = cx.lease.job.id;
    let done = cx.db.actions(job)?.len() as i64;
    for step in done..end {
        cx.check_lease()?;
        std::thread::sleep(pause);
        let artifact = cx
            .store
            .put(ArtifactKind::Recording, step_bytes(job, step))
            .map_err(anyhow::Error::from)?;
        let record = short_action(step, Some(artifact.key.clone()));
        cx.db.record_action(cx.lease, &record, &[], &[artifact])?;
    }
    Ok(())
}

/// The action row a short job records for a step.
pub fn short_action(step: i64, recording: Option<String>) -> ActionRecord {
    ActionRecord {
        step,
        name: "short".into(),
        kind: db::ActionKind::Look,
        parameters: "{}".into(),
        succeeded: true,
        detail: String::new(),
        target_moved: 0.0,
        frames: 0,
        recording,
        grasp: None,
    }
}
