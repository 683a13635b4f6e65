//! Evaluation speed, printed as figures and as ratios against baselines run in this process.
//!
//! `cargo bench -p cgp` prints:
//! - individual×image evaluations per second of a fixed 20-step genome over 10 images, at
//!   128×128 and 320×240;
//! - the evaluator's overhead: its time divided by the time of the same OpenCV calls written out
//!   by hand with preallocated outputs (the floor any interpreter of this function set has);
//! - offspring evaluation with the parent's images reused, against evaluation from scratch;
//! - what each function costs per call (the shape-aware ones marked `*`);
//! - generations per second of a real run, and of the same run with the shape-aware functions
//!   in the set ([`cgp::FunctionSet::Shape`]) as a ratio to the classic set's.
//!
//! Each figure is the median of several timed repetitions after a warm-up.

use cgp::functions::Function as F;
use cgp::{Evolution, Genome, Node, Plane, Program, Sample, Settings, Shape};
use opencv::core::{self, Mat, Point, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn image(w: i32, h: i32, seed: u64) -> (Mat, Mat) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    for b in m.data_bytes_mut().unwrap() {
        *b = rng.random_range(40..140);
    }
    let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
    let c = Point::new(
        rng.random_range(w / 4..3 * w / 4),
        rng.random_range(h / 4..3 * h / 4),
    );
    imgproc::circle(
        &mut m,
        c,
        h / 6,
        Scalar::new(40.0, 40.0, 220.0, 0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    imgproc::circle(
        &mut mask,
        c,
        h / 6,
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    (m, mask)
}

fn node(function: F, a: usize, b: usize, real: f64, i0: i32) -> Node {
    Node {
        function,
        inputs: [a, b],
        real,
        ints: [i0, 0],
        gabor: [0.3, 0.2],
    }
}

/// The fixed genome: 20 pixel steps in a chain, each reading the step before (and an input or an
/// earlier step where it takes two images). Address 7 + i is node i.
fn fixed_genome() -> Genome {
    let n = |i: usize| 7 + i;
    Genome {
        nodes: vec![
            node(F::Gaussian, 0, 0, 0.0, 1),         // 0  gaussian 5x5 of R
            node(F::AbsDiff, n(0), 1, 0.0, 0),       // 1  |. - G|
            node(F::Median, n(1), 0, 0.0, 0),        // 2  median 3
            node(F::Add, n(2), 6, 0.0, 0),           // 3  + grey
            node(F::Threshold, n(3), 0, 0.2, 0),     // 4  > 153
            node(F::Erode, n(4), 0, 0.0, 0),         // 5  erode rect 3
            node(F::Dilate, n(5), 0, 0.0, 1),        // 6  dilate rect 5
            node(F::BoxBlur, n(6), 0, 0.0, 0),       // 7  box 3
            node(F::Max, n(7), 2, 0.0, 0),           // 8  max with B
            node(F::Min, n(8), n(1), 0.0, 0),        // 9  min with node 1
            node(F::Average, n(9), 4, 0.0, 0),       // 10 average with S
            node(F::Invert, n(10), 0, 0.0, 0),       // 11 255 - .
            node(F::AddConst, n(11), 0, -0.1, 0),    // 12 - 25
            node(F::SobelX, n(12), 0, 0.0, 0),       // 13 |d/dx| 3x3
            node(F::Subtract, n(13), n(12), 0.0, 0), // 14 saturating subtract
            node(F::Canny, n(14), 0, -0.5, 0),       // 15 canny
            node(F::EqualizeHist, n(15), 0, 0.0, 0), // 16 equalise
            node(F::Normalize, n(16), 0, 0.0, 0),    // 17 min-max
            node(F::Close, n(17), 0, 0.0, 0),        // 18 close rect 3
            node(F::ThresholdInv, n(18), 0, 0.0, 0), // 19 <= 128
        ],
    }
}

/// The same 20 calls written out by hand, into preallocated images.
fn direct_calls(inputs: &[Plane], out: &mut [Mat; 20]) -> opencv::Result<()> {
    let x = |k: usize| inputs[k].mat();
    let none = core::no_array();
    let anchor = Point::new(-1, -1);
    let border = imgproc::morphology_default_border_value()?;
    let rect = |k| imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(k, k), anchor);
    let (k3, k5) = (rect(3)?, rect(5)?);
    let mut wide = Mat::default();
    let [o0, o1, o2, o3, o4, o5, o6, o7, o8, o9, o10, o11, o12, o13, o14, o15, o16, o17, o18, o19] =
        out;
    let gauss5 = imgproc::get_gaussian_kernel(5, 0.0, core::CV_32F)?;
    imgproc::sep_filter_2d(
        x(0),
        o0,
        -1,
        &gauss5,
        &gauss5,
        anchor,
        0.0,
        core::BORDER_REPLICATE,
    )?;
    core::absdiff(o0, x(1), o1)?;
    imgproc::median_blur(o1, o2, 3)?;
    core::add(o2, x(6), o3, &none, -1)?;
    imgproc::threshold(o3, o4, 153.0, 255.0, imgproc::THRESH_BINARY)?;
    imgproc::morphology_ex(
        o4,
        o5,
        imgproc::MORPH_ERODE,
        &k3,
        anchor,
        1,
        core::BORDER_REPLICATE,
        border,
    )?;
    imgproc::morphology_ex(
        o5,
        o6,
        imgproc::MORPH_DILATE,
        &k5,
        anchor,
        1,
        core::BORDER_REPLICATE,
        border,
    )?;
    imgproc::blur(o6, o7, Size::new(3, 3), anchor, core::BORDER_REPLICATE)?;
    core::max(o7, x(2), o8)?;
    core::min(o8, o1, o9)?;
    core::add_weighted(o9, 0.5, x(4), 0.5, 0.0, o10, -1)?;
    core::bitwise_not(o10, o11, &none)?;
    o11.convert_to(o12, -1, 1.0, -26.0)?;
    imgproc::sobel(
        o12,
        &mut wide,
        core::CV_32F,
        1,
        0,
        3,
        1.0,
        0.0,
        core::BORDER_REPLICATE,
    )?;
    core::convert_scale_abs(&wide, o13, 0.25, 0.0)?;
    core::subtract(o13, o12, o14, &none, -1)?;
    imgproc::canny(o14, o15, 64.0, 80.0, 3, false)?;
    imgproc::equalize_hist(o15, o16)?;
    core::normalize(o16, o17, 0.0, 255.0, core::NORM_MINMAX, -1, &none)?;
    imgproc::morphology_ex(
        o17,
        o18,
        imgproc::MORPH_CLOSE,
        &k3,
        anchor,
        1,
        core::BORDER_REPLICATE,
        border,
    )?;
    imgproc::threshold(o18, o19, 128.0, 255.0, imgproc::THRESH_BINARY_INV)?;
    Ok(())
}

/// Median seconds of `reps` timed runs of `f`, after one warm-up run.
fn median_secs(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[reps / 2]
}

fn samples(w: i32, h: i32, n: usize) -> Vec<Sample> {
    (0..n)
        .map(|i| {
            let (img, mask) = image(w, h, i as u64);
            Sample::new(&img, &mask).unwrap()
        })
        .collect()
}

fn main() {
    // One thread throughout: these are per-core figures, and OpenCV's pool stays off.
    opencv::core::set_num_threads(0).unwrap();
    let genome = fixed_genome();
    let program = Program::compile(&genome);
    assert_eq!(
        program.len(),
        20,
        "the fixed genome must have 20 active steps"
    );
    let python_best = 1200.0;
    println!("Evaluation of a fixed 20-step genome over 10 images, one core (best of 3 interleaved medians of 15 runs)");
    println!(
        "{:>9}  {:>12}  {:>14}  {:>10}  {:>16}",
        "size", "evals/s", "direct evals/s", "overhead", "vs Python 1,200/s"
    );
    for (w, h) in [(128, 128), (320, 240)] {
        let set = samples(w, h, 10);
        let run_evaluator = || {
            median_secs(15, || {
                for s in &set {
                    let images = program.run(&s.inputs, None);
                    std::hint::black_box(s.confusion(program.output_image(&s.inputs, &images)));
                }
            })
        };
        let run_direct = || {
            median_secs(15, || {
                for s in &set {
                    let mut out: [Mat; 20] = Default::default();
                    direct_calls(&s.inputs, &mut out).unwrap();
                    std::hint::black_box(s.confusion(&out[19]));
                }
            })
        };
        // Interleaved rounds, best of each: this machine's speed drifts between runs.
        let (mut evaluator, mut direct) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..3 {
            evaluator = evaluator.min(run_evaluator());
            direct = direct.min(run_direct());
        }
        let rate = set.len() as f64 / evaluator;
        println!(
            "{:>9}  {:>12.0}  {:>14.0}  {:>9.3}x  {:>15.1}x",
            format!("{w}x{h}"),
            rate,
            set.len() as f64 / direct,
            evaluator / direct,
            rate / python_best
        );
    }

    // Reuse: mutants of a random parent evaluated with and without the parent's images.
    let set = samples(128, 128, 10);
    let shape = Shape::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let parent = Genome::random(shape, &mut rng);
    let parent_program = Program::compile(&parent);
    let parent_images: Vec<_> = set
        .iter()
        .map(|s| parent_program.run(&s.inputs, None))
        .collect();
    let mutants: Vec<Program> = (0..200)
        .map(|_| Program::compile(&parent.mutated(shape, 0.1, &mut rng)))
        .collect();
    let reuse: Vec<Vec<bool>> = mutants
        .iter()
        .map(|m| m.reuse_from(&parent_program))
        .collect();
    let scratch = median_secs(5, || {
        for m in &mutants {
            for s in &set {
                std::hint::black_box(m.run(&s.inputs, None));
            }
        }
    });
    let reused = median_secs(5, || {
        for (m, r) in mutants.iter().zip(&reuse) {
            for (s, p) in set.iter().zip(&parent_images) {
                std::hint::black_box(m.run(&s.inputs, Some((r, p))));
            }
        }
    });
    println!("\n200 mutants (rate 0.1) of a random 50-node parent over 10 images at 128x128");
    println!(
        "from scratch {:.1} ms, reusing the parent's images {:.1} ms: {:.2}x faster",
        scratch * 1e3,
        reused * 1e3,
        scratch / reused
    );

    // What each function costs, to see where evaluation time goes.
    let (img, _) = image(128, 128, 9);
    let inputs = cgp::prepare_inputs(&img).unwrap();
    let (a, b) = (inputs[0].mat(), inputs[6].mat());
    let p = cgp::Params {
        real: 0.2,
        i0: 2,
        i1: 1,
        freq: 0.3,
        orient: 0.2,
    };
    let mut costs: Vec<(f64, String)> = F::ALL
        .iter()
        .filter(|f| f.source().is_some())
        .map(|&f| {
            let secs = median_secs(9, || {
                for _ in 0..20 {
                    let mut out = Mat::default();
                    f.apply(a, b, &mut out, &f.canonical(p));
                    std::hint::black_box(out);
                }
            }) / 20.0;
            let marked = if f.is_shape() {
                format!("{}*", f.name())
            } else {
                f.name().to_string()
            };
            (secs * 1e6, marked)
        })
        .collect();
    costs.sort_by(|x, y| y.0.total_cmp(&x.0));
    println!("\nmicroseconds per call at 128x128 (i0 = 2, i1 = 1), slowest first (* shape-aware):");
    for row in costs.chunks(6) {
        println!(
            "  {}",
            row.iter()
                .map(|(us, n)| format!("{n} {us:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }

    // A real run on 10 images, single-threaded and on all cores; then with the shape-aware
    // functions, single-threaded, against the classic set in the same process.
    let set = samples(128, 128, 10);
    let mut classic_rate = None;
    for (threads, functions) in [
        (1, cgp::FunctionSet::Classic),
        (
            rayon::current_num_threads().max(1),
            cgp::FunctionSet::Classic,
        ),
        (1, cgp::FunctionSet::Shape),
    ] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let (secs, gens, evals) = pool.install(|| {
            let mut run = Evolution::new(
                &set,
                Settings {
                    generations: 300,
                    islands: 1,
                    target_fitness: 2.0,
                    shape: Shape {
                        functions,
                        ..Shape::default()
                    },
                    ..Settings::default()
                },
                1,
            )
            .unwrap();
            let t = Instant::now();
            run.run(|_| true);
            (
                t.elapsed().as_secs_f64(),
                run.generation(),
                run.evaluations(),
            )
        });
        let rate = evals as f64 / secs;
        // The classic set's single-threaded rate is the first row's.
        let classic = *classic_rate.get_or_insert(rate);
        let against = match functions {
            cgp::FunctionSet::Shape => format!(" ({:.2}x the classic set's)", rate / classic),
            cgp::FunctionSet::Classic => String::new(),
        };
        println!(
            "real run, 10 images 128x128, {threads} thread(s), {functions:?} set: {:.0} generations/s, {rate:.0} evaluations/s{against}",
            gens as f64 / secs,
        );
    }
}
