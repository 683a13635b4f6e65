//! Self-identification: mutual information on scripted sequences with a known answer, a
//! scripted film of two squares, and a short MuJoCo film in which the arm babbles while the
//! other agent wanders and pushes the box: the robot finds its own body from its joint angles,
//! and does not take the agent for it.

use experiments::papers::babbling::{film_babbling, identify, BabbleSettings, FilmLighting};
use experiments::perception::self_identification::{
    mutual_information, EntityKind, SelfModel, SelfSettings, Vocabulary,
};
use experiments::sim::SceneSpec;
use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;
use std::collections::BTreeMap;

#[test]
fn a_cell_the_configuration_fixes_carries_all_its_entropy() {
    // Four configurations, each always seen with the entity in its own cell.
    let pairs: Vec<(usize, usize)> = (0..40).map(|k| (10 + k % 4, k % 4)).collect();
    let info = mutual_information(&pairs);
    assert!((info.entropy - 2.0).abs() < 1e-9, "{info:?}");
    assert!((info.share() - 1.0).abs() < 1e-9, "{info:?}");
}

#[test]
fn a_cell_independent_of_the_configuration_carries_none() {
    // Every configuration meets every cell equally often.
    let pairs: Vec<(usize, usize)> = (0..64).map(|k| (k % 4, (k / 4) % 4)).collect();
    let info = mutual_information(&pairs);
    assert!((info.entropy - 2.0).abs() < 1e-9, "{info:?}");
    assert!(info.mutual.abs() < 1e-9, "{info:?}");
    // Half coupled: the word fixes one of two bits of the cell.
    let pairs: Vec<(usize, usize)> = (0..64)
        .map(|k| ((k % 2) * 2 + (k / 2) % 2, k % 2))
        .collect();
    let info = mutual_information(&pairs);
    assert!((info.share() - 0.5).abs() < 1e-9, "{info:?}");
    // One cell only: no entropy, no share.
    assert_eq!(mutual_information(&[(3, 0), (3, 1)]).share(), 0.0);
}

#[test]
fn the_vocabulary_grows_only_past_its_distance() {
    let mut v = Vocabulary::default();
    assert_eq!(v.word(&[0.0, 0.0], 0.25), 0);
    assert_eq!(v.word(&[0.1, 0.1], 0.25), 0);
    assert_eq!(v.word(&[0.3, 0.0], 0.25), 1);
    assert_eq!(v.word(&[0.29, 0.01], 0.25), 1);
    assert_eq!(v.words.len(), 2);
}

/// A scripted scene: a grey background at 1 m, one square that goes where the "arm's
/// joint" says (coupled), one that wanders on its own (independent).
#[test]
fn a_square_the_joints_move_is_the_robot_and_one_that_wanders_is_not() {
    use rand::{Rng, SeedableRng};
    let (w, h) = (120, 100);
    let mut model = SelfModel::new(SelfSettings::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut kinds = BTreeMap::new();
    let (mut q, mut goal) = (0.0f64, 1.0f64);
    let mut other = (60i32, 65i32);
    for t in 0..400 {
        // The joint sweeps towards a goal drawn anew on arrival; the wanderer steps at
        // random.
        if (goal - q).abs() < 1e-9 {
            goal = rng.random_range(0..5) as f64 / 4.0;
        }
        q += (goal - q).clamp(-0.04, 0.04);
        let arm = (10 + (80.0 * q) as i32, 10);
        other = (
            (other.0 + rng.random_range(-3..=3)).clamp(5, 100),
            (other.1 + rng.random_range(-3..=3)).clamp(45, 85),
        );
        let mut image =
            Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, core::Scalar::all(100.0)).unwrap();
        let mut depth = vec![1.0f32; (w * h) as usize];
        for ((x, y), colour, d) in [(arm, 220.0, 0.6f32), (other, 30.0, 0.7)] {
            imgproc::rectangle(
                &mut image,
                core::Rect::new(x, y, 12, 12),
                core::Scalar::all(colour),
                -1,
                imgproc::LINE_8,
                0,
            )
            .unwrap();
            for r in y..y + 12 {
                for c in x..x + 12 {
                    depth[(r * w + c) as usize] = d;
                }
            }
        }
        let joints = [q, 0.0];
        for s in model
            .observe(&image, &depth, &joints, t as f64 * 0.04)
            .unwrap()
        {
            let m = imgproc::moments(&s.mask, true).unwrap();
            let below = m.m01 / m.m00 > 45.0;
            kinds.insert(below, s.kind);
        }
    }
    assert_eq!(kinds.get(&false), Some(&EntityKind::Robot), "{kinds:?}");
    assert_eq!(kinds.get(&true), Some(&EntityKind::Agent), "{kinds:?}");
}

/// A box standing on a table that recedes from the eye, its front face at the depth of the
/// table where it stands, shifted 3 pixels between two frames.
fn box_on_a_table(shift: i32) -> (Mat, Vec<f32>) {
    let (w, h) = (160, 120);
    let table = |row: i32| 0.6 + 0.006 * row as f32;
    let (x0, y0, size) = (60 + shift, 50, 20);
    let mut image =
        Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, core::Scalar::all(170.0)).unwrap();
    imgproc::rectangle(
        &mut image,
        core::Rect::new(x0, y0, size, size),
        core::Scalar::new(160.0, 40.0, 60.0, 0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    let mut depth: Vec<f32> = (0..h).flat_map(|r| (0..w).map(move |_| table(r))).collect();
    for r in y0..y0 + size {
        for c in x0..x0 + size {
            depth[(r * w + c) as usize] = table(y0 + size - 1);
        }
    }
    (image, depth)
}

#[test]
fn a_box_on_the_table_moves_as_a_region_of_its_own_only_where_creases_cut_it_from_the_table() {
    let regions = |crease: Option<f64>| {
        let mut model = SelfModel::new(SelfSettings {
            crease,
            ..SelfSettings::default()
        });
        let (before, depth) = box_on_a_table(0);
        assert!(model
            .observe(&before, &depth, &[0.0], 0.0)
            .unwrap()
            .is_empty());
        let (after, depth) = box_on_a_table(3);
        model.observe(&after, &depth, &[0.0], 0.04).unwrap()
    };
    // Without creases the box's face meets the table with no jump in depth: box and table are
    // one surface, too large to be a thing that moves.
    assert!(regions(None).is_empty());
    let seen = regions(Some(0.004));
    assert_eq!(seen.len(), 1, "one moving region, the box");
    let mask = &seen[0].mask;
    let inside =
        core::count_non_zero(&Mat::roi(mask, core::Rect::new(62, 49, 22, 22)).unwrap()).unwrap();
    let all = core::count_non_zero(mask).unwrap();
    assert!(
        all >= 300 && inside == all,
        "{inside} of {all} pixels on the box"
    );
}

#[test]
fn a_small_sample_s_chance_information_is_taken_out() {
    // Twenty frames, each configuration word met once: the cell is "explained" completely by
    // the word, by chance alone.
    let pairs: Vec<(usize, usize)> = (0..20).map(|i| (i % 5, i)).collect();
    let info = mutual_information(&pairs);
    assert!((info.share() - 1.0).abs() < 1e-9, "{info:?}");
    assert!(info.corrected_share() < 0.05, "{info:?}");
    // A thousand frames of a cell the word fixes keep nearly all of it.
    let pairs: Vec<(usize, usize)> = (0..1000).map(|i| (i % 5, i % 5)).collect();
    let info = mutual_information(&pairs);
    assert!(info.corrected_share() > 0.99, "{info:?}");
}

fn scene() -> SceneSpec {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/arm_and_agent.toml");
    SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap()
}

#[test]
fn the_robot_finds_its_arm_by_its_joints_and_not_the_other_agent() {
    let spec = scene();
    // Plain: a third of a lit film's time, and what the README's long films are.
    let settings = BabbleSettings {
        moves: 24,
        lighting: FilmLighting::Plain,
        ..BabbleSettings::default()
    };
    let frames = film_babbling(&spec, &settings, 1).unwrap();
    // The agent is in view and moves: the test would prove nothing otherwise.
    let agent = spec.agent_label().unwrap();
    let agent_seen = frames
        .iter()
        .filter(|f| f.labels.data_bytes().unwrap().contains(&agent))
        .count();
    assert!(
        agent_seen * 2 > frames.len(),
        "agent in {agent_seen} of {} frames",
        frames.len()
    );
    let (scores, _) = identify(&spec, &frames, &SelfSettings::default()).unwrap();
    println!("{scores:#?}");
    // The agent pushes the box, more than once (a push moves it for a few frames).
    let pushed = scores.object_moving_frames.get("box").copied().unwrap_or(0);
    assert!(pushed >= 20, "the box moved in {pushed} frames");
    let after = scores.identified_after.expect("the robot identified");
    assert!(after < 10.0, "identified after {after:.1} s of motion");
    assert!(
        scores.robot_regions > 50 && scores.agent_regions > 20,
        "{scores:?}"
    );
    assert!(
        scores.robot_recognised > 0.7,
        "robot regions taken for the robot: {:.3}",
        scores.robot_recognised
    );
    // Early on, with few frames of it, the agent can look coupled to the arm (the README
    // gives the share of its regions so taken); by the end of the film it is not.
    // At the end of the film, no entity that was mostly the agent is taken for the robot,
    // and the arm's entities are.
    for e in &scores.summaries {
        if e.frames >= 50 && e.truth == "agent" {
            assert_eq!(e.kind, "agent", "{e:?}");
        }
        if e.frames >= 100 && e.truth == "robot" {
            assert_eq!(e.kind, "robot", "{e:?}");
        }
    }
    assert!(scores.precision > 0.8, "precision {:.3}", scores.precision);
    // The same seed films the same.
    let again = film_babbling(&spec, &settings, 1).unwrap();
    assert_eq!(again.len(), frames.len());
    assert_eq!(
        again[again.len() / 2].joints,
        frames[frames.len() / 2].joints
    );
}

#[test]
fn a_scene_without_an_arm_cannot_babble() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/three_objects.toml");
    let spec = SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    let Err(e) = film_babbling(&spec, &BabbleSettings::default(), 1) else {
        panic!("a scene without an arm babbled");
    };
    assert!(e.to_string().contains("no [robot]"), "{e}");
}

#[test]
fn an_agent_off_the_table_is_refused_by_name() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/arm_and_agent.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.replace("start = [0.18, 0.1]", "start = [5.0, 0.1]");
    let Err(e) = SceneSpec::from_toml(&text, "agent.toml") else {
        panic!("an agent off the table was accepted");
    };
    assert!(
        e.to_string()
            .contains("agent.toml: agent: `start` [5.0, 0.1] is off the table"),
        "{e}"
    );
}
