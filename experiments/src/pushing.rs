//! What discovery needs from the simulated robot: a view in colour and depth as a cloud of
//! world points, a push at a point and in a direction the robot chose itself (not at a named
//! target), and how the points moved between two views (dense optical flow).
//!
//! A view's segmentation labels come along only to *score* what discovery found; nothing in
//! [`crate::discovery`] reads them. The depth is what a depth camera at the eye would measure
//! (Patten et al.'s robot had one). Schiebener et al.'s robot triangulated matched features of
//! its two eyes instead; here its methods run on the depth camera's points too.

use crate::camera::Camera;
use crate::collect::{CollectError, Session};
pub use crate::discovery::strategy::Push;
use crate::frame::Eye;
use crate::sim::{arm, SimError, Simulator};
use nalgebra::{Point3, Vector3};
use opencv::core::{Mat, Vec2f};
use opencv::prelude::*;
use std::ops::ControlFlow;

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
        let (w, h) = (self.camera.width as i32, self.camera.height as i32);
        if column < 0 || row < 0 || column >= w || row >= h {
            return None;
        }
        let d = self.depth[(row * w + column) as usize] as f64;
        if !(d > 0.0 && d < FAR) {
            return None;
        }
        let c = &self.camera;
        let local = Point3::new(
            (column as f64 + 0.5 - c.cx) / c.fx * d,
            (row as f64 + 0.5 - c.cy) / c.fy * d,
            d,
        );
        Some(c.pose * local)
    }

    /// Every `stride`-th pixel of every `stride`-th row as a world point.
    pub fn cloud(&self, stride: i32) -> Cloud {
        let stride = stride.max(1);
        let mut cloud = Cloud::default();
        for row in (0..self.camera.height as i32).step_by(stride as usize) {
            for column in (0..self.camera.width as i32).step_by(stride as usize) {
                if let Some(p) = self.point_at(column, row) {
                    cloud.points.push(p);
                    cloud.pixels.push((column, row));
                }
            }
        }
        cloud
    }

    /// The label under each of `cloud`'s pixels (for scoring).
    pub fn labels_at(&self, cloud: &Cloud) -> Result<Vec<u8>, opencv::Error> {
        cloud
            .pixels
            .iter()
            .map(|&(c, r)| self.labels.at_2d::<u8>(r, c).copied())
            .collect()
    }
}

/// What `eye` sees in `sim` now, labels included.
pub(crate) fn view_of(sim: &Simulator, eye: Eye) -> Result<View, SimError> {
    let (position, orientation, fovy) = sim.camera_pose(eye.camera())?;
    Ok(View {
        eye,
        camera: Camera::from_mujoco(position, orientation, fovy, sim.width, sim.height),
        image: sim.rgb(eye.camera())?,
        depth: sim.depth(eye.camera())?,
        labels: sim.labels(eye.camera())?,
    })
}

/// Depth at or past this (metres) is the renderer's far plane: nothing there.
pub(crate) const FAR: f64 = 5.0;

/// A push filmed: frames (BGR) at `fps` and, for each, whether the robot touched an object.
pub struct Film {
    pub frames: Vec<Mat>,
    pub touching: Vec<bool>,
    pub fps: f64,
}

/// What became of a push.
#[derive(Clone, Debug, PartialEq)]
pub struct Pushed {
    /// The farthest the gripper was from a waypoint it was sent to (metres): large when the
    /// push was out of reach.
    pub worst_error: f64,
    /// A monitor ended it before its full length.
    pub ended_early: bool,
    /// How far past the contact point the hand went (metres).
    pub travelled: f64,
}

/// How high above the table the gripper pushes (its fingertips are about 1 cm below its
/// reference point).
const PUSH_HEIGHT: (f64, f64) = (0.02, 0.05);
const PUSH_SPEED: f64 = 0.1;

impl Session {
    /// What `eye` sees now.
    pub fn view(&self, eye: Eye) -> Result<View, CollectError> {
        Ok(view_of(self.simulator(), eye)?)
    }

    /// Performs `push` and brings the arm home again, so the next view is unoccluded.
    pub fn push(&mut self, push: &Push) -> Result<Pushed, CollectError> {
        self.push_watched(push, &mut |_| Ok(()), None)
    }

    /// Performs `push` while `eye` watches, every `every` seconds of simulated time along the
    /// push itself (from the contact's approach on). `monitor` sees each view, with where the
    /// hand is (the robot's own sense of its body), and may end the push there (`Break`), as
    /// Patten et al.'s robot did when its rules said the push had taught what it could. The
    /// views carry no labels (an empty `Mat`): nothing to score.
    pub fn push_monitored(
        &mut self,
        push: &Push,
        eye: Eye,
        every: f64,
        monitor: &mut dyn FnMut(&View, Point3<f64>) -> ControlFlow<()>,
    ) -> Result<Pushed, CollectError> {
        let ticks = ((every / 0.02).round() as usize).max(1);
        let mut tick = 0usize;
        self.push_watched(
            push,
            &mut |_| Ok(()),
            Some(&mut |sim| {
                tick += 1;
                if !tick.is_multiple_of(ticks) {
                    return Ok(ControlFlow::Continue(()));
                }
                let (position, orientation, fovy) = sim.camera_pose(eye.camera())?;
                let view = View {
                    eye,
                    camera: Camera::from_mujoco(position, orientation, fovy, sim.width, sim.height),
                    image: sim.rgb(eye.camera())?,
                    depth: sim.depth(eye.camera())?,
                    labels: Mat::default(),
                };
                let hand = Point3::from(sim.grip_pose()?.0);
                Ok(monitor(&view, hand))
            }),
        )
    }

    /// Performs `push` filmed by `eye`: a frame every second control tick (25 a second of
    /// simulated time) from when the gripper starts down beside the contact until it has
    /// lifted away, each with whether MuJoCo has the robot touching an object (the truth the
    /// events seen in the frames are checked against).
    pub fn film_push(&mut self, push: &Push, eye: Eye) -> Result<Film, CollectError> {
        let mut film = Film {
            frames: Vec::new(),
            touching: Vec::new(),
            fps: 25.0,
        };
        let mut tick = 0usize;
        self.push_watched(
            push,
            &mut |sim| {
                tick += 1;
                if tick.is_multiple_of(2) {
                    film.frames.push(sim.rgb(eye.camera())?);
                    let contacts = sim.contacts()?;
                    let robot = |b: &str| b.starts_with("arm/") || b == "robot";
                    let object = |b: &str| b.starts_with("object:");
                    film.touching.push(
                        contacts
                            .iter()
                            .any(|(a, b)| (robot(a) && object(b)) || (robot(b) && object(a))),
                    );
                }
                Ok(())
            },
            None,
        )?;
        Ok(film)
    }

    /// A push with `watch` called after every control tick, and `monitor` along the push
    /// itself (start to end), which may end it early.
    fn push_watched(
        &mut self,
        push: &Push,
        watch: &mut dyn FnMut(&Simulator) -> Result<(), SimError>,
        mut monitor: Option<&mut dyn FnMut(&Simulator) -> Result<ControlFlow<()>, SimError>>,
    ) -> Result<Pushed, CollectError> {
        let Some(home) = self.spec().robot_home() else {
            return Err(CollectError::NoArm("push".into(), self.spec().name.clone()));
        };
        let sim = self.simulator();
        let direction = Vector3::new(push.direction.x, push.direction.y, 0.0)
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        let height = push.contact.z.clamp(PUSH_HEIGHT.0, PUSH_HEIGHT.1);
        let at = Vector3::new(push.contact.x, push.contact.y, height);
        let start = at - direction * push.approach;
        let end = at + direction * push.length;
        let mut control = arm::ArmControl::new(sim)?;
        // The hand's thin side leads.
        control.set_across(Some(Vector3::z().cross(&direction)));
        sim.set_gripper(0.0)?;
        let mut worst: f64 = control.move_to(sim, start + Vector3::z() * 0.12, PUSH_SPEED)?;
        let mut watched = |sim: &Simulator| watch(sim).map(|()| ControlFlow::Continue(()));
        worst = worst.max(
            control
                .move_to_watched(sim, start, PUSH_SPEED, &mut watched)?
                .0,
        );
        let (error, along) = control.move_to_watched(sim, end, PUSH_SPEED, &mut |sim| {
            watch(sim)?;
            match monitor.as_mut() {
                Some(m) => m(sim),
                None => Ok(ControlFlow::Continue(())),
            }
        })?;
        // Ended early: lifted from where the hand is, and its error is no miss.
        let (lift_from, ended_early) = match along {
            ControlFlow::Break(()) => (Vector3::from(sim.grip_pose()?.0), true),
            ControlFlow::Continue(()) => {
                worst = worst.max(error);
                (end, false)
            }
        };
        let travelled = (Vector3::from(sim.grip_pose()?.0) - at)
            .dot(&direction)
            .max(0.0);
        let mut watched = |sim: &Simulator| watch(sim).map(|()| ControlFlow::Continue(()));
        worst = worst.max(
            control
                .move_to_watched(
                    sim,
                    lift_from + Vector3::z() * 0.12,
                    PUSH_SPEED,
                    &mut watched,
                )?
                .0,
        );
        let (p, _) = sim.grip_pose()?;
        control.move_to(sim, Vector3::new(p[0], p[1], p[2].max(0.2)), 0.3)?;
        control.return_home(sim, &home, 1.5)?;
        self.settle()?;
        Ok(Pushed {
            worst_error: worst,
            ended_early,
            travelled,
        })
    }
}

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
