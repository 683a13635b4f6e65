//! The `[evolution]` table of an experiment spec: how the loop's learner evolves its detectors
//! (generations at the baseline and after each action, the islands and which of them restart,
//! when a retrained detector replaces its parent, when a retraining stops).

use serde::{Deserialize, Serialize};

/// The evolver's settings for the loop.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvolutionSpec {
    /// Generations on the static baseline.
    pub baseline_generations: u64,
    /// Generations of retraining after each action, from the current best genome.
    pub generations_per_action: u64,
    pub nodes: usize,
    /// The functions the detectors' nodes may be: `classic`, or `shape` with the shape-aware
    /// ones (see [`cgp::FunctionSet`]).
    #[serde(skip_serializing_if = "cgp::FunctionSet::is_classic")]
    pub functions: cgp::FunctionSet,
    pub islands: usize,
    pub lambda: usize,
    pub mutation_rate: f64,
    /// Relit copies of each training frame.
    pub augment: usize,
    /// Keep the evolver's checkpoint every this many generations.
    pub checkpoint_every: u64,
    /// UCB's exploration weight, in validation-MCC units.
    pub ucb_exploration: f64,
    /// The adaptive strategies (greedy, ucb, uncertainty) try the actions once in an order drawn
    /// from the seed, instead of the order `actions` lists them in.
    pub random_first_pass: bool,
    /// How much better (MCC on the robot's own held-out frames, see
    /// [`crate::interaction::holdout`]) a retrained detector must score than the one it was
    /// retrained from to replace it; 0 takes every retrained detector that is better there at all.
    pub min_improvement: f64,
    /// Of the islands of a retraining whose training frames changed, this many restart from the
    /// best simple baseline on the frames as they are now instead of going on from the current
    /// detector (never the last island: at least one goes on from it). Islands do not migrate
    /// within such a retraining, so the restarted lineage is not overwritten by the parent's,
    /// and the held-out frames choose among all of them; the islands' detectors are also the
    /// committee whose disagreement `uncertainty` measures. 0: every island goes on from the
    /// detector.
    pub restart_islands: usize,
    /// A retraining after an action stops once no island's detector has fit its frames better
    /// for this many generations in a row, instead of running all `generations_per_action`
    /// (the baseline always runs its `baseline_generations`); none: it never stops early.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patience: Option<u64>,
    /// Reposed copies (turned, scaled, mirrored, shifted: see
    /// [`experiments::data::augment::reposed`]) of each of the robot's held-out frames, judged
    /// with them: a retrained detector then replaces its parent only if it also finds the target
    /// in views whose layout no training frame shares. 0: the held-out frames alone.
    #[serde(skip_serializing_if = "is_zero")]
    pub holdout_variation: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Default for EvolutionSpec {
    fn default() -> Self {
        EvolutionSpec {
            baseline_generations: 300,
            generations_per_action: 150,
            nodes: 30,
            functions: cgp::FunctionSet::Classic,
            islands: 2,
            lambda: 4,
            mutation_rate: 0.05,
            augment: 2,
            checkpoint_every: 25,
            ucb_exploration: 0.05,
            random_first_pass: false,
            min_improvement: 0.01,
            restart_islands: 1,
            patience: None,
            holdout_variation: 0,
        }
    }
}

impl EvolutionSpec {
    /// The evolver's settings for a run of `generations`.
    pub fn settings(&self, generations: u64) -> cgp::Settings {
        cgp::Settings {
            shape: cgp::Shape {
                nodes: self.nodes,
                levels_back: self.nodes,
                functions: self.functions,
            },
            islands: self.islands,
            migration_interval: 100,
            lambda: self.lambda,
            mutation: cgp::Mutation::Point {
                rate: self.mutation_rate,
            },
            generations,
            target_fitness: 1.0,
            time_budget_secs: None,
            early_rejection: true,
            patience: None,
        }
    }

    /// How many islands of a retraining restart ([`EvolutionSpec::restart_islands`], at most
    /// all but one).
    pub fn restarts(&self) -> usize {
        self.restart_islands.min(self.islands.saturating_sub(1))
    }

    /// The evolver's settings for a retraining after an action, of `generations`: without
    /// migration when islands restart, so that each lineage stays its own.
    pub fn retraining_settings(&self, generations: u64) -> cgp::Settings {
        let mut settings = self.settings(generations);
        settings.patience = self.patience;
        if self.restarts() > 0 {
            settings.migration_interval = generations.saturating_add(1);
        }
        settings
    }
}

#[cfg(test)]
mod tests {
    use super::EvolutionSpec;

    #[test]
    fn the_function_set_is_read_from_the_table_and_classic_unless_named() {
        let shape: EvolutionSpec = toml::from_str("functions = \"shape\"").unwrap();
        assert_eq!(shape.settings(10).shape.functions, cgp::FunctionSet::Shape);
        assert_eq!(
            shape.retraining_settings(10).shape.functions,
            cgp::FunctionSet::Shape
        );
        let plain: EvolutionSpec = toml::from_str("nodes = 12").unwrap();
        assert_eq!(
            plain.settings(10).shape.functions,
            cgp::FunctionSet::Classic
        );
        // A classic spec is stored as it always was: the field is absent (and so is a holdout
        // without reposed copies).
        let stored = serde_json::to_string(&plain).unwrap();
        assert!(!stored.contains("functions") && !stored.contains("holdout_variation"));
        let varied: EvolutionSpec = toml::from_str("holdout_variation = 3").unwrap();
        assert_eq!(varied.holdout_variation, 3);
        let wrong = toml::from_str::<EvolutionSpec>("functions = \"shapes\"").unwrap_err();
        assert!(wrong.to_string().contains("shapes"), "{wrong}");
    }
}
