//! `evovis report EXPERIMENT`: which actions helped, which strategies got furthest, as tables
//! and plots.

use crate::files::write_png;
use anyhow::Context;
use db::Database;
use detectors::picture::curve_chart;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct ReportArgs {
    /// An experiment's id or name.
    experiment: String,
    /// Folder for validation_mcc.png and fitness.png.
    #[arg(long, default_value = "runs/report")]
    out: PathBuf,
    #[command(flatten)]
    db: crate::queue::DbArg,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    print(&args.db.open()?, &args.experiment, &args.out)
}

/// Text columns padded to their widest cell; numbers right-aligned.
pub fn table(columns: &[String], rows: &[Vec<String>]) -> String {
    let widths: Vec<usize> = (0..columns.len())
        .map(|i| {
            rows.iter()
                .map(|r| r.get(i).map_or(0, |c| c.chars().count()))
                .chain([columns[i].chars().count()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let numeric = |c: &str| c.parse::<f64>().is_ok() || c.starts_with(['+', '-']);
    let line = |cells: &[String]| -> String {
        let parts: Vec<String> = cells
            .iter()
            .zip(&widths)
            .map(|(c, &w)| {
                if numeric(c) {
                    format!("{c:>w$}")
                } else {
                    format!("{c:<w$}")
                }
            })
            .collect();
        format!("{}\n", parts.join("  ").trim_end())
    };
    let mut out = line(columns);
    out.push_str(&line(
        &widths.iter().map(|&w| "-".repeat(w)).collect::<Vec<_>>(),
    ));
    for r in rows {
        out.push_str(&line(r));
    }
    out
}

fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

fn strings(cells: &[&str]) -> Vec<String> {
    cells.iter().map(|s| s.to_string()).collect()
}

/// Prints the per-action and per-strategy tables and writes the plots.
pub fn print(db: &Database, experiment: &str, out: &Path) -> anyhow::Result<()> {
    let (id, name) = db.experiment(experiment)?;
    let gains = db.action_gains(id)?;
    let curves = db.validation_curves(id)?;
    let jobs: Vec<db::Job> = db
        .jobs()?
        .into_iter()
        .filter(|j| j.experiment_id == id)
        .collect();
    let states: BTreeMap<&str, usize> = jobs.iter().fold(BTreeMap::new(), |mut m, j| {
        *m.entry(j.state.as_str()).or_default() += 1;
        m
    });
    let states: Vec<String> = states.iter().map(|(s, n)| format!("{n} {s}")).collect();
    println!(
        "\nexperiment {id} `{name}`: {} jobs ({})",
        jobs.len(),
        states.join(", ")
    );

    // Per action: the change in validation MCC each performance brought, over all jobs.
    let mut by_action: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for (_, action, gain) in &gains {
        by_action.entry(action).or_default().push(*gain);
    }
    let rows: Vec<Vec<String>> = by_action
        .iter()
        .map(|(a, g)| {
            let (m, sd) = mean_sd(g);
            let helped = g.iter().filter(|&&x| x > 0.0).count();
            vec![
                a.to_string(),
                g.len().to_string(),
                format!("{m:+.4}"),
                format!("{sd:.4}"),
                format!("{helped}/{}", g.len()),
            ]
        })
        .collect();
    println!(
        "\nvalidation MCC change per action (mean and sd over every time it was taken, all seeds)"
    );
    print!(
        "{}",
        table(
            &strings(&["action", "n", "mean change", "sd", "helped"]),
            &rows
        )
    );

    // Per strategy: validation MCC after k actions, mean ± sd over seeds.
    let strategy_of: BTreeMap<i64, &str> =
        jobs.iter().map(|j| (j.id, j.strategy.as_str())).collect();
    let mut by_strategy: BTreeMap<&str, BTreeMap<i64, Vec<f64>>> = BTreeMap::new();
    for (job, _, _, step, mcc) in &curves {
        if let Some(s) = strategy_of.get(job) {
            by_strategy
                .entry(s)
                .or_default()
                .entry(*step)
                .or_default()
                .push(*mcc);
        }
    }
    let max_step = curves.iter().map(|c| c.3).max().unwrap_or(0);
    let mut columns = strings(&["strategy", "jobs"]);
    columns.extend((0..=max_step).map(|k| format!("k={k}")));
    let rows: Vec<Vec<String>> = by_strategy
        .iter()
        .map(|(s, steps)| {
            let mut row = vec![
                s.to_string(),
                steps.get(&0).map_or(0, |v| v.len()).to_string(),
            ];
            row.extend((0..=max_step).map(|k| match steps.get(&k) {
                Some(v) if v.len() > 1 => {
                    let (m, sd) = mean_sd(v);
                    format!("{m:.3}±{sd:.3}")
                }
                Some(v) => format!("{:.3}", v[0]),
                None => "-".into(),
            }));
            row
        })
        .collect();
    println!("\nvalidation MCC after k actions (mean±sd over seeds; k=0 is the baseline)");
    print!("{}", table(&columns, &rows));

    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let series: Vec<(String, Vec<(f64, f64)>)> = by_strategy
        .iter()
        .map(|(s, steps)| {
            (
                s.to_string(),
                steps
                    .iter()
                    .map(|(k, v)| (*k as f64, mean_sd(v).0))
                    .collect(),
            )
        })
        .collect();
    write_chart(
        &out.join("validation_mcc.png"),
        &format!("{name}: validation MCC, mean over seeds"),
        "actions taken",
        &series,
    )?;
    let mut fitness: BTreeMap<(i64, String), Vec<(f64, f64)>> = BTreeMap::new();
    for (job, target, generation, f) in db.fitness_curves(id)? {
        fitness
            .entry((job, target))
            .or_default()
            .push((generation as f64, f));
    }
    let series: Vec<(String, Vec<(f64, f64)>)> = fitness
        .into_iter()
        .take(12)
        .map(|((job, target), s)| (format!("job {job} {target}"), s))
        .collect();
    write_chart(
        &out.join("fitness.png"),
        &format!("{name}: training MCC per generation"),
        "generation",
        &series,
    )?;
    println!(
        "\nwrote {0}/validation_mcc.png and {0}/fitness.png",
        out.display()
    );
    Ok(())
}

/// A line chart of named series, as a PNG.
fn write_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> anyhow::Result<()> {
    let refs: Vec<(&str, &[(f64, f64)])> = series
        .iter()
        .map(|(n, s)| (n.as_str(), s.as_slice()))
        .collect();
    write_png(path, &curve_chart(title, x_label, &refs)?)
}
