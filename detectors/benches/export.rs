//! Exported detectors against the interpreter, on the same genomes and images.
//!
//! `cargo bench -p detectors` times the compiled code of `tests/exported/generated.rs` (the
//! exporter's output) and the interpreter running the genome it came from, on 128×128 and
//! 320×240 images, one core, and prints their ratio. Both include splitting the image into its
//! channels and thresholding the mask.

#[allow(clippy::all, unused)]
mod generated {
    include!("../tests/exported/generated.rs");
}

use cgp::{Genome, Program};
use opencv::core::{self, Mat, Scalar};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn image(w: i32, h: i32, seed: u64) -> Mat {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    for b in m.data_bytes_mut().unwrap() {
        *b = rng.random();
    }
    m
}

fn median_secs(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

fn main() {
    opencv::core::set_num_threads(0).unwrap();
    println!(
        "exported vs interpreted, all {} test genomes, one core (median of 11 runs)",
        generated::GENOMES.len()
    );
    println!(
        "{:>9}  {:>14}  {:>14}  {:>22}",
        "size", "exported ms", "interpreted ms", "interpreted / exported"
    );
    for (w, h) in [(128, 128), (320, 240)] {
        let images: Vec<Mat> = (0..5).map(|i| image(w, h, i)).collect();
        let programs: Vec<Program> = generated::GENOMES
            .iter()
            .map(|j| Program::compile(&serde_json::from_str::<Genome>(j).unwrap()))
            .collect();
        let run_exported = || {
            median_secs(11, || {
                for detect in generated::DETECTORS {
                    for img in &images {
                        std::hint::black_box(detect(img).unwrap());
                    }
                }
            })
        };
        let run_interpreted = || {
            median_secs(11, || {
                for p in &programs {
                    for img in &images {
                        let inputs = cgp::prepare_inputs(img).unwrap();
                        std::hint::black_box(p.mask(&inputs));
                    }
                }
            })
        };
        // Interleaved rounds, best of each: this machine's speed drifts between runs.
        let (mut exported, mut interpreted) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..3 {
            exported = exported.min(run_exported());
            interpreted = interpreted.min(run_interpreted());
        }
        let n = (generated::GENOMES.len() * images.len()) as f64;
        println!(
            "{:>9}  {:>14.3}  {:>14.3}  {:>21.3}x",
            format!("{w}x{h}"),
            1e3 * exported / n,
            1e3 * interpreted / n,
            interpreted / exported
        );
    }
}
