//! `discovered` labels: a frame's mask of the object discovery finds nearest a point the user
//! states, made from nothing but what the robot saw and did. No object list, no known
//! position, no simulator label: the frames' colour and depth, the eye's calibration, and the
//! motion between the capture just before an action and the one after it.
//!
//! One action is one push to Patten et al.'s segmentation graph: the view before it is the
//! first look (its static segmentation the prior), the dense optical flow to the view after it
//! the observed motion that updates every edge by Bayes, and the cut at 0.5 gives segments.
//! The label is the segment (of at least 20 points) whose centre on the table is nearest the
//! stated point at the first action, then nearest where it was last found ([`follow`]). An
//! action that moves nothing leaves the static segmentation, which is still
//! a label: touching objects then come out as one, the failure acting is for.

use crate::data::frame::{before_of, Frame};
use crate::perception::interactive::{InteractiveSettings, Segmentation};
use crate::perception::view::{displacements, flow, Cloud, View};
use opencv::core::Mat;
use std::collections::{BTreeMap, BTreeSet};

/// Why a frame has no `discovered` label.
#[derive(Debug, thiserror::Error)]
pub enum DiscoveredError {
    #[error("frame `{0}` has no depth (stored before evovis kept it): discovery needs it")]
    NoDepth(String),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

/// The mask (0/255) of the discovered object nearest `near` (x, y on the table, metres) in the
/// frame `after` an action, from the frame `before` it (the same eye), with where that object
/// is now; `None` when no discovered object qualifies (whole in view, on the table, within
/// `REACH` of `near`). The table's RANSAC draws from a seed
/// made of the frame's name, so the label is a function of the two frames alone.
fn discovered_mask(
    before: &Frame,
    after: &Frame,
    near: [f64; 2],
    settings: &InteractiveSettings,
) -> Result<Option<(Mat, [f64; 2])>, DiscoveredError> {
    let view = |f: &Frame| {
        f.view()?
            .ok_or_else(|| DiscoveredError::NoDepth(f.info.name.clone()))
    };
    let (first, then) = (view(before)?, view(after)?);
    let seed = name_seed(&after.info.name);
    let cloud = first.cloud(1);
    let segmentation = Segmentation::first_look(cloud.points.clone(), settings.clone(), seed);
    let moved = displacements(&cloud, &first, &then, &flow(&first.image, &then.image)?);
    let then_cloud = then.cloud(1);
    let segmentation = segmentation.after_push(&moved, then_cloud.points.clone(), seed);
    let segments = segmentation.point_segments();
    let whole = whole_objects(&segmentation, &segments, &then_cloud, &then);
    let Some((segment, centre)) =
        target_segment_among(&segmentation, &segments, near, |s| whole.contains(&s))
            .filter(|(_, c)| (c[0] - near[0]).hypot(c[1] - near[1]) <= REACH)
    else {
        return Ok(None);
    };
    let mask = segment_mask(&then, &then_cloud, &segments, Some(segment))?;
    Ok((opencv::core::count_non_zero(&mask)? > 0).then_some((mask, centre)))
}

/// Every after-capture's discovered mask among `frames` (captures after actions and just
/// before them, in any order), by name, following the object from action to action as
/// Patten's trials do: in each eye, the first action's label is the object nearest `near`,
/// each later one the object nearest where that eye last found it (an object the actions
/// moved away from the stated point is still the one learnt). Captures with no capture just
/// before them (looks, leans) get none and leave the point where it was.
pub fn follow(
    frames: &[&Frame],
    near: [f64; 2],
    settings: &InteractiveSettings,
) -> Result<BTreeMap<String, Mat>, DiscoveredError> {
    let mut afters: Vec<&Frame> = frames
        .iter()
        .copied()
        .filter(|f| !f.info.is_before())
        .collect();
    afters.sort_by(|a, b| {
        a.info
            .time
            .total_cmp(&b.info.time)
            .then_with(|| a.info.name.cmp(&b.info.name))
    });
    let mut last: BTreeMap<&'static str, [f64; 2]> = BTreeMap::new();
    let mut masks = BTreeMap::new();
    for after in afters {
        let Some(before) = before_of(&after.info, frames.iter().copied()) else {
            continue;
        };
        let point = last.entry(after.info.eye.camera()).or_insert(near);
        if let Some((mask, centre)) = discovered_mask(before, after, *point, settings)? {
            *point = centre;
            masks.insert(after.info.name.clone(), mask);
        }
    }
    Ok(masks)
}

/// The segments that can be an object on the table seen whole: resting on the table (lowest
/// point within `ON_TABLE` of it) and clear of the image's border. In the loop's views the
/// arm is often in sight after its action, reaching in from the border and hovering; trials
/// bring it home before they look.
fn whole_objects(
    segmentation: &Segmentation,
    segments: &[Option<usize>],
    cloud: &Cloud,
    view: &View,
) -> BTreeSet<usize> {
    let (w, h) = (view.camera.width as i32, view.camera.height as i32);
    let table = segmentation.table_height();
    let mut lowest: BTreeMap<usize, f64> = BTreeMap::new();
    let mut cut = BTreeSet::new();
    for ((p, &(c, r)), s) in segmentation.points.iter().zip(&cloud.pixels).zip(segments) {
        let Some(s) = *s else { continue };
        let low = lowest.entry(s).or_insert(f64::INFINITY);
        *low = low.min(p.z);
        if c == 0 || r == 0 || c == w - 1 || r == h - 1 {
            cut.insert(s);
        }
    }
    lowest
        .into_iter()
        .filter(|(s, low)| low - table <= ON_TABLE && !cut.contains(s))
        .map(|(s, _)| s)
        .collect()
}

/// How far (metres) from where it was last found the object may be now: what one action moves
/// an object (a push is 10 cm), and more. Without it, a view in which the object is not found
/// whole hands the label to whatever else is nearest, and the label then follows that.
const REACH: f64 = 0.12;

/// How far above the table (metres) an object's lowest point may be seen: a resting object's
/// base, less what the depth's millimetres and the table's fit blur.
const ON_TABLE: f64 = 0.02;

/// A stable seed from a frame's name (FNV-1a).
fn name_seed(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Where each segment's points are, on the table (x, y) and how many; `segments` are the
/// segmentation's `point_segments`.
fn segment_centres(
    segmentation: &Segmentation,
    segments: &[Option<usize>],
) -> BTreeMap<usize, (f64, f64, usize)> {
    let mut sums: BTreeMap<usize, (f64, f64, usize)> = BTreeMap::new();
    for (p, s) in segmentation.points.iter().zip(segments) {
        if let Some(s) = *s {
            let e = sums.entry(s).or_default();
            e.0 += p.x;
            e.1 += p.y;
            e.2 += 1;
        }
    }
    sums.into_iter()
        .map(|(s, (x, y, n))| (s, (x / n as f64, y / n as f64, n)))
        .collect()
}

/// The segment (of at least 20 points) whose centre is nearest `near` on the table, and that
/// centre; `None` when no segment qualifies. `segments` are the segmentation's
/// `point_segments`.
pub(crate) fn target_segment(
    segmentation: &Segmentation,
    segments: &[Option<usize>],
    near: [f64; 2],
) -> Option<(usize, [f64; 2])> {
    target_segment_among(segmentation, segments, near, |_| true)
}

/// [`target_segment`] among the segments `admit` lets through.
fn target_segment_among(
    segmentation: &Segmentation,
    segments: &[Option<usize>],
    near: [f64; 2],
    admit: impl Fn(usize) -> bool,
) -> Option<(usize, [f64; 2])> {
    let distance = |c: &(f64, f64, usize)| (c.0 - near[0]).hypot(c.1 - near[1]);
    segment_centres(segmentation, segments)
        .into_iter()
        .filter(|(s, c)| c.2 >= 20 && admit(*s))
        .min_by(|a, b| distance(&a.1).total_cmp(&distance(&b.1)))
        .map(|(s, c)| (s, [c.0, c.1]))
}

/// The mask of `segment`'s pixels in the view (closed by a 3×3 step, as the points of one
/// pixel stride leave no gaps but the graph's dropped voxels do).
pub(crate) fn segment_mask(
    view: &View,
    cloud: &Cloud,
    segments: &[Option<usize>],
    segment: Option<usize>,
) -> Result<opencv::core::Mat, opencv::Error> {
    use opencv::prelude::*;
    let mut mask = opencv::core::Mat::zeros(
        view.camera.height as i32,
        view.camera.width as i32,
        opencv::core::CV_8UC1,
    )?
    .to_mat()?;
    if let Some(segment) = segment {
        for (&(c, r), s) in cloud.pixels.iter().zip(segments) {
            if *s == Some(segment) {
                *mask.at_2d_mut::<u8>(r, c)? = 255;
            }
        }
        let kernel = opencv::imgproc::get_structuring_element(
            opencv::imgproc::MORPH_RECT,
            opencv::core::Size::new(3, 3),
            opencv::core::Point::new(-1, -1),
        )?;
        let mut closed = opencv::core::Mat::default();
        opencv::imgproc::morphology_ex(
            &mask,
            &mut closed,
            opencv::imgproc::MORPH_CLOSE,
            &kernel,
            opencv::core::Point::new(-1, -1),
            1,
            opencv::core::BORDER_CONSTANT,
            opencv::imgproc::morphology_default_border_value()?,
        )?;
        mask = closed;
    }
    Ok(mask)
}
