//! Where a frame's training mask comes from.
//!
//! - `oracle`: MuJoCo's segmentation rendering, exact.
//! - `bbox`: what the original framework had: the object's known 3-D position projected into
//!   the eye, with a box of fixed world size (the object's width and height) drawn around it.
//!   It is right about where the object is and wrong about its outline.
//! - `motion`: the region an arm action moved, from the difference of the frames just before and
//!   just after it, minus the robot's own pixels (it knows its body: they are its label), on the
//!   side of the change that looks least like the unchanged background: where the object is
//!   now, not where it was. Only frames of actions that move things get one.
//! - `self_motion`: the same, but the robot's pixels are those its self-model takes for its
//!   own body ([`crate::data::watching`], Lyubova's mutual information between what moves and its
//!   joints), not its label: the robot knows its body only as it learned it. Only frames of
//!   sessions that watched themselves get one.
//! - `discovered`: what the robot found by acting, knowing neither the objects nor where they
//!   are: the segment of Patten's graph, after the action as a push, nearest a point the user
//!   states at the first action and then nearest where it was last found (`crate::data::discovered`).
//!   Also only frames of actions that move things, and only frames with depth.

use crate::data::dataset::{LabelledImage, Split};
use crate::data::discovered::Following;
use crate::data::frame::{before_of, mask_of, Frame};
use crate::perception::interactive::InteractiveSettings;
use crate::sim::SceneSpec;
use opencv::core::{self, Mat, Point, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::VariantArray,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum LabelSource {
    Oracle,
    Bbox,
    Motion,
    SelfMotion,
    Discovered,
}

#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    #[error("object `{0}` is not in the scene")]
    NoObject(String),
    #[error("discovered labels need the point (x, y on the table) the target is nearest")]
    NoPoint,
    #[error(transparent)]
    Discovered(#[from] crate::data::discovered::DiscoveredError),
    #[error("frame {0} keeps no pixels of the robot's self-model: self_motion labels need frames of a session that watched itself (not recorded, nor collected without it)")]
    NoOwnBody(String),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

impl std::fmt::Display for LabelSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl LabelSource {
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Whether this source labels only the frames of actions that move things (it needs the
    /// capture just before the action).
    pub fn needs_motion(self) -> bool {
        matches!(
            self,
            LabelSource::Motion | LabelSource::SelfMotion | LabelSource::Discovered
        )
    }

    /// Whether this source needs the robot to watch itself as it acts
    /// ([`crate::data::collect::Session::watch_self`]).
    pub fn needs_self_model(self) -> bool {
        self == LabelSource::SelfMotion
    }

    /// Whether this source needs a point where its object is said to be at the first action
    /// (a spec's `target_near`, the CLI's `--target-near`).
    pub fn needs_point(self) -> bool {
        self == LabelSource::Discovered
    }

    /// Whether a frame's label depends on the frames before it (a discovered label follows its
    /// object from the first action on), not only on the frame and the one just before it.
    pub fn follows_earlier_frames(self) -> bool {
        self == LabelSource::Discovered
    }

    /// Whether its labels are the simulator's exact masks (nothing to compare them with).
    pub fn is_exact(self) -> bool {
        self == LabelSource::Oracle
    }

    /// The training split of `object` from `frames` (captures after actions and just before
    /// them, in any order): every after-capture with this source's mask, leaving out those it
    /// has none for. A motion or discovered label needs the capture just before its action,
    /// which only actions that move things have; a motion label needs something seen to move.
    /// A discovered label needs `near` (x, y on the table, metres), where its object is said to
    /// be at the first action, and follows it from there ([`crate::data::discovered::follow`]);
    /// `object` is then only checked to be the scene's. This is how every caller gets labels:
    /// a discovered label depends on the frames before it, not on one pair.
    pub fn split(
        self,
        spec: &SceneSpec,
        object: &str,
        near: Option<[f64; 2]>,
        frames: &[&Frame],
    ) -> Result<Split, LabelError> {
        self.split_kept(spec, object, near, frames, &mut LabelMemo::default())
    }

    /// [`LabelSource::split`], keeping in `memo` what the next call over more of the same
    /// frames can reuse (a discovered label, made once per frame: [`Following`]).
    pub fn split_kept(
        self,
        spec: &SceneSpec,
        object: &str,
        near: Option<[f64; 2]>,
        frames: &[&Frame],
        memo: &mut LabelMemo,
    ) -> Result<Split, LabelError> {
        let label = spec
            .label_of(object)
            .ok_or_else(|| LabelError::NoObject(object.to_string()))?;
        match self {
            LabelSource::Oracle => {
                split_with(frames, |after, _| Ok(Some(mask_of(&after.labels, label)?)))
            }
            LabelSource::Bbox => {
                split_with(frames, |after, _| Ok(Some(bbox_mask(spec, object, after)?)))
            }
            // The two differ only in whose idea of the robot's pixels they remove. Nothing seen
            // to move is no label (not a frame of background to learn from).
            LabelSource::Motion | LabelSource::SelfMotion => split_with(frames, |after, before| {
                let Some(before) = before else {
                    return Ok(None);
                };
                let robot = |f: &Frame| match self {
                    LabelSource::SelfMotion => f
                        .own_body
                        .as_ref()
                        .ok_or_else(|| LabelError::NoOwnBody(f.info.name.clone()))
                        .and_then(|m| Ok(m.try_clone()?)),
                    _ => Ok(mask_of(&f.labels, spec.robot_label())?),
                };
                let mut either = Mat::default();
                core::bitwise_or(
                    &robot(before)?,
                    &robot(after)?,
                    &mut either,
                    &core::no_array(),
                )?;
                let mask = motion_mask_without(before, after, &either)?;
                Ok((core::count_non_zero(&mask)? > 0).then_some(mask))
            }),
            LabelSource::Discovered => {
                let near = near.ok_or(LabelError::NoPoint)?;
                let settings = InteractiveSettings::default();
                let following = memo
                    .0
                    .entry(object.to_string())
                    .or_insert_with(|| Following::new(near, settings.clone()));
                if !following.follows(near, &settings) {
                    *following = Following::new(near, settings);
                }
                let masks = following.update(frames)?;
                split_with(frames, |after, _| {
                    masks
                        .get(&after.info.name)
                        .map(|m| m.try_clone())
                        .transpose()
                        .map_err(Into::into)
                })
            }
        }
    }
}

/// What labelling a growing set of frames keeps from one call to the next, per object: the
/// discovered labels' [`Following`]. Other sources keep nothing.
#[derive(Default)]
pub struct LabelMemo(std::collections::BTreeMap<String, Following>);

/// Every after-capture among `frames` with the mask `label` gives it (given the capture just
/// before its action, if there is one), leaving out those it gives none: the one way labelled
/// frames become a training split.
pub fn split_with(
    frames: &[&Frame],
    mut label: impl FnMut(&Frame, Option<&Frame>) -> Result<Option<Mat>, LabelError>,
) -> Result<Split, LabelError> {
    let mut images = Vec::new();
    for after in frames.iter().filter(|f| !f.info.is_before()) {
        let before = before_of(&after.info, frames.iter().copied());
        if let Some(mask) = label(after, before)? {
            images.push(LabelledImage {
                name: after.info.name.clone(),
                image: after.image.try_clone()?,
                mask,
            });
        }
    }
    Ok(Split { images })
}

/// The object's centre projected into the eye, with a box of the object's world width and
/// height around it.
fn bbox_mask(spec: &SceneSpec, object: &str, frame: &Frame) -> Result<Mat, LabelError> {
    let size = frame.labels.size()?;
    let mut mask = Mat::new_size_with_default(size, core::CV_8UC1, Scalar::all(0.0))?;
    let centre = frame
        .info
        .object_position(object)
        .ok_or_else(|| LabelError::NoObject(object.to_string()))?;
    let Some((pixel, depth)) = frame.camera()?.project_with_depth(&centre) else {
        return Ok(mask); // behind the eye: nothing to label
    };
    let f = frame.camera()?.fy;
    let (u, v) = (pixel.x, pixel.y);
    let (hw, hh) = (
        f * spec.half_width(object) / depth,
        f * spec.half_height(object) / depth,
    );
    let x0 = ((u - hw).round() as i32).clamp(0, size.width);
    let y0 = ((v - hh).round() as i32).clamp(0, size.height);
    let x1 = ((u + hw).round() as i32).clamp(0, size.width);
    let y1 = ((v + hh).round() as i32).clamp(0, size.height);
    if x1 > x0 && y1 > y0 {
        let mut roi = Mat::roi_mut(&mut mask, Rect::new(x0, y0, x1 - x0, y1 - y0))?;
        roi.set_to(&Scalar::all(255.0), &core::no_array())?;
    }
    Ok(mask)
}

/// Smallest change of a channel (0..255) that counts as motion.
const MOTION_THRESHOLD: u8 = 40;
/// Smallest change of a channel's share of the brightness that counts as motion.
const MOTION_CHROMA: f32 = 0.05;
/// A colour held by at most 1/MOTION_RARE of the unchanged pixels is not the background's.
const MOTION_RARE: u32 = 400;

/// The motion label of the frame `after` an action, from the frame `before` it (same eye):
/// changed pixels that are not the robot's (`robot_label` in either frame, widened by 3 pixels),
/// on the side where the after frame is less like the unchanged background (a coarse colour
/// histogram of the pixels that did not change) than the before frame was.
pub fn motion_mask(before: &Frame, after: &Frame, robot_label: u8) -> Result<Mat, LabelError> {
    let mut robot = Mat::default();
    core::bitwise_or(
        &mask_of(&before.labels, robot_label)?,
        &mask_of(&after.labels, robot_label)?,
        &mut robot,
        &core::no_array(),
    )?;
    motion_mask_without(before, after, &robot)
}

/// [`motion_mask`] with the robot's pixels (in either frame, 0/255) given: the label's, or
/// what the self-model takes for its own body.
pub fn motion_mask_without(before: &Frame, after: &Frame, robot: &Mat) -> Result<Mat, LabelError> {
    let (b_image, a_image) = (&before.image, &after.image);
    let mut robot_wide = Mat::default();
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        core::Size::new(7, 7),
        Point::new(-1, -1),
    )?;
    imgproc::dilate(
        robot,
        &mut robot_wide,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    let (b, a, r) = (
        b_image.data_bytes()?,
        a_image.data_bytes()?,
        robot_wide.data_bytes()?,
    );
    let n = r.len();
    let bin = |px: &[u8]| {
        ((px[0] >> 5) as usize) << 6 | ((px[1] >> 5) as usize) << 3 | (px[2] >> 5) as usize
    };
    // A change of brightness alone (the arm's moving shadow, which the body model does not
    // cover) is not motion: the colour's proportions must change too.
    let chroma = |px: &[u8]| {
        let sum = (px[0] as f32 + px[1] as f32 + px[2] as f32).max(1.0);
        [px[0] as f32 / sum, px[1] as f32 / sum, px[2] as f32 / sum]
    };
    let changed: Vec<bool> = (0..n)
        .map(|i| {
            let (pa, pb) = (&a[3 * i..3 * i + 3], &b[3 * i..3 * i + 3]);
            let (ca, cb) = (chroma(pa), chroma(pb));
            r[i] == 0
                && (0..3).any(|c| pa[c].abs_diff(pb[c]) > MOTION_THRESHOLD)
                && (0..3).any(|c| (ca[c] - cb[c]).abs() > MOTION_CHROMA)
        })
        .collect();
    let mut background = [0u32; 512];
    let mut unchanged = 0u32;
    for i in (0..n).filter(|&i| !changed[i] && r[i] == 0) {
        background[bin(&a[3 * i..3 * i + 3])] += 1;
        unchanged += 1;
    }
    // A colour this rare among the unchanged pixels is no part of the background: where the
    // colour before and after are both that rare, an object changed in place (a turn shows
    // another face), and it is there after.
    let rare = unchanged / MOTION_RARE;
    let mut mask = Mat::new_size_with_default(a_image.size()?, core::CV_8UC1, Scalar::all(0.0))?;
    let out = mask.data_bytes_mut()?;
    for i in (0..n).filter(|&i| changed[i]) {
        let (after, before) = (
            background[bin(&a[3 * i..3 * i + 3])],
            background[bin(&b[3 * i..3 * i + 3])],
        );
        if after < before || (after <= rare && before <= rare) {
            out[i] = 255;
        }
    }
    // Specks of rendering noise out, the object's body kept.
    let small = imgproc::get_structuring_element(
        imgproc::MORPH_RECT,
        core::Size::new(3, 3),
        Point::new(-1, -1),
    )?;
    let mut opened = Mat::default();
    imgproc::morphology_ex(
        &mask,
        &mut opened,
        imgproc::MORPH_OPEN,
        &small,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(opened)
}
