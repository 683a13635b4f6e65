//! Splitting points into clusters: x-means, as Schiebener et al. split each shape's points (and
//! what no shape took) so that one surface across two touching objects is not one hypothesis;
//! and connected components by a distance gap, the alternative [`super::shapes::Clustering`]
//! names.

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use nalgebra::{Point3, Vector3};
use std::num::NonZero;

/// A k-d tree (kiddo's) over some of the points, for the neighbour queries that would
/// otherwise compare every point with every other.
pub struct Neighbours {
    tree: Option<ImmutableKdTree<f64, u32, 3, 32>>,
    /// The tree's items are positions in this list of indices into the points.
    indices: Vec<usize>,
}

impl Neighbours {
    pub fn new(points: &[Point3<f64>], indices: &[usize]) -> Neighbours {
        let coordinates: Vec<[f64; 3]> = indices
            .iter()
            .map(|&i| [points[i].x, points[i].y, points[i].z])
            .collect();
        let tree = (!coordinates.is_empty()).then(|| ImmutableKdTree::new_from_slice(&coordinates));
        Neighbours {
            tree,
            indices: indices.to_vec(),
        }
    }

    /// The `k` nearest of the points to `p` (itself included when it is one), nearest first.
    pub fn nearest(&self, p: &Point3<f64>, k: usize) -> Vec<usize> {
        let (Some(tree), Some(k)) = (&self.tree, NonZero::new(k)) else {
            return Vec::new();
        };
        let mut found = tree.nearest_n::<SquaredEuclidean>(&[p.x, p.y, p.z], k);
        found.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.item.cmp(&b.item)));
        found
            .into_iter()
            .map(|n| self.indices[n.item as usize])
            .collect()
    }

    /// The points within `radius` of `p`, in increasing order of index.
    pub fn within(&self, p: &Point3<f64>, radius: f64) -> Vec<usize> {
        let Some(tree) = &self.tree else {
            return Vec::new();
        };
        let mut found: Vec<usize> = tree
            .within_unsorted::<SquaredEuclidean>(&[p.x, p.y, p.z], radius * radius)
            .into_iter()
            .map(|n| self.indices[n.item as usize])
            .collect();
        found.sort_unstable();
        found
    }
}

/// The connected components of `indices` with an edge between points closer than `gap`, each
/// sorted, in order of their first point.
pub fn components(points: &[Point3<f64>], indices: &[usize], gap: f64) -> Vec<Vec<usize>> {
    let neighbours = Neighbours::new(points, indices);
    let mut seen: std::collections::HashSet<usize> = std::collections::HashSet::new();
    let mut found = Vec::new();
    for &start in indices {
        if !seen.insert(start) {
            continue;
        }
        let mut component = vec![start];
        let mut stack = vec![start];
        while let Some(a) = stack.pop() {
            for b in neighbours.within(&points[a], gap) {
                if (points[a] - points[b]).norm() < gap && seen.insert(b) {
                    component.push(b);
                    stack.push(b);
                }
            }
        }
        component.sort_unstable();
        found.push(component);
    }
    found.sort();
    found
}

/// x-means (Pelleg and Moore): 2-means splits of each cluster, kept while the split's Bayesian
/// information criterion beats the cluster's and one half keeps `min_points` (so stray points
/// can be split off a cluster, but a patch is not split into pieces too small to be anything).
/// Deterministic: a split starts from the point farthest from the centroid and the point
/// farthest from that.
pub fn xmeans(points: &[Point3<f64>], indices: &[usize], min_points: usize) -> Vec<Vec<usize>> {
    let mut done = Vec::new();
    let mut open = vec![indices.to_vec()];
    while let Some(cluster) = open.pop() {
        match two_means(points, &cluster) {
            Some((left, right))
                if left.len().max(right.len()) >= min_points
                    && bic(points, &[&left, &right]) > bic(points, &[&cluster]) =>
            {
                open.push(left);
                open.push(right);
            }
            _ => done.push(cluster),
        }
    }
    // In order of each cluster's first point, so the result does not depend on the split order.
    for cluster in &mut done {
        cluster.sort_unstable();
    }
    done.sort();
    done
}

/// 2-means on a cluster (Lloyd's iterations from two far-apart points).
pub(super) fn two_means(
    points: &[Point3<f64>],
    cluster: &[usize],
) -> Option<(Vec<usize>, Vec<usize>)> {
    if cluster.len() < 2 {
        return None;
    }
    let centre = centroid(points, cluster);
    let far = |from: Point3<f64>| {
        cluster.iter().copied().max_by(|&a, &b| {
            (points[a] - from)
                .norm_squared()
                .total_cmp(&(points[b] - from).norm_squared())
        })
    };
    let a = far(centre)?;
    let b = far(points[a])?;
    let (mut ca, mut cb) = (points[a], points[b]);
    if ca == cb {
        return None;
    }
    let mut assignment = Vec::new();
    for _ in 0..50 {
        let next: Vec<bool> = cluster
            .iter()
            .map(|&i| (points[i] - ca).norm_squared() <= (points[i] - cb).norm_squared())
            .collect();
        if next == assignment {
            break;
        }
        assignment = next;
        let (left, right) = halves(cluster, &assignment);
        if left.is_empty() || right.is_empty() {
            return None;
        }
        ca = centroid(points, &left);
        cb = centroid(points, &right);
    }
    Some(halves(cluster, &assignment))
}

/// Pelleg and Moore's BIC of a spherical-Gaussian mixture with one component per cluster.
/// The variance has a floor of (1 mm)², so a cluster of coincident points scores finitely.
fn bic(points: &[Point3<f64>], clusters: &[&Vec<usize>]) -> f64 {
    const DIMENSIONS: f64 = 3.0;
    let r: f64 = clusters.iter().map(|c| c.len() as f64).sum();
    let k = clusters.len() as f64;
    if r <= k {
        return f64::NEG_INFINITY;
    }
    let squares: f64 = clusters
        .iter()
        .map(|c| {
            let m = centroid(points, c);
            c.iter()
                .map(|&i| (points[i] - m).norm_squared())
                .sum::<f64>()
        })
        .sum();
    let variance = (squares / (DIMENSIONS * (r - k))).max(1e-6);
    // Each point: log(share of its cluster) + log N(x; centroid, variance·I).
    let log_likelihood = clusters
        .iter()
        .map(|c| c.len() as f64 * (c.len() as f64 / r).ln())
        .sum::<f64>()
        - r * DIMENSIONS / 2.0 * (2.0 * std::f64::consts::PI * variance).ln()
        - squares / (2.0 * variance);
    let parameters = (k - 1.0) + DIMENSIONS * k + 1.0;
    log_likelihood - parameters / 2.0 * r.ln()
}

fn halves(cluster: &[usize], left: &[bool]) -> (Vec<usize>, Vec<usize>) {
    let (l, r): (Vec<(usize, bool)>, Vec<(usize, bool)>) = cluster
        .iter()
        .copied()
        .zip(left.iter().copied())
        .partition(|&(_, l)| l);
    (
        l.into_iter().map(|(i, _)| i).collect(),
        r.into_iter().map(|(i, _)| i).collect(),
    )
}

/// The mean of the points `cluster` names (the origin for none).
pub(super) fn centroid(points: &[Point3<f64>], cluster: &[usize]) -> Point3<f64> {
    Point3::from(
        cluster
            .iter()
            .map(|&i| points[i].coords)
            .sum::<Vector3<f64>>()
            / cluster.len().max(1) as f64,
    )
}
