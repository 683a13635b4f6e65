//! The interaction-learning loop: one job, in five named steps.
//!
//! Each step is a function of what it reads and returns what it made, so that `run_steps`
//! reads as the loop goes: `resume` gives the job's [`Plan`] (what it works with, unchanged
//! while it runs), its [`Robot`] (the world it acts in and the frames it has collected, which
//! only `act` extends) and where it left off; `act` returns what it did, `label` the frames to
//! learn from, `retrain` the new detectors and the step's record, `measure` the new resume point.
//!
//! 1. [`resume`](act::resume): read what the job has stored (its resume point, the recorded
//!    actions, the collected frames, the evolver's checkpoints), and collect the validation
//!    views if none are stored yet: other lighting, other viewpoints, objects re-jittered (or
//!    placed as the scene's `[validation]` says), which the detectors never train on and which
//!    are always scored against oracle masks.
//! 2. [`replay`](act::replay): bring a fresh world (same seed, same physics) to where the
//!    job left off by performing its recorded actions again (their recorded parameters),
//!    without capturing.
//! 3. [`act`](act::act), for each step from the resume point to the budget: step 0 is the
//!    baseline (a static look, or with motion or discovered labels the first arm action); later steps perform
//!    the action the strategy picks from the measured history, among the actions that have
//!    not failed since the target last moved and that the robot does not foresee failing from
//!    here (a waypoint beyond the arm's reach, a push that would pass over the target's top, a
//!    grasp of a top wider than the fingers open, the target off the table: see
//!    [`experiments::data::repertoire::foresee`]); none left, it brings the target back towards where it
//!    began (`push` aimed there), or looks again if that cannot work; an action taken before is
//!    performed with parameters drawn anew from the seed, the action and how often it was
//!    taken (common random numbers across strategies). The action as performed,
//!    its frames and its MCAP recording are stored in one transaction. An action recorded
//!    before a takeover is not performed again.
//! 4. [`label`](retrain::label), then [`retrain`](retrain::retrain): every target's frames so far are
//!    labelled by the job's label source and divided into those the robot fits and those it
//!    holds out (one eye of each step after the baseline, see [`holdout`]); its detector evolves
//!    again on the first, from its current best genome or the
//!    stored checkpoint, checkpointing every few generations. The held-out frames choose among
//!    the islands' detectors, and the choice replaces its parent only if it is better there by
//!    `min_improvement`; a step whose frames repeat earlier ones retrains nothing. The step's
//!    detector is scored on its training frames, the held-out frames and the validation views.
//! 5. [`measure`](measure::measure): the action's reward (the change it brought on the held-out
//!    frames, averaged over targets: what the strategies learn from) and the new detectors'
//!    uncertainty on each action's latest views; then the step's metrics, detectors, fitness
//!    and new resume point, in one transaction. The validation views only score: no choice of
//!    the loop reads them.
//!
//! Crash safety: every write is fenced by the lease's epoch, and each step's writes are one
//! transaction (the action's) plus one (the step's), with checkpoints in between. A job taken
//! over by another worker therefore does no step twice and writes no row twice.

mod act;
pub mod holdout;
mod measure;
mod retrain;
pub mod stored;

pub use measure::uncertainty;

use crate::spec::JobSpec;
use crate::store::Store;
use cgp::{Genome, Sample};
use db::{ActionRecord, Database, DbError, Lease, StoredCheckpoint};
use experiments::data::repertoire::Action;
use experiments::sim::SceneSpec;
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use stored::StoredFrames;

/// Where a job stands after its last finished step (stored as the job's `progress`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Progress {
    /// The last finished step (0 is the baseline).
    pub step: usize,
    pub best: BTreeMap<String, Genome>,
    /// Generations evolved so far, per target.
    pub generations: BTreeMap<String, u64>,
    /// Validation MCC per target after the last step (it scores; nothing chooses by it).
    pub validation_mcc: BTreeMap<String, f64>,
    /// MCC per target on the robot's own held-out frames after the last step (see
    /// [`holdout`]); none before the first action.
    #[serde(default)]
    pub holdout_mcc: BTreeMap<String, f64>,
    /// (action, the change it brought on the robot's held-out frames, averaged over targets) of
    /// steps 1..=step: the reward strategies learn from.
    pub history: Vec<(String, f64)>,
    /// The detectors' uncertainty on each action's latest views.
    pub uncertainty: BTreeMap<String, f64>,
    /// Per target, the committee of its last retraining: every island's final detector (see
    /// [`measure::uncertainty`]); a step that retrains nothing keeps the one before.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub committee: BTreeMap<String, Vec<Genome>>,
    /// Actions that failed since the target last moved, which no strategy chooses.
    #[serde(default)]
    pub infeasible: BTreeSet<String>,
    /// The context ([`crate::strategy::context`]) of the action taken at each step of
    /// `history`, as it was when chosen: what LinUCB learns from.
    #[serde(default)]
    pub contexts: Vec<Vec<f64>>,
    /// `hindsight`'s tries: per step, the validation MCC each action reached when tried from
    /// the state the step started in (the ceiling reads the test on purpose).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub tried: BTreeMap<usize, BTreeMap<String, f64>>,
}

impl Progress {
    /// A job's stored resume point, if it has one.
    pub fn of(job: &db::Job) -> anyhow::Result<Option<Progress>> {
        job.progress
            .as_deref()
            .map(|p| {
                serde_json::from_str(p).map_err(|e| {
                    anyhow::anyhow!("job {}: its stored progress is not readable: {e}", job.id)
                })
            })
            .transpose()
    }
}

/// Why a job stopped early.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("the worker is stopping: the job is handed back")]
    Stopped,
    #[error("the lease was lost (taken over or cancelled)")]
    LeaseLost,
    #[error(transparent)]
    Failed(#[from] anyhow::Error),
}

impl From<DbError> for JobError {
    fn from(e: DbError) -> Self {
        match e {
            DbError::LeaseLost { .. } => JobError::LeaseLost,
            other => JobError::Failed(other.into()),
        }
    }
}

/// Errors of the other crates a job meets on its way, as a failed job.
macro_rules! failed_from {
    ($($t:ty),* $(,)?) => {
        $(impl From<$t> for JobError {
            fn from(e: $t) -> Self {
                JobError::Failed(e.into())
            }
        })*
    };
}

failed_from!(
    opencv::Error,
    experiments::DatasetError,
    experiments::data::collect::CollectError,
    experiments::data::labels::LabelError,
    experiments::data::recording::RecordingError,
    crate::store::StoreError,
    experiments::data::repertoire::RepertoireError,
    cgp::SampleError,
    serde_json::Error,
);

/// What one job tells the person watching.
pub trait Reporter: Sync {
    fn line(&self, text: String);
    /// A step (the baseline or an action) is done.
    fn step_done(&self) {}
}

/// What a job runs with: the database and its lease, the job's spec (already read), the store
/// its recordings go to, a flag the heartbeat sets when the lease is lost, and one the worker
/// sets when it is asked to stop.
pub struct JobContext<'a> {
    pub db: &'a Database,
    pub lease: &'a Lease,
    pub spec: &'a JobSpec,
    /// Where MCAP recordings go (under content-addressed keys the actions record).
    pub store: &'a Store,
    /// Set by the heartbeat when the lease is lost (cancelled, taken over): stop at once. An
    /// `Arc` because the simulator holds it too, to stop a motion between physics steps.
    pub lost: &'a Arc<AtomicBool>,
    /// Set when the worker is asked to stop: stop at the next step or generation, to be
    /// handed back.
    pub stop: &'a AtomicBool,
    pub reporter: &'a dyn Reporter,
}

impl JobContext<'_> {
    /// Whether the job may go on: not when its lease is lost or its worker is stopping.
    pub fn check_lease(&self) -> Result<(), JobError> {
        if self.lost.load(Ordering::SeqCst) {
            return Err(JobError::LeaseLost);
        }
        if self.stop.load(Ordering::SeqCst) {
            return Err(JobError::Stopped);
        }
        Ok(())
    }
}

/// Seeds of the evolver per target and step, drawn from the job's seed.
fn evolution_seed(seed: u64, target: usize, step: usize) -> u64 {
    seed.wrapping_mul(1_000_003)
        .wrapping_add((target as u64) << 32)
        .wrapping_add(step as u64)
}

/// What a job works with and does not change while it runs: its context, its scene, the
/// actions it chooses from, the validation views' samples and the evolver's stored
/// checkpoints; and the clock of the step in progress.
struct Plan<'a> {
    cx: &'a JobContext<'a>,
    scene: SceneSpec,
    /// The actions the strategy chooses from.
    actions: Vec<Action>,
    /// Step 0's action.
    baseline: Action,
    /// The repertoire's `push`: aimed at where the target began, the move that brings it back
    /// when nothing the strategy chooses from can work (see
    /// [`experiments::data::repertoire::bring_back`]).
    push: Option<Action>,
    checkpoints: Vec<StoredCheckpoint>,
    /// The validation views' samples, per target (in the spec's order).
    validation: Vec<Vec<Sample>>,
    /// Where the current step's time is going.
    clock: Cell<Clock>,
    /// What labelling the job's frames keeps from one step to the next (each discovered
    /// label made once).
    labels: std::cell::RefCell<experiments::data::labels::LabelMemo>,
}

/// What a job changes as it runs: the training scene it acts in, and every frame it has
/// collected so far (with the validation views).
struct Robot {
    world: Box<dyn experiments::data::world::World>,
    frames: StoredFrames,
}

/// Where a job left off: its resume point and the actions it recorded.
struct Resumed {
    progress: Option<Progress>,
    recorded: Vec<ActionRecord>,
}

/// Seconds spent in each phase of one step ([`db::Phase`]), kept as the step goes and written
/// after its results. A lap clock: each lap charges the time since the previous lap to one
/// phase, so no stretch of the attempt between its first lap and its last goes uncounted, and
/// none counts twice. A `Cell` because the phases are timed inside `&self` methods;
/// `hindsight`'s tries put the clock back as it was before them and charge their whole span to
/// `tries`.
#[derive(Clone, Copy, Debug)]
struct Clock {
    secs: [f64; PHASES],
    /// When the last lap ended.
    since: Instant,
}

const PHASES: usize = <db::Phase as strum::VariantArray>::VARIANTS.len();

impl Clock {
    fn since(start: Instant) -> Clock {
        Clock {
            secs: [0.0; PHASES],
            since: start,
        }
    }

    /// Charges the time from the previous lap to `now` to `phase`.
    fn lap(&mut self, phase: db::Phase, now: Instant) {
        self.secs[phase as usize] += now.saturating_duration_since(self.since).as_secs_f64();
        self.since = self.since.max(now);
    }

    /// The phases that took time, in their order; the next step starts with none.
    fn take(&mut self) -> Vec<(db::Phase, f64)> {
        let phases = <db::Phase as strum::VariantArray>::VARIANTS
            .iter()
            .map(|&p| (p, self.secs[p as usize]))
            .filter(|(_, secs)| *secs > 0.0)
            .collect();
        self.secs = [0.0; PHASES];
        phases
    }
}

impl Plan<'_> {
    /// Charges the time since the previous lap to `phase` of the current step.
    fn lap(&self, phase: db::Phase) {
        let mut clock = self.clock.get();
        clock.lap(phase, Instant::now());
        self.clock.set(clock);
    }

    /// The current step's phases that took time; the next step starts with none.
    fn take_phases(&self) -> Vec<(db::Phase, f64)> {
        let mut clock = self.clock.get();
        let phases = clock.take();
        self.clock.set(clock);
        phases
    }
}

/// Runs (or resumes) one job to its end. Whatever fails once the lease is lost (a motion the
/// simulator halted, a write the fence refused) ends as `LeaseLost`: the job was cancelled or
/// taken over, and nothing of its unfinished step is stored.
pub fn run(cx: &JobContext) -> Result<(), JobError> {
    run_in(cx, &experiments::data::world::MuJoCo)
}

/// [`run`], in the worlds `worlds` opens: the simulator's, or a test's own.
pub fn run_in(
    cx: &JobContext,
    worlds: &dyn experiments::data::world::Worlds,
) -> Result<(), JobError> {
    run_steps(cx, worlds).map_err(|e| match cx.check_lease() {
        Err(JobError::LeaseLost) => JobError::LeaseLost,
        _ => e,
    })
}

fn run_steps(
    cx: &JobContext,
    worlds: &dyn experiments::data::world::Worlds,
) -> Result<(), JobError> {
    let (plan, mut robot, resumed) = act::resume(cx, worlds)?;
    act::replay(&plan, robot.world.as_mut(), &resumed)?;
    // The setup (scene, validation views, simulator, replay) counts with the first step this
    // attempt runs.
    plan.lap(db::Phase::Setup);
    let mut progress = resumed.progress;
    let first = progress.as_ref().map_or(0, |p| p.step + 1);
    for step in first..=cx.spec.budget {
        cx.check_lease()?;
        let previous = progress.take().unwrap_or_default();
        let recorded = resumed.recorded.iter().find(|r| r.step == step as i64);
        let done = act::act(&plan, &mut robot, recorded, step, &previous)?;
        plan.lap(db::Phase::Act);
        let labelled = retrain::label(&plan, &robot.frames, step)?;
        let retrained =
            retrain::retrain(&plan, step, &labelled, &previous, retrain::Retraining::Step)?;
        let next = measure::measure(&plan, &robot.frames, step, &done, &previous, retrained)?;
        // This write counts with the next step's `act` (the last step's, with nothing).
        let phases = plan.take_phases();
        cx.db.record_phases(cx.lease, step as i64, &phases)?;
        progress = Some(next);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Clock;
    use db::Phase;
    use std::time::{Duration, Instant};

    #[test]
    fn the_laps_cover_the_span_from_the_start_to_the_last_lap_once() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut clock = Clock::since(t0);
        clock.lap(Phase::Setup, at(1500));
        clock.lap(Phase::Act, at(4000));
        // The tries: the clock as it was before them, their whole span one lap.
        let before = clock;
        clock.lap(Phase::Evolve, at(5000));
        clock = before;
        clock.lap(Phase::Tries, at(7000));
        clock.lap(Phase::Act, at(7250));
        // A lap that reads an earlier time charges nothing and does not move the clock back.
        clock.lap(Phase::Score, at(7000));
        clock.lap(Phase::Write, at(8000));
        let phases = clock.take();
        assert_eq!(
            phases,
            [
                (Phase::Setup, 1.5),
                (Phase::Act, 2.75),
                (Phase::Tries, 3.0),
                (Phase::Write, 0.75)
            ]
        );
        let total: f64 = phases.iter().map(|(_, s)| s).sum();
        assert_eq!(total, 8.0);
        // The next step starts with nothing charged, from the last lap.
        clock.lap(Phase::Act, at(8500));
        assert_eq!(clock.take(), [(Phase::Act, 0.5)]);
    }
}
