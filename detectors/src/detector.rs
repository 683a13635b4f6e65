//! The `Detector` trait: an image in, a mask out, and where the object is in that mask.

use opencv::core::{Mat, Rect};
use opencv::imgproc;
use opencv::prelude::*;

/// Why a detector could not run or be made.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    #[error("{path}: cannot read it")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a usable detector file")]
    File {
        path: String,
        #[source]
        source: cgp::DetectorFileError,
    },
    /// An image a detector cannot run on (what is wrong with it, in the message).
    #[error("{0}")]
    Input(String),
    #[error("the image's input channels")]
    Channels(#[from] cgp::SampleError),
    #[error("training: {0}")]
    Training(String),
    /// The random forest library refused (its error, as its text: smartcore's error type
    /// is not a `std::error::Error`).
    #[error("the random forest: {0}")]
    Forest(String),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

/// Where a mask says the object is.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MaskSummary {
    /// Object pixels.
    pub area: u64,
    /// Mean (u, v) of the object pixels, in pixels; `None` for an empty mask.
    pub centroid: Option<(f64, f64)>,
    /// Bounding box (x, y, width, height); `None` for an empty mask.
    pub bbox: Option<(i32, i32, i32, i32)>,
}

/// Area, centroid and bounding box of a binary mask (non-zero = object).
pub fn summarise(mask: &Mat) -> Result<MaskSummary, DetectorError> {
    let m = imgproc::moments(mask, true)?;
    if m.m00 <= 0.0 {
        return Ok(MaskSummary {
            area: 0,
            centroid: None,
            bbox: None,
        });
    }
    let Rect {
        x,
        y,
        width,
        height,
    } = imgproc::bounding_rect(mask)?;
    Ok(MaskSummary {
        area: m.m00.round() as u64,
        centroid: Some((m.m10 / m.m00, m.m01 / m.m00)),
        bbox: Some((x, y, width, height)),
    })
}

/// Anything that turns a BGR image into a binary mask (0 or 255) of one object.
pub trait Detector: Send + Sync {
    /// A short name for tables and file names.
    fn name(&self) -> String;
    /// The mask of a BGR 8-bit image, of the image's size.
    fn mask(&self, bgr: &Mat) -> Result<Mat, DetectorError>;
    /// The mask and where it places the object.
    fn detect(&self, bgr: &Mat) -> Result<(Mat, MaskSummary), DetectorError> {
        let mask = self.mask(bgr)?;
        let summary = summarise(&mask)?;
        Ok((mask, summary))
    }
}

/// What a detector's masks of `images` get right against `samples` (image k's truth is sample
/// k's), summed over every pixel in image order; the images run in parallel. An image it cannot
/// run on is given back by its index, with why.
pub fn confusion_over(
    detector: &dyn Detector,
    images: &[&Mat],
    samples: &[cgp::Sample],
) -> Result<cgp::Confusion, (usize, DetectorError)> {
    use rayon::prelude::*;
    let confusions = images
        .par_iter()
        .zip(samples)
        .enumerate()
        .map(|(i, (image, sample))| {
            let mask = detector.mask(image).map_err(|e| (i, e))?;
            Ok(sample.confusion_of_mask(&mask))
        })
        .collect::<Result<Vec<cgp::Confusion>, _>>()?;
    Ok(confusions.into_iter().sum())
}

pub(crate) fn check_image(bgr: &Mat) -> Result<(), DetectorError> {
    if bgr.empty() || bgr.typ() != opencv::core::CV_8UC3 {
        return Err(DetectorError::Input(format!(
            "a detector needs a non-empty 8-bit BGR image, got {}x{} of OpenCV type {}",
            bgr.cols(),
            bgr.rows(),
            bgr.typ()
        )));
    }
    Ok(())
}
