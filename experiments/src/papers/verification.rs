//! Schiebener et al.'s discovery in MuJoCo, as the paper did it: SIFT features matched
//! between the two eyes and triangulated (`discovery::stereo`), object hypotheses fitted to
//! those points (`discovery::shapes`), the largest unverified hypothesis pushed 10 cm towards
//! a central point in front of the robot, the features matched again between the views before
//! and after, and every hypothesis checked for rigid motion (`discovery::rigid`). A hypothesis
//! that moved rigidly is an object; its features that did not follow are dropped and those
//! that moved with it added, after every push. Each hypothesis gets up to `max_pushes` (3)
//! pushes of its own; one that cannot be pushed (out of reach, or no clear place to come
//! down) is set aside without using a push.
//!
//! The objects are speckled (`ObjectSpec::speckle`): the paper's household objects had print
//! on them, and SIFT finds nothing on a flat colour but its edges. The simulator's labels only
//! score: which true object a hypothesis mostly is, and which objects the eye lost.

use crate::data::collect::Session;
use crate::papers::trials::{speckled_pile, TrialError};
use crate::perception::interactive::{InteractiveSettings, Segmentation};
use crate::perception::push_strategy::{placed, PushSettings};
use crate::perception::rigid::{verify, RigidSettings};
use crate::perception::shapes::{hypotheses, ShapeSettings};
use crate::perception::stereo::{correspondences, stereo_features, Features, StereoSettings};
use crate::perception::view::{Eye, View};
use nalgebra::{Point3, Vector3};
use opencv::prelude::MatTraitConst;
use std::collections::{BTreeSet, HashMap};

/// What one verification trial found.
#[derive(Clone, Debug, PartialEq)]
pub struct Verification {
    pub objects: usize,
    pub seed: u64,
    /// Features both eyes matched in the first look.
    pub features: usize,
    pub hypotheses: usize,
    pub pushes: usize,
    /// Pushes after which the eye saw fewer of the objects than before.
    pub pushes_losing_an_object: usize,
    /// True objects (labels) with a verified hypothesis that is mostly them.
    pub verified_objects: usize,
    /// Verified hypotheses that are mostly no object (the table, the robot).
    pub false_objects: usize,
    /// Hypotheses set aside because no push at them was possible.
    pub unpushable: usize,
}

/// The central point objects are pushed towards (x, y), in front of the robot.
const CENTRE: [f64; 2] = [0.0, 0.0];

/// A hypothesis through the trial.
struct Tracked {
    /// Its features, as indices into the current look's features.
    members: Vec<usize>,
    /// The true object it mostly is at the first look (0: none), for scoring only.
    label: u8,
    pushes: usize,
    verified: bool,
    unpushable: bool,
}

/// Both eyes' view now, and the features they match.
fn look(session: &Session, stereo: &StereoSettings) -> Result<(View, Features), TrialError> {
    let left = session.view(Eye::LeftEye)?;
    let right = session.view(Eye::RightEye)?;
    let features = stereo_features(
        (&left.image, &left.camera),
        (&right.image, &right.camera),
        stereo,
    )?;
    Ok((left, features))
}

/// The simulator's label under each feature (scoring only).
fn labels_of(view: &View, features: &Features) -> Result<Vec<u8>, TrialError> {
    Ok(features
        .pixels
        .iter()
        .map(|p| {
            view.labels
                .at_2d::<u8>(p.y.floor() as i32, p.x.floor() as i32)
                .copied()
        })
        .collect::<Result<_, _>>()?)
}

/// The label most of `members` carry, or 0 when none has a majority.
fn majority(members: &[usize], labels: &[u8]) -> u8 {
    let mut counts = [0usize; 256];
    for &k in members {
        counts[labels[k] as usize] += 1;
    }
    let (l, n) = counts
        .iter()
        .enumerate()
        .max_by_key(|&(l, &n)| (n, std::cmp::Reverse(l)))
        .unwrap_or((0, &0));
    if *n * 2 > members.len() {
        l as u8
    } else {
        0
    }
}

/// The largest hypothesis not verified yet with pushes left (the first of equals).
fn next_to_push(tracked: &[Tracked], rigid: &RigidSettings) -> Option<usize> {
    (0..tracked.len())
        .filter(|&i| {
            let t = &tracked[i];
            !t.verified && !t.unpushable && t.pushes < rigid.max_pushes && t.members.len() >= 3
        })
        .max_by_key(|&i| (tracked[i].members.len(), std::cmp::Reverse(i)))
}

/// Where to push a hypothesis of points `now` from, and which way: from its far side, through
/// its centroid, towards the middle of the table.
fn far_side(now: &[Point3<f64>]) -> (Point3<f64>, Vector3<f64>) {
    let centroid =
        Point3::from(now.iter().map(|p| p.coords).sum::<Vector3<f64>>() / now.len() as f64);
    let towards = Vector3::new(CENTRE[0] - centroid.x, CENTRE[1] - centroid.y, 0.0);
    let direction = towards.try_normalize(0.02).unwrap_or_else(Vector3::x);
    let behind = now
        .iter()
        .map(|p| (centroid - p).dot(&direction))
        .fold(0.0, f64::max);
    (centroid - direction * behind, direction)
}

/// Every hypothesis checked against the features matched across a push (`pairs`, before →
/// after) and carried to the after look's features: a rigid one keeps what moved with it.
/// Returns the hypotheses verified for the first time.
fn carry(
    tracked: &mut [Tracked],
    pairs: &[(usize, usize)],
    (features, after_features): (&Features, &Features),
    rigid: &RigidSettings,
    seed_of: impl Fn(usize) -> u64,
) -> Vec<usize> {
    let before: Vec<Point3<f64>> = pairs.iter().map(|&(a, _)| features.points[a]).collect();
    let after: Vec<Point3<f64>> = pairs
        .iter()
        .map(|&(_, b)| after_features.points[b])
        .collect();
    let pair_of: HashMap<usize, usize> = pairs
        .iter()
        .enumerate()
        .map(|(c, &(a, _))| (a, c))
        .collect();
    let mut newly = Vec::new();
    for (h, t) in tracked.iter_mut().enumerate() {
        let members: Vec<usize> = t
            .members
            .iter()
            .filter_map(|m| pair_of.get(m).copied())
            .collect();
        let verdict = verify(&members, &before, &after, rigid, seed_of(h));
        let carried: BTreeSet<usize> = if verdict.object {
            verdict.kept.iter().chain(&verdict.added).copied().collect()
        } else {
            members.into_iter().collect()
        };
        t.members = carried.into_iter().map(|c| pairs[c].1).collect();
        if verdict.object && !t.verified {
            t.verified = true;
            newly.push(h);
        }
    }
    newly
}

/// One trial on the speckled pile of `objects` from `seed`, with at most `pushes` pushes.
pub fn run_verification(
    objects: usize,
    seed: u64,
    pushes: usize,
) -> Result<Verification, TrialError> {
    let spec = speckled_pile(objects, seed)?;
    let mut session = Session::new(&spec, seed)?;
    let stereo = StereoSettings::default();
    let rigid = RigidSettings::default();
    let settings = PushSettings::default();
    let (view, mut features) = look(&session, &stereo)?;
    let labels = labels_of(&view, &features)?;
    let is_object = |l: u8| l >= 1 && (l as usize) <= objects;
    let seen = |labels: &[u8]| {
        labels
            .iter()
            .copied()
            .filter(|&l| is_object(l))
            .collect::<BTreeSet<u8>>()
            .len()
    };
    let found = hypotheses(&features.points, &ShapeSettings::stereo(), seed).hypotheses;
    let mut tracked: Vec<Tracked> = found
        .iter()
        .map(|h| Tracked {
            members: h.points.clone(),
            label: majority(&h.points, &labels),
            pushes: 0,
            verified: false,
            unpushable: false,
        })
        .collect();
    let mut trial = Verification {
        objects,
        seed,
        features: features.len(),
        hypotheses: found.len(),
        pushes: 0,
        pushes_losing_an_object: 0,
        verified_objects: 0,
        false_objects: 0,
        unpushable: 0,
    };
    let mut visible = seen(&labels);
    while trial.pushes < pushes {
        // Pushed from its far side towards the centre.
        let Some(i) = next_to_push(&tracked, &rigid) else {
            break;
        };
        let now: Vec<Point3<f64>> = tracked[i]
            .members
            .iter()
            .map(|&k| features.points[k])
            .collect();
        let (contact, direction) = far_side(&now);
        // Where the objects stand now, for the push's clearance.
        let segmentation = Segmentation::first_look(
            features.points.clone(),
            InteractiveSettings::default(),
            seed,
        );
        let Some(push) = placed(&segmentation, contact, direction, &settings) else {
            tracked[i].unpushable = true;
            trial.unpushable += 1;
            continue;
        };
        session.push(&push)?;
        tracked[i].pushes += 1;
        trial.pushes += 1;
        let (after_view, after_features) = look(&session, &stereo)?;
        let now_visible = seen(&labels_of(&after_view, &after_features)?);
        if now_visible < visible {
            trial.pushes_losing_an_object += 1;
        }
        visible = now_visible;
        // The features matched before → after, and every hypothesis checked against them.
        let pairs = correspondences(&features, &after_features, &stereo)?;
        let seed_of = |h: usize| seed ^ ((trial.pushes as u64) << 32) ^ h as u64;
        let newly = carry(
            &mut tracked,
            &pairs,
            (&features, &after_features),
            &rigid,
            seed_of,
        );
        trial.false_objects += newly
            .iter()
            .filter(|&&h| !is_object(tracked[h].label))
            .count();
        features = after_features;
    }
    trial.verified_objects = tracked
        .iter()
        .filter(|t| t.verified && is_object(t.label))
        .map(|t| t.label)
        .collect::<BTreeSet<u8>>()
        .len();
    Ok(trial)
}
