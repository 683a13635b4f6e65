//! The discovery methods on generated cases with known answers: RANSAC shapes and
//! hypotheses, x-means, rigid motion and verification, the Bayes edge update, the segmentation
//! graph before and after a push, the early end of a push, and Patten's F1.

use experiments::perception::clusters::{components, xmeans};
use experiments::perception::graph::{
    bayes, entropy, push_end, GraphSettings, PushEnd, SegmentationGraph,
};
use experiments::perception::rigid::{fit_motion, kabsch, verify, RigidSettings};
use experiments::perception::score::f1_score;
use experiments::perception::shapes::{hypotheses, HypothesisSource, ShapeSettings, Surface};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Generated points, each with the object it lies on (0 is the table).
struct Scene {
    points: Vec<Point3<f64>>,
    object: Vec<u32>,
}

impl Scene {
    fn new() -> Scene {
        Scene {
            points: Vec::new(),
            object: Vec::new(),
        }
    }
    fn push(&mut self, object: u32, p: Point3<f64>, rng: &mut ChaCha8Rng, noise: f64) {
        let mut jitter = || {
            if noise > 0.0 {
                rng.random_range(-noise..noise)
            } else {
                0.0
            }
        };
        self.points
            .push(p + Vector3::new(jitter(), jitter(), jitter()));
        self.object.push(object);
    }
    /// The table z = 0 over a 0.5 m square, with a gap under each footprint.
    fn table(&mut self, rng: &mut ChaCha8Rng, n: usize, footprints: &[(f64, f64, f64)]) {
        while self.object.iter().filter(|&&o| o == 0).count() < n {
            let (x, y) = (rng.random_range(-0.25..0.25), rng.random_range(-0.25..0.25));
            if footprints
                .iter()
                .all(|&(cx, cy, r)| (x - cx).hypot(y - cy) > r)
            {
                self.push(0, Point3::new(x, y, 0.0), rng, 0.001);
            }
        }
    }
    /// A box's top and four sides, `n` points per face.
    fn cuboid(
        &mut self,
        object: u32,
        centre: Point3<f64>,
        half: Vector3<f64>,
        n: usize,
        rng: &mut ChaCha8Rng,
    ) {
        for face in 0..5 {
            for _ in 0..n {
                let (u, v) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let local = match face {
                    0 => Vector3::new(u * half.x, v * half.y, half.z),
                    1 => Vector3::new(half.x, u * half.y, v * half.z),
                    2 => Vector3::new(-half.x, u * half.y, v * half.z),
                    3 => Vector3::new(u * half.x, half.y, v * half.z),
                    _ => Vector3::new(u * half.x, -half.y, v * half.z),
                };
                self.push(object, centre + local, rng, 0.0005);
            }
        }
    }
    fn ball(
        &mut self,
        object: u32,
        centre: Point3<f64>,
        radius: f64,
        n: usize,
        rng: &mut ChaCha8Rng,
    ) {
        for _ in 0..n {
            let (azimuth, elevation) = (
                rng.random_range(0.0..2.0 * PI),
                rng.random_range(-0.2..1.5f64),
            );
            let d = Vector3::new(
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            );
            self.push(object, centre + d * radius, rng, 0.0005);
        }
    }
    /// A can's side (no lid), upright.
    fn can(
        &mut self,
        object: u32,
        base: Point3<f64>,
        radius: f64,
        height: f64,
        n: usize,
        rng: &mut ChaCha8Rng,
    ) {
        for _ in 0..n {
            let (azimuth, z) = (
                rng.random_range(0.0..2.0 * PI),
                rng.random_range(0.005..height),
            );
            self.push(
                object,
                base + Vector3::new(radius * azimuth.cos(), radius * azimuth.sin(), z),
                rng,
                0.0005,
            );
        }
    }
}

fn tabletop(seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scene = Scene::new();
    scene.cuboid(
        1,
        Point3::new(-0.12, 0.0, 0.03),
        Vector3::new(0.03, 0.04, 0.03),
        150,
        &mut rng,
    );
    scene.ball(2, Point3::new(0.0, 0.12, 0.04), 0.04, 150, &mut rng);
    scene.can(3, Point3::new(0.12, -0.05, 0.0), 0.03, 0.1, 150, &mut rng);
    scene.table(
        &mut rng,
        300,
        &[(-0.12, 0.0, 0.06), (0.0, 0.12, 0.045), (0.12, -0.05, 0.035)],
    );
    scene
}

#[test]
fn hypotheses_find_the_table_and_pure_hypotheses_of_every_object_with_the_right_shapes() {
    for seed in 1..=4 {
        hypotheses_of_a_tabletop(seed);
    }
}

fn hypotheses_of_a_tabletop(seed: u64) {
    let scene = tabletop(seed);
    let found = hypotheses(&scene.points, &ShapeSettings::default(), seed);
    let Some(Surface::Plane { normal, point }) = found.table else {
        panic!("no table: {:?}", found.table)
    };
    assert!(
        normal.z > 0.999 && point.z.abs() < 0.002,
        "table {normal:?} at {point:?}"
    );
    let on_table = found
        .table_points
        .iter()
        .filter(|&&k| scene.object[k] == 0)
        .count();
    assert!(
        on_table >= 295,
        "{on_table} of 300 table points removed with the table"
    );
    // An object's points go with the table only where they touch it: within the inlier
    // distance (4 mm) of a plane fitted to points 1 mm noisy.
    for &k in &found.table_points {
        assert!(
            scene.object[k] == 0 || scene.points[k].z < 0.006,
            "object {}'s point {:?} went with the table",
            scene.object[k],
            scene.points[k]
        );
    }

    for h in &found.hypotheses {
        let first = scene.object[h.points[0]];
        let pure = h
            .points
            .iter()
            .filter(|&&k| scene.object[k] == first)
            .count() as f64
            / h.points.len() as f64;
        assert!(
            pure >= 0.95,
            "seed {seed}: a {:?} hypothesis of {} points is {pure:.2} one object",
            h.source,
            h.points.len()
        );
    }
    for object in 1..=3 {
        let covered: usize = found
            .hypotheses
            .iter()
            .filter(|h| scene.object[h.points[0]] == object)
            .map(|h| h.points.len())
            .sum();
        let total = scene.object.iter().filter(|&&o| o == object).count();
        assert!(
            covered * 10 >= total * 7,
            "seed {seed}: object {object}: {covered} of {total} points in hypotheses"
        );
    }
    let ball = found.hypotheses.iter().find_map(|h| match h.surface {
        Some(Surface::Sphere { centre, radius }) if scene.object[h.points[0]] == 2 => {
            Some((centre, radius))
        }
        _ => None,
    });
    let (centre, radius) = ball.expect("the ball is found as a sphere");
    assert!(
        (radius - 0.04).abs() < 0.003 && (centre - Point3::new(0.0, 0.12, 0.04)).norm() < 0.004,
        "ball {centre:?} r {radius}"
    );
    let can = found.hypotheses.iter().find_map(|h| match h.surface {
        Some(Surface::Cylinder {
            axis,
            radius,
            point,
        }) if scene.object[h.points[0]] == 3 => Some((axis, radius, point)),
        _ => None,
    });
    let (axis, radius, point) = can.expect("the can is found as a cylinder");
    assert!(
        axis.z.abs() > 5f64.to_radians().cos(),
        "the can's axis {axis:?} is not upright"
    );
    assert!(
        (radius - 0.03).abs() < 0.003
            && (point.xy() - Point3::new(0.12, -0.05, 0.0).xy()).norm() < 0.004,
        "can r {radius} at {point:?}"
    );
    // The box's hypotheses are pure, but not always planes: a cylinder may wrap one of its
    // edges, where the points' normals turn through 90°, and take more points than a face.
    // The same seed finds the same hypotheses.
    assert_eq!(
        hypotheses(&scene.points, &ShapeSettings::default(), seed),
        found
    );
}

#[test]
fn a_compact_cluster_of_points_on_no_shape_is_a_hypothesis_and_scattered_points_are_not() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut scene = Scene::new();
    // A crumpled thing: 40 points scattered in a 3 cm ball around (0.1, 0.1, 0.05).
    for _ in 0..40 {
        let d = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        scene.push(1, Point3::new(0.1, 0.1, 0.05) + d * 0.015, &mut rng, 0.0);
    }
    // Points strewn over half a metre of air: no object.
    for _ in 0..20 {
        let p = Point3::new(
            rng.random_range(-0.25..0.25),
            rng.random_range(-0.25..0.25),
            rng.random_range(0.1..0.4),
        );
        scene.push(2, p, &mut rng, 0.0);
    }
    scene.table(&mut rng, 200, &[]);
    // Tolerances so tight that no shape takes the crumpled thing's points.
    let settings = ShapeSettings {
        normal_tolerance_degrees: 5.0,
        plane_normal_tolerance_degrees: 5.0,
        ..ShapeSettings::default()
    };
    let found = hypotheses(&scene.points, &settings, 1);
    let clusters: Vec<_> = found
        .hypotheses
        .iter()
        .filter(|h| h.source == HypothesisSource::Cluster)
        .collect();
    assert!(
        clusters
            .iter()
            .any(|h| h.points.iter().filter(|&&k| scene.object[k] == 1).count() >= 30),
        "the crumpled thing is a cluster hypothesis: {:?}",
        found
            .hypotheses
            .iter()
            .map(|h| (h.source, h.points.len()))
            .collect::<Vec<_>>()
    );
    for h in &found.hypotheses {
        let strewn = h.points.iter().filter(|&&k| scene.object[k] == 2).count();
        assert!(
            strewn * 2 < h.points.len(),
            "a hypothesis made of strewn points: {:?}",
            h.source
        );
    }
}

#[test]
fn xmeans_splits_two_blobs_and_keeps_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let blob = |c: Point3<f64>, rng: &mut ChaCha8Rng| -> Vec<Point3<f64>> {
        (0..60)
            .map(|_| {
                // A Gaussian blob, σ = 1 cm per axis (Box–Muller).
                let g = |rng: &mut ChaCha8Rng| {
                    let (u, v): (f64, f64) =
                        (rng.random_range(1e-9..1.0), rng.random_range(0.0..1.0));
                    (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos() * 0.01
                };
                c + Vector3::new(g(rng), g(rng), g(rng))
            })
            .collect()
    };
    let mut points = blob(Point3::new(0.0, 0.0, 0.0), &mut rng);
    let one: Vec<usize> = (0..points.len()).collect();
    assert_eq!(
        xmeans(&points, &one, 12).len(),
        1,
        "one blob stays one cluster"
    );
    points.extend(blob(Point3::new(0.08, 0.0, 0.0), &mut rng));
    let two: Vec<usize> = (0..points.len()).collect();
    let clusters = xmeans(&points, &two, 12);
    assert_eq!(
        clusters.len(),
        2,
        "two blobs 8 cm apart: {:?}",
        clusters.iter().map(Vec::len).collect::<Vec<_>>()
    );
    assert_eq!(clusters[0], (0..60).collect::<Vec<_>>());
    // Components by a gap: the blobs (σ 1 cm, 8 cm apart) with a 2.5 cm gap are two; with a
    // 10 cm gap, one.
    assert_eq!(components(&points, &two, 0.1).len(), 1);
    let by_gap = components(&points, &two, 0.025);
    assert!(
        by_gap.iter().filter(|c| c.len() >= 50).count() == 2,
        "{:?}",
        by_gap.iter().map(Vec::len).collect::<Vec<_>>()
    );
}

fn moved(t: &Isometry3<f64>, points: &[Point3<f64>]) -> Vec<Point3<f64>> {
    points.iter().map(|p| t * p).collect()
}

fn push_motion(degrees: f64, shift: Vector3<f64>, about: Point3<f64>) -> Isometry3<f64> {
    // A turn about a vertical axis through `about`, then a shift.
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), degrees.to_radians());
    Isometry3::from_parts(
        Translation3::from(shift + about.coords - r * about.coords),
        r,
    )
}

#[test]
fn kabsch_and_ransac_recover_a_known_motion_among_outliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let object: Vec<Point3<f64>> = (0..30)
        .map(|_| {
            Point3::new(
                rng.random_range(0.0..0.06),
                rng.random_range(0.0..0.06),
                rng.random_range(0.0..0.06),
            )
        })
        .collect();
    let t = push_motion(
        20.0,
        Vector3::new(0.05, 0.02, 0.0),
        Point3::new(0.03, 0.03, 0.0),
    );
    let exact = kabsch(&object, &moved(&t, &object)).expect("a fit");
    assert!(
        (exact.translation.vector - t.translation.vector).norm() < 1e-9
            && exact.rotation.angle_to(&t.rotation) < 1e-9
    );

    let mut before = object.clone();
    let mut after = moved(&t, &object);
    for _ in 0..12 {
        before.push(Point3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            0.0,
        ));
        after.push(Point3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            0.0,
        ));
    }
    let motion = fit_motion(&before, &after, &RigidSettings::default(), 2).expect("a motion");
    assert_eq!(motion.inliers, (0..30).collect::<Vec<_>>());
    assert!(
        (motion.rotation_degrees - 20.0).abs() < 1e-6,
        "{}",
        motion.rotation_degrees
    );
    assert!(
        kabsch(&[Point3::origin(); 3], &[Point3::origin(); 3]).is_none(),
        "coincident points fix no motion"
    );
}

#[test]
fn verification_needs_3_cm_or_15_degrees_and_corrects_the_features() {
    let settings = RigidSettings::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // Features 0..20 are on a box, 20..40 on the static background.
    let before: Vec<Point3<f64>> = (0..40)
        .map(|k| {
            let offset = if k < 20 { 0.0 } else { 0.15 };
            Point3::new(
                offset + rng.random_range(0.0..0.05),
                rng.random_range(0.0..0.05),
                rng.random_range(0.0..0.05),
            )
        })
        .collect();
    let with = |t: Isometry3<f64>| -> Vec<Point3<f64>> {
        before
            .iter()
            .enumerate()
            .map(|(k, p)| if k < 20 { t * p } else { *p })
            .collect()
    };
    // The hypothesis has 14 of the box's features and 3 of the background's.
    let members: Vec<usize> = (0..14).chain(20..23).collect();
    let centre = Point3::new(0.025, 0.025, 0.025);

    let far = verify(
        &members,
        &before,
        &with(push_motion(0.0, Vector3::new(0.04, 0.0, 0.0), centre)),
        &settings,
        1,
    );
    assert!(far.object, "4 cm is an object");
    assert_eq!(far.kept, (0..14).collect::<Vec<_>>());
    assert_eq!(far.dropped, vec![20, 21, 22]);
    assert_eq!(far.added, (14..20).collect::<Vec<_>>());

    let short = verify(
        &members,
        &before,
        &with(push_motion(0.0, Vector3::new(0.02, 0.0, 0.0), centre)),
        &settings,
        1,
    );
    assert!(!short.object, "2 cm alone is two thirds of the threshold");
    assert!((short.motion.expect("a motion").significance(&settings) - 2.0 / 3.0).abs() < 1e-6);
    assert!(short.dropped.is_empty() && short.added.is_empty() && short.kept == members);

    let turned = verify(
        &members,
        &before,
        &with(push_motion(6.0, Vector3::new(0.02, 0.0, 0.0), centre)),
        &settings,
        1,
    );
    assert!(turned.object, "2 cm and 6° weigh 2/3 + 2/5 > 1");

    let still = verify(
        &(20..40).collect::<Vec<_>>(),
        &before,
        &with(push_motion(0.0, Vector3::new(0.04, 0.0, 0.0), centre)),
        &settings,
        1,
    );
    assert!(!still.object, "the background did not move");
}

#[test]
fn the_bayes_update_normalises_and_accumulates_evidence() {
    for w in [0.1, 0.37, 0.5, 0.93] {
        assert!(
            (bayes(0.5, w) - w).abs() < 1e-12,
            "a uniform prior gives the likelihood"
        );
        assert!(
            (bayes(w, 0.5) - w).abs() < 1e-12,
            "an uninformative likelihood keeps the prior"
        );
    }
    assert!((bayes(0.8, 0.8) - 0.64 / 0.68).abs() < 1e-12);
    let mut p = 0.5;
    for _ in 0..5 {
        p = bayes(p, 0.7);
    }
    assert!(p > 0.98, "agreeing evidence accumulates: {p}");
    assert!(
        (entropy(0.5) - 1.0).abs() < 1e-12
            && entropy(1.0) == 0.0
            && (entropy(0.2) - entropy(0.8)).abs() < 1e-12
    );
}

/// Two 4 cm cubes side by side, touching: their tops are one plane and their fronts another,
/// so geometry and a static segmentation that merged them cannot tell them apart.
fn touching_cubes(rng: &mut ChaCha8Rng, b_shift: Vector3<f64>) -> Scene {
    let mut scene = Scene::new();
    scene.cuboid(
        1,
        Point3::new(0.0, 0.0, 0.02),
        Vector3::new(0.02, 0.02, 0.02),
        150,
        rng,
    );
    scene.cuboid(
        2,
        Point3::new(0.04, 0.0, 0.02) + b_shift,
        Vector3::new(0.02, 0.02, 0.02),
        150,
        rng,
    );
    // Keep the faces the cubes share out: a camera sees neither.
    let keep: Vec<bool> = scene
        .points
        .iter()
        .zip(&scene.object)
        .map(|(p, &o)| !(b_shift.norm() == 0.0 && (p.x - 0.02).abs() < 0.001 && o > 0))
        .collect();
    let mut kept = Scene::new();
    for (k, keep) in keep.into_iter().enumerate() {
        if keep {
            kept.points.push(scene.points[k]);
            kept.object.push(scene.object[k]);
        }
    }
    kept
}

#[test]
fn a_push_that_separates_two_touching_cubes_separates_their_segments() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let settings = GraphSettings::default();
    let before = touching_cubes(&mut rng, Vector3::zeros());
    let merged = vec![Some(0); before.points.len()];
    let graph = SegmentationGraph::new(&before.points, &merged, settings.clone());
    let truth = |s: &Scene| s.object.iter().map(|&o| Some(o)).collect::<Vec<_>>();
    let score_before = f1_score(&truth(&before), &graph.point_segments());
    assert!(
        score_before.f1 < 0.75,
        "before the push the cubes are one segment: F1 {:.3}",
        score_before.f1
    );

    // Cube 2 is pushed 6 cm along x; the flow says so for its points, and cube 1 stayed.
    let shift = Vector3::new(0.06, 0.0, 0.0);
    let displacement: Vec<Option<Vector3<f64>>> = before
        .object
        .iter()
        .map(|&o| Some(if o == 2 { shift } else { Vector3::zeros() }))
        .collect();
    let after_points: Vec<Point3<f64>> = before
        .points
        .iter()
        .zip(&before.object)
        .map(|(p, &o)| if o == 2 { p + shift } else { *p })
        .collect();
    let after = Scene {
        points: after_points,
        object: before.object.clone(),
    };
    let pushed = graph.after_push(
        &displacement,
        &after.points,
        &vec![Some(0); after.points.len()],
    );
    let score_after = f1_score(&truth(&after), &pushed.point_segments());
    assert!(
        score_after.f1 > 0.95,
        "after the push: F1 {:.3} ({:?})",
        score_after.f1,
        score_after.objects
    );

    // Edges that kept their history grew more certain than a first look would make them.
    let (mut firmer, mut fresh) = (0, 0);
    for (&(a, b), &p) in &pushed.edges {
        let w = pushed.weight(a, b);
        if w > 0.5 && p > w + 1e-9 {
            firmer += 1;
        } else if (p - w).abs() < 1e-12 {
            fresh += 1;
        }
    }
    assert!(
        firmer > pushed.edges.len() / 2,
        "{firmer} of {} edges firmer, {fresh} as a first look",
        pushed.edges.len()
    );
}

#[test]
fn a_graph_carried_to_the_next_look_keeps_what_its_push_showed_and_a_second_push_builds_on_it() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let settings = GraphSettings::default();
    let before = touching_cubes(&mut rng, Vector3::zeros());
    let one_patch = |n: usize| vec![Some(0); n];
    let graph = SegmentationGraph::new(&before.points, &one_patch(before.points.len()), settings);
    // The first push takes cube 2 6 cm along x.
    let shift = Vector3::new(0.06, 0.0, 0.0);
    let moving = |s: &Scene, by: Vector3<f64>| -> (Vec<Option<Vector3<f64>>>, Vec<Point3<f64>>) {
        let d = s
            .object
            .iter()
            .map(|&o| Some(if o == 2 { by } else { Vector3::zeros() }));
        let p = s
            .points
            .iter()
            .zip(&s.object)
            .map(|(p, &o)| if o == 2 { p + by } else { *p });
        (d.collect(), p.collect())
    };
    let (displacement, points) = moving(&before, shift);
    let after = Scene {
        points,
        object: before.object.clone(),
    };
    let patches = one_patch(after.points.len());
    let pushed = graph.after_push(&displacement, &after.points, &patches);
    // The next look sees the same scene: nothing moved, so every edge is carried over as it
    // was, with no Bayes step (no new evidence).
    let still = vec![Some(Vector3::zeros()); after.points.len()];
    let carried = pushed.carried(&still, &after.points, &patches);
    assert_eq!(carried.edges, pushed.edges);
    // Where the flow lost every point, nothing is carried: a first look's edges.
    let lost = pushed.carried(&vec![None; after.points.len()], &after.points, &patches);
    let first_look = SegmentationGraph::new(&after.points, &patches, GraphSettings::default());
    assert_eq!(lost.edges, first_look.edges);
    // A second push (cube 2 on by 3 cm) from the carried graph holds each cube together more
    // firmly than the same push from a first look of the separated cubes: the first push's
    // evidence is kept.
    let (displacement, points) = moving(&after, Vector3::new(0.03, 0.0, 0.0));
    let patches = one_patch(points.len());
    let remembered = carried.after_push(&displacement, &points, &patches);
    let forgetting = first_look.after_push(&displacement, &points, &patches);
    let truth: Vec<Option<u32>> = after.object.iter().map(|&o| Some(o)).collect();
    let within = |g: &SegmentationGraph| {
        let object = |n: usize| truth[g.nodes[n].points[0]];
        let same: Vec<f64> = g
            .edges
            .iter()
            .filter(|((a, b), _)| object(*a) == object(*b))
            .map(|(_, &p)| p)
            .collect();
        same.iter().sum::<f64>() / same.len() as f64
    };
    assert!(
        within(&remembered) > within(&forgetting) + 0.01,
        "edges within a cube: {:.3} remembered, {:.3} from a first look",
        within(&remembered),
        within(&forgetting)
    );
    assert!(f1_score(&truth, &remembered.point_segments()).f1 > 0.95);
}

#[test]
fn a_static_segmentation_that_splits_the_cubes_is_taken_at_half_weight() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let scene = touching_cubes(&mut rng, Vector3::zeros());
    let split: Vec<Option<usize>> = scene.object.iter().map(|&o| Some(o as usize)).collect();
    let graph = SegmentationGraph::new(&scene.points, &split, GraphSettings::default());
    let score = f1_score(
        &scene.object.iter().map(|&o| Some(o)).collect::<Vec<_>>(),
        &graph.point_segments(),
    );
    // Within a patch an edge weighs at least 0.45, so a face's voxels hold together when
    // their geometry agrees at all; across patches it weighs at most 0.55 and mostly less.
    assert!(score.f1 > 0.6, "F1 {:.3}", score.f1);
    let across = graph
        .edges
        .iter()
        .filter(|((a, b), _)| graph.nodes[*a].patch != graph.nodes[*b].patch)
        .filter(|(_, &p)| p > 0.5)
        .count();
    assert_eq!(
        across, 0,
        "an edge across the static segmentation's cut survived the cut"
    );
}

#[test]
fn a_node_the_flow_lost_starts_from_the_change_detected() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let settings = GraphSettings::default();
    let before = touching_cubes(&mut rng, Vector3::zeros());
    let graph = SegmentationGraph::new(
        &before.points,
        &vec![Some(0); before.points.len()],
        settings,
    );
    // No flow at all, and nothing moved: every voxel is where it was, unchanged, so every
    // prior is uniform and the posterior is the new weight.
    let none = vec![None; before.points.len()];
    let same = graph.after_push(&none, &before.points, &vec![Some(0); before.points.len()]);
    for (&(a, b), &p) in &same.edges {
        assert!((p - same.weight(a, b)).abs() < 1e-12);
    }
    // No flow, and cube 2 moved: its voxels are new (a change of 1), so edges between two of
    // them start from a prior of 1 and stay certain, as the paper's text says.
    let shift = Vector3::new(0.1, 0.0, 0.0);
    let moved: Vec<Point3<f64>> = before
        .points
        .iter()
        .zip(&before.object)
        .map(|(p, &o)| if o == 2 { p + shift } else { *p })
        .collect();
    let after = graph.after_push(&none, &moved, &vec![Some(0); moved.len()]);
    let in_cube_2 = |n: usize| after.nodes[n].shape.centroid.x > 0.1;
    let certain = after
        .edges
        .iter()
        .filter(|((a, b), _)| in_cube_2(*a) && in_cube_2(*b))
        .all(|(_, &p)| p > 0.999);
    assert!(
        certain,
        "edges of moved voxels without flow take the change prior"
    );
}

#[test]
fn a_push_ends_when_the_paper_says() {
    let settings = GraphSettings::default();
    let together = vec![0.05; 20];
    assert_eq!(
        push_end(&together, &[vec![0.05; 10], vec![0.049; 10]], &settings),
        Some(PushEnd::MovedTogether)
    );
    let half = [vec![0.0; 10], vec![0.05; 10]].concat();
    assert_eq!(
        push_end(&together, &[vec![0.05; 10], half.clone()], &settings),
        Some(PushEnd::NeighbourDiffers)
    );
    let splitting = [vec![0.02; 10], vec![0.1; 10]].concat();
    assert_eq!(
        push_end(&splitting, &[], &settings),
        Some(PushEnd::ClusterSplits)
    );
    assert_eq!(
        push_end(&[0.02; 20], &[vec![0.0; 10]], &settings),
        None,
        "2 cm is less than δ₁ = 4 voxels"
    );
}

#[test]
fn f1_assigns_each_object_its_most_overlapping_segment() {
    let truth = [Some(1), Some(1), Some(1), Some(1), Some(2), Some(2), None];
    let segments = [
        Some(0),
        Some(0),
        Some(0),
        Some(1),
        Some(1),
        Some(1),
        Some(1),
    ];
    let score = f1_score(&truth, &segments);
    let (o1, o2) = (score.objects[0], score.objects[1]);
    assert_eq!((o1.segment, o1.precision, o1.recall), (Some(0), 1.0, 0.75));
    assert_eq!((o2.segment, o2.precision, o2.recall), (Some(1), 0.5, 1.0));
    assert!((score.f1 - (6.0 / 7.0 + 2.0 / 3.0) / 2.0).abs() < 1e-12);
    let unseen = f1_score(&[Some(3), Some(3)], &[None, None]);
    assert_eq!(unseen.f1, 0.0);
}

/// A scripted poke on 96×64 frames at 25 frames a second: a bright actor square slides right
/// 2 px a frame, reaches a grey object square after 15 frames (more than the 0.5 s of
/// history) and pushes it for 8 frames, then rises away and the object stays. Contact is at
/// frame 16 (the object's first move), release at frame 24.
fn scripted_poke() -> (Vec<opencv::core::Mat>, opencv::core::Rect) {
    use opencv::core::{Mat, Rect, Scalar, CV_8UC3};
    use opencv::imgproc;
    let mut frames = Vec::new();
    let (mut actor_x, mut actor_y, mut object_x) = (-6, 24, 36);
    for t in 0..36 {
        let mut frame =
            Mat::new_rows_cols_with_default(64, 96, CV_8UC3, Scalar::all(40.0)).unwrap();
        imgproc::rectangle(
            &mut frame,
            Rect::new(object_x, 22, 14, 18),
            Scalar::new(60.0, 160.0, 200.0, 0.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        imgproc::rectangle(
            &mut frame,
            Rect::new(actor_x, actor_y, 12, 12),
            Scalar::all(230.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        frames.push(frame);
        if t < 15 {
            actor_x += 2; // reaches the object (x = 36 − 12 = 24) in frame 15
        } else if t < 23 {
            actor_x += 2;
            object_x += 2; // moves in frames 16 to 23
        } else {
            actor_y -= 2; // rises away; the object stays
        }
    }
    (frames, Rect::new(object_x, 22, 14, 18))
}

#[test]
fn contact_and_release_are_found_in_a_scripted_poke_and_the_object_is_segmented() {
    use experiments::perception::events::{
        area, events, motion_masks, poke_mask, Event, EventSettings,
    };
    use opencv::prelude::*;
    // The script draws at its own scale (a 12-pixel actor moving 2 pixels a frame in a frame
    // 96 wide): the settings are stated for frames of its width.
    let (frames, object_end) = scripted_poke();
    let settings = EventSettings {
        reference_width: frames[0].cols(),
        ..EventSettings::default()
    };
    let masks = motion_masks(&frames, &settings).unwrap();
    let areas: Vec<usize> = masks.iter().map(|m| area(m).unwrap()).collect();
    let found = events(&masks, &settings).unwrap();
    assert_eq!(
        found,
        vec![Event::Contact { frame: 16 }, Event::Release { frame: 24 }],
        "areas {areas:?}"
    );
    let mask = poke_mask(&masks, 16, 24, &settings).unwrap();
    // The object swept x = 36..50 to 52..66 over the poke (rows 22..40); its mask should lie
    // over that sweep, give or take the blur's 3 px, not over the actor's path before it.
    let mut inside = 0;
    let mut outside = 0;
    for r in 0..mask.rows() {
        for c in 0..mask.cols() {
            if *mask.at_2d::<u8>(r, c).unwrap() > 0 {
                let on_sweep =
                    (33..object_end.x + object_end.width + 3).contains(&c) && (19..43).contains(&r);
                if on_sweep {
                    inside += 1
                } else {
                    outside += 1
                }
            }
        }
    }
    assert!(inside > 200, "{inside} mask pixels on the object's sweep");
    assert!(
        outside * 10 < inside,
        "{outside} mask pixels off it (against {inside} on it)"
    );
    // A still sequence has no events.
    let still: Vec<opencv::core::Mat> = (0..30).map(|_| frames[0].clone()).collect();
    assert!(events(&motion_masks(&still, &settings).unwrap(), &settings)
        .unwrap()
        .is_empty());
}

#[test]
fn a_generated_pile_touches_and_nothing_overlaps() {
    use experiments::papers::trials::pile;
    for (objects, seed) in [(2, 1), (3, 2), (5, 3), (5, 4)] {
        let spec = pile(objects, seed).unwrap();
        assert_eq!(spec.object.len(), objects);
        // Footprints (x, y half extents) from the sizes: a box's first two, a cylinder's radius.
        let foot: Vec<([f64; 2], [f64; 2])> = spec
            .object
            .iter()
            .map(|o| {
                (
                    o.position,
                    if o.size.len() == 3 {
                        [o.size[0], o.size[1]]
                    } else {
                        [o.size[0], o.size[0]]
                    },
                )
            })
            .collect();
        let mut touching = vec![false; objects];
        for i in 0..objects {
            for j in 0..objects {
                if i == j {
                    continue;
                }
                let gap =
                    |a: usize| (foot[i].0[a] - foot[j].0[a]).abs() - foot[i].1[a] - foot[j].1[a];
                let (gx, gy) = (gap(0), gap(1));
                assert!(
                    gx > -1e-3 || gy > -1e-3,
                    "pile {objects}/{seed}: objects {i} and {j} overlap"
                );
                if gx.max(gy) < 1e-3 {
                    touching[i] = true;
                }
            }
        }
        assert!(
            objects == 1 || touching.iter().all(|&t| t),
            "pile {objects}/{seed}: one stands apart"
        );
    }
    assert_eq!(pile(4, 9).unwrap().object.len(), 4);
}

/// Two eyes 6 cm apart looking along +y at a textured wall 0.5 m away, square to them: the
/// right eye's image is the left's shifted by the disparity f·b/Z, exactly, for whole pixels.
#[test]
fn stereo_features_triangulate_a_textured_wall_at_its_depth_and_match_it_after_a_shift() {
    use experiments::perception::camera::Camera;
    use experiments::perception::stereo::{
        correspondences, fundamental, stereo_features, StereoSettings,
    };
    use nalgebra::{Matrix3, Point2, Rotation3};
    use opencv::core::{Mat, Rect, Scalar, CV_8UC3};
    use opencv::prelude::*;
    let (w, h) = (320, 240);
    // Camera x right = world x, y down = world −z, z forward = world +y.
    let axes = Matrix3::from_columns(&[Vector3::x(), -Vector3::z(), Vector3::y()]);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    let at = |x: f64| {
        Camera::from_fovy(
            w,
            h,
            60.0,
            Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), rotation),
        )
    };
    let (left, right) = (at(-0.03), at(0.03));
    let depth = 0.5;
    let disparity = left.fx * 0.06 / depth;
    // A wall point is on its epipolar line in the other eye, and a point off it is not.
    let f = fundamental(&left, &right);
    let wall = Point3::new(0.05, depth, 0.02);
    let (p, q) = (left.project(&wall).unwrap(), right.project(&wall).unwrap());
    let line = f * Vector3::new(p.x, p.y, 1.0);
    let distance =
        |q: Point2<f64>| (line.x * q.x + line.y * q.y + line.z).abs() / line.x.hypot(line.y);
    assert!(distance(q) < 1e-6, "{}", distance(q));
    assert!(distance(q + nalgebra::Vector2::new(0.0, 3.0)) > 2.9);
    // Blobs of random colour, 3 to 6 pixels, on a grey wall wider than the view.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let shift = disparity.round() as i32;
    let mut texture = Mat::new_rows_cols_with_default(
        h as i32,
        w as i32 + shift + 40,
        CV_8UC3,
        Scalar::all(128.0),
    )
    .unwrap();
    for _ in 0..2500 {
        let (x, y, s) = (
            rng.random_range(0..texture.cols() - 6),
            rng.random_range(0..h as i32 - 6),
            rng.random_range(3..7),
        );
        let colour = Scalar::new(
            rng.random_range(0.0..255.0),
            rng.random_range(0.0..255.0),
            rng.random_range(0.0..255.0),
            0.0,
        );
        opencv::imgproc::rectangle(&mut texture, Rect::new(x, y, s, s), colour, -1, 8, 0).unwrap();
    }
    let crop = |x: i32| {
        Mat::roi(&texture, Rect::new(x, 0, w as i32, h as i32))
            .unwrap()
            .try_clone()
            .unwrap()
    };
    // The right eye, 6 cm to the right, sees the wall `shift` pixels to the left.
    let (left_image, right_image) = (crop(0), crop(shift));
    let exact = left.fx * 0.06 / shift as f64;
    let settings = StereoSettings::default();
    let features =
        stereo_features((&left_image, &left), (&right_image, &right), &settings).unwrap();
    assert!(features.len() > 200, "{} features", features.len());
    let off: Vec<f64> = features
        .points
        .iter()
        .map(|p| (p.y - exact).abs())
        .collect();
    let within = off.iter().filter(|&&d| d < 0.005).count();
    assert!(
        within as f64 >= 0.95 * features.len() as f64,
        "{within} of {} within 5 mm of the wall",
        features.len()
    );
    // The wall a moment later, 8 pixels to the left in both eyes: the features match up
    // again, nearly all to themselves.
    let later = stereo_features((&crop(8), &left), (&crop(shift + 8), &right), &settings).unwrap();
    let pairs = correspondences(&features, &later, &settings).unwrap();
    assert!(
        pairs.len() as f64 > 0.5 * features.len() as f64,
        "{} pairs",
        pairs.len()
    );
    let right_shift = pairs
        .iter()
        .filter(|&&(a, b)| {
            let d = later.pixels[b] - features.pixels[a];
            (d.x + 8.0).abs() < 1.0 && d.y.abs() < 1.0
        })
        .count();
    assert!(
        right_shift as f64 >= 0.95 * pairs.len() as f64,
        "{right_shift} of {}",
        pairs.len()
    );
}

/// What a push's ending rules watch: pushing at the touching cubes (one segment on the first
/// look) watches both; the push ends when one cube moves and the other does not (the segment
/// splits), and goes on while nothing has moved far.
#[test]
fn a_push_at_one_of_two_touching_cubes_ends_when_the_segment_splits() {
    use experiments::perception::interactive::{InteractiveSettings, Segmentation};
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let mut scene = touching_cubes(&mut rng, Vector3::zeros());
    scene.table(&mut rng, 1500, &[(0.02, 0.0, 0.05)]);
    let segmentation =
        Segmentation::first_look(scene.points.clone(), InteractiveSettings::default(), 22);
    let watch = segmentation
        .push_watch(&Point3::new(-0.02, 0.0, 0.02))
        .expect("the view has nodes");
    let of = |k: usize| scene.object[k];
    let cubes = |o: u32| watch.cluster.iter().filter(|&&k| of(k) == o).count();
    assert!(
        cubes(1) > 100 && cubes(2) > 100 && cubes(0) == 0,
        "the pushed segment holds both cubes and no table: {} / {} / {} points",
        cubes(1),
        cubes(2),
        cubes(0)
    );
    let moved = |shift: f64| -> Vec<Option<Vector3<f64>>> {
        (0..scene.points.len())
            .map(|k| {
                Some(if of(k) == 1 {
                    Vector3::new(shift, 0.0, 0.0)
                } else {
                    Vector3::zeros()
                })
            })
            .collect()
    };
    let settings = &segmentation.settings.graph;
    let end =
        |shift: f64, hand: Point3<f64>| watch.end(&scene.points, &moved(shift), &hand, settings);
    let away = Point3::new(-0.3, 0.0, 0.3);
    assert_eq!(end(0.0, away), None);
    assert_eq!(end(0.01, away), None, "1 cm is less than δ₁");
    assert_eq!(end(0.1, away), Some(PushEnd::ClusterSplits));
    // Cube 1's points moved onto the hand: it is in front of them, they did not move.
    assert_eq!(end(0.1, Point3::new(0.08, 0.0, 0.02)), None);
}
