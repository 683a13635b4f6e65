//! Images the tests make themselves.
#![allow(dead_code)]

use opencv::core::{self, Mat, Scalar};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An image of uniform noise with `channels` channels.
pub fn noise(w: i32, h: i32, channels: i32, seed: u64) -> Mat {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = Mat::new_rows_cols_with_default(
        h,
        w,
        core::CV_MAKETYPE(core::CV_8U, channels),
        Scalar::all(0.0),
    )
    .unwrap();
    for b in m.data_bytes_mut().unwrap() {
        *b = rng.random();
    }
    m
}

/// Smooth blobs, a disc and a bar: uniform noise blurred and stretched to 0..=255, so that its
/// pixels above 127 form regions of many sizes and shapes (what the shape-aware functions are
/// for), with a disc and a line drawn on it.
pub fn blobs(w: i32, h: i32, seed: u64) -> Mat {
    let raw = noise(w, h, 1, seed);
    let (mut once, mut twice, mut out) = (Mat::default(), Mat::default(), Mat::default());
    let k = core::Size::new(5, 5);
    let anchor = core::Point::new(-1, -1);
    opencv::imgproc::blur(&raw, &mut once, k, anchor, core::BORDER_REFLECT).unwrap();
    opencv::imgproc::blur(&once, &mut twice, k, anchor, core::BORDER_REFLECT).unwrap();
    core::normalize(
        &twice,
        &mut out,
        0.0,
        255.0,
        core::NORM_MINMAX,
        -1,
        &core::no_array(),
    )
    .unwrap();
    // A disc and a bar for the Hough functions to find.
    let white = Scalar::all(255.0);
    let (cx, cy, r) = (w / 3, h / 2, w.min(h) / 4);
    opencv::imgproc::circle(
        &mut out,
        core::Point::new(cx, cy),
        r,
        white,
        -1,
        opencv::imgproc::LINE_8,
        0,
    )
    .unwrap();
    let (from, to) = (core::Point::new(0, h - 3), core::Point::new(w - 1, h - 8));
    opencv::imgproc::line(&mut out, from, to, white, 2, opencv::imgproc::LINE_8, 0).unwrap();
    out
}

/// `n` disc scenes of `w`×`h` as samples, the `i`-th drawn from `seed * 1000 + i`.
pub fn disc_samples(n: usize, seed: u64, w: i32, h: i32) -> Vec<cgp::Sample> {
    (0..n)
        .map(|i| {
            let (image, mask) = disc_scene(w, h, seed * 1000 + i as u64);
            cgp::Sample::new(&image, &mask).unwrap()
        })
        .collect()
}

/// A noisy table under varying light with a red disc (the object) and two distractors: a yellow
/// disc, as bright as the object in the red channel, and a blue square. Image (BGR) and mask.
pub fn disc_scene(w: i32, h: i32, seed: u64) -> (Mat, Mat) {
    use opencv::imgproc::{circle, rectangle, LINE_8};
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let light = rng.random_range(0.6..1.2);
    let mut image = Mat::default();
    noise(w, h, 3, seed)
        .convert_to(&mut image, -1, 0.5 * light, 60.0 * light)
        .unwrap();
    let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
    let place = |rng: &mut ChaCha8Rng| {
        core::Point::new(rng.random_range(0..w.max(1)), rng.random_range(0..h.max(1)))
    };
    let r = (h / 6).max(2);
    let colour = |b: f64, g: f64, r: f64| Scalar::new(b * light, g * light, r * light, 0.0);
    let yellow = place(&mut rng);
    circle(
        &mut image,
        yellow,
        r,
        colour(40.0, 200.0, 210.0),
        -1,
        LINE_8,
        0,
    )
    .unwrap();
    let blue = place(&mut rng);
    rectangle(
        &mut image,
        core::Rect::new(blue.x - r, blue.y - r, 2 * r, 2 * r),
        colour(200.0, 70.0, 40.0),
        -1,
        LINE_8,
        0,
    )
    .unwrap();
    let target = place(&mut rng);
    circle(
        &mut image,
        target,
        r,
        colour(40.0, 50.0, 210.0),
        -1,
        LINE_8,
        0,
    )
    .unwrap();
    circle(&mut mask, target, r, Scalar::all(255.0), -1, LINE_8, 0).unwrap();
    // Sensor noise over everything, the object included.
    let mut noisy = Mat::default();
    let grain = noise(w, h, 3, seed ^ 0x5eed);
    core::add_weighted(&image, 1.0, &grain, 0.12, -15.0, &mut noisy, -1).unwrap();
    (noisy, mask)
}

pub fn is_binary(m: &Mat) -> bool {
    m.data_bytes().unwrap().iter().all(|&v| v == 0 || v == 255)
}
