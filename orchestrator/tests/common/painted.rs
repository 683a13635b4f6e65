//! A painted world for the loop's tests: the scene spec's objects drawn as flat shapes on a
//! table seen from above at an angle, without MuJoCo, so that a job runs in a fraction of a
//! second. It keeps what the loop relies on and nothing of the physics:
//!
//! - looking again shows the same pixels; a lean shifts the view while it lasts;
//! - an arm action moves the target 4 cm from where it is towards its `toward` (turned by its
//!   `heading`) and turns it a quarter, so that a box with `faces` shows another side; beyond
//!   [`REACH`] of the table's centre it can only bring the target closer (any other fails and
//!   moves nothing), which the robot foresees;
//! - validation views: the objects placed anew from the seed and turned any way, under the
//!   lights dimmed and swung, from four leans (as [`experiments::data::validation`] takes them);
//! - everything a function of the scene, the seed and the actions performed.

use experiments::data::collect::{
    Acted, ActionOutcome, CollectError, Episode, Eye, Frame, FrameInfo,
};
use experiments::data::frame::Phase;
use experiments::data::repertoire::{Action, ActionKind, Arm, Lean, Toward};
use experiments::data::world::{Opening, World, Worlds};
use experiments::sim::scene::Shape;
use experiments::sim::{SceneSpec, SimError};
use opencv::core::{self, Mat, Point, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// How far from the table's centre the arm reaches (metres).
pub const REACH: f64 = 0.1;
/// How far an arm action moves the target (metres).
const PUSH: f64 = 0.04;
/// The table's visible width (metres).
const SEEN: f64 = 0.5;

/// Opens [`Painted`] worlds.
pub struct PaintedWorlds;

/// Where each object is (x, y, metres) and how it is turned (quarter turns).
#[derive(Clone, Debug, PartialEq)]
struct Placed {
    at: Vec<[f64; 2]>,
    quarter: Vec<u8>,
}

/// A painted scene the loop acts in.
pub struct Painted {
    scene: SceneSpec,
    now: Placed,
    home: [f64; 2],
    halt: Arc<AtomicBool>,
    /// Actions performed (the painted clock).
    acted: usize,
}

impl Worlds for PaintedWorlds {
    fn open(
        &self,
        scene: &SceneSpec,
        seed: u64,
        opening: Opening,
    ) -> Result<Box<dyn World>, CollectError> {
        let now = placed(scene, seed, 0.01, false);
        let target = target_index(scene);
        Ok(Box::new(Painted {
            home: scene.object[target].position,
            scene: scene.clone(),
            now,
            halt: opening.halt,
            acted: 0,
        }))
    }

    fn validation(&self, scene: &SceneSpec, seed: u64) -> Result<Episode, CollectError> {
        let mut lit = scene.clone();
        for light in &mut lit.light {
            light.direction[0] = -light.direction[0];
            light.intensity *= 0.6;
        }
        let mut frames = Vec::new();
        for k in 0..2u64 {
            let now = placed(scene, seed.wrapping_add(1 + k), 0.08, true);
            for (v, lean) in [0.5, -0.5, 0.75, -0.75].into_iter().enumerate() {
                let name = format!("val{k}_{v}");
                frames.extend(capture(&lit, &now, &name, &name, Phase::After, lean, 0)?);
            }
        }
        Ok(Episode {
            frames,
            outcomes: Vec::new(),
            before: Vec::new(),
            target_label: scene.target_label(),
            state_hash: String::new(),
        })
    }
}

fn target_index(scene: &SceneSpec) -> usize {
    scene
        .object
        .iter()
        .position(|o| o.name == scene.target)
        .expect("the spec names its target")
}

/// The objects at their places, each moved up to `spread` either way by `seed` and, if
/// `turned`, turned any number of quarters.
fn placed(scene: &SceneSpec, seed: u64, spread: f64, turned: bool) -> Placed {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut now = Placed {
        at: Vec::new(),
        quarter: Vec::new(),
    };
    for o in &scene.object {
        let jitter = [
            rng.random_range(-spread..=spread),
            rng.random_range(-spread..=spread),
        ];
        now.at
            .push([o.position[0] + jitter[0], o.position[1] + jitter[1]]);
        now.quarter
            .push(if turned { rng.random_range(0..4) } else { 0 });
    }
    now
}

impl Painted {
    fn target(&self) -> usize {
        target_index(&self.scene)
    }

    /// Whether an arm action can work from here: within reach, or bringing the target closer.
    fn can(&self, action: &Action) -> bool {
        let [x, y] = self.now.at[self.target()];
        match self.moved_by(action) {
            Some(([u, v], _)) => x.hypot(y) <= REACH || u.hypot(v) < x.hypot(y),
            None => true,
        }
    }

    /// Where an arm action would move the target, and how far.
    fn moved_by(&self, action: &Action) -> Option<([f64; 2], f64)> {
        let ActionKind::Arm(Arm {
            toward, heading, ..
        }) = &action.kind
        else {
            return None;
        };
        let [x, y] = self.now.at[self.target()];
        // The painted eyes stand where the scene puts the head.
        let toward = match toward {
            Toward::Point(p) => *p,
            Toward::Eyes => [self.scene.view.position[0], self.scene.view.position[1]],
        };
        let (dx, dy) = (toward[0] - x, toward[1] - y);
        let towards = if dx.hypot(dy) < 1e-9 {
            0.0
        } else {
            dy.atan2(dx)
        };
        let angle = towards + heading.to_radians();
        let step = PUSH.min(dx.hypot(dy).max(PUSH / 2.0));
        Some(([x + step * angle.cos(), y + step * angle.sin()], step))
    }

    fn both_eyes(
        &self,
        stem: &str,
        action: &str,
        phase: Phase,
    ) -> Result<Vec<Frame>, CollectError> {
        capture(&self.scene, &self.now, stem, action, phase, 0.0, self.acted)
    }
}

impl World for Painted {
    fn act(
        &mut self,
        action: &Action,
        step: usize,
        capturing: bool,
    ) -> Result<Acted, CollectError> {
        if self.halt.load(Ordering::SeqCst) {
            return Err(SimError::Halted.into());
        }
        let stem = format!("{step:03}_{}", action.name);
        let mut before = Vec::new();
        let mut lean = 0.0;
        let (succeeded, detail, moved) = match (&action.kind, self.moved_by(action)) {
            (ActionKind::Look(_), _) => (true, "looked again".to_string(), 0.0),
            (ActionKind::Lean(Lean { lean: l }), _) => {
                lean = *l;
                (true, format!("leaned {l}"), 0.0)
            }
            (ActionKind::Arm(_), Some((to, moved))) if self.can(action) => {
                if capturing {
                    before =
                        self.both_eyes(&format!("{stem}_before"), &action.name, Phase::Before)?;
                }
                let target = self.target();
                self.now.at[target] = to;
                self.now.quarter[target] = (self.now.quarter[target] + 1) % 4;
                (true, format!("moved the target {moved:.3} m"), moved)
            }
            (ActionKind::Arm(_), _) => (false, "the target is out of reach".to_string(), 0.0),
        };
        self.acted += 1;
        let frames = if capturing {
            capture(
                &self.scene,
                &self.now,
                &stem,
                &action.name,
                Phase::After,
                lean,
                self.acted,
            )?
        } else {
            Vec::new()
        };
        Ok(Acted {
            outcome: ActionOutcome {
                action: action.name.clone(),
                succeeded,
                detail,
                target_moved: moved,
                grasp: None,
            },
            frames,
            before,
        })
    }

    fn try_act(&mut self, action: &Action, step: usize) -> Result<Acted, CollectError> {
        let (now, acted) = (self.now.clone(), self.acted);
        let result = self.act(action, step, true);
        (self.now, self.acted) = (now, acted);
        result
    }

    fn foresee(&self, action: &Action) -> Result<Option<String>, CollectError> {
        Ok((!self.can(action))
            .then(|| format!("the target is more than {REACH} m from the table's centre")))
    }

    fn bring_back(&self, push: &Action) -> Result<Option<Action>, CollectError> {
        let [x, y] = self.now.at[self.target()];
        if (x - self.home[0]).hypot(y - self.home[1]) < 0.02 {
            return Ok(None);
        }
        let mut back = push.clone();
        back.name = experiments::data::repertoire::BRING_BACK.into();
        if let ActionKind::Arm(arm) = &mut back.kind {
            (arm.toward, arm.heading) = (Toward::Point(self.home), 0.0);
        }
        Ok(self.foresee(&back)?.is_none().then_some(back))
    }

    fn state_hash(&self) -> Result<String, CollectError> {
        Ok(format!("{:?}", self.now))
    }
}

/// Both eyes' frames of the painted scene, the head leaning by `lean`.
fn capture(
    scene: &SceneSpec,
    now: &Placed,
    stem: &str,
    action: &str,
    phase: Phase,
    lean: f64,
    time: usize,
) -> Result<Vec<Frame>, CollectError> {
    let mut frames = Vec::new();
    for (k, eye) in Eye::BOTH.into_iter().enumerate() {
        let (image, labels) = paint(scene, now, lean, k)?;
        let mask = experiments::data::collect::mask_of(&labels, scene.target_label())?;
        let info = FrameInfo {
            name: format!("{stem}_{}.png", eye.camera()),
            action: action.to_string(),
            phase,
            eye,
            joints: vec![("lean".into(), lean)],
            time: time as f64,
            camera_position: [0.0, -0.55, 0.5],
            camera_orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            fovy: 45.0,
            objects: scene
                .object
                .iter()
                .zip(&now.at)
                .map(|(o, at)| (o.name.clone(), [at[0], at[1], 0.0, 1.0, 0.0, 0.0, 0.0]))
                .collect(),
            target_pixels: core::count_non_zero(&mask)? as usize,
        };
        frames.push(Frame {
            info,
            image,
            labels,
            depth: None,
            own_body: None,
        });
    }
    Ok(frames)
}

/// The image (BGR) and labels of eye `eye` (0 left, 1 right).
fn paint(scene: &SceneSpec, now: &Placed, lean: f64, eye: usize) -> opencv::Result<(Mat, Mat)> {
    let (w, h) = (scene.view.width as i32, scene.view.height as i32);
    let scale = f64::from(w) / SEEN;
    let mut image = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0))?;
    let mut labels = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    // The table: a checker of two greys, so that a flat colour is not enough.
    let cell = (w / 8).max(2);
    for y in (0..h).step_by(cell as usize) {
        for x in (0..w).step_by(cell as usize) {
            let grey = if (x / cell + y / cell) % 2 == 0 {
                150.0
            } else {
                110.0
            };
            imgproc::rectangle(
                &mut image,
                Rect::new(x, y, cell, cell),
                Scalar::all(grey),
                -1,
                imgproc::LINE_8,
                0,
            )?;
        }
    }
    let shift = lean * 0.08 + (eye as f64 - 0.5) * 0.01;
    for (i, o) in scene.object.iter().enumerate() {
        let [x, y] = now.at[i];
        let centre = Point::new(
            (f64::from(w) / 2.0 + (x + shift) * scale).round() as i32,
            (f64::from(h) * 0.55 - y * scale * 0.6).round() as i32,
        );
        let rgba = match (&o.faces, now.quarter[i]) {
            // The face towards the camera: -y at no turn, then +x, +y, -x.
            (Some(faces), q) => faces[[3, 0, 2, 1][q as usize]],
            (None, _) => o.rgba,
        };
        let colour = Scalar::new(rgba[2] * 255.0, rgba[1] * 255.0, rgba[0] * 255.0, 0.0);
        let label = Scalar::all(f64::from(1 + i as u8));
        let r = (o.size[0] * scale).round().max(1.0) as i32;
        for (canvas, paint) in [(&mut image, colour), (&mut labels, label)] {
            match o.shape {
                Shape::Box => {
                    let half_h = ((o.size.get(2).copied().unwrap_or(o.size[0])) * scale)
                        .round()
                        .max(1.0) as i32;
                    let rect = Rect::new(centre.x - r, centre.y - half_h, 2 * r, 2 * half_h);
                    imgproc::rectangle(canvas, rect, paint, -1, imgproc::LINE_8, 0)?;
                }
                _ => imgproc::circle(canvas, centre, r, paint, -1, imgproc::LINE_8, 0)?,
            }
        }
    }
    light(&mut image, scene)?;
    Ok((image, labels))
}

/// The lights: brighter with their intensity, brighter on the side they come from.
fn light(image: &mut Mat, scene: &SceneSpec) -> opencv::Result<()> {
    let intensity: f64 = scene.light.iter().map(|l| l.intensity).sum();
    let from: f64 = scene
        .light
        .iter()
        .map(|l| l.direction[0] * l.intensity)
        .sum();
    let w = image.cols() as usize;
    let bytes = image.data_bytes_mut()?;
    for (k, b) in bytes.iter_mut().enumerate() {
        let x = (k / 3 % w) as f64 / w as f64 - 0.5;
        let gain = (0.4 + 0.6 * intensity) * (1.0 - 0.4 * from * x);
        *b = (f64::from(*b) * gain).round().clamp(0.0, 255.0) as u8;
    }
    Ok(())
}
