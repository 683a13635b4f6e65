//! Verifying a hypothesis by the rigid motion a push gave it (Schiebener et al., III-B, III-C).
//!
//! Features are matched between the views before and after a push, so each has a 3-D position
//! before and after. A rigid motion is fixed by three correspondences, so RANSAC over a
//! hypothesis's features finds the motion most of them underwent ([`fit_motion`], each model
//! by Kabsch's SVD fit, refitted to its inliers). The hypothesis is an object when the
//! weighted sum of the motion's translation and rotation reaches one: 3 cm or 15° in the
//! paper ([`RigidSettings`]). Then its features that did not follow are dropped, and features
//! of the scene that moved the same way are added ([`verify`]), to be checked by the next push.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The parameters of verification.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidSettings {
    /// A translation of this length alone verifies an object (metres): 3 cm in the paper.
    pub translation_equivalent: f64,
    /// A rotation of this angle alone verifies an object (degrees): 15° in the paper.
    pub rotation_equivalent_degrees: f64,
    /// How far a feature may be from where the motion takes it and still follow it (metres).
    pub inlier_distance: f64,
    /// RANSAC draws.
    pub iterations: usize,
    /// Pushes given to one hypothesis before it is settled: 3 in the paper.
    pub max_pushes: usize,
}

impl Default for RigidSettings {
    fn default() -> RigidSettings {
        RigidSettings {
            translation_equivalent: 0.03,
            rotation_equivalent_degrees: 15.0,
            inlier_distance: 0.008,
            iterations: 200,
            max_pushes: 3,
        }
    }
}

/// A rigid motion and the features that follow it.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// Before → after, in the world's frame.
    pub transform: Isometry3<f64>,
    /// Indices (into the correspondences given) of the features that follow it.
    pub inliers: Vec<usize>,
    /// How far the inliers' centroid moved, in metres.
    pub translation: f64,
    /// The rotation's angle, in degrees.
    pub rotation_degrees: f64,
}

impl Motion {
    /// The paper's weighted sum: translation and rotation each as a share of its equivalent.
    pub fn significance(&self, settings: &RigidSettings) -> f64 {
        self.translation / settings.translation_equivalent
            + self.rotation_degrees / settings.rotation_equivalent_degrees
    }
}

/// The least-squares rigid motion taking `before[k]` to `after[k]` (Kabsch): `None` for fewer
/// than three correspondences or a degenerate (collinear) set.
pub fn kabsch(before: &[Point3<f64>], after: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    if before.len() < 3 || before.len() != after.len() {
        return None;
    }
    let mean =
        |ps: &[Point3<f64>]| ps.iter().map(|p| p.coords).sum::<Vector3<f64>>() / ps.len() as f64;
    let (cb, ca) = (mean(before), mean(after));
    let mut h = Matrix3::zeros();
    for (b, a) in before.iter().zip(after) {
        h += (b.coords - cb) * (a.coords - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut singular = svd.singular_values;
    singular.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if !(singular[1] > 1e-12 * singular[0].max(1e-300)) {
        return None; // all on a line: the rotation about it is not determined
    }
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let rotation = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rotation = UnitQuaternion::from_matrix(&rotation);
    let translation = ca - rotation * cb;
    Some(Isometry3::from_parts(
        Translation3::from(translation),
        rotation,
    ))
}

/// The motion most of the correspondences underwent, by RANSAC over triples (seeded), with
/// at least three inliers; `None` when no triple gives one.
pub fn fit_motion(
    before: &[Point3<f64>],
    after: &[Point3<f64>],
    settings: &RigidSettings,
    seed: u64,
) -> Option<Motion> {
    if before.len() < 3 || before.len() != after.len() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let inliers_of = |t: &Isometry3<f64>| -> Vec<usize> {
        (0..before.len())
            .filter(|&k| (t * before[k] - after[k]).norm() <= settings.inlier_distance)
            .collect()
    };
    let fit_to = |inliers: &[usize]| {
        let pick = |ps: &[Point3<f64>]| inliers.iter().map(|&k| ps[k]).collect::<Vec<_>>();
        kabsch(&pick(before), &pick(after))
    };
    let mut best: Option<Vec<usize>> = None;
    for _ in 0..settings.iterations {
        let sample: Vec<usize> = (0..3).map(|_| rng.random_range(0..before.len())).collect();
        if sample[0] == sample[1] || sample[1] == sample[2] || sample[0] == sample[2] {
            continue;
        }
        let pick = |ps: &[Point3<f64>]| sample.iter().map(|&k| ps[k]).collect::<Vec<_>>();
        let Some(t) = kabsch(&pick(before), &pick(after)) else {
            continue;
        };
        let inliers = inliers_of(&t);
        if best.as_ref().is_none_or(|b| inliers.len() > b.len()) {
            best = Some(inliers);
        }
    }
    // Refit to the inliers until they stop changing: a draw's inliers may include a stray
    // feature that the fit to all of them then leaves out.
    let mut inliers = best.filter(|b| b.len() >= 3)?;
    let mut transform = fit_to(&inliers)?;
    for _ in 0..10 {
        let refitted = inliers_of(&transform);
        if refitted == inliers || refitted.len() < 3 {
            break;
        }
        inliers = refitted;
        transform = fit_to(&inliers)?;
    }
    let centre = Point3::from(
        inliers
            .iter()
            .map(|&k| before[k].coords)
            .sum::<Vector3<f64>>()
            / inliers.len() as f64,
    );
    Some(Motion {
        translation: (transform * centre - centre).norm(),
        rotation_degrees: transform.rotation.angle().to_degrees(),
        transform,
        inliers,
    })
}

/// What one push said of a hypothesis.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// The hypothesis moved as a rigid body, enough to count.
    pub object: bool,
    /// The motion its features underwent (none when fewer than three follow one).
    pub motion: Option<Motion>,
    /// Its features that followed the motion (all of them when it is not an object).
    pub kept: Vec<usize>,
    /// Its features that did not (empty when it is not an object).
    pub dropped: Vec<usize>,
    /// Other features that moved with it (empty when it is not an object).
    pub added: Vec<usize>,
}

/// Verifies the hypothesis made of the features `members` (indices into the correspondences
/// `before` → `after`, which hold every matched feature of the scene).
pub fn verify(
    members: &[usize],
    before: &[Point3<f64>],
    after: &[Point3<f64>],
    settings: &RigidSettings,
    seed: u64,
) -> Verdict {
    let own = |ps: &[Point3<f64>]| members.iter().map(|&k| ps[k]).collect::<Vec<_>>();
    // The motion's inliers index the members; keep them as indices of the correspondences.
    let motion = fit_motion(&own(before), &own(after), settings, seed).map(|m| Motion {
        inliers: m.inliers.iter().map(|&i| members[i]).collect(),
        ..m
    });
    let motion = match motion {
        Some(m) if m.significance(settings) >= 1.0 => m,
        motion => {
            let kept = members.to_vec();
            return Verdict {
                object: false,
                motion,
                kept,
                dropped: Vec::new(),
                added: Vec::new(),
            };
        }
    };
    let follows =
        |k: usize| (motion.transform * before[k] - after[k]).norm() <= settings.inlier_distance;
    let (kept, dropped): (Vec<usize>, Vec<usize>) = members.iter().partition(|&&k| follows(k));
    let is_member: std::collections::HashSet<usize> = members.iter().copied().collect();
    // A feature that stayed put also "follows" a motion that barely moves it: only features
    // that moved themselves are added.
    let added = (0..before.len())
        .filter(|k| !is_member.contains(k))
        .filter(|&k| follows(k) && (after[k] - before[k]).norm() > settings.inlier_distance)
        .collect();
    Verdict {
        object: true,
        motion: Some(motion),
        kept,
        dropped,
        added,
    }
}
