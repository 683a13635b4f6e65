//! The file an evolved detector is saved as: versioned JSON that names functions rather than
//! numbering them, so a file stays readable (and loadable) when the function set grows.

use crate::evolve::{GenerationRecord, Settings, StopReason};
use crate::functions::INPUT_NAMES;
use crate::genome::Genome;
use crate::metrics::Scores;
use crate::select::Selection;
use serde::{Deserialize, Serialize};

pub const DETECTOR_FORMAT: &str = "evovis-detector";
pub const DETECTOR_VERSION: u32 = 1;

/// An evolved detector with how it was made and how well it did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvolvedDetector {
    pub format: String,
    pub version: u32,
    /// Input channel names in address order.
    pub inputs: Vec<String>,
    /// The last node's image is the mask where it exceeds this.
    pub output_threshold: u8,
    pub genome: Genome,
    pub seed: u64,
    pub settings: Settings,
    pub generations: u64,
    pub stop_reason: StopReason,
    pub train: Scores,
    pub test: Option<Scores>,
    /// Seconds of evolution that made it (summed over resumed runs).
    #[serde(default)]
    pub evolution_secs: f64,
    pub history: Vec<GenerationRecord>,
    /// How it was chosen among candidates, and on what evidence (absent when it was simply
    /// the fittest genome of its run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<Selection>,
}

/// Why a detector file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DetectorFileError {
    #[error("not JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("field `{path}`: {problem}")]
    Field { path: String, problem: String },
    #[error("field `format` is `{0}`, expected `{DETECTOR_FORMAT}`")]
    Format(String),
    #[error("field `version` is {0}; this build reads version {DETECTOR_VERSION}")]
    Version(u32),
    #[error("field `inputs` is {0:?}; this build's inputs are {INPUT_NAMES:?}")]
    Inputs(Vec<String>),
    #[error("field `output_threshold` is {0}; this build thresholds at 127")]
    Threshold(u8),
    #[error("genome: {0}")]
    Gene(#[from] crate::genome::GeneError),
}

impl EvolvedDetector {
    pub fn new(
        genome: Genome,
        seed: u64,
        settings: Settings,
        generations: u64,
        stop_reason: StopReason,
        train: Scores,
        test: Option<Scores>,
        history: Vec<GenerationRecord>,
    ) -> Self {
        EvolvedDetector {
            format: DETECTOR_FORMAT.into(),
            version: DETECTOR_VERSION,
            inputs: INPUT_NAMES.iter().map(|s| s.to_string()).collect(),
            output_threshold: 127,
            genome,
            seed,
            settings,
            generations,
            stop_reason,
            train,
            test,
            evolution_secs: 0.0,
            history,
            selection: None,
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a detector always serialises")
    }

    /// Parses and checks a detector file's text. Errors name the field at fault, with the node's
    /// index for genome fields (`genome.nodes[3].function: unknown function ...`).
    pub fn from_json(text: &str) -> Result<Self, DetectorFileError> {
        // Format and version first: a file of another version may differ in every other field.
        let value: serde_json::Value = serde_json::from_str(text)?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(DETECTOR_FORMAT) => {}
            other => {
                return Err(DetectorFileError::Format(
                    other.unwrap_or("(missing)").to_string(),
                ))
            }
        }
        match value.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v == DETECTOR_VERSION as u64 => {}
            other => {
                return Err(DetectorFileError::Version(
                    other.unwrap_or(0).min(u32::MAX as u64) as u32,
                ))
            }
        }
        let d: EvolvedDetector =
            serde_path_to_error::deserialize(value).map_err(|e| DetectorFileError::Field {
                path: e.path().to_string(),
                problem: e.inner().to_string(),
            })?;
        if d.inputs
            .iter()
            .map(String::as_str)
            .ne(INPUT_NAMES.iter().copied())
        {
            return Err(DetectorFileError::Inputs(d.inputs));
        }
        if d.output_threshold != 127 {
            return Err(DetectorFileError::Threshold(d.output_threshold));
        }
        d.genome.validate()?;
        Ok(d)
    }
}
