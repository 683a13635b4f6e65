//! Self-identification in MuJoCo: the arm babbles (moves between postures drawn at random)
//! while the scene's other agent wanders and now and then pushes an object, filmed by one
//! eye; what the self-model makes of it, scored against the simulator's labels.
//!
//! The film is the simulator's side: the agent's script may know where objects are. The
//! self-model ([`crate::perception::self_identification`]) is given only the images, their depth and the
//! arm's joint angles; the labels serve the scores alone.

use crate::data::collect::{CollectError, Session};
use crate::data::frame::{mask_of, Eye};
use crate::perception::self_identification::{EntityKind, SelfError, SelfModel, SelfSettings};
use crate::sim::arm::ArmControl;
use crate::sim::{SceneSpec, SimError, Simulator};
use nalgebra::Vector3;
use opencv::core::{self, Mat};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::ops::ControlFlow;

#[derive(Debug, thiserror::Error)]
pub enum BabbleError {
    #[error(transparent)]
    Collect(#[from] CollectError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("self-identification")]
    SelfModel(#[from] SelfError),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

/// How the arm babbles and the film is taken.
#[derive(Clone, Debug)]
pub struct BabbleSettings {
    /// Moves of the arm, each to one of `postures` drawn at the start.
    pub moves: usize,
    pub postures: usize,
    /// Gripper speed, m/s.
    pub speed: f64,
    /// The other agent's speed, m/s.
    pub agent_speed: f64,
    pub eye: Eye,
    /// A glove: the robot's hand painted this colour (RGBA), or its own colours.
    pub glove: Option<[f64; 4]>,
    pub lighting: FilmLighting,
}

/// How the film's colour frames are lit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, strum::IntoStaticStr, strum::EnumString)]
#[strum(serialize_all = "snake_case")]
pub enum FilmLighting {
    /// Lit as every other capture: shadows and reflections ([`Simulator::rgb`]).
    #[default]
    Lit,
    /// Without shadows or reflections ([`Simulator::quick_rgb`]): several times cheaper in
    /// software, so a film can last minutes, as the paper's did. The arm's shadow is then no
    /// moving region of its own.
    Plain,
}

impl Default for BabbleSettings {
    fn default() -> Self {
        BabbleSettings {
            moves: 30,
            postures: 4,
            speed: 0.25,
            agent_speed: 0.25,
            eye: Eye::LeftEye,
            glove: None,
            lighting: FilmLighting::Lit,
        }
    }
}

/// One filmed frame: what the self-model gets (image, depth, the arm's joints) and the
/// simulator's labels (for scoring only).
pub struct BabbleFrame {
    /// Simulated seconds since the film began.
    pub time: f64,
    pub image: Mat,
    pub depth: Vec<f32>,
    pub joints: [f64; 7],
    pub labels: Mat,
    /// The scene objects that moved more than a millimetre since the frame before (the
    /// simulator's poses; for scoring only).
    pub objects_moved: Vec<String>,
}

/// Grip targets the babbling goes between (metres): above the objects, on the arm's side of
/// the table; the agent keeps to the other side (`AGENT_X`).
const POSTURES: ([f64; 2], [f64; 2], [f64; 2]) = ([-0.32, -0.06], [-0.18, 0.18], [0.13, 0.3]);
const AGENT_X: [f64; 2] = [0.04, 0.24];
const AGENT_Y: [f64; 2] = [-0.14, 0.16];

/// Films the arm babbling in `spec` (which needs a `[robot]`; an `[agent]` wanders too):
/// a frame every second control tick (25 a second). The same seed films the same.
pub fn film_babbling(
    spec: &SceneSpec,
    settings: &BabbleSettings,
    seed: u64,
) -> Result<Vec<BabbleFrame>, BabbleError> {
    if spec.robot.is_none() {
        return Err(CollectError::NoArm("babbling".into(), spec.name.clone()).into());
    }
    let session = Session::new(spec, seed)?;
    let sim = session.simulator();
    if let Some(glove) = settings.glove {
        sim.recolour("arm/hand", glove)?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // The agent draws from its own stream: its moves owe nothing to the arm's.
    let mut agent_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let postures: Vec<Vector3<f64>> = (0..settings.postures.max(2))
        .map(|_| {
            let (x, y, z) = POSTURES;
            Vector3::new(
                rng.random_range(x[0]..x[1]),
                rng.random_range(y[0]..y[1]),
                rng.random_range(z[0]..z[1]),
            )
        })
        .collect();
    let mut agent = spec.agent.as_ref().map(|a| Agent {
        at: Vector3::new(a.start[0], a.start[1], a.radius + 0.004),
        path: Vec::new(),
        pause: 0,
    });
    let start = sim.time()?;
    let mut frames = Vec::new();
    let mut tick = 0usize;
    let mut control = ArmControl::new(sim)?;
    let mut at = postures.len();
    let positions = |sim: &Simulator| -> Result<Vec<[f64; 3]>, SimError> {
        spec.object
            .iter()
            .map(|o| {
                let p = sim.body_pose(&format!("object:{}", o.name))?;
                Ok([p[0], p[1], p[2]])
            })
            .collect()
    };
    let mut were = positions(sim)?;
    for _ in 0..settings.moves {
        let next = loop {
            let k = rng.random_range(0..postures.len());
            if k != at {
                break k;
            }
        };
        at = next;
        // A posture out of reach is still a move: where the arm got to is what is filmed.
        let (_error, _) =
            control.move_to_watched(sim, postures[next], settings.speed, &mut |sim| {
                if let Some(agent) = agent.as_mut() {
                    agent.step(sim, spec, settings.agent_speed, &mut agent_rng)?;
                }
                tick += 1;
                if tick.is_multiple_of(2) {
                    let eye = settings.eye.camera();
                    let now = positions(sim)?;
                    let objects_moved = spec
                        .object
                        .iter()
                        .zip(now.iter().zip(&were))
                        .filter(|(_, (a, b))| {
                            (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>() > 1e-6
                        })
                        .map(|(o, _)| o.name.clone())
                        .collect();
                    were = now;
                    frames.push(BabbleFrame {
                        time: sim.time()? - start,
                        image: match settings.lighting {
                            FilmLighting::Lit => sim.rgb(eye)?,
                            FilmLighting::Plain => sim.quick_rgb(eye)?,
                        },
                        depth: sim.depth(eye)?,
                        joints: sim.arm_joints()?,
                        labels: sim.labels(eye)?,
                        objects_moved,
                    });
                }
                Ok(ControlFlow::Continue(()))
            })?;
    }
    Ok(frames)
}

/// The other agent's script: to a point drawn at random on its side of the table, or through
/// an object there (a push), then a pause, and again.
struct Agent {
    at: Vector3<f64>,
    path: Vec<Vector3<f64>>,
    pause: usize,
}

impl Agent {
    /// One control tick (20 ms).
    fn step(
        &mut self,
        sim: &Simulator,
        spec: &SceneSpec,
        speed: f64,
        rng: &mut ChaCha8Rng,
    ) -> Result<(), SimError> {
        if self.pause > 0 {
            self.pause -= 1;
            return Ok(());
        }
        if self.path.is_empty() {
            self.pause = rng.random_range(0..40);
            let z = self.at.z;
            // An object just off the side (within 4 cm) can be pushed back onto it.
            let on_side = |p: &[f64; 7]| (AGENT_X[0] - 0.04..AGENT_X[1]).contains(&p[0]);
            let mut objects = Vec::new();
            for o in &spec.object {
                let p = sim.body_pose(&format!("object:{}", o.name))?;
                if on_side(&p) {
                    objects.push((p, spec.half_width(&o.name)));
                }
            }
            if !objects.is_empty() && rng.random_bool(0.35) {
                // A push: from beside the object, through its centre, until the object's centre
                // is at a point of the agent's side 3-10 cm away, so that it stays there to be
                // pushed again (pushed any way, it soon left the side and was never pushed
                // again).
                let (p, half) = objects[rng.random_range(0..objects.len())];
                let centre = Vector3::new(p[0], p[1], z);
                let reach = half + 0.03;
                let towards = (0..20).find_map(|_| {
                    let to = Vector3::new(
                        rng.random_range(AGENT_X[0]..AGENT_X[1]),
                        rng.random_range(AGENT_Y[0]..AGENT_Y[1]),
                        z,
                    );
                    (0.03..0.10).contains(&(to - centre).norm()).then_some(to)
                });
                if let Some(to) = towards {
                    // Over the objects to where the push starts (walked along the table, the
                    // hand pushed whatever lay on its way there), down, and through.
                    let d = (to - centre).normalize();
                    let start = centre - d * (reach + 0.05);
                    let up = Vector3::new(0.0, 0.0, 0.1);
                    self.path = vec![self.at + up, start + up, start, to - d * reach];
                }
            } else {
                self.path = vec![Vector3::new(
                    rng.random_range(AGENT_X[0]..AGENT_X[1]),
                    rng.random_range(AGENT_Y[0]..AGENT_Y[1]),
                    z,
                )];
            }
            return Ok(());
        }
        let goal = self.path[0];
        let step = speed * 0.02;
        let to = goal - self.at;
        if to.norm() <= step {
            self.at = goal;
            self.path.remove(0);
        } else {
            self.at += to.normalize() * step;
        }
        sim.set_mocap("agent", [self.at.x, self.at.y, self.at.z])
    }
}

/// One entity at the end of a film: what the robot made of it, and whose pixels it mostly was.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EntitySummary {
    pub id: usize,
    pub frames: usize,
    /// MI/H(L) over the film.
    pub share: f64,
    /// Share of its frames it moved touching no other moving entity.
    pub alone: f64,
    pub kind: &'static str,
    /// `robot`, `agent`, `object:NAME` or `background`, from the labels under its regions.
    pub truth: String,
}

/// What self-identification made of a film, against the simulator's labels.
#[derive(Clone, Debug, Default)]
pub struct SelfScores {
    pub summaries: Vec<EntitySummary>,
    /// Frames, and simulated seconds, filmed.
    pub frames: usize,
    pub seconds: f64,
    /// Entities made, and the configuration words.
    pub entities: usize,
    pub words: usize,
    /// Simulated seconds from the arm's first motion to the first entity taken for the
    /// robot; `None` if none ever was.
    pub identified_after: Option<f64>,
    /// From then on, of the moving regions mostly the robot's: the share taken for the robot.
    pub robot_recognised: f64,
    pub robot_regions: usize,
    /// Of the moving regions mostly the other agent's: the share taken for the robot (wrong),
    /// and for another agent.
    pub agent_as_robot: f64,
    pub agent_as_agent: f64,
    pub agent_regions: usize,
    /// Of the regions mostly an object's: the share taken for an object.
    pub object_as_object: f64,
    pub object_regions: usize,
    /// Frames in which a scene object moved (the simulator's poses), per object.
    pub object_moving_frames: std::collections::BTreeMap<String, usize>,
    /// From identification on, per frame in which the robot moved: the pixels taken for the
    /// robot's against its true pixels (precision, recall, IoU, means over frames), and the
    /// share of frames whose attributed pixels are at least 90% the robot's.
    pub precision: f64,
    pub recall: f64,
    pub iou: f64,
    pub frames_precise: f64,
    pub scored_frames: usize,
}

/// The pixels taken for the robot's (`mine`) against its true mask: precision, recall, IoU,
/// and whether any were taken; `None` when the robot is not in view.
fn pixel_scores(mine: &Mat, truth: &Mat) -> Result<Option<(f64, f64, f64, bool)>, BabbleError> {
    let mut both = Mat::default();
    core::bitwise_and(mine, truth, &mut both, &core::no_array())?;
    let (tp, claimed, real) = (
        core::count_non_zero(&both)? as f64,
        core::count_non_zero(mine)? as f64,
        core::count_non_zero(truth)? as f64,
    );
    if real == 0.0 {
        return Ok(None);
    }
    let p = if claimed > 0.0 { tp / claimed } else { 0.0 };
    Ok(Some((
        p,
        tp / real,
        tp / (claimed + real - tp),
        claimed > 0.0,
    )))
}

/// Each entity the model made, with what it mostly was (by the pixels it owned over the film).
fn summaries(
    model: &SelfModel,
    owners: &std::collections::BTreeMap<usize, std::collections::BTreeMap<u8, usize>>,
    settings: &SelfSettings,
    bodies: &[String],
) -> Vec<EntitySummary> {
    model
        .entities
        .iter()
        .map(|e| {
            let owner = owners
                .get(&e.id)
                .and_then(|c| c.iter().max_by_key(|(_, n)| **n).map(|(l, _)| *l))
                .unwrap_or(0);
            EntitySummary {
                id: e.id,
                frames: e.observations.len(),
                share: e.information().share(),
                alone: e.alone as f64 / e.observations.len().max(1) as f64,
                kind: e.kind(settings).into(),
                truth: match owner {
                    0 => "background".into(),
                    l => bodies[l as usize - 1].clone(),
                },
            }
        })
        .collect()
}

/// Runs the self-model over `frames` of `spec` and scores it; also returns, per frame, the
/// pixels taken for the robot's (for pictures).
pub fn identify(
    spec: &SceneSpec,
    frames: &[BabbleFrame],
    settings: &SelfSettings,
) -> Result<(SelfScores, Vec<Mat>), BabbleError> {
    let mut model = SelfModel::new(settings.clone());
    let robot = spec.robot_label();
    let agent = spec.agent_label();
    let mut scores = SelfScores {
        frames: frames.len(),
        seconds: frames.last().map_or(0.0, |f| f.time),
        ..SelfScores::default()
    };
    let (mut recognised, mut agent_robot, mut agent_agent, mut object_object) = (0, 0, 0, 0);
    let (mut precision, mut recall, mut iou, mut precise) = (0.0, 0.0, 0.0, 0usize);
    let mut attributed = Vec::new();
    let first_motion = frames.first().map_or(0.0, |f| f.time);
    // Per entity, its pixels under each label over the film.
    let mut owners: std::collections::BTreeMap<usize, std::collections::BTreeMap<u8, usize>> =
        Default::default();
    for f in frames {
        for o in &f.objects_moved {
            *scores.object_moving_frames.entry(o.clone()).or_default() += 1;
        }
        let seen = model.observe(&f.image, &f.depth, &f.joints, f.time)?;
        let labels = f.labels.data_bytes()?;
        let identified = scores.identified_after.is_some()
            || model.entities.iter().any(|e| e.robot_since.is_some());
        if identified && scores.identified_after.is_none() {
            scores.identified_after = Some(f.time - first_motion);
        }
        let mut robot_moved = false;
        for s in &seen {
            let pixels = s.mask.data_bytes()?;
            let mut counts = std::collections::BTreeMap::<u8, usize>::new();
            for (m, l) in pixels.iter().zip(labels) {
                if *m > 0 {
                    *counts.entry(*l).or_default() += 1;
                }
            }
            for (&l, &c) in &counts {
                *owners.entry(s.entity).or_default().entry(l).or_default() += c;
            }
            let total: usize = counts.values().sum();
            let (&owner, &most) = counts.iter().max_by_key(|(_, c)| **c).unwrap_or((&0, &0));
            if total == 0 || most * 2 < total {
                continue;
            }
            robot_moved |= owner == robot;
            if !identified {
                continue;
            }
            if owner == robot {
                scores.robot_regions += 1;
                recognised += (s.kind == EntityKind::Robot) as usize;
            } else if Some(owner) == agent {
                scores.agent_regions += 1;
                agent_robot += (s.kind == EntityKind::Robot) as usize;
                agent_agent += (s.kind == EntityKind::Agent) as usize;
            } else if owner > 0 {
                scores.object_regions += 1;
                object_object += (s.kind == EntityKind::Object) as usize;
            }
        }
        let mine = SelfModel::robot_pixels(&seen, &f.image)?;
        if identified && robot_moved {
            if let Some((p, r, i, claimed)) = pixel_scores(&mine, &mask_of(&f.labels, robot)?)? {
                scores.scored_frames += 1;
                precision += p;
                recall += r;
                iou += i;
                precise += (claimed && p >= 0.9) as usize;
            }
        }
        attributed.push(mine);
    }
    let share = |k: usize, n: usize| if n > 0 { k as f64 / n as f64 } else { 0.0 };
    scores.robot_recognised = share(recognised, scores.robot_regions);
    scores.agent_as_robot = share(agent_robot, scores.agent_regions);
    scores.agent_as_agent = share(agent_agent, scores.agent_regions);
    scores.object_as_object = share(object_object, scores.object_regions);
    let n = scores.scored_frames;
    let mean = |sum: f64| if n > 0 { sum / n as f64 } else { 0.0 };
    scores.precision = mean(precision);
    scores.recall = mean(recall);
    scores.iou = mean(iou);
    scores.frames_precise = share(precise, n);
    scores.entities = model.entities.len();
    scores.summaries = summaries(&model, &owners, settings, &spec.labelled_bodies());
    scores.words = model.vocabulary.words.len();
    Ok((scores, attributed))
}
