//! The discovery experiments that are not strategy trials (`evovis discover --verify` and
//! `--events`): Schiebener's verification by rigid motion, and Arsenio's contact and release
//! events against MuJoCo's contacts, each a trial per level and seed and a table. Apart from
//! `discover.rs` because they share nothing with its trials files, charts and learning.

use anyhow::Context;
use experiments::papers::trials::DiscoverySpec;
use indicatif::ProgressBar;
use orchestrator::stats::bootstrap_mean;

/// Schiebener's verification trials, one per level and seed, and their table.
pub fn verify(spec: &DiscoverySpec, pushes: usize) -> anyhow::Result<()> {
    let bar = ProgressBar::new(spec.objects.len() as u64 * spec.seeds);
    let mut rows = Vec::new();
    for &objects in &spec.objects {
        let mut trials = Vec::new();
        for k in 0..spec.seeds {
            let seed = spec.first_seed + k;
            bar.set_message(format!("{objects} objects, seed {seed}"));
            trials.push(
                experiments::papers::verification::run_verification(objects, seed, pushes)
                    .with_context(|| {
                        format!("the verification trial of {objects} objects, seed {seed}")
                    })?,
            );
            bar.inc(1);
        }
        rows.push((objects, trials));
    }
    bar.finish_and_clear();
    println!(
        "{}: Schiebener's verification, up to {pushes} pushes a trial (3 a hypothesis), {} seeds a level",
        spec.name, spec.seeds
    );
    println!(
        "{:>7}  {:>8}  {:>10}  {:>6}  {:>10}  {:>22}  {:>22}  {:>14}",
        "objects",
        "features",
        "hypotheses",
        "pushes",
        "unpushable",
        "objects verified",
        "pushes losing one",
        "false objects"
    );
    for (objects, trials) in rows {
        let share = |f: &dyn Fn(&experiments::papers::verification::Verification) -> f64| {
            let values: Vec<f64> = trials.iter().map(f).collect();
            bootstrap_mean(&values, 0.95).map_or("-".into(), |i| {
                format!("{:.2} [{:.2}, {:.2}]", i.mean, i.lo, i.hi)
            })
        };
        let pushes: usize = trials.iter().map(|t| t.pushes).sum();
        let losing: usize = trials.iter().map(|t| t.pushes_losing_an_object).sum();
        let mean = |f: &dyn Fn(&experiments::papers::verification::Verification) -> usize| {
            trials.iter().map(|t| f(t) as f64).sum::<f64>() / trials.len() as f64
        };
        println!(
            "{objects:>7}  {:>8.0}  {:>10.1}  {:>6}  {:>10.1}  {:>22}  {:>22}  {:>14}",
            mean(&|t| t.features),
            mean(&|t| t.hypotheses),
            pushes,
            mean(&|t| t.unpushable),
            share(&|t| t.verified_objects as f64 / t.objects as f64),
            if pushes == 0 {
                "-".to_string()
            } else {
                format!(
                    "{:.2} ({losing} of {pushes})",
                    losing as f64 / pushes as f64
                )
            },
            format!(
                "{:.2} a trial",
                trials.iter().map(|t| t.false_objects as f64).sum::<f64>() / trials.len() as f64
            ),
        );
    }
    Ok(())
}

/// Arsenio's events on filmed pushes, one per level and seed, against MuJoCo's contacts.
pub fn touches(spec: &DiscoverySpec) -> anyhow::Result<()> {
    use experiments::papers::touches::{run_touch_trial, TouchTrial};
    let bar = ProgressBar::new(spec.objects.len() as u64 * spec.seeds);
    println!(
        "{}: Arsenio's events on the first uncertainty push, filmed at 25 fps, {} seeds a level",
        spec.name, spec.seeds
    );
    println!(
        "{:>7}  {:>7}  {:>7}  {:>14}  {:>20}  {:>14}  {:>20}  {:>12}",
        "objects",
        "pushes",
        "touched",
        "contact found",
        "contact error",
        "release found",
        "release error",
        "events/push"
    );
    for &objects in &spec.objects {
        let mut trials: Vec<TouchTrial> = Vec::new();
        for k in 0..spec.seeds {
            let seed = spec.first_seed + k;
            bar.set_message(format!("{objects} objects, seed {seed}"));
            trials.push(
                run_touch_trial(objects, seed).with_context(|| {
                    format!("the filmed push of {objects} objects, seed {seed}")
                })?,
            );
            bar.inc(1);
        }
        let filmed: Vec<&TouchTrial> = trials.iter().filter(|t| t.frames > 0).collect();
        let touched: Vec<&TouchTrial> = filmed
            .iter()
            .copied()
            .filter(|t| t.touching.is_some())
            .collect();
        // Found: the first contact (and the release after it) within 3 frames (0.12 s) of
        // MuJoCo's first (last) touch; the error is the median over all, found or not.
        // The error as the median of the signed errors (negative: too early), in frames.
        let summary = |errors: Vec<i64>| -> (String, String) {
            let found = errors.iter().filter(|e| e.abs() <= 3).count();
            let mut sorted = errors.clone();
            sorted.sort_unstable();
            (
                format!("{found} of {}", touched.len()),
                sorted
                    .get(sorted.len() / 2)
                    .map_or("-".into(), |m| format!("{m:+} median, of {}", errors.len())),
            )
        };
        let (contacts, contact_error) =
            summary(touched.iter().filter_map(|t| t.contact_error()).collect());
        let (releases, release_error) =
            summary(touched.iter().filter_map(|t| t.release_error()).collect());
        let events: usize = filmed.iter().map(|t| t.events.len()).sum();
        // Above the live bar, which redraws below the row.
        bar.suspend(|| {
            println!(
                "{objects:>7}  {:>7}  {:>7}  {contacts:>14}  {contact_error:>20}  {releases:>14}  {release_error:>20}  {:>12}",
                filmed.len(),
                touched.len(),
                if filmed.is_empty() {
                    "-".to_string()
                } else {
                    format!("{:.1}", events as f64 / filmed.len() as f64)
                }
            )
        });
    }
    bar.finish_and_clear();
    Ok(())
}
