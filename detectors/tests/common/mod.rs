//! Images the tests make themselves.
#![allow(dead_code)]

use opencv::core::{self, Mat, Point, Scalar};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn noise(w: i32, h: i32, seed: u64) -> Mat {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    for b in m.data_bytes_mut().unwrap() {
        *b = rng.random();
    }
    m
}

pub fn scene(w: i32, h: i32, seed: u64) -> (Mat, Mat) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut img = Mat::default();
    noise(w, h, seed)
        .convert_to(&mut img, -1, 0.4, 50.0)
        .unwrap();
    let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
    let c = Point::new(rng.random_range(0..w), rng.random_range(0..h));
    opencv::imgproc::circle(
        &mut img,
        c,
        h / 5,
        Scalar::new(200.0, 60.0, 40.0, 0.0),
        -1,
        opencv::imgproc::LINE_8,
        0,
    )
    .unwrap();
    opencv::imgproc::circle(
        &mut mask,
        c,
        h / 5,
        Scalar::all(255.0),
        -1,
        opencv::imgproc::LINE_8,
        0,
    )
    .unwrap();
    (img, mask)
}
