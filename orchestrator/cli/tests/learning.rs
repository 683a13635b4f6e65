//! Learning that has to beat a simple baseline: on a generated low-contrast scene (a grey-blue
//! mug on a grey table among grey things, which one channel separates), the evolved detector
//! is at least as good on the unseen test views as the best colour band trained on the same
//! images, and its file says how it was chosen.

use detectors::baseline::ColourBand;
use detectors::Detector;
use experiments::data::synthetic::{dataset, Palette, Recipe};

mod common;
use common::{evovis, text};

#[test]
fn on_a_low_contrast_scene_the_evolved_detector_is_at_least_the_band() {
    let recipe = Recipe {
        palette: Palette::GreyOnGrey,
        ..Default::default()
    };
    let data = dataset(recipe, 0).unwrap();
    let band = ColourBand::train(&data.train.samples().unwrap()).unwrap();
    let band_test: cgp::Confusion = data
        .test
        .images
        .iter()
        .zip(data.test.samples().unwrap())
        .map(|(li, s)| s.confusion_of_mask(&band.mask(&li.image).unwrap()))
        .sum();

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grey");
    let o = evovis(&[
        "evolve",
        "--synthetic",
        "--palette",
        "grey-on-grey",
        "--generations",
        "1000",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("detector.json")).unwrap()).unwrap();
    let evolved = d["test"]["mcc"].as_f64().unwrap();
    eprintln!(
        "test MCC on unseen views: evolved {evolved:.3}, {} {:.3}",
        band.name(),
        band_test.mcc()
    );
    assert!(
        evolved >= band_test.mcc(),
        "evolved {evolved:.3} < {} {:.3}\n{}",
        band.name(),
        band_test.mcc(),
        text(&o)
    );
    // The choice was made on held-out training images, and the file says so.
    let selection = &d["selection"];
    assert_eq!(selection["held_out"], serde_json::json!([3, 7]));
    assert_eq!(selection["fit_images"], 6);
    assert!(selection["start"]
        .as_str()
        .unwrap()
        .starts_with("colour band"));
    assert!(selection["chosen"]["holdout_mcc"].is_f64());
}
