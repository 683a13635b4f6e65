//! Collecting frames: a scene, a list of actions, and what both eyes see after each.
//!
//! The repertoire here is the head's: `static` (look again), `lean_left` and `lean_right` (lean
//! the head on its waist joint for a new viewpoint, then come back upright). The arm's actions
//! (poke, push, rotate in hand, lift and drop) need the robot model and are not in it yet.

use crate::dataset::{LabelledImage, Split};
use crate::sim::{SceneSpec, SimError, Simulator};
use opencv::core::{self, Mat};
use opencv::prelude::*;
use serde::Serialize;

/// The actions this build can perform.
pub const ACTIONS: [&str; 3] = ["static", "lean_left", "lean_right"];

/// One captured view.
#[derive(Clone, Debug, Serialize)]
pub struct FrameInfo {
    pub name: String,
    pub action: String,
    pub eye: String,
    /// Simulated time of the capture, seconds.
    pub time: f64,
    /// Camera position and orientation (MuJoCo axes) and vertical field of view.
    pub camera_position: [f64; 3],
    pub camera_orientation: [f64; 9],
    pub fovy: f64,
    /// Every object's position (x, y, z) and orientation (w, x, y, z).
    pub objects: Vec<(String, [f64; 7])>,
    /// Pixels of the target in this view.
    pub target_pixels: usize,
}

/// The frames of one episode: what each eye saw (BGR) and its exact segmentation labels (0
/// nothing, k the scene's object k, one more for the robot).
pub struct Episode {
    pub frames: Vec<(FrameInfo, Mat, Mat)>,
    /// The target's label value.
    pub target_label: u8,
    pub state_hash: String,
}

/// The mask (255 where `labels` equals `label`).
pub fn mask_of(labels: &Mat, label: u8) -> opencv::Result<Mat> {
    let mut mask = Mat::default();
    core::compare(labels, &Mat::from_slice(&[label])?, &mut mask, core::CMP_EQ)?;
    Ok(mask)
}

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error("action `{0}` is not in the repertoire (available: {actions})", actions = ACTIONS.join(", "))]
    UnknownAction(String),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Checks action names before anything is simulated.
pub fn check_actions(actions: &[String]) -> Result<(), CollectError> {
    match actions.iter().find(|a| !ACTIONS.contains(&a.as_str())) {
        Some(a) => Err(CollectError::UnknownAction(a.clone())),
        None => Ok(()),
    }
}

const SETTLE_STEPS: u32 = 300; // 0.6 s at 2 ms: objects come to rest, the head reaches its lean

/// Runs the actions in order, capturing both eyes after each; `progress` is told each action.
pub fn run_episode(
    spec: &SceneSpec,
    actions: &[String],
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<Episode, CollectError> {
    check_actions(actions)?;
    let sim = Simulator::new(
        &spec.to_mjcf(seed),
        spec.view.width,
        spec.view.height,
        &spec.labelled_bodies(),
    )?;
    sim.step(SETTLE_STEPS)?;
    let lean = spec.view.lean_degrees.to_radians();
    let mut frames = Vec::new();
    for (k, action) in actions.iter().enumerate() {
        progress(action);
        let target = match action.as_str() {
            "lean_left" => lean,
            "lean_right" => -lean,
            _ => 0.0,
        };
        sim.set_control("lean", target)?;
        sim.step(SETTLE_STEPS)?;
        for eye in ["left_eye", "right_eye"] {
            let image = sim.rgb(eye)?;
            let labels = sim.labels(eye)?;
            let mask = mask_of(&labels, spec.target_label())?;
            let (camera_position, camera_orientation, fovy) = sim.camera_pose(eye)?;
            let objects = spec
                .object
                .iter()
                .map(|o| {
                    Ok((
                        o.name.clone(),
                        sim.body_pose(&format!("object:{}", o.name))?,
                    ))
                })
                .collect::<Result<Vec<_>, SimError>>()?;
            let info = FrameInfo {
                name: format!("{k:03}_{action}_{eye}.png"),
                action: action.clone(),
                eye: eye.into(),
                time: sim.time()?,
                camera_position,
                camera_orientation,
                fovy,
                objects,
                target_pixels: core::count_non_zero(&mask)? as usize,
            };
            frames.push((info, image, labels));
        }
        // Come back upright, so that each action starts from the same pose.
        sim.set_control("lean", 0.0)?;
        sim.step(SETTLE_STEPS)?;
    }
    Ok(Episode {
        frames,
        target_label: spec.target_label(),
        state_hash: sim.state_hash()?,
    })
}

impl Episode {
    /// The frames as a dataset split with oracle (segmentation) labels.
    pub fn oracle_split(&self) -> Result<Split, CollectError> {
        let images = self
            .frames
            .iter()
            .map(|(info, image, labels)| {
                Ok(LabelledImage {
                    name: info.name.clone(),
                    image: image.try_clone()?,
                    mask: mask_of(labels, self.target_label)?,
                })
            })
            .collect::<Result<_, opencv::Error>>()?;
        Ok(Split { images })
    }
}
