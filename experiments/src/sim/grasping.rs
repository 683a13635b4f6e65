//! The reactive grasp of Schiebener et al.: where to reach and which way to close come from the
//! target's seen points, and touch corrects the rest.
//!
//! Nothing here reads the target's true pose or size. Its points come from the eyes' depth
//! cameras over the pixels of its label (the robot's segmentation of it; the simulator's is
//! exact, so the points' errors are what the eyes cannot see: far sides, hidden faces, which pull
//! the centroid towards the eyes). Their centroid and principal axes on the table's plane give
//! the grasp: the hand comes from the top, its fingers closing across the shorter side. It
//! descends until a touch sensor feels something:
//! - a fingertip: the target is under that finger rather than between the fingers. The hand
//!   lifts, shifts towards that finger and descends again (a correction);
//! - the palm, or nothing down to the lowest height the action allows: the target is between
//!   the fingers, which close.
//!
//! Fingers that close without both touching the target missed it: the arm goes home, the eyes
//! look again and the grasp starts over (a correction). A closed grasp is then checked: lifted a
//! little on friction alone and shaken, it is stable if both fingers still touch the target and
//! their opening has not narrowed (what the hand itself can feel: an object slipping out lets
//! the fingers close). An unstable grasp is let go and started over (a correction). A stable one
//! is made firm (a weld to the hand: MuJoCo's friction alone lets small objects creep out over a
//! long carry). After `max_corrections` the grasp has failed.

use crate::perception::view::{cloud, Eye};
use crate::sim::{arm::ArmControl, camera_of, SimError, Simulator};
use nalgebra::{Matrix2, Point3, SymmetricEigen, Vector2, Vector3};
use opencv::{core, imgproc};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;

/// How the reactive grasp behaves.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GraspSettings {
    /// Corrections after which the grasp has failed.
    pub max_corrections: usize,
    /// Height of the approach above the target's top, metres.
    pub clearance: f64,
    /// Speed of the descent, m/s (slow: touch stops it).
    pub descend_speed: f64,
    /// How far the first fingertip correction shifts the hand, metres (halved each time a
    /// correction turns back on the one before).
    pub shift: f64,
    /// A touch sensor feels something above this force, newtons.
    pub touch_threshold: f64,
    /// Lift of the stability check, metres, and the shake's reach to either side.
    pub check_lift: f64,
    pub shake: f64,
    /// The fingers' opening may narrow this much in the check before the grasp counts as
    /// slipping, metres.
    pub narrowing: f64,
    /// An error added to where the eyes see the target each time they look: a horizontal
    /// offset drawn uniformly within a disc of this radius, metres (0: none). The depth camera
    /// over exact labels sees almost exactly; Schiebener et al.'s robot triangulated features
    /// and saw worse. The error shows what the corrections are worth.
    pub aim_error: f64,
    /// The seed of those errors.
    pub aim_seed: u64,
}

impl Default for GraspSettings {
    fn default() -> GraspSettings {
        GraspSettings {
            max_corrections: 8,
            clearance: 0.09,
            descend_speed: 0.05,
            shift: 0.02,
            touch_threshold: 0.5,
            check_lift: 0.03,
            shake: 0.02,
            narrowing: 0.002,
            aim_error: 0.0,
            aim_seed: 0,
        }
    }
}

/// Control ticks (20 ms) the fingers get to close on the target.
const CLOSE_TICKS: usize = 50;
/// MuJoCo no-slip iterations while an object is held.
pub(crate) const HELD_NOSLIP: u32 = 5;
/// The smallest fingertip correction, metres.
const MIN_SHIFT: f64 = 0.005;
/// Seen points below this height (metres) are on the table, not the target.
const TABLE_LEVEL: f64 = 0.005;
/// Points this close below the top (metres) are the top's, the target's footprint.
const TOP_BAND: f64 = 0.015;
/// A spread this many times larger along one axis than across it is an elongated target.
const ELONGATED: f64 = 1.3;
/// Fewer seen points than this are not a target to grasp.
const MIN_POINTS: usize = 20;

/// The direction of the shorter side of the smallest rectangle around `points` (metres on
/// the table's plane); `None` if OpenCV finds none.
fn shorter_side(points: &[Vector2<f64>]) -> Option<Vector2<f64>> {
    // In tenths of a millimetre: OpenCV's points are single precision.
    let scaled: core::Vector<core::Point2f> = points
        .iter()
        .map(|p| core::Point2f::new((p.x * 1e4) as f32, (p.y * 1e4) as f32))
        .collect();
    let rect = imgproc::min_area_rect(&scaled).ok()?;
    let mut corners = [core::Point2f::default(); 4];
    rect.points(&mut corners).ok()?;
    let edge = |a: usize, b: usize| {
        Vector2::new(
            (corners[b].x - corners[a].x) as f64,
            (corners[b].y - corners[a].y) as f64,
        )
    };
    let (first, second) = (edge(0, 1), edge(1, 2));
    let shorter = if first.norm() <= second.norm() {
        first
    } else {
        second
    };
    (shorter.norm() > 0.0).then(|| shorter.normalize())
}

/// Where to grasp, from what the eyes see of the target.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspPlan {
    /// The centre of the seen top's points on the table's plane (z 0).
    pub centre: Vector3<f64>,
    /// The height of their top (the 95th percentile of their heights), metres.
    pub top: f64,
    /// The fingers' opening axis (horizontal and unit): see [`GraspPlan::from_points`].
    pub across: Vector3<f64>,
    /// Half the top's extent along the grasp's other axis and along `across`, metres.
    pub half_extents: [f64; 2],
    pub points: usize,
}

impl GraspPlan {
    /// The plan from the target's world points; `None` for too few.
    ///
    /// Points at the table's height are dropped: they are pixels on the target's outline whose
    /// depth saw past it. The centre is that of the points near the top (the target's
    /// footprint, seen whole from above, where the side facing the eyes would pull a centroid
    /// of all points towards them). The axis to close across is the points' minor principal
    /// axis when they are clearly elongated (their spread along the major axis at least
    /// `ELONGATED` times that along the minor); a square or round target has no principal axis
    /// worth the name, and then the fingers close across the shorter side of the smallest
    /// rectangle around the top's points (OpenCV's `minAreaRect`): a square box's side, not its
    /// diagonal.
    pub fn from_points(points: &[Point3<f64>]) -> Option<GraspPlan> {
        let points: Vec<Point3<f64>> = points
            .iter()
            .filter(|p| p.z > TABLE_LEVEL)
            .copied()
            .collect();
        if points.len() < MIN_POINTS {
            return None;
        }
        let mut heights: Vec<f64> = points.iter().map(|p| p.z).collect();
        heights.sort_by(f64::total_cmp);
        let top = heights[((heights.len() - 1) as f64 * 0.95).round() as usize];
        let upper: Vec<Vector2<f64>> = points
            .iter()
            .filter(|p| p.z >= top - TOP_BAND)
            .map(|p| Vector2::new(p.x, p.y))
            .collect();
        let all: Vec<Vector2<f64>> = points.iter().map(|p| Vector2::new(p.x, p.y)).collect();
        let footprint: &[Vector2<f64>] = if upper.len() >= MIN_POINTS / 2 {
            &upper
        } else {
            &all
        };
        let centre = footprint.iter().sum::<Vector2<f64>>() / footprint.len() as f64;
        let mean = all.iter().sum::<Vector2<f64>>() / all.len() as f64;
        let covariance = all.iter().fold(Matrix2::zeros(), |c, p| {
            let d = p - mean;
            c + d * d.transpose()
        }) / all.len() as f64;
        let eigen = SymmetricEigen::new(covariance);
        let (minor, major) = (eigen.eigenvalues.imin(), eigen.eigenvalues.imax());
        let spread = |i: usize| eigen.eigenvalues[i].max(0.0).sqrt();
        let across = if spread(major) >= ELONGATED * spread(minor) {
            eigen.eigenvectors.column(minor).into_owned()
        } else {
            shorter_side(footprint).unwrap_or_else(|| eigen.eigenvectors.column(minor).into_owned())
        };
        let across = Vector2::new(across.x, across.y).normalize();
        let along = Vector2::new(-across.y, across.x);
        let half_extent = |a: Vector2<f64>| {
            let (lo, hi) = footprint.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                let t = (p - centre).dot(&a);
                (lo.min(t), hi.max(t))
            });
            (hi - lo) / 2.0
        };
        Some(GraspPlan {
            centre: Vector3::new(centre.x, centre.y, 0.0),
            top,
            across: Vector3::new(across.x, across.y, 0.0),
            half_extents: [half_extent(along), half_extent(across)],
            points: points.len(),
        })
    }

    /// The same plan with its centre moved by `offset` (horizontal).
    pub fn shifted(&self, offset: Vector3<f64>) -> GraspPlan {
        GraspPlan {
            centre: self.centre + Vector3::new(offset.x, offset.y, 0.0),
            ..self.clone()
        }
    }
}

/// The world points both eyes see on pixels labelled `label` (every second pixel).
pub fn seen_points(sim: &Simulator, label: u8) -> Result<Vec<Point3<f64>>, SimError> {
    let mut points = Vec::new();
    for eye in Eye::BOTH {
        // Depth and labels only (not `view_of`): a colour frame costs more than both together.
        let cloud = cloud(&camera_of(sim, eye)?, &sim.depth(eye.camera())?, 2);
        let labels = cloud.labels_in(&sim.labels(eye.camera())?)?;
        points.extend(
            cloud
                .points
                .iter()
                .zip(&labels)
                .filter(|(_, &l)| l == label)
                .map(|(p, _)| *p),
        );
    }
    Ok(points)
}

/// Looks at the target (label `label`) and plans a grasp; `None` if the eyes see too little of it.
pub fn look(sim: &Simulator, label: u8) -> Result<Option<GraspPlan>, SimError> {
    Ok(GraspPlan::from_points(&seen_points(sim, label)?))
}

/// The eyes as a grasp sees through them: the target's label, and the error of where they see
/// it (see [`GraspSettings::aim_error`]).
#[derive(Clone)]
pub struct Sight {
    label: u8,
    error: f64,
    rng: ChaCha8Rng,
}

impl Sight {
    pub fn new(label: u8, settings: &GraspSettings) -> Sight {
        Sight {
            label,
            error: settings.aim_error,
            rng: ChaCha8Rng::seed_from_u64(settings.aim_seed),
        }
    }

    /// Looks at the target and plans a grasp, with the sight's error; `None` if the eyes see
    /// too little of it.
    pub fn look(&mut self, sim: &Simulator) -> Result<Option<GraspPlan>, SimError> {
        let Some(plan) = look(sim, self.label)? else {
            return Ok(None);
        };
        if self.error <= 0.0 {
            return Ok(Some(plan));
        }
        let angle = self.rng.random_range(0.0..std::f64::consts::TAU);
        let radius = self.error * self.rng.random_range(0.0f64..1.0).sqrt();
        Ok(Some(plan.shifted(Vector3::new(
            radius * angle.cos(),
            radius * angle.sin(),
            0.0,
        ))))
    }
}

/// One of the hand's two fingers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Finger {
    Left,
    Right,
}

/// One correction of a grasp, in the order they happened.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Correction {
    /// A fingertip touched first: the hand lifted, shifted towards that finger, came down again.
    Fingertip { finger: Finger },
    /// The fingers closed without both touching the target: looked again, started over.
    Missed,
    /// The stability check failed (the fingers' opening narrowed by `narrowed_mm`, or a finger
    /// lost the target): let go, looked again, started over.
    Unstable { narrowed_mm: f64 },
}

/// What made the hand close.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClosedOn {
    /// The palm felt the target.
    Palm,
    /// Nothing was felt down to the lowest height the action allows.
    Lowest,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspOutcome {
    /// Stable, and made firm.
    Held,
    Failed,
}

/// What became of one grasp: recorded with the action that made it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspRecord {
    pub outcome: GraspOutcome,
    pub corrections: Vec<Correction>,
    /// What made the hand close the last time it closed.
    pub closed_on: Option<ClosedOn>,
    /// The grip's height when the target was held, metres (what putting it back returns to).
    pub grip_height: Option<f64>,
    /// Why it failed, or how it was held.
    pub detail: String,
}

/// The target of a grasp: its body (what the fingers' contacts are checked against) and how
/// the eyes see it.
pub struct GraspTarget<'a> {
    pub body: &'a str,
    pub sight: Sight,
    /// Told each step of the grasp as it happens (what a picture of it needs).
    pub watch: Option<&'a mut dyn FnMut(&Simulator, GraspStep) -> Result<(), SimError>>,
}

/// A step of a grasp, as [`GraspTarget::watch`] is told it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspStep {
    /// Above where the target is seen, about to come down.
    Above,
    /// A fingertip felt something: a correction follows.
    Fingertip(Finger),
    /// The fingers closed (on the palm's touch or at the lowest height).
    Closed,
    /// Stable after the check, and made firm.
    Held,
}

impl GraspStep {
    pub fn caption(self) -> &'static str {
        match self {
            GraspStep::Above => "above the target",
            GraspStep::Fingertip(Finger::Left) => "left fingertip touched",
            GraspStep::Fingertip(Finger::Right) => "right fingertip touched",
            GraspStep::Closed => "closed",
            GraspStep::Held => "held after the shake",
        }
    }
}

impl GraspTarget<'_> {
    fn tell(&mut self, sim: &Simulator, step: GraspStep) -> Result<(), SimError> {
        match self.watch.as_mut() {
            Some(watch) => watch(sim, step),
            None => Ok(()),
        }
    }
}

/// Grasps `target` reactively from `plan`, never lower than the grip height `lowest` (metres,
/// world), moving at `speed` between descents. Returns with the target held (welded) or the
/// hand open; failing is a record, not an error.
pub fn grasp(
    sim: &Simulator,
    control: &mut ArmControl,
    target: &mut GraspTarget,
    mut plan: GraspPlan,
    lowest: f64,
    speed: f64,
    settings: &GraspSettings,
) -> Result<GraspRecord, SimError> {
    let mut record = GraspRecord {
        outcome: GraspOutcome::Failed,
        corrections: Vec::new(),
        closed_on: None,
        grip_height: None,
        detail: String::new(),
    };
    // Each fingertip correction shifts by `step`, halved whenever it turns back on the last
    // one, so that a target barely narrower than the fingers' opening is not stepped over
    // again and again.
    let mut step = settings.shift;
    let mut last_towards: Option<Vector3<f64>> = None;
    loop {
        if record.corrections.len() > settings.max_corrections {
            record.detail = format!("gave up after {} corrections", settings.max_corrections);
            return Ok(record);
        }
        let above = plan.centre + Vector3::z() * (plan.top + settings.clearance).max(lowest);
        control.set_across(Some(plan.across));
        sim.set_gripper(0.04)?;
        let error = control.move_to(sim, above, speed)?;
        if error > 0.03 {
            record.detail = format!(
                "could not reach above the target (off by {:.0} mm): out of reach?",
                error * 1e3
            );
            return Ok(record);
        }
        target.tell(sim, GraspStep::Above)?;
        let bottom = Vector3::new(plan.centre.x, plan.centre.y, lowest);
        let (fingertip, palm) = descend(sim, control, bottom, settings)?;
        if let Some(finger) = fingertip {
            target.tell(sim, GraspStep::Fingertip(finger))?;
            // The target is under that finger: move towards it by a step.
            let fingers = sim.finger_positions()?;
            let (grip, _) = sim.grip_pose()?;
            let f = fingers[finger as usize];
            let towards = Vector3::new(f[0] - grip[0], f[1] - grip[1], 0.0);
            let towards = if towards.norm() > 1e-3 {
                towards.normalize()
            } else {
                plan.across
            };
            record.corrections.push(Correction::Fingertip { finger });
            let grip = Vector3::from(grip);
            control.move_to(sim, Vector3::new(grip.x, grip.y, above.z), speed)?;
            if last_towards.is_some_and(|last| last.dot(&towards) < 0.0) {
                step = (step / 2.0).max(MIN_SHIFT);
            }
            last_towards = Some(towards);
            plan.centre += towards * step;
            continue;
        }
        record.closed_on = Some(if palm {
            ClosedOn::Palm
        } else {
            ClosedOn::Lowest
        });
        let failed = close_on(sim, control, target, &plan, settings)?;
        if let Some(correction) = failed {
            record.corrections.push(correction);
            let Some(seen) = start_over(sim, control, target, above.z, speed)? else {
                record.detail = "lost sight of the target".into();
                return Ok(record);
            };
            plan = seen;
            continue;
        }
        sim.set_noslip(HELD_NOSLIP)?;
        let (grip, _) = sim.grip_pose()?;
        record.grip_height = Some(grip[2] - settings.check_lift);
        record.outcome = GraspOutcome::Held;
        target.tell(sim, GraspStep::Held)?;
        record.detail = format!(
            "held after {} corrections, closed on the {}",
            record.corrections.len(),
            match record.closed_on {
                Some(ClosedOn::Palm) => "palm's touch",
                _ => "lowest height",
            }
        );
        return Ok(record);
    }
}

/// Down to `bottom` until something is felt: the fingertip that felt the target first (none
/// when the palm did, or nothing did), and whether the palm felt it.
fn descend(
    sim: &Simulator,
    control: &mut ArmControl,
    bottom: Vector3<f64>,
    settings: &GraspSettings,
) -> Result<(Option<Finger>, bool), SimError> {
    let threshold = settings.touch_threshold;
    // Down until something is felt (then what was felt decides), or to the bottom.
    let (_, _felt) = control.move_to_watched(sim, bottom, settings.descend_speed, &mut |sim| {
        let t = sim.touch()?;
        let felt = t.left_tip.max(t.right_tip).max(t.palm) > threshold;
        Ok(if felt {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        })
    })?;
    let touch = sim.touch()?;
    let fingertip = if touch.palm > threshold {
        None
    } else if touch.left_tip > threshold || touch.right_tip > threshold {
        Some(if touch.left_tip >= touch.right_tip {
            Finger::Left
        } else {
            Finger::Right
        })
    } else {
        None
    };
    Ok((fingertip, touch.palm > threshold))
}

/// Closes the fingers on the target: `None` when it is held and stable, else why to start over
/// (the fingers closed without both on it, or it moved in the stability check, or (should the
/// check pass with a finger off it) it could not be welded).
fn close_on(
    sim: &Simulator,
    control: &mut ArmControl,
    target: &mut GraspTarget,
    plan: &GraspPlan,
    settings: &GraspSettings,
) -> Result<Option<Correction>, SimError> {
    sim.set_gripper(0.0)?;
    let mut touching = (false, false);
    for _ in 0..CLOSE_TICKS {
        sim.step(10)?;
        touching = sim.touching(target.body)?;
        if touching.0 && touching.1 {
            break;
        }
    }
    // Missed (the fingers closed without both on the target), unstable in the check, or
    // (should the check pass with a finger off it) not weldable: start over.
    Ok(if !(touching.0 && touching.1) {
        Some(Correction::Missed)
    } else {
        // Let the grip settle before the check measures it.
        sim.step(50)?;
        target.tell(sim, GraspStep::Closed)?;
        match stability_check(sim, control, target, plan, settings)? {
            Some(narrowed_mm) => Some(Correction::Unstable { narrowed_mm }),
            None if !sim.grasp(target.body)? => Some(Correction::Unstable { narrowed_mm: 0.0 }),
            None => None,
        }
    })
}

/// The fingers' opening now (the sum of the two finger joints' travel), metres.
fn opening(sim: &Simulator) -> Result<f64, SimError> {
    Ok(sim
        .joint_positions()?
        .iter()
        .filter(|(name, _)| name.ends_with("finger_joint1") || name.ends_with("finger_joint2"))
        .map(|(_, q)| q.abs())
        .sum())
}

/// Lifts the closed hand a little on friction alone and shakes it across the fingers' axis;
/// `None` if the grasp held (both fingers still on the target, the opening no narrower), else
/// by how much the opening narrowed, millimetres. The hand stays lifted.
fn stability_check(
    sim: &Simulator,
    control: &mut ArmControl,
    target: &GraspTarget,
    plan: &GraspPlan,
    settings: &GraspSettings,
) -> Result<Option<f64>, SimError> {
    sim.set_noslip(HELD_NOSLIP)?;
    let start = opening(sim)?;
    let (grip, _) = sim.grip_pose()?;
    let lifted = Vector3::from(grip) + Vector3::z() * settings.check_lift;
    let sideways = Vector3::z().cross(&plan.across) * settings.shake;
    control.move_to(sim, lifted, 0.1)?;
    for side in [1.0, -1.0, 1.0, -1.0, 0.0] {
        control.move_to(sim, lifted + sideways * side, 0.15)?;
    }
    let narrowed = start - opening(sim)?;
    let touching = sim.touching(target.body)?;
    if touching.0 && touching.1 && narrowed <= settings.narrowing {
        Ok(None)
    } else {
        sim.set_noslip(0)?;
        Ok(Some((narrowed * 1e3).max(0.0)))
    }
}

/// Opens the hand, lifts to `height`, goes home and looks again.
fn start_over(
    sim: &Simulator,
    control: &mut ArmControl,
    target: &mut GraspTarget,
    height: f64,
    speed: f64,
) -> Result<Option<GraspPlan>, SimError> {
    sim.set_gripper(0.04)?;
    sim.step(50)?;
    let (grip, _) = sim.grip_pose()?;
    control.move_to(sim, Vector3::new(grip[0], grip[1], height), speed)?;
    let home = control.home();
    control.return_home(sim, &home, 1.5)?;
    sim.step(150)?;
    target.sight.look(sim)
}
