//! Interactive segmentation of one view's points (Patten et al., section IV as a whole): the
//! table is removed, what is left is cut into a static segmentation (connected components:
//! touching objects come out as one, the failure pushing is for), and that is the prior of a
//! [`SegmentationGraph`] that each push then updates.

use super::clusters::components;
use super::graph::{push_end, GraphSettings, PushEnd, SegmentationGraph};
use super::shapes::{table, ShapeSettings, Surface};
use nalgebra::{Point3, Vector3};

/// The settings of interactive segmentation.
#[derive(Clone, Debug, PartialEq)]
pub struct InteractiveSettings {
    pub graph: GraphSettings,
    /// How the table is found (its RANSAC): only the table's part of hypothesis generation is
    /// used here.
    pub shapes: ShapeSettings,
    /// Points nearer than this (metres) are one static patch.
    pub static_gap: f64,
    /// While a push is watched ([`PushWatch`]), a point whose height changed by more than
    /// this (metres) was hidden, not moved: a pushed object slides on the table...
    pub watch_max_rise: f64,
    /// ...as was one whose flow ends this near the hand (metres): the hand passing between
    /// the point and the eye.
    pub watch_hand_radius: f64,
}

impl Default for InteractiveSettings {
    fn default() -> InteractiveSettings {
        InteractiveSettings {
            graph: GraphSettings::default(),
            shapes: ShapeSettings {
                iterations: 300,
                ..ShapeSettings::default()
            },
            static_gap: 0.012,
            watch_max_rise: 0.015,
            watch_hand_radius: 0.06,
        }
    }
}

/// A view's points, which of them are the table, and the graph over the rest.
#[derive(Clone, Debug)]
pub struct Segmentation {
    pub settings: InteractiveSettings,
    /// The view's points (all of them, the table's too).
    pub points: Vec<Point3<f64>>,
    /// The indices of the points that are not the table: the graph's points, in its order.
    pub objects: Vec<usize>,
    pub graph: SegmentationGraph,
    /// The table's plane, where found.
    pub table: Option<Surface>,
}

impl Segmentation {
    /// The first look: no history, every edge from its weight.
    pub fn first_look(
        points: Vec<Point3<f64>>,
        settings: InteractiveSettings,
        seed: u64,
    ) -> Segmentation {
        let (table, objects, kept, patches) = prepare(&points, &settings, seed);
        let graph = SegmentationGraph::new(&kept, &patches, settings.graph.clone());
        Segmentation {
            settings,
            points,
            objects,
            graph,
            table,
        }
    }

    /// The view after a push: `displacement[k]` is how point k of *this* view moved (from the
    /// flow; none where it was lost), `points` the new view's.
    pub fn after_push(
        &self,
        displacement: &[Option<Vector3<f64>>],
        points: Vec<Point3<f64>>,
        seed: u64,
    ) -> Segmentation {
        self.next_view(displacement, points, seed, SegmentationGraph::after_push)
    }

    /// A later view of the same scene with nothing pushed in between (the view before the
    /// next push): the graph's history carried over to its points
    /// ([`SegmentationGraph::carried`]); `displacement` as for [`Segmentation::after_push`].
    pub fn carried(
        &self,
        displacement: &[Option<Vector3<f64>>],
        points: Vec<Point3<f64>>,
        seed: u64,
    ) -> Segmentation {
        self.next_view(displacement, points, seed, SegmentationGraph::carried)
    }

    /// The next view's segmentation: its table removed, and `graph` (after a push, or carried)
    /// from this one's with each of this view's points' motion.
    fn next_view(
        &self,
        displacement: &[Option<Vector3<f64>>],
        points: Vec<Point3<f64>>,
        seed: u64,
        graph: impl Fn(
            &SegmentationGraph,
            &[Option<Vector3<f64>>],
            &[Point3<f64>],
            &[Option<usize>],
        ) -> SegmentationGraph,
    ) -> Segmentation {
        let (table, objects, kept, patches) = prepare(&points, &self.settings, seed);
        let moved: Vec<Option<Vector3<f64>>> = self
            .objects
            .iter()
            .map(|&k| displacement.get(k).copied().flatten())
            .collect();
        let graph = graph(&self.graph, &moved, &kept, &patches);
        Segmentation {
            settings: self.settings.clone(),
            points,
            objects,
            graph,
            table,
        }
    }

    /// Each of the view's points' segment (none for the table and for points in no node).
    pub fn point_segments(&self) -> Vec<Option<usize>> {
        let mut out = vec![None; self.points.len()];
        for (&k, s) in self.objects.iter().zip(self.graph.point_segments()) {
            out[k] = s;
        }
        out
    }

    /// The points of the graph's node `n`, as world points.
    pub fn node_points(&self, n: usize) -> impl Iterator<Item = Point3<f64>> + '_ {
        self.graph.nodes[n]
            .points
            .iter()
            .map(|&k| self.points[self.objects[k]])
    }

    /// The points that are not the table.
    pub fn object_points(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        self.objects.iter().map(|&k| self.points[k])
    }

    /// What Patten's rules for ending a push watch when the push is at `contact`: the segment
    /// of the node nearest it (the pushed cluster) and the nodes that border it. `None` when
    /// the view has no nodes.
    pub fn push_watch(&self, contact: &Point3<f64>) -> Option<PushWatch> {
        let nodes = &self.graph.nodes;
        let nearest = (0..nodes.len()).min_by(|&a, &b| {
            let d = |n: usize| (nodes[n].shape.centroid - contact).norm();
            d(a).total_cmp(&d(b))
        })?;
        let segments = self.graph.segments();
        let inside = |n: usize| segments[n] == segments[nearest];
        let points =
            |n: usize| -> Vec<usize> { nodes[n].points.iter().map(|&k| self.objects[k]).collect() };
        let cluster = (0..nodes.len())
            .filter(|&n| inside(n))
            .flat_map(points)
            .collect();
        let bordering: std::collections::BTreeSet<usize> = self
            .graph
            .edges
            .keys()
            .filter_map(|&(i, j)| match (inside(i), inside(j)) {
                (true, false) => Some(j),
                (false, true) => Some(i),
                _ => None,
            })
            .collect();
        Some(PushWatch {
            cluster,
            neighbours: bordering.into_iter().map(points).collect(),
            max_rise: self.settings.watch_max_rise,
            hand_radius: self.settings.watch_hand_radius,
        })
    }

    /// The table's height where found (the lowest object point's otherwise).
    pub fn table_height(&self) -> f64 {
        match self.table {
            Some(Surface::Plane { point, .. }) => point.z,
            _ => self
                .object_points()
                .map(|p| p.z)
                .fold(f64::INFINITY, f64::min),
        }
    }
}

/// The table found and removed: its plane, the indices of the rest, their points, and their
/// static patches.
fn prepare(
    points: &[Point3<f64>],
    settings: &InteractiveSettings,
    seed: u64,
) -> (
    Option<Surface>,
    Vec<usize>,
    Vec<Point3<f64>>,
    Vec<Option<usize>>,
) {
    let (surface, removed) = table(points, &settings.shapes, seed);
    let removed: std::collections::HashSet<usize> = removed.into_iter().collect();
    let objects: Vec<usize> = (0..points.len()).filter(|k| !removed.contains(k)).collect();
    let kept: Vec<Point3<f64>> = objects.iter().map(|&k| points[k]).collect();
    let all: Vec<usize> = (0..kept.len()).collect();
    let mut patches = vec![None; kept.len()];
    for (p, component) in components(&kept, &all, settings.static_gap)
        .into_iter()
        .enumerate()
    {
        for k in component {
            patches[k] = Some(p);
        }
    }
    (surface, objects, kept, patches)
}

/// The points a push's ending rules watch (indices of the view's points).
#[derive(Clone, Debug, PartialEq)]
pub struct PushWatch {
    pub cluster: Vec<usize>,
    /// Each bordering node's points.
    pub neighbours: Vec<Vec<usize>>,
    /// [`InteractiveSettings::watch_max_rise`] and [`InteractiveSettings::watch_hand_radius`].
    pub max_rise: f64,
    pub hand_radius: f64,
}

impl PushWatch {
    /// Whether the push should end now, given the view's `points` as the push began, how far
    /// each has moved since (`None` where the flow lost it), and where the hand is.
    pub fn end(
        &self,
        points: &[Point3<f64>],
        displacement: &[Option<Vector3<f64>>],
        hand: &Point3<f64>,
        settings: &GraphSettings,
    ) -> Option<PushEnd> {
        // A point whose flow ends on the hand, or that rose or sank (a pushed object slides on
        // the table), is the hand passing between it and the eye, not the point moving.
        let distances = |watched: &[usize]| -> Vec<f64> {
            watched
                .iter()
                .filter_map(|&k| Some((points.get(k)?, displacement.get(k).copied().flatten()?)))
                .filter(|(p, d)| {
                    d.z.abs() <= self.max_rise && (*p + d - hand).norm() > self.hand_radius
                })
                .map(|(_, d)| d.norm())
                .collect()
        };
        let neighbours: Vec<Vec<f64>> = self.neighbours.iter().map(|n| distances(n)).collect();
        push_end(&distances(&self.cluster), &neighbours, settings)
    }
}
