//! The loop's own logic, on a painted world ([`common::painted`]) instead of MuJoCo: what it
//! stores, that a seed gives the same results whatever the thread count and however often the
//! job is stopped and resumed, that the control only looks, that no choice reads the validation
//! views, and that the robot never performs what it foresees cannot work. Each job runs in well
//! under a second; the end-to-end tests on MuJoCo are in `in_process.rs` and
//! `honest_learner.rs`.

mod common;

use common::jobs::{permuted, Said};
use common::painted::{PaintedWorlds, REACH};
use db::{Database, FrameRecord};
use orchestrator::interaction::{self, Progress, Reporter};
use orchestrator::queue;
use orchestrator::store::Store;
use orchestrator::worker::{self, WorkSummary, WorkerReporter, WorkerSettings};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A block red only on its front among colourful distractors (as `sided_block`), small.
const SCENE: &str = r#"
name = "painted_block"
target = "block"

[view]
width = 64
height = 48

[[object]]
name = "block"
shape = "box"
size = [0.03, 0.03, 0.03]
position = [-0.05, 0.0]
faces = [
  [0.1, 0.65, 0.75, 1.0],
  [0.1, 0.65, 0.75, 1.0],
  [0.1, 0.65, 0.75, 1.0],
  [0.85, 0.12, 0.1, 1.0],
  [0.85, 0.12, 0.1, 1.0],
  [0.1, 0.65, 0.75, 1.0],
]

[[object]]
name = "ball"
shape = "sphere"
size = [0.025]
rgba = [0.9, 0.75, 0.1, 1.0]
position = [-0.15, 0.1]

[robot]
model = "panda"
mount = [-0.6, 0.0, 0.0]
"#;

/// Few generations: the painted jobs test the loop, not the evolver.
const QUICK: &str = "[evolution]\nbaseline_generations = 20\ngenerations_per_action = 8\n";

/// A spec named `name` on the painted block, with `body` after its name and scene.
fn spec(dir: &Path, name: &str, body: &str) -> PathBuf {
    spec_evolving(dir, name, body, "")
}

/// [`spec`] with `evolution` added to its `[evolution]` table.
fn spec_evolving(dir: &Path, name: &str, body: &str, evolution: &str) -> PathBuf {
    std::fs::write(dir.join("painted_block.toml"), SCENE).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("name = \"{name}\"\nscene = \"painted_block.toml\"\n{body}\n{QUICK}{evolution}\n"),
    )
    .unwrap();
    path
}

/// Works the queue until idle, every job in the painted world.
fn work_painted(
    db: &Database,
    settings: &WorkerSettings,
    said: &dyn WorkerReporter,
) -> WorkSummary {
    let store = Store::open("memory://").unwrap();
    worker::work_with(db, &store, settings, said, &|cx| {
        interaction::run_in(cx, &PaintedWorlds)
    })
    .unwrap()
}

/// Every row of a job's results, each number by its bits.
fn results(db: &Database, job: i64) -> String {
    let mut text = String::new();
    for sql in [
        "SELECT step, name, parameters, succeeded, detail, target_moved, frames FROM actions \
         WHERE job_id = {job} ORDER BY step",
        "SELECT step, target, genome_hash FROM detectors WHERE job_id = {job} ORDER BY step, target",
        "SELECT step, target, eval_set, name, value FROM metrics WHERE job_id = {job} \
         ORDER BY step, target, eval_set, name",
    ] {
        for row in db.query(&sql.replace("{job}", &job.to_string())).unwrap().rows {
            for v in row {
                match v {
                    db::Value::Real(x) => text.push_str(&format!("{:016x} ", x.to_bits())),
                    v => text.push_str(&format!("{v} ")),
                }
            }
            text.push('\n');
        }
    }
    text
}

/// Submits `body` as a spec and runs its jobs in the painted world; returns the database and
/// the jobs.
fn run(dir: &Path, name: &str, body: &str) -> (Database, Vec<i64>) {
    run_evolving(dir, name, body, "")
}

/// [`run`] with `evolution` added to the spec's `[evolution]` table.
fn run_evolving(dir: &Path, name: &str, body: &str, evolution: &str) -> (Database, Vec<i64>) {
    let db = Database::open(dir.join(format!("{name}.db")).to_str().unwrap()).unwrap();
    let jobs = queue::submit(&db, &spec_evolving(dir, name, body, evolution), &[])
        .unwrap()
        .jobs;
    let said = Said::default();
    let summary = work_painted(&db, &WorkerSettings::new("painted"), &said);
    assert_eq!(summary.succeeded, jobs.len(), "{}", said.text());
    (db, jobs)
}

#[test]
fn a_job_stores_every_step_and_its_seed_gives_the_same_results_whatever_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let body =
        "budget = 4\nseed = 3\nstrategy = \"round_robin\"\nactions = [\"push\", \"lean_left\"]";
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (db, jobs) = one.install(|| run(dir.path(), "one_thread", body));
    let job = jobs[0];
    let actions = db.actions(job).unwrap();
    let names: Vec<&str> = actions.iter().map(|a| a.name.as_str()).collect();
    // The baseline looks; round_robin takes the actions in turn.
    assert_eq!(names, ["static", "push", "lean_left", "push", "lean_left"]);
    assert!(actions.iter().all(|a| a.succeeded && a.recording.is_some()));
    // A push moves the target and films it before and after (two eyes each).
    assert!(actions[1].target_moved > 0.03, "{:?}", actions[1]);
    assert_eq!(actions[1].frames, 2);
    let frames = db.frames(job).unwrap();
    assert_eq!(
        frames
            .iter()
            .filter(|f| f.step == db::FrameStep::Step(1))
            .count(),
        4
    );
    assert_eq!(
        frames
            .iter()
            .filter(|f| f.step == db::FrameStep::Validation)
            .count(),
        16,
        "the validation views"
    );
    let curve: Vec<f64> = db
        .validation_curves(db.job(job).unwrap().experiment_id)
        .unwrap()
        .into_iter()
        .map(|p| p.mcc)
        .collect();
    println!("painted round_robin: validation MCC per step {curve:?}");
    assert_eq!(curve.len(), 5);
    // The static view shows the block's red front only, the validation views its sides too: a
    // push turns it, and what the detector learns from the side it shows carries over.
    assert!(curve[4] > curve[0] + 0.3, "{curve:?}");
    // Two threads, the same seed: the same actions, detectors and metrics, bit for bit.
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let (again, jobs) = two.install(|| run(dir.path(), "two_threads", body));
    assert_eq!(results(&db, job), results(&again, jobs[0]));
}

/// Asks its worker to stop after every step, like a SIGTERM at each step's end.
struct StopAfterEachStep(Arc<AtomicBool>, Said);

impl Reporter for StopAfterEachStep {
    fn line(&self, text: String) {
        self.1.line(text);
    }
    fn step_done(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
}
impl WorkerReporter for StopAfterEachStep {}

#[test]
fn a_job_stopped_after_every_step_and_resumed_ends_as_the_job_run_straight_through() {
    let dir = tempfile::tempdir().unwrap();
    let body = "budget = 4\nseed = 8\nstrategy = \"linucb\"\nactions = [\"push\", \"lean_left\", \"lean_right\"]";
    let (straight, jobs) = run(dir.path(), "straight", body);
    let db = Database::open(dir.path().join("stopped.db").to_str().unwrap()).unwrap();
    let job = queue::submit(&db, &spec(dir.path(), "stopped", body), &[])
        .unwrap()
        .jobs[0];
    let settings = WorkerSettings::new("painted");
    let said = StopAfterEachStep(Arc::clone(&settings.stop), Said::default());
    let mut attempts = 0;
    loop {
        settings.stop.store(false, Ordering::SeqCst);
        let summary = work_painted(&db, &settings, &said);
        attempts += 1;
        if summary.succeeded == 1 {
            break;
        }
        assert_eq!(summary.released, 1, "{}", said.1.text());
        assert!(attempts < 10, "{}", said.1.text());
    }
    // Handed back after each of the five steps but the last, resumed by replaying its actions.
    assert_eq!(attempts, 5, "{}", said.1.text());
    assert!(said.1.text().contains("replaying"), "{}", said.1.text());
    assert_eq!(results(&db, job), results(&straight, jobs[0]));
}

#[test]
fn the_control_only_looks_and_keeps_its_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let (db, jobs) = run(
        dir.path(),
        "control",
        "budget = 3\nseed = 2\nstrategy = \"static_only\"\nactions = [\"push\", \"lean_left\"]",
    );
    let actions = db.actions(jobs[0]).unwrap();
    assert!(actions.iter().all(|a| a.name == "static"), "{actions:?}");
    // The same view again is nothing new: no generation after the baseline's, one genome.
    let progress = Progress::of(&db.job(jobs[0]).unwrap()).unwrap().unwrap();
    assert_eq!(progress.generations["block"], 20, "{progress:?}");
    let hashes = db
        .query(&format!(
            "SELECT DISTINCT genome_hash FROM detectors WHERE job_id = {}",
            jobs[0]
        ))
        .unwrap();
    assert_eq!(hashes.rows.len(), 1, "{:?}", hashes.rows);
}

#[test]
fn reposed_copies_of_the_held_out_frames_join_the_judging_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let body =
        "budget = 2\nseed = 4\nstrategy = \"round_robin\"\nactions = [\"push\", \"lean_left\"]";
    let (plain_db, plain) = run(dir.path(), "plain", body);
    let (varied_db, varied) = run_evolving(dir.path(), "varied", body, "holdout_variation = 2");
    let metric = |db: &Database, job: i64, step: i64, set: &str| -> Vec<String> {
        let sql = format!(
            "SELECT name, value FROM metrics WHERE job_id = {job} AND step = {step} \
             AND eval_set = '{set}' ORDER BY target, name"
        );
        let rows = db.query(&sql).unwrap().rows;
        rows.iter().map(|r| format!("{} {}", r[0], r[1])).collect()
    };
    let (p, v) = ((&plain_db, plain[0]), (&varied_db, varied[0]));
    // The baseline has nothing held out: it is the same detector, scored the same.
    assert_eq!(metric(p.0, p.1, 0, "train"), metric(v.0, v.1, 0, "train"));
    assert_eq!(
        metric(p.0, p.1, 0, "validation"),
        metric(v.0, v.1, 0, "validation")
    );
    // After the first action the held-out frame is judged with its copies: other scores.
    let (held_plain, held_varied) = (
        metric(p.0, p.1, 1, "holdout"),
        metric(v.0, v.1, 1, "holdout"),
    );
    assert!(!held_plain.is_empty() && held_plain.len() == held_varied.len());
    assert_ne!(held_plain, held_varied);
    // Copies are not frames: the robot stored the same frames.
    assert_eq!(
        p.0.frames(p.1).unwrap().len(),
        v.0.frames(v.1).unwrap().len()
    );
}

#[test]
fn no_choice_of_any_strategy_reads_the_validation_views() {
    let dir = tempfile::tempdir().unwrap();
    for strategy in ["greedy", "ucb", "linucb", "uncertainty", "random"] {
        let body = format!(
            "budget = 3\nseed = 4\nstrategy = \"{strategy}\"\nactions = [\"push\", \"lean_left\", \"lean_right\"]"
        );
        let (db, jobs) = run(dir.path(), strategy, &body);
        let first = jobs[0];
        // The same job again, its validation views stored before it starts with every mask
        // moved to another view.
        let second = queue::submit(&db, &spec(dir.path(), strategy, &body), &[])
            .unwrap()
            .jobs[0];
        let lease = db.claim("painted", 30.0).unwrap().expect("the second job");
        assert_eq!(lease.job.id, second);
        let views: Vec<FrameRecord> = db
            .frames(first)
            .unwrap()
            .into_iter()
            .filter(|f| f.step == db::FrameStep::Validation)
            .collect();
        db.record_frames(&lease, &permuted(views)).unwrap();
        db.release(&lease).unwrap();
        let said = Said::default();
        assert_eq!(
            work_painted(&db, &WorkerSettings::new("painted"), &said).succeeded,
            1
        );
        let taken = |job: i64| -> Vec<String> {
            db.actions(job)
                .unwrap()
                .into_iter()
                .map(|a| a.parameters)
                .collect()
        };
        assert_eq!(
            taken(first),
            taken(second),
            "{strategy}: the actions chosen"
        );
        let progress = |job: i64| Progress::of(&db.job(job).unwrap()).unwrap().unwrap();
        let (a, b) = (progress(first), progress(second));
        assert_eq!(a.history, b.history, "{strategy}: the rewards");
        assert_eq!(a.best, b.best, "{strategy}: the detectors");
        // The permutation was real: the same detectors score differently on the moved masks.
        assert_ne!(a.validation_mcc, b.validation_mcc, "{strategy}");
    }
}

#[test]
fn the_robot_never_performs_what_it_foresees_cannot_work_and_brings_a_strayed_target_back() {
    let dir = tempfile::tempdir().unwrap();
    // Pushes towards the robot carry the block out of reach after two; with nothing else to
    // do, the robot pushes it back towards where it began.
    let (db, jobs) = run(
        dir.path(),
        "strays",
        "budget = 6\nseed = 1\nstrategy = \"round_robin\"\nactions = [\"push\"]",
    );
    let actions = db.actions(jobs[0]).unwrap();
    let names: Vec<&str> = actions.iter().map(|a| a.name.as_str()).collect();
    println!("painted pushes: {names:?}");
    assert!(actions.iter().all(|a| a.succeeded), "{actions:?}");
    let back = experiments::data::repertoire::BRING_BACK;
    let first_back = names.iter().position(|n| *n == back).expect("a move back");
    // Before it, the pushes carried the target beyond the arm's reach.
    assert!(
        names[1..first_back].iter().all(|n| *n == "push"),
        "{names:?}"
    );
    let frames = db.frames(jobs[0]).unwrap();
    let info = |name: &str| -> experiments::data::collect::FrameInfo {
        let f = frames.iter().find(|f| f.name == name).unwrap();
        serde_json::from_str(&f.info).unwrap()
    };
    let at = info(&format!("{:03}_push_left_eye.png", first_back - 1))
        .object_position("block")
        .unwrap();
    assert!(at.x.hypot(at.y) > REACH, "the block at {at:?}");
    // Every push performed started within reach: none failed, and none was tried from out there.
    let pushed_from: Vec<f64> = (1..first_back)
        .map(|s| {
            let p = info(&format!("{s:03}_push_before_left_eye.png"))
                .object_position("block")
                .unwrap();
            p.x.hypot(p.y)
        })
        .collect();
    assert!(pushed_from.iter().all(|d| *d <= REACH), "{pushed_from:?}");
}
