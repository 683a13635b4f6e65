//! The robot watching itself act: the simulator's film (called on time, the physics
//! untouched), and a push filmed for the self-model, whose own body at the capture is the
//! arm's and whose `self_motion` labels find the pushed mug as the simulator-masked motion
//! labels do.

use experiments::data::collect::{mask_of, run_episode};
use experiments::data::labels::LabelSource;
use experiments::data::repertoire::Repertoire;
use experiments::perception::self_identification::SelfSettings;
use experiments::sim::{Placement, SceneSpec, Simulator};
use opencv::core;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

fn preset(name: &str) -> SceneSpec {
    let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    SceneSpec::from_toml(&std::fs::read_to_string(&path).unwrap(), &path).unwrap()
}

#[test]
fn the_film_is_called_every_so_many_timesteps_and_leaves_the_physics_alone() {
    let spec = preset("three_objects");
    let filmed = Simulator::of_scene(&spec, 3, Placement::Training).unwrap();
    let plain = Simulator::of_scene(&spec, 3, Placement::Training).unwrap();
    let calls = Arc::new(AtomicUsize::new(0));
    let counted = Arc::clone(&calls);
    filmed.film(
        20,
        Box::new(move |sim| {
            counted.fetch_add(1, Ordering::SeqCst);
            // Rendering inside the film, as the self-model's does.
            sim.quick_rgb("left_eye")?;
            Ok(())
        }),
    );
    // 7 + 50 + 3 = 60 timesteps, in pieces that do not line up with the film's 20.
    for n in [7, 50, 3] {
        filmed.step(n).unwrap();
    }
    plain.step(60).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), 3);
    assert_eq!(filmed.state_hash().unwrap(), plain.state_hash().unwrap());
    assert!((filmed.time().unwrap() - plain.time().unwrap()).abs() < 1e-12);
}

#[test]
fn a_robot_watching_itself_push_knows_its_arm_and_labels_the_mug_without_it() {
    let spec = preset("three_objects_with_arm");
    let names = vec!["push".to_string()];
    let watch = Some(SelfSettings::default());
    let episode = run_episode(&spec, &Repertoire::builtin(), &names, 1, watch, |_| {}).unwrap();
    // Every capture keeps what the self-model took for the robot's.
    assert!(episode
        .frames
        .iter()
        .chain(&episode.before)
        .all(|f| f.own_body.is_some()));
    // After the push, each eye's own body is mostly the arm's true pixels.
    for frame in &episode.frames {
        let own = frame.own_body.as_ref().unwrap();
        let robot = mask_of(&frame.labels, spec.robot_label()).unwrap();
        let mut both = core::Mat::default();
        core::bitwise_and(own, &robot, &mut both, &core::no_array()).unwrap();
        let (taken, right) = (
            core::count_non_zero(own).unwrap(),
            core::count_non_zero(&both).unwrap(),
        );
        let precision = right as f64 / taken.max(1) as f64;
        println!(
            "{}: {taken} pixels taken for the robot's, precision {precision:.3}",
            frame.info.name
        );
        assert!(taken > 100 && precision > 0.8, "{}", frame.info.name);
    }
    // Self-motion labels (the robot removed as it knows itself) against the oracle, beside
    // motion labels (the robot removed by its label).
    let frames: Vec<_> = episode.frames.iter().chain(&episode.before).collect();
    let score = |source: LabelSource| -> Vec<(String, f64)> {
        source
            .split(&spec, &spec.target, None, &frames)
            .unwrap()
            .images
            .into_iter()
            .map(|i| {
                let f = episode
                    .frames
                    .iter()
                    .find(|f| f.info.name == i.name)
                    .unwrap();
                let oracle = mask_of(&f.labels, episode.target_label).unwrap();
                let sample = cgp::Sample::new(&f.image, &oracle).unwrap();
                (i.name, sample.confusion_of_mask(&i.mask).mcc())
            })
            .collect()
    };
    let (motion, own) = (score(LabelSource::Motion), score(LabelSource::SelfMotion));
    println!("motion {motion:?}\nself_motion {own:?}");
    assert_eq!(own.len(), 2, "both eyes labelled");
    for ((name, m), (_, s)) in motion.iter().zip(&own) {
        assert!(
            *s > 0.8 && *s > m - 0.05,
            "{name}: self_motion {s:.3}, motion {m:.3}"
        );
    }
}
