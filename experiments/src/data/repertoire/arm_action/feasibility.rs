//! Foreseeing whether an arm action can work from the scene as it is, before performing it, and
//! the move that brings the target back to where it began.
//!
//! The robot knows its own kinematics (the arm's inverse kinematics runs on the model alone, on
//! a scratch state: nothing moves), where the target stands (as its arm actions do), and the
//! table's edges. A strategy that chooses among the actions it foresees can work does not spend a
//! step on a lift whose waypoints the arm cannot reach, and when none can, [`bring_back`] pushes
//! the target back towards its starting place, where the repertoire was made to work.

use super::{Arm, Toward, Waypoint};
use crate::data::repertoire::{target_position, Action, ActionKind};
use crate::sim::grasping;
use crate::sim::{arm, SceneSpec, SimError, Simulator};
use nalgebra::{Rotation3, Vector3};

/// The widest a target's top may be across the fingers' closing axis, as the eyes see it, for
/// the robot to foresee that it can grasp it (metres): the Panda's fingers open 8 cm, and a
/// target about that wide is met by both fingertips on its top, which the reactive grasp
/// corrects for until it gives up.
const WIDEST: f64 = 0.075;

/// How far above the lowest point of a motion that does not grasp the target's top must reach
/// for the hand to meet it, metres.
const CLEARANCE: f64 = 0.01;

/// How far (metres) the solved gripper may end from a waypoint for the robot to foresee that it
/// reaches it. Tighter than the 3 cm at which a performed action counts as failed: the servos
/// and contacts add to the solver's error.
const REACH: f64 = 0.02;

/// An arm action's frame around the target: `x` along the motion (from the target towards the
/// action's `toward`, turned by its `heading`), `y` across it, z up.
pub(crate) struct ActionFrame {
    /// The point the waypoints are measured from (on the table, under the target's centre).
    pub base: Vector3<f64>,
    pub x: Vector3<f64>,
    pub y: Vector3<f64>,
    /// The target's horizontal half size (waypoints' `radius` is in these units).
    pub radius: f64,
    /// The height of the target's centre above the table (waypoints' `height` is in these units).
    pub centre_height: f64,
}

impl ActionFrame {
    /// The frame of an action towards `toward`, turned by `heading` degrees, on a target whose
    /// centre is at `at` and whose half width is `radius`; `None` when the target already
    /// stands at `toward` (there is no direction to act in).
    pub(crate) fn new(
        at: Vector3<f64>,
        toward: [f64; 2],
        heading: f64,
        radius: f64,
    ) -> Option<ActionFrame> {
        let direction = Vector3::new(toward[0] - at.x, toward[1] - at.y, 0.0);
        if direction.norm() < 1e-6 {
            return None;
        }
        let x = Rotation3::from_axis_angle(&Vector3::z_axis(), heading.to_radians())
            * direction.normalize();
        Some(ActionFrame {
            base: Vector3::new(at.x, at.y, 0.0),
            x,
            y: Vector3::z().cross(&x),
            radius,
            centre_height: at.z,
        })
    }

    /// Where waypoint `w` puts the gripper; `grip_height` is the grip's height when the target
    /// was grasped, which a `grasp_height` waypoint is measured from.
    pub(crate) fn goal(&self, w: &Waypoint, grip_height: Option<f64>) -> Vector3<f64> {
        let along = w.position[0] + w.radius * self.radius;
        let rise = match (w.grasp_height, grip_height) {
            (true, Some(z)) => z + w.position[2],
            _ => w.position[2] + w.height * self.centre_height,
        };
        self.base + self.x * along + self.y * w.position[1] + Vector3::z() * rise
    }
}

/// Why the target at `at` cannot be acted on: it is off the table (on the floor, out of reach).
pub(crate) fn off_table(spec: &SceneSpec, at: &Vector3<f64>) -> Option<String> {
    let table = &spec.table;
    (at.z < -0.02 || at.x.abs() > table.size[0] || at.y.abs() > table.size[1]).then(|| {
        format!(
            "the target is off the table, at ({:.2}, {:.2}, {:.2}) m",
            at.x, at.y, at.z
        )
    })
}

/// What an action that grasps says when the eyes see too little of the target.
pub(crate) const SEEN_TOO_LITTLE: &str = "the eyes see too little of the target to grasp it";

/// What a target standing at the point it would be pushed towards says.
pub(crate) const AT_TOWARD: &str =
    "the target already stands at the point it would be pushed towards";

/// Why `arm` cannot work from the scene as it is, if the robot can tell before trying (`None`
/// when it foresees nothing against it): the scene has no arm, the
/// target is off the table or already where the action would push it, a push or poke would
/// pass over its top as the eyes see it, an action that grasps sees too little of it or sees
/// its top wider than the fingers open, or one of its waypoints
/// lies beyond the arm's reach, solved in turn from the arm's home as the motion would go.
/// Moves nothing (the eyes' depth renders and the solver's scratch state touch no physics).
pub(super) fn foresee(
    arm: &Arm,
    sim: &Simulator,
    spec: &SceneSpec,
) -> Result<Option<String>, SimError> {
    let Arm {
        toward,
        heading,
        waypoint,
        ..
    } = arm;
    if spec.robot.is_none() {
        return Ok(Some(format!("scene `{}` has no arm", spec.name)));
    }
    let at = target_position(sim, spec)?;
    if let Some(why) = off_table(spec, &at) {
        return Ok(Some(why));
    }
    let toward = toward.at(sim)?;
    let Some(frame) = ActionFrame::new(at, toward, *heading, spec.half_width(&spec.target)) else {
        return Ok(Some(AT_TOWARD.into()));
    };
    let plan = grasping::look(sim, spec.target_label())?;
    if waypoint.iter().any(|w| w.grasp == Some(true)) {
        match plan {
            None => return Ok(Some(SEEN_TOO_LITTLE.into())),
            Some(plan) if 2.0 * plan.half_extents[1] > WIDEST => {
                return Ok(Some(format!(
                    "the target's top is {:.1} cm across the fingers, wider than they can \
                     close on ({:.1} cm)",
                    200.0 * plan.half_extents[1],
                    100.0 * WIDEST
                )))
            }
            Some(_) => {}
        }
    } else if let Some(plan) = plan {
        // A push or a poke meets the target with the closed hand at its lowest waypoint; a
        // target whose top the eyes see below that (a box pushed over onto its back) is passed
        // over.
        let lowest = waypoint
            .iter()
            .map(|w| frame.goal(w, None).z)
            .fold(f64::INFINITY, f64::min);
        if plan.top < lowest + CLEARANCE {
            return Ok(Some(format!(
                "the target's top is {:.1} cm above the table, too low for the hand's lowest \
                 point ({:.1} cm) to meet it",
                100.0 * plan.top,
                100.0 * lowest
            )));
        }
    }
    let mut control = arm::ArmControl::new(sim)?;
    let mut q = control.home();
    // Where the grip will close is known only once the grasp has felt its way down; before it,
    // the lowest point it may go to (its waypoint's) stands in for it.
    let mut grip_height = None;
    for (k, w) in waypoint.iter().enumerate() {
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), w.turn.to_radians());
        control.set_across(Some(turn * frame.y));
        let goal = frame.goal(w, grip_height);
        if w.grasp == Some(true) {
            grip_height = Some(goal.z);
        }
        let (solved, error) = control.solve(sim, &goal, q, 200)?;
        if error > REACH {
            return Ok(Some(format!(
                "waypoint {} of {} lies beyond the arm's reach (off by {:.0} mm)",
                k + 1,
                waypoint.len(),
                error * 1e3
            )));
        }
        q = solved;
    }
    Ok(None)
}

/// The name of the move that brings the target back.
pub const BRING_BACK: &str = "bring_back";

/// How near (metres) the place it began the target must be for the robot not to bring it back
/// (a push carries it about 10 cm).
pub const NEAR_HOME: f64 = 0.05;

/// The move that brings the target back towards where the scene placed it (its `position`,
/// before any seed's jitter), if it has strayed more than [`NEAR_HOME`] from there and the robot
/// foresees the move can work: `push` (an arm action of the repertoire) aimed at that place,
/// named [`BRING_BACK`]. Moves nothing.
pub fn bring_back(
    sim: &Simulator,
    spec: &SceneSpec,
    push: &Action,
) -> Result<Option<Action>, SimError> {
    let Some(home) = spec.object.iter().find(|o| o.name == spec.target) else {
        return Ok(None);
    };
    let home = home.position;
    let ActionKind::Arm(push) = &push.kind else {
        return Ok(None);
    };
    let at = target_position(sim, spec)?;
    if (at.x - home[0]).hypot(at.y - home[1]) < NEAR_HOME {
        return Ok(None);
    }
    let back = Arm {
        toward: Toward::Point(home),
        heading: 0.0,
        ..push.clone()
    };
    // (`foresee` also says no in a scene without an arm.)
    Ok(foresee(&back, sim, spec)?.is_none().then(|| Action {
        name: BRING_BACK.into(),
        kind: ActionKind::Arm(back),
    }))
}
