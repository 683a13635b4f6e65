//! Pictures of what a job stored, for a person to look at (the service's pages and whatever
//! else shows a job): a frame with the training label the job learnt from painted over it, a
//! stored detector's mask on a frame against the exact mask, a contact sheet of a detector on
//! the job's validation views, and a detector's program as text and as a graph.
//!
//! Everything here is computed from database records and returns PNG bytes or text; it
//! performs no I/O of its own.

use crate::files::png;
use crate::interaction::stored::StoredFrames;
use crate::spec::JobSpec;
use anyhow::Context;
use cgp::EvolvedDetector;
use detectors::picture::{contact_sheet, overlay, Tile};
use detectors::{Detector, EvolvedCgp};
use experiments::data::frame::{mask_of, Frame};
use experiments::sim::SceneSpec;
use opencv::core::Mat;
use opencv::prelude::*;

/// The oracle mask of `target` in a frame (what validation scores against).
fn truth(scene: &SceneSpec, frame: &Frame, target: &str) -> anyhow::Result<Mat> {
    let label = scene
        .label_of(target)
        .with_context(|| format!("`{target}` is not an object of the job's scene"))?;
    Ok(mask_of(&frame.labels, label)?)
}

fn find<'a>(frames: &'a StoredFrames, name: &str) -> anyhow::Result<&'a Frame> {
    frames
        .iter()
        .map(|(_, f)| f)
        .find(|f| f.info.name == name)
        .with_context(|| format!("no frame `{name}` among those given"))
}

/// A frame with the training label of `target` painted over it, as the job's label source
/// gives it: the label green where it is right, red where it claims background, cyan where it
/// misses the object. `frames` are the step's (the frame before the action, when the step has
/// one, is among them), or for discovered labels, which follow their object from the first
/// action on, every step's up to this one. `None` when the source gives this frame no label (a
/// capture before an action, or a motion label where nothing moved).
pub fn label_overlay(
    spec: &JobSpec,
    frames: &[db::FrameRecord],
    name: &str,
    target: &str,
) -> anyhow::Result<Option<Vec<u8>>> {
    let frames = StoredFrames::from_records(frames)?;
    let after = find(&frames, name)?;
    if after.info.is_before() {
        return Ok(None);
    }
    let scene = spec.scene()?;
    let all: Vec<&Frame> = frames.iter().map(|(_, f)| f).collect();
    let label = spec
        .labels
        .split(&scene, target, spec.target_near, &all)?
        .images
        .into_iter()
        .find(|i| i.name == name)
        .map(|i| i.mask);
    let Some(label) = label else {
        return Ok(None);
    };
    let exact = truth(&scene, after, target)?;
    Ok(Some(png(&overlay(&after.image, &label, &exact)?)?))
}

/// A stored detector (its file, JSON) run on one frame: its mask against the exact one.
pub fn detector_overlay(
    spec: &JobSpec,
    detector_json: &str,
    target: &str,
    frame: &db::FrameRecord,
) -> anyhow::Result<Vec<u8>> {
    let detector = EvolvedCgp::new(
        target,
        EvolvedDetector::from_json(detector_json).context("the stored detector does not read")?,
    );
    let frames = StoredFrames::from_records(std::slice::from_ref(frame))?;
    let f = find(&frames, &frame.name)?;
    let predicted = detector.mask(&f.image)?;
    png(&overlay(
        &f.image,
        &predicted,
        &truth(&spec.scene()?, f, target)?,
    )?)
}

/// A stored detector on every validation view of its job: a contact sheet with each view's MCC.
pub fn detector_sheet(
    spec: &JobSpec,
    detector_json: &str,
    target: &str,
    title: &str,
    frames: &[db::FrameRecord],
) -> anyhow::Result<Vec<u8>> {
    let file =
        EvolvedDetector::from_json(detector_json).context("the stored detector does not read")?;
    let detector = EvolvedCgp::new(target, file);
    let validation: Vec<db::FrameRecord> = frames
        .iter()
        .filter(|f| f.step == db::FrameStep::Validation)
        .cloned()
        .collect();
    let stored = StoredFrames::from_records(&validation)?;
    let scene = spec.scene()?;
    let mut owned = Vec::new();
    for (_, f) in stored.iter().take(12) {
        let predicted = detector.mask(&f.image)?;
        let exact = truth(&scene, f, target)?;
        let confusion = cgp::Sample::new(&f.image, &exact)?.confusion_of_mask(&predicted);
        owned.push((
            f.info.name.clone(),
            f.image.try_clone()?,
            predicted,
            exact,
            confusion,
        ));
    }
    let tiles: Vec<Tile> = owned
        .iter()
        .map(|(name, image, predicted, truth, confusion)| Tile {
            name,
            image,
            predicted,
            truth,
            confusion: *confusion,
        })
        .collect();
    png(&contact_sheet(title, &tiles, 4)?)
}

/// A stored detector's active program, step by step, and its graph (DOT).
pub fn detector_program(detector_json: &str, title: &str) -> anyhow::Result<(Vec<String>, String)> {
    let file =
        EvolvedDetector::from_json(detector_json).context("the stored detector does not read")?;
    Ok((
        detectors::show::program_listing(&file.genome),
        detectors::show::graph_dot(&file.genome, title),
    ))
}

/// A chart of series as PNG (validation MCC per target over steps, say).
pub fn chart_png(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> anyhow::Result<Vec<u8>> {
    let refs: Vec<(&str, &[(f64, f64)])> = series
        .iter()
        .map(|(n, s)| (n.as_str(), s.as_slice()))
        .collect();
    png(&detectors::chart::curve_chart(
        title, x_label, y_label, &refs,
    )?)
}
