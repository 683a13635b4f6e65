//! A run's checkpoint: everything needed to continue it exactly where it stopped (the parents,
//! the position in the seed's stream, the counts and the history), so that a run interrupted
//! and resumed ends as the uninterrupted one does.

use super::{Evolution, GenerationRecord, Settings, SettingsError, Spared};
use crate::genome::Genome;
use crate::sample::Sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Everything needed to continue a run exactly where it stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub format: String,
    pub version: u32,
    pub settings: Settings,
    pub seed: u64,
    pub generation: u64,
    /// One parent per island.
    pub parents: Vec<Genome>,
    pub fitness: f64,
    /// Position in the seed's ChaCha8 stream, as a decimal string (it is a u128).
    pub rng_word_pos: String,
    pub evaluations: u64,
    #[serde(default)]
    pub spared: Spared,
    pub elapsed_secs: f64,
    pub history: Vec<GenerationRecord>,
    /// The generation at which an island's parent last became fitter (see
    /// [`Settings::patience`]); 0 in checkpoints written before it was kept.
    #[serde(default)]
    pub improved_at: u64,
}

const CHECKPOINT_FORMAT: &str = "evovis-checkpoint";
const CHECKPOINT_VERSION: u32 = 1;

impl<'s> Evolution<'s> {
    /// Continues a run from its checkpoint; the samples must be the ones it was trained on.
    pub fn resume(samples: &'s [Sample], checkpoint: Checkpoint) -> Result<Self, SettingsError> {
        if checkpoint.format != CHECKPOINT_FORMAT || checkpoint.version != CHECKPOINT_VERSION {
            return Err(SettingsError::Checkpoint(
                checkpoint.format,
                checkpoint.version,
            ));
        }
        let word_pos: u128 =
            checkpoint
                .rng_word_pos
                .parse()
                .map_err(|_| SettingsError::Invalid {
                    field: "rng_word_pos",
                    value: checkpoint.rng_word_pos.clone(),
                    why: "it must be a whole number",
                })?;
        let mut rng = ChaCha8Rng::seed_from_u64(checkpoint.seed);
        rng.set_word_pos(word_pos);
        checkpoint.settings.validate()?;
        if checkpoint.parents.len() != checkpoint.settings.islands {
            return Err(SettingsError::Invalid {
                field: "parents",
                value: checkpoint.parents.len().to_string(),
                why: "a checkpoint holds one parent per island",
            });
        }
        for parent in &checkpoint.parents {
            parent.validate()?;
        }
        let mut run = Self::start(
            samples,
            checkpoint.settings,
            checkpoint.seed,
            rng,
            checkpoint.parents,
        )?;
        run.generation = checkpoint.generation;
        run.evaluations = checkpoint.evaluations;
        run.spared = checkpoint.spared;
        run.elapsed_secs = checkpoint.elapsed_secs;
        run.history = checkpoint.history;
        run.improved_at = checkpoint.improved_at;
        Ok(run)
    }

    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            settings: self.settings.clone(),
            seed: self.seed,
            generation: self.generation,
            parents: self.islands.iter().map(|l| l.parent.clone()).collect(),
            fitness: self.fitness(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            evaluations: self.evaluations,
            spared: self.spared,
            elapsed_secs: self.elapsed_secs,
            history: self.history.clone(),
            improved_at: self.improved_at,
        }
    }
}
