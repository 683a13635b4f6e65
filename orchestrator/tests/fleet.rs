//! Several machines on one: three "hosts" (each a folder of its own, sharing no disk) run two
//! worker processes each against one PostgreSQL and one S3 store (s3s-fs on loopback), on 300
//! short jobs, while the test SIGKILLs random workers (and starts replacements, as a host's
//! launcher would), cuts one worker's database connection (through a TCP proxy it controls)
//! for longer than the lease and then restores it, restarts the S3 server once, and runs one
//! worker with its clock ten minutes ahead (faketime; 300 leases, and still within the 15
//! minutes S3's signatures allow). Afterwards every job succeeded exactly once,
//! no step was written twice, the cut-off worker's late writes were refused by the fence, and
//! every object the database names is in the store with the hash it records.
//!
//! One binary, two roles (`harness = false`): run plainly it is the test; with
//! `EVOVIS_FLEET_WORKER` set it is one worker process.

mod common;

use common::hosts::{
    count, faketime_library, next, rows, spawn_worker, submit_short_jobs, url_port, walk,
    worker_process, Proxy, WorkerPlan, STORE_PREFIX, WORKER_ROLE,
};
use common::{step_bytes, S3Server, BUCKET};
use db::testing::{postgres_base, ScratchPostgres};
use db::Database;
use orchestrator::store::Store;
use std::time::{Duration, Instant};

const JOBS: usize = 300;
const LEASE_SECS: f64 = 2.0;
const PLAN: WorkerPlan = WorkerPlan {
    lease_secs: LEASE_SECS,
    step_pause: Duration::from_millis(60),
    fail_every: None,
};
/// How far ahead one worker's clock is.
const SKEW: &str = "+10m";

fn main() {
    if std::env::var_os(WORKER_ROLE).is_some() {
        worker_process();
        return;
    }
    println!(
        "\nrunning 1 test\ntest fleet_of_three_hosts_survives_kills_a_cut_and_a_store_restart ..."
    );
    fleet();
    println!("test fleet_of_three_hosts_survives_kills_a_cut_and_a_store_restart ... ok\n");
}

fn fleet() {
    let Some(base) = postgres_base("the fleet test") else {
        return;
    };
    if faketime_library().is_none() {
        eprintln!("NOTE: the fleet test did NOT run: faketime is missing (./setup installs it)");
        assert!(
            std::env::var_os("CI").is_none(),
            "under CI faketime must be installed"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let Some(mut s3) = S3Server::start(&dir.path().join("s3"), "the fleet test") else {
        return;
    };
    let scratch =
        ScratchPostgres::new(&base, &format!("evovis_fleet_{}", std::process::id())).unwrap();
    let db = Database::open(&scratch.url).unwrap();

    // 300 jobs of two steps each.
    submit_short_jobs(&db, &dir.path().join("submitter"), JOBS, 20);

    let upstream: u16 = url_port(&base);
    let proxy = Proxy::start(upstream);
    let via_proxy = scratch
        .url
        .replacen(&format!(":{upstream}/"), &format!(":{}/", proxy.port), 1);
    assert_ne!(via_proxy, scratch.url, "the proxy's URL");
    let host = |h: usize| dir.path().join(format!("host{h}"));
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    // h0w0 reaches the database through the proxy (it is cut, never killed); h2w1 runs ten
    // minutes ahead (never killed); the others may be killed.
    let mut workers = Vec::new();
    for h in 0..3 {
        for w in 0..2 {
            let name = format!("h{h}w{w}");
            let url = if name == "h0w0" {
                &via_proxy
            } else {
                &scratch.url
            };
            workers.push(spawn_worker(
                &name,
                &PLAN,
                &host(h).join(&name),
                &logs,
                url,
                &s3,
                (name == "h2w1").then_some(SKEW),
            ));
        }
    }
    let killable = ["h0w1", "h1w0", "h1w1", "h2w0"];
    let started = Instant::now();
    let (mut kills, mut cuts, mut store_restarts) = (0, 0, 0);
    let mut rng = 7u64;
    let mut next_kill = Duration::from_millis(1200);
    let mut cut_at: Option<Instant> = None;
    let mut finished = Vec::new();
    let mut killed: Vec<String> = Vec::new();
    loop {
        let done = count(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'succeeded'") as usize;
        // Cut h0w0's link while it holds a lease, once a quarter of the jobs are done.
        if cuts == 0 && done >= JOBS / 4 {
            let holds = count(
                &db,
                "SELECT COUNT(*) FROM jobs WHERE state = 'running' AND lease_owner = 'h0w0'",
            );
            if holds > 0 {
                proxy.cut();
                // The lease may have ended between the look and the cut (a job takes tens of
                // milliseconds): only a lease still held once the link is cut is one the cut
                // takes away. Otherwise the link comes back and the cut waits for another.
                let still = count(
                    &db,
                    "SELECT COUNT(*) FROM jobs WHERE state = 'running' AND lease_owner = 'h0w0'",
                );
                if still > 0 {
                    cuts += 1;
                    cut_at = Some(Instant::now());
                } else {
                    proxy.restore();
                }
            }
        }
        if let Some(at) = cut_at {
            if at.elapsed() > Duration::from_secs_f64(LEASE_SECS * 2.5) {
                proxy.restore();
                cut_at = None;
            }
        }
        if store_restarts == 0 && done >= JOBS / 2 {
            s3.stop();
            std::thread::sleep(Duration::from_millis(800));
            s3.restart();
            store_restarts += 1;
        }
        if kills < 6 && started.elapsed() >= next_kill && done < JOBS * 9 / 10 {
            let target = killable[(next(&mut rng) % killable.len() as u64) as usize];
            if let Some(i) = workers.iter().position(|w| w.name.starts_with(target)) {
                let mut w = workers.remove(i);
                let _ = w.child.kill();
                let _ = w.child.wait();
                kills += 1;
                killed.push(w.name.clone());
                let name = format!("{target}-r{kills}");
                let h: usize = target[1..2].parse().unwrap();
                workers.push(spawn_worker(
                    &name,
                    &PLAN,
                    &host(h).join(&name),
                    &logs,
                    &scratch.url,
                    &s3,
                    None,
                ));
            }
            next_kill += Duration::from_millis(1200);
        }
        // Reap the workers that finished (the queue went idle for them).
        let mut running = Vec::new();
        for mut w in workers {
            match w.child.try_wait().unwrap() {
                Some(status) => {
                    assert!(status.success(), "worker {} exited with {status}", w.name);
                    finished.push(w);
                }
                None => running.push(w),
            }
        }
        workers = running;
        if workers.is_empty() {
            break;
        }
        if started.elapsed() > Duration::from_secs(300) {
            let states = rows(&db, "SELECT state, COUNT(*) FROM jobs GROUP BY state");
            let tails: Vec<String> = workers
                .iter()
                .map(|w| {
                    let log = std::fs::read_to_string(logs.join(format!("{}.log", w.name)))
                        .unwrap_or_default();
                    let last: Vec<&str> = log.lines().rev().take(3).collect();
                    format!("{}: {last:?}", w.name)
                })
                .collect();
            panic!(
                "the fleet did not finish in 5 minutes: {states:?}\n{}",
                tails.join("\n")
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    let elapsed = started.elapsed().as_secs_f64();

    // Every job succeeded exactly once.
    let states = rows(&db, "SELECT state, COUNT(*) FROM jobs GROUP BY state");
    assert_eq!(
        states,
        [vec!["succeeded".to_string(), JOBS.to_string()]],
        "{states:?}"
    );
    let once = rows(
        &db,
        "SELECT job_id, COUNT(*) FROM attempts WHERE outcome = 'succeeded' GROUP BY job_id \
         HAVING COUNT(*) <> 1",
    );
    assert!(once.is_empty(), "jobs not succeeded exactly once: {once:?}");
    // No step written twice (the key forbids it; an attempt that tried would have failed on
    // it), and every job has its two.
    let steps = count(&db, "SELECT COUNT(*) FROM actions");
    assert_eq!(steps, 2 * JOBS as i64);
    let per_job = rows(
        &db,
        "SELECT job_id FROM actions GROUP BY job_id HAVING COUNT(*) <> 2",
    );
    assert!(per_job.is_empty(), "{per_job:?}");
    let duplicate = count(
        &db,
        "SELECT COUNT(*) FROM attempts WHERE error LIKE '%duplicate%' OR error LIKE '%UNIQUE%'",
    );
    assert_eq!(duplicate, 0);
    // The cut-off worker's late writes were refused by the fence: its attempt at the cut
    // was taken over (ended `lost`), and it counted the refusals.
    let summaries: Vec<(String, [usize; 4])> = finished
        .iter()
        .map(|w| {
            (
                w.name.clone(),
                w.summary.lock().unwrap().expect("a summary"),
            )
        })
        .collect();
    let of = |name: &str| summaries.iter().find(|(n, _)| n == name).unwrap().1;
    let [_, _, refused, _] = of("h0w0");
    assert!(refused >= 1, "h0w0's late writes: {summaries:?}");
    let taken_over = count(
        &db,
        "SELECT COUNT(*) FROM attempts WHERE worker = 'h0w0' AND outcome = 'lost'",
    );
    assert!(taken_over >= 1, "h0w0's attempt at the cut was taken over");
    // The worker ten minutes ahead worked, and neither stole a live lease nor lost its own.
    let [skewed_ok, _, skewed_lost, _] = of("h2w1");
    assert!(skewed_ok > 0 && skewed_lost == 0, "h2w1: {summaries:?}");
    // Only killed workers and the cut one lost an attempt: none alive lost its lease to a
    // worker whose clock said it had expired.
    let losers: Vec<String> = rows(
        &db,
        "SELECT DISTINCT worker FROM attempts WHERE outcome = 'lost'",
    )
    .into_iter()
    .map(|r| r[0].clone())
    .collect();
    for loser in &losers {
        assert!(
            loser == "h0w0" || killed.contains(loser),
            "{loser} lost a lease it held alive (killed: {killed:?})"
        );
    }
    // Every object the database names is in the store with the hash it records.
    let options = s3.options(Duration::from_secs(10));
    let store = Store::open_with(&format!("s3://{BUCKET}/{STORE_PREFIX}"), &options).unwrap();
    let named = db.named_artifacts().unwrap();
    assert_eq!(named.len(), 2 * JOBS);
    for n in &named {
        let artifact = db::Artifact {
            key: n.key.clone(),
            sha256: n
                .sha256
                .clone()
                .expect("an artifacts row for every named key"),
            bytes: n.bytes.unwrap(),
            media_type: String::new(),
        };
        let bytes = store.get(&artifact).unwrap();
        assert_eq!(&bytes[..], &step_bytes(n.job_id, n.step)[..]);
    }
    let lost_attempts = count(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'lost'");
    let retried = count(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'retry'");
    for h in (0..3).map(host) {
        // The hosts' folders hold nothing: a worker keeps nothing of its own.
        let files = walk(&h);
        assert!(files.is_empty(), "{}: {files:?}", h.display());
    }
    println!(
        "fleet: {JOBS} jobs on 3 hosts x 2 workers in {elapsed:.1} s: {kills} SIGKILLs, {cuts} cut \
         of {:.1} s (lease {LEASE_SECS} s), {store_restarts} store restart; {taken_over} of h0w0's \
         attempts taken over, {refused} of its late writes refused by the fence; attempts lost \
         {lost_attempts}, retried {retried}; {} objects checked against their hashes",
        LEASE_SECS * 2.5,
        named.len()
    );
    drop(db);
    drop(scratch);
}
