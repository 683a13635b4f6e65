//! Baseline detectors an evolved detector is compared with, each trained on the same split.
//!
//! - [`ColourBand`]: the best channel and band of values `[low, high]`, searched exhaustively.
//! - [`OtsuThreshold`]: Otsu's threshold on each image, on the channel and side that did best.
//! - [`PixelForest`]: an ilastik-style random forest over a per-pixel filter bank (the seven
//!   input channels; Gaussian, gradient magnitude, Laplacian of Gaussian and difference of
//!   Gaussians of R, G and B at three scales): what a researcher would reach for instead of CGP-IP.

use crate::detector::{check_image, Detector, DetectorError};
use cgp::functions::INPUT_NAMES;
use cgp::genome::Read;
use cgp::{Confusion, Function, Genome, Node, Plane, Sample, Shape};
use opencv::core::{self, Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use smartcore::ensemble::random_forest_classifier::{
    RandomForestClassifier, RandomForestClassifierParameters,
};
use smartcore::linalg::basic::matrix::DenseMatrix;

fn inputs_of(bgr: &Mat) -> Result<Vec<Plane>, DetectorError> {
    check_image(bgr)?;
    Ok(cgp::prepare_inputs(bgr)?)
}

fn require_samples(samples: &[Sample]) -> Result<(), DetectorError> {
    if samples.is_empty() {
        return Err(DetectorError::Training("no training images".into()));
    }
    Ok(())
}

/// Pixels with `low <= value <= high` in one input channel.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourBand {
    pub channel: usize,
    pub low: u8,
    pub high: u8,
    /// MCC on the training split.
    pub train_mcc: f64,
}

fn band_mask(plane: &Mat, low: u8, high: u8) -> Result<Mat, DetectorError> {
    let mut mask = Mat::default();
    core::in_range(
        plane,
        &Mat::from_slice(&[low])?,
        &Mat::from_slice(&[high])?,
        &mut mask,
    )?;
    Ok(mask)
}

impl ColourBand {
    /// Searches every channel and every band for the best training MCC.
    pub fn train(samples: &[Sample]) -> Result<Self, DetectorError> {
        require_samples(samples)?;
        let mut best = ColourBand {
            channel: 0,
            low: 0,
            high: 255,
            train_mcc: f64::NEG_INFINITY,
        };
        for channel in 0..INPUT_NAMES.len() {
            // Object and background histograms of this channel over all training pixels.
            let (mut object, mut background) = ([0u64; 256], [0u64; 256]);
            for s in samples {
                let values = s.inputs[channel].mat().data_bytes()?;
                let truth = s.truth.mat().data_bytes()?;
                for (&v, &t) in values.iter().zip(truth) {
                    if t != 0 {
                        object[v as usize] += 1
                    } else {
                        background[v as usize] += 1
                    }
                }
            }
            let (p, n): (u64, u64) = (object.iter().sum(), background.iter().sum());
            for low in 0..256 {
                let (mut tp, mut fp) = (0, 0);
                for high in low..256 {
                    tp += object[high];
                    fp += background[high];
                    let mcc = Confusion {
                        tp,
                        fp,
                        tn: n - fp,
                        fn_: p - tp,
                    }
                    .mcc();
                    if mcc > best.train_mcc {
                        best = ColourBand {
                            channel,
                            low: low as u8,
                            high: high as u8,
                            train_mcc: mcc,
                        };
                    }
                }
            }
        }
        Ok(best)
    }
}

/// A node of `function` with its real gene set to give `level` exactly (`level` is
/// round(255 (real + 1) / 2)); its inputs are set by `Genome::with_channel_program`.
fn at_level(function: Function, level: u8) -> Node {
    Node {
        function,
        inputs: [0, 0],
        real: level as f64 / 127.5 - 1.0,
        ints: [0, 0],
        gabor: [0.0, 0.0],
    }
}

impl ColourBand {
    /// This band as a CGP program, written into `base` (of `shape`): the channel, two
    /// thresholds (`value > low - 1`, `value <= high`) and their `min`, so it computes exactly
    /// this detector's masks, and mutation can move each edge or combine the band with more.
    /// `None` if `base` is too short (under four nodes) or `levels_back` under 2.
    pub fn genome(&self, base: &Genome, shape: Shape) -> Option<Genome> {
        if self.high < self.low {
            return None;
        }
        let above_low = match self.low {
            // Every value is at least 0: `value <= 255` holds everywhere.
            0 => at_level(Function::ThresholdInv, 255),
            low => at_level(Function::Threshold, low - 1),
        };
        base.with_channel_program(
            shape,
            self.channel,
            &[
                (above_low, [Read::Channel; 2]),
                (
                    at_level(Function::ThresholdInv, self.high),
                    [Read::Channel; 2],
                ),
                (at_level(Function::Min, 0), [Read::Step(0), Read::Step(1)]),
            ],
        )
    }
}

impl Detector for ColourBand {
    fn name(&self) -> String {
        format!(
            "colour band {} {}..={}",
            INPUT_NAMES[self.channel], self.low, self.high
        )
    }
    fn mask(&self, bgr: &Mat) -> Result<Mat, DetectorError> {
        let inputs = inputs_of(bgr)?;
        band_mask(inputs[self.channel].mat(), self.low, self.high)
    }
}

/// Otsu's threshold, computed on each image, on one channel; the object is above it or below.
#[derive(Clone, Debug, PartialEq)]
pub struct OtsuThreshold {
    pub channel: usize,
    pub object_above: bool,
    pub train_mcc: f64,
}

fn otsu_mask(plane: &Mat, object_above: bool) -> Result<Mat, DetectorError> {
    let mut mask = Mat::default();
    let side = if object_above {
        imgproc::THRESH_BINARY
    } else {
        imgproc::THRESH_BINARY_INV
    };
    imgproc::threshold(plane, &mut mask, 0.0, 255.0, side | imgproc::THRESH_OTSU)?;
    Ok(mask)
}

impl OtsuThreshold {
    /// Picks the channel and side whose Otsu masks score best on the training split.
    pub fn train(samples: &[Sample]) -> Result<Self, DetectorError> {
        require_samples(samples)?;
        let mut best = OtsuThreshold {
            channel: 0,
            object_above: true,
            train_mcc: f64::NEG_INFINITY,
        };
        for channel in 0..INPUT_NAMES.len() {
            for object_above in [true, false] {
                let mut total = Confusion::default();
                for s in samples {
                    total = total
                        + s.confusion_of_mask(&otsu_mask(s.inputs[channel].mat(), object_above)?);
                }
                if total.mcc() > best.train_mcc {
                    best = OtsuThreshold {
                        channel,
                        object_above,
                        train_mcc: total.mcc(),
                    };
                }
            }
        }
        Ok(best)
    }
}

impl OtsuThreshold {
    /// This threshold as a CGP program, written into `base` (of `shape`): the channel, `otsu`
    /// (or `otsu_inv`) and a `min` of it with itself, which mutation can turn into a min with
    /// something else. It computes exactly this detector's masks. `None` if `base` is too
    /// short (under three nodes).
    pub fn genome(&self, base: &Genome, shape: Shape) -> Option<Genome> {
        let otsu = if self.object_above {
            Function::Otsu
        } else {
            Function::OtsuInv
        };
        base.with_channel_program(
            shape,
            self.channel,
            &[
                (at_level(otsu, 0), [Read::Channel; 2]),
                (at_level(Function::Min, 0), [Read::Step(0); 2]),
            ],
        )
    }
}

/// A simple baseline written as a genome, to start evolution from.
#[derive(Clone, Debug, PartialEq)]
pub struct BaselineStart {
    /// The baseline's name (`colour band G 30..=80`).
    pub name: String,
    /// Its MCC on the samples it was trained on.
    pub train_mcc: f64,
    pub genome: Genome,
}

/// The better of the colour band and Otsu on `samples`, written into `base` (see
/// [`ColourBand::genome`]): a starting parent from which evolution can only improve on the
/// baseline's training fit. `None` if `base` is too short to hold it.
///
/// The pixel forest is not a candidate: it is no CGP program.
pub fn best_start(
    samples: &[Sample],
    base: &Genome,
    shape: Shape,
) -> Result<Option<BaselineStart>, DetectorError> {
    let band = ColourBand::train(samples)?;
    let otsu = OtsuThreshold::train(samples)?;
    let (name, train_mcc, genome) = if otsu.train_mcc > band.train_mcc {
        (otsu.name(), otsu.train_mcc, otsu.genome(base, shape))
    } else {
        (band.name(), band.train_mcc, band.genome(base, shape))
    };
    Ok(genome.map(|genome| BaselineStart {
        name,
        train_mcc,
        genome,
    }))
}

impl Detector for OtsuThreshold {
    fn name(&self) -> String {
        format!(
            "Otsu on {} (object {})",
            INPUT_NAMES[self.channel],
            if self.object_above { "above" } else { "below" }
        )
    }
    fn mask(&self, bgr: &Mat) -> Result<Mat, DetectorError> {
        let inputs = inputs_of(bgr)?;
        otsu_mask(inputs[self.channel].mat(), self.object_above)
    }
}

/// Settings of the pixel forest.
#[derive(Clone, Copy, Debug)]
pub struct ForestSettings {
    pub trees: u16,
    pub max_depth: u16,
    /// Training pixels drawn per class (object, background) from each image, at most.
    pub pixels_per_class: usize,
    pub seed: u64,
}

impl Default for ForestSettings {
    fn default() -> Self {
        ForestSettings {
            trees: 50,
            max_depth: 14,
            pixels_per_class: 600,
            seed: 0,
        }
    }
}

/// Scales of the filter bank (Gaussian sigma in pixels).
const SCALES: [f64; 3] = [1.0, 2.0, 4.0];
/// Features per pixel: the seven channels, then four filters × three scales × R, G, B.
pub const FOREST_FEATURES: usize = 7 + 4 * SCALES.len() * 3;

/// The filter bank of one image: `FOREST_FEATURES` float images.
fn filter_bank(inputs: &[Plane]) -> Result<Vec<Mat>, DetectorError> {
    let mut maps = Vec::with_capacity(FOREST_FEATURES);
    let float = |m: &Mat| -> opencv::Result<Mat> {
        let mut f = Mat::default();
        m.convert_to(&mut f, core::CV_32F, 1.0 / 255.0, 0.0)?;
        Ok(f)
    };
    for plane in inputs {
        maps.push(float(plane.mat())?);
    }
    let blur = |m: &Mat, sigma: f64| -> opencv::Result<Mat> {
        let mut out = Mat::default();
        imgproc::gaussian_blur(
            m,
            &mut out,
            Size::new(0, 0),
            sigma,
            sigma,
            core::BORDER_REFLECT,
        )?;
        Ok(out)
    };
    for plane in &inputs[..3] {
        let x = float(plane.mat())?;
        for sigma in SCALES {
            let g = blur(&x, sigma)?;
            let (mut dx, mut dy, mut magnitude, mut laplacian, mut dog) = (
                Mat::default(),
                Mat::default(),
                Mat::default(),
                Mat::default(),
                Mat::default(),
            );
            imgproc::sobel(
                &g,
                &mut dx,
                core::CV_32F,
                1,
                0,
                3,
                1.0,
                0.0,
                core::BORDER_REFLECT,
            )?;
            imgproc::sobel(
                &g,
                &mut dy,
                core::CV_32F,
                0,
                1,
                3,
                1.0,
                0.0,
                core::BORDER_REFLECT,
            )?;
            core::magnitude(&dx, &dy, &mut magnitude)?;
            imgproc::laplacian(
                &g,
                &mut laplacian,
                core::CV_32F,
                3,
                1.0,
                0.0,
                core::BORDER_REFLECT,
            )?;
            core::subtract(&g, &blur(&x, 1.6 * sigma)?, &mut dog, &core::no_array(), -1)?;
            maps.extend([g, magnitude, laplacian, dog]);
        }
    }
    Ok(maps)
}

/// Rows (pixels) × features, for the pixel indices given.
fn rows(maps: &[Mat], pixels: &[usize]) -> Result<Vec<f32>, DetectorError> {
    let slices: Vec<&[f32]> = maps
        .iter()
        .map(|m| m.data_typed::<f32>())
        .collect::<opencv::Result<_>>()?;
    let mut out = Vec::with_capacity(pixels.len() * maps.len());
    for &i in pixels {
        out.extend(slices.iter().map(|s| s[i]));
    }
    Ok(out)
}

type Forest = RandomForestClassifier<f32, u32, DenseMatrix<f32>, Vec<u32>>;

/// A random forest that classifies each pixel from its filter-bank features.
pub struct PixelForest {
    forest: Forest,
    pub settings: ForestSettings,
    pub training_pixels: usize,
}

impl PixelForest {
    /// Trains on a balanced draw of object and background pixels from every training image.
    pub fn train(samples: &[Sample], settings: ForestSettings) -> Result<Self, DetectorError> {
        require_samples(samples)?;
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for s in samples {
            let maps = filter_bank(&s.inputs)?;
            let truth = s.truth.mat().data_bytes()?;
            for class in [0u32, 1] {
                let mut pixels: Vec<usize> = (0..truth.len())
                    .filter(|&i| (truth[i] != 0) == (class == 1))
                    .collect();
                // A partial Fisher–Yates shuffle draws the pixels without replacement.
                let take = settings.pixels_per_class.min(pixels.len());
                for k in 0..take {
                    let j = rng.random_range(k..pixels.len());
                    pixels.swap(k, j);
                }
                pixels.truncate(take);
                x.extend(rows(&maps, &pixels)?);
                y.extend(std::iter::repeat_n(class, take));
            }
        }
        if !y.contains(&1) || !y.contains(&0) {
            return Err(DetectorError::Training(
                "the training masks need both object and background pixels".into(),
            ));
        }
        let n = y.len();
        let matrix = DenseMatrix::new(n, FOREST_FEATURES, x, false)
            .map_err(|e| DetectorError::Forest(e.to_string()))?;
        let params = RandomForestClassifierParameters::default()
            .with_n_trees(settings.trees)
            .with_max_depth(settings.max_depth)
            .with_seed(settings.seed);
        let forest =
            Forest::fit(&matrix, &y, params).map_err(|e| DetectorError::Forest(e.to_string()))?;
        Ok(PixelForest {
            forest,
            settings,
            training_pixels: n,
        })
    }
}

impl Detector for PixelForest {
    fn name(&self) -> String {
        format!("pixel forest ({} trees)", self.settings.trees)
    }
    fn mask(&self, bgr: &Mat) -> Result<Mat, DetectorError> {
        let inputs = inputs_of(bgr)?;
        let maps = filter_bank(&inputs)?;
        let total = (bgr.rows() * bgr.cols()) as usize;
        // Rows are classified in parallel chunks; each pixel's class depends only on its row.
        let labels: Vec<Vec<u32>> = (0..total)
            .collect::<Vec<_>>()
            .par_chunks(4096)
            .map(|chunk| -> Result<Vec<u32>, DetectorError> {
                let x = DenseMatrix::new(chunk.len(), FOREST_FEATURES, rows(&maps, chunk)?, false)
                    .map_err(|e| DetectorError::Forest(e.to_string()))?;
                self.forest
                    .predict(&x)
                    .map_err(|e| DetectorError::Forest(e.to_string()))
            })
            .collect::<Result<_, _>>()?;
        let bytes: Vec<u8> = labels
            .into_iter()
            .flatten()
            .map(|c| if c == 1 { 255 } else { 0 })
            .collect();
        Ok(Mat::from_slice(&bytes)?
            .reshape(1, bgr.rows())?
            .try_clone()?)
    }
}
