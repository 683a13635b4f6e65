//! The arm: robosuite's Panda composed into a scene with MjSpec, moved to Cartesian targets by
//! damped-least-squares inverse kinematics on MuJoCo's Jacobians.

use experiments::collect::run_episode;
use experiments::repertoire::Repertoire;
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

#[test]
fn inverse_kinematics_reaches_free_space_targets() {
    let spec = arm_scene();
    let sim = Simulator::new(
        &spec.to_mjcf(1),
        160,
        120,
        &spec.labelled_bodies(),
        spec.robot_home(),
    )
    .unwrap();
    sim.step(300).unwrap();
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
    let sim = Simulator::new(
        &spec.to_mjcf(1),
        160,
        120,
        &spec.labelled_bodies(),
        spec.robot_home(),
    )
    .unwrap();
    sim.step(300).unwrap();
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
    let err = run_episode(&spec, &repertoire, &["nudge".to_string()], 0, |_| {})
        .err()
        .expect("refused");
    assert!(
        err.to_string().contains("nudge") && err.to_string().contains("no [robot]"),
        "{err}"
    );
    let err = run_episode(&spec, &repertoire, &["jump".to_string()], 0, |_| {})
        .err()
        .expect("refused");
    assert!(
        err.to_string().contains("`jump` is not in the repertoire")
            && err.to_string().contains("nudge"),
        "{err}"
    );
}
