//! The evolved CGP-IP detector, loaded from the evolver's JSON.

use crate::detector::{check_image, Detector, DetectorError};
use cgp::{EvolvedDetector, Program};
use opencv::core::Mat;
use std::path::Path;

/// An evolved detector ready to run: the file's contents and its compiled program.
pub struct EvolvedCgp {
    pub name: String,
    pub file: EvolvedDetector,
    program: Program,
}

impl EvolvedCgp {
    pub fn new(name: impl Into<String>, file: EvolvedDetector) -> Self {
        let program = Program::compile(&file.genome);
        EvolvedCgp {
            name: name.into(),
            file,
            program,
        }
    }

    /// Reads and checks a detector file; errors name the file, and the node and field at fault.
    pub fn load(path: &Path) -> Result<Self, DetectorError> {
        let name_of = || path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| DetectorError::Read {
            path: name_of(),
            source,
        })?;
        let file = EvolvedDetector::from_json(&text).map_err(|source| DetectorError::File {
            path: name_of(),
            source,
        })?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "evolved".into());
        // A detector called `detector.json` is better known by its folder.
        let name = match (name.as_str(), path.parent().and_then(|p| p.file_name())) {
            ("detector", Some(dir)) => dir.to_string_lossy().into_owned(),
            _ => name,
        };
        Ok(EvolvedCgp::new(name, file))
    }

    pub fn program(&self) -> &Program {
        &self.program
    }
}

impl Detector for EvolvedCgp {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn mask(&self, bgr: &Mat) -> Result<Mat, DetectorError> {
        check_image(bgr)?;
        let inputs = cgp::prepare_inputs(bgr)?;
        Ok(self.program.mask(&inputs))
    }
}
