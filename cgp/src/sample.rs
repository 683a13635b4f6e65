//! Training and test samples: an image's input channels beside its true mask.

#[cfg(doc)]
use crate::functions::output_mask;
use crate::functions::{input_channels, INPUTS};
use crate::metrics::Confusion;
use crate::plane::Plane;
use opencv::core::{self, Mat};
use opencv::prelude::*;

/// Why an image and mask cannot form a sample.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error("the image is empty")]
    EmptyImage,
    #[error("the image has {0} channels; a colour (BGR) image with 3 is needed")]
    Channels(i32),
    #[error("the image is {image_w}x{image_h} but the mask is {mask_w}x{mask_h}")]
    SizeMismatch {
        image_w: i32,
        image_h: i32,
        mask_w: i32,
        mask_h: i32,
    },
    #[error("the mask must be single-channel 8-bit, found OpenCV type {0}")]
    MaskType(i32),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

/// One image prepared for evaluation: its seven input channels and, for training and testing,
/// the true mask (255 on the object, 0 elsewhere).
pub struct Sample {
    pub inputs: Vec<Plane>,
    pub truth: Plane,
    /// Pixels of the object in `truth`.
    pub positives: u64,
}

/// The seven input planes of a BGR image, checked.
pub fn prepare_inputs(bgr: &Mat) -> Result<Vec<Plane>, SampleError> {
    if bgr.empty() {
        return Err(SampleError::EmptyImage);
    }
    if bgr.channels() != 3 || bgr.depth() != core::CV_8U {
        return Err(SampleError::Channels(bgr.channels()));
    }
    let planes = input_channels(bgr)?;
    debug_assert_eq!(planes.len(), INPUTS);
    Ok(planes.into_iter().map(Plane::new).collect())
}

impl Sample {
    /// `mask` is any 8-bit single-channel image: non-zero marks the object.
    pub fn new(bgr: &Mat, mask: &Mat) -> Result<Sample, SampleError> {
        let inputs = prepare_inputs(bgr)?;
        if mask.typ() != core::CV_8UC1 {
            return Err(SampleError::MaskType(mask.typ()));
        }
        if mask.size()? != bgr.size()? {
            return Err(SampleError::SizeMismatch {
                image_w: bgr.cols(),
                image_h: bgr.rows(),
                mask_w: mask.cols(),
                mask_h: mask.rows(),
            });
        }
        let mut truth = Mat::default();
        opencv::imgproc::threshold(mask, &mut truth, 0.0, 255.0, opencv::imgproc::THRESH_BINARY)?;
        let positives = core::count_non_zero(&truth)? as u64;
        Ok(Sample {
            inputs,
            truth: Plane::new(truth),
            positives,
        })
    }

    pub fn pixels(&self) -> u64 {
        self.truth.mat().total() as u64
    }

    /// Confusion count of the image `output`, thresholded as [`output_mask`] does (> 127),
    /// against the truth: one pass over the bytes, with no intermediate images (this runs once per
    /// offspring per image, so it is on the evolver's hot path).
    pub fn confusion(&self, output: &Mat) -> Confusion {
        self.confusion_above(output, 127)
    }

    /// Confusion count of a binary mask (non-zero = object) against the truth.
    pub fn confusion_of_mask(&self, mask: &Mat) -> Confusion {
        self.confusion_above(mask, 0)
    }

    /// Pixels of `image` above `threshold` counted as predicted object.
    fn confusion_above(&self, image: &Mat, threshold: u8) -> Confusion {
        let (out, truth) = (continuous_bytes(image), continuous_bytes(self.truth.mat()));
        assert_eq!(
            out.len(),
            truth.len(),
            "a prediction of another size than its image"
        );
        let (mut tp, mut predicted) = (0u64, 0u64);
        for (&o, &t) in out.iter().zip(truth.iter()) {
            let hit = (o > threshold) as u64;
            predicted += hit;
            tp += hit & (t != 0) as u64;
        }
        let fp = predicted - tp;
        let fn_ = self.positives - tp;
        let tn = self.pixels() - tp - fp - fn_;
        Confusion { tp, fp, tn, fn_ }
    }
}

/// The bytes of an 8-bit single-channel image, copied only if it is not stored contiguously.
fn continuous_bytes(m: &Mat) -> std::borrow::Cow<'_, [u8]> {
    match m.data_bytes() {
        Ok(bytes) if m.is_continuous() => std::borrow::Cow::Borrowed(bytes),
        _ => {
            let copy = m.try_clone().expect("cloning an image");
            std::borrow::Cow::Owned(copy.data_bytes().expect("a clone is continuous").to_vec())
        }
    }
}
