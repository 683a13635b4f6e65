//! What discovery needs the simulated robot to do: look ([`crate::perception::view::View`]) and push at a
//! point and in a direction the robot chose itself (not at a named target), filmed when asked.
//!
//! The depth is what a depth camera at the eye would measure (Patten et al.'s robot had one).
//! Schiebener et al.'s robot triangulated matched features of its two eyes instead; here its
//! methods run on the depth camera's points too.

use crate::data::collect::{CollectError, Session};
use crate::perception::camera::Camera;
pub use crate::perception::push_strategy::Push;
use crate::perception::view::{Eye, View};
use crate::sim::view_of;
use crate::sim::{arm, SimError, Simulator};
use nalgebra::{Point3, Vector3};
use opencv::core::Mat;
use std::ops::ControlFlow;

/// A push filmed: frames (BGR) at `fps` and, for each, whether the robot touched an object.
pub struct Film {
    pub frames: Vec<Mat>,
    /// Each frame's depth (metres along the viewing axis, row by row).
    pub depths: Vec<Vec<f32>>,
    /// Each frame's pixels the robot's self-model then took for its own body (0/255), when
    /// the session watches itself ([`Session::watch_self`]); empty otherwise.
    pub own_body: Vec<Mat>,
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
    /// lifted away, each with its depth, what the self-model then takes for the robot's body
    /// (when the session watches itself), and whether MuJoCo has the robot touching an object
    /// (the truth the events seen in the frames are checked against).
    pub fn film_push(&mut self, push: &Push, eye: Eye) -> Result<Film, CollectError> {
        let mut film = Film {
            frames: Vec::new(),
            depths: Vec::new(),
            own_body: Vec::new(),
            touching: Vec::new(),
            fps: 25.0,
        };
        let watch = self.watch().cloned();
        let mut unwatched = None;
        let mut tick = 0usize;
        self.push_watched(
            push,
            &mut |sim| {
                tick += 1;
                if tick.is_multiple_of(2) {
                    let frame = sim.rgb(eye.camera())?;
                    film.depths.push(sim.depth(eye.camera())?);
                    if let Some(watch) = &watch {
                        match watch.own_body(eye, &frame) {
                            Ok(body) => film.own_body.push(body),
                            // Told after the push (the film can only stop the physics).
                            Err(e) => {
                                unwatched.get_or_insert(e);
                            }
                        }
                    }
                    film.frames.push(frame);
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
        match unwatched {
            Some(e) => Err(e.into()),
            None => Ok(film),
        }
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
