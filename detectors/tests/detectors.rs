//! Detectors: baselines learn from a training split and generalise, masks are summarised
//! correctly, and broken detector files are rejected with the node and field named.

mod common;

use cgp::Sample;
use detectors::baseline::{ColourBand, ForestSettings, OtsuThreshold, PixelForest};
use detectors::{summarise, Detector, EvolvedCgp};
use opencv::core::{self, Mat, Rect, Scalar};
use opencv::prelude::*;

fn split(n: u64, from: u64) -> Vec<(Mat, Mat)> {
    (from..from + n).map(|i| common::scene(64, 48, i)).collect()
}

fn samples(images: &[(Mat, Mat)]) -> Vec<Sample> {
    images
        .iter()
        .map(|(i, m)| Sample::new(i, m).unwrap())
        .collect()
}

fn test_mcc(d: &dyn Detector, test: &[(Mat, Mat)]) -> f64 {
    test.iter()
        .map(|(img, mask)| {
            Sample::new(img, mask)
                .unwrap()
                .confusion_of_mask(&d.mask(img).unwrap())
        })
        .sum::<cgp::Confusion>()
        .mcc()
}

#[test]
fn baselines_learn_a_blue_disc_and_generalise() {
    let (train, test) = (split(6, 0), split(8, 100));
    let band = ColourBand::train(&samples(&train)).unwrap();
    let band_mcc = test_mcc(&band, &test);
    let otsu = OtsuThreshold::train(&samples(&train)).unwrap();
    let otsu_mcc = test_mcc(&otsu, &test);
    let forest = PixelForest::train(
        &samples(&train),
        ForestSettings {
            trees: 20,
            ..Default::default()
        },
    )
    .unwrap();
    let forest_mcc = test_mcc(&forest, &test);
    println!(
        "{}: {band_mcc:.3}; {}: {otsu_mcc:.3}; {}: {forest_mcc:.3}",
        band.name(),
        otsu.name(),
        forest.name()
    );
    // The disc is saturated blue on a dim, noisy table: a band and a forest find it. Otsu's
    // single global split is pulled into the table's wide noise instead (its known weakness,
    // shown here rather than asserted; see the next test for where it works).
    assert!(band_mcc > 0.95, "colour band {band_mcc}");
    assert!(forest_mcc > 0.9, "forest {forest_mcc}");
}

#[test]
fn otsu_separates_a_bright_object_from_a_flat_background() {
    let scene = |seed: u64| {
        let (_, mask) = common::scene(64, 48, seed);
        let mut img =
            Mat::new_rows_cols_with_default(48, 64, core::CV_8UC3, Scalar::all(70.0)).unwrap();
        img.set_to(&Scalar::new(220.0, 200.0, 180.0, 0.0), &mask)
            .unwrap();
        (img, mask)
    };
    let train: Vec<_> = (0..4).map(scene).collect();
    let test: Vec<_> = (10..16).map(scene).collect();
    let otsu = OtsuThreshold::train(&samples(&train)).unwrap();
    assert!(otsu.object_above);
    assert!(test_mcc(&otsu, &test) > 0.99, "{}", test_mcc(&otsu, &test));
}

#[test]
fn the_forest_is_reproducible_from_its_seed() {
    let train = samples(&split(3, 0));
    let settings = ForestSettings {
        trees: 5,
        ..Default::default()
    };
    let (a, b) = (
        PixelForest::train(&train, settings).unwrap(),
        PixelForest::train(&train, settings).unwrap(),
    );
    let img = &common::scene(64, 48, 50).0;
    assert_eq!(
        a.mask(img).unwrap().data_bytes().unwrap(),
        b.mask(img).unwrap().data_bytes().unwrap()
    );
}

#[test]
fn summaries_give_area_centroid_and_box() {
    let mut mask =
        Mat::new_rows_cols_with_default(40, 60, core::CV_8UC1, Scalar::all(0.0)).unwrap();
    opencv::imgproc::rectangle(
        &mut mask,
        Rect::new(10, 5, 20, 8),
        Scalar::all(255.0),
        -1,
        opencv::imgproc::LINE_8,
        0,
    )
    .unwrap();
    let s = summarise(&mask).unwrap();
    assert_eq!(s.area, 160);
    assert_eq!(s.bbox, Some((10, 5, 20, 8)));
    let (u, v) = s.centroid.unwrap();
    assert!((u - 19.5).abs() < 1e-9 && (v - 8.5).abs() < 1e-9, "{u} {v}");
    let empty =
        summarise(&Mat::new_rows_cols_with_default(4, 4, core::CV_8UC1, Scalar::all(0.0)).unwrap())
            .unwrap();
    assert_eq!((empty.area, empty.centroid, empty.bbox), (0, None, None));
}

/// A valid detector file, as `evovis evolve` writes it, to break in various ways.
fn valid_json() -> serde_json::Value {
    let genome = cgp::Genome::random(
        cgp::Shape {
            nodes: 5,
            levels_back: 5,
            ..Default::default()
        },
        &mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1),
    );
    let zero = cgp::Scores {
        mcc: 0.0,
        f1: 0.0,
        iou: 0.0,
        precision: 0.0,
        recall: 0.0,
    };
    let d = cgp::EvolvedDetector::new(
        genome,
        1,
        cgp::Settings::default(),
        0,
        cgp::StopReason::Generations,
        zero,
        None,
        vec![],
    );
    serde_json::from_str(&d.to_json()).unwrap()
}

fn load_error(value: &serde_json::Value) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.json");
    std::fs::write(&path, value.to_string()).unwrap();
    match EvolvedCgp::load(&path) {
        Ok(_) => panic!("loaded {value}"),
        Err(e) => {
            // The whole chain, as the CLI prints it (`{:#}`): the file, then what is wrong.
            let mut text = e.to_string();
            let mut source = std::error::Error::source(&e);
            while let Some(s) = source {
                text = format!("{text}: {s}");
                source = s.source();
            }
            let e = text;
            assert!(
                e.contains("broken.json"),
                "error does not name the file: {e}"
            );
            e
        }
    }
}

#[test]
fn broken_detector_files_name_the_node_and_field() {
    assert!(EvolvedCgp::load(std::path::Path::new("/nonexistent/d.json")).is_err());
    let ok = valid_json();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("fine.json"), ok.to_string()).unwrap();
    assert!(EvolvedCgp::load(&dir.path().join("fine.json")).is_ok());

    let mut v = ok.clone();
    v["version"] = 99.into();
    assert!(load_error(&v).contains("version"), "{}", load_error(&v));

    let mut v = ok.clone();
    v["genome"]["nodes"][3]["function"] = "teleport".into();
    let e = load_error(&v);
    assert!(
        e.contains("genome.nodes[3].function") && e.contains("teleport"),
        "{e}"
    );

    let mut v = ok.clone();
    v["genome"]["nodes"][2]["inputs"][1] = 40.into();
    let e = load_error(&v);
    assert!(
        e.contains("node 2") && e.contains("inputs[1]") && e.contains("does not point back"),
        "{e}"
    );

    let mut v = ok.clone();
    v["genome"]["nodes"][4]["real"] = 3.5.into();
    let e = load_error(&v);
    assert!(e.contains("node 4") && e.contains("real"), "{e}");

    let mut v = ok.clone();
    v["genome"]["nodes"][0]["ints"][0] = 99.into();
    let e = load_error(&v);
    assert!(e.contains("node 0") && e.contains("ints[0]"), "{e}");

    let mut v = ok;
    v["genome"]["nodes"][1]["ints"] = "many".into();
    let e = load_error(&v);
    assert!(e.contains("genome.nodes[1].ints"), "{e}");
}
