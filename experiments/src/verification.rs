//! Schiebener et al.'s discovery in MuJoCo: hypotheses from one view's points, the largest
//! unverified one pushed 10 cm towards a central point in front of the robot, and every
//! hypothesis then checked for rigid motion; up to three pushes a trial.
//!
//! Correspondences before and after a push are the points the dense optical flow carries
//! from one view to the next (`pushing::displacements`) where the paper matched SIFT and
//! colour-region descriptors; the rigid fit and the verdict are the paper's
//! (`discovery::rigid`). The simulator's labels only score: which true object a hypothesis
//! is, and which objects the eye lost.

use crate::collect::Session;
use crate::discovery::interactive::{InteractiveSettings, Segmentation};
use crate::discovery::rigid::{verify, RigidSettings};
use crate::discovery::shapes::{hypotheses, Hypothesis, ShapeSettings};
use crate::discovery::strategy::{placed, PushSettings};
use crate::frame::Eye;
use crate::pushing::{displacements, flow, Cloud};
use crate::trials::{pile, TrialError};
use nalgebra::{Point3, Vector3};
use std::collections::BTreeSet;

/// What one verification trial found.
#[derive(Clone, Debug, PartialEq)]
pub struct Verification {
    pub objects: usize,
    pub seed: u64,
    pub hypotheses: usize,
    pub pushes: usize,
    /// Pushes after which the eye saw fewer of the objects than before.
    pub pushes_losing_an_object: usize,
    /// True objects (labels) with a verified hypothesis that is mostly them.
    pub verified_objects: usize,
    /// Verified hypotheses that are mostly no object (the table, the robot).
    pub false_objects: usize,
}

/// The central point objects are pushed towards (x, y), in front of the robot.
const CENTRE: [f64; 2] = [0.0, 0.0];

/// One trial on the pile of `objects` from `seed`.
pub fn run_verification(
    objects: usize,
    seed: u64,
    pushes: usize,
) -> Result<Verification, TrialError> {
    let spec = pile(objects, seed)?;
    let mut session = Session::new(&spec, seed)?;
    let eye = Eye::RightEye;
    let mut view = session.view(eye)?;
    let cloud = view.cloud(2);
    let found = hypotheses(&cloud.points, &ShapeSettings::default(), seed).hypotheses;
    let labels = view.labels_at(&cloud)?;
    let label_of = |h: &Hypothesis| -> u8 {
        let mut counts = [0usize; 256];
        for &k in &h.points {
            counts[labels[k] as usize] += 1;
        }
        let (l, n) = counts
            .iter()
            .enumerate()
            .max_by_key(|&(l, &n)| (n, std::cmp::Reverse(l)))
            .unwrap_or((0, &0));
        if *n * 2 > h.points.len() {
            l as u8
        } else {
            0
        }
    };
    let is_object = |l: u8| l >= 1 && (l as usize) <= objects;
    // Where the objects stand now, for a push's clearance (renewed after every push).
    let mut segmentation =
        Segmentation::first_look(cloud.points.clone(), InteractiveSettings::default(), seed);
    let settings = PushSettings::default();
    let rigid = RigidSettings::default();
    // Each hypothesis's points where they are now (moved on with every push's flow).
    let mut at: Vec<Option<Point3<f64>>> = cloud.points.iter().copied().map(Some).collect();
    let mut verified = vec![false; found.len()];
    // Hypotheses given their pushes, lost, or that cannot be pushed.
    let mut settled = vec![false; found.len()];
    let mut trial = Verification {
        objects,
        seed,
        hypotheses: found.len(),
        pushes: 0,
        pushes_losing_an_object: 0,
        verified_objects: 0,
        false_objects: 0,
    };
    let seen = |labels: &[u8]| {
        labels
            .iter()
            .copied()
            .filter(|&l| is_object(l))
            .collect::<BTreeSet<u8>>()
            .len()
    };
    let mut visible = seen(&labels);
    for k in 0..pushes {
        // The largest hypothesis not verified yet, pushed from its far side towards the centre.
        let Some((h, target)) = found
            .iter()
            .enumerate()
            .filter(|(i, _)| !verified[*i] && !settled[*i])
            .max_by_key(|(_, h)| h.points.len())
        else {
            break;
        };
        settled[h] = true;
        let now: Vec<Point3<f64>> = target.points.iter().filter_map(|&p| at[p]).collect();
        if now.len() < 3 {
            continue; // lost from view
        }
        let centroid =
            Point3::from(now.iter().map(|p| p.coords).sum::<Vector3<f64>>() / now.len() as f64);
        let towards = Vector3::new(CENTRE[0] - centroid.x, CENTRE[1] - centroid.y, 0.0);
        let direction = towards.try_normalize(0.02).unwrap_or_else(Vector3::x);
        let behind = now
            .iter()
            .map(|p| (centroid - p).dot(&direction))
            .fold(0.0, f64::max);
        let contact = Point3::new(centroid.x, centroid.y, centroid.z) - direction * behind;
        let Some(push) = placed(
            &segmentation,
            contact,
            direction,
            &PushSettings {
                length: 0.1,
                ..settings.clone()
            },
        ) else {
            continue; // no way to push it
        };
        session.push(&push)?;
        trial.pushes += 1;
        let after = session.view(eye)?;
        // Every tracked point where the current view sees it (a point hidden behind another
        // surface, or out of the image, is lost).
        let tracked: Vec<usize> = (0..at.len()).filter(|&p| at[p].is_some()).collect();
        let mut current = Cloud::default();
        let mut visible_points = Vec::new();
        for &p in &tracked {
            let point = at[p].unwrap_or_else(Point3::origin);
            let pixel = view
                .camera
                .project_with_depth(&point)
                .and_then(|(px, depth)| {
                    let (c, r) = (px.x.floor() as i32, px.y.floor() as i32);
                    let seen = view.point_at(c, r)?;
                    let seen_depth = view.camera.project_with_depth(&seen)?.1;
                    ((seen_depth - depth).abs() < 0.01).then_some((c, r))
                });
            if let Some(pixel) = pixel {
                current.points.push(point);
                current.pixels.push(pixel);
                visible_points.push(p);
            }
        }
        let moved = displacements(&current, &view, &after, &flow(&view.image, &after.image)?);
        let after_cloud = after.cloud(2);
        let after_labels = after.labels_at(&after_cloud)?;
        segmentation =
            Segmentation::first_look(after_cloud.points, InteractiveSettings::default(), seed);
        let now_visible = seen(&after_labels);
        if now_visible < visible {
            trial.pushes_losing_an_object += 1;
        }
        visible = now_visible;
        // Correspondences: the points the flow carried, before and after.
        let mut before_points = Vec::new();
        let mut after_points = Vec::new();
        let mut position = std::collections::HashMap::new();
        let mut carried = vec![None; at.len()];
        for (j, &p) in visible_points.iter().enumerate() {
            if let Some(d) = moved[j] {
                position.insert(p, before_points.len());
                before_points.push(current.points[j]);
                after_points.push(current.points[j] + d);
                carried[p] = Some(current.points[j] + d);
            }
        }
        for (i, hypothesis) in found.iter().enumerate() {
            if verified[i] {
                continue;
            }
            let members: Vec<usize> = hypothesis
                .points
                .iter()
                .filter_map(|p| position.get(p).copied())
                .collect();
            let verdict = verify(
                &members,
                &before_points,
                &after_points,
                &rigid,
                seed.wrapping_add(k as u64),
            );
            if verdict.object {
                verified[i] = true;
                if !is_object(label_of(hypothesis)) {
                    trial.false_objects += 1;
                }
            }
        }
        at = carried;
        view = after;
    }
    let objects_verified: BTreeSet<u8> = found
        .iter()
        .zip(&verified)
        .filter(|(_, &v)| v)
        .map(|(h, _)| label_of(h))
        .filter(|&l| is_object(l))
        .collect();
    trial.verified_objects = objects_verified.len();
    Ok(trial)
}
