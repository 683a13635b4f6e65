//! Reading and writing the dataset layout, and the errors a user sees for a broken one.

use experiments::data::synthetic::{dataset, Palette, Recipe};
use experiments::{Dataset, DatasetError};
use std::fs;

fn small() -> Dataset {
    dataset(
        Recipe {
            width: 80,
            height: 60,
            train: 3,
            test: 2,
            ..Default::default()
        },
        7,
    )
    .unwrap()
}

#[test]
fn a_written_dataset_reads_back_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let original = small();
    original.write(dir.path()).unwrap();
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(back.train.len(), 3);
    assert_eq!(back.test.len(), 2);
    assert!(back.warnings.is_empty(), "{:?}", back.warnings);
    for (a, b) in original.train.images.iter().zip(&back.train.images) {
        use opencv::prelude::*;
        assert_eq!(a.name, b.name);
        assert_eq!(
            a.image.data_bytes().unwrap(),
            b.image.data_bytes().unwrap(),
            "PNG is lossless"
        );
        assert_eq!(a.mask.data_bytes().unwrap(), b.mask.data_bytes().unwrap());
    }
}

#[test]
fn generation_is_reproducible_from_the_seed() {
    use opencv::prelude::*;
    let (a, b) = (small(), small());
    for (x, y) in a.test.images.iter().zip(&b.test.images) {
        assert_eq!(x.image.data_bytes().unwrap(), y.image.data_bytes().unwrap());
    }
    let other = dataset(
        Recipe {
            width: 80,
            height: 60,
            train: 3,
            test: 2,
            ..Default::default()
        },
        8,
    )
    .unwrap();
    assert_ne!(
        a.train.images[0].image.data_bytes().unwrap(),
        other.train.images[0].image.data_bytes().unwrap()
    );
    // Every palette is a function of its seed, and every image has its target.
    for palette in [
        Palette::RedMug,
        Palette::GreyOnGrey,
        Palette::SameColour,
        Palette::Textured,
    ] {
        let make = || {
            let recipe = Recipe {
                width: 80,
                height: 60,
                train: 2,
                test: 1,
                palette,
            };
            dataset(recipe, 3).unwrap()
        };
        let (x, y) = (make(), make());
        for (p, q) in x.train.images.iter().zip(&y.train.images) {
            assert_eq!(p.image.data_bytes().unwrap(), q.image.data_bytes().unwrap());
            assert_eq!(p.mask.data_bytes().unwrap(), q.mask.data_bytes().unwrap());
            assert!(
                opencv::core::count_non_zero(&p.mask).unwrap() > 0,
                "{palette:?}"
            );
        }
    }
}

fn error_of(dir: &std::path::Path) -> String {
    match Dataset::load(dir) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("{} loaded", dir.display()),
    }
}

#[test]
fn broken_datasets_name_the_file_at_fault() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    small().write(root).unwrap();

    // A missing mask names the image and the mask it expected.
    fs::remove_file(root.join("train/masks/001.png")).unwrap();
    let e = error_of(root);
    assert!(
        e.contains("train/images/001.png") && e.contains("no mask"),
        "{e}"
    );

    // An unreadable mask names itself.
    fs::write(root.join("train/masks/001.png"), b"not a png").unwrap();
    let e = error_of(root);
    assert!(
        e.contains("train/masks/001.png") && e.contains("cannot be read"),
        "{e}"
    );

    // A mask of another size says both sizes.
    let small_mask = opencv::core::Mat::new_rows_cols_with_default(
        10,
        10,
        opencv::core::CV_8UC1,
        opencv::core::Scalar::all(0.0),
    )
    .unwrap();
    opencv::imgcodecs::imwrite(
        root.join("train/masks/001.png"),
        &small_mask,
        &opencv::core::Vector::new(),
    )
    .unwrap();
    let e = error_of(root);
    assert!(e.contains("10x10") && e.contains("80x60"), "{e}");

    // An empty image folder.
    for f in fs::read_dir(root.join("train/images")).unwrap() {
        fs::remove_file(f.unwrap().path()).unwrap();
    }
    let e = error_of(root);
    assert!(e.contains("no PNG images"), "{e}");

    assert!(matches!(
        Dataset::load(&root.join("nope")),
        Err(DatasetError::NoFolder(_))
    ));
}

#[test]
fn an_all_empty_mask_is_a_warning_not_an_error() {
    let dir = tempfile::tempdir().unwrap();
    small().write(dir.path()).unwrap();
    let empty = opencv::core::Mat::new_rows_cols_with_default(
        60,
        80,
        opencv::core::CV_8UC1,
        opencv::core::Scalar::all(0.0),
    )
    .unwrap();
    opencv::imgcodecs::imwrite(
        dir.path().join("test/masks/000.png"),
        &empty,
        &opencv::core::Vector::new(),
    )
    .unwrap();
    let d = Dataset::load(dir.path()).unwrap();
    assert_eq!(d.warnings.len(), 1);
    assert!(
        d.warnings[0].contains("test/masks/000.png"),
        "{:?}",
        d.warnings
    );
}
