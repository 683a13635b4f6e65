//! The action repertoire, read from a TOML file (`experiments/actions.toml` by default).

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

/// One action as the repertoire defines it.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum ActionKind {
    Look,
    Lean {
        lean: f64,
    },
    Arm {
        toward: [f64; 2],
        /// Degrees the action frame is turned about the vertical from the direction towards
        /// `toward` (a repeat's new push direction).
        #[serde(default)]
        heading: f64,
        speed: f64,
        moved_at_least: f64,
        waypoint: Vec<Waypoint>,
    },
}

impl ActionKind {
    /// The kind's name, as the repertoire file and the results database spell it.
    pub fn name(&self) -> &'static str {
        match self {
            ActionKind::Look => "look",
            ActionKind::Lean { .. } => "lean",
            ActionKind::Arm { .. } => "arm",
        }
    }

    /// Whether the kind moves things in the scene (the arm does; looking and leaning move only
    /// the eyes): what needs a scene with an arm, and what motion and discovered labels learn
    /// from.
    pub fn moves_things(&self) -> bool {
        match self {
            ActionKind::Look | ActionKind::Lean { .. } => false,
            ActionKind::Arm { .. } => true,
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct Action {
    pub name: String,
    #[serde(flatten)]
    pub kind: ActionKind,
}

/// How far a repeat's parameters may stray from the repertoire's: a lean keeps 55–100% of its
/// angle; an arm action turns its frame up to `HEADING` degrees either way, stretches its
/// waypoints along the push by `REACH` (push distance, approach), moves them across by a factor
/// in `SIDE` of either sign (drop point), and scales its hand turn by `TURN` of either sign
/// (rotation angle and direction).
const LEAN: std::ops::Range<f64> = 0.55..1.0;
const HEADING: f64 = 35.0;
const REACH: std::ops::Range<f64> = 0.75..1.3;
const SIDE: std::ops::Range<f64> = 0.5..1.5;
const TURN: std::ops::Range<f64> = 0.6..1.4;

impl Action {
    /// The same action with its parameters drawn anew from `rng` (a repeat that is a new
    /// push, a new lean, a new turn), within the ranges above. Looking has no parameters.
    pub fn varied(&self, rng: &mut impl rand::Rng) -> Action {
        let sign = |either: bool| if either { 1.0 } else { -1.0 };
        let kind = match &self.kind {
            ActionKind::Look => ActionKind::Look,
            ActionKind::Lean { lean } => ActionKind::Lean {
                lean: lean * rng.random_range(LEAN),
            },
            ActionKind::Arm {
                toward,
                heading,
                speed,
                moved_at_least,
                waypoint,
            } => {
                let heading = heading + rng.random_range(-HEADING..HEADING);
                let reach = rng.random_range(REACH);
                let side = sign(rng.random_bool(0.5)) * rng.random_range(SIDE);
                let turn = sign(rng.random_bool(0.5)) * rng.random_range(TURN);
                ActionKind::Arm {
                    toward: *toward,
                    heading,
                    speed: *speed,
                    moved_at_least: *moved_at_least,
                    waypoint: waypoint
                        .iter()
                        .map(|w| Waypoint {
                            position: [w.position[0] * reach, w.position[1] * side, w.position[2]],
                            radius: w.radius,
                            height: w.height,
                            gripper: w.gripper,
                            grasp: w.grasp,
                            turn: w.turn * turn,
                            grasp_height: w.grasp_height,
                            capture: w.capture,
                        })
                        .collect(),
                }
            }
        };
        Action {
            name: self.name.clone(),
            kind,
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Repertoire {
    pub action: Vec<Action>,
}

#[derive(Debug, thiserror::Error)]
pub enum RepertoireError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("action `{name}` is not in {file} (available: {available})")]
    Unknown {
        name: String,
        file: String,
        available: String,
    },
}

/// The repertoire shipped with evovis.
pub const DEFAULT_REPERTOIRE: &str = include_str!("../../actions.toml");

impl Repertoire {
    pub fn from_toml(text: &str, file: &str) -> Result<Repertoire, RepertoireError> {
        let r: Repertoire = toml::from_str(text).map_err(|e| RepertoireError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        for (i, a) in r.action.iter().enumerate() {
            if r.action[..i].iter().any(|b| b.name == a.name) {
                return Err(RepertoireError::Parse {
                    file: file.into(),
                    message: format!("action `{}` is defined twice", a.name),
                });
            }
            if let ActionKind::Arm {
                speed, waypoint, ..
            } = &a.kind
            {
                if !(*speed > 0.0) || waypoint.is_empty() {
                    return Err(RepertoireError::Parse { file: file.into(), message: format!("action `{}`: an arm action needs a positive `speed` and at least one `waypoint`", a.name) });
                }
            }
        }
        Ok(r)
    }

    pub fn builtin() -> Repertoire {
        Repertoire::from_toml(DEFAULT_REPERTOIRE, "actions.toml")
            .expect("the shipped repertoire is valid")
    }

    /// The actions named, in order; an unknown name is an error that lists the known ones.
    pub fn select(&self, names: &[String], file: &str) -> Result<Vec<Action>, RepertoireError> {
        names
            .iter()
            .map(|n| {
                self.action
                    .iter()
                    .find(|a| a.name == *n)
                    .cloned()
                    .ok_or_else(|| RepertoireError::Unknown {
                        name: n.clone(),
                        file: file.into(),
                        available: self
                            .action
                            .iter()
                            .map(|a| a.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                    })
            })
            .collect()
    }
}
