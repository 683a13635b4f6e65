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

/// Arsenio's events on filmed pushes, one per level and seed, against MuJoCo's contacts: a
/// table, and its rows in `out/events.json`.
pub fn touches(spec: &DiscoverySpec, out: &std::path::Path) -> anyhow::Result<()> {
    use experiments::papers::touches::{run_touch_trial, TouchTrial};
    let bar = ProgressBar::new(spec.objects.len() as u64 * spec.seeds);
    println!(
        "{}: Arsenio's events on the first uncertainty push, filmed at 25 fps, {} seeds a level, seen in {}",
        spec.name,
        spec.seeds,
        <&str>::from(spec.events_seen)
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
    let mut rows = Vec::new();
    for &objects in &spec.objects {
        let mut trials: Vec<TouchTrial> = Vec::new();
        for k in 0..spec.seeds {
            let seed = spec.first_seed + k;
            bar.set_message(format!("{objects} objects, seed {seed}"));
            trials.push(
                run_touch_trial(objects, seed, spec.events_seen, spec.eye_from).with_context(
                    || format!("the filmed push of {objects} objects, seed {seed}"),
                )?,
            );
            bar.inc(1);
        }
        let row = EventsRow::of(objects, &trials);
        // Above the live bar, which redraws below the row.
        bar.suspend(|| row.print());
        rows.push(row);
    }
    bar.finish_and_clear();
    let file = out.join("events.json");
    orchestrator::files::write_atomic(&file, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    println!("wrote {}", file.display());
    Ok(())
}

/// One clutter level's events against MuJoCo's touches. Found: the first contact (and the
/// release after it) within 3 frames (0.12 s at 25 fps) of MuJoCo's first (last) touch; the
/// error is the median of the signed errors over all touched pushes, found or not, in frames
/// (negative: too early).
#[derive(serde::Serialize)]
struct EventsRow {
    objects: usize,
    /// Pushes filmed, and those in which MuJoCo saw the hand touch something.
    pushes: usize,
    touched: usize,
    contacts_found: usize,
    contact_error_frames: Option<i64>,
    contact_errors_frames: Vec<i64>,
    releases_found: usize,
    release_error_frames: Option<i64>,
    release_errors_frames: Vec<i64>,
    events_per_push: Option<f64>,
}

/// Errors within this many frames count as found.
const FOUND_WITHIN: i64 = 3;

impl EventsRow {
    fn of(objects: usize, trials: &[experiments::papers::touches::TouchTrial]) -> EventsRow {
        let filmed: Vec<_> = trials.iter().filter(|t| t.frames > 0).collect();
        let touched: Vec<_> = filmed
            .iter()
            .copied()
            .filter(|t| t.touching.is_some())
            .collect();
        let found = |errors: &[i64]| errors.iter().filter(|e| e.abs() <= FOUND_WITHIN).count();
        let median = |errors: &[i64]| {
            let mut sorted = errors.to_vec();
            sorted.sort_unstable();
            sorted.get(sorted.len() / 2).copied()
        };
        let contacts: Vec<i64> = touched.iter().filter_map(|t| t.contact_error()).collect();
        let releases: Vec<i64> = touched.iter().filter_map(|t| t.release_error()).collect();
        let events: usize = filmed.iter().map(|t| t.events.len()).sum();
        EventsRow {
            objects,
            pushes: filmed.len(),
            touched: touched.len(),
            contacts_found: found(&contacts),
            contact_error_frames: median(&contacts),
            releases_found: found(&releases),
            release_error_frames: median(&releases),
            events_per_push: (!filmed.is_empty()).then(|| events as f64 / filmed.len() as f64),
            contact_errors_frames: contacts,
            release_errors_frames: releases,
        }
    }

    fn print(&self) {
        let error = |median: Option<i64>, of: usize| {
            median.map_or("-".into(), |m| format!("{m:+} median, of {of}"))
        };
        println!(
            "{:>7}  {:>7}  {:>7}  {:>14}  {:>20}  {:>14}  {:>20}  {:>12}",
            self.objects,
            self.pushes,
            self.touched,
            format!("{} of {}", self.contacts_found, self.touched),
            error(self.contact_error_frames, self.contact_errors_frames.len()),
            format!("{} of {}", self.releases_found, self.touched),
            error(self.release_error_frames, self.release_errors_frames.len()),
            self.events_per_push
                .map_or("-".to_string(), |e| format!("{e:.1}")),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use experiments::papers::touches::TouchTrial;
    use experiments::perception::events::Event;

    fn trial(touching: Option<(usize, usize)>, events: Vec<Event>) -> TouchTrial {
        TouchTrial {
            objects: 3,
            seed: 1,
            frames: 100,
            touching,
            events,
        }
    }

    #[test]
    fn a_level_s_row_counts_events_within_three_frames_as_found() {
        let trials = [
            // Contact 2 frames late, release 10 early: one found, one not.
            trial(
                Some((40, 70)),
                vec![Event::Contact { frame: 42 }, Event::Release { frame: 60 }],
            ),
            // Contact 5 early; its release 3 late (found).
            trial(
                Some((40, 70)),
                vec![Event::Contact { frame: 35 }, Event::Release { frame: 73 }],
            ),
            // Nothing touched: filmed, not scored.
            trial(None, vec![Event::Contact { frame: 10 }]),
            // Not filmed at all.
            TouchTrial {
                frames: 0,
                ..trial(None, Vec::new())
            },
        ];
        let row = EventsRow::of(3, &trials);
        assert_eq!((row.pushes, row.touched), (3, 2));
        assert_eq!(row.contacts_found, 1);
        assert_eq!(row.contact_errors_frames, [2, -5]);
        assert_eq!(row.contact_error_frames, Some(2), "the upper median of two");
        assert_eq!(row.releases_found, 1);
        assert_eq!(row.release_errors_frames, [-10, 3]);
        assert_eq!(row.events_per_push, Some(5.0 / 3.0));
        let json = serde_json::to_value(&row).unwrap();
        assert_eq!(json["contacts_found"], 1);
        assert_eq!(json["objects"], 3);
    }
}
