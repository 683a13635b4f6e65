//! An arm action: the hand through waypoints in a frame around the target (a push, a poke, a
//! grasp, a lift, a turn of what it holds), with the reactive grasp where a waypoint grasps.
//!
//! - [`motion`]: the action performed in the simulator;
//! - [`feasibility`]: whether it can work from the scene as it is, foreseen from the arm's
//!   kinematics and the table before acting, and the move that brings the target back.

mod feasibility;
mod motion;

pub use feasibility::{bring_back, BRING_BACK, NEAR_HOME};

use super::{ActionOutcome, Kind, Stage};
use crate::sim::{SceneSpec, SimError, Simulator};
use serde::{Deserialize, Serialize};

/// A gripper waypoint in the target's action frame (see `actions.toml`).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub position: [f64; 3],
    #[serde(default)]
    pub radius: f64,
    /// Times the height of the target's centre above the table when the action starts, added
    /// to `position` on z (2 is its top, so that a grasp just below the top, where the fingers
    /// reach, works for a cube, a tall box or a box lying down).
    #[serde(default)]
    pub height: f64,
    #[serde(default)]
    pub gripper: f64,
    /// At this waypoint: `true` closes the fingers on the target and makes the grasp firm once
    /// both touch it; `false` lets go.
    pub grasp: Option<bool>,
    /// Turn of the hand about the vertical, degrees, from its start (rotating a held object).
    #[serde(default)]
    pub turn: f64,
    /// `position` on z is measured from the grip's height when the target was grasped, not
    /// from the table (putting it back down where it was held, whatever the grasp's depth).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub grasp_height: bool,
    /// Both eyes capture here, the hand still: a view of what it holds (Lyubova's
    /// TakeObserve). Each such view after the first has the one before it as its before frame,
    /// for motion labels.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub capture: bool,
}

/// An arm action's parameters, as the repertoire gives them.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Arm {
    /// The point (x, y on the table, metres) the action acts towards from the target.
    pub toward: [f64; 2],
    /// Degrees the action frame is turned about the vertical from the direction towards
    /// `toward` (a repeat's new push direction).
    #[serde(default)]
    pub heading: f64,
    pub speed: f64,
    /// How far (metres) the target must move for the action to count as done.
    pub moved_at_least: f64,
    pub waypoint: Vec<Waypoint>,
}

/// How far a repeat's parameters may stray from the repertoire's: it turns its frame up to
/// `HEADING` degrees either way, stretches its waypoints along the push by `REACH` (push
/// distance, approach), moves them across by a factor in `SIDE` of either sign (drop point),
/// and scales its hand turn by `TURN` of either sign (rotation angle and direction).
const HEADING: f64 = 35.0;
const REACH: std::ops::Range<f64> = 0.75..1.3;
const SIDE: std::ops::Range<f64> = 0.5..1.5;
const TURN: std::ops::Range<f64> = 0.6..1.4;

impl Kind for Arm {
    const NAME: &'static str = "arm";

    fn moves_things(&self) -> bool {
        true
    }

    fn varied(&self, rng: &mut dyn rand::RngCore) -> Arm {
        use rand::Rng;
        let sign = |either: bool| if either { 1.0 } else { -1.0 };
        let heading = self.heading + rng.random_range(-HEADING..HEADING);
        let reach = rng.random_range(REACH);
        let side = sign(rng.random_bool(0.5)) * rng.random_range(SIDE);
        let turn = sign(rng.random_bool(0.5)) * rng.random_range(TURN);
        Arm {
            toward: self.toward,
            heading,
            speed: self.speed,
            moved_at_least: self.moved_at_least,
            waypoint: self
                .waypoint
                .iter()
                .map(|w| Waypoint {
                    position: [w.position[0] * reach, w.position[1] * side, w.position[2]],
                    turn: w.turn * turn,
                    ..w.clone()
                })
                .collect(),
        }
    }

    fn check(&self) -> Result<(), String> {
        if !(self.speed > 0.0) || self.waypoint.is_empty() {
            return Err(
                "an arm action needs a positive `speed` and at least one `waypoint`".into(),
            );
        }
        Ok(())
    }

    fn foresee(&self, sim: &Simulator, spec: &SceneSpec) -> Result<Option<String>, SimError> {
        feasibility::foresee(self, sim, spec)
    }

    fn perform<E: From<SimError>>(
        &self,
        stage: &Stage,
        name: &str,
        view: &mut dyn FnMut() -> Result<(), E>,
    ) -> Result<ActionOutcome, E> {
        // (`Session::act` has refused an arm action in a scene without an arm.)
        motion::perform(self, stage, name, view)
    }
}
