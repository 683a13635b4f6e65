//! The settings of an evolution run, checked before it starts, and how offspring are made.

use crate::genome::{Genome, Shape};
use crate::program::Program;
use serde::{Deserialize, Serialize};

/// Settings of one evolution run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    #[serde(flatten)]
    pub shape: Shape,
    /// Independent (1+λ) lineages evolved side by side.
    pub islands: usize,
    /// Every this many generations the best island's parent replaces the worst island's.
    pub migration_interval: u64,
    /// Offspring per island per generation.
    pub lambda: usize,
    /// How offspring are made from a parent.
    pub mutation: Mutation,
    /// Stop after this many generations in all (a resumed run counts the earlier ones).
    pub generations: u64,
    /// Stop once the parent's fitness reaches this.
    pub target_fitness: f64,
    /// Stop after this much evolution time in all, in seconds (not reproducible: a run stopped
    /// by time records the generation it reached).
    pub time_budget_secs: Option<f64>,
    /// Stop evaluating an offspring once even a perfect score on its remaining images could not
    /// make it as fit as its parent. Exact: the run is the same with it off, only slower.
    #[serde(default = "yes")]
    pub early_rejection: bool,
    /// Stop once no island's parent has become fitter for this many generations in a row;
    /// `None`: never (and absent from the files of such runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patience: Option<u64>,
}

fn yes() -> bool {
    true
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            shape: Shape::default(),
            islands: 4,
            migration_interval: 200,
            lambda: 4,
            mutation: Mutation::Point { rate: 0.05 },
            generations: 2000,
            target_fitness: 1.0,
            time_budget_secs: None,
            early_rejection: true,
            patience: None,
        }
    }
}

/// Settings or data that cannot start a run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SettingsError {
    #[error("no training images")]
    NoSamples,
    #[error("`{field}` is {value}: {why}")]
    Invalid {
        field: &'static str,
        value: String,
        why: &'static str,
    },
    #[error("the starting genome has {found} nodes but the settings say {expected}")]
    ShapeMismatch { expected: usize, found: usize },
    #[error("the starting genome: {0}")]
    Genome(#[from] crate::genome::GeneError),
    #[error("checkpoint format `{0}` version {1} is not one this evolver reads")]
    Checkpoint(String, u32),
}

impl Settings {
    pub fn validate(&self) -> Result<(), SettingsError> {
        let invalid = |field, value: String, why| Err(SettingsError::Invalid { field, value, why });
        if self.shape.nodes == 0 {
            return invalid(
                "nodes",
                self.shape.nodes.to_string(),
                "a genome needs at least one node",
            );
        }
        if self.shape.levels_back == 0 {
            return invalid(
                "levels_back",
                "0".into(),
                "a node must be able to read something before it",
            );
        }
        if self.islands == 0 {
            return invalid("islands", "0".into(), "a run needs at least one island");
        }
        if self.migration_interval == 0 {
            return invalid(
                "migration_interval",
                "0".into(),
                "it must be at least one generation",
            );
        }
        if self.lambda == 0 {
            return invalid(
                "lambda",
                "0".into(),
                "a generation needs at least one offspring",
            );
        }
        if let Mutation::Point { rate } = self.mutation {
            if !(rate > 0.0 && rate <= 1.0) {
                return invalid("mutation_rate", rate.to_string(), "it must lie in (0, 1]");
            }
        }
        if self.target_fitness.is_nan() {
            return invalid("target_fitness", "NaN".into(), "it must be a number");
        }
        if self.patience == Some(0) {
            return invalid("patience", "0".into(), "it must be at least one generation");
        }
        if let Some(t) = self.time_budget_secs {
            if !(t > 0.0) {
                return invalid("time_budget_secs", t.to_string(), "it must be positive");
            }
        }
        Ok(())
    }
}

/// How an offspring is made from its parent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mutation {
    /// Every gene is redrawn with probability `rate`.
    Point { rate: f64 },
    /// Genes are redrawn one at a time until one the output depends on has changed.
    SingleActive,
}

impl Mutation {
    /// An offspring of `parent`, drawn from `rng`.
    pub fn offspring(&self, parent: &Genome, shape: Shape, rng: &mut impl rand::Rng) -> Genome {
        match *self {
            Mutation::Point { rate } => parent.mutated(shape, rate, rng),
            // Single active mutation (Goldman & Punch 2013): every offspring computes something
            // new. The check is on the compiled program, not the genes: two pointer functions,
            // or two connections, can resolve to the same input.
            Mutation::SingleActive => {
                let active = parent.active();
                let program = Program::compile(parent);
                parent.mutated_until(shape, rng, |child, i| {
                    active[i] && Program::compile(child) != program
                })
            }
        }
    }
}
