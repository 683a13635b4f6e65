//! Discovery trials, Patten et al.'s experiment (section VI-B) in MuJoCo: a generated pile of
//! touching objects, a push strategy choosing pushes from the robot's own view, and Patten's F1
//! after 0, 1, … pushes. A [`DiscoverySpec`] (TOML, `experiments/specs/discovery.toml`) names
//! the clutter levels, strategies and seeds; `evovis discover` runs it and prints the table.
//!
//! The simulator's labels score each view and count objects lost from it; the strategy and
//! the segmentation never see them.

use crate::data::collect::{CollectError, Session};
use crate::data::discovered::{segment_mask, target_segment};
use crate::perception::actor_events::EventsSeen;
use crate::perception::graph::PushEnd;
use crate::perception::interactive::{InteractiveSettings, PushWatch, Segmentation};
use crate::perception::push_strategy::{choose, Push, PushSettings, PushStrategy};
use crate::perception::score::f1_score;
use crate::perception::view::{displacements, flow, Cloud, Eye, View};
use crate::sim::{SceneError, SceneSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::ops::ControlFlow;

/// An experiment of discovery trials, as its file says.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscoverySpec {
    pub name: String,
    /// The clutter levels: how many touching objects a pile has (1 to 8 each).
    pub objects: Vec<usize>,
    pub strategies: Vec<PushStrategy>,
    /// Trials per level and strategy; trial k's pile and draws come from seed `first_seed + k`.
    pub seeds: u64,
    #[serde(default = "one")]
    pub first_seed: u64,
    /// Pushes per trial (the paper: 3).
    #[serde(default = "three")]
    pub pushes: usize,
    /// Watch each push every this many seconds and end it when Patten et al.'s rules say so
    /// (`discovery::graph::push_end`); without it every push goes its full length.
    #[serde(default)]
    pub end_early: Option<f64>,
    /// What `--events` sees Arsenio's events in: `brightness` (the paper's, the default) or
    /// `depth_beside_body` (depth motion, the self-model's body out of the contact test).
    #[serde(default)]
    pub events_seen: EventsSeen,
    /// Where the head's eyes are (world, metres), still looking at the pile: the scene's
    /// default, [0, -0.55, 0.5], when unset. The arm reaches from x = -0.6. For the trials
    /// and `--events`; `--verify` keeps its own close look.
    #[serde(default)]
    pub eye_from: Option<[f64; 3]>,
}

fn one() -> u64 {
    1
}
fn three() -> usize {
    3
}

#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    #[error("{file}: {message}")]
    Spec { file: String, message: String },
    #[error("the generated pile")]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Collect(#[from] CollectError),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

impl DiscoverySpec {
    /// Reads and checks a spec; errors name the file and the field.
    pub fn from_toml(text: &str, file: &str) -> Result<DiscoverySpec, TrialError> {
        let bad = |message: String| TrialError::Spec {
            file: file.into(),
            message,
        };
        let spec: DiscoverySpec = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        if spec.objects.is_empty() || spec.objects.iter().any(|&n| !(1..=8).contains(&n)) {
            return Err(bad(format!(
                "`objects` must list clutter levels of 1 to 8 objects, not {:?}",
                spec.objects
            )));
        }
        if spec.strategies.is_empty() {
            return Err(bad("`strategies` is empty".into()));
        }
        if spec.seeds == 0 {
            return Err(bad("`seeds` must be at least 1".into()));
        }
        if let Some(every) = spec.end_early {
            if !(0.02..=1.0).contains(&every) {
                return Err(bad(format!(
                    "`end_early` = {every}: the seconds between a push's checks must lie in 0.02..=1"
                )));
            }
        }
        if spec.pushes > 10 {
            return Err(bad(format!("`pushes` = {} is more than 10", spec.pushes)));
        }
        if let Some(from) = spec.eye_from {
            let near = (from[0].powi(2) + from[1].powi(2)).sqrt() < 0.2 && from[2] < 0.2;
            if from.iter().any(|v| !v.is_finite()) || from[2] < 0.05 || near {
                return Err(bad(format!(
                    "`eye_from` = {from:?}: the eyes must be above the table (z ≥ 0.05 m) and not in the pile (0.2 m from its centre)"
                )));
            }
        }
        Ok(spec)
    }
}

/// A pile of `objects` touching objects from `seed`: boxes (square to the table's axes) and
/// upright cylinders of 4–6 cm across, each set flush against one placed before it.
pub fn pile(objects: usize, seed: u64) -> Result<SceneSpec, SceneError> {
    pile_scene(objects, seed, None)
}

/// The same pile as [`pile`] (the same objects in the same places) with speckled surfaces and
/// 640×480 eyes of a 25° field of view, for Schiebener et al.'s features matched between the
/// eyes and over time.
pub fn speckled_pile(objects: usize, seed: u64) -> Result<SceneSpec, SceneError> {
    pile_scene(objects, seed, Some(0.35))
}

fn pile_scene(objects: usize, seed: u64, speckle: Option<f64>) -> Result<SceneSpec, SceneError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // (centre x, y, half extent x, y, half height, is a cylinder)
    let mut placed: Vec<([f64; 2], [f64; 2], f64, bool)> = Vec::new();
    for _ in 0..objects {
        let cylinder = rng.random_bool(0.3);
        let half = if cylinder {
            let r = rng.random_range(0.02..0.03);
            [r, r]
        } else {
            [rng.random_range(0.02..0.03), rng.random_range(0.02..0.03)]
        };
        let height = rng.random_range(0.015..0.035);
        let mut centre = [0.0, 0.0];
        if !placed.is_empty() {
            for _ in 0..200 {
                let (c, h, _, _) = placed[rng.random_range(0..placed.len())];
                let side = rng.random_range(0..4);
                let along = rng.random_range(-0.5..0.5);
                let candidate = match side {
                    0 => [c[0] + h[0] + half[0], c[1] + along * h[1]],
                    1 => [c[0] - h[0] - half[0], c[1] + along * h[1]],
                    2 => [c[0] + along * h[0], c[1] + h[1] + half[1]],
                    _ => [c[0] + along * h[0], c[1] - h[1] - half[1]],
                };
                let clear = placed.iter().all(|(o, oh, _, _)| {
                    (candidate[0] - o[0]).abs() >= half[0] + oh[0] - 1e-4
                        || (candidate[1] - o[1]).abs() >= half[1] + oh[1] - 1e-4
                });
                if clear && candidate[0].abs() < 0.15 && candidate[1].abs() < 0.12 {
                    centre = candidate;
                    break;
                }
            }
        }
        placed.push((centre, half, height, cylinder));
    }
    // Features need the objects large in the eyes: a closer look (25° for 45°) at 640×480.
    let (width, height, fovy) = if speckle.is_some() {
        (640, 480, 25.0)
    } else {
        (320, 240, 45.0)
    };
    let mut text = format!(
        "name = \"pile_{objects}_{seed}\"\ntarget = \"o0\"\n\n[view]\nwidth = {width}\nheight = {height}\nfovy = {fovy}\n\n\
         [[light]]\ndirection = [0.3, 0.4, -1.0]\nintensity = 0.7\n\n[[light]]\ndirection = [-0.5, -0.2, -1.0]\n\
         intensity = 0.3\n\n[robot]\nmodel = \"panda\"\nmount = [-0.6, 0.0, 0.0]\n"
    );
    for (k, (centre, half, height, cylinder)) in placed.iter().enumerate() {
        let colour = [
            rng.random_range(0.2..0.9),
            rng.random_range(0.2..0.9),
            rng.random_range(0.2..0.9),
        ];
        let (shape, size) = if *cylinder {
            ("cylinder", format!("[{:.4}, {:.4}]", half[0], height))
        } else {
            (
                "box",
                format!("[{:.4}, {:.4}, {height:.4}]", half[0], half[1]),
            )
        };
        text += &format!(
            "\n[[object]]\nname = \"o{k}\"\nshape = \"{shape}\"\nsize = {size}\nrgba = [{:.3}, {:.3}, {:.3}, 1.0]\n\
             position = [{:.4}, {:.4}]\nyaw = 0.0\njitter = 0.0\n",
            colour[0], colour[1], colour[2], centre[0], centre[1]
        );
        if let Some(share) = speckle {
            text += &format!("speckle = {share}\n");
        }
    }
    SceneSpec::from_toml(&text, &format!("pile_{objects}_{seed}.toml"))
}

/// How a trial sees and pushes.
#[derive(Clone, Debug)]
pub struct TrialSettings {
    /// Which discovered object the trial's views carry masks of (`discovered` labels): the
    /// one nearest this point on the table (x, y, metres) in the first view, then the one
    /// nearest where it was last seen. A property a user can state, not a name the simulator
    /// knows.
    pub target_near: [f64; 2],
    pub pushes: usize,
    pub eye: Eye,
    /// Every how many pixels a view's point is taken.
    pub stride: i32,
    pub segmentation: InteractiveSettings,
    pub push: PushSettings,
    /// See [`DiscoverySpec::end_early`].
    pub end_early: Option<f64>,
    /// See [`DiscoverySpec::eye_from`].
    pub eye_from: Option<[f64; 3]>,
}

impl Default for TrialSettings {
    fn default() -> TrialSettings {
        TrialSettings {
            target_near: [0.0, 0.0],
            pushes: 3,
            eye: Eye::RightEye,
            stride: 1,
            segmentation: InteractiveSettings::default(),
            push: PushSettings::default(),
            end_early: None,
            eye_from: None,
        }
    }
}

/// What one trial measured.
pub struct Trial {
    pub objects: usize,
    pub strategy: PushStrategy,
    pub seed: u64,
    /// Patten's F1 after 0, 1, … pushes, over all the pile's objects (one the eye no longer
    /// sees scores 0; a trial whose strategy found no push keeps its last).
    pub f1: Vec<f64>,
    /// Each push made (none where the strategy found none).
    pub pushes: Vec<Option<Push>>,
    /// After each push, how many objects the eye no longer sees at all.
    pub lost: Vec<usize>,
    /// Each push: how far past its contact the hand went (metres; 0 where none was made), and
    /// which rule ended it early, if one did.
    pub travelled: Vec<f64>,
    pub ended: Vec<Option<PushEnd>>,
    /// Every view (before the pushes, then after each) with the target's discovered mask.
    pub views: Vec<DiscoveredView>,
}

/// A view with the mask discovery gives the target in it: a `discovered` label, made from
/// nothing but what the robot saw and did.
#[derive(Clone)]
pub struct DiscoveredView {
    pub view: View,
    /// 0/255; empty (all 0) when no discovered object qualifies.
    pub mask: opencv::core::Mat,
    /// The true object under most of the mask (for scoring: 0 for none).
    pub true_object: u8,
    /// The mask's pixels (0: no discovered object qualified).
    pub mask_pixels: usize,
}

/// The label under most of a mask's pixels (0 for an empty mask).
fn majority_label(view: &View, mask: &opencv::core::Mat) -> Result<u8, opencv::Error> {
    use opencv::prelude::*;
    let mut counts = [0usize; 256];
    for r in 0..mask.rows() {
        for c in 0..mask.cols() {
            if *mask.at_2d::<u8>(r, c)? > 0 {
                counts[*view.labels.at_2d::<u8>(r, c)? as usize] += 1;
            }
        }
    }
    Ok(counts
        .iter()
        .enumerate()
        .max_by_key(|&(l, &n)| (n, std::cmp::Reverse(l)))
        .filter(|(_, &n)| n > 0)
        .map_or(0, |(l, _)| l as u8))
}

/// Each cloud point's true object (labels 1..=objects), none for the table and the robot.
fn truth(view: &View, cloud: &Cloud, objects: usize) -> Result<Vec<Option<u32>>, opencv::Error> {
    Ok(view
        .labels_at(cloud)?
        .into_iter()
        .map(|l| (l >= 1 && (l as usize) <= objects).then_some(l as u32))
        .collect())
}

/// A trial's start: the pile of `objects` from `seed` in a live scene, the eye's first view,
/// its points, and their first-look segmentation.
pub(crate) struct FirstLook {
    pub session: Session,
    pub view: View,
    pub cloud: Cloud,
    pub segmentation: Segmentation,
}

pub(crate) fn first_look(
    objects: usize,
    seed: u64,
    settings: &TrialSettings,
) -> Result<FirstLook, TrialError> {
    let mut spec = pile(objects, seed)?;
    if let Some(from) = settings.eye_from {
        spec.view.position = from;
    }
    let session = Session::new(&spec, seed)?;
    let view = session.view(settings.eye)?;
    let cloud = view.cloud(settings.stride);
    let segmentation =
        Segmentation::first_look(cloud.points.clone(), settings.segmentation.clone(), seed);
    Ok(FirstLook {
        session,
        view,
        cloud,
        segmentation,
    })
}

/// A push watched every `every` seconds, ended early once `watch` sees the pushed segment
/// stop (Patten's early end): what became of it, and how it ended.
fn push_watched(
    session: &mut Session,
    push: &Push,
    (every, watch): (f64, &PushWatch),
    (view, cloud): (&View, &Cloud),
    settings: &TrialSettings,
) -> Result<(crate::papers::pushing::Pushed, Option<PushEnd>), TrialError> {
    let mut ended = None;
    let mut failed = None;
    let pushed = session.push_monitored(push, settings.eye, every, &mut |now, hand| {
        let moved = flow(&view.image, &now.image).map(|f| displacements(cloud, view, now, &f));
        match moved {
            Ok(moved) => {
                ended = watch.end(&cloud.points, &moved, &hand, &settings.segmentation.graph);
                if ended.is_some() {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            }
            Err(e) => {
                failed = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    Ok((pushed, ended))
}

impl Trial {
    /// Nothing to push: the scene stays as it is, and so do its scores.
    fn nothing_pushed(&mut self) {
        self.pushes.push(None);
        self.travelled.push(0.0);
        self.ended.push(None);
        self.lost.push(*self.lost.last().unwrap_or(&0));
        self.f1.push(*self.f1.last().unwrap_or(&0.0));
    }
}

/// Runs one trial on the pile of `objects` from `seed`.
pub fn run_trial(
    objects: usize,
    strategy: PushStrategy,
    seed: u64,
    settings: &TrialSettings,
) -> Result<Trial, TrialError> {
    let FirstLook {
        mut session,
        mut view,
        mut cloud,
        mut segmentation,
    } = first_look(objects, seed, settings)?;
    let mut trial = Trial {
        objects,
        strategy,
        seed,
        f1: Vec::new(),
        pushes: Vec::new(),
        lost: Vec::new(),
        travelled: Vec::new(),
        ended: Vec::new(),
        views: Vec::new(),
    };
    // Over all the pile's objects: one the eye no longer sees scores 0.
    let scene_f1 = |truth: &[Option<u32>], segments: &[Option<usize>]| {
        f1_score(truth, segments)
            .objects
            .iter()
            .map(|o| o.f1)
            .sum::<f64>()
            / objects as f64
    };
    let mut last = settings.target_near;
    let mut record = |trial: &mut Trial,
                      view: &View,
                      cloud: &Cloud,
                      segmentation: &Segmentation|
     -> Result<(), TrialError> {
        let segments = segmentation.point_segments();
        trial
            .f1
            .push(scene_f1(&truth(view, cloud, objects)?, &segments));
        let target = target_segment(segmentation, &segments, last);
        if let Some((_, centre)) = target {
            last = centre;
        }
        let mask = segment_mask(view, cloud, &segments, target.map(|t| t.0))?;
        let true_object = majority_label(view, &mask)?;
        let mask_pixels = opencv::core::count_non_zero(&mask)? as usize;
        trial.views.push(DiscoveredView {
            view: view.clone(),
            mask,
            true_object,
            mask_pixels,
        });
        Ok(())
    };
    record(&mut trial, &view, &cloud, &segmentation)?;
    for k in 0..settings.pushes {
        let viewpoint = view.camera.pose.translation.vector.into();
        let draw = seed.wrapping_mul(1000).wrapping_add(k as u64);
        let Some(push) = choose(strategy, &segmentation, &viewpoint, &settings.push, draw) else {
            trial.nothing_pushed();
            continue;
        };
        let pushed = match (settings.end_early, segmentation.push_watch(&push.contact)) {
            (Some(every), Some(watch)) => {
                let (pushed, ended) = push_watched(
                    &mut session,
                    &push,
                    (every, &watch),
                    (&view, &cloud),
                    settings,
                )?;
                trial.ended.push(ended);
                pushed
            }
            _ => {
                trial.ended.push(None);
                session.push(&push)?
            }
        };
        trial.travelled.push(pushed.travelled);
        let after = session.view(settings.eye)?;
        let moved = displacements(&cloud, &view, &after, &flow(&view.image, &after.image)?);
        let after_cloud = after.cloud(settings.stride);
        segmentation = segmentation.after_push(&moved, after_cloud.points.clone(), draw);
        let seen: std::collections::BTreeSet<u32> = truth(&after, &after_cloud, objects)?
            .into_iter()
            .flatten()
            .collect();
        trial.lost.push(objects - seen.len());
        trial.pushes.push(Some(push));
        record(&mut trial, &after, &after_cloud, &segmentation)?;
        view = after;
        cloud = after_cloud;
    }
    Ok(trial)
}
