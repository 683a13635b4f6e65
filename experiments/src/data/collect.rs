//! Collecting frames: a scene, a list of actions from the repertoire, and what both eyes see
//! after each, with whether the action succeeded.
//!
//! Actions come from the repertoire file (see `experiments/actions.toml`): looking again,
//! leaning the head on its waist joint for a new viewpoint, and arm actions (push, poke) that move
//! the gripper through waypoints around the target with inverse kinematics. Objects move only
//! through contact and physics.

use crate::data::dataset::Split;
use crate::data::frame::depth_millimetres;
pub use crate::data::frame::{before_of, mask_of, Eye, Frame, FrameInfo, Phase};
pub use crate::data::repertoire::ActionOutcome;
use crate::data::repertoire::{self, perform, SETTLE_STEPS};
use crate::data::repertoire::{Action, Repertoire, RepertoireError};
use crate::data::watching::Watch;
use crate::perception::self_identification::SelfSettings;
use crate::sim::grasping::GraspSettings;
use crate::sim::{arm, Placement, SceneSpec, SimError, Simulator, Snapshot};
use nalgebra::Vector3;
use opencv::core;

/// The frames of one episode: what each eye saw (BGR) and its exact segmentation labels (0
/// nothing, k the scene's object k, one more for the robot).
pub struct Episode {
    pub frames: Vec<Frame>,
    /// What became of each action, in order.
    pub outcomes: Vec<ActionOutcome>,
    /// What both eyes saw just before each arm action (named `…_before_{eye}.png`): with the
    /// frames after it, what motion labels are made from.
    pub before: Vec<Frame>,
    /// The target's label value.
    pub target_label: u8,
    pub state_hash: String,
}

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Repertoire(#[from] RepertoireError),
    #[error("action `{0}` moves the arm, but scene `{1}` has no [robot]")]
    NoArm(String, String),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("labels")]
    Labels(#[from] crate::data::labels::LabelError),
    #[error(transparent)]
    Watch(#[from] crate::data::watching::WatchError),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
    #[error("a session that watches itself cannot be snapshot: its self-model's history is not in the physics")]
    Watched,
}

/// What one action did and what the eyes saw.
pub struct Acted {
    pub outcome: ActionOutcome,
    /// Both eyes after the action.
    pub frames: Vec<Frame>,
    /// Both eyes just before it (arm actions only, which move things).
    pub before: Vec<Frame>,
}

/// A live scene the robot acts in, one action at a time (the interaction loop's view of the
/// simulator). Every action starts from the same robot pose: the head upright, the arm home.
pub struct Session {
    sim: Simulator,
    spec: SceneSpec,
    /// How actions that grasp grasp.
    grasping: GraspSettings,
    /// The robot's self-model, when the session watches itself.
    watch: Option<Watch>,
}

impl Session {
    /// Builds the training scene (objects jittered by `seed`) and lets it settle.
    pub fn new(spec: &SceneSpec, seed: u64) -> Result<Session, CollectError> {
        Session::placed(spec, seed, Placement::Training)
    }

    /// Builds the scene with its objects placed as `placement` says and lets it settle.
    pub fn placed(
        spec: &SceneSpec,
        seed: u64,
        placement: Placement,
    ) -> Result<Session, CollectError> {
        let sim = Simulator::of_scene(spec, seed, placement)?;
        sim.step(SETTLE_STEPS)?;
        Ok(Session {
            sim,
            spec: spec.clone(),
            grasping: GraspSettings::default(),
            watch: None,
        })
    }

    /// From now on the physics stops, failing with [`SimError::Halted`], once `flag` is raised
    /// (a cancelled job's motion ends there, not at its last waypoint).
    pub fn halt_when(&self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.sim.halt_when(flag);
    }

    /// From now on, the robot watches itself act (a self-model per eye, filmed through every
    /// action whether captured or not), and each capture keeps the pixels it takes for its own
    /// body ([`Frame::own_body`]).
    pub fn watch_self(&mut self, settings: SelfSettings) {
        self.watch = Some(Watch::start(&self.sim, settings));
    }

    /// The robot's self-model, when the session watches itself ([`Session::watch_self`]).
    pub fn watch(&self) -> Option<&Watch> {
        self.watch.as_ref()
    }

    /// Why `action` cannot work from here, if the robot can tell before trying (see
    /// [`repertoire::foresee`]); moves nothing.
    pub fn foresee(&self, action: &Action) -> Result<Option<String>, CollectError> {
        Ok(repertoire::foresee(&self.sim, &self.spec, action)?)
    }

    /// Where the target's centre is now (world, metres).
    pub fn target_position(&self) -> Result<Vector3<f64>, CollectError> {
        Ok(repertoire::target_position(&self.sim, &self.spec)?)
    }

    /// The move that brings the target back towards where it began, `push` aimed there, if it
    /// has strayed and the move can work (see [`repertoire::bring_back`]); moves nothing.
    pub fn bring_back(&self, push: &Action) -> Result<Option<Action>, CollectError> {
        Ok(repertoire::bring_back(&self.sim, &self.spec, push)?)
    }

    /// How the actions that grasp will grasp from now on.
    pub fn set_grasping(&mut self, settings: GraspSettings) {
        self.grasping = settings;
    }

    /// Performs `action` as the `step`th of the episode and, if `capture`, returns what both
    /// eyes saw after it (frames named `{step:03}_{action}_{eye}.png`). Replaying the same
    /// actions without capturing reaches the same physical state (rendering does not touch it).
    pub fn act(
        &mut self,
        action: &Action,
        step: usize,
        capture: bool,
    ) -> Result<Acted, CollectError> {
        let moves = action.kind.moves_things();
        if moves && self.spec.robot.is_none() {
            return Err(CollectError::NoArm(
                action.name.clone(),
                self.spec.name.clone(),
            ));
        }
        let mut before = if capture && moves {
            self.capture(
                &format!("{step:03}_{}_before", action.name),
                &action.name,
                Phase::Before,
            )?
        } else {
            Vec::new()
        };
        // Views the action captures on its way (TakeObserve's): each after the first has the
        // one before it as its before frame.
        let (mut views, mut views_before): (Vec<Frame>, Vec<Frame>) = (Vec::new(), Vec::new());
        let mut view = || -> Result<(), CollectError> {
            if !capture {
                return Ok(());
            }
            let k = views.len() / Eye::BOTH.len();
            let stem = format!("{step:03}_{}_view{k}", action.name);
            if k > 0 {
                for last in &views[views.len() - Eye::BOTH.len()..] {
                    let name = format!(
                        "{step:03}_{}_before_view{k}_{}.png",
                        action.name, last.info.eye
                    );
                    views_before.push(last.renamed(name, Phase::Before)?);
                }
            }
            views.extend(self.capture(&stem, &action.name, Phase::After)?);
            Ok(())
        };
        let outcome = perform(&self.sim, &self.spec, action, &self.grasping, &mut view)?;
        let mut frames = views;
        if capture {
            frames.extend(self.capture(
                &format!("{step:03}_{}", action.name),
                &action.name,
                Phase::After,
            )?);
        }
        before.extend(views_before);
        let (sim, spec) = (&self.sim, &self.spec);
        // Back to the start pose (head upright, arm home), so that each action starts alike.
        sim.set_control("lean", 0.0)?;
        if let Some(home) = spec.robot_home() {
            sim.set_gripper(0.0)?;
            let (p, _) = sim.grip_pose()?;
            let mut control = arm::ArmControl::new(sim)?;
            control.move_to(sim, Vector3::new(p[0], p[1], p[2].max(0.2)), 0.3)?;
            control.return_home(sim, &home, 1.5)?;
        }
        sim.step(SETTLE_STEPS)?;
        Ok(Acted {
            outcome,
            frames,
            before,
        })
    }

    /// Both eyes now, named `{stem}_{eye}.png`.
    fn capture(&self, stem: &str, action: &str, phase: Phase) -> Result<Vec<Frame>, CollectError> {
        let (sim, spec) = (&self.sim, &self.spec);
        let mut frames = Vec::new();
        let images = sim.images(&Eye::BOTH.map(|eye| eye.camera()))?;
        for (eye, seen) in Eye::BOTH.into_iter().zip(images) {
            let (image, labels) = (seen.image, seen.labels);
            let depth = depth_millimetres(&seen.depth, sim.width as i32, sim.height as i32)?;
            let mask = mask_of(&labels, spec.target_label())?;
            let (camera_position, camera_orientation, fovy) = sim.camera_pose(eye.camera())?;
            let objects = spec
                .object
                .iter()
                .map(|o| {
                    Ok((
                        o.name.clone(),
                        sim.body_pose(&format!("object:{}", o.name))?,
                    ))
                })
                .collect::<Result<Vec<_>, SimError>>()?;
            let info = FrameInfo {
                name: format!("{stem}_{}.png", eye.camera()),
                action: action.to_string(),
                phase,
                eye,
                joints: sim.joint_positions()?,
                time: sim.time()?,
                camera_position,
                camera_orientation,
                fovy,
                objects,
                target_pixels: core::count_non_zero(&mask)? as usize,
            };
            let own_body = match &self.watch {
                Some(watch) => Some(watch.own_body(eye, &image)?),
                None => None,
            };
            frames.push(Frame {
                info,
                image,
                labels,
                depth: Some(depth),
                own_body,
            });
        }
        Ok(frames)
    }

    /// Performs `actions` as steps `first..`, capturing both eyes after each, into `episode`.
    pub(crate) fn run(
        &mut self,
        actions: &[Action],
        first: usize,
        episode: &mut Episode,
        mut progress: impl FnMut(&str),
    ) -> Result<(), CollectError> {
        for (k, action) in actions.iter().enumerate() {
            progress(&action.name);
            let acted = self.act(action, first + k, true)?;
            episode.outcomes.push(acted.outcome);
            episode.frames.extend(acted.frames);
            episode.before.extend(acted.before);
        }
        episode.state_hash = self.state_hash()?;
        Ok(())
    }

    pub(crate) fn simulator(&self) -> &Simulator {
        &self.sim
    }

    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    /// Lets objects come to rest.
    pub(crate) fn settle(&self) -> Result<(), CollectError> {
        Ok(self.sim.step(SETTLE_STEPS)?)
    }

    /// Where the session is now, to try something from and come back: only without a
    /// self-model (whose history a snapshot does not hold).
    pub fn snapshot(&self) -> Result<Snapshot, CollectError> {
        if self.watch.is_some() {
            return Err(CollectError::Watched);
        }
        Ok(self.sim.snapshot()?)
    }

    /// Back to `snapshot`, taken of this session by [`Session::snapshot`].
    pub fn restore(&mut self, snapshot: &Snapshot) -> Result<(), CollectError> {
        Ok(self.sim.restore(snapshot)?)
    }

    /// A hash of the physics state (positions, velocities, time).
    pub fn state_hash(&self) -> Result<String, CollectError> {
        Ok(self.sim.state_hash()?)
    }
}

/// Runs the named actions of `repertoire` in order, capturing both eyes after each, the robot
/// watching itself if `watch` says how ([`Session::watch_self`]); `progress` is told each
/// action as it starts.
pub fn run_episode(
    spec: &SceneSpec,
    repertoire: &Repertoire,
    names: &[String],
    seed: u64,
    watch: Option<SelfSettings>,
    progress: impl FnMut(&str),
) -> Result<Episode, CollectError> {
    let actions = repertoire.select(names, "the repertoire")?;
    if spec.robot.is_none() {
        if let Some(a) = actions.iter().find(|a| a.kind.moves_things()) {
            return Err(CollectError::NoArm(a.name.clone(), spec.name.clone()));
        }
    }
    let mut session = Session::new(spec, seed)?;
    if let Some(settings) = watch {
        session.watch_self(settings);
    }
    let mut episode = Episode::empty(spec.target_label());
    session.run(&actions, 0, &mut episode, progress)?;
    Ok(episode)
}

impl Episode {
    /// No frames yet, of the object labelled `target_label`.
    pub(crate) fn empty(target_label: u8) -> Episode {
        Episode {
            frames: Vec::new(),
            outcomes: Vec::new(),
            before: Vec::new(),
            target_label,
            state_hash: String::new(),
        }
    }

    /// The frames as a dataset split with oracle (segmentation) labels of the target.
    pub fn oracle_split(&self) -> Result<Split, CollectError> {
        let frames: Vec<&Frame> = self.frames.iter().collect();
        Ok(crate::data::labels::split_with(&frames, |after, _| {
            Ok(Some(mask_of(&after.labels, self.target_label)?))
        })?)
    }
}
