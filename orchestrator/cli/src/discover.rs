//! `evovis discover`: Patten et al.'s experiment, discovery trials over clutter levels and push
//! strategies (`experiments::papers::trials`), with a table of F1 after each push (means with 95%
//! bootstrap intervals over seeds), the share of pushes that lost an object from view, a
//! chart per level, and the strategies compared paired by seed (`discover_paired`).
//!
//! Trials are independent simulations, so `--concurrency N` runs them in N processes (one
//! simulator each), every process taking every N-th trial; each appends its trials to a file
//! of its own, and the parent reads them all.

use anyhow::Context;
use experiments::papers::trials::{run_trial, DiscoverySpec, TrialSettings};
use experiments::perception::graph::PushEnd;
use experiments::perception::push_strategy::PushStrategy;
use indicatif::{ProgressBar, ProgressStyle};
use orchestrator::files::write_png;
use orchestrator::stats::bootstrap_mean;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct DiscoverArgs {
    /// A discovery spec (TOML), e.g. experiments/specs/discovery.toml.
    spec: PathBuf,
    /// Folder for trials.jsonl (one trial a line), f1_N_objects.png charts (with --events:
    /// events.json, the table's rows).
    #[arg(long, default_value = "runs/discover")]
    out: PathBuf,
    /// Processes to run trials in (each with its own simulator).
    #[arg(long, default_value_t = 1)]
    concurrency: usize,
    /// Run only every N-th trial from the K-th (K/N): what each of --concurrency's processes does.
    #[arg(long, hide = true)]
    shard: Option<String>,
    /// Also evolve a detector of the discovered target from each trial's `discovered` labels,
    /// and one from the oracle's masks of the same views, and score both on validation views.
    #[arg(long)]
    learn: bool,
    /// Generations of each of those evolutions.
    #[arg(long, default_value_t = 500)]
    learn_generations: u64,
    /// Print the table and draw the charts from the trials files already in --out, running
    /// nothing.
    #[arg(long)]
    report: bool,
    /// Instead of the strategies' trials: Schiebener's verification by rigid motion (stereo
    /// features on speckled piles), one trial per level and seed, and its table.
    #[arg(long)]
    verify: bool,
    /// Instead of the strategies' trials: each level and seed's first uncertainty push filmed,
    /// Arsenio's contact and release events detected in the frames, and their timing against
    /// MuJoCo's contacts: the table, and its rows in --out's events.json.
    #[arg(long, conflicts_with = "verify")]
    events: bool,
    /// The most pushes a verification trial makes (each hypothesis gets up to 3 of its own).
    #[arg(long, default_value_t = 12)]
    verify_pushes: usize,
}

/// What learning from a trial's discovered labels gave.
#[derive(Serialize, Deserialize)]
struct LearnedRecord {
    true_object: u8,
    training_views: usize,
    /// Of them, how many were mostly the true object.
    on_target: usize,
    label_mcc: f64,
    discovered_mcc: f64,
    oracle_mcc: f64,
}

/// One trial as written to the trials file.
#[derive(Serialize, Deserialize)]
struct TrialRecord {
    objects: usize,
    strategy: PushStrategy,
    seed: u64,
    f1: Vec<f64>,
    lost: Vec<usize>,
    /// Each push: contact (x, y, z) and direction (x, y), metres; null where none was found.
    pushes: Vec<Option<([f64; 3], [f64; 2])>>,
    #[serde(default)]
    learned: Option<LearnedRecord>,
    /// Each push: how far past its contact the hand went (metres), and the rule that ended it
    /// early, if one did (with the spec's `end_early`).
    #[serde(default)]
    travelled: Vec<f64>,
    #[serde(default)]
    ended: Vec<Option<PushEnd>>,
}

pub fn run(args: DiscoverArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.spec)
        .with_context(|| format!("{}: cannot read the spec", args.spec.display()))?;
    let spec = DiscoverySpec::from_toml(&text, &args.spec.display().to_string())?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    if args.verify {
        return crate::discover_checks::verify(&spec, args.verify_pushes);
    }
    if args.events {
        return crate::discover_checks::touches(&spec, &args.out);
    }
    if args.report {
        return report_stored(&spec, &args.out);
    }
    let mut all = Vec::new();
    for &objects in &spec.objects {
        for &strategy in &spec.strategies {
            for k in 0..spec.seeds {
                all.push((objects, strategy, spec.first_seed + k));
            }
        }
    }
    if let Some(shard) = &args.shard {
        let (k, n) = shard
            .split_once('/')
            .and_then(|(k, n)| Some((k.parse::<usize>().ok()?, n.parse::<usize>().ok()?)))
            .filter(|&(k, n)| k < n)
            .with_context(|| format!("--shard {shard}: expected K/N with K < N"))?;
        let mine: Vec<_> = all.iter().copied().skip(k).step_by(n).collect();
        let file = args.out.join(format!("trials_{k}.jsonl"));
        return run_trials(&spec, &mine, &args, &file, None);
    }
    let bar = ProgressBar::new(all.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} trials {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let n = args.concurrency.max(1);
    let files: Vec<PathBuf> = (0..n)
        .map(|k| args.out.join(format!("trials_{k}.jsonl")))
        .collect();
    for f in &files {
        // A fresh run: what an earlier run left is not this one's.
        let _ = std::fs::remove_file(f);
    }
    if n == 1 {
        run_trials(&spec, &all, &args, &files[0], Some(&bar))?;
    } else {
        run_in_processes(&args, &files, &bar)?;
    }
    bar.finish_and_clear();
    let mut trials = Vec::new();
    for f in &files {
        trials.extend(read_trials(f)?);
    }
    in_seed_order(&mut trials);
    report(&spec, &trials, &args.out)
}

/// `--report`: the report of the trials stored in `out` by earlier runs.
fn report_stored(spec: &DiscoverySpec, out: &Path) -> anyhow::Result<()> {
    let mut trials = Vec::new();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(out)
        .with_context(|| format!("{}: cannot read", out.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("trials_") && n.ends_with(".jsonl"))
        })
        .collect();
    entries.sort();
    anyhow::ensure!(
        !entries.is_empty(),
        "{}: no trials_*.jsonl to report",
        out.display()
    );
    for f in &entries {
        trials.extend(read_trials(f)?);
    }
    in_seed_order(&mut trials);
    report(spec, &trials, out)
}

/// The trials in `--concurrency` processes of this binary, each its shard into its file,
/// with the bar following the files.
fn run_in_processes(
    args: &DiscoverArgs,
    files: &[PathBuf],
    bar: &ProgressBar,
) -> anyhow::Result<()> {
    let n = files.len();
    let exe = std::env::current_exe().context("finding the evovis binary")?;
    let mut children = Vec::new();
    for k in 0..n {
        children.push(
            std::process::Command::new(&exe)
                .arg("discover")
                .arg(&args.spec)
                .arg("--out")
                .arg(&args.out)
                .args(["--shard", &format!("{k}/{n}")])
                .args(args.learn.then_some("--learn"))
                .args(["--learn-generations", &args.learn_generations.to_string()])
                .spawn()
                .context("starting a trial process")?,
        );
    }
    loop {
        let done: usize = files
            .iter()
            .map(|f| read_trials(f).map(|t| t.len()).unwrap_or(0))
            .sum();
        bar.set_position(done as u64);
        let mut running = false;
        for child in &mut children {
            if child.try_wait()?.is_none() {
                running = true;
            }
        }
        if !running {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    for (k, child) in children.iter_mut().enumerate() {
        let status = child.wait()?;
        anyhow::ensure!(
            status.success(),
            "trial process {k} of {n} failed ({status})"
        );
    }
    Ok(())
}

/// Trials in seed order, whichever process ran which: the bootstrap resamples by position, so
/// the intervals come out the same for any --concurrency.
fn in_seed_order(trials: &mut [TrialRecord]) {
    trials.sort_by_key(|t| (t.objects, t.strategy.name(), t.seed));
}

fn run_trials(
    spec: &DiscoverySpec,
    trials: &[(usize, PushStrategy, u64)],
    args: &DiscoverArgs,
    file: &Path,
    bar: Option<&ProgressBar>,
) -> anyhow::Result<()> {
    let settings = TrialSettings {
        pushes: spec.pushes,
        end_early: spec.end_early,
        eye_from: spec.eye_from,
        ..TrialSettings::default()
    };
    let mut out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(file)
        .with_context(|| format!("{}: cannot write", file.display()))?;
    for &(objects, strategy, seed) in trials {
        if let Some(bar) = bar {
            bar.set_message(format!(
                "{objects} objects, {}, seed {seed}",
                strategy.name()
            ));
        }
        let trial = run_trial(objects, strategy, seed, &settings).with_context(|| {
            format!(
                "the trial of {objects} objects, {}, seed {seed}",
                strategy.name()
            )
        })?;
        if args.learn {
            write_label_sheet(&trial, (objects, strategy, seed), &args.out)?;
        }
        let learned = if args.learn {
            let evolution = cgp::settings::Settings {
                generations: args.learn_generations,
                ..Default::default()
            };
            let pile = experiments::papers::trials::pile(objects, seed)?;
            orchestrator::discovered_detectors::learn_from_trial(&trial, &pile, &evolution, seed)
                .with_context(|| {
                    format!("learning from the trial of {objects} objects, seed {seed}")
                })?
                .map(|l| LearnedRecord {
                    true_object: l.true_object,
                    training_views: l.training_views,
                    on_target: l.on_target,
                    label_mcc: l.label_mcc,
                    discovered_mcc: l.discovered_mcc,
                    oracle_mcc: l.oracle_mcc,
                })
        } else {
            None
        };
        let record = TrialRecord {
            learned,
            objects,
            strategy,
            seed,
            f1: trial.f1,
            lost: trial.lost,
            travelled: trial.travelled,
            ended: trial.ended,
            pushes: trial
                .pushes
                .iter()
                .map(|p| {
                    p.map(|p| {
                        (
                            [p.contact.x, p.contact.y, p.contact.z],
                            [p.direction.x, p.direction.y],
                        )
                    })
                })
                .collect(),
        };
        writeln!(out, "{}", serde_json::to_string(&record)?)?;
        out.flush()?;
        if let Some(bar) = bar {
            bar.inc(1);
        }
    }
    Ok(())
}

/// What the discovered labels look like: each view's mask over the oracle's mask of the
/// object it mostly is (hits green, false alarms red, misses cyan), as a picture in `out`.
fn write_label_sheet(
    trial: &experiments::papers::trials::Trial,
    (objects, strategy, seed): (usize, PushStrategy, u64),
    out: &Path,
) -> anyhow::Result<()> {
    let mut tiles = Vec::new();
    for (k, v) in trial.views.iter().enumerate() {
        let truth = experiments::data::collect::mask_of(&v.view.labels, v.true_object)?;
        tiles.push((
            format!("after {k} pushes"),
            detectors::picture::overlay(&v.view.image, &v.mask, &truth)?,
        ));
    }
    let refs: Vec<(&str, &opencv::core::Mat)> =
        tiles.iter().map(|(n, m)| (n.as_str(), m)).collect();
    let title = format!(
        "discovered labels: {objects} objects, {}, seed {seed}",
        strategy.name()
    );
    let sheet = detectors::picture::image_grid(&title, &refs, 4)?;
    write_png(
        &out.join(format!("labels_{objects}_{}_{seed}.png", strategy.name())),
        &sheet,
    )?;
    Ok(())
}

fn read_trials(file: &Path) -> anyhow::Result<Vec<TrialRecord>> {
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("{}: cannot read", file.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).with_context(|| format!("{}: line {}", file.display(), i + 1))
        })
        .collect()
}

/// The table (F1 after each push, per level and strategy), the lost share, and the charts.
fn report(spec: &DiscoverySpec, trials: &[TrialRecord], out: &Path) -> anyhow::Result<()> {
    println!(
        "{}: Patten's F1 after 0..{} pushes, mean [95% bootstrap interval] over seeds",
        spec.name, spec.pushes
    );
    let mut header = format!("{:>7}  {:<16}", "objects", "strategy");
    for k in 0..=spec.pushes {
        header += &format!("  {:>22}", format!("after {k}"));
    }
    println!("{header}  {:>10}  {:>14}", "lost/push", "ended early");
    for &objects in &spec.objects {
        let mut series: Vec<(String, Vec<(f64, f64)>, Vec<(f64, f64, f64)>)> = Vec::new();
        for &strategy in &spec.strategies {
            let these: Vec<&TrialRecord> = trials
                .iter()
                .filter(|t| t.objects == objects && t.strategy == strategy)
                .collect();
            if these.is_empty() {
                continue;
            }
            let mut line = format!("{objects:>7}  {:<16}", strategy.name());
            let (mut means, mut band) = (Vec::new(), Vec::new());
            for k in 0..=spec.pushes {
                let values: Vec<f64> = these.iter().filter_map(|t| t.f1.get(k).copied()).collect();
                match bootstrap_mean(&values, 0.95) {
                    Some(i) => {
                        line += &format!(
                            "  {:>22}",
                            format!("{:.3} [{:.3}, {:.3}]", i.mean, i.lo, i.hi)
                        );
                        means.push((k as f64, i.mean));
                        band.push((k as f64, i.lo, i.hi));
                    }
                    None => line += &format!("  {:>22}", "-"),
                }
            }
            let pushes: usize = these
                .iter()
                .map(|t| t.pushes.iter().flatten().count())
                .sum();
            let losing: usize = these
                .iter()
                .map(|t| {
                    t.lost.windows(2).filter(|w| w[1] > w[0]).count()
                        + usize::from(t.lost.first() > Some(&0))
                })
                .sum();
            // Pushes a rule ended, and the mean length of all pushes made (cm).
            let ended = these
                .iter()
                .map(|t| t.ended.iter().flatten().count())
                .sum::<usize>();
            let lengths: Vec<f64> = these
                .iter()
                .flat_map(|t| t.pushes.iter().zip(&t.travelled))
                .filter(|(p, _)| p.is_some())
                .map(|(_, &d)| d)
                .collect();
            println!(
                "{line}  {:>10}  {:>14}",
                if pushes == 0 {
                    "-".into()
                } else {
                    format!("{:.2}", losing as f64 / pushes as f64)
                },
                if lengths.is_empty() {
                    "-".into()
                } else {
                    format!(
                        "{ended} ({:.1} cm)",
                        100.0 * lengths.iter().sum::<f64>() / lengths.len() as f64
                    )
                }
            );
            series.push((strategy.name().to_string(), means, band));
        }
        let refs: Vec<(&str, &[(f64, f64)], &[(f64, f64, f64)])> = series
            .iter()
            .map(|(n, m, b)| (n.as_str(), m.as_slice(), b.as_slice()))
            .collect();
        let chart = detectors::chart::banded_chart(
            &format!("{objects} touching objects: F1 by pushes (95% intervals)"),
            "pushes",
            "Patten's F1",
            &refs,
        )?;
        write_png(&out.join(format!("f1_{objects}_objects.png")), &chart)?;
    }
    compared(spec, trials, out)?;
    learned_table(spec, trials);
    println!(
        "trials in {}/trials_*.jsonl, charts f1_N_objects.png",
        out.display()
    );
    Ok(())
}

/// The strategies compared paired by seed (`discover_paired`).
fn compared(spec: &DiscoverySpec, trials: &[TrialRecord], out: &Path) -> anyhow::Result<()> {
    let paired: Vec<crate::discover_paired::Trial> = trials
        .iter()
        .map(|t| crate::discover_paired::Trial {
            objects: t.objects,
            strategy: t.strategy,
            seed: t.seed,
            f1: &t.f1,
        })
        .collect();
    crate::discover_paired::print(&spec.objects, &spec.strategies, spec.pushes, &paired, out)
}

/// Detectors of the discovered target against the oracle's, where trials learned.
fn learned_table(spec: &DiscoverySpec, trials: &[TrialRecord]) {
    let learned: Vec<(&TrialRecord, &LearnedRecord)> = trials
        .iter()
        .filter_map(|t| t.learned.as_ref().map(|l| (t, l)))
        .collect();
    if learned.is_empty() {
        return;
    }
    println!(
        "detectors of the discovered target: validation MCC, mean [95% interval] (on target: \
         training views whose discovered mask is mostly the target's true object; label MCC: \
         the discovered masks against that object's oracle masks)"
    );
    println!(
        "{:>7}  {:<16} {:>3}  {:>10}  {:>22}  {:>22}  {:>22}  {:>6}",
        "objects",
        "strategy",
        "n",
        "on target",
        "label MCC",
        "from discovered",
        "from oracle",
        "ratio"
    );
    for &objects in &spec.objects {
        for &strategy in &spec.strategies {
            let these: Vec<&LearnedRecord> = learned
                .iter()
                .filter(|(t, _)| t.objects == objects && t.strategy == strategy)
                .map(|(_, l)| *l)
                .collect();
            if these.is_empty() {
                continue;
            }
            let interval = |f: fn(&LearnedRecord) -> f64| {
                let values: Vec<f64> = these.iter().map(|l| f(l)).collect();
                bootstrap_mean(&values, 0.95).map_or("-".to_string(), |i| {
                    format!("{:.3} [{:.3}, {:.3}]", i.mean, i.lo, i.hi)
                })
            };
            let discovered: f64 = these.iter().map(|l| l.discovered_mcc).sum();
            let oracle: f64 = these.iter().map(|l| l.oracle_mcc).sum();
            let views: usize = these.iter().map(|l| l.training_views).sum();
            let on_target: usize = these.iter().map(|l| l.on_target).sum();
            println!(
                "{objects:>7}  {:<16} {:>3}  {:>10}  {:>22}  {:>22}  {:>22}  {:>6.3}",
                strategy.name(),
                these.len(),
                format!("{on_target} of {views}"),
                interval(|l| l.label_mcc),
                interval(|l| l.discovered_mcc),
                interval(|l| l.oracle_mcc),
                discovered / oracle
            );
        }
    }
}
