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
use crate::perception::view::Eye;
use crate::sim::{SceneSpec, SimError, Simulator};
use serde::{Deserialize, Serialize};

/// Where an arm action acts towards from the target: its frame's `x` axis points there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Toward {
    /// A point on the table, (x, y) in metres: `[x, y]` in the repertoire file.
    Point([f64; 2]),
    /// Where the eyes are when the action starts (the point on the table under the midpoint
    /// of the two cameras): what the hand holds up goes before them, wherever the scene puts
    /// the head and however it leans. `"eyes"` in the repertoire file.
    Eyes,
}

impl Toward {
    /// The point on the table it names now.
    pub(crate) fn at(self, sim: &Simulator) -> Result<[f64; 2], SimError> {
        match self {
            Toward::Point(p) => Ok(p),
            Toward::Eyes => {
                let [left, right] = Eye::BOTH.map(|e| sim.camera_pose(e.camera()));
                let (left, right) = (left?.0, right?.0);
                Ok([(left[0] + right[0]) / 2.0, (left[1] + right[1]) / 2.0])
            }
        }
    }
}

impl Serialize for Toward {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Toward::Point(p) => p.serialize(s),
            Toward::Eyes => s.serialize_str(EYES),
        }
    }
}

/// How the repertoire file names the eyes as a `toward`.
const EYES: &str = "eyes";

impl<'de> Deserialize<'de> for Toward {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Toward, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Toward;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a point [x, y] on the table (metres), or \"{EYES}\"")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Toward, E> {
                if v == EYES {
                    Ok(Toward::Eyes)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Toward, A::Error> {
                let mut point = [0.0; 2];
                for (i, v) in point.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                    return Err(serde::de::Error::invalid_length(3, &self));
                }
                Ok(Toward::Point(point))
            }
        }
        d.deserialize_any(Visitor)
    }
}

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
    /// Where the action acts towards from the target: a point on the table, or the eyes.
    pub toward: Toward,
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
