//! The job queue and the interaction loop as users run them: `evovis run`, `submit`, `worker`,
//! `status`, `cancel`, `query`, `report`, `export`, on SQLite and (when EVOVIS_TEST_POSTGRES_URL
//! names a server) on PostgreSQL.

use db::Database;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{evovis, text};

/// A one-object scene at 80×60, so that a job takes seconds.
fn small_scene(dir: &Path, width: u32, height: u32) -> PathBuf {
    let text = format!(
        "{}\n[view]\nwidth = {width}\nheight = {height}\n",
        experiments::sim::scene::preset("one_object").unwrap()
    );
    let path = dir.join("small_scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn write_spec(dir: &Path, name: &str, body: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("name = \"{name}\"\nscene = \"small_scene.toml\"\n{body}"),
    )
    .unwrap();
    path
}

fn count(db: &Database, sql: &str) -> i64 {
    match &db.query(sql).unwrap().rows[0][0] {
        db::Value::Integer(n) => *n,
        other => panic!("{sql}: {other:?}"),
    }
}

fn strings(db: &Database, sql: &str) -> Vec<String> {
    db.query(sql)
        .unwrap()
        .rows
        .iter()
        .map(|r| r[0].to_string())
        .collect()
}

/// `evovis export ID --store` keeps the export in the store, named in the database as the
/// detector's, and every name recorded is there when read back: 200 times in this process
/// (put, record, read on another connection) and 200 times across processes, four at a time
/// (the row was once missing after a command said it had stored it: a file handle of ours on
/// the database dropped SQLite's locks, see `check_sqlite_file` in `db`; with that handle back,
/// the processes here fail with SQLITE_IOERR_SHORT_READ, the WAL deleted under them).
fn exports_are_kept(url: &str, dir: &Path, store: &Path, id: i64) {
    use db::ArtifactOwner::Detector;
    use orchestrator::store::{ArtifactKind, Store};
    let rust = dir.join("detector.rs");
    let export = |function: &str, out: &Path| {
        evovis(&[
            "export",
            &id.to_string(),
            "--db",
            url,
            "--out",
            out.to_str().unwrap(),
            "--function",
            function,
            "--store",
            store.to_str().unwrap(),
        ])
    };
    let o = export("detect", &rust);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("(detector {id}'s detect.rs)")),
        "{}",
        text(&o)
    );
    let code = std::fs::read(&rust).unwrap();
    assert!(String::from_utf8_lossy(&code).contains("pub fn detect("));
    let kept = Store::open(store.to_str().unwrap()).unwrap();
    let reader = Database::open(url).unwrap();
    let exports = reader.artifacts_of(Detector(id)).unwrap();
    assert_eq!(exports.len(), 1, "{exports:?}");
    assert_eq!(exports[0].0, "detect.rs");
    assert_eq!(kept.get(&exports[0].1).unwrap(), code);

    // In one process: each object put and named, then read back on another connection.
    let writer = Database::open(url).unwrap();
    for i in 0..200 {
        let artifact = kept
            .put(ArtifactKind::Export, format!("// {i}\n").into_bytes())
            .unwrap();
        let name = format!("in_process_{i:03}.rs");
        writer
            .record_artifact(Detector(id), &name, &artifact)
            .unwrap();
        let read = reader.artifacts_of(Detector(id)).unwrap();
        assert!(
            read.contains(&(name.clone(), artifact)),
            "{name} missing: {read:?}"
        );
    }

    // Across processes: 200 exports under other function names, four at a time.
    let outs = dir.join("exports");
    std::fs::create_dir_all(&outs).unwrap();
    let names: Vec<String> = (0..200).map(|i| format!("detect_{i:03}")).collect();
    for chunk in names.chunks(4) {
        std::thread::scope(|s| {
            for name in chunk {
                let out = outs.join(format!("{name}.rs"));
                s.spawn(move || {
                    let o = export(name, &out);
                    assert!(o.status.success(), "{name}: {}", text(&o));
                });
            }
        });
    }
    let read = Database::open(url)
        .unwrap()
        .artifacts_of(Detector(id))
        .unwrap();
    assert_eq!(read.len(), 1 + 200 + 200);
    for name in &names {
        let file = format!("{name}.rs");
        let (_, artifact) = read
            .iter()
            .find(|(n, _)| *n == file)
            .unwrap_or_else(|| panic!("{file} missing"));
        assert_eq!(
            kept.get(artifact).unwrap(),
            std::fs::read(outs.join(&file)).unwrap()
        );
    }
}

/// `job_results` written as CSV in two chunks (by strategy) and pooled by `evovis compare`
/// print the report's paired comparison and reviewer's table (`report`: what `evovis run`
/// printed), line for line; the CSV holds the finals in full, not as the table's rounding; a
/// job pooled twice is refused with both places named.
fn pooled_finals_compare_as_the_report_does(url: &str, dir: &Path, report: &str) {
    let chunk = |name: &str, filter: &str| {
        let o = evovis(&[
            "query",
            &format!("SELECT * FROM job_results WHERE {filter} ORDER BY job_id"),
            "--db",
            url,
            "--format",
            "csv",
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let path = dir.join(name);
        std::fs::write(&path, &o.stdout).unwrap();
        path
    };
    let a = chunk("a.csv", "strategy IN ('random', 'greedy')");
    let b = chunk("b.csv", "strategy NOT IN ('random', 'greedy')");
    let files = [a.to_str().unwrap(), b.to_str().unwrap()];
    let o = evovis(&["compare", files[0], files[1]]);
    let compared = text(&o);
    assert!(o.status.success(), "{compared}");
    let section = |from: &str, to: &str| {
        let start = report
            .find(from)
            .unwrap_or_else(|| panic!("{from}: {report}"));
        let end = start
            + report[start..]
                .find(to)
                .unwrap_or_else(|| panic!("{to}: {report}"));
        report[start..end].to_string()
    };
    for (from, to) in [
        ("final validation MCC, paired by seed", "\nthe learner"),
        (
            "final validation MCC as a reviewer",
            "\nwhere the jobs' time went",
        ),
    ] {
        let part = section(from, to);
        assert!(compared.contains(&part), "{part}\nnot in\n{compared}");
    }
    assert!(
        compared.contains("5 jobs' finals from 2 files"),
        "{compared}"
    );
    let db = Database::open_read_only(url).unwrap();
    let finals = db
        .query("SELECT final_mcc FROM job_results ORDER BY job_id")
        .unwrap();
    let written: Vec<f64> = std::fs::read_to_string(&a)
        .unwrap()
        .lines()
        .chain(std::fs::read_to_string(&b).unwrap().lines().skip(1))
        .skip(1)
        .map(|l| l.rsplit(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let mut held: Vec<f64> = finals
        .rows
        .iter()
        .map(|r| match r[0] {
            db::Value::Real(x) => x,
            ref other => panic!("{other:?}"),
        })
        .collect();
    let mut written_sorted = written.clone();
    held.sort_by(f64::total_cmp);
    written_sorted.sort_by(f64::total_cmp);
    assert_eq!(written_sorted, held);
    let o = evovis(&["compare", files[0], files[0]]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("a.csv:2") && text(&o).contains("is already at"),
        "{}",
        text(&o)
    );
}

#[test]
fn every_strategy_runs_the_loop_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 80, 60);
    let spec = write_spec(
        dir.path(),
        "strategies",
        "budget = 4\nseed = 5\n[evolution]\nbaseline_generations = 60\ngenerations_per_action = 20\n",
    );
    for url in db::testing::test_databases(dir.path(), "strategies") {
        let report = dir.path().join("report");
        let store = dir.path().join("store");
        let o = evovis(&[
            "run",
            spec.to_str().unwrap(),
            "--sweep",
            "strategy=round_robin,random,greedy,ucb,uncertainty",
            "--db",
            &url,
            "--store",
            store.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]);
        let printed = text(&o);
        assert!(o.status.success(), "{printed}");
        assert!(
            printed.contains("validation MCC change per action"),
            "{printed}"
        );
        assert!(
            printed.contains("validation MCC after k actions"),
            "{printed}"
        );
        for png in ["validation_mcc.png", "fitness.png"] {
            assert_eq!(&std::fs::read(report.join(png)).unwrap()[1..4], b"PNG");
        }
        // The charts are in the store too, named in the database as the experiment's.
        let charts = Database::open(&url)
            .unwrap()
            .artifacts_of(db::ArtifactOwner::Experiment(1))
            .unwrap();
        let names: Vec<&str> = charts.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["fitness.png", "validation_mcc.png"]);
        let kept = orchestrator::store::Store::open(store.to_str().unwrap()).unwrap();
        for (name, artifact) in &charts {
            assert_eq!(
                kept.get(artifact).unwrap(),
                std::fs::read(report.join(name)).unwrap()
            );
        }
        let db = Database::open_read_only(&url).unwrap();
        assert_eq!(
            count(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'succeeded'"),
            5
        );
        for job in 1..=5 {
            // Step 0 (the baseline) and four actions; per step 5 scores on the training frames
            // and the validation views, and after the baseline on the robot's held-out frames;
            // a detector per step; 8 validation frames and 2 per action.
            let counts = db::Database::open(&url).unwrap().row_counts(job).unwrap();
            let get = |t: &str| counts.iter().find(|(n, _)| n == t).unwrap().1;
            assert_eq!(
                (
                    get("actions"),
                    get("metrics"),
                    get("detectors"),
                    get("frames")
                ),
                (5, 5 * 10 + 4 * 5, 5, 18),
                "job {job}"
            );
        }
        let sequence = |strategy: &str| {
            strings(
                &db,
                &format!(
                    "SELECT a.name FROM actions a JOIN jobs j ON j.id = a.job_id \
                     WHERE j.strategy = '{strategy}' AND a.step > 0 ORDER BY a.step"
                ),
            )
        };
        assert_eq!(
            sequence("round_robin"),
            ["static", "lean_left", "lean_right", "static"]
        );
        // Greedy and UCB try each action once first; greedy then repeats the best of those.
        for s in ["greedy", "ucb", "uncertainty"] {
            assert_eq!(
                sequence(s)[..3],
                ["static", "lean_left", "lean_right"],
                "{s}"
            );
        }
        // Its reward is what the action brought on the robot's own held-out frames (never the
        // validation views'): the first of the best of the first three.
        let progress = strings(&db, "SELECT progress FROM jobs WHERE strategy = 'greedy'");
        let progress: serde_json::Value = serde_json::from_str(&progress[0]).unwrap();
        let first: Vec<(String, f64)> = progress["history"].as_array().unwrap()[..3]
            .iter()
            .map(|h| (h[0].as_str().unwrap().to_string(), h[1].as_f64().unwrap()))
            .collect();
        let best = first
            .iter()
            .fold(&first[0], |b, h| if h.1 > b.1 { h } else { b });
        assert_eq!(sequence("greedy")[3], best.0, "{first:?}");
        // What it learns holds on views it never trained on (other light, other leans).
        let finals = db
            .query("SELECT final_mcc FROM job_results ORDER BY job_id")
            .unwrap();
        for row in &finals.rows {
            let db::Value::Real(mcc) = row[0] else {
                panic!("{row:?}")
            };
            assert!(mcc > 0.6, "validation MCC {mcc}");
        }

        // The best detector of the run exports as Rust, by its id, and is kept in the store.
        let id = strings(&db, "SELECT id FROM detectors ORDER BY id DESC LIMIT 1");
        exports_are_kept(&url, dir.path(), &store, id[0].parse().unwrap());

        // Queries are read-only and print as asked.
        let o = evovis(&[
            "query",
            "SELECT job_id, strategy, final_mcc FROM job_results",
            "--db",
            &url,
            "--format",
            "csv",
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let csv = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(
            csv.starts_with("job_id,strategy,final_mcc\n") && csv.lines().count() == 6,
            "{csv}"
        );
        pooled_finals_compare_as_the_report_does(&url, dir.path(), &printed);
        let o = evovis(&["query", "DELETE FROM metrics", "--db", &url]);
        assert!(!o.status.success());
        assert!(text(&o).contains("read-only"), "{}", text(&o));
        // A runaway query is ended at its limit, and a limit that is not seconds is refused.
        let runaway = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) \
                       SELECT count(*) FROM c";
        let o = evovis(&["query", runaway, "--db", &url, "--time-limit", "0.5"]);
        assert!(!o.status.success());
        assert!(
            text(&o).contains("time limit of 0.5 s and the database ended it"),
            "{}",
            text(&o)
        );
        let o = evovis(&["query", "SELECT 1", "--db", &url, "--time-limit=-1"]);
        assert!(!o.status.success());
        assert!(text(&o).contains("--time-limit -1"), "{}", text(&o));
        // Nothing was deleted: five jobs' rows, as counted above.
        assert_eq!(
            count(&db, "SELECT COUNT(*) FROM metrics"),
            5 * (5 * 10 + 4 * 5)
        );
    }
}

#[test]
fn a_malformed_spec_is_rejected_at_submit_with_the_field_named() {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 80, 60);
    let db_path = dir.path().join("e.db");
    let cases = [
        ("budgett = 3\n", "budgett"),
        ("strategy = \"bandit\"\n", "strategy"),
        ("targets = [\"teapot\"]\n", "teapot"),
        ("labels = \"motion\"\n", "motion"),
        ("labels = \"crayon\"\n", "labels"),
        ("actions = [\"static\", \"juggle\"]\n", "juggle"),
        ("budget = -1\n", "budget"),
        ("[evolution]\nnodes = 0\n", "evolution"),
    ];
    for (body, named) in cases {
        let spec = write_spec(dir.path(), "bad", body);
        let o = evovis(&[
            "submit",
            spec.to_str().unwrap(),
            "--db",
            db_path.to_str().unwrap(),
        ]);
        let printed = text(&o);
        assert!(!o.status.success(), "{body}: accepted");
        assert!(
            printed.contains(named) && printed.contains("bad.toml"),
            "{body}: {printed}"
        );
        assert!(!printed.contains("panicked"), "{printed}");
    }
    let spec = write_spec(dir.path(), "good", "");
    let o = evovis(&[
        "submit",
        spec.to_str().unwrap(),
        "--sweep",
        "colour=red",
        "--db",
        db_path.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("colour"),
        "{}",
        text(&o)
    );
    // Nothing was queued by any of them.
    let o = evovis(&["status", "--db", db_path.to_str().unwrap()]);
    assert!(text(&o).contains("jobs: none"), "{}", text(&o));
}

#[test]
fn cancelled_jobs_do_not_run() {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 48, 36);
    let spec = write_spec(
        dir.path(),
        "cancel",
        "budget = 0\n[evolution]\nbaseline_generations = 2\n",
    );
    let db_path = dir.path().join("e.db");
    let db_arg = db_path.to_str().unwrap();
    let o = evovis(&[
        "submit",
        spec.to_str().unwrap(),
        "--sweep",
        "seed=1,2,3",
        "--db",
        db_arg,
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = evovis(&["cancel", "2", "--db", db_arg]);
    assert!(
        text(&o).contains("cancelled (it was queued)"),
        "{}",
        text(&o)
    );
    let o = evovis(&["cancel", "99", "--db", db_arg]);
    assert!(!o.status.success() && text(&o).contains("job 99 does not exist"));
    let store = dir.path().join("store");
    let o = evovis(&[
        "worker",
        "--until-idle",
        "--db",
        db_arg,
        "--store",
        store.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let db = Database::open_read_only(db_arg).unwrap();
    assert_eq!(
        strings(&db, "SELECT state FROM jobs ORDER BY id"),
        ["succeeded", "cancelled", "succeeded"]
    );
    assert_eq!(
        count(&db, "SELECT COUNT(*) FROM actions WHERE job_id = 2"),
        0
    );
    let o = evovis(&["status", "1", "--db", db_arg]);
    assert!(text(&o).contains("validation MCC"), "{}", text(&o));
    // The generations the baseline's evolution ran, as the fitness history counts them.
    let baseline = count(
        &db,
        "SELECT COUNT(*) FROM fitness WHERE job_id = 1 AND step = 0",
    );
    assert!(
        baseline > 0 && text(&o).contains(&format!("generations per step 0: {baseline}")),
        "{}",
        text(&o)
    );
}

fn wait_for(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_worker_killed_mid_evolution_is_taken_over_and_nothing_is_lost_or_doubled() {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 80, 60);
    let spec = write_spec(
        dir.path(),
        "kill",
        // Leans, not the default first action (looking again), which repeats the baseline's
        // view and retrains nothing.
        "budget = 2\nseed = 3\nstrategy = \"round_robin\"\nactions = [\"lean_left\", \"lean_right\"]\n\
         [evolution]\nbaseline_generations = 100\n\
         generations_per_action = 400\ncheckpoint_every = 10\n",
    );
    for url in db::testing::test_databases(dir.path(), "kill") {
        let store = dir.path().join("store");
        let o = evovis(&["submit", spec.to_str().unwrap(), "--db", &url]);
        assert!(o.status.success(), "{}", text(&o));
        let db = Database::open(&url).unwrap();
        let job = db.jobs().unwrap()[0].id;
        let worker = |lease: &str| {
            Command::new(env!("CARGO_BIN_EXE_evovis"))
                .args([
                    "worker",
                    "--until-idle",
                    "--lease-secs",
                    lease,
                    "--poll-secs",
                    "0.2",
                ])
                .args(["--db", &url, "--store", store.to_str().unwrap()])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let mut first = worker("2");
        // Kill it in the middle of retraining after the first action: a checkpoint of step 1
        // is kept, step 1 is not finished.
        wait_for("a checkpoint in step 1", Duration::from_secs(300), || {
            db.checkpoints(job).unwrap().iter().any(|c| c.step == 1)
        });
        first.kill().unwrap(); // SIGKILL: no clean-up of any kind
        first.wait().unwrap();
        let at_kill = db.job(job).unwrap();
        assert_eq!(at_kill.state, db::JobState::Running);
        let steps_at_kill = db.actions(job).unwrap().len();
        assert_eq!(
            steps_at_kill, 2,
            "the baseline and the first action were recorded"
        );

        let second = worker("2").wait_with_output().unwrap();
        let log = String::from_utf8_lossy(&second.stderr).to_string();
        assert!(second.status.success(), "{log}");
        assert!(log.contains("resuming after step 0"), "{log}");
        let done = db.job(job).unwrap();
        assert_eq!(
            (done.state.as_str(), done.attempts),
            ("succeeded", 2),
            "{log}"
        );
        let counts = db.row_counts(job).unwrap();
        let get = |t: &str| counts.iter().find(|(n, _)| n == t).unwrap().1;
        // Three steps, each once: nothing lost, nothing written twice.
        assert_eq!(get("actions"), 3);
        assert_eq!(get("frames"), 8 + 3 * 2);
        assert_eq!(get("metrics"), 3 * 2 * 5 + 2 * 5);
        assert_eq!(get("detectors"), 3);
        let progress: serde_json::Value =
            serde_json::from_str(done.progress.as_deref().unwrap()).unwrap();
        let generations = progress["generations"]["mug"].as_i64().unwrap();
        assert_eq!(
            get("fitness"),
            generations,
            "one fitness row per generation evolved"
        );
        let reader = Database::open_read_only(&url).unwrap();
        assert_eq!(
            strings(
                &reader,
                &format!("SELECT outcome FROM attempts WHERE job_id = {job} ORDER BY id")
            ),
            ["lost", "succeeded"]
        );
        assert_eq!(
            count(
                &reader,
                &format!("SELECT COUNT(*) FROM checkpoints WHERE job_id = {job}")
            ),
            0
        );
    }
}

#[test]
fn a_worker_sent_sigterm_hands_its_job_back_at_once_and_the_next_resumes_it() {
    handed_back_on_sigterm(1);
}

#[test]
fn sigterm_to_a_concurrency_parent_reaches_every_worker() {
    handed_back_on_sigterm(2);
}

/// `evovis worker --concurrency N` on N jobs, sent SIGTERM mid-evolution: every job is queued
/// again at once (its attempt not counted), and the next worker resumes each.
fn handed_back_on_sigterm(concurrency: usize) {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 80, 60);
    let spec = write_spec(
        dir.path(),
        "term",
        // A lean, since looking again repeats the baseline's view and retrains nothing.
        "budget = 1\nactions = [\"lean_left\"]\n[evolution]\nbaseline_generations = 60\n\
         generations_per_action = 4000\ncheckpoint_every = 10\n",
    );
    let url = format!("sqlite://{}", dir.path().join("term.db").display());
    let store = dir.path().join("store");
    let seeds: Vec<String> = (0..concurrency).map(|s| (5 + s).to_string()).collect();
    let sweep = format!("seed={}", seeds.join(","));
    let o = evovis(&[
        "submit",
        spec.to_str().unwrap(),
        "--sweep",
        &sweep,
        "--db",
        &url,
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let db = Database::open(&url).unwrap();
    let jobs: Vec<i64> = db.jobs().unwrap().iter().map(|j| j.id).collect();
    assert_eq!(jobs.len(), concurrency);
    let worker = |concurrency: usize| {
        Command::new(env!("CARGO_BIN_EXE_evovis"))
            // A long lease: only a release lets the next worker in before it runs out.
            .args([
                "worker",
                "--until-idle",
                "--lease-secs",
                "600",
                "--stop-within",
                "30",
            ])
            .args(["--concurrency", &concurrency.to_string()])
            .args(["--db", &url, "--store", store.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let first = worker(concurrency);
    wait_for(
        "a checkpoint in step 1 of every job",
        Duration::from_secs(300),
        || {
            let checkpoints = jobs.iter().map(|&j| db.checkpoints(j).unwrap());
            checkpoints
                .filter(|c| c.iter().any(|c| c.step == 1))
                .count()
                == jobs.len()
        },
    );
    let pid = nix::unistd::Pid::from_raw(first.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let out = first.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{log}");
    assert_eq!(
        log.matches("handed back (stopping)").count(),
        jobs.len(),
        "{log}"
    );
    // Queued again at once, their leases gone, the attempts not counted.
    for &job in &jobs {
        let released = db.job(job).unwrap();
        assert_eq!(
            (
                released.state,
                released.attempts,
                released.lease_owner.clone()
            ),
            (db::JobState::Queued, 0, None),
            "{log}"
        );
    }
    let second = worker(1).wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&second.stderr).to_string();
    assert!(second.status.success(), "{log}");
    assert_eq!(
        log.matches("resuming after step 0").count(),
        jobs.len(),
        "{log}"
    );
    for &job in &jobs {
        let done = db.job(job).unwrap();
        assert_eq!(
            (done.state, done.attempts),
            (db::JobState::Succeeded, 1),
            "{log}"
        );
        assert_eq!(
            strings(
                &db,
                &format!("SELECT outcome FROM attempts WHERE job_id = {job} ORDER BY id")
            ),
            ["released", "succeeded"]
        );
        assert_eq!(db.actions(job).unwrap().len(), 2, "each step once");
    }
}

#[test]
fn four_workers_share_one_database_through_200_short_jobs() {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 32, 24);
    let spec = write_spec(
        dir.path(),
        "many",
        "budget = 0\n[evolution]\nbaseline_generations = 1\naugment = 0\nislands = 1\nnodes = 5\n",
    );
    let seeds: Vec<String> = (0..200).map(|s| s.to_string()).collect();
    // One SQLite file (the case that must never say "database is locked"), then PostgreSQL.
    for url in db::testing::test_databases(dir.path(), "many") {
        let o = evovis(&[
            "submit",
            spec.to_str().unwrap(),
            "--sweep",
            &format!("seed={}", seeds.join(",")),
            "--db",
            &url,
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let store = dir.path().join("store");
        let o = evovis(&[
            "worker",
            "--concurrency",
            "4",
            "--until-idle",
            "--poll-secs",
            "0.1",
            "--db",
            &url,
            "--store",
            store.to_str().unwrap(),
        ]);
        let log = text(&o);
        assert!(o.status.success(), "{log}");
        assert!(!log.contains("locked") && !log.contains("failed"), "{log}");
        let db = Database::open_read_only(&url).unwrap();
        assert_eq!(
            count(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'succeeded'"),
            200
        );
        assert_eq!(
            count(&db, "SELECT COUNT(*) FROM attempts"),
            200,
            "each job ran once"
        );
        assert_eq!(count(&db, "SELECT COUNT(DISTINCT worker) FROM attempts"), 4);
        assert_eq!(count(&db, "SELECT COUNT(*) FROM metrics"), 200 * 2 * 5);
    }
}

/// A short loop on `three_objects_with_arm` (a push as baseline, then lean_left and push) with
/// labels the robot makes itself (`labels`, and any `extra` spec lines), run to the end: its
/// folder, spec file and database, and the final validation MCC. The baseline is a push, as a
/// look gives neither motion nor discovered labels; 8 validation views, 2 frames after each
/// action and 2 before each push are stored.
fn learn_from_own_labels(
    labels: &str,
    extra: &str,
) -> (tempfile::TempDir, std::path::PathBuf, String, Database, f64) {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join(format!("{labels}.toml"));
    std::fs::write(
        &spec,
        format!(
            "name = \"{labels}\"\nscene = \"three_objects_with_arm\"\nactions = [\"lean_left\", \"push\"]\n\
             labels = \"{labels}\"\n{extra}strategy = \"round_robin\"\nbudget = 2\nseed = 1\n\
             [evolution]\nbaseline_generations = 150\ngenerations_per_action = 50\n"
        ),
    )
    .unwrap();
    let db_arg = dir.path().join("e.db").to_str().unwrap().to_string();
    let o = evovis(&[
        "run",
        spec.to_str().unwrap(),
        "--db",
        &db_arg,
        "--store",
        dir.path().join("store").to_str().unwrap(),
        "--report",
        dir.path().join("r").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let db = Database::open_read_only(&db_arg).unwrap();
    assert_eq!(
        strings(&db, "SELECT name FROM actions ORDER BY step"),
        ["push", "lean_left", "push"]
    );
    assert_eq!(count(&db, "SELECT COUNT(*) FROM frames"), 8 + 3 * 2 + 2 * 2);
    let finals = db.query("SELECT final_mcc FROM job_results").unwrap();
    let db::Value::Real(mcc) = finals.rows[0][0] else {
        panic!("{:?}", finals.rows)
    };
    println!("validation MCC from {labels} labels: {mcc:.3}");
    (dir, spec, db_arg, db, mcc)
}

#[test]
fn a_robot_learns_from_motion_without_what_it_takes_for_its_own_body() {
    // No oracle and no robot label: the masks are what moved when the arm pushed the mug,
    // minus the pixels the robot's self-model (filmed through every action, the replay of a
    // resumed job included) takes for its own body.
    let (_dir, _spec, _db_arg, db, mcc) = learn_from_own_labels("self_motion", "");
    assert!(mcc > 0.6, "validation MCC {mcc} from self-motion labels");
    // Every training frame keeps the self-model's own body; the validation views, taken by
    // a session of their own, do not.
    assert_eq!(
        count(
            &db,
            "SELECT COUNT(*) FROM frames WHERE step >= 0 AND own_body IS NULL"
        ),
        0
    );
    assert_eq!(
        count(
            &db,
            "SELECT COUNT(*) FROM frames WHERE step < 0 AND own_body IS NOT NULL"
        ),
        0
    );
}

#[test]
fn a_robot_learns_from_the_motion_its_pushes_make() {
    // No oracle at all in training: the masks are what moved when the arm pushed the mug.
    let (_dir, spec, db_arg, _db, mcc) = learn_from_own_labels("motion", "");
    let db_arg = db_arg.as_str();
    assert!(mcc > 0.6, "validation MCC {mcc} from motion labels");
    // Motion labels need an arm action and a robot: refused by name otherwise.
    std::fs::write(
        &spec,
        "name = \"m\"\nscene = \"three_objects\"\nlabels = \"motion\"\n",
    )
    .unwrap();
    let o = evovis(&["submit", spec.to_str().unwrap(), "--db", db_arg]);
    assert!(
        !o.status.success()
            && text(&o).contains("motion labels need an arm action")
            && text(&o).contains("take_observe"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_robot_learns_the_object_it_discovers_nearest_a_point() {
    // No oracle, no object list, no known position in training: the masks are the segment
    // discovery finds, after each push, nearest where the scene file says the mug stands.
    let near = "target_near = [-0.05, 0.02]\n";
    let (_dir, spec, db_arg, db, mcc) = learn_from_own_labels("discovered", near);
    let db_arg = db_arg.as_str();
    // Every frame keeps its depth: what a resumed job's discovered labels are made from.
    assert_eq!(
        count(&db, "SELECT COUNT(*) FROM frames WHERE depth IS NULL"),
        0
    );
    assert!(mcc > 0.6, "validation MCC {mcc} from discovered labels");
    // Discovered labels need the point: refused by field otherwise, and nothing queued.
    let written = std::fs::read_to_string(&spec).unwrap();
    std::fs::write(&spec, written.replace(near, "")).unwrap();
    let o = evovis(&["submit", spec.to_str().unwrap(), "--db", db_arg]);
    assert!(
        !o.status.success()
            && text(&o).contains("discovered.toml: field `target_near`")
            && text(&o).contains("target_near = [x, y]"),
        "{}",
        text(&o)
    );
    assert_eq!(count(&db, "SELECT COUNT(*) FROM jobs"), 1);
}

#[test]
fn a_worker_whose_clock_is_off_the_database_s_says_so_at_start() {
    // On PostgreSQL, whose server keeps the clock leases are on (a SQLite file's clock is the
    // worker's own); this machine's clock moved 20 minutes ahead by libfaketime.
    let Some(base) = db::testing::postgres_base("the worker's clock check") else {
        return;
    };
    let scratch = db::testing::ScratchPostgres::new(
        &base,
        &format!("evovis_clock_check_{}", std::process::id()),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let worker = |faked: Option<&str>| {
        let mut command = match faked {
            Some(offset) => {
                let mut c = Command::new("faketime");
                c.args(["-f", offset, env!("CARGO_BIN_EXE_evovis")]);
                c
            }
            None => Command::new(env!("CARGO_BIN_EXE_evovis")),
        };
        let o = command
            .args(["worker", "--until-idle", "--db", &scratch.url])
            .args(["--store", store.to_str().unwrap()])
            .output()
            .expect("faketime runs (./setup installs it)");
        assert!(o.status.success(), "{}", text(&o));
        text(&o)
    };
    let skewed = worker(Some("+20m"));
    assert!(
        skewed.contains("clock is +1200 s off the database's") && skewed.contains("NTP"),
        "{skewed}"
    );
    let right = worker(None);
    assert!(!right.contains("off the database's"), "{right}");
}

/// The processes `parent` started (from /proc).
fn children_of(parent: u32) -> Vec<i32> {
    std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

#[test]
fn evovis_run_prints_what_it_has_when_its_workers_are_killed() {
    let dir = tempfile::tempdir().unwrap();
    small_scene(dir.path(), 80, 60);
    let spec = write_spec(
        dir.path(),
        "killed",
        "budget = 2\nstrategy = \"round_robin\"\nactions = [\"lean_left\"]\n\
         [evolution]\nbaseline_generations = 400\ngenerations_per_action = 400\n",
    );
    let url = format!("sqlite://{}", dir.path().join("killed.db").display());
    let run = Command::new(env!("CARGO_BIN_EXE_evovis"))
        .args(["run", spec.to_str().unwrap(), "--sweep", "seed=1,2"])
        .args(["--concurrency", "2", "--lease-secs", "2", "--db", &url])
        .args(["--store", dir.path().join("store").to_str().unwrap()])
        .args(["--report", dir.path().join("report").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once both workers have started and a job runs, both are killed (SIGKILL: no clean-up).
    let started = Instant::now();
    let workers = loop {
        let workers = children_of(run.id());
        let running = Database::open_read_only(&url)
            .ok()
            .and_then(|db| db.jobs().ok())
            .is_some_and(|jobs| jobs.iter().any(|j| j.state == db::JobState::Running));
        if workers.len() == 2 && running {
            break workers;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no job started"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    for pid in workers {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid),
            nix::sys::signal::Signal::SIGKILL,
        );
    }
    let o = run.wait_with_output().unwrap();
    let printed = text(&o);
    assert!(!o.status.success(), "{printed}");
    assert!(printed.contains("2 of 2 workers failed"), "{printed}");
    assert!(printed.contains("not finished: job "), "{printed}");
    // The report of what there is: the jobs' states.
    assert!(
        printed.contains("experiment 1 `killed`: 2 jobs ("),
        "{printed}"
    );
    assert!(printed.contains("running"), "{printed}");
}
