//! An arm action performed in the simulator: the hand through its waypoints in the action's
//! frame, with the reactive grasp where a waypoint grasps. A failure is an outcome, not an
//! error: what the robot did is recorded either way.

use super::feasibility::{self, ActionFrame};
use super::Arm;
use crate::data::repertoire::{position, target_position, ActionOutcome, Stage, SETTLE_STEPS};
use crate::sim::grasping::{
    self, GraspOutcome, GraspPlan, GraspRecord, GraspSettings, GraspTarget, Sight,
};
use crate::sim::{arm, SceneSpec, SimError, Simulator};
use nalgebra::Vector3;

/// An arm action: the hand through its waypoints in the action's frame, with the reactive
/// grasp at a waypoint that grasps; `view` at each waypoint that captures.
pub(super) fn perform<E: From<SimError>>(
    motion: &Arm,
    stage: &Stage,
    name: &str,
    view: &mut dyn FnMut() -> Result<(), E>,
) -> Result<ActionOutcome, E> {
    let (sim, spec, grasp_settings) = (stage.sim, stage.spec, stage.grasping);
    let before = target_position(sim, spec)?;
    let target_body = format!("object:{}", spec.target);
    let mut sight = Sight::new(spec.target_label(), grasp_settings);
    let (frame, plan) = match where_to_act(sim, spec, motion, before, &mut sight)? {
        Ok(planned) => planned,
        Err(why) => return Ok(ActionOutcome::new(name, false, why, 0.0)),
    };
    let mut worst: f64 = 0.0;
    let mut control = arm::ArmControl::new(sim)?;
    // While the target is held: its offset from the gripper when grasped, and the most
    // it has slipped from there since.
    let mut held: Option<Vector3<f64>> = None;
    let mut slip: f64 = 0.0;
    let mut grasp_record: Option<GraspRecord> = None;
    // The target's position in the gripper's frame (slip is a change of it).
    let in_hand = |sim: &Simulator| -> Result<Vector3<f64>, SimError> {
        let (p, r) = sim.grip_pose()?;
        let r = nalgebra::Matrix3::from_row_slice(&r);
        Ok(r.transpose() * (position(sim, &target_body)? - Vector3::from(p)))
    };
    // The hand's thin side leads: its fingers open across the direction of motion, or,
    // in an action that grasps, across the target's narrow side; turned by each
    // waypoint's `turn`.
    let across = plan.as_ref().map_or(frame.y, |p| p.across);
    for w in &motion.waypoint {
        let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), w.turn.to_radians());
        control.set_across(Some(turn * across));
        let goal = frame.goal(w, grasp_record.as_ref().and_then(|r| r.grip_height));
        if let (Some(true), Some(plan)) = (w.grasp, &plan) {
            let record = grasp_at(
                sim,
                (&mut control, &mut sight),
                &target_body,
                plan,
                goal.z,
                (motion.speed, grasp_settings),
            )?;
            if record.outcome == GraspOutcome::Failed {
                let moved = (position(sim, &target_body)? - before).norm();
                return Ok(failed_grasp(name, record, moved));
            }
            held = Some(in_hand(sim)?);
            grasp_record = Some(record);
            continue;
        }
        if held.is_none() {
            sim.set_gripper(w.gripper)?;
        }
        worst = worst.max(control.move_to(sim, goal, motion.speed)?);
        if let Some(offset) = held {
            slip = slip.max((in_hand(sim)? - offset).norm());
        }
        if w.capture {
            view()?;
        }
        match w.grasp {
            Some(true) => {}
            Some(false) => {
                let_go(sim)?;
                sim.step(100)?;
                held = None;
            }
            None => {}
        }
    }
    if held.is_some() {
        let_go(sim)?;
    }
    sim.step(SETTLE_STEPS)?;
    let moved = (position(sim, &target_body)? - before).norm();
    let (succeeded, detail) = verdict(
        worst,
        moved,
        motion.moved_at_least,
        grasp_record.as_ref(),
        slip,
    );
    Ok(ActionOutcome {
        grasp: grasp_record,
        ..ActionOutcome::new(name, succeeded, detail, moved)
    })
}

/// Where an arm action acts: its frame (at the target, or where the eyes see it for an action
/// that grasps) and the grasp's plan; `Err` says why it cannot act (the target off the table,
/// already there, or seen too little to grasp).
fn where_to_act(
    sim: &Simulator,
    spec: &SceneSpec,
    motion: &Arm,
    before: Vector3<f64>,
    sight: &mut Sight,
) -> Result<Result<(ActionFrame, Option<GraspPlan>), String>, SimError> {
    // A target pushed off the table (onto the floor, out of reach) is not reached for:
    // the gripper would crawl towards it at `speed` for as long as the distance takes.
    if let Some(why) = feasibility::off_table(spec, &before) {
        return Ok(Err(why));
    }
    let Some(frame) = ActionFrame::new(
        before,
        motion.toward.at(sim)?,
        motion.heading,
        spec.half_width(&spec.target),
    ) else {
        return Ok(Err(feasibility::AT_TOWARD.into()));
    };
    // An action that grasps works from what the eyes see of the target (its centre and
    // top, and the axis to close across), as the reactive grasp does; the others from
    // where the target is.
    let grasps = motion.waypoint.iter().any(|w| w.grasp == Some(true));
    let plan = if grasps {
        match sight.look(sim)? {
            Some(plan) => Some(plan),
            None => return Ok(Err(feasibility::SEEN_TOO_LITTLE.into())),
        }
    } else {
        None
    };
    let frame = match &plan {
        Some(plan) => ActionFrame {
            base: plan.centre,
            centre_height: plan.top / 2.0,
            ..frame
        },
        None => frame,
    };
    Ok(Ok((frame, plan)))
}

/// Lets the target go: the weld released, no-slip off, the fingers open.
fn let_go(sim: &Simulator) -> Result<(), SimError> {
    sim.release()?;
    sim.set_noslip(0)?;
    sim.set_gripper(0.04)
}

/// The reactive grasp at a waypoint: from above the target to no lower than `lowest`, on the
/// eyes' `sight` (which it carries on).
fn grasp_at(
    sim: &Simulator,
    (control, sight): (&mut arm::ArmControl, &mut Sight),
    target_body: &str,
    plan: &GraspPlan,
    lowest: f64,
    (speed, settings): (f64, &GraspSettings),
) -> Result<GraspRecord, SimError> {
    let mut target = GraspTarget {
        body: target_body,
        sight: sight.clone(),
        watch: None,
    };
    let record = grasping::grasp(
        sim,
        control,
        &mut target,
        plan.clone(),
        lowest,
        speed,
        settings,
    )?;
    *sight = target.sight;
    Ok(record)
}

/// A grasp that failed ends the action, with its record.
fn failed_grasp(name: &str, record: GraspRecord, moved: f64) -> ActionOutcome {
    let detail = format!(
        "the grasp failed after {} corrections: {}",
        record.corrections.len(),
        record.detail
    );
    ActionOutcome {
        grasp: Some(record),
        ..ActionOutcome::new(name, false, detail, moved)
    }
}

/// Whether an arm action worked, and what it did: every waypoint reached (within 3 cm) and the
/// target moved at least `moved_at_least`.
fn verdict(
    worst: f64,
    moved: f64,
    moved_at_least: f64,
    grasp: Option<&GraspRecord>,
    slip: f64,
) -> (bool, String) {
    if worst > 0.03 {
        (
            false,
            format!(
                "the gripper could not reach a waypoint (off by {:.0} mm): out of reach?",
                worst * 1e3
            ),
        )
    } else if moved < moved_at_least {
        (
            false,
            format!(
                "the target moved {:.1} cm, less than {:.1} cm",
                moved * 100.0,
                moved_at_least * 100.0
            ),
        )
    } else {
        let held_note = match grasp {
            Some(record) => format!(
                ", grasped after {} corrections (slipped at most {:.1} mm while held)",
                record.corrections.len(),
                slip * 1e3
            ),
            None => String::new(),
        };
        (
            true,
            format!("the target moved {:.1} cm{held_note}", moved * 100.0),
        )
    }
}
