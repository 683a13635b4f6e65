//! The arm: robosuite's Panda composed into a scene with MjSpec, moved to Cartesian targets by
//! damped-least-squares inverse kinematics on MuJoCo's Jacobians.

use experiments::data::collect::{run_episode, Episode, Eye, Frame};
use experiments::data::labels::{LabelMemo, LabelSource};
use experiments::data::repertoire::Repertoire;
use experiments::sim::arm::ArmControl;
use experiments::sim::{SceneSpec, Simulator};
use nalgebra::Vector3;

fn arm_scene() -> SceneSpec {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/three_objects_with_arm.toml"
    );
    SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap()
}

/// The arm scene (seed 1), settled for 0.6 s.
fn settled(spec: &SceneSpec) -> Simulator {
    let sim = Simulator::new(
        &spec.to_mjcf(1),
        &spec.mjcf_assets,
        160,
        120,
        &spec.labelled_bodies(),
        spec.robot_home(),
    )
    .unwrap();
    sim.step(300).unwrap();
    sim
}

#[test]
fn inverse_kinematics_reaches_free_space_targets() {
    let spec = arm_scene();
    let sim = settled(&spec);
    let mut control = ArmControl::new(&sim).unwrap();
    for target in [
        Vector3::new(-0.2, 0.1, 0.3),
        Vector3::new(-0.1, -0.1, 0.15),
        Vector3::new(-0.3, 0.0, 0.4),
    ] {
        let error = control.move_to(&sim, target, 0.2).unwrap();
        println!("target {target:?}: {:.1} mm off", error * 1e3);
        assert!(
            error < 0.01,
            "the gripper stopped {:.1} mm from {target:?}",
            error * 1e3
        );
    }
    // The gripper points down (its z axis along −z of the world) within 20 degrees: orientation
    // is weighted below position, and this is what it reaches today.
    let (_, r) = sim.grip_pose().unwrap();
    println!(
        "gripper z axis: world z {:.3} ({:.0} degrees from straight down)",
        r[8],
        (-r[8]).acos().to_degrees()
    );
    assert!(
        r[8] < -(20f64.to_radians().cos()),
        "gripper z axis has world z {}",
        r[8]
    );
}

#[test]
fn inverse_kinematics_reaches_targets_just_above_the_table() {
    // Where pushes and pokes happen: a few centimetres above the top, around the objects.
    let spec = arm_scene();
    let sim = settled(&spec);
    let mut control = ArmControl::new(&sim).unwrap();
    // Well clear of the objects (the mug at x -0.05, the ball at -0.13, y 0.08; the box at 0.08).
    for target in [
        Vector3::new(-0.2, -0.1, 0.15),
        Vector3::new(-0.2, -0.1, 0.06),
        Vector3::new(-0.05, -0.12, 0.06),
        Vector3::new(0.1, -0.15, 0.08),
    ] {
        let error = control.move_to(&sim, target, 0.15).unwrap();
        println!("target {target:?}: {:.1} mm off", error * 1e3);
        assert!(
            error < 0.01,
            "the gripper stopped {:.1} mm from {target:?}",
            error * 1e3
        );
    }
}

#[test]
fn an_arm_action_in_a_scene_without_an_arm_is_refused_by_name() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/one_object.toml");
    let spec = SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    let repertoire = Repertoire::from_toml(
        "[[action]]\nname = \"nudge\"\nkind = \"arm\"\ntoward = [0.0, -0.3]\nspeed = 0.1\nmoved_at_least = 0.01\nwaypoint = [{ position = [0.0, 0.0, 0.2] }]\n",
        "test.toml",
    )
    .unwrap();
    let err = run_episode(&spec, &repertoire, &["nudge".to_string()], 0, None, |_| {})
        .err()
        .expect("refused");
    assert!(
        err.to_string().contains("nudge") && err.to_string().contains("no [robot]"),
        "{err}"
    );
    let err = run_episode(&spec, &repertoire, &["jump".to_string()], 0, None, |_| {})
        .err()
        .expect("refused");
    assert!(
        err.to_string().contains("`jump` is not in the repertoire")
            && err.to_string().contains("nudge"),
        "{err}"
    );
}

#[test]
fn a_push_moves_the_target_about_10_cm_and_motion_and_discovered_labels_find_it() {
    let spec = arm_scene();
    let names: Vec<String> = ["static", "push", "poke"].map(String::from).to_vec();
    let episode = run_episode(&spec, &Repertoire::builtin(), &names, 2, None, |_| {}).unwrap();
    let push = &episode.outcomes[1];
    println!(
        "push: {} ({:.1} cm)",
        push.detail,
        push.target_moved * 100.0
    );
    assert!(push.succeeded, "{}", push.detail);
    assert!(
        (0.06..0.14).contains(&push.target_moved),
        "the push moved the target {:.1} cm",
        push.target_moved * 100.0
    );
    // Still standing: its axis within 10 degrees of vertical.
    let pose = &episode.frames[2].info.objects[0].1;
    let (x, y) = (pose[4], pose[5]); // the quaternion's x and y: its tilt away from vertical
    let tilt = (1.0 - 2.0 * (x * x + y * y))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    assert!(tilt < 10.0, "the mug tilted {tilt:.0} degrees");
    assert!(episode.outcomes[2].target_moved < 0.03, "a poke is small");
    // Motion labels of the push frames against the oracle: what they reach here.
    let robot = spec.labelled_bodies().len() as u8;
    assert_eq!(
        episode.before.len(),
        4,
        "both eyes before the push and before the poke"
    );
    for eye in 0..2 {
        let after = &episode.frames[2 + eye];
        let before = &episode.before[eye];
        let mask = experiments::data::labels::motion_mask(before, after, robot).unwrap();
        let oracle =
            experiments::data::collect::mask_of(&after.labels, episode.target_label).unwrap();
        let mcc = cgp::Sample::new(&after.image, &oracle)
            .unwrap()
            .confusion_of_mask(&mask)
            .mcc();
        println!("{}: motion label MCC {mcc:.3}", after.info.name);
        assert!(mcc > 0.5, "{}: motion label MCC {mcc:.3}", after.info.name);
        // The discovered label: the object discovery finds nearest where the scene file says
        // the mug stands, from colour, depth and the push's motion alone, made exact in the
        // image by GrabCut (0.95 here; the segment's own pixels gave 0.75).
        let split = LabelSource::Discovered
            .split(&spec, "mug", Some([-0.05, 0.02]), &[before, after])
            .unwrap();
        assert_eq!(split.len(), 1, "an object discovered near the mug");
        let mask = &split.images[0].mask;
        let mcc = cgp::Sample::new(&after.image, &oracle)
            .unwrap()
            .confusion_of_mask(mask)
            .mcc();
        println!("{}: discovered label MCC {mcc:.3}", after.info.name);
        assert!(
            mcc > 0.85,
            "{}: discovered label MCC {mcc:.3}",
            after.info.name
        );
        // GrabCut's k-means draws from OpenCV's thread-local generator: the label is the same
        // on a thread whose generator has been drawn from before.
        let again = std::thread::scope(|s| {
            s.spawn(|| {
                let mut noise = opencv::core::Mat::new_rows_cols_with_default(
                    7,
                    7,
                    opencv::core::CV_8UC1,
                    opencv::core::Scalar::all(0.0),
                )
                .unwrap();
                opencv::core::randu(
                    &mut noise,
                    &opencv::core::Scalar::all(0.0),
                    &opencv::core::Scalar::all(255.0),
                )
                .unwrap();
                LabelSource::Discovered
                    .split(&spec, "mug", Some([-0.05, 0.02]), &[before, after])
                    .unwrap()
            })
            .join()
            .unwrap()
        });
        let mut differ = opencv::core::Mat::default();
        opencv::core::bitwise_xor(
            mask,
            &again.images[0].mask,
            &mut differ,
            &opencv::core::no_array(),
        )
        .unwrap();
        assert_eq!(opencv::core::count_non_zero(&differ).unwrap(), 0);
    }
    // Step by step, as the loop labels (each discovered label made once, from where the step
    // before left off): the push's frames; then a try of the poke whose frame differs (a
    // capture of the same name with other pixels); then every frame. The masks are those made
    // at once, bit for bit.
    let all: Vec<&Frame> = episode.frames.iter().chain(&episode.before).collect();
    let near = Some([-0.05, 0.02]);
    let at_once = LabelSource::Discovered
        .split(&spec, "mug", near, &all)
        .unwrap();
    assert!(at_once.len() >= 3, "{} discovered labels", at_once.len());
    let poke = &episode.frames[4];
    assert!(poke.info.name.starts_with("002_poke"), "{}", poke.info.name);
    let mut tried = poke
        .renamed(poke.info.name.clone(), poke.info.phase)
        .unwrap();
    opencv::core::flip(&poke.image, &mut tried.image, 1).unwrap();
    let upto_push: Vec<&Frame> = all
        .iter()
        .copied()
        .filter(|f| !f.info.name.starts_with("002_"))
        .collect();
    let mut with_try = upto_push.clone();
    with_try.push(&tried);
    with_try.extend(
        all.iter()
            .copied()
            .filter(|f| f.info.name.starts_with("002_poke_before")),
    );
    let mut memo = LabelMemo::default();
    for frames in [&upto_push, &with_try] {
        LabelSource::Discovered
            .split_kept(&spec, "mug", near, frames, &mut memo)
            .unwrap();
    }
    let stepwise = LabelSource::Discovered
        .split_kept(&spec, "mug", near, &all, &mut memo)
        .unwrap();
    assert_eq!(stepwise.len(), at_once.len());
    for (a, b) in at_once.images.iter().zip(&stepwise.images) {
        let mut differ = opencv::core::Mat::default();
        opencv::core::bitwise_xor(&a.mask, &b.mask, &mut differ, &opencv::core::no_array())
            .unwrap();
        assert_eq!(
            (
                a.name.as_str(),
                opencv::core::count_non_zero(&differ).unwrap()
            ),
            (b.name.as_str(), 0)
        );
    }
}

#[test]
fn lift_and_drop_and_rotate_grasp_the_target_firmly() {
    let spec = arm_scene();
    let names: Vec<String> = ["lift_and_drop", "rotate"].map(String::from).to_vec();
    let episode = run_episode(&spec, &Repertoire::builtin(), &names, 2, None, |_| {}).unwrap();
    for o in &episode.outcomes {
        println!("{}: {}", o.action, o.detail);
        assert!(
            o.succeeded && o.detail.contains("grasped"),
            "{}: {}",
            o.action,
            o.detail
        );
    }
    let drop = &episode.outcomes[0];
    assert!(
        (0.03..0.2).contains(&drop.target_moved),
        "dropped {:.1} cm away",
        drop.target_moved * 100.0
    );
    // The weld holds: the target keeps its place in the hand to a few millimetres.
    let slip: f64 = drop
        .detail
        .split("slipped at most ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|v| v.parse().ok())
        .expect("the slip is reported");
    assert!(slip < 5.0, "slipped {slip} mm");
}

#[test]
fn a_tall_box_on_end_is_grasped_across_its_narrow_side_and_rotating_turns_its_print_to_the_eyes() {
    // robosuite's cereal box stands on end with a 3 cm side to the camera; the fingers (8 cm
    // open) cannot span its 10 cm, so they must close across its 3 cm, 2.5 cm below its 15 cm
    // top, and the grasp must count the mesh's own body as the target.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cereal_box.toml");
    let spec = SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    let names: Vec<String> = ["static", "rotate"].map(String::from).to_vec();
    let episode = run_episode(&spec, &Repertoire::builtin(), &names, 1, None, |_| {}).unwrap();
    let rotate = &episode.outcomes[1];
    println!("rotate: {}", rotate.detail);
    assert!(
        rotate.succeeded && rotate.detail.contains("grasped"),
        "{}",
        rotate.detail
    );
    // The print shows: the target covers far more of the view than its narrow side did.
    let pixels = |action: &str| {
        episode
            .frames
            .iter()
            .find(|f| f.info.action == action && f.info.eye == Eye::LeftEye)
            .map(|f| f.info.target_pixels)
            .unwrap()
    };
    let (side, print) = (pixels("static"), pixels("rotate"));
    println!("target pixels: {side} from the side, {print} after rotating");
    assert!(
        print > 2 * side,
        "{side} pixels from the side, {print} after rotating"
    );
}

#[test]
fn a_repeated_push_is_a_new_push_and_its_recorded_parameters_replay_it() {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    let spec = arm_scene();
    let push = Repertoire::builtin()
        .select(&["push".to_string()], "the built-in repertoire")
        .unwrap()
        .remove(0);
    let drawn = |seed: u64| push.varied(&mut ChaCha8Rng::seed_from_u64(seed));
    let json = |a: &experiments::data::repertoire::Action| serde_json::to_string(a).unwrap();
    let again = drawn(7);
    assert_ne!(
        json(&again),
        json(&push),
        "a repeat's parameters are drawn anew"
    );
    assert_ne!(json(&again), json(&drawn(8)), "and differ with the seed");
    assert_eq!(
        json(&again),
        json(&drawn(7)),
        "the same seed draws the same"
    );

    // Pushing twice as the repertoire says, and once more with the drawn parameters: the
    // second push sends the target somewhere else.
    let target_after = |actions: &[&experiments::data::repertoire::Action]| {
        let mut session = experiments::data::collect::Session::new(&spec, 2).unwrap();
        let mut last = None;
        for (step, a) in actions.iter().enumerate() {
            last = Some(session.act(a, step, true).unwrap());
        }
        let acted = last.unwrap();
        let pose = acted.frames[0].info.objects[0].1;
        (
            session,
            Vector3::new(pose[0], pose[1], pose[2]),
            acted.outcome,
        )
    };
    let (_, nominal, _) = target_after(&[&push, &push]);
    let (varied_session, varied, outcome) = target_after(&[&push, &again]);
    println!(
        "second push as listed ends at {nominal:?}, drawn anew at {varied:?} ({}); {}",
        json(&again),
        outcome.detail
    );
    assert!(
        (nominal - varied).norm() > 0.01,
        "the repeat moved the target to within {:.1} mm of where the listed push does",
        (nominal - varied).norm() * 1e3
    );
    // A replay (no capture) of the recorded parameters reaches the same physical state.
    let mut replay = experiments::data::collect::Session::new(&spec, 2).unwrap();
    for (step, recorded) in [json(&push), json(&again)].iter().enumerate() {
        let action: experiments::data::repertoire::Action = serde_json::from_str(recorded).unwrap();
        replay.act(&action, step, false).unwrap();
    }
    assert_eq!(
        replay.state_hash().unwrap(),
        varied_session.state_hash().unwrap()
    );
}

#[test]
fn an_arm_action_on_a_target_off_the_table_fails_at_once() {
    let mut spec = arm_scene();
    spec.object[0].position = [0.3, 0.45]; // beyond the table's edge: it falls to the floor
    let names: Vec<String> = ["push"].map(String::from).to_vec();
    let episode = run_episode(&spec, &Repertoire::builtin(), &names, 1, None, |_| {}).unwrap();
    let push = &episode.outcomes[0];
    println!("push: {}", push.detail);
    assert!(!push.succeeded);
    assert!(push.detail.contains("off the table"), "{}", push.detail);
}

/// One `take_observe` in `spec` (seed 1), which must succeed.
fn take_observe(spec: &SceneSpec) -> Episode {
    let names: Vec<String> = ["take_observe"].map(String::from).to_vec();
    let episode = run_episode(spec, &Repertoire::builtin(), &names, 1, None, |_| {}).unwrap();
    let outcome = &episode.outcomes[0];
    println!("take_observe: {}", outcome.detail);
    assert!(outcome.succeeded, "{}", outcome.detail);
    episode
}

/// The views an episode's `take_observe` captured while holding the target up.
fn views_of(episode: &Episode) -> Vec<&Frame> {
    episode
        .frames
        .iter()
        .filter(|f| f.info.name.contains("_view"))
        .collect()
}

#[test]
fn take_observe_brings_the_mug_before_the_eyes_turns_it_and_puts_it_back() {
    // Lyubova's TakeObserve: grasp, up in front of the eyes, four views 45 degrees apart
    // (8 cm apart, so that each shows where it is now), back down where it was.
    let spec = arm_scene();
    let episode = take_observe(&spec);
    let outcome = &episode.outcomes[0];
    assert!(outcome.grasp.is_some());
    assert!(outcome.target_moved < 0.03, "put back where it was");
    let views = views_of(&episode);
    // Four views in both eyes, then both eyes after it is put back; a before frame for each
    // view after the first (the one before it), and for the action.
    assert_eq!(views.len(), 8);
    assert_eq!(episode.frames.len(), 10);
    assert_eq!(episode.before.len(), 8);
    let last = &episode.frames[8];
    for view in &views {
        println!(
            "{}: {} target pixels",
            view.info.name, view.info.target_pixels
        );
    }
    // Held before the eyes, the mug fills more of the view than on the table (the hand hides
    // some of it in some views).
    let mean = views.iter().map(|v| v.info.target_pixels).sum::<usize>() as f64 / 8.0;
    assert!(
        mean > 1.3 * last.info.target_pixels as f64,
        "{mean:.0} target pixels a view, {} on the table",
        last.info.target_pixels
    );
    // The views after the first are labelled by motion (the hand removed), near the oracle.
    let frames: Vec<_> = episode.frames.iter().chain(&episode.before).collect();
    let split = LabelSource::Motion
        .split(&spec, &spec.target, None, &frames)
        .unwrap();
    let labelled: Vec<_> = split
        .images
        .iter()
        .filter(|i| i.name.contains("_view"))
        .collect();
    assert_eq!(labelled.len(), 6, "views 1-3 in both eyes");
    for image in labelled {
        let frame = views.iter().find(|f| f.info.name == image.name).unwrap();
        let oracle =
            experiments::data::collect::mask_of(&frame.labels, episode.target_label).unwrap();
        let mcc = cgp::Sample::new(&frame.image, &oracle)
            .unwrap()
            .confusion_of_mask(&image.mask)
            .mcc();
        println!("{}: motion label MCC {mcc:.3}", image.name);
        assert!(mcc > 0.6, "{}: motion label MCC {mcc:.3}", image.name);
    }
}

/// `push` with its waypoints stretched `along` times along the push (a motion from farther and
/// farther behind the target).
fn stretched(
    push: &experiments::data::repertoire::Action,
    along: f64,
) -> experiments::data::repertoire::Action {
    let mut a = push.clone();
    if let experiments::data::repertoire::ActionKind::Arm(arm) = &mut a.kind {
        for w in &mut arm.waypoint {
            w.position[0] *= along;
        }
    }
    a
}

#[test]
fn the_robot_foresees_what_it_cannot_reach_moving_nothing_and_brings_a_strayed_target_back() {
    let spec = arm_scene();
    let push = Repertoire::builtin()
        .select(&["push".to_string()], "the built-in repertoire")
        .unwrap()
        .remove(0);
    let far = stretched(&push, 12.0);
    let mut session = experiments::data::collect::Session::new(&spec, 1).unwrap();
    let hash = session.state_hash().unwrap();
    // What it foresees can work, works; what it foresees cannot, fails when tried; and
    // foreseeing moves nothing.
    assert_eq!(session.foresee(&push).unwrap(), None);
    let why = session
        .foresee(&far)
        .unwrap()
        .expect("a push from 60 cm behind");
    println!("the stretched push, foreseen: {why}");
    assert!(why.contains("beyond the arm's reach"), "{why}");
    assert_eq!(
        session.state_hash().unwrap(),
        hash,
        "foreseeing moved the scene"
    );
    // Near where it began, the target is not brought back.
    assert!(session.bring_back(&push).unwrap().is_none());
    let mut tried = experiments::data::collect::Session::new(&spec, 1).unwrap();
    let failed = tried.act(&far, 0, false).unwrap().outcome;
    println!("the stretched push, tried: {}", failed.detail);
    assert!(!failed.succeeded, "{}", failed.detail);
    let pushed = session.act(&push, 0, false).unwrap().outcome;
    assert!(pushed.succeeded, "{}", pushed.detail);
    // Pushed about 10 cm towards the robot, it is brought back towards its place.
    let home = spec.object[0].position;
    let off = |s: &experiments::data::collect::Session| {
        let at = s.target_position().unwrap();
        (at.x - home[0]).hypot(at.y - home[1])
    };
    let strayed = off(&session);
    let back = session
        .bring_back(&push)
        .unwrap()
        .expect("a target 10 cm from its place");
    assert_eq!(back.name, experiments::data::repertoire::BRING_BACK);
    let moved = session.act(&back, 1, false).unwrap().outcome;
    let after = off(&session);
    println!(
        "strayed {:.1} cm from its place; brought back: {} ({:.1} cm off after)",
        strayed * 100.0,
        moved.detail,
        after * 100.0
    );
    assert!(
        strayed > experiments::data::repertoire::NEAR_HOME,
        "{strayed}"
    );
    assert!(moved.succeeded, "{}", moved.detail);
    assert!(after < strayed / 2.0, "{after} after, {strayed} before");
}

#[test]
fn the_robot_foresees_a_push_that_would_pass_over_the_target_and_a_grasp_too_wide_for_its_hand() {
    let actions = Repertoire::builtin()
        .select(
            &["push", "lift_and_drop"].map(String::from),
            "the built-in repertoire",
        )
        .unwrap();
    let foreseen = |size: Vec<f64>| {
        let mut spec = arm_scene();
        spec.object[0].shape = experiments::sim::scene::Shape::Box;
        spec.object[0].size = size;
        let session = experiments::data::collect::Session::new(&spec, 1).unwrap();
        actions
            .iter()
            .map(|a| session.foresee(a).unwrap())
            .collect::<Vec<_>>()
    };
    // A 6 cm cube: the push meets it, the fingers close on it.
    assert_eq!(foreseen(vec![0.03, 0.03, 0.03]), [None, None]);
    // A tile 1.6 cm high: the push's lowest point (3 cm) passes over it.
    let tile = foreseen(vec![0.03, 0.03, 0.008]);
    println!("a tile: {tile:?}");
    assert!(tile[0].as_deref().unwrap().contains("too low"), "{tile:?}");
    // A 12 cm square block: wider than the fingers open (8 cm).
    let wide = foreseen(vec![0.06, 0.06, 0.03]);
    println!("a wide block: {wide:?}");
    assert_eq!(wide[0], None);
    assert!(
        wide[1].as_deref().unwrap().contains("wider than"),
        "{wide:?}"
    );
}

#[test]
fn take_observe_holds_the_target_up_towards_wherever_the_eyes_are() {
    // The head moved 20 cm to the right of where the repertoire's fixed point used to be,
    // (0, -0.55): the four views are taken with the target carried towards the eyes.
    let mut spec = arm_scene();
    spec.view.position = [0.2, -0.52, 0.5];
    let episode = take_observe(&spec);
    let before = episode
        .before
        .iter()
        .find(|f| !f.info.name.contains("_view"))
        .expect("the action's before frame");
    let start = before.info.object_position(&spec.target).unwrap();
    let eyes = before.info.camera_position;
    let views = views_of(&episode);
    assert_eq!(views.len(), 8);
    // The views' mean place (their ±4 cm steps across cancel).
    let (mut x, mut y) = (0.0, 0.0);
    for v in &views {
        let p = v.info.object_position(&spec.target).unwrap();
        (x, y) = (x + p.x / 8.0, y + p.y / 8.0);
    }
    let angle = |to: [f64; 2]| {
        let (a, b) = (
            (x - start.x, y - start.y),
            (to[0] - start.x, to[1] - start.y),
        );
        ((a.0 * b.0 + a.1 * b.1) / (a.0.hypot(a.1) * b.0.hypot(b.1)))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    };
    let (to_eyes, to_old) = (angle([eyes[0], eyes[1]]), angle([0.0, -0.55]));
    println!(
        "held {:.2} m from the start, {to_eyes:.1} degrees off the eyes' direction, \
         {to_old:.1} off (0, -0.55)'s",
        (x - start.x).hypot(y - start.y)
    );
    assert!(
        (x - start.x).hypot(y - start.y) > 0.15,
        "carried up and towards the eyes"
    );
    assert!(
        to_eyes < 6.0 && to_old > 12.0,
        "{to_eyes:.1} / {to_old:.1} degrees"
    );
}
