//! Figures for many machines: claim throughput (jobs/s with empty jobs) for 1, 4, 8 and 16 workers
//! on PostgreSQL (medians of rounds that alternate the counts) and 4 on SQLite, as ratios to one
//! worker in the same run; and what the artifact store adds to a job (seconds and bytes per job)
//! in a local folder and on S3 on loopback (s3s-fs), against the same jobs writing no object.
//!
//!     cargo bench -p orchestrator --bench fleet
//!
//! PostgreSQL from `EVOVIS_BENCH_POSTGRES_URL` (or `EVOVIS_TEST_POSTGRES_URL`); without one,
//! only SQLite is measured, and it says so.

#[path = "../tests/common/mod.rs"]
mod common;

use db::testing::ScratchPostgres;
use db::Database;
use orchestrator::interaction::{JobContext, JobError, Reporter};
use orchestrator::store::{ArtifactKind, Store};
use orchestrator::worker::{self, WorkerReporter, WorkerSettings};
use std::path::Path;
use std::time::{Duration, Instant};

struct Quiet;
impl Reporter for Quiet {
    fn line(&self, _: String) {}
}
impl WorkerReporter for Quiet {}

fn submit(db: &Database, dir: &Path, jobs: usize) {
    std::fs::write(
        dir.join("scene.toml"),
        experiments::sim::scene::preset("one_object").unwrap(),
    )
    .unwrap();
    let spec = dir.join("bench.toml");
    std::fs::write(
        &spec,
        "name = \"bench\"\nscene = \"scene.toml\"\nbudget = 0\n",
    )
    .unwrap();
    let seeds: Vec<String> = (1..=jobs).map(|s| s.to_string()).collect();
    orchestrator::queue::submit(db, &spec, &[format!("seed={}", seeds.join(","))]).unwrap();
}

/// Jobs per second for `workers` threads (each with its own connection pool, as processes
/// would have) running `run` on every job until the queue is idle. The pools are opened
/// before the clock starts: a worker connects once and claims for hours.
fn throughput(url: &str, store: &Store, workers: usize, run: &worker::JobRunner) -> f64 {
    let jobs = Database::open(url).unwrap().jobs().unwrap().len();
    let pools: Vec<Database> = (0..workers)
        .map(|_| {
            let db = Database::open(url).unwrap();
            db.clock().unwrap();
            db
        })
        .collect();
    let started = Instant::now();
    std::thread::scope(|s| {
        for (w, db) in pools.into_iter().enumerate() {
            s.spawn(move || {
                let settings = WorkerSettings {
                    poll_secs: 0.05,
                    ..WorkerSettings::new(format!("bench-{w}"))
                };
                worker::work_with(&db, store, &settings, &Quiet, run).unwrap()
            });
        }
    });
    jobs as f64 / started.elapsed().as_secs_f64()
}

fn fresh_sqlite(dir: &Path, name: &str, jobs: usize) -> String {
    let url = format!("sqlite://{}", dir.join(format!("{name}.db")).display());
    submit(&Database::open(&url).unwrap(), dir, jobs);
    url
}

/// A step's worth of recording: 256 KiB that do not compress (a real one is mostly images).
fn recording(job: i64) -> Vec<u8> {
    let mut state = job as u64 ^ 0x9e3779b97f4a7c15;
    (0..256 * 1024)
        .map(|_| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            (state >> 56) as u8
        })
        .collect()
}

/// An empty job that records one action, with (`with_object`) or without its recording.
fn one_step(cx: &JobContext, with_object: bool) -> Result<(), JobError> {
    let artifacts = if with_object {
        vec![cx
            .store
            .put(ArtifactKind::Recording, recording(cx.lease.job.id))
            .map_err(anyhow::Error::from)?]
    } else {
        Vec::new()
    };
    let record = common::short_action(0, artifacts.first().map(|a| a.key.clone()));
    cx.db.record_action(cx.lease, &record, &[], &artifacts)?;
    Ok(())
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let memory = Store::open("memory://").unwrap();
    let empty = |_: &JobContext| -> Result<(), JobError> { Ok(()) };
    const CLAIMS: usize = 1200;

    println!("claim throughput, empty jobs ({CLAIMS} per run):");
    let base = std::env::var("EVOVIS_BENCH_POSTGRES_URL")
        .or_else(|_| std::env::var("EVOVIS_TEST_POSTGRES_URL"))
        .ok();
    match &base {
        Some(base) => {
            // The rounds alternate the worker counts, so that a slow spell of the machine (its
            // disk's fsync sets one worker's pace) falls on every count alike; each count's
            // figure is its median, and the ratios are of medians.
            const ROUNDS: usize = 3;
            let counts = [1, 4, 8, 16];
            let mut rates = vec![Vec::new(); counts.len()];
            for _ in 0..ROUNDS {
                for (k, &workers) in counts.iter().enumerate() {
                    let scratch =
                        ScratchPostgres::new(base, &format!("evovis_bench_claims_{workers}"))
                            .unwrap();
                    submit(&Database::open(&scratch.url).unwrap(), dir.path(), CLAIMS);
                    rates[k].push(throughput(&scratch.url, &memory, workers, &empty));
                }
            }
            let median = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let one = median(&mut rates[0]);
            for (workers, v) in counts.iter().zip(&mut rates) {
                let rate = median(v);
                println!(
                    "  PostgreSQL, {workers:>2} worker(s): {rate:>7.1} jobs/s, median of {ROUNDS} \
                     ({:.0}-{:.0}) ({:.2}x one worker)",
                    v[0],
                    v[ROUNDS - 1],
                    rate / one
                );
            }
        }
        None => println!(
            "  PostgreSQL: NOT measured (set EVOVIS_BENCH_POSTGRES_URL or EVOVIS_TEST_POSTGRES_URL)"
        ),
    }
    let one = throughput(
        &fresh_sqlite(dir.path(), "claims1", CLAIMS),
        &memory,
        1,
        &empty,
    );
    let four = throughput(
        &fresh_sqlite(dir.path(), "claims4", CLAIMS),
        &memory,
        4,
        &empty,
    );
    println!("  SQLite,      1 worker:  {one:>7.1} jobs/s");
    println!(
        "  SQLite,      4 workers: {four:>7.1} jobs/s ({:.2}x one worker)",
        four / one
    );

    const JOBS: usize = 100;
    println!(
        "\nwhat the store adds to a job ({JOBS} one-step jobs, 1 worker, SQLite, a 256 KiB recording each):"
    );
    let plain = |cx: &JobContext| one_step(cx, false);
    let stored = |cx: &JobContext| one_step(cx, true);
    let per_job = |rate: f64| 1.0 / rate;
    let without = per_job(throughput(
        &fresh_sqlite(dir.path(), "none", JOBS),
        &memory,
        1,
        &plain,
    ));
    println!(
        "  no object:    {:>7.2} ms/job (the baseline)",
        without * 1e3
    );
    let folder = Store::open(dir.path().join("folder").to_str().unwrap()).unwrap();
    let local = per_job(throughput(
        &fresh_sqlite(dir.path(), "folder", JOBS),
        &folder,
        1,
        &stored,
    ));
    let bytes = recording(1).len();
    println!(
        "  local folder: {:>7.2} ms/job, +{:.2} ms and {bytes} bytes per job ({:.2}x the baseline)",
        local * 1e3,
        (local - without) * 1e3,
        local / without
    );
    match common::S3Server::start(&dir.path().join("s3"), "the S3 figure") {
        Some(server) => {
            let s3 = Store::open_with(
                &format!("s3://{}/bench", common::BUCKET),
                &server.options(Duration::from_secs(20)),
            )
            .unwrap();
            let remote = per_job(throughput(
                &fresh_sqlite(dir.path(), "s3", JOBS),
                &s3,
                1,
                &stored,
            ));
            println!(
                "  S3, loopback: {:>7.2} ms/job, +{:.2} ms and {bytes} bytes per job ({:.2}x the baseline)",
                remote * 1e3,
                (remote - without) * 1e3,
                remote / without
            );
        }
        None => println!("  S3: NOT measured (s3s-fs is not built; run ./setup)"),
    }
}
