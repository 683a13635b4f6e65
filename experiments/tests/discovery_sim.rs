//! Discovery in MuJoCo: two touching boxes that one look cannot tell apart, one push chosen by
//! Patten's uncertainty strategy from the robot's own view (no object list, no target), and
//! the segmentation afterwards scored against the simulator's labels. Needs `./setup`.

use experiments::data::collect::Session;
use experiments::perception::interactive::{InteractiveSettings, Segmentation};
use experiments::perception::push_strategy::{choose, PushSettings, PushStrategy};
use experiments::perception::score::f1_score;
use experiments::perception::view::{displacements, flow, Cloud, Eye, View};
use experiments::sim::SceneSpec;
use opencv::prelude::*;

const TWO_BOXES: &str = r#"
name = "two_touching_boxes"
target = "left"

[view]
width = 320
height = 240

[[light]]
direction = [0.3, 0.4, -1.0]
intensity = 0.7

[[object]]
name = "left"
shape = "box"
size = [0.025, 0.025, 0.03]
rgba = [0.8, 0.3, 0.2, 1.0]
position = [-0.025, 0.0]
yaw = 0.0
jitter = 0.0

[[object]]
name = "right"
shape = "box"
size = [0.025, 0.025, 0.02]
rgba = [0.8, 0.3, 0.2, 1.0]
position = [0.025, 0.0]
yaw = 0.0
jitter = 0.0

[robot]
model = "panda"
mount = [-0.6, 0.0, 0.0]
"#;

/// Each cloud point's true object (labels 1 and 2), none for the table and the robot.
fn truth(view: &View, cloud: &Cloud) -> Vec<Option<u32>> {
    view.labels_at(cloud)
        .unwrap()
        .into_iter()
        .map(|l| (l == 1 || l == 2).then_some(l as u32))
        .collect()
}

#[test]
fn one_uncertainty_push_separates_two_touching_boxes() {
    let spec = SceneSpec::from_toml(TWO_BOXES, "two_touching_boxes.toml").unwrap();
    let mut session = Session::new(&spec, 1).unwrap();
    let before = session.view(Eye::RightEye).unwrap();
    let cloud = before.cloud(1);
    let first = Segmentation::first_look(cloud.points.clone(), InteractiveSettings::default(), 1);
    let f1_before = f1_score(&truth(&before, &cloud), &first.point_segments());
    assert!(
        f1_before.f1 < 0.8,
        "one look should not separate touching boxes: F1 {:.3}",
        f1_before.f1
    );

    let viewpoint = before.camera.pose.translation.vector.into();
    let push = choose(
        PushStrategy::Uncertainty,
        &first,
        &viewpoint,
        &PushSettings::default(),
        1,
    )
    .expect("the uncertainty strategy finds a push");
    // The push is at one of the boxes, from the robot's own view.
    let (column, row) = before
        .camera
        .project(&push.contact)
        .map(|p| (p.x as i32, p.y as i32))
        .unwrap();
    let near = (-3..=3).flat_map(|dy| (-3..=3).map(move |dx| (column + dx, row + dy)));
    let on_a_box = near
        .filter_map(|(c, r)| before.labels.at_2d::<u8>(r, c).ok().copied())
        .any(|l| l == 1 || l == 2);
    assert!(on_a_box, "the push at {:?} is not at a box", push.contact);

    session.push(&push).unwrap();
    let after = session.view(Eye::RightEye).unwrap();
    let moved = displacements(
        &cloud,
        &before,
        &after,
        &flow(&before.image, &after.image).unwrap(),
    );
    let after_cloud = after.cloud(1);
    let second = first.after_push(&moved, after_cloud.points.clone(), 2);
    let after_truth = truth(&after, &after_cloud);
    let f1_after = f1_score(&after_truth, &second.point_segments());
    let f1_static = f1_score(
        &after_truth,
        &Segmentation::first_look(after_cloud.points, InteractiveSettings::default(), 2)
            .point_segments(),
    );
    eprintln!(
        "two touching boxes, one uncertainty push at {:?} along {:?}: F1 {:.3} before, {:.3} after \
         (a first look at the scene after: {:.3})",
        push.contact, push.direction, f1_before.f1, f1_after.f1, f1_static.f1
    );
    assert!(
        f1_after.f1 > 0.9,
        "after one push: F1 {:.3} ({:?})",
        f1_after.f1,
        f1_after.objects
    );
}

const ONE_BOX: &str = r#"
name = "one_box"
target = "box"

[view]
width = 320
height = 240

[[object]]
name = "box"
shape = "box"
size = [0.025, 0.025, 0.03]
rgba = [0.2, 0.5, 0.8, 1.0]
position = [0.0, 0.0]
yaw = 0.0
jitter = 0.0

[robot]
model = "panda"
mount = [-0.6, 0.0, 0.0]
"#;

/// Filming a push: frames at 25 a second, their depth, what the self-model takes for the
/// robot's body in each, and MuJoCo's contacts, the truth Arsenio's events are checked
/// against. What the events make of this one film is printed, not asserted: their timing over
/// many pushes is `evovis discover SPEC --events`'s table (see the README).
#[test]
fn a_filmed_push_touches_the_box_in_its_middle_frames() {
    use experiments::perception::actor_events::{depth_motion_masks, events_beside_body};
    use experiments::perception::events::{area, events, motion_masks, EventSettings};
    use experiments::perception::push_strategy::Push;
    use experiments::perception::self_identification::SelfSettings;
    use nalgebra::{Point3, Vector3};
    let spec = SceneSpec::from_toml(ONE_BOX, "one_box.toml").unwrap();
    let mut session = Session::new(&spec, 1).unwrap();
    session.watch_self(SelfSettings::default());
    // At the box's -x face, coming down 3 cm before it and pushing 8 cm on.
    let push = Push {
        contact: Point3::new(-0.025, 0.0, 0.03),
        direction: Vector3::x(),
        length: 0.08,
        approach: 0.03,
    };
    let film = session.film_push(&push, Eye::RightEye).unwrap();
    assert_eq!(film.frames.len(), film.touching.len());
    let first = film
        .touching
        .iter()
        .position(|&t| t)
        .expect("MuJoCo has the gripper touch the box");
    let last = film.touching.iter().rposition(|&t| t).unwrap();
    // Coming down 12 cm and 3 cm along at 10 cm/s is about 1.5 s before the touch; lifting
    // away 12 cm is about 1.2 s after it.
    let (fps, n) = (film.fps, film.frames.len());
    assert!(
        first as f64 > 1.0 * fps && (n - last) as f64 > 0.8 * fps,
        "touching frames {first}..={last} of {n}"
    );
    let settings = EventSettings {
        fps,
        ..EventSettings::default()
    };
    let seen = events(&motion_masks(&film.frames, &settings).unwrap(), &settings).unwrap();
    // A depth and a body for every frame; the self-model has taken something for the body
    // while the hand pushes (it learnt the arm on its way to the push).
    assert_eq!((film.depths.len(), film.own_body.len()), (n, n));
    let bodied = film.own_body[first..=last]
        .iter()
        .filter(|b| area(b).unwrap() > 0)
        .count();
    let width = film.frames[0].cols() as usize;
    let beside = events_beside_body(
        &depth_motion_masks(&film.depths, width, 0.004).unwrap(),
        &film.own_body,
        &settings,
    )
    .unwrap();
    eprintln!(
        "filmed push: {n} frames, MuJoCo touching {first}..={last}; events seen {}: {seen:?}; \
         in depth beside the body (a body in {bodied} of the touching frames): {beside:?}",
        seen.len()
    );
    assert!(
        bodied * 2 > last + 1 - first,
        "a body in {bodied} of {} touching frames",
        last + 1 - first
    );
}

/// Schiebener's points from the two eyes on a speckled pile: the features both eyes match lie
/// where the depth camera sees the same pixels, and the verification by pushing finds both
/// objects of a two-object pile with no false one.
#[test]
fn stereo_features_agree_with_depth_and_pushes_verify_both_objects_of_a_pair() {
    use experiments::papers::trials::speckled_pile;
    use experiments::papers::verification::run_verification;
    use experiments::perception::stereo::{stereo_features, StereoSettings};
    let spec = speckled_pile(2, 1).unwrap();
    let session = Session::new(&spec, 1).unwrap();
    let (left, right) = (
        session.view(Eye::LeftEye).unwrap(),
        session.view(Eye::RightEye).unwrap(),
    );
    let features = stereo_features(
        (&left.image, &left.camera),
        (&right.image, &right.camera),
        &StereoSettings::default(),
    )
    .unwrap();
    let mut off: Vec<f64> = features
        .points
        .iter()
        .zip(&features.pixels)
        .filter_map(|(p, px)| Some((p - left.point_at(px.x as i32, px.y as i32)?).norm()))
        .collect();
    off.sort_by(f64::total_cmp);
    assert!(features.len() > 150, "{} features", features.len());
    let (median, p90) = (off[off.len() / 2], off[off.len() * 9 / 10]);
    assert!(
        median < 0.003 && p90 < 0.015,
        "error from depth: median {median:.4} m, 90th percentile {p90:.4} m"
    );
    drop(session);
    let trial = run_verification(2, 1, 6).unwrap();
    assert!(trial.hypotheses >= 2, "{trial:?}");
    assert_eq!(
        (trial.verified_objects, trial.false_objects),
        (2, 0),
        "{trial:?}"
    );
}
