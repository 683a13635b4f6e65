//! The soak: the fleet test's three hosts × two workers for twenty minutes, on a thousand short
//! jobs, with faults at random moments (a worker SIGKILLed and replaced, the proxied worker's
//! database link cut for longer than its lease, the S3 server stopped and restarted), run by
//! hand, not in CI:
//!
//!     cargo run --release -p orchestrator --example soak -- [--minutes 20] [--jobs 1000] [--seed 1]
//!
//! It needs PostgreSQL (`EVOVIS_TEST_POSTGRES_URL`), s3s-fs and faketime (`./setup`). At the end
//! every job has ended exactly once, succeeded (one succeeded attempt, both its steps, its
//! objects in the store with the hashes the database records) or failed with its cause (every
//! 97th seed fails on purpose), and the workers that were never killed hold no more file
//! descriptors, sockets, database connections or memory than they did after the first minute:
//! it prints those figures, and fails past a small slack.

#[path = "../tests/common/mod.rs"]
mod common;

use common::hosts::{
    count, faketime_library, next, rows, spawn_worker, submit_short_jobs, url_port, walk,
    worker_process, Proxy, Worker, WorkerPlan, PLANNED_FAILURE, STORE_PREFIX, WORKER_ROLE,
};
use common::{step_bytes, S3Server, BUCKET};
use db::testing::{postgres_base, ScratchPostgres};
use db::Database;
use orchestrator::store::Store;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

const LEASE_SECS: f64 = 5.0;
const FAIL_EVERY: i64 = 97;
const SKEW: &str = "+10m";
/// When the survivors' resources are first read: once every worker has run a few jobs.
const WARM_UP: Duration = Duration::from_secs(60);
// (For a replacement worker, a minute after it started.)
/// How much a survivor may hold more at the end than after the warm-up.
const SLACK_FDS: i64 = 4;
const SLACK_RSS_KIB: i64 = 16 * 1024;

struct Args {
    minutes: f64,
    jobs: usize,
    seed: u64,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        minutes: 20.0,
        jobs: 1000,
        seed: 1,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or(format!("{flag} needs a value"))?;
        let bad = |e: String| format!("{flag} {value}: {e}");
        match flag.as_str() {
            "--minutes" => a.minutes = value.parse().map_err(|e| bad(format!("{e}")))?,
            "--jobs" => a.jobs = value.parse().map_err(|e| bad(format!("{e}")))?,
            "--seed" => a.seed = value.parse().map_err(|e| bad(format!("{e}")))?,
            _ => return Err(format!("unknown flag {flag} (--minutes, --jobs, --seed)")),
        }
    }
    if !(a.minutes > 0.0) || a.jobs == 0 {
        return Err("--minutes and --jobs must be positive".into());
    }
    Ok(a)
}

/// What a process holds, from /proc.
#[derive(Clone, Copy, Debug)]
struct Held {
    fds: i64,
    sockets: i64,
    rss_kib: i64,
}

fn held(pid: u32) -> Option<Held> {
    let mut fds = 0;
    let mut sockets = 0;
    for e in std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.flatten() {
        fds += 1;
        if std::fs::read_link(e.path()).is_ok_and(|l| l.to_string_lossy().starts_with("socket:")) {
            sockets += 1;
        }
    }
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches(" kB")
        .trim()
        .parse()
        .ok()?;
    Some(Held {
        fds,
        sockets,
        rss_kib,
    })
}

fn main() {
    if std::env::var_os(WORKER_ROLE).is_some() {
        worker_process();
        return;
    }
    let a = match args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("soak: {e}");
            std::process::exit(2);
        }
    };
    let Some(base) = postgres_base("the soak") else {
        std::process::exit(1);
    };
    if faketime_library().is_none() {
        eprintln!("soak: faketime is missing (./setup installs it)");
        std::process::exit(1);
    }
    let dir = tempfile::tempdir().unwrap();
    let Some(mut s3) = S3Server::start(&dir.path().join("s3"), "the soak") else {
        std::process::exit(1);
    };
    let scratch =
        ScratchPostgres::new(&base, &format!("evovis_soak_{}", std::process::id())).unwrap();
    let db = Database::open(&scratch.url).unwrap();
    // Two steps a job, six workers, a twentieth of the time left to the faults (a pause of
    // 0.8 of this made a 20-minute soak end after 16.5).
    let step_pause = Duration::from_secs_f64(a.minutes * 60.0 * 6.0 / (2.0 * a.jobs as f64) * 0.95);
    let plan = WorkerPlan {
        lease_secs: LEASE_SECS,
        step_pause,
        fail_every: Some(FAIL_EVERY),
    };
    submit_short_jobs(&db, &dir.path().join("submitter"), a.jobs, 5);
    println!(
        "soak: {} jobs of 2 steps ({:.2} s each), 3 hosts x 2 workers, about {} minutes, seed {}",
        a.jobs,
        step_pause.as_secs_f64(),
        a.minutes,
        a.seed
    );

    let upstream = url_port(&base);
    let proxy = Proxy::start(upstream);
    let via_proxy = scratch
        .url
        .replacen(&format!(":{upstream}/"), &format!(":{}/", proxy.port), 1);
    let host = |h: usize| dir.path().join(format!("host{h}"));
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    // As in the fleet test: h0w0 is reached through the proxy (cut, never killed), h2w1 runs
    // ten minutes ahead (never killed); the others are killed at random and replaced.
    let mut workers: Vec<Worker> = Vec::new();
    for h in 0..3 {
        for w in 0..2 {
            let name = format!("h{h}w{w}");
            let url = if name == "h0w0" {
                &via_proxy
            } else {
                &scratch.url
            };
            let skew = (name == "h2w1").then_some(SKEW);
            workers.push(spawn_worker(
                &name,
                &plan,
                &host(h).join(&name),
                &logs,
                url,
                &s3,
                skew,
            ));
        }
    }
    let killable = ["h0w1", "h1w0", "h1w1", "h2w0"];
    let mut born: BTreeMap<String, Instant> = workers
        .iter()
        .map(|w| (w.name.clone(), Instant::now()))
        .collect();
    let mut rng = a.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let started = Instant::now();
    let limit = Duration::from_secs_f64(a.minutes * 60.0 * 2.0);
    let mut next_fault = Duration::from_secs(20);
    let (mut kills, mut cuts, mut restarts) = (0, 0, 0);
    let mut cut_until: Option<Instant> = None;
    let mut killed: Vec<String> = Vec::new();
    // Per worker not killed: what it held once it had run for the warm-up, and at the last
    // look (a killed worker's figures are dropped).
    let mut first: BTreeMap<String, Held> = BTreeMap::new();
    let mut last: BTreeMap<String, Held> = BTreeMap::new();
    let connections = |db: &Database| {
        count(
            db,
            "SELECT COUNT(*) FROM pg_stat_activity WHERE datname = current_database()",
        )
    };
    let (mut connections_first, mut connections_last) = (None, 0);
    let mut last_look = Duration::ZERO;
    let mut last_line = Instant::now();
    loop {
        let now = started.elapsed();
        let open = count(
            &db,
            "SELECT COUNT(*) FROM jobs WHERE state IN ('queued', 'running')",
        ) as usize;
        if now >= WARM_UP && now - last_look >= Duration::from_secs(5) {
            last_look = now;
            let mut all_alive = true;
            for w in &workers {
                if born[&w.name].elapsed() < WARM_UP {
                    continue;
                }
                match held(w.child.id()) {
                    Some(h) => {
                        first.entry(w.name.clone()).or_insert(h);
                        last.insert(w.name.clone(), h);
                    }
                    None => all_alive = false,
                }
            }
            if all_alive && open > 0 {
                let c = connections(&db);
                connections_first.get_or_insert(c);
                connections_last = c;
            }
        }
        if let Some(until) = cut_until {
            if Instant::now() >= until {
                proxy.restore();
                cut_until = None;
            }
        }
        if now >= next_fault && open > 0 {
            match next(&mut rng) % 4 {
                0 | 1 => {
                    let target = killable[(next(&mut rng) % killable.len() as u64) as usize];
                    if let Some(i) = workers
                        .iter()
                        .position(|w| w.name == target || w.name.starts_with(&format!("{target}-")))
                    {
                        let mut w = workers.remove(i);
                        let _ = w.child.kill();
                        let _ = w.child.wait();
                        killed.push(w.name.clone());
                        first.remove(&w.name);
                        last.remove(&w.name);
                        kills += 1;
                        let name = format!("{target}-r{kills}");
                        born.insert(name.clone(), Instant::now());
                        let h: usize = target[1..2].parse().unwrap();
                        workers.push(spawn_worker(
                            &name,
                            &plan,
                            &host(h).join(&name),
                            &logs,
                            &scratch.url,
                            &s3,
                            None,
                        ));
                    }
                }
                2 if cut_until.is_none() => {
                    proxy.cut();
                    cuts += 1;
                    cut_until = Some(Instant::now() + Duration::from_secs_f64(LEASE_SECS * 2.5));
                }
                _ => {
                    s3.stop();
                    std::thread::sleep(Duration::from_millis(500 + next(&mut rng) % 2500));
                    s3.restart();
                    restarts += 1;
                }
            }
            next_fault = now + Duration::from_secs(15 + next(&mut rng) % 31);
        }
        workers.retain_mut(|w| match w.child.try_wait().unwrap() {
            Some(status) => {
                assert!(status.success(), "worker {} exited with {status}", w.name);
                false
            }
            None => true,
        });
        if workers.is_empty() {
            break;
        }
        if last_line.elapsed() >= Duration::from_secs(60) {
            last_line = Instant::now();
            println!(
                "soak: {:>5.1} min, {open} jobs open; {kills} kills, {cuts} cuts, {restarts} store restarts",
                now.as_secs_f64() / 60.0
            );
        }
        assert!(
            now < limit,
            "the soak did not finish in {:.0} minutes: {:?}",
            limit.as_secs_f64() / 60.0,
            rows(&db, "SELECT state, COUNT(*) FROM jobs GROUP BY state")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    proxy.restore();
    let elapsed = started.elapsed().as_secs_f64() / 60.0;
    check(&db, &s3, a.jobs);
    // Only killed workers and the cut one lost an attempt: none alive lost a lease it held.
    for r in rows(
        &db,
        "SELECT DISTINCT worker FROM attempts WHERE outcome = 'lost'",
    ) {
        assert!(
            r[0] == "h0w0" || killed.contains(&r[0]),
            "{} lost a lease it held alive (killed: {killed:?})",
            r[0]
        );
    }
    for h in (0..3).map(host) {
        let files = walk(&h);
        assert!(files.is_empty(), "{}: {files:?}", h.display());
    }
    println!(
        "soak: {} jobs in {elapsed:.1} min: {kills} SIGKILLs, {cuts} cuts of {:.1} s (lease {LEASE_SECS} s), {restarts} store restarts",
        a.jobs,
        LEASE_SECS * 2.5
    );
    for (state, n) in rows(
        &db,
        "SELECT state, COUNT(*) FROM jobs GROUP BY state ORDER BY state",
    )
    .iter()
    .map(|r| (&r[0], &r[1]))
    {
        println!("  {state}: {n}");
    }
    println!(
        "  attempts lost {}, retried {}, failed {}",
        count(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'lost'"),
        count(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'retry'"),
        count(
            &db,
            "SELECT COUNT(*) FROM attempts WHERE outcome = 'failed'"
        ),
    );
    println!(
        "what the workers never killed held, {} s after they started and at their last look:",
        WARM_UP.as_secs()
    );
    let mut grew = Vec::new();
    for (name, f) in &first {
        let l = last[name];
        println!(
            "  {name}: fds {} -> {}, sockets {} -> {}, RSS {} -> {} KiB",
            f.fds, l.fds, f.sockets, l.sockets, f.rss_kib, l.rss_kib
        );
        if l.fds > f.fds + SLACK_FDS
            || l.sockets > f.sockets + SLACK_FDS
            || l.rss_kib > f.rss_kib + SLACK_RSS_KIB
        {
            grew.push(name.clone());
        }
    }
    let connections_first = connections_first.unwrap_or(0);
    println!("  database connections (all processes): {connections_first} -> {connections_last}");
    assert!(!first.is_empty(), "no worker lived past the warm-up");
    assert!(
        grew.is_empty(),
        "these workers held more at the end (slack {SLACK_FDS} fds, {SLACK_RSS_KIB} KiB): {grew:?}"
    );
    assert!(
        connections_last <= connections_first + SLACK_FDS,
        "database connections grew: {connections_first} -> {connections_last}"
    );
    drop(db);
    drop(scratch);
}

/// Every job ended exactly once, with its steps and objects or with a cause.
fn check(db: &Database, s3: &S3Server, jobs: usize) {
    let open = rows(
        db,
        "SELECT id, state FROM jobs WHERE state NOT IN ('succeeded', 'failed')",
    );
    assert!(open.is_empty(), "jobs that did not end: {open:?}");
    let no_cause = rows(
        db,
        "SELECT id FROM jobs WHERE state = 'failed' AND (error IS NULL OR error = '')",
    );
    assert!(no_cause.is_empty(), "failed without a cause: {no_cause:?}");
    let planned = count(
        db,
        &format!("SELECT COUNT(*) FROM jobs WHERE seed % {FAIL_EVERY} = 0"),
    );
    let planned_failed = count(
        db,
        &format!(
            "SELECT COUNT(*) FROM jobs WHERE seed % {FAIL_EVERY} = 0 AND state = 'failed' \
             AND error LIKE '%{PLANNED_FAILURE}%'"
        ),
    );
    assert_eq!(
        planned, planned_failed,
        "the planned failures, with their cause"
    );
    let twice = rows(
        db,
        "SELECT job_id, COUNT(*) FROM attempts WHERE outcome = 'succeeded' GROUP BY job_id \
         HAVING COUNT(*) <> 1",
    );
    assert!(
        twice.is_empty(),
        "jobs not succeeded exactly once: {twice:?}"
    );
    let failed_succeeding = count(
        db,
        "SELECT COUNT(*) FROM jobs WHERE state = 'failed' AND id IN \
         (SELECT job_id FROM attempts WHERE outcome = 'succeeded')",
    );
    assert_eq!(
        failed_succeeding, 0,
        "a failed job with a succeeded attempt"
    );
    let short = rows(
        db,
        "SELECT id FROM jobs WHERE state = 'succeeded' AND \
         (SELECT COUNT(*) FROM actions WHERE actions.job_id = jobs.id) <> 2",
    );
    assert!(
        short.is_empty(),
        "succeeded jobs without both steps: {short:?}"
    );
    let succeeded = count(db, "SELECT COUNT(*) FROM jobs WHERE state = 'succeeded'");
    assert!(succeeded as usize + planned as usize <= jobs);
    let options = s3.options(Duration::from_secs(10));
    let store = Store::open_with(&format!("s3://{BUCKET}/{STORE_PREFIX}"), &options).unwrap();
    let named = db.named_artifacts().unwrap();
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
    println!(
        "soak: checked: every job ended once ({succeeded} succeeded, {planned} failed on purpose), {} objects against their hashes",
        named.len()
    );
}
