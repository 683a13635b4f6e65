//! Augmentation: more views of the same scene under other light, or seen from elsewhere.
//!
//! Detectors learned from 5–20 images overfit to the lighting those images share; the test
//! views (and the robot's validation set) are lit differently. Copies of each training image
//! with another brightness, contrast and colour balance ([`relit`]) teach the evolver that light
//! is not a feature of the object. Their masks are unchanged: only light changes.
//!
//! Light is not all a deployed robot meets: it sees the object turned, nearer or farther, and
//! elsewhere in the view. A program can fit the training views' layout (where things are, how
//! large, which way they lie) and still score well on held-out views that share it. So the
//! images that *choose* a detector can be [`reposed`]: turned, scaled, mirrored and shifted, the
//! mask with them, so that a program that learned the layout loses to one that learned the
//! object. These copies only ever score candidates; evolution never fits them.

use crate::data::dataset::{LabelledImage, Split};
use opencv::core::{self, Mat, Point2f, Scalar, Size, Vector};
use opencv::imgproc;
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
            images.push(LabelledImage {
                name: format!("{}~relit{}", li.name, k + 1),
                image: relight(&li.image, &mut rng)?,
                mask: li.mask.try_clone()?,
            });
        }
    }
    Ok(Split { images })
}

/// The image under another light: a common gain and offset, and a small tint per channel.
fn relight(image: &Mat, rng: &mut ChaCha8Rng) -> opencv::Result<Mat> {
    let gain = rng.random_range(0.6..1.4);
    let offset = rng.random_range(-20.0..20.0);
    let mut planes = Vector::<Mat>::new();
    core::split(image, &mut planes)?;
    let mut relit_planes = Vector::<Mat>::new();
    for plane in planes.iter() {
        // A small per-channel tint on top of the common gain: a warmer or cooler light.
        let tint = rng.random_range(0.9..1.1);
        let mut out = Mat::default();
        plane.convert_to(&mut out, -1, gain * tint, offset)?;
        relit_planes.push(out);
    }
    let mut relit = Mat::default();
    core::merge(&relit_planes, &mut relit)?;
    Ok(relit)
}

/// How far a reposed copy may differ from its image.
pub mod pose_range {
    /// Largest turn about the image centre, degrees either way: a camera over a table rolls
    /// little (30° chose worse detectors than none on the shipped datasets).
    pub const TURN_DEGREES: f64 = 10.0;
    /// Scale drawn between `1 / SCALE` and `SCALE` (evenly in its logarithm).
    pub const SCALE: f64 = 1.25;
    /// Largest shift, as a share of the image's width (and height) either way.
    pub const SHIFT: f64 = 0.1;
}

/// `copies` reposed variants of every image of `split` (the originals not included), in the
/// order copy 1 of every image, then copy 2, …: each turned, scaled, shifted and (half of the
/// time) mirrored within [`pose_range`], its mask moved with it. The border is the image
/// reflected (and its mask with it), so every pixel stays labelled. They are not relit: relit
/// held-out copies favoured the relit arm's detectors, which did worse on unseen views of the
/// shipped datasets (blue_mug seed 1: test MCC 0.932 where the plain holdout chose 0.983).
/// Drawn from `seed` on a stream of its own, so that the same seed's relit copies draw as before.
pub fn reposed(split: &Split, copies: usize, seed: u64) -> opencv::Result<Split> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    let mut images = Vec::with_capacity(split.len() * copies);
    for k in 0..copies {
        for li in &split.images {
            let pose = Pose::draw(&mut rng);
            images.push(LabelledImage {
                name: format!("{}~reposed{}", li.name, k + 1),
                image: pose.apply(&li.image, imgproc::INTER_LINEAR)?,
                mask: pose.apply(&li.mask, imgproc::INTER_NEAREST)?,
            });
        }
    }
    Ok(Split { images })
}

/// One drawn change of viewpoint, as an image-plane similarity (and a mirror).
struct Pose {
    turn_degrees: f64,
    scale: f64,
    mirrored: bool,
    /// Shift as shares of the width and height.
    shift: [f64; 2],
}

impl Pose {
    fn draw(rng: &mut ChaCha8Rng) -> Pose {
        use pose_range::*;
        let log_scale = SCALE.ln();
        Pose {
            turn_degrees: rng.random_range(-TURN_DEGREES..TURN_DEGREES),
            scale: rng.random_range(-log_scale..log_scale).exp(),
            mirrored: rng.random_bool(0.5),
            shift: [
                rng.random_range(-SHIFT..SHIFT),
                rng.random_range(-SHIFT..SHIFT),
            ],
        }
    }

    fn apply(&self, image: &Mat, interpolation: i32) -> opencv::Result<Mat> {
        let source = if self.mirrored {
            let mut flipped = Mat::default();
            core::flip(image, &mut flipped, 1)?;
            flipped
        } else {
            image.try_clone()?
        };
        let size = source.size()?;
        let centre = Point2f::new(size.width as f32 / 2.0, size.height as f32 / 2.0);
        let mut matrix = imgproc::get_rotation_matrix_2d(centre, self.turn_degrees, self.scale)?;
        *matrix.at_2d_mut::<f64>(0, 2)? += self.shift[0] * f64::from(size.width);
        *matrix.at_2d_mut::<f64>(1, 2)? += self.shift[1] * f64::from(size.height);
        let mut out = Mat::default();
        imgproc::warp_affine(
            &source,
            &mut out,
            &matrix,
            Size::new(size.width, size.height),
            interpolation,
            core::BORDER_REFLECT_101,
            Scalar::default(),
        )?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 64×48 grey image with a bright 16×8 bar whose mask marks it.
    fn bar() -> LabelledImage {
        let mut image =
            Mat::new_rows_cols_with_default(48, 64, core::CV_8UC3, Scalar::all(60.0)).unwrap();
        let mut mask =
            Mat::new_rows_cols_with_default(48, 64, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        for y in 20..28 {
            for x in 24..40 {
                *image.at_2d_mut::<core::Vec3b>(y, x).unwrap() = core::Vec3b::from([200, 200, 200]);
                *mask.at_2d_mut::<u8>(y, x).unwrap() = 255;
            }
        }
        LabelledImage {
            name: "bar".into(),
            image,
            mask,
        }
    }

    #[test]
    fn a_reposed_copy_moves_its_mask_with_the_object_and_is_the_same_for_a_seed() {
        let split = Split {
            images: vec![bar()],
        };
        let copies = reposed(&split, 6, 7).unwrap();
        assert_eq!(copies.len(), 6);
        assert_eq!(copies.images[5].name, "bar~reposed6");
        let mut moved = 0;
        for li in &copies.images {
            let area = core::count_non_zero(&li.mask).unwrap() as f64;
            // 128 pixels, scaled by at most 1.25² either way (a reflected border may show a
            // part of a mirrored bar only if the bar reaches an edge, which this one cannot).
            assert!(
                (128.0 / 1.6..=128.0 * 1.6).contains(&area),
                "{}: area {area}",
                li.name
            );
            // The masked pixels are the bright ones: the mask went where the bar went.
            let mut grey = Mat::default();
            imgproc::cvt_color_def(&li.image, &mut grey, imgproc::COLOR_BGR2GRAY).unwrap();
            let inside = core::mean(&grey, &li.mask).unwrap()[0];
            let mut outside_mask = Mat::default();
            core::bitwise_not_def(&li.mask, &mut outside_mask).unwrap();
            let outside = core::mean(&grey, &outside_mask).unwrap()[0];
            assert!(
                inside > outside + 40.0,
                "{}: {inside} vs {outside}",
                li.name
            );
            let mut diff = Mat::default();
            core::absdiff(&li.mask, &split.images[0].mask, &mut diff).unwrap();
            moved += usize::from(core::count_non_zero(&diff).unwrap() > 0);
        }
        assert_eq!(moved, 6, "every copy is moved");
        let again = reposed(&split, 6, 7).unwrap();
        let other = reposed(&split, 6, 8).unwrap();
        let same = |a: &Split, b: &Split| {
            a.images.iter().zip(&b.images).all(|(x, y)| {
                let mut d = Mat::default();
                core::absdiff(&x.image, &y.image, &mut d).unwrap();
                core::count_non_zero(&d.reshape(1, 0).unwrap()).unwrap() == 0
            })
        };
        assert!(same(&copies, &again) && !same(&copies, &other));
    }
}
