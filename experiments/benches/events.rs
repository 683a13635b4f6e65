//! Arsenio's segmentations per minute at 128×128 (the paper: more than 400 in under a minute),
//! against plain frame differencing of the same frames in the same process.
//!
//! `cargo bench -p experiments --bench events` films one push at a lone box with 128×128 eyes
//! (MuJoCo, 25 frames a second), then times, over the film's frames, (a) a whole segmentation:
//! motion masks, contact and release events, and the poke's mask (`discovery::events`), and
//! (b) the motion masks alone, the least any method working from frame differences does. It
//! prints both rates and their ratio.

use experiments::data::collect::Session;
use experiments::data::frame::Eye;
use experiments::papers::trials::pile;
use experiments::perception::events::{events, motion_masks, poke_mask, Event, EventSettings};
use experiments::perception::push_strategy::Push;
use nalgebra::{Point3, Vector3};
use std::time::Instant;

fn main() {
    let mut spec = pile(1, 1).unwrap();
    spec.view.width = 128;
    spec.view.height = 128;
    let mut session = Session::new(&spec, 1).unwrap();
    // The lone box stands at the table's centre, at most 3 cm to a side: pushed along +x
    // from 3.5 cm behind its centre.
    let push = Push {
        contact: Point3::new(-0.035, 0.0, 0.03),
        direction: Vector3::x(),
        length: 0.08,
        approach: 0.03,
    };
    let film = session.film_push(&push, Eye::RightEye).unwrap();
    let settings = EventSettings {
        fps: film.fps,
        ..EventSettings::default()
    };
    let found = events(&motion_masks(&film.frames, &settings).unwrap(), &settings).unwrap();
    let touching = film
        .touching
        .iter()
        .position(|&t| t)
        .zip(film.touching.iter().rposition(|&t| t));
    println!(
        "a filmed push at 128x128: {} frames, MuJoCo touching {touching:?}, events {found:?}",
        film.frames.len()
    );
    let segmentation = || {
        let masks = motion_masks(&film.frames, &settings).unwrap();
        let found = events(&masks, &settings).unwrap();
        // The first contact and the release after it; MuJoCo's touch where none is seen, so
        // that the mask's work is timed either way.
        let contact = found.iter().find_map(|e| match e {
            Event::Contact { frame } => Some(*frame),
            _ => None,
        });
        let release = found.iter().find_map(|e| match e {
            Event::Release { frame } if Some(*frame) > contact => Some(*frame),
            _ => None,
        });
        let (c, r) = match (contact, release, touching) {
            (Some(c), Some(r), _) => (c, r),
            (_, _, Some((c, r))) => (c, r),
            _ => (1, film.frames.len()),
        };
        std::hint::black_box(poke_mask(&masks, c, r, &settings).unwrap());
    };
    let differencing = || {
        std::hint::black_box(motion_masks(&film.frames, &settings).unwrap());
    };
    let per_minute = |f: &dyn Fn()| {
        let rounds = 20;
        let t = Instant::now();
        for _ in 0..rounds {
            f();
        }
        60.0 * rounds as f64 / t.elapsed().as_secs_f64()
    };
    segmentation(); // warm-up
                    // Interleaved rounds, best of each: this machine's speed drifts between runs.
    let (mut ours, mut bare) = (0.0f64, 0.0f64);
    for _ in 0..3 {
        ours = ours.max(per_minute(&segmentation));
        bare = bare.max(per_minute(&differencing));
    }
    println!(
        "{:>28}  {:>10.0} a minute\n{:>28}  {:>10.0} a minute\n{:>28}  {:>10.2}",
        "segmentations (one a poke)",
        ours,
        "frame differencing alone",
        bare,
        "segmentation / differencing",
        ours / bare
    );
}
