//! The simple baselines written as genomes compute exactly the baselines' masks, so evolution
//! that starts from one starts from the baseline itself.

mod common;

use cgp::{Genome, Program, Sample, Shape};
use detectors::baseline::{best_start, ColourBand, OtsuThreshold};
use detectors::Detector;
use opencv::core::{self, Mat, Scalar};
use opencv::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn base(shape: Shape, seed: u64) -> Genome {
    Genome::random(shape, &mut ChaCha8Rng::seed_from_u64(seed))
}

fn genome_mask(genome: &Genome, image: &Mat) -> Mat {
    Program::compile(genome).mask(&cgp::prepare_inputs(image).unwrap())
}

fn same(a: &Mat, b: &Mat) -> bool {
    let mut diff = Mat::default();
    core::absdiff(a, b, &mut diff).unwrap();
    core::count_non_zero(&diff).unwrap() == 0
}

/// A 16×16 image whose every channel takes every value 0..=255 (in a different order each).
fn every_value() -> Mat {
    let mut m = Mat::new_rows_cols_with_default(16, 16, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    for (i, px) in m.data_bytes_mut().unwrap().chunks_mut(3).enumerate() {
        px[0] = i as u8;
        px[1] = (255 - i) as u8;
        px[2] = (i * 7 % 256) as u8;
    }
    m
}

#[test]
fn every_band_as_a_genome_is_the_band() {
    let image = every_value();
    // The shortest genome and reach that hold a band, long ones, and a short reach in a long
    // genome: the pointer reaches any channel.
    let shapes = [
        Shape {
            nodes: 4,
            levels_back: 2,
            ..Default::default()
        },
        Shape {
            nodes: 30,
            levels_back: 30,
            ..Default::default()
        },
        Shape {
            nodes: 50,
            levels_back: 5,
            ..Default::default()
        },
    ];
    let mut compared = 0;
    for (k, shape) in shapes.into_iter().enumerate() {
        for channel in 0..cgp::INPUTS {
            for low in 0..=255u8 {
                for high in [low, low.saturating_add(9), low.saturating_add(100), 255] {
                    let band = ColourBand {
                        channel,
                        low,
                        high,
                        train_mcc: 0.0,
                    };
                    let genome = band.genome(&base(shape, k as u64), shape).unwrap();
                    genome.validate().unwrap();
                    assert!(
                        same(&genome_mask(&genome, &image), &band.mask(&image).unwrap()),
                        "{} in a genome of {shape:?}",
                        band.name()
                    );
                    compared += 1;
                }
            }
        }
    }
    assert_eq!(compared, 3 * 7 * 256 * 4);
    // Too short a genome, or too short a reach, holds no band.
    let band = ColourBand {
        channel: 0,
        low: 0,
        high: 9,
        train_mcc: 0.0,
    };
    for (nodes, levels_back) in [(3, 3), (10, 1)] {
        let shape = Shape {
            nodes,
            levels_back,
            ..Default::default()
        };
        assert!(band.genome(&base(shape, 0), shape).is_none(), "{shape:?}");
    }
}

#[test]
fn trained_baselines_as_genomes_give_their_masks_on_unseen_images() {
    let train: Vec<Sample> = (0..4)
        .map(|i| {
            let (image, mask) = common::scene(64, 48, 100 + i);
            Sample::new(&image, &mask).unwrap()
        })
        .collect();
    let band = ColourBand::train(&train).unwrap();
    let otsu = OtsuThreshold::train(&train).unwrap();
    let shape = Shape {
        nodes: 30,
        levels_back: 30,
        ..Default::default()
    };
    for object_above in [true, false] {
        let otsu = OtsuThreshold {
            object_above,
            ..otsu.clone()
        };
        let genome = otsu.genome(&base(shape, 3), shape).unwrap();
        for seed in 200..206 {
            let (image, _) = common::scene(64, 48, seed);
            assert!(
                same(&genome_mask(&genome, &image), &otsu.mask(&image).unwrap()),
                "{}",
                otsu.name()
            );
            let noise = common::noise(31, 17, seed);
            assert!(
                same(&genome_mask(&genome, &noise), &otsu.mask(&noise).unwrap()),
                "{}",
                otsu.name()
            );
        }
    }
    let genome = band.genome(&base(shape, 4), shape).unwrap();
    for seed in 200..206 {
        let (image, _) = common::scene(64, 48, seed);
        assert!(same(
            &genome_mask(&genome, &image),
            &band.mask(&image).unwrap()
        ));
    }
    // The start is the better of the two, and its genome scores what the baseline scored.
    let start = best_start(&train, &base(shape, 5), shape).unwrap().unwrap();
    assert_eq!(start.train_mcc, band.train_mcc.max(otsu.train_mcc));
    assert_eq!(cgp::evaluate(&start.genome, &train).mcc(), start.train_mcc);
}
