//! One captured view: which eye, when (before or after which action), the camera and every
//! object's pose at that moment, the image, its depth and its exact segmentation labels.

use crate::perception::camera::Camera;
pub use crate::perception::view::Eye;
use crate::perception::view::{View, FAR};
use opencv::core::{self, Mat};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

/// Whether a capture was taken just before its action (for motion labels) or after it (what
/// the action yields). Stored as `before` / `after`.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Phase {
    Before,
    #[default]
    After,
}

/// What a capture is: everything about it but its pixels.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameInfo {
    pub name: String,
    pub action: String,
    #[serde(default)]
    pub phase: Phase,
    pub eye: Eye,
    /// (name, position) of every joint: the head's lean, the arm's joints and fingers.
    #[serde(default)]
    pub joints: Vec<(String, f64)>,
    /// Simulated time of the capture, seconds.
    pub time: f64,
    /// Camera position and orientation (MuJoCo's `cam_xmat`, MuJoCo axes) and vertical field
    /// of view, degrees: see [`Camera::from_mujoco`].
    pub camera_position: [f64; 3],
    pub camera_orientation: [f64; 9],
    pub fovy: f64,
    /// Every object's position (x, y, z) and orientation (w, x, y, z).
    pub objects: Vec<(String, [f64; 7])>,
    /// Pixels of the target in this view.
    pub target_pixels: usize,
}

impl FrameInfo {
    /// Whether this capture was taken just before its action rather than after it.
    pub fn is_before(&self) -> bool {
        self.phase == Phase::Before
    }

    /// The eye as a calibrated camera, for an image of `width` × `height`.
    pub fn camera(&self, width: u32, height: u32) -> Camera {
        Camera::from_mujoco(
            self.camera_position,
            self.camera_orientation,
            self.fovy,
            width,
            height,
        )
    }

    /// Where `object` was (x, y, z) when this was captured.
    pub fn object_position(&self, object: &str) -> Option<nalgebra::Point3<f64>> {
        self.objects
            .iter()
            .find(|(n, _)| n == object)
            .map(|(_, p)| nalgebra::Point3::new(p[0], p[1], p[2]))
    }
}

/// One captured view: what it is, the image (BGR), its depth and its labels (0 nothing, k the
/// scene's object k, one more for the robot).
pub struct Frame {
    pub info: FrameInfo,
    pub image: Mat,
    pub labels: Mat,
    /// What a depth camera at the eye measures: millimetres along the viewing axis, 16-bit,
    /// 0 where nothing is seen (see [`depth_millimetres`]). Kept in whole millimetres from the
    /// capture on, so that a frame read back from the database or a recording is the frame
    /// the job labelled. `None` in frames stored before depth was kept.
    pub depth: Option<Mat>,
    /// The pixels the robot's self-model took for its own body at this capture (0/255), when
    /// the session watched itself ([`crate::data::watching`]); what `self_motion` labels remove.
    pub own_body: Option<Mat>,
}

impl Frame {
    /// The same capture under another name and phase (a view that is also the next one's
    /// before frame).
    pub fn renamed(&self, name: String, phase: Phase) -> opencv::Result<Frame> {
        let copy = |m: &Option<Mat>| m.as_ref().map(Mat::try_clone).transpose();
        Ok(Frame {
            info: FrameInfo {
                name,
                phase,
                ..self.info.clone()
            },
            image: self.image.try_clone()?,
            labels: self.labels.try_clone()?,
            depth: copy(&self.depth)?,
            own_body: copy(&self.own_body)?,
        })
    }

    /// The eye that captured this, as a calibrated camera.
    pub fn camera(&self) -> opencv::Result<Camera> {
        let size = self.image.size()?;
        Ok(self.info.camera(size.width as u32, size.height as u32))
    }

    /// The frame as a view in colour and depth (metres), for discovery; `None` without depth.
    pub fn view(&self) -> opencv::Result<Option<View>> {
        let Some(depth) = &self.depth else {
            return Ok(None);
        };
        // A damaged record or recording must not index past the depth.
        if depth.size()? != self.image.size()? {
            return Err(opencv::Error::new(
                core::StsBadSize,
                format!(
                    "{}: its depth is {}x{} but its image {}x{}",
                    self.info.name,
                    depth.cols(),
                    depth.rows(),
                    self.image.cols(),
                    self.image.rows()
                ),
            ));
        }
        let metres = depth
            .data_typed::<u16>()?
            .iter()
            .map(|&mm| mm as f32 / 1000.0)
            .collect();
        Ok(Some(View {
            eye: self.info.eye,
            camera: self.camera()?,
            image: self.image.try_clone()?,
            depth: metres,
            labels: self.labels.try_clone()?,
        }))
    }
}

/// A depth rendering (metres, row by row) as whole millimetres (16-bit; 0 where nothing is
/// seen: at the far plane, past 65 m, or not a depth).
pub fn depth_millimetres(depth: &[f32], width: i32, height: i32) -> opencv::Result<Mat> {
    if depth.len() != (width.max(0) * height.max(0)) as usize {
        return Err(opencv::Error::new(
            core::StsBadSize,
            format!("a depth of {} values is not {width}x{height}", depth.len()),
        ));
    }
    let mm: Vec<u16> = depth
        .iter()
        .map(|&d| {
            let mm = (d as f64 * 1000.0).round();
            if (d as f64) < FAR && (1.0..=u16::MAX as f64).contains(&mm) {
                mm as u16
            } else {
                0
            }
        })
        .collect();
    Mat::from_slice(&mm)?.reshape(1, height)?.try_clone()
}

/// The mask (255 where `labels` equals `label`).
pub fn mask_of(labels: &Mat, label: u8) -> opencv::Result<Mat> {
    let mut mask = Mat::default();
    core::compare(labels, &Mat::from_slice(&[label])?, &mut mask, core::CMP_EQ)?;
    Ok(mask)
}

/// Among `frames`, the capture taken just before the action that yielded `after`, by the same
/// eye (see `Session::act` for the names).
pub fn before_of<'a>(
    after: &FrameInfo,
    frames: impl IntoIterator<Item = &'a Frame>,
) -> Option<&'a Frame> {
    let name = after
        .name
        .replacen(&after.action, &format!("{}_before", after.action), 1);
    frames
        .into_iter()
        .find(|f| f.info.is_before() && f.info.name == name)
}
