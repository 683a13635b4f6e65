//! Learning that has to beat a simple baseline: on a generated low-contrast scene (a grey-blue
//! mug on a grey table among grey things, which one channel separates), the evolved detector
//! is at least as good on the unseen test views as the best colour band trained on the same
//! images, and its file says how it was chosen. On scenes where only shape tells the target
//! apart (same colour; texture on texture), the shape-aware functions find it.

use detectors::baseline::ColourBand;
use detectors::Detector;
use experiments::data::synthetic::{dataset, Palette, Recipe};

mod common;
use common::{evovis, text};

/// The best colour band trained on the generated dataset of `palette` (data seed 0, as
/// `--synthetic` uses), and its confusion on the dataset's test views.
fn best_band(palette: Palette) -> (ColourBand, cgp::Confusion) {
    let recipe = Recipe {
        palette,
        ..Default::default()
    };
    let data = dataset(recipe, 0).unwrap();
    let band = ColourBand::train(&data.train.samples().unwrap()).unwrap();
    let on_test = data
        .test
        .images
        .iter()
        .zip(data.test.samples().unwrap())
        .map(|(li, s)| s.confusion_of_mask(&band.mask(&li.image).unwrap()))
        .sum();
    (band, on_test)
}

/// `evovis evolve --synthetic` for 1000 generations with `args`: its detector.json, and what
/// it printed.
fn evolve_synthetic(args: &[&str]) -> (serde_json::Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut all = vec!["evolve", "--synthetic", "--generations", "1000"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", out.to_str().unwrap()]);
    let o = evovis(&all);
    assert!(o.status.success(), "{}", text(&o));
    let file = std::fs::read_to_string(out.join("detector.json")).unwrap();
    (serde_json::from_str(&file).unwrap(), text(&o))
}

#[test]
fn on_a_low_contrast_scene_the_evolved_detector_is_at_least_the_band() {
    let (band, band_test) = best_band(Palette::GreyOnGrey);

    let (d, log) = evolve_synthetic(&["--palette", "grey-on-grey", "--seed", "1"]);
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
        log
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

/// The shape set's test MCC on the generated dataset of `palette` (`--palette name`, evolution
/// seed `seed`), and the best band's there; the file names the set, so that the run can be
/// repeated.
fn shape_set_and_band(palette: Palette, name: &str, seed: &str) -> (f64, f64, String) {
    let (band, band_test) = best_band(palette);
    let (d, log) = evolve_synthetic(&["--palette", name, "--functions", "shape", "--seed", seed]);
    let evolved = d["test"]["mcc"].as_f64().unwrap();
    eprintln!(
        "{name}: test MCC on unseen views: shape set {evolved:.3}, {} {:.3}",
        band.name(),
        band_test.mcc()
    );
    assert_eq!(d["settings"]["functions"], "shape");
    (evolved, band_test.mcc(), log)
}

#[test]
fn on_a_same_colour_scene_the_shape_set_finds_the_can_that_no_band_can() {
    // The can, a ball and two boxes share one colour: no channel tells the can apart, so the
    // best band takes every object (test MCC about 0.5); its outline does.
    let (evolved, band, log) = shape_set_and_band(Palette::SameColour, "same-colour", "2");
    assert!(band < 0.7, "the band separates the can: {band:.3}");
    assert!(
        evolved >= 0.9,
        "the shape set reached {evolved:.3} on the unseen views\n{log}"
    );
}

#[test]
fn on_a_textured_scene_the_shape_set_finds_the_striped_can_on_the_checked_table() {
    // Every object is striped in the two colours of the checked table: no colour tells
    // anything apart (the best band's test MCC is about 0.02), texture tells the objects from
    // the table, and only the outline the can from the ball and the boxes.
    let (evolved, band, log) = shape_set_and_band(Palette::Textured, "textured", "2");
    assert!(band < 0.2, "the band: {band:.3}");
    // 0.779 at these 1000 generations; 0.893 at the default 2000.
    assert!(
        evolved >= 0.7,
        "the shape set reached {evolved:.3} on the unseen views\n{log}"
    );
}
