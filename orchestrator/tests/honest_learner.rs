//! The learner inside the loop, judged only by what the robot has: looking again at a scene
//! that did not move keeps the baseline's detector, and no choice of a job (its actions, its
//! detectors, its rewards) reads the validation views, which only score.

mod common;

use common::jobs::{permuted, write_spec, Said, QUICK};
use db::{Database, FrameRecord};
use orchestrator::interaction::Progress;
use orchestrator::queue;
use orchestrator::store::Store;
use orchestrator::worker::{self, WorkerSettings};

/// Validation MCC per step of a job (its one target).
fn validation_curve(db: &Database, job: i64) -> Vec<f64> {
    db.validation_curves(db.job(job).unwrap().experiment_id)
        .unwrap()
        .into_iter()
        .filter(|p| p.job_id == job)
        .map(|p| p.mcc)
        .collect()
}

#[test]
fn a_job_that_only_looks_again_keeps_its_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(
        dir.path(),
        "looks",
        &format!("budget = 4\nseed = 5\nstrategy = \"static_only\"\n{QUICK}"),
    );
    let db = Database::open(dir.path().join("looks.db").to_str().unwrap()).unwrap();
    let submitted = queue::submit(&db, &path, &[]).unwrap();
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 1, "{}", said.text());
    let job = submitted.jobs[0];
    let curve = validation_curve(&db, job);
    println!("validation MCC per step of a job that only looks again: {curve:?}");
    assert_eq!(curve.len(), 5);
    for (k, mcc) in curve.iter().enumerate() {
        assert!(
            (mcc - curve[0]).abs() <= 0.02,
            "step {k}: validation MCC {mcc:.3}, its baseline {:.3}",
            curve[0]
        );
    }
    // The same view again is nothing new: the baseline's genome stays, and no generation is
    // spent after the baseline.
    let progress = Progress::of(&db.job(job).unwrap()).unwrap().unwrap();
    assert_eq!(progress.generations["mug"], 40, "{progress:?}");
    assert!(progress.history.iter().all(|(_, reward)| *reward == 0.0));
    let hashes = db
        .query(&format!(
            "SELECT DISTINCT genome_hash FROM detectors WHERE job_id = {job}"
        ))
        .unwrap();
    assert_eq!(hashes.rows.len(), 1, "{:?}", hashes.rows);
}

#[test]
fn no_choice_of_a_job_reads_the_validation_views() {
    let dir = tempfile::tempdir().unwrap();
    // greedy and its rewards: the strategy that used to be rewarded by validation MCC.
    let path = write_spec(
        dir.path(),
        "honest",
        &format!(
            "budget = 4\nseed = 3\nstrategy = \"greedy\"\nactions = [\"lean_left\", \"lean_right\"]\n{QUICK}"
        ),
    );
    let db = Database::open(dir.path().join("honest.db").to_str().unwrap()).unwrap();
    let store = Store::open("memory://").unwrap();
    let settings = WorkerSettings::new("test");
    let said = Said::default();
    let first = queue::submit(&db, &path, &[]).unwrap().jobs[0];
    assert_eq!(
        worker::work(&db, &store, &settings, &said)
            .unwrap()
            .succeeded,
        1
    );
    // The same job again, its validation views stored before it starts with every mask moved
    // to another view.
    let second = queue::submit(&db, &path, &[]).unwrap().jobs[0];
    let lease = db.claim("test", 30.0).unwrap().expect("the second job");
    assert_eq!(lease.job.id, second);
    let views: Vec<FrameRecord> = db
        .frames(first)
        .unwrap()
        .into_iter()
        .filter(|f| f.step == db::FrameStep::Validation)
        .collect();
    assert!(views.len() >= 2, "{} validation views", views.len());
    db.record_frames(&lease, &permuted(views)).unwrap();
    db.release(&lease).unwrap();
    assert_eq!(
        worker::work(&db, &store, &settings, &said)
            .unwrap()
            .succeeded,
        1
    );

    let (a, b) = (db.actions(first).unwrap(), db.actions(second).unwrap());
    let taken = |r: &[db::ActionRecord]| -> Vec<(String, String)> {
        r.iter()
            .map(|a| (a.name.clone(), a.parameters.clone()))
            .collect()
    };
    assert_eq!(taken(&a), taken(&b), "the actions chosen");
    let (pa, pb) = (
        Progress::of(&db.job(first).unwrap()).unwrap().unwrap(),
        Progress::of(&db.job(second).unwrap()).unwrap().unwrap(),
    );
    assert_eq!(pa.history, pb.history, "the rewards");
    assert_eq!(pa.best, pb.best, "the detectors");
    assert_eq!(pa.holdout_mcc, pb.holdout_mcc);
    let hashes = |job: i64| {
        db.query(&format!(
            "SELECT step, genome_hash FROM detectors WHERE job_id = {job} ORDER BY step"
        ))
        .unwrap()
        .rows
    };
    assert_eq!(hashes(first), hashes(second), "every step's detector");
    // The permutation was real: the same detectors score differently against the moved masks.
    let (va, vb) = (validation_curve(&db, first), validation_curve(&db, second));
    println!("validation MCC: right masks {va:?}, moved masks {vb:?}");
    assert!(
        va.iter().zip(&vb).all(|(x, y)| (x - y).abs() > 1e-6),
        "{va:?} vs {vb:?}"
    );
}

#[test]
fn two_strategies_that_take_the_same_actions_learn_the_same_detectors() {
    let dir = tempfile::tempdir().unwrap();
    // With one action every strategy but the control takes it at every step: the evolution's
    // stream (seed, target, step) and a repeat's parameters (seed, action, times taken) are the
    // same whichever strategy chose it.
    let path = write_spec(
        dir.path(),
        "same",
        &format!(
            "budget = 3\nseed = 6\nactions = [\"lean_left\"]\n\
             [sweep]\nstrategy = [\"round_robin\", \"random\", \"linucb\"]\n{QUICK}"
        ),
    );
    let db = Database::open(dir.path().join("same.db").to_str().unwrap()).unwrap();
    let jobs = queue::submit(&db, &path, &[]).unwrap().jobs;
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 3, "{}", said.text());
    let of = |job: i64| {
        let actions: Vec<String> = db
            .actions(job)
            .unwrap()
            .into_iter()
            .map(|a| a.parameters)
            .collect();
        let hashes = db
            .query(&format!(
                "SELECT step, genome_hash FROM detectors WHERE job_id = {job} ORDER BY step"
            ))
            .unwrap()
            .rows;
        (actions, hashes)
    };
    let first = of(jobs[0]);
    assert_eq!(first.0.len(), 4);
    // The repeats are new leans (their parameters differ from the first's).
    assert_ne!(first.0[1], first.0[2]);
    for job in &jobs[1..] {
        assert_eq!(of(*job), first, "job {job}");
    }
}

#[test]
fn hindsight_takes_the_best_of_its_tries_and_the_step_reproduces_it() {
    let dir = tempfile::tempdir().unwrap();
    // A weak baseline (4 generations), so that what an action adds can matter: on seed 6 a
    // lean's views take validation MCC from 0.51 to 0.94-0.98, looking again does not.
    let path = write_spec(
        dir.path(),
        "ceiling",
        "budget = 2\nseed = 6\nstrategy = \"hindsight\"\n\
         actions = [\"static\", \"lean_left\", \"lean_right\"]\n\
         [evolution]\nbaseline_generations = 4\ngenerations_per_action = 15\n",
    );
    let db = Database::open(dir.path().join("ceiling.db").to_str().unwrap()).unwrap();
    let job = queue::submit(&db, &path, &[]).unwrap().jobs[0];
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 1, "{}", said.text());
    let progress = Progress::of(&db.job(job).unwrap()).unwrap().unwrap();
    let curve = validation_curve(&db, job);
    let actions = db.actions(job).unwrap();
    println!(
        "hindsight's tries: {:?}; validation MCC per step {curve:?}",
        progress.tried
    );
    assert_eq!(progress.tried.keys().copied().collect::<Vec<_>>(), [1, 2]);
    let mut chose = 0;
    for (step, tries) in &progress.tried {
        assert_eq!(tries.len(), 3, "step {step}: {tries:?}");
        // The best try (the first in the repertoire's order on a tie) is what the step
        // performed ...
        let best = ["static", "lean_left", "lean_right"]
            .into_iter()
            .fold(None, |b: Option<&str>, a| match b {
                Some(b) if tries[b] >= tries[a] => Some(b),
                _ => Some(a),
            })
            .unwrap();
        assert_eq!(actions[*step].name, best, "step {step}: {tries:?}");
        // ... and performing it again from the restored state gave the very same detector:
        // the try's validation MCC is the step's.
        assert_eq!(tries[best], curve[*step], "step {step}");
        let worst = tries.values().copied().fold(f64::INFINITY, f64::min);
        if tries[best] > worst + 0.01 {
            chose += 1;
        }
    }
    assert!(
        chose >= 1,
        "no step where the tries differed: {:?}",
        progress.tried
    );
}

#[test]
fn a_job_never_performs_what_it_foresees_cannot_work_and_brings_a_strayed_target_back() {
    let dir = tempfile::tempdir().unwrap();
    let scene = format!(
        "{}\n[view]\nwidth = 80\nheight = 60\n",
        experiments::sim::scene::preset("three_objects_with_arm").unwrap()
    );
    std::fs::write(dir.path().join("arm_scene.toml"), scene).unwrap();
    // `shove` pushes the mug about 10 cm towards the robot but counts as failed (it asks for
    // 50 cm), so it is not chosen again until the mug moves; `reach_far` starts 60 cm beyond
    // the mug, out of the arm's reach from anywhere on the table.
    let push = experiments::data::repertoire::DEFAULT_REPERTOIRE;
    let shove = "[[action]]\nname = \"shove\"\nkind = \"arm\"\ntoward = [-0.3, 0.0]\n\
                 speed = 0.1\nmoved_at_least = 0.5\nwaypoint = [\n\
                 { position = [-0.05, 0.0, 0.15], radius = -1.0 },\n\
                 { position = [-0.05, 0.0, 0.03], radius = -1.0 },\n\
                 { position = [0.09, 0.0, 0.03], radius = -1.0 },\n\
                 { position = [0.09, 0.0, 0.15], radius = -1.0 },\n]\n";
    let far = "[[action]]\nname = \"reach_far\"\nkind = \"arm\"\ntoward = [-0.3, 0.0]\n\
               speed = 0.1\nmoved_at_least = 0.01\nwaypoint = [\n\
               { position = [-0.6, 0.0, 0.15], radius = -1.0 },\n\
               { position = [-0.6, 0.0, 0.03], radius = -1.0 },\n]\n";
    std::fs::write(
        dir.path().join("actions.toml"),
        format!("{push}\n{shove}\n{far}"),
    )
    .unwrap();
    let path = dir.path().join("back.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"back\"\nscene = \"arm_scene.toml\"\nrepertoire = \"actions.toml\"\n\
             actions = [\"reach_far\", \"shove\"]\nstrategy = \"round_robin\"\nbudget = 3\n\
             seed = 2\n{QUICK}"
        ),
    )
    .unwrap();
    let db = Database::open(dir.path().join("back.db").to_str().unwrap()).unwrap();
    let job = queue::submit(&db, &path, &[]).unwrap().jobs[0];
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 1, "{}", said.text());
    let actions = db.actions(job).unwrap();
    for a in &actions {
        println!("step {}: {} — {}", a.step, a.name, a.detail);
    }
    let names: Vec<&str> = actions.iter().map(|a| a.name.as_str()).collect();
    // round_robin would take `reach_far` first; foreseen out of reach, it shoves instead. Then
    // the shove has failed and `reach_far` still cannot work: it brings the mug back, which
    // moves it, so the shove may be tried again.
    assert_eq!(names, ["static", "shove", "bring_back", "shove"]);
    assert!(actions[2].succeeded, "{}", actions[2].detail);
    assert!(actions[2].target_moved > 0.05, "{}", actions[2].detail);
}
