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

use crate::collect::{mask_of, Frame, FrameInfo};
use crate::sim::SceneSpec;
use nalgebra::{Matrix3, Vector3};
use opencv::core::{self, Mat, Point, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelSource {
    Oracle,
    Bbox,
    Motion,
}

#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    #[error("`{0}` is not a label source (oracle, bbox, motion)")]
    Unknown(String),
    #[error("object `{0}` is not in the scene")]
    NoObject(String),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

impl std::str::FromStr for LabelSource {
    type Err = LabelError;
    fn from_str(s: &str) -> Result<Self, LabelError> {
        match s {
            "oracle" => Ok(LabelSource::Oracle),
            "bbox" => Ok(LabelSource::Bbox),
            "motion" => Ok(LabelSource::Motion),
            _ => Err(LabelError::Unknown(s.to_string())),
        }
    }
}

impl LabelSource {
    pub fn name(self) -> &'static str {
        match self {
            LabelSource::Oracle => "oracle",
            LabelSource::Bbox => "bbox",
            LabelSource::Motion => "motion",
        }
    }

    /// The mask (0/255) of `object` in the frame `after` an action, or `None` when this source
    /// has no label for it: a motion label needs the frame `before` the action, which only
    /// actions that move things have.
    pub fn mask(
        self,
        spec: &SceneSpec,
        object: &str,
        after: &Frame,
        before: Option<&Frame>,
    ) -> Result<Option<Mat>, LabelError> {
        let label = spec
            .label_of(object)
            .ok_or_else(|| LabelError::NoObject(object.to_string()))?;
        let (info, _, labels) = after;
        Ok(match self {
            LabelSource::Oracle => Some(mask_of(labels, label)?),
            LabelSource::Bbox => Some(bbox_mask(spec, object, info, labels.size()?)?),
            LabelSource::Motion => match before {
                Some(before) => Some(motion_mask(
                    before,
                    after,
                    spec.labelled_bodies().len() as u8,
                )?),
                None => None,
            },
        })
    }
}

/// The object's centre projected into the eye, with a box of the object's world width and
/// height around it.
fn bbox_mask(
    spec: &SceneSpec,
    object: &str,
    info: &FrameInfo,
    size: core::Size,
) -> Result<Mat, LabelError> {
    let mut mask = Mat::new_size_with_default(size, core::CV_8UC1, Scalar::all(0.0))?;
    let Some((_, pose)) = info.objects.iter().find(|(n, _)| n == object) else {
        return Err(LabelError::NoObject(object.to_string()));
    };
    let half_height = spec.half_height(object);
    // MuJoCo's camera frame: columns of cam_xmat are x right, y up, z backward.
    let r = Matrix3::from_row_slice(&info.camera_orientation);
    let offset = Vector3::new(pose[0], pose[1], pose[2]) - Vector3::from(info.camera_position);
    let c = r.transpose() * offset;
    let depth = -c.z;
    if depth <= 1e-6 {
        return Ok(mask); // behind the eye: nothing to label
    }
    let f = size.height as f64 / 2.0 / (info.fovy.to_radians() / 2.0).tan();
    let (u, v) = (
        size.width as f64 / 2.0 + f * c.x / depth,
        size.height as f64 / 2.0 - f * c.y / depth,
    );
    let (hw, hh) = (f * spec.half_width(object) / depth, f * half_height / depth);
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

/// The motion label of the frame `after` an action, from the frame `before` it (same eye):
/// changed pixels that are not the robot's (`robot_label` in either frame, widened by 3 pixels),
/// on the side where the after frame is less like the unchanged background (a coarse colour
/// histogram of the pixels that did not change) than the before frame was.
pub fn motion_mask(before: &Frame, after: &Frame, robot_label: u8) -> Result<Mat, LabelError> {
    let (_, b_image, b_labels) = before;
    let (_, a_image, a_labels) = after;
    let mut robot = Mat::default();
    core::bitwise_or(
        &mask_of(b_labels, robot_label)?,
        &mask_of(a_labels, robot_label)?,
        &mut robot,
        &core::no_array(),
    )?;
    let mut robot_wide = Mat::default();
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        core::Size::new(7, 7),
        Point::new(-1, -1),
    )?;
    imgproc::dilate(
        &robot,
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
    for i in (0..n).filter(|&i| !changed[i] && r[i] == 0) {
        background[bin(&a[3 * i..3 * i + 3])] += 1;
    }
    let mut mask = Mat::new_size_with_default(a_labels.size()?, core::CV_8UC1, Scalar::all(0.0))?;
    let out = mask.data_bytes_mut()?;
    for i in (0..n).filter(|&i| changed[i]) {
        if background[bin(&a[3 * i..3 * i + 3])] < background[bin(&b[3 * i..3 * i + 3])] {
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
