//! Object hypotheses from a cloud of 3-D points (Schiebener et al., section III-A).
//!
//! The intuition of the paper: points of one object lie on a partly smooth surface and close
//! together. So RANSAC searches the points for planes, spheres and cylinders at once; the shape
//! with the most points is kept and its points removed, and the search repeats on what is left
//! while a shape still has [`ShapeSettings::min_points`] (12 in the paper). x-means then splits
//! each shape's points, so that one plane across two touching boxes does not become one
//! hypothesis, and clusters x-means finds among the leftover points are hypotheses too when
//! they are compact (objects with irregular surfaces but enough features).
//!
//! The table is removed before any of that: the largest plane whose normal is within
//! [`ShapeSettings::table_tilt_degrees`] of the world's z axis, and every point below it.
//!
//! Spheres and cylinders need normals: a point's normal is the direction of least spread of
//! its nearest neighbours. An inlier of a shape is near its surface *and* has a normal near the
//! surface's there (as PCL's RANSAC with normals does); the paper defers these details to its
//! references, so the tolerances are ours, named in [`ShapeSettings`].

use super::clusters::{centroid, components, xmeans, Neighbours};
use super::local_shape;
use nalgebra::{Matrix4, Point3, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The parameters of hypothesis generation.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeSettings {
    /// A shape (or a leftover cluster) with fewer points is not a hypothesis: 12 in the paper.
    pub min_points: usize,
    /// How far from a shape's surface an inlier may be, in metres.
    pub inlier_distance: f64,
    /// How far a point's normal may turn from a sphere's or cylinder's, in degrees.
    pub normal_tolerance_degrees: f64,
    /// How far a point's normal may turn from a plane's, in degrees: wider, because a point's
    /// normal bends towards 45° near a face's edge (its neighbours lie on two faces), and a
    /// narrow test would cut every face down to its middle.
    pub plane_normal_tolerance_degrees: f64,
    /// RANSAC draws per shape kind and round.
    pub iterations: usize,
    /// A draw's other points are within this distance of its first (metres; NAPSAC's local
    /// sampling): an object's points are near each other, so a small surface among many
    /// points is drawn often, where uniform draws of three would rarely land on it.
    pub sample_radius: f64,
    /// The same for the table's plane. Sparse points (stereo features, which find the table's
    /// texture only at its pattern's corners, 10 cm apart) need it unbounded, or the densest
    /// level plane, the objects' tops, is taken for the table.
    pub table_sample_radius: f64,
    /// The table is the largest plane within this angle of horizontal...
    pub table_tilt_degrees: f64,
    /// ...with at most this share of the points more than `inlier_distance` below it (a
    /// table has nothing under it). Where objects are large in view, their tops can hold more
    /// points than the table does, and only this tells them apart; 1 turns the test off.
    pub table_max_below: f64,
    /// Neighbours a point's normal is estimated from.
    pub normal_neighbours: usize,
    /// Spheres and cylinders outside this range of radii (metres) are not objects.
    pub radius_range: (f64, f64),
    /// A leftover cluster is a hypothesis when its points' RMS distance from their centroid is
    /// at most this (metres).
    pub compact_radius: f64,
    /// A sphere or cylinder whose inliers' normals span less than this angle (degrees) is a
    /// plane seen through a curved model's extra freedom, and is refused.
    pub min_arc_degrees: f64,
    /// How a shape's points (and the leftovers) are split into clusters.
    pub clustering: Clustering,
}

/// How points are split into clusters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Clustering {
    /// x-means (the paper's). Its spherical Gaussians split any evenly spread patch once it has
    /// enough points, so a large flat face comes out in several hypotheses (pure ones, which
    /// verification by pushing then merges).
    XMeans,
    /// Connected components: points closer than `gap` (metres) are one cluster.
    Euclidean { gap: f64 },
}

impl Default for ShapeSettings {
    fn default() -> ShapeSettings {
        ShapeSettings {
            min_points: 12,
            inlier_distance: 0.004,
            normal_tolerance_degrees: 30.0,
            plane_normal_tolerance_degrees: 50.0,
            iterations: 400,
            sample_radius: 0.05,
            table_sample_radius: 0.05,
            table_tilt_degrees: 10.0,
            table_max_below: 1.0,
            normal_neighbours: 10,
            radius_range: (0.01, 0.15),
            compact_radius: 0.05,
            min_arc_degrees: 40.0,
            clustering: Clustering::XMeans,
        }
    }
}

impl ShapeSettings {
    /// For points triangulated from the two eyes' features: sparser and noisier than a depth
    /// camera's (a few millimetres at half a metre, more where a match is slightly off), so
    /// inliers may be farther from a surface; the table's samples are drawn from anywhere, it
    /// must be within 3° of level (else a plane tilted through the noise and the objects' feet
    /// wins), and nothing may stand under it.
    pub fn stereo() -> ShapeSettings {
        ShapeSettings {
            inlier_distance: 0.008,
            table_sample_radius: f64::INFINITY,
            table_tilt_degrees: 3.0,
            table_max_below: 0.05,
            ..ShapeSettings::default()
        }
    }
}

/// A fitted surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    Plane {
        point: Point3<f64>,
        normal: Vector3<f64>,
    },
    Sphere {
        centre: Point3<f64>,
        radius: f64,
    },
    Cylinder {
        point: Point3<f64>,
        axis: Vector3<f64>,
        radius: f64,
    },
}

impl Surface {
    /// The distance from a point to the surface.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        match *self {
            Surface::Plane { point, normal } => (p - point).dot(&normal).abs(),
            Surface::Sphere { centre, radius } => ((p - centre).norm() - radius).abs(),
            Surface::Cylinder {
                point,
                axis,
                radius,
            } => (radial(p, &point, &axis).norm() - radius).abs(),
        }
    }

    /// The surface's unit normal at the point nearest `p` (up to sign).
    pub fn normal_at(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        match *self {
            Surface::Plane { normal, .. } => Some(normal),
            Surface::Sphere { centre, .. } => (p - centre).try_normalize(1e-12),
            Surface::Cylinder { point, axis, .. } => radial(p, &point, &axis).try_normalize(1e-12),
        }
    }

    pub fn kind(&self) -> HypothesisSource {
        match self {
            Surface::Plane { .. } => HypothesisSource::Plane,
            Surface::Sphere { .. } => HypothesisSource::Sphere,
            Surface::Cylinder { .. } => HypothesisSource::Cylinder,
        }
    }
}

/// The component of `p − point` perpendicular to the unit `axis`.
fn radial(p: &Point3<f64>, point: &Point3<f64>, axis: &Vector3<f64>) -> Vector3<f64> {
    let d = p - point;
    d - axis * d.dot(axis)
}

/// Where a hypothesis came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HypothesisSource {
    Plane,
    Sphere,
    Cylinder,
    /// A compact cluster of the points no shape took.
    Cluster,
}

/// A candidate object: indices into the points it was found in.
#[derive(Clone, Debug, PartialEq)]
pub struct Hypothesis {
    pub points: Vec<usize>,
    pub source: HypothesisSource,
    /// The surface it lies on (none for a cluster).
    pub surface: Option<Surface>,
}

/// What [`hypotheses`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Hypotheses {
    /// The table's plane, if one was found, and the points removed with it (on it or below).
    pub table: Option<Surface>,
    pub table_points: Vec<usize>,
    pub hypotheses: Vec<Hypothesis>,
}

/// Schiebener's hypothesis generation over `points` (world frame, z up), its RANSAC draws from
/// `seed`.
pub fn hypotheses(points: &[Point3<f64>], settings: &ShapeSettings, seed: u64) -> Hypotheses {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normals = estimate_normals(points, settings.normal_neighbours);
    let (table, table_points, mut remaining) = find_table(points, &normals, settings, &mut rng);

    let mut found = Vec::new();
    loop {
        let best = [
            SurfaceKind::Plane,
            SurfaceKind::Sphere,
            SurfaceKind::Cylinder,
        ]
        .into_iter()
        .filter_map(|kind| {
            fit(
                kind,
                points,
                &normals,
                &remaining,
                settings,
                &mut rng,
                |_| true,
            )
        })
        .max_by_key(|(_, inliers)| inliers.len());
        let Some((surface, inliers)) =
            best.filter(|(_, inliers)| inliers.len() >= settings.min_points)
        else {
            break;
        };
        let taken: std::collections::HashSet<usize> = inliers.iter().copied().collect();
        remaining.retain(|i| !taken.contains(i));
        for cluster in clusters(points, &inliers, settings) {
            if cluster.len() >= settings.min_points {
                found.push(Hypothesis {
                    points: cluster,
                    source: surface.kind(),
                    surface: Some(surface),
                });
            }
        }
    }
    for cluster in clusters(points, &remaining, settings) {
        if cluster.len() >= settings.min_points
            && rms_radius(points, &cluster) <= settings.compact_radius
        {
            found.push(Hypothesis {
                points: cluster,
                source: HypothesisSource::Cluster,
                surface: None,
            });
        }
    }
    Hypotheses {
        table,
        table_points,
        hypotheses: found,
    }
}

fn clusters(
    points: &[Point3<f64>],
    indices: &[usize],
    settings: &ShapeSettings,
) -> Vec<Vec<usize>> {
    match settings.clustering {
        Clustering::XMeans => xmeans(points, indices, settings.min_points),
        Clustering::Euclidean { gap } => components(points, indices, gap),
    }
}

/// The table alone: its plane and the points removed with it (on it or below), as
/// [`hypotheses`] finds it first, with the same draws for the same seed.
pub fn table(
    points: &[Point3<f64>],
    settings: &ShapeSettings,
    seed: u64,
) -> (Option<Surface>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normals = estimate_normals(points, settings.normal_neighbours);
    let (surface, removed, _) = find_table(points, &normals, settings, &mut rng);
    (surface, removed)
}

/// The largest level plane (its normal turned up), the points removed with it, and the rest.
fn find_table(
    points: &[Point3<f64>],
    normals: &[Option<Vector3<f64>>],
    settings: &ShapeSettings,
    rng: &mut ChaCha8Rng,
) -> (Option<Surface>, Vec<usize>, Vec<usize>) {
    let all: Vec<usize> = (0..points.len()).collect();
    let cos_tilt = settings.table_tilt_degrees.to_radians().cos();
    let level = |s: &Surface| match s {
        Surface::Plane { point, normal } if normal.z.abs() >= cos_tilt => {
            let up = if normal.z < 0.0 { -normal } else { *normal };
            let below = points
                .iter()
                .filter(|p| (*p - point).dot(&up) < -settings.inlier_distance)
                .count();
            below as f64 <= settings.table_max_below * points.len() as f64
        }
        _ => false,
    };
    let found = fit(
        SurfaceKind::Plane,
        points,
        normals,
        &all,
        &ShapeSettings {
            sample_radius: settings.table_sample_radius,
            ..settings.clone()
        },
        rng,
        level,
    );
    let Some((Surface::Plane { point, normal }, inliers)) =
        found.filter(|(_, inliers)| inliers.len() >= settings.min_points)
    else {
        return (None, Vec::new(), all);
    };
    let up = if normal.z < 0.0 { -normal } else { normal };
    let on: std::collections::HashSet<usize> = inliers.into_iter().collect();
    let (gone, kept): (Vec<usize>, Vec<usize>) = all.iter().partition(|&&i| {
        on.contains(&i) || (points[i] - point).dot(&up) < settings.inlier_distance
    });
    (Some(Surface::Plane { point, normal: up }), gone, kept)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum SurfaceKind {
    Plane,
    Sphere,
    Cylinder,
}

/// Each point's normal from its `k` nearest neighbours (itself included); `None` where they
/// are too few or collinear.
pub fn estimate_normals(points: &[Point3<f64>], k: usize) -> Vec<Option<Vector3<f64>>> {
    let all: Vec<usize> = (0..points.len()).collect();
    let neighbours = Neighbours::new(points, &all);
    let k = k.max(3);
    points
        .iter()
        .map(|p| {
            let near: Vec<Point3<f64>> = neighbours
                .nearest(p, k)
                .into_iter()
                .map(|j| points[j])
                .collect();
            if near.len() < 3 {
                return None;
            }
            local_shape(&near).map(|s| s.normal)
        })
        .collect()
}

/// The best shape of one kind among `candidates` by RANSAC, with its inliers; `accept` may
/// refuse a model (the table must be level).
fn fit(
    kind: SurfaceKind,
    points: &[Point3<f64>],
    normals: &[Option<Vector3<f64>>],
    candidates: &[usize],
    settings: &ShapeSettings,
    rng: &mut ChaCha8Rng,
    accept: impl Fn(&Surface) -> bool,
) -> Option<(Surface, Vec<usize>)> {
    let needed = match kind {
        SurfaceKind::Plane => 3,
        SurfaceKind::Sphere => 4,
        SurfaceKind::Cylinder => 2,
    };
    if candidates.len() < needed.max(settings.min_points) {
        return None;
    }
    let cos_normal = match kind {
        SurfaceKind::Plane => settings.plane_normal_tolerance_degrees,
        _ => settings.normal_tolerance_degrees,
    }
    .to_radians()
    .cos();
    let mut best: Option<(Surface, Vec<usize>)> = None;
    for _ in 0..settings.iterations {
        let mut sample = [0usize; 4];
        sample[0] = candidates[rng.random_range(0..candidates.len())];
        let near: Vec<usize> = candidates
            .iter()
            .copied()
            .filter(|&i| {
                i != sample[0] && (points[i] - points[sample[0]]).norm() <= settings.sample_radius
            })
            .collect();
        if near.len() < needed - 1 {
            continue;
        }
        for slot in sample.iter_mut().take(needed).skip(1) {
            *slot = near[rng.random_range(0..near.len())];
        }
        let sample = &sample[..needed];
        let model = match kind {
            SurfaceKind::Plane => {
                plane_through(points[sample[0]], points[sample[1]], points[sample[2]])
            }
            SurfaceKind::Sphere => sphere_through(sample.iter().map(|&i| points[i])),
            SurfaceKind::Cylinder => match (normals[sample[0]], normals[sample[1]]) {
                (Some(n0), Some(n1)) => {
                    cylinder_through(points[sample[0]], n0, points[sample[1]], n1)
                }
                _ => None,
            },
        };
        let Some(model) = model else { continue };
        if let Surface::Sphere { radius, .. } | Surface::Cylinder { radius, .. } = model {
            if radius < settings.radius_range.0 || radius > settings.radius_range.1 {
                continue;
            }
        }
        if !accept(&model) {
            continue;
        }
        let inliers: Vec<usize> = candidates
            .iter()
            .copied()
            .filter(|&i| {
                model.distance(&points[i]) <= settings.inlier_distance
                    && match (normals[i], model.normal_at(&points[i])) {
                        (Some(n), Some(m)) => n.dot(&m).abs() >= cos_normal,
                        _ => false,
                    }
            })
            .collect();
        if kind != SurfaceKind::Plane
            && arc_degrees(&model, points, &inliers) < settings.min_arc_degrees
        {
            continue;
        }
        if best.as_ref().is_none_or(|(_, b)| inliers.len() > b.len()) {
            best = Some((model, inliers));
        }
    }
    best
}

/// How widely a curved surface's normals at `inliers` spread: twice the largest angle from
/// their mean direction, in degrees.
fn arc_degrees(model: &Surface, points: &[Point3<f64>], inliers: &[usize]) -> f64 {
    let normals: Vec<Vector3<f64>> = inliers
        .iter()
        .filter_map(|&i| model.normal_at(&points[i]))
        .collect();
    let Some(mean) = normals.iter().sum::<Vector3<f64>>().try_normalize(1e-12) else {
        return 0.0;
    };
    2.0 * normals
        .iter()
        .map(|n| n.dot(&mean).clamp(-1.0, 1.0).acos())
        .fold(0.0, f64::max)
        .to_degrees()
}

fn plane_through(a: Point3<f64>, b: Point3<f64>, c: Point3<f64>) -> Option<Surface> {
    let normal = (b - a).cross(&(c - a)).try_normalize(1e-12)?;
    Some(Surface::Plane { point: a, normal })
}

/// The sphere through four points: x² + y² + z² + Dx + Ey + Fz + G = 0, solved linearly.
fn sphere_through(points: impl Iterator<Item = Point3<f64>>) -> Option<Surface> {
    let mut a = Matrix4::zeros();
    let mut b = Vector4::zeros();
    for (row, p) in points.enumerate() {
        a[(row, 0)] = p.x;
        a[(row, 1)] = p.y;
        a[(row, 2)] = p.z;
        a[(row, 3)] = 1.0;
        b[row] = -(p.coords.norm_squared());
    }
    let x = a.lu().solve(&b)?;
    let centre = Point3::new(-x[0] / 2.0, -x[1] / 2.0, -x[2] / 2.0);
    let r2 = centre.coords.norm_squared() - x[3];
    (r2 > 0.0 && r2.is_finite()).then(|| Surface::Sphere {
        centre,
        radius: r2.sqrt(),
    })
}

/// The cylinder whose surface has these two points with these normals: the axis is
/// perpendicular to both normals, and both normal lines meet it.
fn cylinder_through(
    p0: Point3<f64>,
    n0: Vector3<f64>,
    p1: Point3<f64>,
    n1: Vector3<f64>,
) -> Option<Surface> {
    let axis = n0.cross(&n1).try_normalize(1e-3)?;
    // The closest points of the lines p0 + s·n0 and p1 + t·n1.
    let w = p0 - p1;
    let (a, b, c, d, e) = (
        n0.dot(&n0),
        n0.dot(&n1),
        n1.dot(&n1),
        n0.dot(&w),
        n1.dot(&w),
    );
    let denominator = a * c - b * b;
    if denominator.abs() < 1e-12 {
        return None;
    }
    let s = (b * e - c * d) / denominator;
    let t = (a * e - b * d) / denominator;
    let point = Point3::from(((p0 + n0 * s).coords + (p1 + n1 * t).coords) / 2.0);
    let radius = radial(&p0, &point, &axis).norm();
    Some(Surface::Cylinder {
        point,
        axis,
        radius,
    })
}

fn rms_radius(points: &[Point3<f64>], cluster: &[usize]) -> f64 {
    let centre = centroid(points, cluster);
    (cluster
        .iter()
        .map(|&i| (points[i] - centre).norm_squared())
        .sum::<f64>()
        / cluster.len() as f64)
        .sqrt()
}
