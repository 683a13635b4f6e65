//! The queue's rules on both backends: claims, fencing, takeover after a lease expires,
//! cancellation, retries, idempotent step records, and read-only queries.

use db::testing::{job, test_databases};
use db::{
    ActionRecord, AsyncDatabase, Database, DbError, EvalSet, JobState, Metric, MetricName, Outcome,
    StepRecord,
};
use std::error::Error as _;

fn step(n: i64) -> StepRecord {
    StepRecord {
        step: n,
        metrics: vec![Metric {
            target: "mug".into(),
            eval_set: EvalSet::Validation,
            name: MetricName::Mcc,
            value: 0.5 + n as f64 / 10.0,
        }],
        detectors: vec![],
        fitness: vec![("mug".into(), n, 0.5)],
        progress: format!("{{\"step\": {n}}}"),
    }
}

fn action(n: i64) -> ActionRecord {
    ActionRecord {
        step: n,
        name: "lean_left".into(),
        kind: db::ActionKind::Lean,
        parameters: "{}".into(),
        succeeded: true,
        detail: String::new(),
        target_moved: 0.0,
        frames: 2,
        recording: None,
        grasp: None,
    }
}

fn count(db: &Database, job: i64, table: &str) -> i64 {
    db.row_counts(job)
        .unwrap()
        .into_iter()
        .find(|(t, _)| t == table)
        .unwrap()
        .1
}

fn on_each_backend(name: &str, test: impl Fn(&Database)) {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), name) {
        eprintln!("{name} on {url}");
        test(&Database::open(&url).unwrap());
    }
}

#[test]
fn claims_follow_priority_and_fence_out_a_lost_lease() {
    on_each_backend("fence", |db| {
        let (_, ids) = db
            .submit("e", "spec", &[job("low", 0), job("high", 5)])
            .unwrap();
        let a = db.claim("worker-a", 0.2).unwrap().expect("a job");
        assert_eq!(a.job.id, ids[1], "the higher priority first");
        db.record_action(&a, &action(0), &[], &[]).unwrap();
        // a stops renewing; once its lease expires b takes the job over.
        std::thread::sleep(std::time::Duration::from_millis(400));
        let b = db.claim("worker-b", 30.0).unwrap().expect("a takeover");
        assert_eq!(b.job.id, ids[1], "the expired lease is taken over first");
        assert_eq!(b.epoch, a.epoch + 1);
        // a's writes are refused from now on, and nothing of them lands.
        assert!(matches!(
            db.record_step(&a, &step(0)),
            Err(DbError::LeaseLost { .. })
        ));
        assert!(matches!(db.heartbeat(&a), Err(DbError::LeaseLost { .. })));
        assert_eq!(count(db, ids[1], "metrics"), 0);
        db.record_step(&b, &step(0)).unwrap();
        // A retried step writes nothing twice.
        db.record_step(&b, &step(0)).unwrap();
        assert_eq!(count(db, ids[1], "metrics"), 1);
        assert_eq!(count(db, ids[1], "fitness"), 1);
        db.finish(&b, &Outcome::Succeeded).unwrap();
        let done = db.job(ids[1]).unwrap();
        assert_eq!(done.state, JobState::Succeeded);
        assert_eq!(done.attempts, 2);
        assert_eq!(done.progress.as_deref(), Some("{\"step\": 0}"));
        let c = db.claim("worker-c", 30.0).unwrap().expect("the other job");
        assert_eq!(c.job.id, ids[0]);
        assert!(
            db.claim("worker-c", 30.0).unwrap().is_none(),
            "nothing left"
        );
    });
}

#[test]
fn a_job_handed_back_is_queued_uncounted_with_the_cause_and_a_release_keeps_it() {
    on_each_backend("hand_back", |db| {
        let (_, ids) = db.submit("e", "spec", &[job("a", 0)]).unwrap();
        let lease = db.claim("w", 30.0).unwrap().unwrap();
        db.hand_back(&lease, Some("the store refused this clock"))
            .unwrap();
        let back = db.job(ids[0]).unwrap();
        assert_eq!((back.state, back.attempts), (JobState::Queued, 0));
        assert_eq!(back.error.as_deref(), Some("the store refused this clock"));
        // A plain release (a stopping worker) says nothing new and leaves the cause standing.
        let lease = db.claim("w", 30.0).unwrap().unwrap();
        db.release(&lease).unwrap();
        let back = db.job(ids[0]).unwrap();
        assert_eq!((back.state, back.attempts), (JobState::Queued, 0));
        assert_eq!(back.error.as_deref(), Some("the store refused this clock"));
        let attempts = db
            .query(&format!(
                "SELECT outcome, error FROM attempts WHERE job_id = {} ORDER BY id",
                ids[0]
            ))
            .unwrap()
            .rows;
        let cells: Vec<Vec<String>> = attempts
            .iter()
            .map(|r| r.iter().map(|v| v.to_string()).collect())
            .collect();
        assert_eq!(cells.len(), 2);
        assert_eq!(cells[0][0], "released");
        assert_eq!(cells[0][1], "the store refused this clock");
        assert_eq!(cells[1][0], "released");
        assert_eq!(attempts[1][1], db::Value::Null);
    });
}

#[test]
fn cancelling_revokes_the_lease_and_failures_retry_with_backoff() {
    on_each_backend("cancel", |db| {
        let (_, ids) = db.submit("e", "spec", &[job("a", 0), job("b", 0)]).unwrap();
        let lease = db.claim("w", 30.0).unwrap().unwrap();
        assert_eq!(db.cancel(lease.job.id).unwrap(), JobState::Running);
        assert!(matches!(
            db.heartbeat(&lease),
            Err(DbError::LeaseLost { .. })
        ));
        assert_eq!(db.job(lease.job.id).unwrap().state, JobState::Cancelled);
        assert!(matches!(db.cancel(999_999), Err(DbError::NoJob(999_999))));

        let lease = db.claim("w", 30.0).unwrap().unwrap();
        assert_eq!(lease.job.id, ids[1]);
        let failed = Outcome::Failed {
            error: "boom".into(),
            backoff_secs: 0.3,
        };
        db.finish(&lease, &failed).unwrap();
        assert_eq!(db.job(ids[1]).unwrap().state, JobState::Queued);
        assert!(db.claim("w", 30.0).unwrap().is_none(), "still backing off");
        std::thread::sleep(std::time::Duration::from_millis(400));
        let again = db
            .claim("w", 30.0)
            .unwrap()
            .expect("retried after the backoff");
        db.finish(&again, &failed).unwrap();
        let gone = db.job(ids[1]).unwrap();
        assert_eq!((gone.state.as_str(), gone.attempts), ("failed", 2));
        assert_eq!(gone.error.as_deref(), Some("boom"));

        // A job that cannot run as stored fails at once, with attempts left.
        let (_, ids) = db.submit("e", "spec", &[job("c", 0)]).unwrap();
        let lease = db.claim("w", 30.0).unwrap().unwrap();
        db.finish(
            &lease,
            &Outcome::Unrunnable {
                error: "its spec does not read".into(),
            },
        )
        .unwrap();
        let dead = db.job(ids[0]).unwrap();
        assert_eq!((dead.state, dead.attempts), (JobState::Failed, 1));
        assert_eq!(
            db.counts()
                .unwrap()
                .iter()
                .find(|c| c.state == JobState::Failed)
                .unwrap()
                .jobs,
            2
        );
    });
}

#[test]
fn queries_are_read_only() {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), "query") {
        let db = Database::open(&url).unwrap();
        db.submit("e", "spec", &[job("a", 0)]).unwrap();
        let reader = Database::open_read_only(&url).unwrap();
        let table = reader
            .query("SELECT label, priority, not_before > 0 AS later FROM jobs")
            .unwrap();
        assert_eq!(table.columns, ["label", "priority", "later"]);
        assert_eq!(table.rows.len(), 1);
        assert_eq!(table.rows[0][0], db::Value::Text("a".into()));
        for write in [
            "DELETE FROM jobs",
            "  update jobs set priority = 1",
            "DROP TABLE jobs",
        ] {
            assert!(
                matches!(reader.query(write), Err(DbError::ReadOnly(_))),
                "{write}"
            );
        }
        // Past the first word too: the connection itself refuses.
        let sneaky = reader.query("WITH x AS (SELECT 1) DELETE FROM jobs");
        assert!(sneaky.is_err(), "a write inside WITH must fail");
        assert_eq!(db.jobs().unwrap().len(), 1, "nothing was deleted");
        let error = chain(&reader.query("SELECT nope FROM jobs").unwrap_err());
        assert!(error.contains("nope"), "{error}");
    }
}

#[test]
fn a_query_past_its_time_limit_is_ended_by_the_database_and_the_reader_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    // Never ends by itself: only an interrupt inside the database stops it.
    let runaway = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) \
                   SELECT count(*) FROM c";
    for url in test_databases(dir.path(), "query_limit") {
        let db = Database::open(&url).unwrap();
        db.submit("e", "spec", &[job("a", 0)]).unwrap();
        let reader = Database::open_read_only(&url).unwrap();
        let limit = std::time::Duration::from_millis(500);
        // `TimeLimit` is the database's own error: had the statement gone on, the wait's
        // fence would have said `NoAnswer` five seconds later.
        for _ in 0..3 {
            match reader.query_limited(runaway, 10, limit) {
                Err(DbError::TimeLimit(secs)) => assert_eq!(secs, 0.5),
                other => panic!("{url}: {other:?}"),
            }
        }
        // The reader is healthy: a query within its limit answers, truncated at its row limit.
        let many = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < 50) \
                    SELECT i FROM n";
        let (table, truncated) = reader
            .query_limited(many, 20, std::time::Duration::from_secs(30))
            .unwrap();
        assert_eq!((table.rows.len(), truncated), (20, true));
        assert_eq!(table.rows[19][0], db::Value::Integer(20));
        let (table, truncated) = reader
            .query_limited("SELECT label FROM jobs", 20, std::time::Duration::ZERO)
            .unwrap();
        assert_eq!(
            (table.rows, truncated),
            (vec![vec![db::Value::Text("a".into())]], false)
        );
        // And a write is still refused on the query's own connection.
        let sneaky = reader.query_limited(
            "WITH x AS (SELECT 1) DELETE FROM jobs",
            20,
            std::time::Duration::from_secs(30),
        );
        assert!(sneaky.is_err(), "{url}: a write inside WITH must fail");
        assert_eq!(db.jobs().unwrap().len(), 1, "nothing was deleted");
    }
}

/// Every cause of an error, joined as `anyhow`'s `{:#}` would print it.
fn chain(e: &DbError) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

#[test]
fn errors_say_each_thing_once_and_a_file_that_is_not_a_database_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.db");
    std::fs::write(&path, "these are my notes, not a database\n").unwrap();
    let started = std::time::Instant::now();
    let err = Database::open(path.to_str().unwrap())
        .err()
        .expect("not a database");
    assert!(
        matches!(err, DbError::NotADatabase { .. }),
        "{}",
        chain(&err)
    );
    assert!(
        chain(&err).contains("notes.db: not a SQLite database"),
        "{}",
        chain(&err)
    );
    assert!(
        started.elapsed().as_secs() < 30,
        "it said so at once, not after the pool timed out"
    );
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        "these are my notes, not a database\n"
    );

    let db = Database::open(dir.path().join("ok.db").to_str().unwrap()).unwrap();
    let err = db.query("SELECT nope FROM jobs").unwrap_err();
    let text = chain(&err);
    assert_eq!(text.matches("no such column").count(), 1, "{text}");
    assert!(!text.contains("error returned from database"), "{text}");
}

#[test]
fn the_async_core_runs_inside_a_runtime_where_blocking_would_panic() {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), "async_core") {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async {
            let db = AsyncDatabase::open(&url).await.unwrap();
            let (_, ids) = db.submit("e", "spec", &[job("a", 0)]).await.unwrap();
            let lease = db.claim("w", 30.0).await.unwrap().expect("a job");
            db.record_action(&lease, &action(0), &[], &[])
                .await
                .unwrap();
            db.record_step(&lease, &step(0)).await.unwrap();
            db.finish(&lease, &Outcome::Succeeded).await.unwrap();
            let done = db.job(ids[0]).await.unwrap();
            assert_eq!(done.state, JobState::Succeeded);
            assert_eq!(db.actions(ids[0]).await.unwrap().len(), 1);
            // Handlers run concurrently on one pool.
            let reads = (0..8).map(|_| {
                let db = db.clone();
                tokio::spawn(async move { db.jobs().await.unwrap().len() })
            });
            for r in reads {
                assert_eq!(r.await.unwrap(), 1);
            }
        });
    }
}

#[test]
fn named_objects_are_recorded_once_and_a_name_points_at_its_newest_object() {
    on_each_backend("artifacts", |db| {
        let (exp, ids) = db.submit("e", "{}", &[job("a", 0)]).unwrap();
        let object = |n: u8| db::Artifact {
            key: format!("charts/0{n}/0{n}.png"),
            sha256: format!("0{n}"),
            bytes: n as i64,
            media_type: "image/png".into(),
        };
        db.record_artifact(
            db::ArtifactOwner::Experiment(exp),
            "fitness.png",
            &object(1),
        )
        .unwrap();
        db.record_artifact(
            db::ArtifactOwner::Experiment(exp),
            "fitness.png",
            &object(2),
        )
        .unwrap();
        db.record_artifact(
            db::ArtifactOwner::Experiment(exp),
            "validation_mcc.png",
            &object(1),
        )
        .unwrap();
        assert_eq!(
            db.artifacts_of(db::ArtifactOwner::Experiment(exp)).unwrap(),
            [
                ("fitness.png".to_string(), object(2)),
                ("validation_mcc.png".to_string(), object(1))
            ]
        );
        // An action naming an object records it with the action, once however often it is named.
        let lease = db.claim("w", 30.0).unwrap().unwrap();
        assert_eq!(lease.job.id, ids[0]);
        let mut recorded = action(0);
        recorded.recording = Some(object(1).key);
        recorded.grasp = Some(r#"{"outcome":"held","corrections":[]}"#.into());
        db.record_action(&lease, &recorded, &[], &[object(1)])
            .unwrap();
        // The grasp comes back with the action.
        let read = db.actions(lease.job.id).unwrap();
        assert_eq!(read[0].grasp, recorded.grasp);
        let named = db.named_artifacts().unwrap();
        assert_eq!(named.len(), 1);
        assert_eq!(
            (named[0].sha256.as_deref(), named[0].bytes),
            (Some("01"), Some(1))
        );
        let rows = db.query("SELECT COUNT(*) FROM artifacts").unwrap().rows;
        assert_eq!(rows[0][0].to_string(), "2");
        assert!(db
            .artifacts_of(db::ArtifactOwner::Experiment(exp + 1))
            .unwrap()
            .is_empty());
    });
}

#[test]
fn the_database_file_is_opened_by_sqlite_alone() {
    // A descriptor of our own on the database file, once closed, drops every POSIX lock this
    // process holds on it, those of its live SQLite connections too; another process then
    // deletes the WAL under them (committed rows lost: see `check_sqlite_file`). Only SQLite
    // opens it.
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for entry in std::fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let code: String = text
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        for opens in [
            "File::open",
            "File::create",
            "OpenOptions",
            "fs::read",
            "fs::write",
        ] {
            assert!(
                !code.contains(opens),
                "{} opens a file itself ({opens}): only SQLite may open the database file",
                path.display()
            );
        }
    }
}
