//! Contact and release when the robot knows its own body: Arsenio's events
//! ([`events`](crate::perception::events)) seen in depth, with the self-model's pixels of the
//! arm kept out of the contact test.
//!
//! In a filmed MuJoCo push, brightness motion is the wrong thing to watch in two ways. The
//! arm's shadows sweep the table (a fifth to a half of the moving pixels while the hand comes
//! down), and they reach places nothing moved in the last 0.5 s: a "contact" fires half a
//! second before the touch. And the arm's own edges move out of their history too. So here
//!
//! - motion is a change of *depth* ([`depth_motion_masks`]), which a shadow does not make;
//! - a contact is the same test as Arsenio's (new motion away from the motion of the last
//!   0.5 s, going on next frame) on what moves *outside* the robot's own body, as its
//!   self-model ([`SelfModel`](crate::perception::self_identification::SelfModel)) takes it,
//!   widened by the actor's margin, and against what moved outside it: the hand is beside what
//!   it touches, so its own recent motion would hide the touch. Nothing the simulator labels
//!   is read;
//! - a release is the actor losing the object: once the touched object's motion (followed
//!   from frame to frame, as Arsenio's) is lost, where it went grows with whatever moves
//!   beside it (within three `reach`es: the object sliding on behind the hand, the hand
//!   pushing on) until beside it goes quiet; the release is the first frame after that quiet
//!   in which something moves beside it again, and goes on moving next frame. A hand that
//!   stops with the object and rests on it has not let go; it does when it moves away. (A
//!   hand that moves on as the object stops, with no quiet between, is not seen letting go.)

use crate::perception::events::{
    area, far_from, near, near_to, widened_by_margin, Event, EventSettings,
};
use opencv::core::{self, Mat};
use opencv::prelude::*;

/// What Arsenio's events are seen in: a closed set, chosen by a discovery spec's
/// `events_seen`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum EventsSeen {
    /// The paper's: grey-level motion, every moving pixel ([`events`](crate::perception::events::events)).
    #[default]
    Brightness,
    /// Depth motion, the self-model's body kept out of the contact test ([`events_beside_body`]).
    DepthBesideBody,
}

/// Each frame's depth motion (0/255): where the depth changed by more than `threshold` metres
/// since the frame before (the first frame's is empty). `depths` are row-major, `width` wide.
pub fn depth_motion_masks(
    depths: &[Vec<f32>],
    width: usize,
    threshold: f32,
) -> opencv::Result<Vec<Mat>> {
    let mut masks = Vec::with_capacity(depths.len());
    for (k, depth) in depths.iter().enumerate() {
        if width == 0 || depth.len() % width != 0 {
            return Err(opencv::Error::new(
                core::StsBadSize,
                format!(
                    "frame {k}'s depth has {} values, not rows of {width}",
                    depth.len()
                ),
            ));
        }
        let rows = depth.len() / width;
        let moved: Vec<u8> = match k.checked_sub(1).map(|j| &depths[j]) {
            Some(before) if before.len() == depth.len() => depth
                .iter()
                .zip(before)
                .map(|(a, b)| if (a - b).abs() > threshold { 255 } else { 0 })
                .collect(),
            Some(_) => {
                return Err(opencv::Error::new(
                    core::StsBadSize,
                    format!("frame {k}'s depth is not the size of the frame before it"),
                ))
            }
            None => vec![0; depth.len()],
        };
        masks.push(Mat::new_rows_cols_with_data(rows as i32, width as i32, &moved)?.try_clone()?);
    }
    Ok(masks)
}

/// Contacts and releases in `masks` (motion, e.g. [`depth_motion_masks`]) with `body` the
/// pixels each frame's self-model takes for the robot's own body (0/255, one per mask).
pub fn events_beside_body(
    masks: &[Mat],
    body: &[Mat],
    settings: &EventSettings,
) -> opencv::Result<Vec<Event>> {
    let settings = &match masks.first() {
        Some(m) => settings.at_width(m.cols()),
        None => return Ok(Vec::new()),
    };
    if body.len() != masks.len() {
        return Err(opencv::Error::new(
            core::StsBadSize,
            format!(
                "{} frames of the body for {} of motion",
                body.len(),
                masks.len()
            ),
        ));
    }
    // Each frame's motion outside the body's widened pixels.
    let mut off_body = Vec::with_capacity(masks.len());
    for (mask, body) in masks.iter().zip(body) {
        let widened = widened_by_margin(body, settings)?;
        let (mut outside, mut off) = (Mat::default(), Mat::default());
        core::bitwise_not(&widened, &mut outside, &core::no_array())?;
        core::bitwise_and(mask, &outside, &mut off, &core::no_array())?;
        off_body.push(off);
    }
    let history = ((settings.history_seconds * settings.fps).round() as usize).max(1);
    let areas: Vec<usize> = masks.iter().map(area).collect::<opencv::Result<_>>()?;
    let min = settings.min_area.max(1) as usize;
    let mut found = Vec::new();
    // The touched object's last motion while it moves, with all of its motion since the
    // contact (where it went); once it stopped, that.
    let mut object: Option<(Mat, Mat)> = None;
    // Where the object went once it is no longer followed, and whether beside it has been
    // quiet since.
    let mut rest: Option<(Mat, bool)> = None;
    let beside = 3.0 * settings.reach;
    let quiet = 2 * min;
    let mut k = history + 1;
    while k + 1 < masks.len() {
        if object.is_none() && rest.is_none() {
            // Arsenio's contact, on what moves beside the body: the actor moving all through
            // the history, the new motion away from all that moved beside the body in it.
            if areas[k - history..k].iter().all(|&a| a >= min) {
                // Judged against what moved beside the body too: the hand is next to what it
                // touches, so all of its motion of the last 0.5 s would hide the touched
                // object's first motion (10 of 20 pushes found no contact judged so).
                let before: Vec<&Mat> = off_body[k - history..k].iter().collect();
                let onset = far_from(&off_body[k], &before, settings.reach)?;
                let goes_on = near_to(&off_body[k + 1], &onset, settings.reach)?;
                if area(&onset)? >= min && goes_on >= min {
                    found.push(Event::Contact { frame: k });
                    object = Some((onset.clone(), onset));
                    k += 1;
                    continue;
                }
            }
        } else if let Some((last, swept)) = &object {
            let following = near(&off_body[k], last, settings.reach)?;
            if area(&following)? >= min {
                let mut wider = Mat::default();
                core::bitwise_or(swept, &following, &mut wider, &core::no_array())?;
                object = Some((following, wider));
            } else if near_to(&off_body[k + 1], last, settings.reach)? < min {
                rest = object.take().map(|(_, swept)| (swept, false));
                continue;
            }
        } else if let Some((at, quieted)) = &mut rest {
            let going = near(&masks[k], at, beside)?;
            let here = area(&going)?;
            if !*quieted {
                // Not followed is not at rest: the object may be sliding on behind the hand,
                // the hand pushing on. Where it went grows with what moves beside it until
                // beside it goes quiet (the hand resting on it, or gone).
                if here < quiet {
                    *quieted = true;
                } else {
                    let mut wider = Mat::default();
                    core::bitwise_or(&*at, &going, &mut wider, &core::no_array())?;
                    *at = wider;
                }
            } else if here >= quiet && near_to(&masks[k + 1], at, beside)? >= quiet {
                // Quiet beside the object, then motion again: the hand moving away from it.
                found.push(Event::Release { frame: k });
                rest = None;
                k += 2;
                continue;
            }
        }
        k += 1;
    }
    Ok(found)
}
