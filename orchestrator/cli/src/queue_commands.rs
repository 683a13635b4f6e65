//! `evovis submit | worker | status | cancel | run | query`: the job queue from the command line,
//! over `orchestrator::{queue, worker}`.
//!
//! `--concurrency N` starts N worker processes (each with its own simulator and Python), which
//! share the database like workers on other machines would.

use crate::places::{DbArg, StoreArg};
use anyhow::Context as _;
use db::{Database, Lease};
use indicatif::{ProgressBar, ProgressStyle};
use orchestrator::interaction::{Progress, Reporter};
use orchestrator::queue::{self, Cancelled};
use orchestrator::table::table;
use orchestrator::worker::{self, WorkerReporter, WorkerSettings};
use std::path::{Path, PathBuf};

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
    /// Where the files a scene's own MJCF reads (meshes, textures) are sent, for the workers.
    #[command(flatten)]
    store: StoreArg,
}

pub fn submit(args: SubmitArgs) -> anyhow::Result<()> {
    let submitted = queue::submit_with_store(
        &args.db.open()?,
        &args.store.location,
        &args.spec,
        &args.sweep,
    )?;
    println!(
        "experiment {}: queued jobs {}",
        submitted.experiment,
        ids(&submitted.jobs)
    );
    Ok(())
}

fn ids(jobs: &[i64]) -> String {
    match (jobs.first(), jobs.last()) {
        (Some(a), Some(b)) if a != b => format!("{a}..={b} ({} jobs)", jobs.len()),
        (Some(a), _) => a.to_string(),
        _ => "none".into(),
    }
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
    /// Seconds a stopping worker (SIGTERM, Ctrl-C) gives its job to reach a step or
    /// generation where it can be handed back, before it releases the lease regardless.
    #[arg(long, default_value_t = 20.0)]
    stop_within: f64,
    #[command(flatten)]
    store: StoreArg,
    #[command(flatten)]
    db: DbArg,
}

/// A job's lines above a progress bar of its steps.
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

impl WorkerReporter for Lines {
    fn job_started(&self, lease: &Lease, steps: u64) {
        self.0.set_length(steps);
        self.0.set_position(0);
        self.0
            .set_message(format!("job {} {}", lease.job.id, lease.job.label));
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
    anyhow::ensure!(
        args.stop_within >= 0.0 && args.stop_within.is_finite(),
        "--stop-within must be a number of seconds (got {})",
        args.stop_within
    );
    opencv::core::set_num_threads(1)?;
    let db = args.db.open()?;
    let store = args.store.open()?;
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let settings = WorkerSettings {
        lease_secs: args.lease_secs,
        poll_secs: args.poll_secs,
        until_idle: args.until_idle,
        stop_within: std::time::Duration::from_secs_f64(args.stop_within),
        ..WorkerSettings::new(worker::default_name())
    };
    // SIGTERM (what systemd, Kubernetes and Slurm send) or Ctrl-C: claim nothing more and hand
    // the job in hand back; a second signal exits at once (the lease then expires).
    let stop = settings.stop.clone();
    ctrlc::set_handler(move || {
        if stop.swap(true, std::sync::atomic::Ordering::SeqCst) {
            std::process::exit(130);
        }
    })
    .context("cannot install the SIGTERM handler")?;
    let summary = worker::work(&db, &store, &settings, &Lines(bar.clone()))?;
    bar.finish_and_clear();
    if summary.released > 0 {
        eprintln!(
            "{}: stopped; handed back {} job(s)",
            settings.name, summary.released
        );
    }
    Ok(())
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
            .args(["--stop-within", &args.stop_within.to_string()])
            .args(["--store", &args.store.location])
            .args(["--db", &args.db.location]);
        if args.until_idle {
            cmd.arg("--until-idle");
        }
        // Its own process group, so a terminal's Ctrl-C reaches this process alone, which
        // passes each signal on once.
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        children.push(cmd.spawn().context("cannot start a worker process")?);
    }
    // A launcher's SIGTERM reaches this process alone (in a container it is PID 1): pass it on,
    // so each worker hands its job back; a second signal, passed on too, makes them exit.
    let signals = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let seen = signals.clone();
    ctrlc::set_handler(move || {
        seen.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    })
    .context("cannot install the SIGTERM handler")?;
    let mut failed = 0;
    let mut forwarded = 0;
    while !children.is_empty() {
        let now = signals.load(std::sync::atomic::Ordering::SeqCst);
        while forwarded < now {
            forwarded += 1;
            for c in &children {
                let pid = nix::unistd::Pid::from_raw(c.id() as i32);
                let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
            }
        }
        let mut running = Vec::new();
        for mut c in children {
            match c.try_wait() {
                Ok(Some(status)) => failed += usize::from(!status.success()),
                Ok(None) => running.push(c),
                Err(_) => failed += 1,
            }
        }
        children = running;
        std::thread::sleep(std::time::Duration::from_millis(100));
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
    let Some(id) = args.job else {
        let counts: Vec<String> = db
            .counts()?
            .iter()
            .map(|c| format!("{} {}", c.jobs, c.state))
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
            let step = Progress::of(&j)
                .ok()
                .flatten()
                .map_or("-".to_string(), |p| p.step.to_string());
            println!(
                "{:>5} {:>4}  {:<10} {:>8} {:>6}  {}",
                j.id,
                j.experiment_id,
                j.state.as_str(),
                j.attempts,
                step,
                j.label
            );
        }
        return Ok(());
    };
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
    let progress = Progress::of(&j).ok().flatten();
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
    // Generations each step's retraining ran (a step that retrained nothing has none).
    let mut generations: Vec<(String, Vec<String>)> = Vec::new();
    for (target, step, n) in db.generations(id)? {
        match generations.last_mut() {
            Some((t, steps)) if *t == target => steps.push(format!("{step}: {n}")),
            _ => generations.push((target, vec![format!("{step}: {n}")])),
        }
    }
    for (t, steps) in &generations {
        println!("{t}: generations per step {}", steps.join(", "));
    }
    let phases = db.phases(id)?;
    if !phases.is_empty() {
        println!("\nwhere each step's time went (seconds)");
        print!("{}", orchestrator::profile::table(&phases));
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
    match queue::cancel(&args.db.open()?, args.job)? {
        Cancelled::Now(was) => println!("job {}: cancelled (it was {was})", args.job),
        Cancelled::AlreadyEnded(was) => {
            println!("job {}: already {was}; nothing to cancel", args.job)
        }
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
    let submitted = queue::submit_with_store(
        &args.worker.db.open()?,
        &args.worker.store.location,
        &args.spec,
        &args.sweep,
    )?;
    println!(
        "experiment {}: queued jobs {}",
        submitted.experiment,
        ids(&submitted.jobs)
    );
    let worked = worker(WorkerArgs {
        until_idle: true,
        ..args.worker.clone()
    });
    let db = args.worker.db.open()?;
    if let Err(e) = &worked {
        // The workers died or stopped (killed, a clock the store refuses): what there is, then
        // their error.
        eprintln!("evovis run: the workers stopped before the queue was done: {e:#}");
        let open: Vec<String> = db
            .jobs_of(submitted.experiment)?
            .iter()
            .filter(|j| j.state.is_open())
            .map(|j| format!("job {} ({})", j.id, j.state.as_str()))
            .collect();
        println!(
            "not finished: {} (`evovis worker` finishes them; then `evovis report {}`)",
            open.join(", "),
            submitted.experiment
        );
    }
    let printed = crate::report_command::print(
        &db,
        &submitted.experiment.to_string(),
        &args.report,
        &args.worker.store.open()?,
    );
    worked?;
    printed
}

/// How `query` prints its result.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Columns padded to their widest cell.
    Table,
    Csv,
    /// An array of objects, one per row.
    Json,
}

#[derive(clap::Args)]
pub struct QueryArgs {
    /// One read-only SQL statement, e.g. "SELECT * FROM job_results".
    sql: String,
    /// How to print the result.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    format: Format,
    /// Seconds after which the database ends the statement (0: no limit); the service's is 10.
    #[arg(long, value_name = "SECS", default_value_t = 60.0)]
    time_limit: f64,
    #[command(flatten)]
    db: DbArg,
}

pub fn query(args: QueryArgs) -> anyhow::Result<()> {
    let location = &args.db.location;
    if !location.contains("://") && !Path::new(location).exists() {
        anyhow::bail!("{location}: no results database here (run `evovis submit` or `evovis run` first, or pass --db)");
    }
    let time_limit = std::time::Duration::try_from_secs_f64(args.time_limit).map_err(|_| {
        anyhow::anyhow!(
            "--time-limit {}: give seconds, 0 or more (0: no limit)",
            args.time_limit
        )
    })?;
    let (table_, _) =
        Database::open_read_only(location)?.query_limited(&args.sql, usize::MAX, time_limit)?;
    let cells = |r: &[db::Value]| r.iter().map(|v| v.to_string()).collect::<Vec<_>>();
    match args.format {
        Format::Json => {
            let rows: Vec<serde_json::Map<String, serde_json::Value>> = table_
                .rows
                .iter()
                .map(|r| {
                    table_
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
        Format::Csv => print!("{}", table_.to_csv()?),
        Format::Table => {
            let rows: Vec<Vec<String>> = table_.rows.iter().map(|r| cells(r)).collect();
            print!("{}", table(&table_.columns, &rows))
        }
    }
    Ok(())
}
