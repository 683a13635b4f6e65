//! What the robot computes from what it senses, with no simulator and no oracle: the methods of
//! the papers evovis descends from, over images and 3-D points in the world's frame (z up,
//! metres). The simulator renders what these read ([`crate::sim`]); nothing here knows it.
//!
//! - [`camera`]: the eyes as calibrated pinhole cameras (MuJoCo's conventions turned into
//!   computer vision's, once), projection and triangulation; [`view`]: what an eye sees in
//!   colour and depth, as world points, and how points moved between views (dense optical
//!   flow).
//! - [`shapes`] (Schiebener et al.): object hypotheses from the points the two eyes see.
//!   RANSAC finds planes, spheres and cylinders; the table's plane is removed first. The
//!   largest shape is kept and its points removed, again and again while a shape has at least
//!   12 points. x-means ([`clusters`]) splits each shape's points into clusters, and compact
//!   clusters of what is left are hypotheses too. [`stereo`]: the two eyes' matched features.
//! - [`rigid`] (Schiebener): the rigid motion a hypothesis underwent in a push, fitted with
//!   RANSAC to its features' positions before and after. A hypothesis is an object when the
//!   motion is large enough (3 cm or 15°, weighted). Features that did not follow are dropped,
//!   and features that moved with it are added.
//! - [`graph`] (Patten et al.): a segmentation graph of voxels whose edges carry a probability
//!   of "same object". It starts from geometry mixed with a static segmentation, is updated by
//!   Bayes' rule after every push, and is cut at 0.5. It also gives the edges' entropy (where a
//!   push would teach most) and the paper's rules for ending a push early.
//! - [`interactive`]: one view's points as a graph (the table removed, connected components
//!   as the static segmentation), and the graph after each push.
//! - [`push_strategy`]: where to push: Patten's uncertainty, and the concavity,
//!   splitting-plane and random strategies it was compared with.
//! - [`events`] (Arsenio): contact and release from image motion alone, and the poked
//!   object's mask from the motion that starts at contact.
//! - [`actor_events`]: the same events seen in depth, with the self-model's pixels of the
//!   robot's body kept out of the contact test.
//! - [`score`]: Patten's F1 of a segmentation against the true objects.
//! - [`self_identification`] (Lyubova): which moving things are the robot's own body, from
//!   the images and its joint angles (mutual information), and what the others are;
//!   [`configurations`] the counting it rests on (configuration words, mutual information
//!   and what chance gives of it).
//!
//! Everything here is deterministic given its inputs and, where RANSAC draws, a seed. The
//! settings are the papers' parameters under the names they use, documented where they are
//! defined, so an experiment can vary them and record them with its results.

pub mod actor_events;
pub mod camera;
pub mod clusters;
pub mod configurations;
pub mod events;
pub mod graph;
pub mod interactive;
pub mod push_strategy;
pub mod rigid;
pub mod score;
pub mod self_identification;
pub mod shapes;
pub mod stereo;
pub mod view;

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

/// A point's centroid, its surface normal (unit, the direction of least spread) and its
/// curvature (the smallest eigenvalue's share of the spread, 0 on a plane, 1/3 at most).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalShape {
    pub centroid: Point3<f64>,
    pub normal: Vector3<f64>,
    pub curvature: f64,
}

/// The principal components of a set of points: `None` for fewer than 3 points.
pub fn local_shape(points: &[Point3<f64>]) -> Option<LocalShape> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let centroid = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let mut covariance = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        covariance += d * d.transpose();
    }
    covariance /= n;
    let eigen = SymmetricEigen::new(covariance);
    let (smallest, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let total = eigen.eigenvalues.sum();
    let normal = eigen.eigenvectors.column(smallest).into_owned();
    let norm = normal.norm();
    if !(norm > 0.0) {
        return None;
    }
    Some(LocalShape {
        centroid,
        normal: normal / norm,
        curvature: if total > 0.0 {
            eigen.eigenvalues[smallest] / total
        } else {
            0.0
        },
    })
}
