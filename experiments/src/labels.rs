//! Where a frame's training mask comes from.
//!
//! - `oracle`: MuJoCo's segmentation rendering, exact.
//! - `bbox`: what the original framework had: the object's known 3-D position projected into
//!   the eye, with a box of fixed world size (the object's width and height) drawn around it.
//!   It is right about where the object is and wrong about its outline.
//! - `motion`: the region a push moves. It needs an action that moves objects, which the
//!   repertoire does not have yet, so asking for it is an error, not a silent fallback.

use crate::collect::{mask_of, FrameInfo};
use crate::sim::SceneSpec;
use nalgebra::{Matrix3, Vector3};
use opencv::core::{self, Mat, Rect, Scalar};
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
    #[error("motion labels need an action that moves objects (push, poke), and the repertoire has none yet; use oracle or bbox")]
    MotionUnavailable,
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

    /// Whether frames can be labelled this way with the actions there are.
    pub fn check_available(self) -> Result<(), LabelError> {
        match self {
            LabelSource::Motion => Err(LabelError::MotionUnavailable),
            _ => Ok(()),
        }
    }

    /// The mask (0/255) of `object` in one frame.
    pub fn mask(
        self,
        spec: &SceneSpec,
        object: &str,
        info: &FrameInfo,
        labels: &Mat,
    ) -> Result<Mat, LabelError> {
        let label = spec
            .label_of(object)
            .ok_or_else(|| LabelError::NoObject(object.to_string()))?;
        match self {
            LabelSource::Oracle => Ok(mask_of(labels, label)?),
            LabelSource::Bbox => bbox_mask(spec, object, info, labels.size()?),
            LabelSource::Motion => Err(LabelError::MotionUnavailable),
        }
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
    let (Some((_, pose)), Some(o)) = (
        info.objects.iter().find(|(n, _)| n == object),
        spec.object.iter().find(|o| o.name == object),
    ) else {
        return Err(LabelError::NoObject(object.to_string()));
    };
    let half_height = match o.shape.as_str() {
        "box" | "ellipsoid" => o.size[2],
        "sphere" => o.size[0],
        "capsule" => o.size[1] + o.size[0],
        _ => o.size[1],
    };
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
