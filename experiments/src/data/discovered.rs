//! `discovered` labels: a frame's mask of the object discovery finds nearest a point the user
//! states, made from nothing but what the robot saw and did. No object list, no known
//! position, no simulator label: the frames' colour and depth, the eye's calibration, and the
//! motion between the capture just before an action and the one after it.
//!
//! One action is one push to Patten et al.'s segmentation graph: the view before it is a look
//! (its static segmentation the prior at the eye's first action; later, the graph the eye had
//! after its last action, carried over by the flow between the two views), the dense optical
//! flow to the view after it the observed motion that updates every edge by Bayes, and the cut
//! at 0.5 gives segments. So the evidence of every earlier action is kept, as over the pushes
//! of one of Patten's trials.
//!
//! The label is the segment (of at least 20 points) whose centre on the table is nearest the
//! stated point at the first action, then nearest where it was last found ([`follow`]), its
//! pixels made exact in the image by GrabCut ([`refined`]). An action that moves nothing
//! leaves the graph as it was, which is still a label: touching objects then come out as one,
//! the failure acting is for. The loop labels the frames so far at every step; [`Following`]
//! makes each frame's label once.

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

/// What an eye's discovery keeps from one action to the next: the segmentation of the view
/// after the last action, with that view and its points, so that the next action's first look
/// starts from its graph instead of from nothing (Patten's graph over a trial's pushes).
#[derive(Clone)]
pub struct Remembered {
    segmentation: Segmentation,
    view: View,
    cloud: Cloud,
}

/// The mask (0/255) of the discovered object nearest `near` (x, y on the table, metres) in the
/// frame `after` an action, from the frame `before` it (the same eye), with where that object
/// is now; `None` when no discovered object qualifies (whole in view, on the table, within
/// `REACH` of `near`). With `memory` (the eye's segmentation after its last action), the view
/// before this action takes that graph's history over, matched by the flow between the two
/// views, instead of starting from its static segmentation alone. Returns what to remember
/// for the next action too. The table's RANSAC draws from a seed made of the frame's name, so
/// the label is a function of the eye's frames up to it.
fn discovered_mask(
    before: &Frame,
    after: &Frame,
    near: [f64; 2],
    settings: &InteractiveSettings,
    memory: Option<&Remembered>,
) -> Result<(Option<(Mat, [f64; 2])>, Remembered), DiscoveredError> {
    let view = |f: &Frame| {
        f.view()?
            .ok_or_else(|| DiscoveredError::NoDepth(f.info.name.clone()))
    };
    let (first, then) = (view(before)?, view(after)?);
    let seed = name_seed(&after.info.name);
    let cloud = first.cloud(1);
    let segmentation = match memory {
        Some(m) => {
            let since = displacements(
                &m.cloud,
                &m.view,
                &first,
                &flow(&m.view.image, &first.image)?,
            );
            m.segmentation.carried(&since, cloud.points.clone(), seed)
        }
        None => Segmentation::first_look(cloud.points.clone(), settings.clone(), seed),
    };
    let moved = displacements(&cloud, &first, &then, &flow(&first.image, &then.image)?);
    let then_cloud = then.cloud(1);
    let segmentation = segmentation.after_push(&moved, then_cloud.points.clone(), seed);
    let segments = segmentation.point_segments();
    let whole = whole_objects(&segmentation, &segments, &then_cloud, &then);
    let found = match target_segment_among(&segmentation, &segments, near, |s| whole.contains(&s))
        .filter(|(_, c)| (c[0] - near[0]).hypot(c[1] - near[1]) <= REACH)
    {
        Some((segment, centre)) => {
            let coarse = segment_mask(&then, &then_cloud, &segments, Some(segment))?;
            let mask = refined(&then.image, &coarse, seed)?;
            (opencv::core::count_non_zero(&mask)? > 0).then_some((mask, centre))
        }
        None => None,
    };
    let memory = Remembered {
        segmentation,
        view: then,
        cloud: then_cloud,
    };
    Ok((found, memory))
}

/// Every after-capture's discovered mask among `frames` (captures after actions and just
/// before them, in any order), by name, following the object from action to action as
/// Patten's trials do: in each eye, the first action's label is the object nearest `near`,
/// each later one the object nearest where that eye last found it (an object the actions
/// moved away from the stated point is still the one learnt), and each action's graph starts
/// from the eye's graph after the action before ([`Remembered`]), so that a second push of
/// the same pile refines the first's segmentation. Captures with no capture just before them
/// (looks, leans) get none and leave the point and the graph as they were.
pub fn follow(
    frames: &[&Frame],
    near: [f64; 2],
    settings: &InteractiveSettings,
) -> Result<BTreeMap<String, Mat>, DiscoveredError> {
    let mut following = Following::new(near, settings.clone());
    following.update(frames)?;
    Ok(following.masks)
}

/// [`follow`] over a growing set of frames, each frame's label made once: a label depends only
/// on the frames up to it, so when a call's frames begin with those of the call before (the
/// same captures, by name and content), only the new ones are taken in. The loop labels every
/// frame so far at every step; without this, a job of nine actions made 45 labels per eye
/// where 9 are new, and the discovered labels' share of a job was about half of it.
pub struct Following {
    near: [f64; 2],
    settings: InteractiveSettings,
    /// Each eye's point to follow and graph to go on from.
    last: BTreeMap<&'static str, [f64; 2]>,
    memories: BTreeMap<&'static str, Remembered>,
    masks: BTreeMap<String, Mat>,
    /// The after-captures taken in, in order: name, and a fingerprint of it and its before.
    taken: Vec<(String, u64)>,
}

impl Following {
    pub fn new(near: [f64; 2], settings: InteractiveSettings) -> Following {
        Following {
            near,
            settings,
            last: BTreeMap::new(),
            memories: BTreeMap::new(),
            masks: BTreeMap::new(),
            taken: Vec::new(),
        }
    }

    /// Whether this follows `near` with `settings`.
    pub fn follows(&self, near: [f64; 2], settings: &InteractiveSettings) -> bool {
        self.near == near && &self.settings == settings
    }

    /// Takes in `frames` (as [`follow`]), from where the last call left off when they begin
    /// with its frames, else from the start; returns every mask of them, by name.
    pub fn update(&mut self, frames: &[&Frame]) -> Result<&BTreeMap<String, Mat>, DiscoveredError> {
        let mut afters: Vec<(&Frame, Option<&Frame>, u64)> = frames
            .iter()
            .copied()
            .filter(|f| !f.info.is_before())
            .map(|after| {
                let before = before_of(&after.info, frames.iter().copied());
                Ok((after, before, fingerprint(after, before)?))
            })
            .collect::<opencv::Result<_>>()?;
        afters.sort_by(|a, b| {
            a.0.info
                .time
                .total_cmp(&b.0.info.time)
                .then_with(|| a.0.info.name.cmp(&b.0.info.name))
        });
        let continues = self.taken.len() <= afters.len()
            && self
                .taken
                .iter()
                .zip(&afters)
                .all(|((name, print), (after, _, p))| *name == after.info.name && print == p);
        if !continues {
            *self = Following::new(self.near, self.settings.clone());
        }
        for &(after, before, print) in &afters[self.taken.len()..] {
            self.taken.push((after.info.name.clone(), print));
            let Some(before) = before else {
                continue;
            };
            let eye = after.info.eye.camera();
            let point = self.last.entry(eye).or_insert(self.near);
            let (found, memory) = discovered_mask(
                before,
                after,
                *point,
                &self.settings,
                self.memories.get(eye),
            )?;
            self.memories.insert(eye, memory);
            if let Some((mask, centre)) = found {
                *point = centre;
                self.masks.insert(after.info.name.clone(), mask);
            }
        }
        Ok(&self.masks)
    }
}

/// A fingerprint of an after-capture and its before-capture (names, times, image and depth
/// bytes): two captures of one name in two tries of a step differ in it.
fn fingerprint(after: &Frame, before: Option<&Frame>) -> opencv::Result<u64> {
    use opencv::prelude::*;
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for f in std::iter::once(after).chain(before) {
        f.info.name.hash(&mut h);
        f.info.time.to_bits().hash(&mut h);
        for m in std::iter::once(&f.image).chain(f.depth.as_ref()) {
            // A view into a larger image has no contiguous bytes: a copy of it does.
            let copy;
            let m = if m.is_continuous() {
                m
            } else {
                copy = m.try_clone()?;
                &copy
            };
            m.data_bytes()?.hash(&mut h);
        }
    }
    Ok(h.finish())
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

/// A discovered segment's mask made exact in the image: GrabCut (Rother et al., 2004) from it.
/// The segment's pixels are coarse: only points in voxels of three or more, closed by one
/// pixel, and the table's fit takes the object's foot with the table; on `sided_block` they
/// gave label MCC 0.67–0.88. So they seed GrabCut's colour models: the segment eroded by 2
/// pixels is the object for certain, the segment itself probably, a band of
/// [`REFINE_BAND`] pixels (at 320 wide) around it probably not, and the rest of the image
/// not (a window around the band alone gave the background model too few of the table's
/// shades and shadows: label MCC 0.66–0.98 where the whole image gave 0.92–0.99). GrabCut's k-means draws from OpenCV's thread-local generator, which
/// is seeded from the frame's name first, so the mask is the same on any thread.
fn refined(image: &Mat, mask: &Mat, seed: u64) -> Result<Mat, opencv::Error> {
    use opencv::core::{self, Point, Rect, Scalar, Size};
    use opencv::imgproc;
    use opencv::prelude::*;
    let disc = |side: i32| {
        imgproc::get_structuring_element(
            imgproc::MORPH_ELLIPSE,
            Size::new(side, side),
            Point::new(-1, -1),
        )
    };
    let morph = |op: i32, side: i32| -> Result<Mat, opencv::Error> {
        let mut out = Mat::default();
        imgproc::morphology_ex(
            mask,
            &mut out,
            op,
            &disc(side)?,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            imgproc::morphology_default_border_value()?,
        )?;
        Ok(out)
    };
    let band = (REFINE_BAND * mask.cols() / 320).max(2);
    let near = morph(imgproc::MORPH_DILATE, 2 * band + 1)?;
    let sure = morph(imgproc::MORPH_ERODE, 5)?;
    if core::count_non_zero(&sure)? == 0 {
        return mask.try_clone();
    }
    let mut classes = Mat::new_rows_cols_with_default(
        mask.rows(),
        mask.cols(),
        core::CV_8UC1,
        Scalar::all(f64::from(imgproc::GC_BGD)),
    )?;
    classes.set_to(&Scalar::all(f64::from(imgproc::GC_PR_BGD)), &near)?;
    classes.set_to(&Scalar::all(f64::from(imgproc::GC_PR_FGD)), mask)?;
    classes.set_to(&Scalar::all(f64::from(imgproc::GC_FGD)), &sure)?;
    core::set_rng_seed(seed as i32)?;
    let (mut background, mut foreground) = (Mat::default(), Mat::default());
    imgproc::grab_cut(
        image,
        &mut classes,
        Rect::default(),
        &mut background,
        &mut foreground,
        REFINE_ITERATIONS,
        imgproc::GC_INIT_WITH_MASK,
    )?;
    // GC_FGD (1) and GC_PR_FGD (3) are the odd classes.
    let mut odd = Mat::default();
    core::bitwise_and(&classes, &Scalar::all(1.0), &mut odd, &core::no_array())?;
    let mut object = Mat::default();
    core::compare(&odd, &Scalar::all(1.0), &mut object, core::CMP_EQ)?;
    Ok(object)
}

/// The band around a discovered segment that GrabCut may take for the object (pixels of a
/// frame 320 wide), and its iterations.
const REFINE_BAND: i32 = 7;
const REFINE_ITERATIONS: i32 = 5;
