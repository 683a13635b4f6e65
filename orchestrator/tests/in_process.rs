//! The product called in process, as a service or a notebook would: specs, strategies, the
//! loop and the worker, with no `evovis` process and no parsing of what it prints.

mod common;

use common::jobs::{write_spec, Said, QUICK};
use db::testing::test_databases;
use db::{Database, JobState};
use orchestrator::interaction::{self, JobContext, JobError, Progress};
use orchestrator::queue;
use orchestrator::report::Report;
use orchestrator::spec::{self, JobSpec};
use orchestrator::store::Store;
use orchestrator::strategy::Strategy;
use orchestrator::worker::{self, WorkerSettings};
use std::path::Path;

#[test]
fn specs_expand_their_sweeps_into_checked_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(
        dir.path(),
        "sweep",
        "strategy = \"greedy\"\n[sweep]\nseed = [1, 2]\n",
    );
    let (experiment, text, jobs) = spec::load(&path, &["strategy=random,ucb".to_string()]).unwrap();
    assert_eq!(experiment.name, "sweep");
    assert!(text.contains("[sweep]"));
    let combos: Vec<(Strategy, u64)> = jobs.iter().map(|j| (j.strategy, j.seed)).collect();
    assert_eq!(
        combos,
        [
            (Strategy::Random, 1),
            (Strategy::Random, 2),
            (Strategy::Ucb, 1),
            (Strategy::Ucb, 2)
        ]
    );
    // A job's stored form reads back as it was, and names the strategy as the spec does.
    let stored = jobs[2].to_stored();
    assert!(stored.contains("\"strategy\":\"ucb\""), "{stored}");
    let back = JobSpec::from_stored(&stored).unwrap();
    assert_eq!(
        (back.strategy, back.seed, back.budget),
        (Strategy::Ucb, 1, 4)
    );
    assert!(
        back.scene_toml.contains("width = 80"),
        "the scene is inlined"
    );

    // Bad values are refused with what was given and what would do.
    let err = spec::load(&path, &["strategy=bandit".to_string()]).unwrap_err();
    let err = format!("{err:#}");
    assert!(
        err.contains("bandit") && err.contains("round_robin"),
        "{err}"
    );
    let err = format!(
        "{:#}",
        spec::load(&path, &["labels=crayon".to_string()]).unwrap_err()
    );
    assert!(err.contains("crayon") && err.contains("motion"), "{err}");

    // A retraining's patience reaches the evolver after an action, not at the baseline; none
    // at all is refused at submit, by name.
    let patient = write_spec(dir.path(), "patient", "[evolution]\npatience = 20\n");
    let (_, _, jobs) = spec::load(&patient, &[]).unwrap();
    let e = &jobs[0].evolution;
    assert_eq!(e.retraining_settings(50).patience, Some(20));
    assert_eq!(e.settings(50).patience, None);
    let never = write_spec(dir.path(), "never", "[evolution]\npatience = 0\n");
    let err = format!("{:#}", spec::load(&never, &[]).unwrap_err());
    assert!(err.contains("never") && err.contains("patience"), "{err}");
}

#[test]
fn a_scenes_own_mjcf_and_its_includes_are_inlined_at_submit_so_a_worker_needs_no_file_of_the_submitters(
) {
    let dir = tempfile::tempdir().unwrap();
    let one = experiments::sim::SceneSpec::from_toml(
        experiments::sim::scene::preset("one_object").unwrap(),
        "one_object",
    )
    .unwrap();
    let xml = one.to_mjcf(3);
    // Its assets in a file it includes.
    let (start, end) = (
        xml.find("  <asset>").unwrap(),
        xml.find("</asset>\n").unwrap() + "</asset>\n".len(),
    );
    std::fs::write(
        dir.path().join("assets.xml"),
        format!("<mujoco>{}</mujoco>", &xml[start..end]),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("mine.xml"),
        format!(
            "{}<include file=\"assets.xml\"/>{}",
            &xml[..start],
            &xml[end..]
        ),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("mine.toml"),
        "name = \"mine\"\ntarget = \"mug\"\nmjcf = \"mine.xml\"\n[[object]]\nname = \"mug\"\n\
         shape = \"cylinder\"\nsize = [0.03, 0.045]\nrgba = [0.15, 0.25, 0.85, 1.0]\n\
         position = [0.0, 0.0]\n",
    )
    .unwrap();
    let path = dir.path().join("own.toml");
    std::fs::write(&path, "name = \"own\"\nscene = \"mine.toml\"\nbudget = 1\n").unwrap();
    let (_, _, jobs) = spec::load(&path, &[]).unwrap();
    let stored = serde_json::to_string(&jobs[0]).unwrap();
    // The submitter's files are gone; the worker (another machine) reads the job alone.
    std::fs::remove_file(dir.path().join("mine.xml")).unwrap();
    std::fs::remove_file(dir.path().join("assets.xml")).unwrap();
    std::fs::remove_file(dir.path().join("mine.toml")).unwrap();
    let job = JobSpec::from_stored(&stored).unwrap();
    let scene = job.scene().unwrap();
    assert_eq!(scene.mjcf_text.as_deref(), Some(xml.as_str()));
    assert_eq!(scene.to_mjcf(99), xml);
}

#[test]
fn the_loop_runs_in_process_and_learns_what_it_did_not_train_on() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(
        dir.path(),
        "loop",
        &format!("budget = 3\nseed = 4\nstrategy = \"round_robin\"\n{QUICK}"),
    );
    for url in test_databases(dir.path(), "in_process_loop") {
        let db = Database::open(&url).unwrap();
        let submitted = queue::submit(&db, &path, &[]).unwrap();
        assert_eq!(submitted.jobs.len(), 1);
        let said = Said::default();
        let settings = WorkerSettings::new("test");
        let store = Store::open(dir.path().join("store").to_str().unwrap()).unwrap();
        let summary = worker::work(&db, &store, &settings, &said).unwrap();
        assert_eq!(summary.succeeded, 1, "{}", said.text());
        // Every step's recording is in the store, with the hash and size the database records.
        let named = db.named_artifacts().unwrap();
        let job_named: Vec<_> = named
            .iter()
            .filter(|n| n.job_id == submitted.jobs[0])
            .collect();
        assert_eq!(job_named.len(), 4, "{named:?}");
        for n in job_named {
            let artifact = db::Artifact {
                key: n.key.clone(),
                sha256: n.sha256.clone().expect("an artifacts row"),
                bytes: n.bytes.expect("an artifacts row"),
                media_type: String::new(),
            };
            let bytes = store.get(&artifact).unwrap();
            assert_eq!(bytes.len() as i64, artifact.bytes);
            assert!(bytes.starts_with(b"\x89MCAP"), "{}", n.key);
        }
        let job = db.job(submitted.jobs[0]).unwrap();
        assert_eq!(job.state, JobState::Succeeded, "{:?}", job.error);
        let progress = Progress::of(&job).unwrap().expect("a resume point");
        assert_eq!(progress.step, 3);
        let actions: Vec<String> = progress.history.iter().map(|(a, _)| a.clone()).collect();
        assert_eq!(actions, ["static", "lean_left", "lean_right"]);
        // Validation views are other lighting and viewpoints, never trained on.
        let mcc = progress.validation_mcc["mug"];
        println!("{url}: validation MCC after 3 actions {mcc:.3}");
        assert!(mcc > 0.6, "validation MCC {mcc}");
        let counts: Vec<(String, i64)> = db.row_counts(job.id).unwrap();
        let get = |t: &str| counts.iter().find(|(n, _)| n == t).unwrap().1;
        // Five scores on the training frames and on the validation views at every step, and
        // on the robot's held-out frames after the baseline.
        assert_eq!(
            (get("actions"), get("metrics"), get("detectors")),
            (4, 4 * 10 + 3 * 5, 4)
        );

        let report = Report::of(&db, "loop").unwrap();
        assert_eq!(report.jobs, 1);
        assert_eq!(report.actions.len(), 3);
        assert!(report.actions.iter().all(|a| a.taken == 1));
        let row = &report.strategies[0];
        assert_eq!((row.strategy.as_str(), row.after.len()), ("round_robin", 4));
        assert!(report.text().contains("lean_left"));
        report.write_charts(&dir.path().join("report")).unwrap();
        assert!(dir.path().join("report/validation_mcc.png").is_file());

        // Every step's profile is kept, and the phases lie within the attempt's wall time.
        let phases = db.phases(job.id).unwrap();
        let steps: std::collections::BTreeSet<i64> = phases.iter().map(|p| p.step).collect();
        assert_eq!(steps, (0..=3).collect(), "{phases:?}");
        for (step, phase) in [(0, "setup"), (0, "evolve"), (1, "act"), (3, "write")] {
            assert!(
                phases.iter().any(|p| p.step == step && p.phase == phase),
                "step {step} has no `{phase}`: {phases:?}"
            );
        }
        let timed: f64 = phases.iter().map(|p| p.secs).sum();
        let attempt = match &db
            .query(&format!(
                "SELECT ended_at - started_at FROM attempts WHERE job_id = {}",
                job.id
            ))
            .unwrap()
            .rows[..]
        {
            [row] => match row[0] {
                db::Value::Real(secs) => secs,
                ref v => panic!("an attempt's time {v:?}"),
            },
            rows => panic!("one attempt, not {rows:?}"),
        };
        // The phases are laps of one clock (its unit test checks they cover their span once):
        // within the attempt, whatever the load; what is left is the claim and the last writes.
        println!("{url}: the phases account for {timed:.2} s of the attempt's {attempt:.2} s");
        assert!(
            timed > 0.0 && timed <= attempt,
            "phases {timed:.3} s, the attempt {attempt:.3} s"
        );
        let shares = report.text();
        assert!(
            shares.contains("where the jobs' time went: setup"),
            "{shares}"
        );
    }
}

#[test]
fn a_job_cancelled_mid_motion_stops_there_and_keeps_nothing_of_the_step() {
    let dir = tempfile::tempdir().unwrap();
    // An arm motion that would take hours of wall time: a hundred slow legs back and forth
    // through the target, low enough that the robot does not foresee the hand passing over it.
    let legs: Vec<String> = (0..100)
        .map(|i| {
            let x = if i % 2 == 0 { -0.05 } else { 0.09 };
            format!("  {{ position = [{x}, 0.0, 0.05], radius = -1.0, gripper = 0.0 }},")
        })
        .collect();
    std::fs::write(
        dir.path().join("slow.toml"),
        format!(
            "[[action]]\nname = \"static\"\nkind = \"look\"\n\n[[action]]\nname = \"crawl\"\n\
             kind = \"arm\"\ntoward = [-0.3, 0.0]\nspeed = 0.001\nmoved_at_least = 0.0\n\
             waypoint = [\n{}\n]\n",
            legs.join("\n")
        ),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("arm_scene.toml"),
        format!(
            "{}\n[view]\nwidth = 80\nheight = 60\n",
            experiments::sim::scene::preset("three_objects_with_arm").unwrap()
        ),
    )
    .unwrap();
    let path = dir.path().join("cancel.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"cancel\"\nscene = \"arm_scene.toml\"\nrepertoire = \"slow.toml\"\n\
             actions = [\"crawl\"]\nstrategy = \"round_robin\"\nbudget = 1\nseed = 2\n{QUICK}"
        ),
    )
    .unwrap();
    for url in test_databases(dir.path(), "in_process_cancel") {
        let db = Database::open(&url).unwrap();
        let job = queue::submit(&db, &path, &[]).unwrap().jobs[0];
        let (done, finished) = std::sync::mpsc::channel();
        let (worker_url, store_dir) = (url.clone(), dir.path().join("store"));
        std::thread::spawn(move || {
            let db = Database::open(&worker_url).unwrap();
            let store = Store::open(store_dir.to_str().unwrap()).unwrap();
            let said = Said::default();
            let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said);
            let _ = done.send((summary.map_err(|e| format!("{e:#}")), said.text()));
        });
        // Step 0 (the look) is stored, its profile last: the worker is now in the crawl.
        let waited = std::time::Instant::now();
        while db.phases(job).unwrap().is_empty() {
            assert!(
                waited.elapsed() < std::time::Duration::from_secs(600),
                "{url}: step 0 was never stored"
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
        let cancelled = std::time::Instant::now();
        assert_eq!(db.cancel(job).unwrap(), JobState::Running);
        // Far sooner than the motion's end: it stopped between physics steps.
        let (summary, said) = finished
            .recv_timeout(std::time::Duration::from_secs(120))
            .unwrap_or_else(|_| panic!("{url}: the worker went on for 120 s after the cancel"));
        println!(
            "{url}: the worker stopped {:.2} s after the cancel",
            cancelled.elapsed().as_secs_f64()
        );
        let summary = summary.unwrap();
        assert_eq!((summary.lost, summary.succeeded), (1, 0), "{said}");
        assert!(said.contains("lease lost"), "{said}");
        assert_eq!(db.job(job).unwrap().state, JobState::Cancelled);
        // The attempt is cancelled, and nothing of the crawl's step is stored.
        let attempts = db
            .query(&format!(
                "SELECT outcome FROM attempts WHERE job_id = {job}"
            ))
            .unwrap()
            .rows;
        assert_eq!(attempts, [[db::Value::Text("cancelled".into())]]);
        let steps = |table: &str| {
            db.query(&format!(
                "SELECT DISTINCT step FROM {table} WHERE job_id = {job} AND step >= 0"
            ))
            .unwrap()
            .rows
        };
        for table in ["actions", "metrics", "detectors", "phases"] {
            assert_eq!(steps(table), [[db::Value::Integer(0)]], "{url}: {table}");
        }
    }
}

#[test]
fn a_panicking_job_and_an_unreadable_spec_fail_and_the_worker_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(
        dir.path(),
        "three",
        &format!("budget = 1\nmax_attempts = 1\n[sweep]\nseed = [1, 2, 3]\n{QUICK}"),
    );
    for url in test_databases(dir.path(), "in_process_panic") {
        let db = Database::open(&url).unwrap();
        let submitted = queue::submit(&db, &path, &[]).unwrap();
        let [panics, corrupt, healthy] = submitted.jobs[..] else {
            panic!("three jobs: {:?}", submitted.jobs)
        };
        // A stored spec that no longer reads: `strategy` is not one of the strategies.
        let changed = db
            .execute_unchecked(&format!(
                "UPDATE jobs SET spec = REPLACE(spec, '\"round_robin\"', '\"telepathy\"') \
                 WHERE id = {corrupt}"
            ))
            .unwrap();
        assert_eq!(changed, 1);
        let said = Said::default();
        let settings = WorkerSettings {
            lease_secs: 2.0,
            poll_secs: 0.1,
            ..WorkerSettings::new("test")
        };
        let store = Store::open("memory://").unwrap();
        // The first job panics part-way (after its heartbeat has started); the rest run as
        // usual.
        let run = |cx: &JobContext| -> Result<(), JobError> {
            if cx.lease.job.id == panics {
                std::thread::sleep(std::time::Duration::from_millis(900));
                panic!("a bug in job {}", cx.lease.job.id);
            }
            interaction::run(cx)
        };
        let summary = worker::work_with(&db, &store, &settings, &said, &run).unwrap();
        assert_eq!(
            (summary.succeeded, summary.failed),
            (1, 2),
            "{}",
            said.text()
        );

        let job = db.job(panics).unwrap();
        assert_eq!(job.state, JobState::Failed);
        let error = job.error.unwrap();
        assert!(
            error.contains("panicked") && error.contains("a bug in job"),
            "{error}"
        );
        assert!(job.lease_owner.is_none(), "the lease is released");

        let job = db.job(corrupt).unwrap();
        assert_eq!((job.state, job.attempts), (JobState::Failed, 1));
        let error = job.error.unwrap();
        assert!(
            error.contains("`strategy`") && error.contains("telepathy"),
            "{error}"
        );

        let job = db.job(healthy).unwrap();
        assert_eq!(job.state, JobState::Succeeded, "{:?}", job.error);
        assert!(queue::idle(&db).unwrap());
    }
}

#[test]
fn the_control_only_looks_and_the_report_pairs_strategies_by_seed() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(
        dir.path(),
        "paired",
        &format!(
            "budget = 2\nactions = [\"lean_left\", \"lean_right\"]\n\
             [sweep]\nstrategy = [\"static_only\", \"round_robin\", \"random\"]\nseed = [1, 2]\n{QUICK}"
        ),
    );
    let db = Database::open(dir.path().join("paired.db").to_str().unwrap()).unwrap();
    let submitted = queue::submit(&db, &path, &[]).unwrap();
    assert_eq!(submitted.jobs.len(), 6);
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 6, "{}", said.text());
    for id in &submitted.jobs {
        let job = db.job(*id).unwrap();
        let names: Vec<String> = db
            .actions(*id)
            .unwrap()
            .into_iter()
            .map(|a| a.name)
            .collect();
        if job.strategy == "static_only" {
            // The control looks again, although `static` is not among the spec's actions.
            assert_eq!(names, ["static", "static", "static"], "job {id}");
        } else {
            assert!(
                names[1..].iter().all(|n| n.starts_with("lean_")),
                "job {id}: {names:?}"
            );
        }
    }
    let report = Report::of(&db, "paired").unwrap();
    let row = |s: &str| report.comparisons.iter().find(|c| c.strategy == s).unwrap();
    assert!(row("static_only").vs_control.is_none());
    assert!(row("random").vs_random.is_none());
    // Two seeds, so two pairs; the paired mean is the mean of the two differences.
    let rr = row("round_robin")
        .vs_control
        .expect("paired with the control");
    assert_eq!(rr.n, 2);
    let final_of = |s: &str| row(s).final_mcc;
    assert!((rr.mean - (final_of("round_robin") - final_of("static_only"))).abs() < 1e-9);
    assert!(rr.lo <= rr.mean && rr.mean <= rr.hi);
    assert_eq!(row("round_robin").vs_random.unwrap().n, 2);
    let text = report.text();
    println!("{text}");
    assert!(
        text.contains("vs static_only") && text.contains("95% interval"),
        "{text}"
    );

    // The validation views of a seed are rendered once, by its first job, and the others copy
    // them: the same frames, and the same baseline (step 0 is every strategy's static look, so
    // its detector and scores are the same whichever job rendered the views it is scored on).
    let said = said.text();
    let jobs: Vec<db::Job> = submitted
        .jobs
        .iter()
        .map(|&id| db.job(id).unwrap())
        .collect();
    for seed in [1, 2] {
        let of_seed: Vec<&db::Job> = jobs.iter().filter(|j| j.seed == seed).collect();
        assert_eq!(of_seed.len(), 3);
        let views = |j: &db::Job| -> Vec<_> {
            db.step_frames(j.id, db::FrameStep::Validation)
                .unwrap()
                .into_iter()
                .map(|f| (f.name, f.image_png, f.labels_png, f.depth_png, f.info))
                .collect()
        };
        let baseline = |j: &db::Job| {
            let step0 = |sql: &str| {
                db.query(&format!("{sql} WHERE job_id = {} AND step = 0", j.id))
                    .unwrap()
                    .rows
            };
            (
                step0("SELECT genome_hash FROM detectors"),
                step0("SELECT eval_set, name, value FROM metrics"),
            )
        };
        let first = views(of_seed[0]);
        assert!(!first.is_empty());
        for other in &of_seed[1..] {
            assert!(
                said.contains(&format!(
                    "job {}: the validation views rendered by job {}",
                    other.id, of_seed[0].id
                )),
                "{said}"
            );
            assert_eq!(views(other), first, "job {}'s validation views", other.id);
            assert_eq!(
                baseline(other),
                baseline(of_seed[0]),
                "job {}'s baseline",
                other.id
            );
        }
    }
    assert!(
        !said.contains(&format!("job {}: the validation views", jobs[0].id)),
        "{said}"
    );
}

/// Two jobs of one seed started at the same time (`--concurrency 2` on a one-seed experiment)
/// render its validation views once: the later job waits for the earlier one's and copies them.
#[test]
fn two_jobs_of_a_seed_started_together_render_its_validation_views_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(
        dir.path(),
        "together",
        &format!(
            "budget = 1\nactions = [\"lean_left\"]\n\
             [sweep]\nstrategy = [\"static_only\", \"round_robin\"]\n{QUICK}"
        ),
    );
    let db = Database::open(dir.path().join("together.db").to_str().unwrap()).unwrap();
    let submitted = queue::submit(&db, &path, &[]).unwrap();
    let [first, second] = submitted.jobs[..] else {
        panic!("two jobs: {:?}", submitted.jobs)
    };
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    // Neither job starts before both are claimed, so the second starts while the first renders.
    let both_claimed = std::sync::Barrier::new(2);
    let run = |cx: &JobContext| {
        both_claimed.wait();
        interaction::run(cx)
    };
    let succeeded: usize = std::thread::scope(|s| {
        let workers: Vec<_> = ["a", "b"]
            .map(|name| {
                let (db, store, said, run) = (&db, &store, &said, &run);
                s.spawn(move || {
                    worker::work_with(db, store, &WorkerSettings::new(name), said, run)
                        .unwrap()
                        .succeeded
                })
            })
            .into_iter()
            .collect();
        workers.into_iter().map(|w| w.join().unwrap()).sum()
    });
    let text = said.text();
    assert_eq!(succeeded, 2, "{text}");
    assert!(
        text.contains(&format!(
            "job {second}: waiting for job {first}, which is rendering the same validation views"
        )),
        "{text}"
    );
    assert!(
        text.contains(&format!(
            "job {second}: the validation views rendered by job {first}"
        )),
        "{text}"
    );
    assert!(
        !text.contains(&format!("job {first}: the validation views")),
        "{text}"
    );
    let views = |job: i64| -> Vec<_> {
        db.step_frames(job, db::FrameStep::Validation)
            .unwrap()
            .into_iter()
            .map(|f| (f.name, f.image_png, f.labels_png, f.depth_png))
            .collect()
    };
    assert!(!views(first).is_empty());
    assert_eq!(views(second), views(first));
}

/// The preset built so that one view is not enough (`sided_block`: red only where the static
/// view looks), at 120×90 so that a job takes about a minute.
fn sided_scene(dir: &Path) {
    let text = format!(
        "{}\n[view]\nwidth = 120\nheight = 90\n",
        experiments::sim::scene::preset("sided_block").unwrap()
    );
    std::fs::write(dir.join("sided_scene.toml"), text).unwrap();
}

#[test]
fn acting_beats_looking_again_where_one_view_is_not_enough() {
    let dir = tempfile::tempdir().unwrap();
    sided_scene(dir.path());
    let path = dir.path().join("acting.toml");
    std::fs::write(
        &path,
        "name = \"acting\"\nscene = \"sided_scene.toml\"\nactions = [\"rotate\", \"push\"]\n\
         labels = \"oracle\"\nbudget = 3\n\
         [evolution]\nbaseline_generations = 200\ngenerations_per_action = 120\n\
         [sweep]\nstrategy = [\"static_only\", \"round_robin\"]\nseed = [1, 2, 3, 4, 5, 6]\n",
    )
    .unwrap();
    let db = Database::open(dir.path().join("acting.db").to_str().unwrap()).unwrap();
    let submitted = queue::submit(&db, &path, &[]).unwrap();
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 12, "{}", said.text());

    // The repeated rotation (step 3) is a new one: its recorded parameters differ from the
    // first's, and they read back as the action performed.
    for id in &submitted.jobs {
        if db.job(*id).unwrap().strategy != "round_robin" {
            continue;
        }
        let actions = db.actions(*id).unwrap();
        let names: Vec<&str> = actions.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["static", "rotate", "push", "rotate"], "job {id}");
        assert_ne!(actions[1].parameters, actions[3].parameters, "job {id}");
        let again: experiments::data::repertoire::Action =
            serde_json::from_str(&actions[3].parameters).unwrap();
        assert_eq!(again.name, "rotate");
    }

    // Validation views (the block elsewhere, turned any way, some lying down, other lights)
    // were never trained on: acting reaches a better detector of them than looking again, on
    // the mean of six seeds and in most of them. Six, not two: a retraining still sometimes
    // loses what the detector knew (one seed in six, at 2048 texels seed 1's round_robin ends
    // at 0.23; at 4096 seed 6's control does), and two seeds then decide nothing.
    let report = Report::of(&db, "acting").unwrap();
    println!("{}", report.text());
    let row = |s: &str| report.comparisons.iter().find(|c| c.strategy == s).unwrap();
    let gain = row("round_robin")
        .vs_control
        .expect("paired with the control");
    println!(
        "final validation MCC: static_only {:.3}, round_robin {:.3}; paired difference {:+.3} over {} seeds",
        row("static_only").final_mcc,
        row("round_robin").final_mcc,
        gain.mean,
        gain.n
    );
    assert_eq!(gain.n, 6);
    assert!(
        gain.mean > 0.05,
        "acting lifted final validation MCC by only {:+.3} over looking again",
        gain.mean
    );
    // Ahead on most seeds: strictly, seed by seed (the report's probability of improvement
    // counts a tie as half a win, and a tie here is acting keeping the baseline as the
    // control does).
    let mut by_seed = std::collections::BTreeMap::<String, [f64; 2]>::new();
    let finals = db
        .query("SELECT seed, strategy, final_mcc FROM job_results")
        .unwrap();
    for row in &finals.rows {
        let db::Value::Real(final_mcc) = row[2] else {
            panic!("final_mcc {} is not a real", row[2]);
        };
        let slot = usize::from(row[1].to_string() == "round_robin");
        by_seed.entry(row[0].to_string()).or_default()[slot] = final_mcc;
    }
    assert_eq!(by_seed.len(), 6);
    let ahead = by_seed
        .values()
        .filter(|[control, acting]| acting > control)
        .count();
    assert!(ahead >= 4, "acting was ahead on only {ahead} of 6 seeds");
}

#[test]
fn the_shipped_specs_load_and_the_acting_experiment_is_a_fair_comparison() {
    let specs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/specs");
    let mut names = Vec::new();
    let mut discovery = Vec::new();
    for entry in std::fs::read_dir(&specs).unwrap() {
        let path = entry.unwrap().path();
        match spec::load(&path, &[]) {
            Ok((experiment, _, jobs)) => {
                assert!(!jobs.is_empty(), "{}", path.display());
                names.push(experiment.name);
            }
            // A discovery spec (`evovis discover`) is not a loop experiment; it must read as one.
            Err(e) => {
                let text = std::fs::read_to_string(&path).unwrap();
                let name = path.display().to_string();
                match experiments::papers::trials::DiscoverySpec::from_toml(&text, &name) {
                    Ok(d) => discovery.push(d.name),
                    Err(_) => panic!("{name}: {e:#}"),
                }
            }
        }
    }
    assert!(names.iter().any(|n| n == "demo"), "{names:?}");
    assert!(discovery.iter().any(|n| n == "discovery"), "{discovery:?}");
    let (_, _, jobs) = spec::load(&specs.join("acting_matters.toml"), &[]).unwrap();
    let seeds: std::collections::BTreeSet<u64> = jobs.iter().map(|j| j.seed).collect();
    let strategies: std::collections::BTreeSet<Strategy> =
        jobs.iter().map(|j| j.strategy).collect();
    assert!(seeds.len() >= 10, "{seeds:?}");
    let every: std::collections::BTreeSet<Strategy> = <Strategy as strum::VariantArray>::VARIANTS
        .iter()
        .copied()
        .filter(|s| !s.is_ceiling())
        .collect();
    assert_eq!(
        strategies, every,
        "the control and every strategy (the ceiling has its own spec)"
    );
    for j in &jobs {
        assert!(
            j.budget >= 3 * j.actions.len(),
            "budget {} for {:?}",
            j.budget,
            j.actions
        );
        assert_eq!(j.labels, experiments::data::labels::LabelSource::Bbox);
    }
    // The experiment that shows whether choosing matters: the control, random, the ceiling and
    // every adaptive strategy, on the 30 seeds or more a paired difference needs.
    let (_, _, jobs) = spec::load(&specs.join("choosing_matters.toml"), &[]).unwrap();
    let seeds: std::collections::BTreeSet<u64> = jobs.iter().map(|j| j.seed).collect();
    let strategies: std::collections::BTreeSet<Strategy> =
        jobs.iter().map(|j| j.strategy).collect();
    assert!(seeds.len() >= 30, "{seeds:?}");
    let all: std::collections::BTreeSet<Strategy> = <Strategy as strum::VariantArray>::VARIANTS
        .iter()
        .copied()
        .filter(|s| *s != Strategy::RoundRobin)
        .collect();
    assert_eq!(
        strategies, all,
        "the control, random, the ceiling and the adaptive ones"
    );
    assert_eq!(
        jobs.len(),
        seeds.len() * strategies.len(),
        "every strategy on every seed"
    );
    // The demo pairs the control with an acting strategy on one seed.
    let (_, _, demo) = spec::load(&specs.join("demo.toml"), &[]).unwrap();
    let demo: Vec<(Strategy, u64)> = demo.iter().map(|j| (j.strategy, j.seed)).collect();
    assert_eq!(demo, [(Strategy::StaticOnly, 1), (Strategy::RoundRobin, 1)]);
}
