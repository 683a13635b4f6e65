//! The artifact store: one suite against an in-memory store, a folder and a real S3 API on
//! loopback (s3s-fs); an S3 server restarted in the middle of a job's write loses nothing and
//! the job goes on; a store that stays down fails the attempt cleanly (no step half-written)
//! and the retry succeeds once it is back.

mod common;

use common::{short_job, step_bytes, write_steps, S3Server, BUCKET};
use db::Database;
use orchestrator::interaction::{JobContext, JobError, Reporter};
use orchestrator::store::{key_of, sha256_hex, ArtifactKind, Store, StoreError, StoreOptions};
use orchestrator::worker::{self, WorkerReporter, WorkerSettings};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// What every store must do.
fn suite(store: &Store) {
    let what = store.location().to_string();
    let bytes = b"\x89MCAP0\r\n a recording".repeat(100);
    let a = store.put(ArtifactKind::Recording, bytes.clone()).unwrap();
    assert_eq!(a.sha256, sha256_hex(&bytes), "{what}");
    assert_eq!(a.key, key_of(ArtifactKind::Recording, &a.sha256), "{what}");
    assert!(
        a.key.starts_with("recordings/") && a.key.ends_with(".mcap"),
        "{}",
        a.key
    );
    assert_eq!(a.bytes, bytes.len() as i64);
    // The same bytes again: the same key (a retried write leaves one object).
    let again = store.put(ArtifactKind::Recording, bytes.clone()).unwrap();
    assert_eq!(again, a, "{what}");
    let other = store
        .put(ArtifactKind::Recording, b"other".to_vec())
        .unwrap();
    assert_ne!(other.key, a.key);
    assert_eq!(&store.get(&a).unwrap()[..], &bytes[..], "{what}");
    assert_eq!(&store.get(&other).unwrap()[..], b"other", "{what}");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let part = store.range_async(&a.key, 0..8).await.unwrap();
        assert_eq!(&part[..], b"\x89MCAP0\r\n", "{what}");
        let tail = store.range_async(&a.key, 20..30).await.unwrap();
        assert_eq!(&tail[..], &bytes[20..30], "{what}");
    });
    // What the database would record, wrong: the read is refused, naming both hashes.
    let wrong = db::Artifact {
        sha256: "0".repeat(64),
        ..a.clone()
    };
    match store.get(&wrong) {
        Err(StoreError::Corrupt {
            expected, found, ..
        }) => {
            assert_eq!(
                (expected.as_str(), found.as_str()),
                (wrong.sha256.as_str(), a.sha256.as_str())
            );
        }
        other => panic!("{what}: a wrong hash must be refused, got {other:?}"),
    }
    let absent = db::Artifact {
        key: key_of(ArtifactKind::Recording, &"ab".repeat(32)),
        sha256: "ab".repeat(32),
        bytes: 1,
        media_type: String::new(),
    };
    let err = store.get(&absent).unwrap_err();
    assert!(matches!(err, StoreError::Missing { .. }), "{what}: {err:?}");
    assert!(err.to_string().contains(&absent.key), "{err}");
}

#[test]
fn the_same_suite_passes_in_memory_in_a_folder_and_on_s3() {
    let dir = tempfile::tempdir().unwrap();
    suite(&Store::open("memory://").unwrap());
    let folder = dir.path().join("store");
    suite(&Store::open(folder.to_str().unwrap()).unwrap());
    // A folder store's objects are files under their keys (nothing else is left there).
    let store = Store::open(folder.to_str().unwrap()).unwrap();
    let a = store
        .put(ArtifactKind::Recording, b"on disk".to_vec())
        .unwrap();
    assert_eq!(std::fs::read(folder.join(&a.key)).unwrap(), b"on disk");
    suite(&Store::open(&format!("file://{}", folder.display())).unwrap());
    if let Some(server) = S3Server::start(&dir.path().join("s3"), "the S3 half of the store suite")
    {
        let options = server.options(Duration::from_secs(5));
        suite(&Store::open_with(&format!("s3://{BUCKET}/suite"), &options).unwrap());
        // Under the prefix, in the bucket's folder on the server's disk.
        let store = Store::open_with(&format!("s3://{BUCKET}/suite"), &options).unwrap();
        let a = store
            .put(ArtifactKind::Recording, b"in s3".to_vec())
            .unwrap();
        let on_disk = dir
            .path()
            .join("s3")
            .join(BUCKET)
            .join("suite")
            .join(&a.key);
        assert_eq!(
            std::fs::read(&on_disk).unwrap(),
            b"in s3",
            "{}",
            on_disk.display()
        );
        // Wrong credentials are refused by the server (it checks signatures).
        let mut bad = options.clone();
        for (k, v) in &mut bad.s3 {
            if k == "aws_secret_access_key" {
                *v = "not-the-secret".into();
            }
        }
        let refused = Store::open_with(&format!("s3://{BUCKET}/suite"), &bad)
            .unwrap()
            .put(ArtifactKind::Recording, b"x".to_vec());
        assert!(refused.is_err(), "a bad signature must be refused");
    }
}

#[test]
fn bad_store_locations_are_named() {
    for (location, says) in [
        ("ftp://host/x", "not a store location"),
        ("s3://", "no bucket"),
    ] {
        let err = Store::open(location).unwrap_err().to_string();
        assert!(
            err.contains(location) && err.contains(says),
            "{location}: {err}"
        );
    }
    let file = tempfile::NamedTempFile::new().unwrap();
    let err = Store::open(file.path().to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("cannot create the folder"), "{err}");
    let options = StoreOptions {
        s3: vec![("no_such_setting".into(), "1".into())],
        ..StoreOptions::default()
    };
    let err = Store::open_with("s3://b/p", &options)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no_such_setting"), "{err}");
}

struct Quiet;
impl Reporter for Quiet {
    fn line(&self, _: String) {}
}
impl WorkerReporter for Quiet {}

fn spec(dir: &std::path::Path, name: &str) -> std::path::PathBuf {
    let scene = format!(
        "{}\n[view]\nwidth = 80\nheight = 60\n",
        experiments::sim::scene::preset("one_object").unwrap()
    );
    std::fs::write(dir.join("scene.toml"), scene).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("name = \"{name}\"\nscene = \"scene.toml\"\nbudget = 2\nmax_attempts = 3\n"),
    )
    .unwrap();
    path
}

fn text(db: &Database, sql: &str) -> Vec<String> {
    db.query(sql)
        .unwrap()
        .rows
        .iter()
        .map(|r| {
            r.iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join("|")
        })
        .collect()
}

#[test]
fn an_s3_restart_mid_job_loses_nothing_and_a_store_that_stays_down_fails_the_attempt_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let Some(server) = S3Server::start(&dir.path().join("s3"), "the S3 restart test") else {
        return;
    };
    let server = Mutex::new(server);
    let options = server.lock().unwrap().options(Duration::from_secs(3));
    let store = Store::open_with(&format!("s3://{BUCKET}/jobs"), &options).unwrap();
    let db = Database::open(dir.path().join("store.db").to_str().unwrap()).unwrap();
    let first = orchestrator::queue::submit(&db, &spec(dir.path(), "restart"), &[]).unwrap();
    let second = orchestrator::queue::submit(&db, &spec(dir.path(), "down"), &[]).unwrap();
    let (restarted, down) = (first.jobs[0], second.jobs[0]);
    let settings = WorkerSettings {
        backoff_secs: 0.2,
        poll_secs: 0.1,
        ..WorkerSettings::new("store-test")
    };
    let run = |cx: &JobContext| -> Result<(), JobError> {
        let job = cx.lease.job.id;
        if job == restarted {
            // Step 0 written, then the server goes down and comes back 1.5 s later, while
            // step 1's put is being retried.
            write_steps(cx, 1, Duration::ZERO)?;
            server.lock().unwrap().stop();
            let handle = &server;
            std::thread::scope(|s| {
                s.spawn(|| {
                    std::thread::sleep(Duration::from_millis(1500));
                    handle.lock().unwrap().restart();
                });
                short_job(cx, Duration::ZERO)
            })
        } else if job == down && cx.lease.job.attempts == 1 {
            // Down for longer than the retries last: the attempt fails; it is up again for
            // the retry.
            server.lock().unwrap().stop();
            let started = Instant::now();
            let result = short_job(cx, Duration::ZERO);
            assert!(
                started.elapsed() >= Duration::from_secs(2),
                "the put was retried"
            );
            server.lock().unwrap().restart();
            result
        } else {
            short_job(cx, Duration::ZERO)
        }
    };
    let summary = worker::work_with(&db, &store, &settings, &Quiet, &run).unwrap();
    assert_eq!((summary.succeeded, summary.failed), (2, 1), "{summary:?}");
    assert_eq!(
        text(
            &db,
            &format!("SELECT outcome FROM attempts WHERE job_id = {restarted}")
        ),
        ["succeeded"]
    );
    let attempts = text(
        &db,
        &format!("SELECT outcome, error FROM attempts WHERE job_id = {down} ORDER BY id"),
    );
    assert_eq!(attempts.len(), 2, "{attempts:?}");
    assert!(
        attempts[0].starts_with("retry|") && attempts[0].contains("cannot write `recordings/"),
        "{attempts:?}"
    );
    assert_eq!(attempts[1], "succeeded|");
    // Every step once, and every object the database names there with its hash.
    let named = db.named_artifacts().unwrap();
    assert_eq!(named.len(), 6, "{named:?}");
    for n in &named {
        let artifact = db::Artifact {
            key: n.key.clone(),
            sha256: n.sha256.clone().expect("an artifacts row"),
            bytes: n.bytes.unwrap(),
            media_type: String::new(),
        };
        let bytes = store.get(&artifact).unwrap();
        assert_eq!(&bytes[..], &step_bytes(n.job_id, n.step)[..]);
    }
}

#[test]
fn a_store_that_refuses_this_machine_s_clock_gets_the_job_handed_back_with_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    // The server 20 minutes behind: every request this machine signs is 20 minutes ahead.
    let Some(server) =
        S3Server::start_with_clock(&dir.path().join("s3"), "the clock-skew test", Some("-20m"))
    else {
        return;
    };
    let store = Store::open_with(
        &format!("s3://{BUCKET}/jobs"),
        &server.options(Duration::from_secs(3)),
    )
    .unwrap();
    let db = Database::open(dir.path().join("skew.db").to_str().unwrap()).unwrap();
    let id = orchestrator::queue::submit(&db, &spec(dir.path(), "skewed"), &[])
        .unwrap()
        .jobs[0];
    let settings = WorkerSettings {
        backoff_secs: 0.2,
        poll_secs: 0.1,
        until_idle: true,
        ..WorkerSettings::new("skewed-worker")
    };
    let said = common::jobs::Said::default();
    let run = |cx: &JobContext| short_job(cx, Duration::ZERO);
    let err = worker::work_with(&db, &store, &settings, &said, &run).unwrap_err();
    let err = format!("{err:#}");
    assert!(
        err.contains("for this machine's clock")
            && err.contains(&format!("job {id} handed back"))
            && err.contains("this worker stops"),
        "{err}"
    );
    assert!(said.text().contains("NTP"), "{}", said.text());
    // Here the store's clock is the one that is off, and the worker can tell.
    assert!(
        err.contains("the store's clock may be the one that is off"),
        "{err}"
    );
    // Given back, its attempt not counted, the cause in the job's error and its attempt's.
    let job = db.job(id).unwrap();
    assert_eq!((job.state, job.attempts), (db::JobState::Queued, 0));
    let error = job.error.unwrap_or_default();
    assert!(
        error.contains("for this machine's clock") && error.contains("skewed-worker"),
        "{error}"
    );
    let attempts = text(
        &db,
        &format!("SELECT outcome, error FROM attempts WHERE job_id = {id}"),
    );
    assert_eq!(attempts.len(), 1, "{attempts:?}");
    assert!(
        attempts[0].starts_with("released|store `s3://"),
        "{attempts:?}"
    );
    assert!(
        db.actions(id).unwrap().is_empty(),
        "nothing of the step is stored"
    );
}
