//! Arsenio's contact and release events checked against MuJoCo: a push chosen as Patten's
//! uncertainty strategy would (at the generated pile's first look) is filmed at 25 frames a
//! second (`Session::film_push`), the events are detected from the frames alone
//! (`perception::events`, or `perception::actor_events` in depth beside the self-model's
//! body), and their frames are compared with those in which MuJoCo has the robot touching an
//! object. MuJoCo's contact list only scores; the events never see it.

use crate::papers::trials::{first_look, FirstLook, TrialError, TrialSettings};
use crate::perception::actor_events::{depth_motion_masks, events_beside_body, EventsSeen};
use crate::perception::events::{events, motion_masks, Event, EventSettings};
use crate::perception::push_strategy::{choose, PushStrategy};
use crate::perception::self_identification::SelfSettings;
use opencv::prelude::*;

/// A pixel's depth moved when it changed by more than this (metres) between frames: well
/// above the renderer's depth noise, well below a 2 cm object's edge.
const DEPTH_MOVED: f32 = 0.004;

/// One filmed push and what the events made of it.
#[derive(Clone, Debug, PartialEq)]
pub struct TouchTrial {
    pub objects: usize,
    pub seed: u64,
    pub frames: usize,
    /// The first and last frames in which MuJoCo has the robot touching an object (none: the
    /// push touched nothing, or no push was found).
    pub touching: Option<(usize, usize)>,
    /// Every event detected, in order.
    pub events: Vec<Event>,
}

impl TouchTrial {
    /// The first detected contact's error in frames (detected − MuJoCo's first touch).
    pub fn contact_error(&self) -> Option<i64> {
        Some(self.first_contact()? as i64 - self.touching?.0 as i64)
    }

    /// The error of the first release after the first contact (detected − MuJoCo's last
    /// touch).
    pub fn release_error(&self) -> Option<i64> {
        let contact = self.first_contact()?;
        let release = self.events.iter().find_map(|e| match *e {
            Event::Release { frame } if frame > contact => Some(frame),
            _ => None,
        })?;
        Some(release as i64 - self.touching?.1 as i64)
    }

    fn first_contact(&self) -> Option<usize> {
        self.events.iter().find_map(|e| match *e {
            Event::Contact { frame } => Some(frame),
            Event::Release { .. } => None,
        })
    }
}

/// Films the first push of a trial on the pile of `objects` from `seed`, by eyes at
/// `eye_from` (the scene's default where none), its events seen as `seen` says. For
/// [`EventsSeen::DepthBesideBody`] the robot watches itself from the first look on (its
/// self-model learns its body on the arm's way to the push).
pub fn run_touch_trial(
    objects: usize,
    seed: u64,
    seen: EventsSeen,
    eye_from: Option<[f64; 3]>,
) -> Result<TouchTrial, TrialError> {
    let settings = TrialSettings {
        eye_from,
        ..TrialSettings::default()
    };
    let FirstLook {
        mut session,
        view,
        segmentation,
        ..
    } = first_look(objects, seed, &settings)?;
    if seen == EventsSeen::DepthBesideBody {
        session.watch_self(SelfSettings::default());
    }
    let viewpoint = view.camera.pose.translation.vector.into();
    let mut trial = TouchTrial {
        objects,
        seed,
        frames: 0,
        touching: None,
        events: Vec::new(),
    };
    let draw = seed.wrapping_mul(1000);
    let Some(push) = choose(
        PushStrategy::Uncertainty,
        &segmentation,
        &viewpoint,
        &settings.push,
        draw,
    ) else {
        return Ok(trial);
    };
    let film = session.film_push(&push, settings.eye)?;
    let event_settings = EventSettings {
        fps: film.fps,
        ..EventSettings::default()
    };
    trial.frames = film.frames.len();
    trial.touching = film
        .touching
        .iter()
        .position(|&t| t)
        .zip(film.touching.iter().rposition(|&t| t));
    trial.events = match seen {
        EventsSeen::Brightness => events(
            &motion_masks(&film.frames, &event_settings)?,
            &event_settings,
        )?,
        EventsSeen::DepthBesideBody => {
            let width = film.frames.first().map_or(0, |f| f.cols().max(0) as usize);
            let masks = depth_motion_masks(&film.depths, width, DEPTH_MOVED)?;
            events_beside_body(&masks, &film.own_body, &event_settings)?
        }
    };
    Ok(trial)
}
