//! The evolver on real datasets, in figures a user can compare with a Python CGP-IP.
//!
//! `cargo bench -p cli --bench evolver` reads the datasets in `EVOVIS_BENCH_DATASETS` (a
//! folder of dataset folders; `../shared/datasets` beside the checkout when it exists), or
//! else generates the two synthetic ones (red mug, grey on grey). For each it prints:
//! - (a) individual×image evaluations per second at a Python CGP-IP's settings (30 nodes,
//!   λ = 4, one lineage, no relit copies, every image fitted), counting the offspring skipped
//!   as identical and the images spared by early rejection as the evaluations they replace,
//!   and the share of offspring that were identical, rejected early, or evaluated in full;
//! - (b) test MCC after `EVOVIS_BENCH_SECS` seconds (default 6, the short end of what a
//!   Python CGP-IP's 300-generation run takes on these datasets) of `evovis evolve` with its
//!   defaults, seeds 1–3;
//! - (c) generations per second late in evolution (after 1,500 generations) with early
//!   rejection and without, from the same checkpoint, and whether the two runs agree.

use cgp::{Evolution, Sample, Settings, Shape};
use experiments::Dataset;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

fn python_like(generations: u64, early_rejection: bool) -> Settings {
    Settings {
        shape: Shape {
            nodes: 30,
            levels_back: 30,
            ..Default::default()
        },
        islands: 1,
        lambda: 4,
        generations,
        target_fitness: 2.0,
        early_rejection,
        ..Settings::default()
    }
}

fn datasets() -> Vec<(String, Option<PathBuf>, Dataset)> {
    let folder = std::env::var_os("EVOVIS_BENCH_DATASETS")
        .map(PathBuf::from)
        .or_else(|| {
            let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/datasets");
            shared.is_dir().then_some(shared)
        });
    if let Some(folder) = folder {
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(&folder)
            .unwrap_or_else(|e| panic!("{}: {e}", folder.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        return dirs
            .into_iter()
            .map(|d| {
                let data = Dataset::load(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
                (data.name.clone(), Some(d), data)
            })
            .collect();
    }
    use experiments::data::synthetic::{dataset, Palette, Recipe};
    [Palette::RedMug, Palette::GreyOnGrey]
        .into_iter()
        .map(|palette| {
            let data = dataset(
                Recipe {
                    palette,
                    ..Default::default()
                },
                0,
            )
            .unwrap();
            (data.name.clone(), None, data)
        })
        .collect()
}

fn main() {
    let bin = env!("CARGO_BIN_EXE_evovis");
    let secs: f64 = std::env::var("EVOVIS_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(6.0);
    for (name, dir, data) in datasets() {
        let train: Vec<Sample> = data.train.samples().unwrap();
        let test: Vec<Sample> = data.test.samples().unwrap();
        println!(
            "\n{name}: {} train, {} test images",
            train.len(),
            test.len()
        );

        // (a) Evaluations per second at a Python CGP-IP's settings.
        let mut run = Evolution::new(&train, python_like(300, true), 1).unwrap();
        let t = Instant::now();
        run.run(|_| true);
        let wall = t.elapsed().as_secs_f64();
        let spared = run.spared();
        let n = train.len() as u64;
        let offspring = 300 * 4;
        let identical = spared.identical / n;
        let rejected = spared.rejected_offspring;
        let done = run.evaluations() + spared.rejected + spared.identical;
        println!(
            "(a) 300 generations, 30 nodes, λ=4, 1 lineage: {wall:.2} s, {:.0} evaluations/s counting spared ones ({:.0} computed/s); offspring: {:.0}% identical, {:.0}% rejected early, {:.0}% evaluated in full; test MCC {:.3}",
            done as f64 / wall,
            run.evaluations() as f64 / wall,
            100.0 * identical as f64 / offspring as f64,
            100.0 * rejected as f64 / offspring as f64,
            100.0 * (offspring - identical - rejected) as f64 / offspring as f64,
            cgp::evaluate(run.best(), &test).mcc()
        );

        // (b) Quality at equal wall time, through the command a user runs.
        if let Some(dir) = &dir {
            let mut scores = Vec::new();
            for seed in 1..=3 {
                let out = std::env::temp_dir().join(format!("evovis-bench-{name}-{seed}"));
                let o = Command::new(bin)
                    .args([
                        "evolve",
                        dir.to_str().unwrap(),
                        "--time-budget",
                        &secs.to_string(),
                    ])
                    .args(["--generations", "1000000", "--seed", &seed.to_string()])
                    .args(["--out", out.to_str().unwrap()])
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
                let d: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(out.join("detector.json")).unwrap(),
                )
                .unwrap();
                scores.push(d["test"]["mcc"].as_f64().unwrap());
            }
            let mut sorted = scores.clone();
            sorted.sort_by(f64::total_cmp);
            println!(
                "(b) {secs} s of `evovis evolve` (defaults): test MCC seeds 1/2/3 {:.3} / {:.3} / {:.3}, median {:.3}",
                scores[0], scores[1], scores[2], sorted[1]
            );
        }

        // (c) Early rejection late in evolution: the same checkpoint continued both ways.
        let mut warm = Evolution::new(&train, python_like(1500, true), 2).unwrap();
        warm.run(|_| true);
        let checkpoint = warm.checkpoint();
        let timed = |on: bool| {
            let mut c = checkpoint.clone();
            c.settings = python_like(1800, on);
            let mut run = Evolution::resume(&train, c).unwrap();
            let t = Instant::now();
            run.run(|_| true);
            (300.0 / t.elapsed().as_secs_f64(), run.checkpoint().parents)
        };
        let (off, off_parents) = timed(false);
        let (on, on_parents) = timed(true);
        println!(
            "(c) generations 1500–1800: {on:.0} generations/s with early rejection, {off:.0} without: {:.2}x; same parents: {}",
            on / off,
            on_parents == off_parents
        );
    }
}
