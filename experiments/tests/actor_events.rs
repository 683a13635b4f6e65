//! Arsenio's events seen in depth beside the robot's body (`perception::actor_events`), on a
//! scripted poke drawn in depth: an actor reaches a block, pushes it, rests on it, and rises
//! away, while a part of the arm far from both swings into view just before the touch.

use experiments::perception::actor_events::{depth_motion_masks, events_beside_body};
use experiments::perception::events::{Event, EventSettings};
use opencv::core::{self, Mat, Rect};
use opencv::prelude::*;

const W: usize = 96;
const H: usize = 64;

/// Depth frames and the body's pixels in each: the table at 1 m, the actor (12 × 12, 0.9 m)
/// moving 2 px a frame, reaching the block (14 × 18, 0.95 m) in frame 15, pushing it in
/// frames 16–23, resting against it in frames 24–33 and rising from frame 34; the arm's
/// elbow (0.85 m) appears far from everything in frame 14 and moves with the actor. With
/// `slide`, the actor slides down along the block's side in frames 24–27 before it rests.
fn scripted_poke_in_depth(slide: bool) -> (Vec<Vec<f32>>, Vec<Mat>) {
    let (mut ax, mut ay, mut ox) = (0i32, 24i32, 42i32);
    let mut elbow: Option<i32> = None;
    let (mut depths, mut bodies) = (Vec::new(), Vec::new());
    for t in 0..44 {
        let mut depth = vec![1.0f32; W * H];
        let mut body = Mat::zeros(H as i32, W as i32, core::CV_8UC1)
            .unwrap()
            .to_mat()
            .unwrap();
        let mut fill = |r: Rect, d: f32, body: Option<&mut Mat>| {
            for y in r.y.max(0)..(r.y + r.height).min(H as i32) {
                for x in r.x.max(0)..(r.x + r.width).min(W as i32) {
                    depth[y as usize * W + x as usize] = d;
                }
            }
            if let Some(b) = body {
                opencv::imgproc::rectangle(
                    b,
                    r,
                    core::Scalar::all(255.0),
                    -1,
                    opencv::imgproc::LINE_8,
                    0,
                )
                .unwrap();
            }
        };
        fill(Rect::new(ox, 22, 14, 18), 0.95, None);
        fill(Rect::new(ax, ay, 12, 12), 0.9, Some(&mut body));
        if let Some(ex) = elbow {
            fill(Rect::new(ex, 50, 10, 8), 0.85, Some(&mut body));
        }
        depths.push(depth);
        bodies.push(body);
        if t < 23 {
            ax += 2;
            if t >= 15 {
                ox += 2;
            }
            elbow = match (t, elbow) {
                (13, _) => Some(70),
                (_, Some(ex)) => Some(ex + 2),
                (_, None) => None,
            };
        } else if slide && t < 27 {
            ay += 2;
        } else if t >= 33 {
            ay -= 2;
        }
    }
    (depths, bodies)
}

/// The settings at the script's own scale: stated for frames of its width.
fn script_settings() -> EventSettings {
    EventSettings {
        reference_width: W as i32,
        ..EventSettings::default()
    }
}

#[test]
fn contact_is_the_block_starting_to_move_and_release_the_hand_leaving_it() {
    let (depths, bodies) = scripted_poke_in_depth(false);
    let masks = depth_motion_masks(&depths, W, 0.004).unwrap();
    let settings = script_settings();
    let found = events_beside_body(&masks, &bodies, &settings).unwrap();
    // Not the elbow swinging into view (frame 14), nor the block stopping under the hand
    // that rests on it (frame 24): the block's first motion, and the hand moving away.
    assert_eq!(
        found,
        vec![Event::Contact { frame: 16 }, Event::Release { frame: 34 }]
    );
    // Without the body, the elbow's arrival is taken for a contact.
    let nobody: Vec<Mat> = bodies
        .iter()
        .map(|b| {
            Mat::zeros(b.rows(), b.cols(), core::CV_8UC1)
                .unwrap()
                .to_mat()
                .unwrap()
        })
        .collect();
    let blind = events_beside_body(&masks, &nobody, &settings).unwrap();
    assert_eq!(
        blind.first(),
        Some(&Event::Contact { frame: 14 }),
        "{blind:?}"
    );
}

#[test]
fn a_hand_that_slides_on_after_the_block_stops_has_not_let_go() {
    let (depths, bodies) = scripted_poke_in_depth(true);
    let masks = depth_motion_masks(&depths, W, 0.004).unwrap();
    // The block stops in frame 24 while the hand slides on beside it: not a release then, but
    // when the hand rises after resting.
    let found = events_beside_body(&masks, &bodies, &script_settings()).unwrap();
    assert_eq!(
        found,
        vec![Event::Contact { frame: 16 }, Event::Release { frame: 34 }]
    );
}

#[test]
fn depth_frames_of_the_wrong_size_are_refused_by_frame() {
    let (mut depths, bodies) = scripted_poke_in_depth(false);
    depths[5].pop();
    let e = depth_motion_masks(&depths, W, 0.004).unwrap_err();
    assert!(e.message.contains("frame 5"), "{}", e.message);
    let masks = depth_motion_masks(&depths[..5], W, 0.004).unwrap();
    let e = events_beside_body(&masks, &bodies, &EventSettings::default()).unwrap_err();
    assert!(
        e.message.contains("44 frames of the body for 5"),
        "{}",
        e.message
    );
}
