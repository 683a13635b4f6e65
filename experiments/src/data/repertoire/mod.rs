//! The action repertoire: the kinds of action the robot can perform, each in its own module
//! (its parameters as the repertoire file gives them, how a repeat varies them, what it
//! foresees against itself, and its motion in the simulator), and the repertoire of named
//! actions read from a TOML file (`experiments/actions.toml` by default).
//!
//! Adding a kind is one module that implements [`Kind`] and one line in [`kinds!`]'s list:
//! the enum, its serde tag, its name and the dispatch follow from that line, and the spec,
//! strategies, loop, report, CLI and service take it unedited (the results database keeps the
//! kinds' names as a closed set of its own, `db::ActionKind`, as a crate below this one must;
//! a test checks that every kind has its stored name).

mod arm_action;
mod leaning;
mod looking;

pub use arm_action::{bring_back, Arm, Toward, Waypoint, BRING_BACK, NEAR_HOME};
pub use leaning::Lean;
pub use looking::Look;

use crate::sim::grasping::{GraspRecord, GraspSettings};
use crate::sim::{SceneSpec, SimError, Simulator};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// How long the scene settles after an action, in 2 ms physics steps (0.6 s: objects come to
/// rest, the head reaches its lean).
pub(crate) const SETTLE_STEPS: u32 = 300;

/// What a kind of action is: what every module of [`kinds!`] says of itself.
pub(crate) trait Kind: Sized {
    /// Its name, as the repertoire file's `kind` and the results database spell it.
    const NAME: &'static str;

    /// Whether it moves things in the scene (the arm does; looking and leaning move only the
    /// eyes): what needs a scene with an arm, and what motion and discovered labels learn from.
    fn moves_things(&self) -> bool;

    /// The same action with its parameters drawn anew from `rng` (a repeat that is a new push,
    /// a new lean, a new turn). Each kind draws the same numbers in the same order for a seed.
    fn varied(&self, rng: &mut dyn rand::RngCore) -> Self;

    /// What is wrong with its parameters, as the repertoire file gives them.
    fn check(&self) -> Result<(), String> {
        Ok(())
    }

    /// Why it cannot work from the scene as it is, if the robot can tell before trying;
    /// moves nothing.
    fn foresee(&self, _sim: &Simulator, _spec: &SceneSpec) -> Result<Option<String>, SimError> {
        Ok(None)
    }

    /// Performs it as action `name`; `view` is called wherever it captures mid-motion. A
    /// failure is an outcome, not an error.
    fn perform<E: From<SimError>>(
        &self,
        stage: &Stage,
        name: &str,
        view: &mut dyn FnMut() -> Result<(), E>,
    ) -> Result<ActionOutcome, E>;
}

/// Where an action is performed: the simulator, its scene, and how grasps grasp.
pub(crate) struct Stage<'a> {
    pub sim: &'a Simulator,
    pub spec: &'a SceneSpec,
    pub grasping: &'a GraspSettings,
}

/// The kinds of action, each `Variant(module::Type)`: the enum [`ActionKind`] (tagged `kind`
/// in the repertoire file, in the kind's [`Kind::NAME`]) and its dispatch.
macro_rules! kinds {
    ($($(#[$doc:meta])* $variant:ident($kind:ty),)*) => {
        /// One kind of action, with its parameters.
        #[derive(Clone, Debug, Deserialize, Serialize)]
        #[serde(tag = "kind", rename_all = "snake_case")]
        pub enum ActionKind {
            $($(#[$doc])* $variant($kind),)*
        }

        impl ActionKind {
            /// Every kind's name.
            pub const NAMES: &'static [&'static str] = &[$(<$kind as Kind>::NAME,)*];

            /// The kind's name, as the repertoire file and the results database spell it.
            pub fn name(&self) -> &'static str {
                match self {
                    $(ActionKind::$variant(_) => <$kind as Kind>::NAME,)*
                }
            }

            /// Whether the kind moves things in the scene (see [`Kind::moves_things`]).
            pub fn moves_things(&self) -> bool {
                match self {
                    $(ActionKind::$variant(k) => k.moves_things(),)*
                }
            }

            fn varied(&self, rng: &mut dyn rand::RngCore) -> ActionKind {
                match self {
                    $(ActionKind::$variant(k) => ActionKind::$variant(k.varied(rng)),)*
                }
            }

            fn check(&self) -> Result<(), String> {
                match self {
                    $(ActionKind::$variant(k) => k.check(),)*
                }
            }

            fn foresee(&self, sim: &Simulator, spec: &SceneSpec) -> Result<Option<String>, SimError> {
                match self {
                    $(ActionKind::$variant(k) => k.foresee(sim, spec),)*
                }
            }

            fn perform<E: From<SimError>>(
                &self,
                stage: &Stage,
                name: &str,
                view: &mut dyn FnMut() -> Result<(), E>,
            ) -> Result<ActionOutcome, E> {
                match self {
                    $(ActionKind::$variant(k) => k.perform(stage, name, view),)*
                }
            }
        }
    };
}

kinds! {
    /// Looking again: nothing moves.
    Look(looking::Look),
    /// Leaning the head for another viewpoint.
    Lean(leaning::Lean),
    /// The arm through waypoints around the target: a push, a poke, a grasp, a lift.
    Arm(arm_action::Arm),
}

/// One named action of the repertoire.
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct Action {
    pub name: String,
    #[serde(flatten)]
    pub kind: ActionKind,
}

impl Action {
    /// The same action with its parameters drawn anew from `rng` (a repeat that is a new
    /// push, a new lean, a new turn), within its kind's ranges. Looking has no parameters.
    pub fn varied(&self, rng: &mut impl rand::Rng) -> Action {
        Action {
            name: self.name.clone(),
            kind: self.kind.varied(rng),
        }
    }
}

/// What became of one action.
#[derive(Clone, Debug, Serialize)]
pub struct ActionOutcome {
    pub action: String,
    pub succeeded: bool,
    /// Why not, or what it did.
    pub detail: String,
    /// How far the target moved, metres.
    pub target_moved: f64,
    /// The action's grasp, if it made one: its corrections and outcome.
    pub grasp: Option<GraspRecord>,
}

impl ActionOutcome {
    /// The outcome of action `name`, without a grasp.
    pub(crate) fn new(name: &str, succeeded: bool, detail: String, moved: f64) -> ActionOutcome {
        ActionOutcome {
            action: name.into(),
            succeeded,
            detail,
            target_moved: moved,
            grasp: None,
        }
    }
}

/// Performs one action; returns its outcome (a failure is an outcome, not an error). `view` is
/// called at each waypoint that captures, the hand still there.
pub(crate) fn perform<E: From<SimError>>(
    sim: &Simulator,
    spec: &SceneSpec,
    action: &Action,
    grasping: &GraspSettings,
    view: &mut dyn FnMut() -> Result<(), E>,
) -> Result<ActionOutcome, E> {
    let stage = Stage {
        sim,
        spec,
        grasping,
    };
    action.kind.perform(&stage, &action.name, view)
}

/// Why `action` cannot work from the scene as it is, if the robot can tell before trying (`None`
/// when it foresees nothing against it; a look or a lean always can). Moves nothing.
pub fn foresee(
    sim: &Simulator,
    spec: &SceneSpec,
    action: &Action,
) -> Result<Option<String>, SimError> {
    action.kind.foresee(sim, spec)
}

/// Where a body's origin is now (world, metres).
pub(crate) fn position(sim: &Simulator, body: &str) -> Result<Vector3<f64>, SimError> {
    let p = sim.body_pose(body)?;
    Ok(Vector3::new(p[0], p[1], p[2]))
}

/// The target's centre now.
pub(crate) fn target_position(sim: &Simulator, spec: &SceneSpec) -> Result<Vector3<f64>, SimError> {
    position(sim, &format!("object:{}", spec.target))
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
pub const DEFAULT_REPERTOIRE: &str = include_str!("../../../actions.toml");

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
            if let Err(why) = a.kind.check() {
                return Err(RepertoireError::Parse {
                    file: file.into(),
                    message: format!("action `{}`: {why}", a.name),
                });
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn each_kind_is_tagged_in_the_file_by_its_name() {
        let repertoire = Repertoire::builtin();
        let mut seen = std::collections::BTreeSet::new();
        for action in &repertoire.action {
            let json = serde_json::to_value(action).unwrap();
            assert_eq!(json["kind"], action.kind.name(), "{json}");
            assert_eq!(json["name"], action.name.as_str());
            // A recorded action reads back as itself (a replay performs the record).
            let back: Action = serde_json::from_value(json.clone()).unwrap();
            assert_eq!(serde_json::to_value(&back).unwrap(), json);
            seen.insert(action.kind.name());
        }
        let look = serde_json::to_string(&Action {
            name: "static".into(),
            kind: ActionKind::Look(Look {}),
        })
        .unwrap();
        assert_eq!(look, r#"{"name":"static","kind":"look"}"#);
        seen.insert("look");
        assert_eq!(
            seen,
            ActionKind::NAMES.iter().copied().collect(),
            "the shipped repertoire uses every kind"
        );
    }

    #[test]
    fn a_kind_s_parameters_are_checked_by_the_kind() {
        for (text, says) in [
            (
                "[[action]]\nname = \"l\"\nkind = \"look\"\nlean = 1.0\n",
                "unknown field",
            ),
            (
                "[[action]]\nname = \"l\"\nkind = \"lean\"\nleen = 1.0\n",
                "unknown field",
            ),
            ("[[action]]\nname = \"l\"\nkind = \"wave\"\n", "wave"),
            (
                "[[action]]\nname = \"p\"\nkind = \"arm\"\ntoward = \"ears\"\nspeed = 0.1\n\
                 moved_at_least = 0.01\nwaypoint = []\n",
                "a point [x, y] on the table (metres), or \"eyes\"",
            ),
            (
                "[[action]]\nname = \"p\"\nkind = \"arm\"\ntoward = [1.0]\nspeed = 0.1\n\
                 moved_at_least = 0.01\nwaypoint = []\n",
                "invalid length 1",
            ),
            (
                "[[action]]\nname = \"p\"\nkind = \"arm\"\ntoward = [0.0, 0.0]\nspeed = 0.1\n\
                 moved_at_least = 0.01\nwaypoint = []\n",
                "action `p`: an arm action needs a positive `speed`",
            ),
        ] {
            let e = Repertoire::from_toml(text, "mine.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains("mine.toml") && e.contains(says), "{e}");
        }
    }

    #[test]
    fn a_repeat_varies_only_what_its_kind_varies() {
        let repertoire = Repertoire::builtin();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for action in &repertoire.action {
            let varied = action.varied(&mut rng);
            assert_eq!(varied.name, action.name);
            assert_eq!(varied.kind.name(), action.kind.name());
            match (&action.kind, &varied.kind) {
                (ActionKind::Lean(a), ActionKind::Lean(b)) => {
                    assert!(b.lean.abs() < a.lean.abs() && b.lean.abs() >= 0.55 * a.lean.abs())
                }
                (ActionKind::Arm(a), ActionKind::Arm(b)) => {
                    assert_eq!((a.toward, a.speed), (b.toward, b.speed));
                    assert_ne!(a.heading, b.heading);
                    assert_eq!(a.waypoint.len(), b.waypoint.len());
                }
                (ActionKind::Look(_), ActionKind::Look(_)) => {}
                (a, b) => panic!("{} became {}", a.name(), b.name()),
            }
        }
    }
}
