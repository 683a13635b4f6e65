//! The reactive grasp (Schiebener et al.): a plan from the target's seen points, and touch
//! correcting it.

use experiments::sim::arm::ArmControl;
use experiments::sim::grasping::{
    self, Correction, GraspOutcome, GraspPlan, GraspSettings, GraspStep, GraspTarget, Sight,
};
use experiments::sim::{Placement, SceneSpec, Simulator};
use nalgebra::{Point3, Rotation3, Vector3};

#[test]
fn a_plan_closes_across_the_points_shorter_side_and_stands_at_their_centre() {
    // The top face of a 10 × 3 cm box, 12 cm high, turned 30 degrees, at (0.1, -0.05).
    let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
    let mut points = Vec::new();
    for i in 0..=20 {
        for j in 0..=6 {
            let local = Vector3::new(-0.05 + 0.005 * i as f64, -0.015 + 0.005 * j as f64, 0.0);
            let p = turn * local + Vector3::new(0.1, -0.05, 0.12);
            points.push(Point3::from(p));
        }
    }
    let plan = GraspPlan::from_points(&points).expect("enough points");
    let minor = turn * Vector3::y();
    assert!(
        plan.across.dot(&minor).abs() > 0.999,
        "across {:?}, the short side {minor:?}",
        plan.across
    );
    assert!((plan.centre - Vector3::new(0.1, -0.05, 0.0)).norm() < 1e-9);
    assert!((plan.top - 0.12).abs() < 1e-9);
    assert!((plan.half_extents[0] - 0.05).abs() < 1e-9);
    assert!((plan.half_extents[1] - 0.015).abs() < 1e-9);
    assert!(
        GraspPlan::from_points(&points[..10]).is_none(),
        "too few points"
    );
}

#[test]
fn a_first_touch_on_a_fingertip_is_corrected_and_the_grasp_then_holds() {
    // The arm scene's box (7 cm wide, the open fingers 8 cm apart), with the plan moved 3 cm
    // along the fingers' axis: one finger comes down on the box's top.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/three_objects_with_arm.toml"
    );
    let mut spec = SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    spec.target = "box".into();
    let sim = Simulator::of_scene(&spec, 1, Placement::Training).unwrap();
    sim.step(300).unwrap();
    let plan = grasping::look(&sim, spec.target_label())
        .unwrap()
        .expect("the eyes see the box");
    let start = sim.body_pose("object:box").unwrap();
    println!(
        "plan: centre ({:.3}, {:.3}), top {:.3}, half extents {:?}, {} points; the box at ({:.3}, {:.3})",
        plan.centre.x, plan.centre.y, plan.top, plan.half_extents, plan.points, start[0], start[1]
    );
    let off = plan.shifted(plan.across * 0.03);
    let mut control = ArmControl::new(&sim).unwrap();
    let settings = GraspSettings::default();
    let mut steps = Vec::new();
    let mut watch = |_: &Simulator, step: GraspStep| {
        steps.push(step);
        Ok(())
    };
    let mut target = GraspTarget {
        body: "object:box",
        sight: Sight::new(spec.target_label(), &settings),
        watch: Some(&mut watch),
    };
    let record =
        grasping::grasp(&sim, &mut control, &mut target, off, 0.018, 0.15, &settings).unwrap();
    println!("{record:?}\n{steps:?}");
    assert!(
        matches!(
            steps.as_slice(),
            [
                GraspStep::Above,
                GraspStep::Fingertip(_),
                ..,
                GraspStep::Closed,
                GraspStep::Held
            ]
        ),
        "the steps: {steps:?}"
    );
    assert!(
        matches!(
            record.corrections.first(),
            Some(Correction::Fingertip { .. })
        ),
        "the first touch is a fingertip's: {:?}",
        record.corrections
    );
    assert_eq!(record.outcome, GraspOutcome::Held, "{}", record.detail);
    assert!(record.closed_on.is_some());
    assert!(
        record.corrections.len() <= 4,
        "{} corrections",
        record.corrections.len()
    );
    // Held: lifting the hand 10 cm lifts the box with it.
    let (grip, _) = sim.grip_pose().unwrap();
    control
        .move_to(&sim, Vector3::from(grip) + Vector3::z() * 0.1, 0.15)
        .unwrap();
    let lifted = sim.body_pose("object:box").unwrap();
    let rise = lifted[2] - start[2];
    assert!(rise > 0.1, "the box rose {:.1} cm", rise * 100.0);
}
