//! What one of the robot's eyes sees, as the methods that read depth use it: colour, depth
//! and the calibrated camera, the pixels as world points, and how points moved between two
//! views (dense optical flow). Its own file because frames, labels, grasps, discovery and the
//! self-model all read views; the simulator renders them ([`crate::sim::view_of`]), and nothing
//! here knows it.
//!
//! A view's segmentation labels come along only to *score* what a method found; nothing in
//! [`crate::perception`] reads them.

use crate::perception::camera::Camera;
use nalgebra::{Point3, Vector3};
use opencv::core::{Mat, Vec2f};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

/// One of the robot's two eyes; its name is the MuJoCo camera's (`left_eye`, `right_eye`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Eye {
    LeftEye,
    RightEye,
}

impl Eye {
    pub const BOTH: [Eye; 2] = [Eye::LeftEye, Eye::RightEye];
    /// The MuJoCo camera's name, which is also the eye's name in files and recordings.
    pub fn camera(self) -> &'static str {
        self.into()
    }
}

impl std::fmt::Display for Eye {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.camera())
    }
}

/// One eye's view: colour, depth, the calibrated camera, and (for scoring only) the labels.
#[derive(Clone)]
pub struct View {
    pub eye: Eye,
    pub camera: Camera,
    /// 8-bit BGR.
    pub image: Mat,
    /// Metres along the viewing axis, row by row.
    pub depth: Vec<f32>,
    /// The simulator's labels (0 nothing, k object k, one more the robot): never an input.
    pub labels: Mat,
}

/// A view's pixels as world points.
#[derive(Clone, Debug, Default)]
pub struct Cloud {
    pub points: Vec<Point3<f64>>,
    /// The pixel (column, row) each point was seen at.
    pub pixels: Vec<(i32, i32)>,
}

impl View {
    /// The world point pixel (column, row) sees (its centre, at its depth); `None` outside
    /// the image or at the far plane.
    pub fn point_at(&self, column: i32, row: i32) -> Option<Point3<f64>> {
        point_at(&self.camera, &self.depth, column, row)
    }

    /// Every `stride`-th pixel of every `stride`-th row as a world point.
    pub fn cloud(&self, stride: i32) -> Cloud {
        cloud(&self.camera, &self.depth, stride)
    }

    /// The label under each of `cloud`'s pixels (for scoring).
    pub fn labels_at(&self, cloud: &Cloud) -> Result<Vec<u8>, opencv::Error> {
        cloud.labels_in(&self.labels)
    }
}

impl Cloud {
    /// The label under each of the cloud's pixels in `labels` (its view's label image).
    pub fn labels_in(&self, labels: &Mat) -> Result<Vec<u8>, opencv::Error> {
        self.pixels
            .iter()
            .map(|&(c, r)| labels.at_2d::<u8>(r, c).copied())
            .collect()
    }
}

/// The world point pixel (column, row) of a depth image (`depth`, metres, row by row, as
/// `camera` saw it) sees; `None` outside the image or at the far plane. What a [`View`] does,
/// for what needs no colour (a grasp's look, which so renders no colour frame: the slowest of
/// an eye's three images).
pub fn point_at(camera: &Camera, depth: &[f32], column: i32, row: i32) -> Option<Point3<f64>> {
    let (w, h) = (camera.width as i32, camera.height as i32);
    if column < 0 || row < 0 || column >= w || row >= h {
        return None;
    }
    let d = depth[(row * w + column) as usize] as f64;
    if !(d > 0.0 && d < FAR) {
        return None;
    }
    let c = camera;
    let local = Point3::new(
        (column as f64 + 0.5 - c.cx) / c.fx * d,
        (row as f64 + 0.5 - c.cy) / c.fy * d,
        d,
    );
    Some(c.pose * local)
}

/// Every `stride`-th pixel of every `stride`-th row of a depth image as a world point (see
/// [`point_at`]).
pub fn cloud(camera: &Camera, depth: &[f32], stride: i32) -> Cloud {
    let stride = stride.max(1);
    let mut cloud = Cloud::default();
    for row in (0..camera.height as i32).step_by(stride as usize) {
        for column in (0..camera.width as i32).step_by(stride as usize) {
            if let Some(p) = point_at(camera, depth, column, row) {
                cloud.points.push(p);
                cloud.pixels.push((column, row));
            }
        }
    }
    cloud
}

/// Depth at or past this (metres) is the renderer's far plane: nothing there.
pub const FAR: f64 = 5.0;

/// Dense optical flow (Farneback) from `before` to `after`, checked forwards and backwards:
/// each pixel's displacement in pixels (dx, dy), `None` where the two directions disagree by
/// more than a pixel (occluded, or lost).
pub fn flow(before: &Mat, after: &Mat) -> Result<Vec<Option<(f32, f32)>>, opencv::Error> {
    let grey = |m: &Mat| -> Result<Mat, opencv::Error> {
        let mut g = Mat::default();
        opencv::imgproc::cvt_color(m, &mut g, opencv::imgproc::COLOR_BGR2GRAY, 0)?;
        Ok(g)
    };
    let (a, b) = (grey(before)?, grey(after)?);
    let farneback = |from: &Mat, to: &Mat| -> Result<Mat, opencv::Error> {
        let mut f = Mat::default();
        // Pyramid of 4 levels halving each time (motions of tens of pixels), windows of 15.
        opencv::video::calc_optical_flow_farneback(from, to, &mut f, 0.5, 4, 15, 5, 5, 1.1, 0)?;
        Ok(f)
    };
    let (forward, backward) = (farneback(&a, &b)?, farneback(&b, &a)?);
    let (w, h) = (a.cols(), a.rows());
    let mut out = Vec::with_capacity((w * h) as usize);
    for row in 0..h {
        for column in 0..w {
            let f = forward.at_2d::<Vec2f>(row, column)?;
            let (tc, tr) = (
                (column as f32 + f[0]).round() as i32,
                (row as f32 + f[1]).round() as i32,
            );
            let consistent = tc >= 0 && tr >= 0 && tc < w && tr < h && {
                let g = backward.at_2d::<Vec2f>(tr, tc)?;
                (f[0] + g[0]).hypot(f[1] + g[1]) <= 1.0
            };
            out.push(consistent.then_some((f[0], f[1])));
        }
    }
    Ok(out)
}

/// Each cloud point's 3-D motion between two views of one eye: where the flow takes its pixel,
/// the after view's point there, minus the point. `None` where the flow lost the pixel or the
/// after view sees nothing there.
pub fn displacements(
    cloud: &Cloud,
    before: &View,
    after: &View,
    flow: &[Option<(f32, f32)>],
) -> Vec<Option<Vector3<f64>>> {
    let w = before.camera.width as i32;
    cloud
        .points
        .iter()
        .zip(&cloud.pixels)
        .map(|(p, &(c, r))| {
            let (dx, dy) = flow.get((r * w + c) as usize).copied().flatten()?;
            let q = after.point_at(
                (c as f32 + dx).round() as i32,
                (r as f32 + dy).round() as i32,
            )?;
            Some(q - p)
        })
        .collect()
}
