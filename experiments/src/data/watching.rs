//! The robot watching itself act: Lyubova et al.'s self-model in the interaction loop.
//!
//! While a session watches itself, each eye films 25 frames a second of simulated time,
//! whatever moves the world (an action, the way home, settling: the simulator's film is
//! called from every physics step), and feeds a self-model of its own with the image, its
//! depth and the arm's joint angles. At each capture, the pixels that eye's model then takes
//! for the robot's go with the frame ([`Frame::own_body`](crate::data::frame::Frame)): what
//! `self_motion` labels remove instead of the simulator's robot label.
//!
//! The film runs whether or not the session captures, so that a job replayed without
//! capturing (a resumed one) brings its self-model to the same state as it brings the physics.

use crate::perception::self_identification::{SelfError, SelfModel, SelfSettings};
use crate::perception::view::Eye;
use crate::sim::{SimError, Simulator};
use opencv::core::{self, Mat};
use opencv::prelude::*;
use std::sync::{Arc, Mutex};

/// Timesteps (2 ms) between filmed frames: 25 a second, as the babbling film.
const FILM_EVERY: u32 = 20;

/// Each eye's self-model, fed by the simulator's film.
pub struct Watching {
    models: Vec<(Eye, SelfModel)>,
    /// The film's first failure, told at the next capture (a watcher can only stop the step).
    failed: Option<String>,
}

/// A session's self-model, shared with the simulator's film.
#[derive(Clone)]
pub struct Watch(Arc<Mutex<Watching>>);

impl Watch {
    /// Starts filming `sim` for a self-model per eye with `settings`.
    pub fn start(sim: &Simulator, settings: SelfSettings) -> Watch {
        let watching = Arc::new(Mutex::new(Watching {
            models: Eye::BOTH
                .iter()
                .map(|&eye| (eye, SelfModel::new(settings.clone())))
                .collect(),
            failed: None,
        }));
        let shared = Arc::clone(&watching);
        sim.film(
            FILM_EVERY,
            Box::new(move |sim| {
                let mut w = shared.lock().unwrap_or_else(|e| e.into_inner());
                if w.failed.is_none() {
                    if let Err(e) = w.observe(sim) {
                        w.failed = Some(e.to_string());
                    }
                }
                Ok(())
            }),
        );
        Watch(watching)
    }

    /// The pixels `eye`'s self-model now takes for the robot's own body (0/255, an image of
    /// `like`'s size): none before it has seen anything move.
    pub fn own_body(&self, eye: Eye, like: &Mat) -> Result<Mat, WatchError> {
        let w = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(problem) = &w.failed {
            return Err(WatchError::Film(problem.clone()));
        }
        let model = w.models.iter().find(|(e, _)| *e == eye).map(|(_, m)| m);
        match model.map(SelfModel::own_body).transpose()?.flatten() {
            Some(mask) => Ok(mask),
            None => Ok(Mat::zeros(like.rows(), like.cols(), core::CV_8UC1)?.to_mat()?),
        }
    }
}

impl Watching {
    fn observe(&mut self, sim: &Simulator) -> Result<(), WatchError> {
        let joints = sim.arm_joints()?;
        let time = sim.time()?;
        for (eye, model) in &mut self.models {
            let image = sim.quick_rgb(eye.camera())?;
            let depth = sim.depth(eye.camera())?;
            model.observe(&image, &depth, &joints, time)?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    #[error("the self-model's film failed: {0}")]
    Film(String),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("self-identification")]
    SelfModel(#[from] SelfError),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}
