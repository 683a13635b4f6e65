//! The action repertoire, read from a TOML file (`experiments/actions.toml` by default).

use serde::{Deserialize, Serialize};

/// A gripper waypoint in the target's action frame (see `actions.toml`).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub position: [f64; 3],
    #[serde(default)]
    pub radius: f64,
    #[serde(default)]
    pub gripper: f64,
    /// At this waypoint: `true` closes the fingers on the target and makes the grasp firm once
    /// both touch it; `false` lets go.
    pub grasp: Option<bool>,
    /// Turn of the hand about the vertical, degrees, from its start (rotating a held object).
    #[serde(default)]
    pub turn: f64,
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
}

#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct Action {
    pub name: String,
    #[serde(flatten)]
    pub kind: ActionKind,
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
pub const DEFAULT_REPERTOIRE: &str = include_str!("../actions.toml");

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
