//! `evovis submit | worker | status | cancel | run | query`: the job queue from the command line.
//!
//! A worker claims one job at a time, renews its lease from a heartbeat thread, and runs the
//! interaction loop. `--concurrency N` starts N worker processes (each with its own simulator
//! and Python), which share the database like workers on other machines would.

use crate::interaction::{self, JobContext, JobError, Reporter};
use crate::spec;
use anyhow::Context as _;
use db::{Database, Outcome};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Where the results database is.
#[derive(clap::Args, Clone)]
pub struct DbArg {
    /// The results database: a SQLite file, or sqlite://… / postgres://… (or set EVOVIS_DB).
    #[arg(long = "db", env = "EVOVIS_DB", default_value = "runs/evovis.db")]
    pub location: String,
}

impl DbArg {
    pub fn open(&self) -> anyhow::Result<Database> {
        if !self.location.contains("://") {
            if let Some(dir) = Path::new(&self.location).parent() {
                if !dir.as_os_str().is_empty() {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("{}: cannot create", dir.display()))?;
                }
            }
        }
        Ok(Database::open(&self.location)?)
    }
}

#[derive(clap::Args)]
pub struct SubmitArgs {
    /// An experiment spec (TOML), e.g. experiments/specs/demo.toml.
    spec: PathBuf,
    /// KEY=V1,V2: run the spec once per value (KEY: seed, strategy, scene, labels); repeatable,
    /// every combination is one job.
    #[arg(long)]
    sweep: Vec<String>,
    #[command(flatten)]
    db: DbArg,
}

pub fn submit(args: SubmitArgs) -> anyhow::Result<()> {
    let (experiment, jobs) = submit_spec(&args.spec, &args.sweep, &args.db)?;
    println!("experiment {experiment}: queued jobs {}", ids(&jobs));
    Ok(())
}

fn ids(jobs: &[i64]) -> String {
    match (jobs.first(), jobs.last()) {
        (Some(a), Some(b)) if a != b => format!("{a}..={b} ({} jobs)", jobs.len()),
        (Some(a), _) => a.to_string(),
        _ => "none".into(),
    }
}

fn submit_spec(path: &Path, sweep: &[String], db: &DbArg) -> anyhow::Result<(i64, Vec<i64>)> {
    let (experiment, text, jobs) = spec::load(path, sweep)?;
    let new_jobs: Vec<db::NewJob> = jobs
        .iter()
        .map(|j| {
            Ok(db::NewJob {
                label: j.label(),
                scene: j.scene_name.clone(),
                strategy: j.strategy.clone(),
                label_source: j.labels.name().into(),
                seed: j.seed,
                spec: serde_json::to_string(j)?,
                priority: experiment.priority,
                max_attempts: experiment.max_attempts,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(db.open()?.submit(&experiment.name, &text, &new_jobs)?)
}

#[derive(clap::Args, Clone)]
pub struct WorkerArgs {
    /// Worker processes to run side by side.
    #[arg(long, default_value_t = 1)]
    concurrency: usize,
    /// Seconds a claim lasts unless renewed (the heartbeat renews it every third of that).
    #[arg(long, default_value_t = 30.0)]
    lease_secs: f64,
    /// Seconds to wait before looking for work again when there is none.
    #[arg(long, default_value_t = 2.0)]
    poll_secs: f64,
    /// Exit once no job is queued or running, instead of waiting for more.
    #[arg(long)]
    until_idle: bool,
    /// Folder for the jobs' MCAP recordings.
    #[arg(long, default_value = "runs/jobs")]
    runs: PathBuf,
    #[command(flatten)]
    db: DbArg,
}

struct Lines(ProgressBar);

impl Reporter for Lines {
    fn line(&self, text: String) {
        if self.0.is_hidden() {
            eprintln!("{text}");
        } else {
            self.0.println(text);
        }
    }
    fn step_done(&self) {
        self.0.inc(1);
    }
}

pub fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.lease_secs >= 1.0,
        "--lease-secs must be at least 1 (got {})",
        args.lease_secs
    );
    if args.concurrency > 1 {
        return spawn_workers(&args);
    }
    opencv::core::set_num_threads(1)?;
    let db = args.db.open()?;
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "localhost".into());
    let name = format!("{host}:{}", std::process::id());
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let reporter = Lines(bar.clone());
    loop {
        let Some(lease) = db.claim(&name, args.lease_secs)? else {
            if args.until_idle && idle(&db)? {
                break;
            }
            std::thread::sleep(Duration::from_secs_f64(args.poll_secs.max(0.05)));
            continue;
        };
        let budget = serde_json::from_str::<spec::JobSpec>(&lease.job.spec)
            .map(|s| s.budget as u64 + 1)
            .unwrap_or(1);
        bar.set_length(budget);
        bar.set_position(0);
        bar.set_message(format!("job {} {}", lease.job.id, lease.job.label));
        reporter.line(format!(
            "{name}: job {} ({}) attempt {}",
            lease.job.id, lease.job.label, lease.job.attempts
        ));
        let lost = AtomicBool::new(false);
        let done = AtomicBool::new(false);
        let result = std::thread::scope(|scope| {
            scope.spawn(|| heartbeat(&db, &lease, &lost, &done));
            let result = interaction::run(&JobContext {
                db: &db,
                lease: &lease,
                runs: &args.runs,
                lost: &lost,
                reporter: &reporter,
            });
            done.store(true, Ordering::SeqCst);
            result
        });
        let finished = match result {
            Ok(()) => db.finish(&lease, &Outcome::Succeeded),
            Err(JobError::LeaseLost) => {
                reporter.line(format!(
                    "{name}: job {}: lease lost (taken over or cancelled); stopped",
                    lease.job.id
                ));
                continue;
            }
            Err(JobError::Failed(e)) => {
                reporter.line(format!("{name}: job {} failed: {e:#}", lease.job.id));
                db.finish(
                    &lease,
                    &Outcome::Failed {
                        error: format!("{e:#}"),
                        backoff_secs: 5.0,
                    },
                )
            }
        };
        match finished {
            Ok(()) | Err(db::DbError::LeaseLost { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    bar.finish_and_clear();
    Ok(())
}

/// Renews the lease every third of its length until the job is done or the lease is lost.
fn heartbeat(db: &Database, lease: &db::Lease, lost: &AtomicBool, done: &AtomicBool) {
    let period = Duration::from_secs_f64(lease.secs / 3.0);
    let tick = Duration::from_millis(100);
    let mut waited = Duration::ZERO;
    while !done.load(Ordering::SeqCst) {
        std::thread::sleep(tick);
        waited += tick;
        if waited < period {
            continue;
        }
        waited = Duration::ZERO;
        match db.heartbeat(lease) {
            Ok(()) => {}
            Err(db::DbError::LeaseLost { .. }) => {
                lost.store(true, Ordering::SeqCst);
                return;
            }
            // A transient error: the next beat tries again; the lease has slack for it.
            Err(e) => eprintln!("heartbeat of job {}: {e}", lease.job.id),
        }
    }
}

fn idle(db: &Database) -> anyhow::Result<bool> {
    Ok(db
        .counts()?
        .iter()
        .all(|(state, n)| *n == 0 || !(state == "queued" || state == "running")))
}

fn spawn_workers(args: &WorkerArgs) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("cannot find this program to start workers")?;
    let mut children = Vec::new();
    for _ in 0..args.concurrency {
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("worker")
            .args(["--concurrency", "1"])
            .args(["--lease-secs", &args.lease_secs.to_string()])
            .args(["--poll-secs", &args.poll_secs.to_string()])
            .arg("--runs")
            .arg(&args.runs)
            .args(["--db", &args.db.location]);
        if args.until_idle {
            cmd.arg("--until-idle");
        }
        children.push(cmd.spawn().context("cannot start a worker process")?);
    }
    let mut failed = 0;
    for mut c in children {
        if !c.wait().map(|s| s.success()).unwrap_or(false) {
            failed += 1;
        }
    }
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} workers failed",
        args.concurrency
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct StatusArgs {
    /// A job to show in full (its actions and scores); all jobs if omitted.
    job: Option<i64>,
    #[command(flatten)]
    db: DbArg,
}

pub fn status(args: StatusArgs) -> anyhow::Result<()> {
    let db = args.db.open()?;
    match args.job {
        None => {
            let counts: Vec<String> = db
                .counts()?
                .iter()
                .map(|(s, n)| format!("{n} {s}"))
                .collect();
            println!(
                "jobs: {}",
                if counts.is_empty() {
                    "none".into()
                } else {
                    counts.join(", ")
                }
            );
            println!(
                "{:>5} {:>4}  {:<10} {:>8} {:>6}  label",
                "job", "exp", "state", "attempts", "step"
            );
            for j in db.jobs()? {
                let step = j
                    .progress
                    .as_deref()
                    .and_then(|p| serde_json::from_str::<interaction::Progress>(p).ok())
                    .map_or("-".to_string(), |p| p.step.to_string());
                println!(
                    "{:>5} {:>4}  {:<10} {:>8} {:>6}  {}",
                    j.id, j.experiment_id, j.state, j.attempts, step, j.label
                );
            }
        }
        Some(id) => {
            let j = db.job(id)?;
            println!(
                "job {} (experiment {}): {}  attempts {}/{}  {}",
                j.id, j.experiment_id, j.state, j.attempts, j.max_attempts, j.label
            );
            if let Some(owner) = &j.lease_owner {
                println!("held by {owner}");
            }
            if let Some(e) = &j.error {
                println!("error: {e}");
            }
            let progress: Option<interaction::Progress> = j
                .progress
                .as_deref()
                .and_then(|p| serde_json::from_str(p).ok());
            println!(
                "{:>4}  {:<12} {:<8} {:>10}  detail",
                "step", "action", "success", "gain"
            );
            for a in db.actions(id)? {
                let gain = progress
                    .as_ref()
                    .and_then(|p| p.history.get((a.step as usize).wrapping_sub(1)))
                    .filter(|_| a.step > 0)
                    .map_or(String::new(), |(_, g)| format!("{g:+.4}"));
                println!(
                    "{:>4}  {:<12} {:<8} {:>10}  {}",
                    a.step,
                    a.name,
                    if a.succeeded { "yes" } else { "no" },
                    gain,
                    a.detail
                );
            }
            if let Some(p) = progress {
                for (t, m) in &p.validation_mcc {
                    println!("{t}: validation MCC {m:.4} after step {}", p.step);
                }
            }
        }
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct CancelArgs {
    job: i64,
    #[command(flatten)]
    db: DbArg,
}

pub fn cancel(args: CancelArgs) -> anyhow::Result<()> {
    let was = args.db.open()?.cancel(args.job)?;
    match was.as_str() {
        "queued" | "running" => println!("job {}: cancelled (it was {was})", args.job),
        _ => println!("job {}: already {was}; nothing to cancel", args.job),
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct RunArgs {
    spec: PathBuf,
    #[arg(long)]
    sweep: Vec<String>,
    #[command(flatten)]
    worker: WorkerArgs,
    /// Folder for the report's plots.
    #[arg(long, default_value = "runs/report")]
    report: PathBuf,
}

/// Submit, work until the queue is empty, and report.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let (experiment, jobs) = submit_spec(&args.spec, &args.sweep, &args.worker.db)?;
    println!("experiment {experiment}: queued jobs {}", ids(&jobs));
    worker(WorkerArgs {
        until_idle: true,
        ..args.worker.clone()
    })?;
    crate::report::print(
        &args.worker.db.open()?,
        &experiment.to_string(),
        &args.report,
    )
}

#[derive(clap::Args)]
pub struct QueryArgs {
    /// One read-only SQL statement, e.g. "SELECT * FROM job_results".
    sql: String,
    /// How to print the result.
    #[arg(long, default_value = "table", value_parser = ["table", "csv", "json"])]
    format: String,
    #[command(flatten)]
    db: DbArg,
}

pub fn query(args: QueryArgs) -> anyhow::Result<()> {
    let location = &args.db.location;
    if !location.contains("://") && !Path::new(location).exists() {
        anyhow::bail!("{location}: no results database here (run `evovis submit` or `evovis run` first, or pass --db)");
    }
    let table = Database::open_read_only(location)?.query(&args.sql)?;
    match args.format.as_str() {
        "json" => {
            let rows: Vec<serde_json::Map<String, serde_json::Value>> = table
                .rows
                .iter()
                .map(|r| {
                    table
                        .columns
                        .iter()
                        .cloned()
                        .zip(
                            r.iter()
                                .map(|v| serde_json::to_value(v).unwrap_or_default()),
                        )
                        .collect()
                })
                .collect();
            println!("{}", serde_json::to_string_pretty(&rows)?);
        }
        "csv" => {
            let mut out = csv_line(&table.columns);
            for r in &table.rows {
                out.push_str(&csv_line(
                    &r.iter().map(|v| v.to_string()).collect::<Vec<_>>(),
                ));
            }
            print!("{out}");
        }
        _ => print!(
            "{}",
            crate::report::table(
                &table.columns,
                &table
                    .rows
                    .iter()
                    .map(|r| r.iter().map(|v| v.to_string()).collect())
                    .collect::<Vec<Vec<String>>>()
            )
        ),
    }
    Ok(())
}

fn csv_line(cells: &[String]) -> String {
    let quoted: Vec<String> = cells
        .iter()
        .map(|c| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        })
        .collect();
    format!("{}\n", quoted.join(","))
}
