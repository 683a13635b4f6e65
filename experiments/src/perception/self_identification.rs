//! Self-identification (Lyubova et al.): which of the things that move in the robot's view
//! are its own body, from the images, their depth and the arm's joint angles alone.
//!
//! Each frame, the regions that moved since the last one (image differencing, the regions'
//! contours from the depth image's discontinuities, as the paper refines its proto-objects)
//! are tracked as entities. Each entity's position is quantised into a 12 × 10 grid of cells,
//! and the arm's joint angles into an incremental vocabulary of configurations (a new word
//! when the nearest is farther than a threshold). Over the run, the mutual information
//! MI = H(L) − H(L|A) between an entity's cell L and the configuration word A tells what the
//! robot's joints control: an entity is the robot's own when MI/H(L) exceeds 0.4. Of the
//! rest, one that moves only while connected to another moving entity is an object being
//! handled, one that moves on its own another agent. The paper counts only connections to the
//! robot's entities; here any moving entity counts, so that an object the other agent pushes
//! is an object too.
//!
//! Nothing here reads the simulator's labels or knows the scene's objects (the tidy test
//! holds it to discovery's rule): what is measured against them is in `babbling`.

pub use crate::perception::configurations::{mutual_information, Information, Vocabulary};
use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;
use std::collections::BTreeMap;

/// The settings of self-identification (the paper's where it gives them).
#[derive(Clone, Debug, PartialEq)]
pub struct SelfSettings {
    /// Cells across and down the image an entity's position is quantised to.
    pub grid: [usize; 2],
    /// A new configuration word when the nearest is farther than this (L2 over the arm's
    /// joints, radians).
    pub word_distance: f64,
    /// An entity is the robot's when MI/H(L) exceeds this.
    pub self_share: f64,
    /// Whether MI/H(L) is taken with the small sample's bias out
    /// ([`Information::corrected_share`]).
    pub sample_corrected: bool,
    /// Frames an entity must have moved in before it is given a kind.
    pub min_observations: usize,
    /// A handled object moves connected to another entity in more than this share of its
    /// frames...
    pub object_connected: f64,
    /// ...and alone in less than this share.
    pub object_alone: f64,
    /// A pixel moved when its grey level changed by more than this between frames.
    pub motion_threshold: f64,
    /// Neighbouring pixels whose depth differs by more than this (metres) lie on different
    /// regions.
    pub depth_jump: f64,
    /// Neighbouring pixels where the depth's second difference (the 3 × 3 Laplacian, metres)
    /// exceeds this lie on different regions too: a crease, where an object's face meets the
    /// table it stands on. Without it, an object on the table is one region with the table
    /// (the depth is continuous where they touch), too large to be a moving thing. `None`: no
    /// creases cut.
    pub crease: Option<f64>,
    /// Regions smaller than this (pixels) are noise.
    pub min_area: usize,
    /// Regions larger than this share of the image are the table or the background.
    pub max_area_share: f64,
    /// A region moved when at least this share of its pixels did.
    pub moved_share: f64,
    /// A region that overlaps no entity's last pixels is taken for the entity whose mean
    /// colour (BGR) is nearest, when it is nearer than this (tracking lost, the entity
    /// recognised by its appearance); otherwise it is a new entity.
    pub colour_match: f64,
    /// The robot's own body now is where its parts were seen moving within this many seconds
    /// of its latest motion.
    pub last_motion: f64,
}

impl Default for SelfSettings {
    fn default() -> Self {
        SelfSettings {
            grid: [12, 10],
            word_distance: 0.25,
            self_share: 0.4,
            sample_corrected: false,
            min_observations: 50,
            object_connected: 0.5,
            object_alone: 0.3,
            motion_threshold: 20.0,
            depth_jump: 0.015,
            crease: None,
            min_area: 30,
            max_area_share: 0.3,
            moved_share: 0.08,
            colour_match: 30.0,
            last_motion: 0.5,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SelfError {
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
    #[error("a frame of {got} must be {wanted}, as the first frame was (image and depth alike)")]
    Size { got: String, wanted: String },
    #[error("joint angles: {got} given, but the first frame had {wanted}")]
    Joints { got: usize, wanted: usize },
}

/// What an entity is taken to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum EntityKind {
    /// Too few frames to tell.
    Unknown,
    /// The robot's own body.
    Robot,
    /// An object, moving only while something else moves it.
    Object,
    /// Another agent: moves on its own.
    Agent,
}

/// A thing that moves in view, tracked from frame to frame.
#[derive(Clone, Debug)]
pub struct Entity {
    pub id: usize,
    /// (cell, configuration word) of every frame it moved in.
    pub observations: Vec<(usize, usize)>,
    /// Frames it moved in touching no other moving entity.
    pub alone: usize,
    /// Since when (simulated seconds) it has been taken for the robot, without a break.
    pub robot_since: Option<f64>,
    /// Its pixels in the last frame it moved in (0/255), and that frame's simulated time.
    last: Mat,
    last_time: f64,
    /// Its mean colour (BGR) over the frames it moved in.
    pub colour: [f64; 3],
}

impl Entity {
    pub fn information(&self) -> Information {
        mutual_information(&self.observations)
    }

    /// What it is taken to be, from its statistics so far.
    pub fn kind(&self, settings: &SelfSettings) -> EntityKind {
        let n = self.observations.len();
        if n < settings.min_observations {
            return EntityKind::Unknown;
        }
        let information = self.information();
        let share = if settings.sample_corrected {
            information.corrected_share()
        } else {
            information.share()
        };
        if share > settings.self_share {
            return EntityKind::Robot;
        }
        let alone = self.alone as f64 / n as f64;
        let connected = 1.0 - alone;
        if connected > settings.object_connected && alone < settings.object_alone {
            EntityKind::Object
        } else {
            EntityKind::Agent
        }
    }
}

/// One moving region of one frame, and the entity it was taken for.
#[derive(Clone, Debug)]
pub struct Seen {
    pub entity: usize,
    /// 0/255, the image's size.
    pub mask: Mat,
    /// The entity's kind after this frame.
    pub kind: EntityKind,
}

/// The robot's running model of what is its own: entities, configurations and statistics.
pub struct SelfModel {
    pub settings: SelfSettings,
    pub vocabulary: Vocabulary,
    pub entities: Vec<Entity>,
    /// The last frame's grey image, for differencing.
    previous: Option<Mat>,
    size: Option<(i32, i32, usize)>,
}

impl SelfModel {
    pub fn new(settings: SelfSettings) -> SelfModel {
        SelfModel {
            settings,
            vocabulary: Vocabulary::default(),
            entities: Vec::new(),
            previous: None,
            size: None,
        }
    }

    /// Takes in one frame: `image` (BGR), its `depth` (metres along the view, row by row),
    /// the arm's `joints` when it was taken, and its simulated `time`. Returns the moving
    /// regions it holds, each with its entity (the first frame has none: nothing to
    /// difference against).
    pub fn observe(
        &mut self,
        image: &Mat,
        depth: &[f32],
        joints: &[f64],
        time: f64,
    ) -> Result<Vec<Seen>, SelfError> {
        let (w, h) = (image.cols(), image.rows());
        let (sw, sh, n) = *self.size.get_or_insert((w, h, joints.len()));
        if (sw, sh) != (w, h) || depth.len() != (w * h) as usize {
            return Err(SelfError::Size {
                got: format!("{w}×{h} with {} depths", depth.len()),
                wanted: format!("{sw}×{sh} with {} depths", sw * sh),
            });
        }
        if n != joints.len() {
            return Err(SelfError::Joints {
                got: joints.len(),
                wanted: n,
            });
        }
        let mut grey = Mat::default();
        imgproc::cvt_color(image, &mut grey, imgproc::COLOR_BGR2GRAY, 0)?;
        let Some(previous) = self.previous.replace(grey.try_clone()?) else {
            return Ok(Vec::new());
        };
        let regions = self.moving_regions(&previous, &grey, depth, w, h)?;
        let word = self.vocabulary.word(joints, self.settings.word_distance);
        let found = self.assign(regions, image, time)?;
        // Connected: within 2 pixels of each other.
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_ELLIPSE,
            core::Size::new(5, 5),
            core::Point::new(-1, -1),
        )?;
        let mut widened: BTreeMap<usize, Mat> = BTreeMap::new();
        for (&i, mask) in &found {
            widened.insert(i, widen(mask, &kernel)?);
        }
        let [gx, gy] = self.settings.grid;
        let mut seen = Vec::new();
        for (&i, mask) in &found {
            let mut connected = false;
            for (&j, other) in &found {
                if j != i {
                    let mut both = Mat::default();
                    core::bitwise_and(&widened[&i], other, &mut both, &core::no_array())?;
                    connected |= core::count_non_zero(&both)? > 0;
                }
            }
            let m = imgproc::moments(mask, true)?;
            let (cx, cy) = (m.m10 / m.m00.max(1.0), m.m01 / m.m00.max(1.0));
            let column = ((cx / w as f64 * gx as f64) as usize).min(gx - 1);
            let row = ((cy / h as f64 * gy as f64) as usize).min(gy - 1);
            let e = &mut self.entities[i];
            e.observations.push((row * gx + column, word));
            if !connected {
                e.alone += 1;
            }
            e.last = mask.try_clone()?;
            e.last_time = time;
            let kind = e.kind(&self.settings);
            e.robot_since = match (kind, e.robot_since) {
                (EntityKind::Robot, None) => Some(time),
                (EntityKind::Robot, since) => since,
                _ => None,
            };
            seen.push(Seen {
                entity: i,
                mask: mask.try_clone()?,
                kind,
            });
        }
        Ok(seen)
    }

    /// Each moving region to the entity whose last pixels it overlaps most (at least a fifth of
    /// its own), or recognised by its colour, or a new one; regions taken for one entity are
    /// one mask.
    fn assign(
        &mut self,
        regions: Vec<Mat>,
        image: &Mat,
        time: f64,
    ) -> Result<BTreeMap<usize, Mat>, SelfError> {
        let mut found: BTreeMap<usize, Mat> = BTreeMap::new();
        for region in regions {
            let area = core::count_non_zero(&region)? as f64;
            let mean = core::mean(image, &region)?;
            let colour = [mean[0], mean[1], mean[2]];
            let mut best: Option<(usize, f64)> = None;
            for (i, e) in self.entities.iter().enumerate() {
                let mut both = Mat::default();
                core::bitwise_and(&region, &e.last, &mut both, &core::no_array())?;
                let overlap = core::count_non_zero(&both)? as f64;
                if overlap >= 0.2 * area && best.is_none_or(|(_, b)| overlap > b) {
                    best = Some((i, overlap));
                }
            }
            let distance = |e: &Entity| {
                (0..3)
                    .map(|k| (e.colour[k] - colour[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            let recognised = || {
                self.entities
                    .iter()
                    .enumerate()
                    .filter(|(i, e)| {
                        !found.contains_key(i) && distance(e) < self.settings.colour_match
                    })
                    .min_by(|a, b| distance(a.1).total_cmp(&distance(b.1)))
                    .map(|(i, _)| i)
            };
            let i = match best.map(|(i, _)| i).or_else(recognised) {
                Some(i) => i,
                None => {
                    self.entities.push(Entity {
                        id: self.entities.len(),
                        observations: Vec::new(),
                        alone: 0,
                        robot_since: None,
                        last: region.try_clone()?,
                        last_time: time,
                        colour,
                    });
                    self.entities.len() - 1
                }
            };
            // The appearance follows slowly (a lit side turning, a shadow).
            let e = &mut self.entities[i];
            for (mean, now) in e.colour.iter_mut().zip(colour) {
                *mean += (now - *mean) * 0.1;
            }
            match found.get_mut(&i) {
                Some(mask) => {
                    let mut union = Mat::default();
                    core::bitwise_or(mask, &region, &mut union, &core::no_array())?;
                    *mask = union;
                }
                None => {
                    found.insert(i, region);
                }
            }
        }
        Ok(found)
    }

    /// The pixels the model now takes for the robot's own body (0/255, the frames' size):
    /// where each entity it takes for the robot was last seen moving, in the body's last
    /// motion (within [`SelfSettings::last_motion`] of the latest; a body at rest stays where
    /// it stopped, and a part seen moving long before is no longer where it was). `None`
    /// before the first frame.
    pub fn own_body(&self) -> Result<Option<Mat>, SelfError> {
        let Some((w, h, _)) = self.size else {
            return Ok(None);
        };
        let robot: Vec<&Entity> = self
            .entities
            .iter()
            .filter(|e| e.kind(&self.settings) == EntityKind::Robot)
            .collect();
        let latest = robot.iter().map(|e| e.last_time).fold(f64::MIN, f64::max);
        let recent = robot
            .iter()
            .filter(|e| e.last_time >= latest - self.settings.last_motion)
            .map(|e| &e.last);
        Ok(Some(union(recent, h, w)?))
    }

    /// The pixels of `seen` taken for the robot's own (0/255), of `like`'s size.
    pub fn robot_pixels(seen: &[Seen], like: &Mat) -> Result<Mat, SelfError> {
        let robot = seen.iter().filter(|s| s.kind == EntityKind::Robot);
        Ok(union(robot.map(|s| &s.mask), like.rows(), like.cols())?)
    }

    /// The regions of `now` that moved since `before`: connected pixels without a depth jump
    /// between them, of a plausible size, a share of whose pixels changed. Each is 0/255,
    /// widened by a pixel to take back its contour.
    fn moving_regions(
        &self,
        before: &Mat,
        now: &Mat,
        depth: &[f32],
        w: i32,
        h: i32,
    ) -> Result<Vec<Mat>, SelfError> {
        let s = &self.settings;
        let mut difference = Mat::default();
        core::absdiff(before, now, &mut difference)?;
        let square = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            core::Size::new(3, 3),
            core::Point::new(-1, -1),
        )?;
        let inside = inside_surfaces(s, depth, h, &square)?;
        let mut components = Mat::default();
        let count = imgproc::connected_components(&inside, &mut components, 4, core::CV_32S)?;
        let ids = components.data_typed::<i32>()?;
        let n = count.max(1) as usize;
        let mut area = vec![0usize; n];
        for &id in ids {
            if id > 0 {
                area[id as usize] += 1;
            }
        }
        // Changed pixels are counted over each region and its contour (the pixels the depth
        // jump took from it): a uniformly coloured surface that slides changes at its edges,
        // not inside.
        let mut changed = Mat::default();
        imgproc::threshold(
            &difference,
            &mut changed,
            s.motion_threshold,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        let largest = s.max_area_share * (w * h) as f64;
        let mut regions = Vec::new();
        for (id, &a) in area.iter().enumerate().skip(1) {
            if a < s.min_area || a as f64 > largest {
                continue;
            }
            let pixels: Vec<u8> = ids
                .iter()
                .map(|&i| if i as usize == id { 255 } else { 0 })
                .collect();
            let mask = Mat::from_slice(&pixels)?.reshape(1, h)?.try_clone()?;
            let wide = widen(&mask, &square)?;
            let mut moved_here = Mat::default();
            core::bitwise_and(&wide, &changed, &mut moved_here, &core::no_array())?;
            if (core::count_non_zero(&moved_here)? as f64) >= s.moved_share * a as f64 {
                regions.push(wide);
            }
        }
        Ok(regions)
    }
}

/// The pixels inside a surface (255): no depth jump around them, no crease under them (where
/// `settings` sets one), and something there (not the far plane). `depth` has `h` rows.
fn inside_surfaces(
    s: &SelfSettings,
    depth: &[f32],
    h: i32,
    square: &Mat,
) -> Result<Mat, opencv::Error> {
    let depth_mat = Mat::from_slice(depth)?.reshape(1, h)?.try_clone()?;
    let mut jump = Mat::default();
    imgproc::morphology_ex(
        &depth_mat,
        &mut jump,
        imgproc::MORPH_GRADIENT,
        square,
        core::Point::new(-1, -1),
        1,
        core::BORDER_REPLICATE,
        imgproc::morphology_default_border_value()?,
    )?;
    let jumps = jump.data_typed::<f32>()?;
    // The crease test, where set: the depth's 3 × 3 Laplacian against the setting.
    let second = match s.crease {
        Some(c) => {
            let mut second = Mat::default();
            imgproc::laplacian(
                &depth_mat,
                &mut second,
                core::CV_32F,
                1,
                1.0,
                0.0,
                core::BORDER_REPLICATE,
            )?;
            Some((c, second))
        }
        None => None,
    };
    let creases = match &second {
        Some((c, m)) => Some((*c, m.data_typed::<f32>()?)),
        None => None,
    };
    let creased = |i: usize| creases.is_some_and(|(c, v)| (v[i].abs() as f64) >= c);
    // Pixels inside a surface: no jump around them, and something there (not the far
    // plane).
    let inside: Vec<u8> = jumps
        .iter()
        .zip(depth)
        .enumerate()
        .map(|(i, (&j, &d))| {
            if (j as f64) < s.depth_jump
                && !creased(i)
                && d > 0.0
                && (d as f64) < crate::perception::view::FAR
            {
                255
            } else {
                0
            }
        })
        .collect();
    Mat::from_slice(&inside)?.reshape(1, h)?.try_clone()
}

/// The union of 0/255 `masks` (none: an empty mask of `rows` × `cols`).
fn union<'a>(
    masks: impl Iterator<Item = &'a Mat>,
    rows: i32,
    cols: i32,
) -> Result<Mat, opencv::Error> {
    let mut out = Mat::zeros(rows, cols, core::CV_8UC1)?.to_mat()?;
    for mask in masks {
        let mut both = Mat::default();
        core::bitwise_or(&out, mask, &mut both, &core::no_array())?;
        out = both;
    }
    Ok(out)
}

/// `mask` dilated once by `kernel`.
fn widen(mask: &Mat, kernel: &Mat) -> Result<Mat, opencv::Error> {
    let mut wide = Mat::default();
    imgproc::dilate(
        mask,
        &mut wide,
        kernel,
        core::Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(wide)
}
