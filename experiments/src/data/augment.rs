//! Photometric augmentation: more training views of the same scene under other light.
//!
//! Detectors learned from 5–20 images overfit to the lighting those images share; the test
//! views (and the robot's validation set) are lit differently. Copies of each training image
//! with another brightness, contrast and colour balance teach the evolver that light is not a
//! feature of the object. Masks are unchanged: only light changes, never geometry.

use crate::data::dataset::{LabelledImage, Split};
use opencv::core::{self, Mat, Vector};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Returns `split` with `copies` relit variants of every image added after the originals.
pub fn relit(split: &Split, copies: usize, seed: u64) -> opencv::Result<Split> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut images = Vec::with_capacity(split.len() * (copies + 1));
    for li in &split.images {
        images.push(li.try_clone()?);
    }
    for k in 0..copies {
        for li in &split.images {
            let gain = rng.random_range(0.6..1.4);
            let offset = rng.random_range(-20.0..20.0);
            let mut planes = Vector::<Mat>::new();
            core::split(&li.image, &mut planes)?;
            let mut relit_planes = Vector::<Mat>::new();
            for plane in planes.iter() {
                // A small per-channel tint on top of the common gain: a warmer or cooler light.
                let tint = rng.random_range(0.9..1.1);
                let mut out = Mat::default();
                plane.convert_to(&mut out, -1, gain * tint, offset)?;
                relit_planes.push(out);
            }
            let mut image = Mat::default();
            core::merge(&relit_planes, &mut image)?;
            images.push(LabelledImage {
                name: format!("{}~relit{}", li.name, k + 1),
                image,
                mask: li.mask.try_clone()?,
            });
        }
    }
    Ok(Split { images })
}
