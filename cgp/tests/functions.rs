//! Every function of the set keeps size and type for extreme genes and awkward image sizes, and
//! a handful do what their names say.

mod common;

use cgp::functions::{Function, Kind, Params};
use opencv::core::{self, Mat};
use opencv::prelude::*;

fn extreme_params() -> Vec<Params> {
    let mut all = Vec::new();
    for real in [-1.0, -0.3, 0.0, 1.0] {
        for i0 in [0, 7, 15] {
            for i1 in [0, 15] {
                for (freq, orient) in [(0.0, 0.0), (1.0, 1.0), (0.5, 0.25)] {
                    all.push(Params {
                        real,
                        i0,
                        i1,
                        freq,
                        orient,
                    });
                }
            }
        }
    }
    all
}

#[test]
fn every_pixel_function_keeps_size_and_type() {
    let sizes = [(1, 1), (2, 3), (5, 4), (33, 17), (64, 48)];
    for &f in Function::ALL {
        if matches!(
            f.kind(&Params {
                real: 0.0,
                i0: 0,
                i1: 0,
                freq: 0.0,
                orient: 0.0
            }),
            Kind::Pointer { .. }
        ) {
            continue;
        }
        for (seed, &(w, h)) in sizes.iter().enumerate() {
            let a = common::noise(w, h, 1, seed as u64);
            let b = common::noise(w, h, 1, seed as u64 + 100);
            for p in extreme_params() {
                let mut out = Mat::default();
                f.apply(&a, &b, &mut out, &p);
                assert_eq!(
                    (out.cols(), out.rows()),
                    (w, h),
                    "{} changed the size for {p:?}",
                    f.name()
                );
                assert_eq!(
                    out.typ(),
                    core::CV_8UC1,
                    "{} changed the type for {p:?}",
                    f.name()
                );
            }
        }
    }
}

#[test]
fn the_set_is_large_and_names_are_unique() {
    assert!(
        Function::ALL.len() >= 40,
        "only {} functions",
        Function::ALL.len()
    );
    let mut names: Vec<_> = Function::ALL.iter().map(|f| f.name()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), Function::ALL.len());
    for &f in Function::ALL {
        assert_eq!(Function::from_name(f.name()), Some(f));
        assert!(!f.doc().is_empty());
        let pointer = matches!(
            f.kind(&Params {
                real: 0.0,
                i0: 0,
                i1: 0,
                freq: 0.0,
                orient: 0.0
            }),
            Kind::Pointer { .. }
        );
        assert_eq!(
            f.source().is_none(),
            pointer,
            "{}: only pointer functions lack a body",
            f.name()
        );
    }
}

fn uniform(v: f64, w: i32, h: i32) -> Mat {
    Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, core::Scalar::all(v)).unwrap()
}

fn first_pixel(m: &Mat) -> u8 {
    *m.at_2d::<u8>(0, 0).unwrap()
}

fn run(f: Function, a: &Mat, b: &Mat, p: Params) -> Mat {
    let mut out = Mat::default();
    f.apply(a, b, &mut out, &p);
    out
}

const P0: Params = Params {
    real: 0.0,
    i0: 0,
    i1: 0,
    freq: 0.0,
    orient: 0.0,
};

#[test]
fn arithmetic_saturates() {
    let (a, b) = (uniform(200.0, 4, 4), uniform(100.0, 4, 4));
    assert_eq!(first_pixel(&run(Function::Add, &a, &b, P0)), 255);
    assert_eq!(first_pixel(&run(Function::Subtract, &b, &a, P0)), 0);
    assert_eq!(first_pixel(&run(Function::AbsDiff, &b, &a, P0)), 100);
    assert_eq!(first_pixel(&run(Function::Average, &a, &b, P0)), 150);
    assert_eq!(first_pixel(&run(Function::Invert, &a, &b, P0)), 55);
    assert_eq!(
        first_pixel(&run(Function::Sqrt, &uniform(255.0, 2, 2), &b, P0)),
        255
    );
    assert_eq!(
        first_pixel(&run(Function::AddConst, &a, &b, Params { real: 1.0, ..P0 })),
        255
    );
}

#[test]
fn thresholds_cut_at_the_level() {
    // real = 0 gives level 128.
    assert_eq!(
        first_pixel(&run(
            Function::Threshold,
            &uniform(129.0, 3, 3),
            &uniform(0.0, 3, 3),
            P0
        )),
        255
    );
    assert_eq!(
        first_pixel(&run(
            Function::Threshold,
            &uniform(127.0, 3, 3),
            &uniform(0.0, 3, 3),
            P0
        )),
        0
    );
    assert_eq!(
        first_pixel(&run(
            Function::ThresholdInv,
            &uniform(127.0, 3, 3),
            &uniform(0.0, 3, 3),
            P0
        )),
        255
    );
}

#[test]
fn shifts_move_pixels() {
    let mut a = uniform(0.0, 5, 5);
    *a.at_2d_mut::<u8>(2, 2).unwrap() = 255;
    let right = run(Function::ShiftRight, &a, &a, P0); // by 1 pixel
    assert_eq!(*right.at_2d::<u8>(2, 3).unwrap(), 255);
    assert_eq!(*right.at_2d::<u8>(2, 2).unwrap(), 0);
    let up = run(Function::ShiftUp, &a, &a, Params { i0: 1, ..P0 }); // by 2 pixels
    assert_eq!(*up.at_2d::<u8>(0, 2).unwrap(), 255);
}

#[test]
fn local_normalise_of_a_flat_image_is_mid_grey() {
    let out = run(
        Function::LocalNormalize,
        &uniform(90.0, 20, 20),
        &uniform(0.0, 20, 20),
        P0,
    );
    assert_eq!(first_pixel(&out), 128);
}

/// A function reads exactly the genes it declares: changing an undeclared gene never changes its
/// image (`canonical` zeroes it), and each declared gene changes it for some value.
#[test]
fn declared_genes_are_the_ones_that_matter() {
    let (noise, blobs) = (common::noise(40, 30, 1, 1), common::blobs(40, 30, 1));
    let b = common::noise(40, 30, 1, 2);
    let base = Params {
        real: 0.1,
        i0: 3,
        i1: 5,
        freq: 0.4,
        orient: 0.3,
    };
    let variants: [(&str, fn(Params) -> Params); 5] = [
        ("real", |p| Params { real: -0.7, ..p }),
        ("i0", |p| Params { i0: 10, ..p }),
        ("i1", |p| Params { i1: 12, ..p }),
        ("freq", |p| Params { freq: 0.9, ..p }),
        ("orient", |p| Params { orient: 0.8, ..p }),
    ];
    for &f in Function::ALL {
        if matches!(f.kind(&base), Kind::Pointer { .. }) {
            continue;
        }
        // Regions of noise are specks: a shape-aware function is shown blobs.
        let a = if f.is_shape() { &blobs } else { &noise };
        // Raw genes, not canonical ones: the body itself must ignore what it does not declare.
        let reference = run(f, a, &b, base);
        for (gene, change) in variants {
            let declared = f.canonical(change(base)) != f.canonical(base);
            let changed = run(f, a, &b, change(base));
            let same = changed.data_bytes().unwrap() == reference.data_bytes().unwrap();
            if !declared {
                assert!(
                    same,
                    "{} changed when undeclared gene {gene} changed",
                    f.name()
                );
            } else {
                // Declared genes must matter for some value (a few values are tried).
                let matters = !same
                    || [0.9, -0.2].iter().any(|&r| {
                        let mut p = change(base);
                        match gene {
                            "real" => p.real = r,
                            "i0" => p.i0 = 1,
                            "i1" => p.i1 = 1,
                            "freq" => p.freq = 0.05,
                            _ => p.orient = 0.55,
                        }
                        run(f, a, &b, p).data_bytes().unwrap() != reference.data_bytes().unwrap()
                    });
                assert!(matters, "{} declares gene {gene} but ignores it", f.name());
            }
        }
    }
}
