//! Photometric augmentation: more training views of the same scene under other light.
//!
//! Detectors learned from 5–20 images overfit to the lighting those images share; the test
//! views (and the robot's validation set) are lit differently. Copies of each training image
//! with another brightness, colour balance and direction of light teach the evolver that light is not a
//! feature of the object. Masks are unchanged: only light changes, never geometry.

use crate::dataset::{LabelledImage, Split};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Returns `split` with `copies` relit variants of every image added after the originals.
pub fn relit(split: &Split, copies: usize, seed: u64) -> opencv::Result<Split> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut images = Vec::with_capacity(split.len() * (copies + 1));
    for li in &split.images {
        images.push(LabelledImage {
            name: li.name.clone(),
            image: li.image.try_clone()?,
            mask: li.mask.try_clone()?,
        });
    }
    for k in 0..copies {
        for li in &split.images {
            let gain = rng.random_range(0.6..1.4);
            let offset = rng.random_range(-20.0..20.0);
            // Light from one side: brightness changes by up to ±30% across the image.
            let (slope, angle) = (
                rng.random_range(0.0..0.6),
                rng.random_range(0.0..std::f64::consts::TAU),
            );
            // A small per-channel tint on top of the common gain: a warmer or cooler light.
            let tint: [f64; 3] = [
                rng.random_range(0.9..1.1),
                rng.random_range(0.9..1.1),
                rng.random_range(0.9..1.1),
            ];
            let mut image = li.image.try_clone()?;
            let (w, h) = (image.cols(), image.rows());
            let (c, s) = (angle.cos(), angle.sin());
            let bytes = image.data_bytes_mut()?;
            for y in 0..h {
                for x in 0..w {
                    let along =
                        ((x - w / 2) as f64 * c + (y - h / 2) as f64 * s) / w.max(h).max(1) as f64;
                    let g = gain * (1.0 + slope * along);
                    let i = 3 * (y * w + x) as usize;
                    for ch in 0..3 {
                        bytes[i + ch] = (bytes[i + ch] as f64 * g * tint[ch] + offset)
                            .round()
                            .clamp(0.0, 255.0) as u8;
                    }
                }
            }
            images.push(LabelledImage {
                name: format!("{}~relit{}", li.name, k + 1),
                image,
                mask: li.mask.try_clone()?,
            });
        }
    }
    Ok(Split { images })
}
