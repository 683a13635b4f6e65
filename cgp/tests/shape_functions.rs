//! The shape-aware functions do what their names say, on images drawn for each: regions kept
//! by area, roundness, aspect, solidity, size and place; holes filled; distances; Hough circles
//! and lines; watershed from markers. And the classic set is what it was.

use cgp::functions::{Function, Params};
use cgp::FunctionSet;
use opencv::core::{self, Mat, Point, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;

const P0: Params = Params {
    real: 0.0,
    i0: 0,
    i1: 0,
    freq: 0.0,
    orient: 0.0,
};

fn blank(w: i32, h: i32) -> Mat {
    Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap()
}

fn square(m: &mut Mat, x: i32, y: i32, w: i32, h: i32) {
    imgproc::rectangle(
        m,
        Rect::new(x, y, w, h),
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
}

fn disc(m: &mut Mat, x: i32, y: i32, r: i32, value: f64) {
    imgproc::circle(
        m,
        Point::new(x, y),
        r,
        Scalar::all(value),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
}

fn run(f: Function, a: &Mat, b: &Mat, p: Params) -> Mat {
    let mut out = Mat::default();
    f.apply(a, b, &mut out, &p);
    out
}

fn at(m: &Mat, x: i32, y: i32) -> u8 {
    *m.at_2d::<u8>(y, x).unwrap()
}

fn count(m: &Mat) -> i32 {
    core::count_non_zero(m).unwrap()
}

#[test]
fn the_classic_set_is_every_function_but_the_shape_aware_ones_in_the_old_order() {
    let classic = FunctionSet::Classic.members();
    assert!(classic.iter().all(|f| !f.is_shape()));
    let shape = FunctionSet::Shape.members();
    assert_eq!(
        &shape[..classic.len()],
        classic,
        "a classic gene indexes the same"
    );
    assert!(shape[classic.len()..].iter().all(|f| f.is_shape()));
    assert!(
        shape.len() >= classic.len() + 10,
        "{} shape functions",
        shape.len() - classic.len()
    );
    assert_eq!(FunctionSet::default(), FunctionSet::Classic);
}

#[test]
fn genomes_of_the_classic_set_never_draw_a_shape_function_and_those_of_the_shape_set_do() {
    use rand::SeedableRng;
    let mut shape = cgp::Shape::default();
    let draw = |shape: cgp::Shape, seed| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let genome = cgp::Genome::random(shape, &mut rng);
        let mutated = genome.mutated(shape, 0.5, &mut rng);
        genome
            .nodes
            .iter()
            .chain(&mutated.nodes)
            .filter(|n| n.function.is_shape())
            .count()
    };
    assert_eq!((0..20).map(|s| draw(shape, s)).sum::<usize>(), 0);
    shape.functions = FunctionSet::Shape;
    assert!((0..20).map(|s| draw(shape, s)).sum::<usize>() > 0);
}

#[test]
fn fill_holes_fills_a_ring() {
    let mut a = blank(40, 40);
    disc(&mut a, 20, 20, 12, 255.0);
    disc(&mut a, 20, 20, 6, 0.0);
    let out = run(Function::FillHoles, &a, &a, P0);
    assert_eq!(at(&out, 20, 20), 255, "the hole is filled");
    assert_eq!(at(&out, 2, 2), 0, "the background is not");
    assert!(count(&out) > count(&a));
}

#[test]
fn keep_area_keeps_the_regions_of_the_size_asked_for() {
    let mut a = blank(64, 64);
    square(&mut a, 4, 4, 4, 4); // 9 pixels of outline area (of 4096)
    square(&mut a, 30, 30, 20, 20); // 361
                                    // hi = 4096 / 2^3 = 512, lo = hi / 2^(1 + 2) = 64: only the big square.
    let out = run(Function::KeepArea, &a, &a, Params { i0: 2, i1: 3, ..P0 });
    assert_eq!((at(&out, 5, 5), at(&out, 40, 40)), (0, 255));
    // hi = 4096 / 2^8 = 16, lo = 16 / 2^2 = 4: only the small one.
    let out = run(Function::KeepArea, &a, &a, Params { i0: 1, i1: 8, ..P0 });
    assert_eq!((at(&out, 5, 5), at(&out, 40, 40)), (255, 0));
}

/// A disc (round, square-ish, solid), a thin bar (not round, elongated) and an L (not solid).
fn disc_bar_and_l() -> Mat {
    let mut a = blank(90, 60);
    disc(&mut a, 15, 15, 10, 255.0);
    square(&mut a, 40, 5, 40, 4);
    square(&mut a, 40, 25, 8, 30);
    square(&mut a, 40, 47, 30, 8);
    a
}

#[test]
fn keep_round_keeps_the_disc_and_its_opposite_the_rest() {
    let a = disc_bar_and_l();
    let round = run(Function::KeepRound, &a, &a, Params { real: 0.4, ..P0 }); // unit 0.7
    assert_eq!(
        (at(&round, 15, 15), at(&round, 60, 6), at(&round, 43, 40)),
        (255, 0, 0)
    );
    let rest = run(
        Function::KeepRound,
        &a,
        &a,
        Params {
            real: 0.4,
            i1: 1,
            ..P0
        },
    );
    assert_eq!(
        (at(&rest, 15, 15), at(&rest, 60, 6), at(&rest, 43, 40)),
        (0, 255, 255)
    );
}

#[test]
fn keep_aspect_tells_the_bar_from_the_disc() {
    let a = disc_bar_and_l();
    let squat = run(Function::KeepAspect, &a, &a, Params { real: 0.0, ..P0 }); // at least 0.5
    assert_eq!((at(&squat, 15, 15), at(&squat, 60, 6)), (255, 0));
    let long = run(
        Function::KeepAspect,
        &a,
        &a,
        Params {
            real: 0.0,
            i1: 1,
            ..P0
        },
    );
    assert_eq!((at(&long, 15, 15), at(&long, 60, 6)), (0, 255));
}

#[test]
fn keep_solid_drops_the_l() {
    let a = disc_bar_and_l();
    let solid = run(Function::KeepSolid, &a, &a, Params { real: 0.6, ..P0 }); // at least 0.8
    assert_eq!(
        (at(&solid, 15, 15), at(&solid, 60, 6), at(&solid, 43, 40)),
        (255, 255, 0)
    );
}

#[test]
fn largest_and_central_keep_one_region_each() {
    let mut a = blank(60, 60);
    square(&mut a, 2, 2, 14, 14);
    square(&mut a, 27, 27, 6, 6);
    let largest = run(Function::Largest, &a, &a, P0);
    assert_eq!((at(&largest, 8, 8), at(&largest, 30, 30)), (255, 0));
    let central = run(Function::Central, &a, &a, P0);
    assert_eq!((at(&central, 8, 8), at(&central, 30, 30)), (0, 255));
    assert_eq!(
        count(&run(Function::Largest, &blank(9, 9), &a, P0)),
        0,
        "nothing to keep"
    );
}

#[test]
fn distance_grows_towards_a_region_s_middle() {
    let mut a = blank(30, 30);
    square(&mut a, 5, 5, 11, 11);
    let out = run(Function::Distance, &a, &a, P0); // 4 per pixel
    assert_eq!(at(&out, 0, 0), 0);
    let (edge, middle) = (at(&out, 5, 10), at(&out, 10, 10));
    assert!((3..=5).contains(&edge), "edge {edge}");
    assert!(middle > 4 * edge, "middle {middle}, edge {edge}");
}

#[test]
fn hough_circles_finds_a_disc() {
    let mut a = blank(80, 80);
    disc(&mut a, 40, 40, 15, 220.0);
    let out = run(
        Function::HoughCircles,
        &a,
        &a,
        Params {
            real: -0.2,
            i0: 3,
            ..P0
        },
    );
    let mut both = Mat::default();
    core::bitwise_and(&out, &a, &mut both, &core::no_array()).unwrap();
    let mut either = Mat::default();
    core::bitwise_or(&out, &a, &mut either, &core::no_array()).unwrap();
    let iou = count(&both) as f64 / count(&either) as f64;
    assert!(iou > 0.7, "IoU {iou:.2} with the drawn disc");
}

#[test]
fn hough_lines_finds_a_line_and_nothing_far_from_it() {
    let mut a = blank(80, 60);
    imgproc::line(
        &mut a,
        Point::new(5, 10),
        Point::new(75, 50),
        Scalar::all(255.0),
        1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    let out = run(Function::HoughLines, &a, &a, Params { real: 0.0, ..P0 });
    assert_eq!(at(&out, 40, 30), 255, "on the line");
    assert_eq!(at(&out, 70, 5), 0, "far from it");
}

#[test]
fn watershed_grows_the_seed_to_its_region_s_edge() {
    // Dark left half, bright right half; one seed on the left, background marked at the
    // right; everything else unsure.
    let mut a = blank(40, 20);
    square(&mut a, 20, 0, 20, 20);
    let mut b = Mat::new_rows_cols_with_default(20, 40, core::CV_8UC1, Scalar::all(64.0)).unwrap();
    square(&mut b, 5, 8, 3, 3);
    imgproc::rectangle(
        &mut b,
        Rect::new(34, 8, 3, 3),
        Scalar::all(0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    let out = run(Function::Watershed, &a, &b, P0);
    assert_eq!(
        (at(&out, 12, 10), at(&out, 16, 3)),
        (255, 255),
        "the dark half"
    );
    assert_eq!(
        (at(&out, 25, 10), at(&out, 35, 15)),
        (0, 0),
        "not the bright one"
    );
    assert_eq!(at(&out, 0, 0), 0, "never the border");
}
