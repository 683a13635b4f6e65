//! Schiebener et al.'s points from the two eyes: SIFT features in each eye, matched under the
//! epipolar constraint the head's known geometry gives, triangulated; and the same features
//! matched again between two moments (before and after a push), which is what the rigid
//! verification fits its motions to.
//!
//! Two eyes with known poses make matching a one-dimensional search: a feature at pixel x in
//! the left eye can only be on its epipolar line F·x in the right one. A left feature's match is
//! the right feature nearest in descriptor space among those within `epipolar_pixels` of that
//! line, accepted when it is clearly nearer than the second nearest (Lowe's ratio test) and when
//! the point it triangulates to reprojects into both eyes within `reprojection_pixels`.
//! Matching over time has no such line (the objects moved): there a match is searched within
//! the distance a push can move a point, with the ratio test, and the rigid fit's RANSAC
//! throws out what is left of the mistakes.

use crate::perception::camera::{triangulate, Camera};
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use opencv::core::{self, DMatch, KeyPoint, Mat, Scalar, Vector};
use opencv::features2d::{BFMatcher, SIFT};
use opencv::prelude::*;

/// The parameters of stereo features and their matching.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoSettings {
    /// SIFT's contrast threshold (OpenCV's default 0.04; lower finds more on faint texture).
    pub contrast_threshold: f64,
    /// Lowe's ratio: a match is kept when its descriptor distance is below this share of the
    /// second best's (0.8 in Lowe's paper).
    pub ratio: f32,
    /// How far from its epipolar line (pixels) a feature's match in the other eye may be.
    pub epipolar_pixels: f64,
    /// How far from a feature (pixels) its triangulated point may project in either eye.
    pub reprojection_pixels: f64,
    /// Triangulated points farther than this from the eyes are dropped (metres).
    pub max_distance: f64,
    /// Between two moments, a feature's match is within this distance of it (metres): what a
    /// push can move a point (its 10 cm, and a turn of the object).
    pub max_motion: f64,
}

impl Default for StereoSettings {
    fn default() -> StereoSettings {
        StereoSettings {
            contrast_threshold: 0.02,
            ratio: 0.8,
            epipolar_pixels: 1.5,
            reprojection_pixels: 1.5,
            max_distance: 3.0,
            max_motion: 0.2,
        }
    }
}

/// Features seen by both eyes, as world points.
#[derive(Debug, Default)]
pub struct Features {
    pub points: Vec<Point3<f64>>,
    /// Where the first eye saw each (pixels, the camera model's convention: a pixel's centre
    /// is at its index + 0.5).
    pub pixels: Vec<Point2<f64>>,
    /// The first eye's SIFT descriptor of each, one row per feature (CV_32F, 128 columns).
    pub descriptors: Mat,
}

impl Features {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// SIFT keypoints and descriptors of a BGR image.
fn sift(image: &Mat, settings: &StereoSettings) -> opencv::Result<(Vector<KeyPoint>, Mat)> {
    let mut detector = SIFT::create(0, 3, settings.contrast_threshold, 10.0, 1.6)?;
    let mut grey = Mat::default();
    opencv::imgproc::cvt_color(image, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0)?;
    let mut keypoints = Vector::new();
    let mut descriptors = Mat::default();
    detector.detect_and_compute(
        &grey,
        &core::no_array(),
        &mut keypoints,
        &mut descriptors,
        false,
    )?;
    Ok((keypoints, descriptors))
}

/// OpenCV's keypoint coordinates put a pixel's centre at its index; the camera model at index
/// + 0.5.
fn pixel_of(k: &KeyPoint) -> Point2<f64> {
    let p = k.pt();
    Point2::new(p.x as f64 + 0.5, p.y as f64 + 0.5)
}

/// The fundamental matrix taking a pixel of `a` to its epipolar line in `b`.
pub fn fundamental(a: &Camera, b: &Camera) -> Matrix3<f64> {
    // b's frame from a's: x_b = R x_a + t.
    let relative = b.pose.inverse() * a.pose;
    let r = relative.rotation.to_rotation_matrix().into_inner();
    let t = relative.translation.vector;
    let essential = t.cross_matrix() * r;
    let (ka, kb) = (a.intrinsics(), b.intrinsics());
    let (ka_inv, kb_inv) = (
        ka.try_inverse().unwrap_or_else(Matrix3::identity),
        kb.try_inverse().unwrap_or_else(Matrix3::identity),
    );
    kb_inv.transpose() * essential * ka_inv
}

/// Distance (pixels) of pixel `q` from the epipolar line `line` (a, b, c: a x + b y + c = 0).
fn line_distance(line: &Vector3<f64>, q: &Point2<f64>) -> f64 {
    let norm = line.x.hypot(line.y);
    if norm < 1e-12 {
        return f64::INFINITY;
    }
    (line.x * q.x + line.y * q.y + line.z).abs() / norm
}

/// A matcher's mask: 1 where query `i` may match train `j`.
fn allowed(
    queries: usize,
    trains: usize,
    may: impl Fn(usize, usize) -> bool,
) -> opencv::Result<Mat> {
    let mut mask = Mat::new_rows_cols_with_default(
        queries as i32,
        trains as i32,
        core::CV_8UC1,
        Scalar::all(0.0),
    )?;
    for i in 0..queries {
        for j in 0..trains {
            if may(i, j) {
                *mask.at_2d_mut::<u8>(i as i32, j as i32)? = 1;
            }
        }
    }
    Ok(mask)
}

/// The k best matches of each query descriptor among the train descriptors the mask allows.
fn knn(query: &Mat, train: &Mat, mask: &Mat) -> opencv::Result<Vector<Vector<DMatch>>> {
    let matcher = BFMatcher::new(core::NORM_L2, false)?;
    let mut matches = Vector::<Vector<DMatch>>::new();
    matcher.knn_train_match(query, train, &mut matches, 2, mask, false)?;
    Ok(matches)
}

/// The query → train pairs that pass the ratio test and are each other's best.
fn unique_matches(matches: &Vector<Vector<DMatch>>, ratio: f32, trains: usize) -> Vec<DMatch> {
    let mut best: Vec<Option<DMatch>> = vec![None; trains];
    for m in matches.iter() {
        let Ok(first) = m.get(0) else { continue };
        let clear = match m.get(1) {
            Ok(second) => first.distance < ratio * second.distance,
            Err(_) => true,
        };
        if !clear {
            continue;
        }
        let slot = &mut best[first.train_idx as usize];
        if slot.is_none_or(|b| first.distance < b.distance) {
            *slot = Some(first);
        }
    }
    let mut kept: Vec<DMatch> = best.into_iter().flatten().collect();
    kept.sort_by_key(|m| m.query_idx);
    kept
}

/// The features both eyes see: SIFT in each, matched along the epipolar lines, triangulated.
pub fn stereo_features(
    first: (&Mat, &Camera),
    second: (&Mat, &Camera),
    settings: &StereoSettings,
) -> opencv::Result<Features> {
    let (kf, df) = sift(first.0, settings)?;
    let (ks, ds) = sift(second.0, settings)?;
    let mut features = Features::default();
    if kf.is_empty() || ks.is_empty() {
        return Ok(features);
    }
    let f = fundamental(first.1, second.1);
    let second_pixels: Vec<Point2<f64>> = ks.iter().map(|k| pixel_of(&k)).collect();
    // Which pairs the epipolar constraint allows.
    let lines: Vec<Vector3<f64>> = kf
        .iter()
        .map(|k| {
            let p = pixel_of(&k);
            f * Vector3::new(p.x, p.y, 1.0)
        })
        .collect();
    let mask = allowed(kf.len(), ks.len(), |i, j| {
        line_distance(&lines[i], &second_pixels[j]) <= settings.epipolar_pixels
    })?;
    let matches = unique_matches(&knn(&df, &ds, &mask)?, settings.ratio, ks.len());
    let mut rows = Vector::<Mat>::new();
    for m in matches {
        let p = pixel_of(&kf.get(m.query_idx as usize)?);
        let q = second_pixels[m.train_idx as usize];
        let Some(point) = triangulate(&[(first.1, p), (second.1, q)]) else {
            continue;
        };
        let close = |camera: &Camera, pixel: &Point2<f64>| {
            camera
                .project_with_depth(&point)
                .is_some_and(|(at, depth)| {
                    (at - pixel).norm() <= settings.reprojection_pixels
                        && depth <= settings.max_distance
                })
        };
        if close(first.1, &p) && close(second.1, &q) {
            features.points.push(point);
            features.pixels.push(p);
            rows.push(df.row(m.query_idx)?.try_clone()?);
        }
    }
    if !rows.is_empty() {
        core::vconcat(&rows, &mut features.descriptors)?;
    }
    Ok(features)
}

/// The same features at two moments: (index in `before`, index in `after`) for each feature of
/// `before` whose best match in `after`, among those within `max_motion` of it, passes the
/// ratio test and is the best match of none other.
pub fn correspondences(
    before: &Features,
    after: &Features,
    settings: &StereoSettings,
) -> opencv::Result<Vec<(usize, usize)>> {
    if before.is_empty() || after.is_empty() {
        return Ok(Vec::new());
    }
    // Only pairs a push could have made: fewer look-alikes for the ratio test to weigh.
    let mask = allowed(before.len(), after.len(), |i, j| {
        (after.points[j] - before.points[i]).norm() <= settings.max_motion
    })?;
    let matches = unique_matches(
        &knn(&before.descriptors, &after.descriptors, &mask)?,
        settings.ratio,
        after.len(),
    );
    Ok(matches
        .iter()
        .map(|m| (m.query_idx as usize, m.train_idx as usize))
        .collect())
}
