//! The world the interaction loop acts in, as the loop sees it: act (capturing or not), try an
//! action and come back, foresee what cannot work, bring a strayed target back, and a hash of
//! where things are. [`World`] is that much and no more, so that the loop's tests can run it on
//! a small painted world of their own, without MuJoCo, in milliseconds; [`MuJoCo`] opens the
//! real one ([`Session`]) and renders its validation views.
//!
//! Why a trait and not the session itself: the loop's logic (choosing, holding out, retraining,
//! crash safety, what it stores) is most of what can go wrong in a job, and none of it depends
//! on physics. Tests of it should not wait for the simulator.

use crate::data::collect::{Acted, CollectError, Episode, Session};
use crate::data::repertoire::Action;
use crate::perception::self_identification::SelfSettings;
use crate::sim::SceneSpec;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// A live scene the robot acts in, one action at a time.
pub trait World {
    /// Performs `action` as the `step`th of the episode and, if `capture`, returns what both
    /// eyes saw after it (and just before, for an action that moves things). Performing the
    /// same actions again without capturing reaches the same state.
    fn act(&mut self, action: &Action, step: usize, capture: bool) -> Result<Acted, CollectError>;

    /// Performs `action` (capturing) and puts the world back where it was: a try whose
    /// outcome the robot looks at without keeping (`hindsight`'s tries).
    fn try_act(&mut self, action: &Action, step: usize) -> Result<Acted, CollectError>;

    /// Why `action` cannot work from here, if the robot can tell before trying; moves nothing.
    fn foresee(&self, action: &Action) -> Result<Option<String>, CollectError>;

    /// The move that brings the target back towards where it began, `push` aimed there, if it
    /// has strayed and the move can work; moves nothing.
    fn bring_back(&self, push: &Action) -> Result<Option<Action>, CollectError>;

    /// A hash of where everything is now (what a replay must reach again).
    fn state_hash(&self) -> Result<String, CollectError>;
}

/// How a job's world is opened: what stops it, and whether the robot watches itself.
pub struct Opening {
    /// Once raised, the world stops acting (a cancelled job's motion ends at once) and fails
    /// with a halt.
    pub halt: Arc<AtomicBool>,
    /// The robot watches itself act from the start (self-motion labels need its self-model).
    pub watch_self: Option<SelfSettings>,
}

/// Where a job's worlds come from: the training scene it acts in, and the views its detectors
/// are scored on, which it never acts in.
pub trait Worlds: Sync {
    /// The training scene of `scene`, its objects placed by `seed`, settled.
    fn open(
        &self,
        scene: &SceneSpec,
        seed: u64,
        opening: Opening,
    ) -> Result<Box<dyn World>, CollectError>;

    /// The validation views of `scene` for `seed` (see [`crate::data::validation`]); a function of
    /// the two, so that jobs of the same scene and seed may share them.
    fn validation(&self, scene: &SceneSpec, seed: u64) -> Result<Episode, CollectError>;
}

/// The simulated world: MuJoCo through [`Session`].
pub struct MuJoCo;

impl Worlds for MuJoCo {
    fn open(
        &self,
        scene: &SceneSpec,
        seed: u64,
        opening: Opening,
    ) -> Result<Box<dyn World>, CollectError> {
        let mut session = Session::new(scene, seed)?;
        session.halt_when(opening.halt);
        if let Some(settings) = opening.watch_self {
            session.watch_self(settings);
        }
        Ok(Box::new(session))
    }

    fn validation(&self, scene: &SceneSpec, seed: u64) -> Result<Episode, CollectError> {
        crate::data::validation::validation_episode(scene, seed)
    }
}

impl World for Session {
    fn act(&mut self, action: &Action, step: usize, capture: bool) -> Result<Acted, CollectError> {
        Session::act(self, action, step, capture)
    }

    fn try_act(&mut self, action: &Action, step: usize) -> Result<Acted, CollectError> {
        let here = self.snapshot()?;
        let acted = Session::act(self, action, step, true);
        self.restore(&here)?;
        acted
    }

    fn foresee(&self, action: &Action) -> Result<Option<String>, CollectError> {
        Session::foresee(self, action)
    }

    fn bring_back(&self, push: &Action) -> Result<Option<Action>, CollectError> {
        Session::bring_back(self, push)
    }

    fn state_hash(&self) -> Result<String, CollectError> {
        Session::state_hash(self)
    }
}
