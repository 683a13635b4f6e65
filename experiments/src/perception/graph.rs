//! Patten et al.'s segmentation graph with uncertainty (sections IV-A, IV-C, IV-D, V-B).
//!
//! The points are cut into voxels of [`GraphSettings::voxel`]; each occupied voxel is a node
//! with its points' centroid, normal and curvature, and neighbouring voxels (26-connected) are
//! joined by an edge. An edge's weight is the product of Gaussian similarities of position,
//! normal and curvature (eq. 1–4, σ_p = 0.85 × the voxel size, σ_n = 0.45π, σ_c = 0.5), mixed
//! half and half with a static segmentation's verdict (eq. 5: 0.9 within one of its patches,
//! 0.1 across two). That weight is the likelihood of "same object"; the edge's probability
//! starts there and, after each push, is updated by Bayes' rule with the new graph's weight as
//! the likelihood and the old probability as the prior (eq. 8). A node keeps its history when
//! its points' motion takes it to a node of the new graph (eq. 6); an edge between nodes
//! without one starts from the change detection's prior (eq. 7, 11). Segments are the
//! components of the edges above [`GraphSettings::cut`].
//!
//! Where the paper's equations and text disagree we followed the text, as the text's claims
//! only hold that way:
//! - eq. 10 halves the normaliser, which would give a posterior of twice the likelihood under a
//!   uniform prior; the text says that case gives the likelihood itself, so the posterior is
//!   normalised over the two states.
//! - eq. 11 caps the change prior at 0.5 (`min(0.5, …)`), yet the text says that when both
//!   nodes changed by more than 0.5 the prior *is* the smaller change and the posterior rises
//!   above the likelihood; so the prior is the smaller change when that exceeds 0.5, else 0.5.
//! - the paper's third feature is curvature, as here; "colour" in our issue was a misreading.
//! - the early-stopping thresholds δ₂–δ₄ are "0.5" without a unit; spreads of distances are
//!   compared as a share of the pushed cluster's mean distance, which is what makes 0.5 mean
//!   something at every push length.

use super::{local_shape, LocalShape};
use nalgebra::{Point3, Vector3};
use std::collections::{BTreeMap, HashMap};

/// The parameters of the graph, named as in the paper.
#[derive(Clone, Debug, PartialEq)]
pub struct GraphSettings {
    /// The voxel size, in metres.
    pub voxel: f64,
    /// σ_p as a multiple of the voxel size: 0.85.
    pub sigma_p_voxels: f64,
    /// σ_n in radians: 0.45π.
    pub sigma_n: f64,
    /// σ_c: 0.5.
    pub sigma_c: f64,
    /// α, the geometry's share of an edge's weight: 0.5.
    pub alpha: f64,
    /// The static segmentation's verdict on an edge within one patch (0.9) and across (0.1).
    pub same_patch: f64,
    pub other_patch: f64,
    /// Edges more likely than this join one segment: 0.5.
    pub cut: f64,
    /// δ₁, how far the pushed cluster must move before it may stop, in voxels: 4.
    pub delta_1_voxels: f64,
    /// δ₂, δ₃, δ₄: 0.5 each (as shares of the cluster's mean distance; see the module doc).
    pub delta_2: f64,
    pub delta_3: f64,
    pub delta_4: f64,
}

impl Default for GraphSettings {
    fn default() -> GraphSettings {
        GraphSettings {
            voxel: 0.01,
            sigma_p_voxels: 0.85,
            sigma_n: 0.45 * std::f64::consts::PI,
            sigma_c: 0.5,
            alpha: 0.5,
            same_patch: 0.9,
            other_patch: 0.1,
            cut: 0.5,
            delta_1_voxels: 4.0,
            delta_2: 0.5,
            delta_3: 0.5,
            delta_4: 0.5,
        }
    }
}

/// A voxel of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub voxel: [i64; 3],
    /// Indices of the points in it.
    pub points: Vec<usize>,
    pub shape: LocalShape,
    /// The static segmentation's patch most of its points are in.
    pub patch: Option<usize>,
}

/// The graph: nodes, and for each edge (i < j) the probability that i and j are one object.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentationGraph {
    pub settings: GraphSettings,
    pub nodes: Vec<Node>,
    pub edges: BTreeMap<(usize, usize), f64>,
    /// Each point's node (none for a point in a voxel of fewer than 3 points).
    pub node_of: Vec<Option<usize>>,
}

impl SegmentationGraph {
    /// The graph of one view: `patches[k]` is point k's patch in a static segmentation (none:
    /// it has no verdict, and counts as another patch). Every edge starts from its weight
    /// (the posterior of a uniform prior).
    pub fn new(
        points: &[Point3<f64>],
        patches: &[Option<usize>],
        settings: GraphSettings,
    ) -> SegmentationGraph {
        let mut graph = SegmentationGraph::nodes_only(points, patches, settings);
        let pairs: Vec<(usize, usize)> = graph.adjacent_pairs();
        graph.edges = pairs
            .into_iter()
            .map(|(i, j)| ((i, j), graph.weight(i, j)))
            .collect();
        graph
    }

    fn nodes_only(
        points: &[Point3<f64>],
        patches: &[Option<usize>],
        settings: GraphSettings,
    ) -> SegmentationGraph {
        let mut by_voxel: BTreeMap<[i64; 3], Vec<usize>> = BTreeMap::new();
        for (k, p) in points.iter().enumerate() {
            let key = [p.x, p.y, p.z].map(|c| (c / settings.voxel).floor() as i64);
            by_voxel.entry(key).or_default().push(k);
        }
        let mut nodes = Vec::new();
        let mut node_of = vec![None; points.len()];
        for (voxel, members) in by_voxel {
            let member_points: Vec<Point3<f64>> = members.iter().map(|&k| points[k]).collect();
            let Some(shape) = local_shape(&member_points) else {
                continue;
            };
            let mut votes: HashMap<usize, usize> = HashMap::new();
            for &k in &members {
                if let Some(p) = patches.get(k).copied().flatten() {
                    *votes.entry(p).or_default() += 1;
                }
            }
            let patch = votes
                .into_iter()
                .max_by_key(|&(p, n)| (n, std::cmp::Reverse(p)))
                .map(|(p, _)| p);
            for &k in &members {
                node_of[k] = Some(nodes.len());
            }
            nodes.push(Node {
                voxel,
                points: members,
                shape,
                patch,
            });
        }
        SegmentationGraph {
            settings,
            nodes,
            edges: BTreeMap::new(),
            node_of,
        }
    }

    fn adjacent_pairs(&self) -> Vec<(usize, usize)> {
        let index: HashMap<[i64; 3], usize> = self
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.voxel, i))
            .collect();
        let mut pairs = Vec::new();
        for (i, node) in self.nodes.iter().enumerate() {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let key = [node.voxel[0] + dx, node.voxel[1] + dy, node.voxel[2] + dz];
                        if let Some(&j) = index.get(&key) {
                            if i < j {
                                pairs.push((i, j));
                            }
                        }
                    }
                }
            }
        }
        pairs
    }

    /// g (eq. 1–4): the geometric similarity of two local shapes.
    pub fn similarity(&self, a: &LocalShape, b: &LocalShape) -> f64 {
        let s = &self.settings;
        let sigma_p = s.sigma_p_voxels * s.voxel;
        let f_p = (-(a.centroid - b.centroid).norm_squared() / (2.0 * sigma_p * sigma_p)).exp();
        // Normals have no sign here (a voxel's spread has none), so the angle is at most 90°.
        let angle = a.normal.dot(&b.normal).abs().clamp(0.0, 1.0).acos();
        let f_n = (-(angle * angle) / (2.0 * s.sigma_n * s.sigma_n)).exp();
        let f_c = (-(a.curvature - b.curvature).powi(2) / (2.0 * s.sigma_c * s.sigma_c)).exp();
        f_p * f_n * f_c
    }

    /// w (eq. 5): geometry mixed with the static segmentation's verdict.
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        let s = &self.settings;
        let (a, b) = (&self.nodes[i], &self.nodes[j]);
        let verdict = match (a.patch, b.patch) {
            (Some(p), Some(q)) if p == q => s.same_patch,
            _ => s.other_patch,
        };
        s.alpha * self.similarity(&a.shape, &b.shape) + (1.0 - s.alpha) * verdict
    }

    /// The probability that the nodes are one object (none: not neighbours).
    pub fn probability(&self, i: usize, j: usize) -> Option<f64> {
        self.edges.get(&(i.min(j), i.max(j))).copied()
    }

    /// The graph of the view after a push, its edges updated by Bayes' rule.
    ///
    /// `displacement[k]` is how far point k of *this* graph's points moved in the push (from
    /// the flow), none where the flow lost it; `points` and `patches` are the new view's.
    pub fn after_push(
        &self,
        displacement: &[Option<Vector3<f64>>],
        points: &[Point3<f64>],
        patches: &[Option<usize>],
    ) -> SegmentationGraph {
        let mut next = SegmentationGraph::nodes_only(points, patches, self.settings.clone());
        let by_voxel: HashMap<[i64; 3], usize> = self
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.voxel, i))
            .collect();
        let history = self.landings(displacement, &next);
        let pairs = next.adjacent_pairs();
        let mut edges = BTreeMap::new();
        for (a, b) in pairs {
            let likelihood = next.weight(a, b);
            let prior = match self.inherited(&history, a, b) {
                Some(known) if known.is_empty() => 0.5,
                Some(known) => known.iter().sum::<f64>() / known.len() as f64,
                None => {
                    let change = |n: usize| self.change(&next.nodes[n], &by_voxel);
                    let least = change(a).min(change(b));
                    if least > 0.5 {
                        least
                    } else {
                        0.5
                    }
                }
            };
            edges.insert((a, b), bayes(prior, likelihood));
        }
        next.edges = edges;
        next
    }

    /// The graph of a later view of the same scene with nothing pushed in between (the view
    /// before the next action, after the arm went home): its nodes keep their history where
    /// their points' motion takes them (eq. 6, as after a push), and an edge whose two nodes
    /// both have one carries their probability over as it is. Nothing was pushed, so there is
    /// no new evidence and no Bayes step. The other edges start from their weight, as at a
    /// first look.
    pub fn carried(
        &self,
        displacement: &[Option<Vector3<f64>>],
        points: &[Point3<f64>],
        patches: &[Option<usize>],
    ) -> SegmentationGraph {
        let mut next = SegmentationGraph::new(points, patches, self.settings.clone());
        let history = self.landings(displacement, &next);
        for (&(a, b), p) in next.edges.iter_mut() {
            if let Some(known) = self.inherited(&history, a, b).filter(|k| !k.is_empty()) {
                *p = known.iter().sum::<f64>() / known.len() as f64;
            }
        }
        next
    }

    /// Eq. 6: each of this graph's nodes with a motion lands on the node of `next` nearest its
    /// moved centroid (within two voxels); each of `next`'s nodes with the nodes that landed
    /// on it.
    fn landings(
        &self,
        displacement: &[Option<Vector3<f64>>],
        next: &SegmentationGraph,
    ) -> HashMap<usize, Vec<usize>> {
        let reach = 2.0 * self.settings.voxel;
        let mut history: HashMap<usize, Vec<usize>> = HashMap::new();
        for (i, node) in self.nodes.iter().enumerate() {
            let moves: Vec<Vector3<f64>> = node
                .points
                .iter()
                .filter_map(|&k| displacement.get(k).copied().flatten())
                .collect();
            if moves.len() * 2 < node.points.len() {
                continue; // most of its points lost: no valid motion vector
            }
            let m = moves.iter().sum::<Vector3<f64>>() / moves.len() as f64;
            let moved = node.shape.centroid + m;
            let nearest = next
                .nodes
                .iter()
                .enumerate()
                .map(|(a, n)| ((n.shape.centroid - moved).norm(), a))
                .min_by(|x, y| x.0.total_cmp(&y.0));
            if let Some((distance, a)) = nearest {
                if distance <= reach {
                    history.entry(a).or_default().push(i);
                }
            }
        }
        history
    }

    /// The probabilities of this graph's edges between the nodes that landed on `a` and those
    /// that landed on `b`; `None` when either has no history.
    fn inherited(
        &self,
        history: &HashMap<usize, Vec<usize>>,
        a: usize,
        b: usize,
    ) -> Option<Vec<f64>> {
        let (from_a, from_b) = (history.get(&a)?, history.get(&b)?);
        Some(
            from_a
                .iter()
                .flat_map(|&i| {
                    from_b
                        .iter()
                        .filter_map(move |&j| self.probability(i, j).filter(|_| i != j))
                })
                .collect(),
        )
    }

    /// Δ (eq. 7): how much a new node differs from the old node of its voxel (1: none there).
    fn change(&self, node: &Node, by_voxel: &HashMap<[i64; 3], usize>) -> f64 {
        match by_voxel.get(&node.voxel) {
            Some(&old) => 1.0 - self.similarity(&node.shape, &self.nodes[old].shape),
            None => 1.0,
        }
    }

    /// Each node's segment: components of the edges above the cut, numbered from 0 in order of
    /// their first node.
    pub fn segments(&self) -> Vec<usize> {
        let joined = self
            .edges
            .iter()
            .filter(|(_, &p)| p > self.settings.cut)
            .map(|(&e, _)| e);
        join(self.nodes.len(), joined)
    }

    /// Each point's segment (none for a point in no node).
    pub fn point_segments(&self) -> Vec<Option<usize>> {
        let segments = self.segments();
        self.node_of
            .iter()
            .map(|n| n.map(|n| segments[n]))
            .collect()
    }

    /// H̄ of a cluster of nodes (eq. 12): the mean entropy of the edges from its nodes to nodes
    /// outside it (0 when it has none).
    pub fn boundary_entropy(&self, cluster: &[usize]) -> f64 {
        let inside: std::collections::HashSet<usize> = cluster.iter().copied().collect();
        let crossing: Vec<f64> = self
            .edges
            .iter()
            .filter(|((a, b), _)| inside.contains(a) != inside.contains(b))
            .map(|(_, &p)| entropy(p))
            .collect();
        if crossing.is_empty() {
            0.0
        } else {
            crossing.iter().sum::<f64>() / crossing.len() as f64
        }
    }
}

/// The components of `n` nodes joined by `pairs`: each node's component, numbered from 0 in
/// order of their first node (union-find).
pub fn join(n: usize, pairs: impl Iterator<Item = (usize, usize)>) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, j) in pairs {
        let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
        parent[ri.max(rj)] = ri.min(rj);
    }
    let mut number = HashMap::new();
    (0..n)
        .map(|i| {
            let r = root(&mut parent, i);
            let next = number.len();
            *number.entry(r).or_insert(next)
        })
        .collect()
}

/// The posterior of "same object" from a prior and a likelihood, normalised over both states.
pub fn bayes(prior: f64, likelihood: f64) -> f64 {
    let same = prior * likelihood;
    let other = (1.0 - prior) * (1.0 - likelihood);
    if same + other > 0.0 {
        same / (same + other)
    } else {
        0.5
    }
}

/// The binary entropy of a probability, in bits.
pub fn entropy(p: f64) -> f64 {
    let term = |q: f64| if q > 0.0 { -q * q.log2() } else { 0.0 };
    term(p) + term(1.0 - p)
}

/// Why a push may end early (eq. 16–18).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PushEnd {
    /// The cluster moved δ₁ and every neighbour moved with it.
    MovedTogether,
    /// A neighbour moved unlike the cluster.
    NeighbourDiffers,
    /// The cluster's own points moved unlike each other: it is splitting.
    ClusterSplits,
}

/// Patten's termination test during a push: `cluster` holds the distances the pushed cluster's
/// points have travelled since the push began, `neighbours` those of each neighbouring node's
/// points. `None`: go on pushing.
pub fn push_end(
    cluster: &[f64],
    neighbours: &[Vec<f64>],
    settings: &GraphSettings,
) -> Option<PushEnd> {
    if cluster.len() < 2 {
        return None;
    }
    let mean = cluster.iter().sum::<f64>() / cluster.len() as f64;
    if !(mean > 0.0) {
        return None;
    }
    // Eq. 14–15: spreads about the cluster's mean, as a share of it.
    let spread = |d: &[f64]| {
        if d.len() < 2 {
            return None;
        }
        Some(
            (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt()
                / mean,
        )
    };
    let neighbour_spreads: Vec<f64> = neighbours.iter().filter_map(|n| spread(n)).collect();
    let moved_far = mean > settings.delta_1_voxels * settings.voxel;
    if moved_far && neighbour_spreads.iter().any(|&s| s > settings.delta_3) {
        return Some(PushEnd::NeighbourDiffers);
    }
    if moved_far && spread(cluster).is_some_and(|s| s > settings.delta_4) {
        return Some(PushEnd::ClusterSplits);
    }
    if moved_far && neighbour_spreads.iter().all(|&s| s < settings.delta_2) {
        return Some(PushEnd::MovedTogether);
    }
    None
}
