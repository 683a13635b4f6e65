//! A job's collected frames as the database keeps them (PNG bytes of the image, labels,
//! 16-bit depth and the self-model's own body, and JSON info per frame) and back, and the
//! other small encodings the loop writes.

use anyhow::Context;
use cgp::Genome;
use db::{FrameRecord, FrameStep};
use experiments::data::frame::{Eye, Frame, FrameInfo};
use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;

/// Every frame a job has collected, with the step it belongs to (or the validation views).
#[derive(Default)]
pub struct StoredFrames(pub Vec<(FrameStep, Frame)>);

impl StoredFrames {
    /// Frames as read back from the database.
    pub fn from_records(records: &[FrameRecord]) -> anyhow::Result<StoredFrames> {
        records
            .iter()
            .map(|r| {
                let info: FrameInfo = serde_json::from_str(&r.info)
                    .with_context(|| format!("frame {}: its info is not readable", r.name))?;
                Ok((
                    r.step,
                    Frame {
                        info,
                        image: unpng(&r.image_png, imgcodecs::IMREAD_COLOR, &r.name)?,
                        labels: unpng(&r.labels_png, imgcodecs::IMREAD_UNCHANGED, &r.name)?,
                        depth: r
                            .depth_png
                            .as_ref()
                            .map(|d| unpng(d, imgcodecs::IMREAD_UNCHANGED, &r.name))
                            .transpose()?,
                        own_body: r
                            .own_body_png
                            .as_ref()
                            .map(|m| unpng(m, imgcodecs::IMREAD_GRAYSCALE, &r.name))
                            .transpose()?,
                    },
                ))
            })
            .collect::<anyhow::Result<_>>()
            .map(StoredFrames)
    }

    pub fn extend(&mut self, step: FrameStep, frames: impl IntoIterator<Item = Frame>) {
        self.0.extend(frames.into_iter().map(|f| (step, f)));
    }

    /// The frames actions captured at steps in `steps`.
    pub fn of_steps(&self, steps: std::ops::RangeInclusive<i64>) -> Vec<&Frame> {
        self.0
            .iter()
            .filter(|(s, _)| s.step().is_some_and(|s| steps.contains(&s)))
            .map(|(_, f)| f)
            .collect()
    }

    /// The validation views.
    pub fn validation(&self) -> Vec<&Frame> {
        self.0
            .iter()
            .filter(|(s, _)| *s == FrameStep::Validation)
            .map(|(_, f)| f)
            .collect()
    }

    /// The step and eye of the frame named `name`, which an action captured.
    pub fn step_of(&self, name: &str) -> Option<(i64, Eye)> {
        self.0
            .iter()
            .find(|(_, f)| f.info.name == name)
            .and_then(|(s, f)| Some((s.step()?, f.info.eye)))
    }

    pub fn has_step(&self, step: FrameStep) -> bool {
        self.0.iter().any(|(s, _)| *s == step)
    }

    pub fn iter(&self) -> impl Iterator<Item = &(FrameStep, Frame)> {
        self.0.iter()
    }
}

/// Frames as the database keeps them.
pub fn frame_records(step: FrameStep, frames: &[Frame]) -> anyhow::Result<Vec<FrameRecord>> {
    frames
        .iter()
        .map(|f| {
            Ok(FrameRecord {
                step,
                name: f.info.name.clone(),
                image_png: png(&f.image)?,
                labels_png: png(&f.labels)?,
                depth_png: f.depth.as_ref().map(png).transpose()?,
                own_body_png: f.own_body.as_ref().map(png).transpose()?,
                info: serde_json::to_string(&f.info)?,
            })
        })
        .collect()
}

fn png(image: &Mat) -> anyhow::Result<Vec<u8>> {
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode(".png", image, &mut buf, &Vector::new())?;
    Ok(buf.to_vec())
}

fn unpng(bytes: &[u8], flags: i32, what: &str) -> anyhow::Result<Mat> {
    let m = imgcodecs::imdecode(&Vector::<u8>::from_slice(bytes), flags)
        .with_context(|| format!("{what}: not a PNG"))?;
    anyhow::ensure!(!m.empty(), "{what}: not a PNG");
    Ok(m)
}

/// A stable 64-bit FNV-1a hash, hex: names a genome in the database.
pub fn genome_hash(genome: &Genome) -> String {
    let text = serde_json::to_string(genome).expect("a genome serialises");
    format!("{:016x}", fnv1a(text.as_bytes()))
}

/// The 64-bit FNV-1a hash of `bytes`: stable across runs and platforms.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}
