//! Where to push (Patten et al., section V-A, and the comparisons of their section VI-B).
//!
//! - [`PushStrategy::Uncertainty`], Patten's: nodes joined by likely edges and with similar
//!   normals are clustered; each cluster proposes pushes at the median of its points in the
//!   directions orthogonal to its surface's normal (its points' main axis within the surface
//!   and the axis across it, each both ways: the paper's "two potential push vectors in the
//!   orthogonal directions to the normal"). Pushes into the table or up from it (a side
//!   face's vertical axis), out of reach, or with nowhere clear to come down are dropped. Each
//!   is scored by the mean entropy of the edges leaving its cluster divided by the sum of its
//!   costs (eq. 12): the distance to the pile's edge, the chord along the push to it, the
//!   distance to the hand, and the points in the push's way. The best score wins.
//! - [`PushStrategy::Concavity`]: into the most concave corner between neighbouring nodes.
//! - [`PushStrategy::SplittingPlane`]: the largest segment split in two (2-means), one half
//!   pushed along the plane between them.
//! - [`PushStrategy::Random`]: any of the uncertainty strategy's candidates, drawn from the seed.
//!
//! The paper's pile "circumference" is taken as the circle about the object points' centroid
//! through the farthest of them (seen from above); its cost terms mix metres and a count, as
//! eq. 12 does.

use super::graph::join;
use super::interactive::Segmentation;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A push the robot chose: the gripper comes down `approach` before `contact`, on the side it
/// pushes from, and moves on along `direction` (horizontal, unit) to `length` past it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Push {
    pub contact: Point3<f64>,
    pub direction: Vector3<f64>,
    pub length: f64,
    /// How far before the contact the gripper comes down (metres): clear of every object.
    pub approach: f64,
}

/// How a push is chosen (stored by these names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum PushStrategy {
    Uncertainty,
    Concavity,
    SplittingPlane,
    Random,
}

impl PushStrategy {
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// What the choice needs besides the segmentation.
#[derive(Clone, Debug, PartialEq)]
pub struct PushSettings {
    /// How far a push goes (metres): 10 cm, as Schiebener's.
    pub length: f64,
    /// The hand's position at rest, for the distance cost.
    pub hand: Point3<f64>,
    /// The arm's base and how far from it (horizontally) it reaches.
    pub base: Point3<f64>,
    pub reach: f64,
    /// Nodes with normals within this angle (degrees) and a likely edge are one cluster.
    pub cluster_normal_degrees: f64,
    /// A push whose horizontal share of the surface normal is below this is into the table.
    pub min_level: f64,
    /// Half the width of the corridor a push sweeps (metres), for the points in its way.
    pub corridor: f64,
    /// How far from any object point the approach must start (metres).
    pub clearance: f64,
}

impl Default for PushSettings {
    fn default() -> PushSettings {
        PushSettings {
            length: 0.1,
            hand: Point3::new(-0.3, 0.0, 0.4),
            base: Point3::new(-0.6, 0.0, 0.0),
            reach: 0.8,
            cluster_normal_degrees: 20.0,
            min_level: 0.5,
            corridor: 0.02,
            clearance: 0.015,
        }
    }
}

/// A candidate push and its score (higher is better; the uncertainty strategy's eq. 12).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub push: Push,
    pub score: f64,
}

/// The push `strategy` picks, or `None` when it finds none.
pub fn choose(
    strategy: PushStrategy,
    segmentation: &Segmentation,
    viewpoint: &Point3<f64>,
    settings: &PushSettings,
    seed: u64,
) -> Option<Push> {
    match strategy {
        PushStrategy::Uncertainty => best(candidates(segmentation, viewpoint, settings)),
        PushStrategy::Random => {
            let all = candidates(segmentation, viewpoint, settings);
            if all.is_empty() {
                return None;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            Some(all[rng.random_range(0..all.len())].push)
        }
        PushStrategy::Concavity => best(concavities(segmentation, viewpoint, settings)),
        PushStrategy::SplittingPlane => splitting_plane(segmentation, settings),
    }
}

fn best(candidates: Vec<Candidate>) -> Option<Push> {
    candidates
        .into_iter()
        .max_by(|a, b| a.score.total_cmp(&b.score))
        .map(|c| c.push)
}

/// A node's normal turned towards the viewpoint (visible surfaces face the eye).
fn outward(segmentation: &Segmentation, n: usize, viewpoint: &Point3<f64>) -> Vector3<f64> {
    let shape = &segmentation.graph.nodes[n].shape;
    if shape.normal.dot(&(viewpoint - shape.centroid)) < 0.0 {
        -shape.normal
    } else {
        shape.normal
    }
}

/// The pile seen from above: its centre and radius.
fn pile(segmentation: &Segmentation) -> Option<(Point3<f64>, f64)> {
    let points: Vec<Point3<f64>> = segmentation.object_points().collect();
    if points.is_empty() {
        return None;
    }
    let c = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    let centre = Point3::new(c.x, c.y, 0.0);
    let radius = points
        .iter()
        .map(|p| (p.xy() - centre.xy()).norm())
        .fold(0.0, f64::max);
    Some((centre, radius))
}

/// The push from `contact` along `direction` if it is possible: in reach, with a place before
/// the contact where the gripper can come down clear of every object (the nearest such place,
/// searched in 5 mm steps up to 15 cm back).
pub fn placed(
    segmentation: &Segmentation,
    contact: Point3<f64>,
    direction: Vector3<f64>,
    settings: &PushSettings,
) -> Option<Push> {
    let in_reach = |p: Point3<f64>| (p.xy() - settings.base.xy()).norm() <= settings.reach;
    if !in_reach(contact) || !in_reach(contact + direction * settings.length) {
        return None;
    }
    let table = segmentation.table_height();
    let standing: Vec<Point3<f64>> = segmentation
        .object_points()
        .filter(|p| p.z > table + 0.005)
        .collect();
    (0..=30)
        .map(|k| settings.clearance + 0.005 * k as f64)
        .find_map(|approach| {
            let start = contact - direction * approach;
            standing
                .iter()
                .all(|p| (p.xy() - start.xy()).norm() >= settings.clearance)
                .then_some(Push {
                    contact,
                    direction,
                    length: settings.length,
                    approach,
                })
        })
}

/// Eq. 12's costs of a push by `cluster` (node indices).
fn cost(
    segmentation: &Segmentation,
    cluster: &[usize],
    push: &Push,
    settings: &PushSettings,
) -> f64 {
    let Some((centre, radius)) = pile(segmentation) else {
        return f64::INFINITY;
    };
    let offset = push.contact.xy() - centre.xy();
    let d_c = (radius - offset.norm()).max(0.0);
    // The chord: where the ray from the contact along the push leaves the circle.
    let d = push.direction.xy();
    let (b, c) = (offset.dot(&d), offset.norm_squared() - radius * radius);
    let d_theta = (-b + (b * b - c).max(0.0).sqrt()).max(0.0);
    let d_m = (push.contact - settings.hand).norm();
    let inside: std::collections::HashSet<usize> = cluster
        .iter()
        .flat_map(|&n| segmentation.graph.nodes[n].points.iter().copied())
        .collect();
    let table = segmentation.table_height();
    let n_c = segmentation
        .objects
        .iter()
        .enumerate()
        .filter(|(k, _)| !inside.contains(k))
        .map(|(_, &k)| segmentation.points[k])
        .filter(|p| p.z > table + 0.01)
        .filter(|p| {
            let r = p.xy() - push.contact.xy();
            let along = r.dot(&d);
            along > 0.0 && along <= push.length && (r - d * along).norm() <= settings.corridor
        })
        .count() as f64;
    d_c + d_theta + d_m + n_c
}

/// Patten's candidates (section V-A1) scored by eq. 12.
pub fn candidates(
    segmentation: &Segmentation,
    viewpoint: &Point3<f64>,
    settings: &PushSettings,
) -> Vec<Candidate> {
    let graph = &segmentation.graph;
    let cos = settings.cluster_normal_degrees.to_radians().cos();
    let alike = |i: usize, j: usize| {
        graph.nodes[i]
            .shape
            .normal
            .dot(&graph.nodes[j].shape.normal)
            .abs()
            >= cos
    };
    let joined = graph
        .edges
        .iter()
        .filter(|(&(i, j), &p)| p > graph.settings.cut && alike(i, j))
        .map(|(&e, _)| e);
    let mut clusters: std::collections::BTreeMap<usize, Vec<usize>> =
        std::collections::BTreeMap::new();
    for (n, c) in join(graph.nodes.len(), joined).into_iter().enumerate() {
        clusters.entry(c).or_default().push(n);
    }
    let mut out = Vec::new();
    for cluster in clusters.values().filter(|c| c.len() >= 3) {
        let points: Vec<Point3<f64>> = cluster
            .iter()
            .flat_map(|&n| segmentation.node_points(n))
            .collect();
        let median = |axis: usize| {
            let mut v: Vec<f64> = points.iter().map(|p| p[axis]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let contact = Point3::new(median(0), median(1), median(2));
        let Some(normal) = cluster
            .iter()
            .map(|&n| outward(segmentation, n, viewpoint))
            .sum::<Vector3<f64>>()
            .try_normalize(1e-9)
        else {
            continue;
        };
        // The surface's two directions orthogonal to its normal: its points' main axis
        // within it, and the axis across that.
        let mut spread = nalgebra::Matrix3::zeros();
        for p in &points {
            let d = p - contact;
            let d = d - normal * d.dot(&normal);
            spread += d * d.transpose();
        }
        let eigen = nalgebra::SymmetricEigen::new(spread);
        let main = eigen
            .eigenvectors
            .column(eigen.eigenvalues.imax())
            .into_owned();
        let entropy = graph.boundary_entropy(cluster);
        for axis in [main, normal.cross(&main)] {
            let level = Vector3::new(axis.x, axis.y, 0.0);
            if !(level.norm() >= settings.min_level * axis.norm()) {
                continue; // into the table or up from it
            }
            let Some(level) = level.try_normalize(1e-9) else {
                continue;
            };
            for direction in [level, -level] {
                if let Some(push) = placed(segmentation, contact, direction, settings) {
                    let score = entropy / cost(segmentation, cluster, &push, settings).max(1e-9);
                    out.push(Candidate { push, score });
                }
            }
        }
    }
    out
}

/// Pushes into concave corners: for neighbouring nodes whose outward normals turn towards each
/// other, into the corner along their mean normal's level part; the sharper the corner, the
/// better.
pub fn concavities(
    segmentation: &Segmentation,
    viewpoint: &Point3<f64>,
    settings: &PushSettings,
) -> Vec<Candidate> {
    let graph = &segmentation.graph;
    let mut out = Vec::new();
    for &(i, j) in graph.edges.keys() {
        let (ni, nj) = (
            outward(segmentation, i, viewpoint),
            outward(segmentation, j, viewpoint),
        );
        let (pi, pj) = (graph.nodes[i].shape.centroid, graph.nodes[j].shape.centroid);
        let angle = ni.dot(&nj).clamp(-1.0, 1.0).acos();
        // Concave: moving from i to j, the normals turn towards each other.
        if (ni - nj).dot(&(pi - pj)) >= 0.0 || angle < 20f64.to_radians() {
            continue;
        }
        let Some(direction) = Vector3::new(-(ni + nj).x, -(ni + nj).y, 0.0).try_normalize(1e-9)
        else {
            continue;
        };
        let contact = Point3::from((pi.coords + pj.coords) / 2.0);
        if let Some(push) = placed(segmentation, contact, direction, settings) {
            out.push(Candidate { push, score: angle });
        }
    }
    out
}

/// The largest segment split by 2-means into halves; the half nearer the hand is pushed along
/// the plane between them, from its end.
pub fn splitting_plane(segmentation: &Segmentation, settings: &PushSettings) -> Option<Push> {
    let segments = segmentation.graph.segments();
    let mut sizes: std::collections::BTreeMap<usize, usize> = std::collections::BTreeMap::new();
    for &s in &segments {
        *sizes.entry(s).or_default() += 1;
    }
    let (&largest, _) = sizes
        .iter()
        .max_by_key(|&(&s, &n)| (n, std::cmp::Reverse(s)))?;
    let nodes: Vec<Point3<f64>> = (0..segments.len())
        .filter(|&n| segments[n] == largest)
        .map(|n| segmentation.graph.nodes[n].shape.centroid)
        .collect();
    let all: Vec<usize> = (0..nodes.len()).collect();
    let halves = super::clusters::two_means(&nodes, &all)?;
    let centre = |h: &[usize]| {
        Point3::from(h.iter().map(|&k| nodes[k].coords).sum::<Vector3<f64>>() / h.len() as f64)
    };
    let (a, b) = (centre(&halves.0), centre(&halves.1));
    let across = Vector3::new(b.x - a.x, b.y - a.y, 0.0).try_normalize(1e-9)?;
    let along = Vector3::z().cross(&across);
    let near = if (a - settings.hand).norm() <= (b - settings.hand).norm() {
        (a, &halves.0)
    } else {
        (b, &halves.1)
    };
    let extent = near
        .1
        .iter()
        .map(|&k| (nodes[k] - near.0).dot(&along).abs())
        .fold(0.0, f64::max);
    [along, -along].into_iter().find_map(|direction| {
        placed(
            segmentation,
            near.0 - direction * extent,
            direction,
            settings,
        )
    })
}
