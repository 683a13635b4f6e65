//! Steps 1 to 3 of the loop: resume what is stored, replay the recorded actions, act.

use super::retrain::{self, Retraining};
use super::stored::{fnv1a, frame_records, StoredFrames};
use super::{Clock, JobContext, JobError, Plan, Progress, Resumed, Robot};
use crate::store::ArtifactKind;
use crate::strategy::{Pick, Situation, Strategy};
use anyhow::Context;
use cgp::Sample;
use db::{ActionRecord, FrameStep};
use experiments::data::collect::{mask_of, Episode, Frame};
use experiments::data::repertoire::{Action, ActionKind, Look};
use experiments::data::world::{Opening, World, Worlds};
use experiments::perception::self_identification::SelfSettings;
use experiments::sim::SceneSpec;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet};

/// The oracle masks of the validation views: always exact, whatever the training labels.
fn validation_samples(
    scene: &SceneSpec,
    target: &str,
    frames: &[&Frame],
) -> Result<Vec<Sample>, JobError> {
    let label = scene.label_of(target).context("target checked at submit")?;
    frames
        .iter()
        .map(|f| Ok(Sample::new(&f.image, &mask_of(&f.labels, label)?)?))
        .collect()
}

/// The validation views another job of the experiment rendered for the same scene and seed,
/// with the job's id: `validation_episode` is a function of the two, so every strategy's job of
/// a seed would render the same views (a third of a `sided_block` job's time). If an earlier
/// job of the seed is running and has not stored them yet, it is rendering them now (a job
/// stores them before anything else): this one waits for them rather than render them beside
/// it, as two jobs of one seed started together (`--concurrency 2`) did. Only an earlier job
/// is waited for, so two jobs never wait for each other; one whose lease has run out (its
/// worker gone) is not waited for.
fn shared_validation(cx: &JobContext) -> Result<Option<(i64, Vec<db::FrameRecord>)>, JobError> {
    let job = &cx.lease.job;
    // Read once, not at every look while waiting: which jobs render the same views.
    let peers: Vec<i64> = cx
        .db
        .jobs_of(job.experiment_id)?
        .into_iter()
        .filter(|other| other.id != job.id && same_validation(other, cx.spec))
        .map(|other| other.id)
        .collect();
    let mut said_waiting = false;
    loop {
        let mut rendering = None;
        for &other in &peers {
            let records = cx.db.step_frames(other, FrameStep::Validation)?;
            if !records.is_empty() {
                return Ok(Some((other, records)));
            }
            if other < job.id && rendering.is_none() {
                let other = cx.db.job(other)?;
                if other.state == db::JobState::Running {
                    rendering = other.lease_expires.map(|until| (other.id, until));
                }
            }
        }
        let Some((other, until)) = rendering else {
            return Ok(None);
        };
        if until < cx.db.clock()? {
            return Ok(None);
        }
        if !said_waiting {
            cx.reporter.line(format!(
                "job {}: waiting for job {other}, which is rendering the same validation views",
                job.id
            ));
            said_waiting = true;
        }
        cx.check_lease()?;
        std::thread::sleep(SHARED_VIEWS_POLL);
    }
}

/// How often a job waiting for another's validation views looks again.
const SHARED_VIEWS_POLL: std::time::Duration = std::time::Duration::from_millis(200);

/// Whether `other`'s validation views are the ones `spec`'s job would render: the same seed
/// and scene, read from the same files. A job whose spec no longer reads fails on its own; it
/// shares nothing.
fn same_validation(other: &db::Job, spec: &crate::spec::JobSpec) -> bool {
    let Ok(o) = crate::spec::JobSpec::from_stored(&other.spec) else {
        return false;
    };
    (
        o.seed,
        &o.scene_name,
        &o.scene_toml,
        &o.files,
        &o.scene_files,
    ) == (
        spec.seed,
        &spec.scene_name,
        &spec.scene_toml,
        &spec.files,
        &spec.scene_files,
    )
}

/// The seed of the parameters of `action` taken for the `times`th time (1 for its first
/// repeat): common random numbers, so that two strategies that push a second time get the same
/// push, whichever step they take it at.
fn variation_seed(seed: u64, action: &str, times: usize) -> u64 {
    (seed ^ 0x5EED_AC75)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(fnv1a(action.as_bytes()))
        .wrapping_add(times as u64)
}

/// The kind of `kind` as the database keeps it: by its name, which every kind has in the
/// database's closed set (a test checks each).
fn stored_kind(kind: &ActionKind) -> Result<db::ActionKind, JobError> {
    kind.name().parse().map_err(|_| {
        JobError::Failed(anyhow::anyhow!(
            "action kind `{}` has no stored name in db::ActionKind",
            kind.name()
        ))
    })
}

/// The name of looking again at the static view.
const LOOK: &str = "static";

/// Looking again at the static view: the baseline, and the control's every move.
fn look() -> Action {
    Action {
        name: LOOK.into(),
        kind: ActionKind::Look(Look {}),
    }
}

/// Step 1: what the job has stored, with the validation views collected if they are not yet,
/// and its training scene opened.
pub(super) fn resume<'a>(
    cx: &'a JobContext<'a>,
    worlds: &dyn Worlds,
) -> Result<(Plan<'a>, Robot, Resumed), JobError> {
    let start = std::time::Instant::now();
    let (job, spec) = (&cx.lease.job, cx.spec);
    let scene = spec.scene()?;
    let actions = spec
        .repertoire()?
        .select(&spec.actions, "the job's repertoire")?;
    // The baseline: a static look, or with motion or discovered labels the first action
    // that moves things (a look yields neither label to learn from).
    let baseline = if spec.labels.needs_motion() {
        actions
            .iter()
            .find(|a| a.kind.moves_things())
            .cloned()
            .context("a motion or discovered job needs an arm action (checked at submit)")?
    } else {
        look()
    };
    let progress = Progress::of(job)?;
    let recorded = cx.db.actions(job.id)?;
    let mut stored = StoredFrames::from_records(&cx.db.frames(job.id)?)?;
    let checkpoints = cx.db.checkpoints(job.id)?;
    if !stored.has_step(FrameStep::Validation) {
        let records = match shared_validation(cx)? {
            Some((other, records)) => {
                cx.reporter.line(format!(
                    "job {}: the validation views rendered by job {other} (same scene and seed)",
                    job.id
                ));
                records
            }
            None => frame_records(
                FrameStep::Validation,
                &worlds.validation(&scene, spec.seed)?.frames,
            )?,
        };
        cx.db.record_frames(cx.lease, &records)?;
        // Read back as stored whoever rendered them, so that a job scores on the same
        // pixels whether it rendered its views, copied them or resumed.
        stored.0.extend(StoredFrames::from_records(&records)?.0);
    }
    let views = stored.validation();
    let validation = spec
        .targets
        .iter()
        .map(|t| validation_samples(&scene, t, &views))
        .collect::<Result<_, JobError>>()?;
    let world = worlds.open(
        &scene,
        spec.seed,
        Opening {
            // A cancel stops a motion between physics steps, not at its last waypoint.
            halt: std::sync::Arc::clone(cx.lost),
            // Self-motion labels remove what the robot takes for its own body: it watches
            // itself from the start, the replay included, so a resumed job's self-model is
            // the one it had.
            watch_self: spec.labels.needs_self_model().then(SelfSettings::default),
        },
    )?;
    // The move back is the repertoire's `push`, aimed at the target's starting place.
    let push = spec
        .repertoire()?
        .action
        .into_iter()
        .find(|a| a.name == "push");
    Ok((
        Plan {
            cx,
            scene,
            actions,
            push,
            baseline,
            checkpoints,
            validation,
            clock: Cell::new(Clock::since(start)),
            labels: Default::default(),
        },
        Robot {
            world,
            frames: stored,
        },
        Resumed { progress, recorded },
    ))
}

/// Step 2: the training scene brought to where the job left it, by the actions it recorded.
pub(super) fn replay(
    plan: &Plan,
    world: &mut dyn World,
    resumed: &Resumed,
) -> Result<(), JobError> {
    if resumed.recorded.is_empty() {
        return Ok(());
    }
    let job = plan.cx.lease.job.id;
    plan.cx.reporter.line(format!(
        "job {job}: resuming after step {} (replaying {} actions)",
        resumed.progress.as_ref().map_or(-1, |p| p.step as i64),
        resumed.recorded.len()
    ));
    for r in &resumed.recorded {
        // As performed: a repeat's drawn parameters are in the record, not the repertoire.
        let action: Action = serde_json::from_str(&r.parameters).with_context(|| {
            format!(
                "job {job}: the recorded parameters of step {} (`{}`) do not read",
                r.step, r.name
            )
        })?;
        world.act(&action, r.step as usize, false)?;
    }
    Ok(())
}

/// Step 3: the step's action: `recorded` before a takeover, or chosen and performed now.
/// Returns what was done.
pub(super) fn act(
    plan: &Plan,
    robot: &mut Robot,
    recorded: Option<&ActionRecord>,
    step: usize,
    previous: &Progress,
) -> Result<Done, JobError> {
    let spec = plan.cx.spec;
    let names: Vec<String> = plan.actions.iter().map(|a| a.name.clone()).collect();
    // What the robot knows it cannot do from here: what failed since the target last
    // moved, and what it foresees cannot work (a waypoint out of reach, the target off the
    // table). Only a choice still to be made needs it.
    let choosing = step > 0 && recorded.is_none() && spec.strategy != Strategy::StaticOnly;
    let infeasible = if choosing {
        foreseen(plan, robot.world.as_ref(), step, previous)?
    } else {
        previous.infeasible.clone()
    };
    let tried = if spec.strategy.is_ceiling() && choosing {
        try_each(plan, robot, step, previous, &infeasible)?
    } else {
        BTreeMap::new()
    };
    let situation = Situation {
        actions: &names,
        history: &previous.history,
        uncertainty: &previous.uncertainty,
        infeasible: &infeasible,
        contexts: &previous.contexts,
        tried: &tried,
        step,
        seed: spec.seed,
        ucb_exploration: spec.evolution.ucb_exploration,
        random_first_pass: spec.evolution.random_first_pass,
    };
    if let Some(r) = recorded {
        return Ok(Done {
            name: r.name.clone(),
            succeeded: r.succeeded,
            target_moved: r.target_moved,
            context: crate::strategy::context(&situation, &r.name),
            tried: BTreeMap::new(),
        });
    }
    let action = if step == 0 {
        plan.baseline.clone()
    } else {
        match spec.strategy.choose(&situation) {
            Pick::Action(i) => as_performed(plan, &plan.actions[i], previous),
            // Nothing it chooses from can work: bring the target back towards where it
            // began if that can, else look again.
            Pick::LookAgain if choosing => {
                match bring_back_now(plan, robot.world.as_ref(), &infeasible)? {
                    Some(back) => back,
                    None => look(),
                }
            }
            Pick::LookAgain => look(),
        }
    };
    let record = perform(plan, robot, step, &action)?;
    Ok(Done {
        context: crate::strategy::context(&situation, &action.name),
        name: action.name,
        succeeded: record.succeeded,
        target_moved: record.target_moved,
        tried,
    })
}

/// Performs `action` at `step`, puts its recording in the store, and records the action and
/// its frames (the row after the object it names); the frames join the robot's.
fn perform(
    plan: &Plan,
    robot: &mut Robot,
    step: usize,
    action: &Action,
) -> Result<ActionRecord, JobError> {
    let cx = plan.cx;
    let acted = robot.world.act(action, step, true)?;
    let episode = Episode {
        frames: acted.frames,
        outcomes: vec![acted.outcome.clone()],
        before: acted.before,
        target_label: plan.scene.target_label(),
        state_hash: robot.world.state_hash()?,
    };
    let job = cx.lease.job.id;
    let bytes = experiments::data::recording::episode_bytes(
        &format!("job {job}'s step {step} recording"),
        &episode,
        &plan.scene,
        &cx.spec.scene_toml,
    )?;
    // In the store before the row that names it commits.
    let recording = cx.store.put(ArtifactKind::Recording, bytes)?;
    let outcome = acted.outcome;
    let record = ActionRecord {
        step: step as i64,
        name: action.name.clone(),
        kind: stored_kind(&action.kind)?,
        parameters: serde_json::to_string(action)?,
        succeeded: outcome.succeeded,
        detail: outcome.detail,
        target_moved: outcome.target_moved,
        frames: episode.frames.len() as i64,
        recording: Some(recording.key.clone()),
        grasp: outcome
            .grasp
            .as_ref()
            .map(serde_json::to_string)
            .transpose()?,
    };
    let at = FrameStep::Step(step as i64);
    let mut records = frame_records(at, &episode.frames)?;
    records.extend(frame_records(at, &episode.before)?);
    cx.db
        .record_action(cx.lease, &record, &records, &[recording])?;
    robot.frames.extend(at, episode.frames);
    robot.frames.extend(at, episode.before);
    Ok(record)
}

/// `chosen` as the robot performs it now: a repeat is a new push (lean, turn), its parameters
/// drawn from the seed, the action and how often it was taken before.
fn as_performed(plan: &Plan, chosen: &Action, previous: &Progress) -> Action {
    let taken = std::iter::once(plan.baseline.name.as_str())
        .chain(previous.history.iter().map(|(name, _)| name.as_str()))
        .filter(|name| *name == chosen.name)
        .count();
    if taken > 0 {
        chosen.varied(&mut ChaCha8Rng::seed_from_u64(variation_seed(
            plan.cx.spec.seed,
            &chosen.name,
            taken,
        )))
    } else {
        chosen.clone()
    }
}

/// `previous.infeasible` and every other action of the job the robot foresees cannot work from
/// where `world` stands, as it would perform it now.
fn foreseen(
    plan: &Plan,
    world: &dyn World,
    step: usize,
    previous: &Progress,
) -> Result<BTreeSet<String>, JobError> {
    let mut infeasible = previous.infeasible.clone();
    let mut why = Vec::new();
    for chosen in &plan.actions {
        if infeasible.contains(&chosen.name) {
            continue;
        }
        if let Some(reason) = world.foresee(&as_performed(plan, chosen, previous))? {
            why.push(format!("{} ({reason})", chosen.name));
            infeasible.insert(chosen.name.clone());
        }
    }
    if !why.is_empty() {
        plan.cx.reporter.line(format!(
            "job {} step {step}: foreseen not to work: {}",
            plan.cx.lease.job.id,
            why.join("; ")
        ));
    }
    Ok(infeasible)
}

/// The move that brings the target back towards where it began, if the repertoire has a `push`
/// to aim there, the move has not failed since the target last moved, the target has strayed,
/// and the robot foresees the move can work.
fn bring_back_now(
    plan: &Plan,
    world: &dyn World,
    infeasible: &BTreeSet<String>,
) -> Result<Option<Action>, JobError> {
    match &plan.push {
        Some(push) if !infeasible.contains(experiments::data::repertoire::BRING_BACK) => {
            Ok(world.bring_back(push)?)
        }
        _ => Ok(None),
    }
}

/// `hindsight`'s tries: every feasible action performed from the same simulator state, every
/// target retrained on what it would add, and the validation MCC (mean over targets) each
/// reached; the scene and the robot's frames are back as they were after each. Nothing is
/// written.
fn try_each(
    plan: &Plan,
    robot: &mut Robot,
    step: usize,
    previous: &Progress,
    infeasible: &BTreeSet<String>,
) -> Result<BTreeMap<String, f64>, JobError> {
    let mut tried = BTreeMap::new();
    // The tries' own phases (acting, labels, evolving, scoring) count as `tries` only: the
    // clock goes back to where it was before them, and their whole span is one lap.
    plan.lap(db::Phase::Act);
    let clock = plan.clock.get();
    let result = try_each_action(plan, robot, step, previous, infeasible, &mut tried);
    plan.clock.set(clock);
    plan.lap(db::Phase::Tries);
    result.map(|()| tried)
}

fn try_each_action(
    plan: &Plan,
    robot: &mut Robot,
    step: usize,
    previous: &Progress,
    infeasible: &BTreeSet<String>,
    tried: &mut BTreeMap<String, f64>,
) -> Result<(), JobError> {
    for chosen in &plan.actions {
        if infeasible.contains(&chosen.name) {
            continue;
        }
        plan.cx.check_lease()?;
        let action = as_performed(plan, chosen, previous);
        let acted = robot.world.try_act(&action, step)?;
        let kept = robot.frames.0.len();
        let at = FrameStep::Step(step as i64);
        robot.frames.extend(at, acted.frames);
        robot.frames.extend(at, acted.before);
        let retrained = retrain::label(plan, &robot.frames, step).and_then(|labelled| {
            retrain::retrain(plan, step, &labelled, previous, Retraining::Try)
        });
        robot.frames.0.truncate(kept);
        let n = retrained?.next;
        let mean = n.validation_mcc.values().sum::<f64>() / n.validation_mcc.len().max(1) as f64;
        tried.insert(chosen.name.clone(), mean);
    }
    Ok(())
}

/// What a step's action did, as the robot knows it (its own sensing of success and of the
/// target's motion).
pub(super) struct Done {
    pub name: String,
    pub succeeded: bool,
    /// How far the target moved, metres.
    pub target_moved: f64,
    /// What the robot knew of the action when it chose it ([`crate::strategy::context`]).
    pub context: Vec<f64>,
    /// `hindsight`'s tries at this step (validation MCC per action), empty for the others.
    pub tried: BTreeMap<String, f64>,
}

impl Done {
    /// Updates what the robot knows it cannot do from here: an action that failed stays out of
    /// the choice until the target moves (then the situation is new, and every action may be
    /// tried again).
    pub fn update(&self, infeasible: &mut std::collections::BTreeSet<String>) {
        if !self.succeeded {
            infeasible.insert(self.name.clone());
        } else if self.target_moved >= MOVED {
            infeasible.clear();
        }
    }
}

/// How far the target must move for the robot to call its situation new (metres).
const MOVED: f64 = 0.01;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_is_stored_under_the_name_the_repertoire_gives_it() {
        for name in ActionKind::NAMES {
            let stored: db::ActionKind = name.parse().unwrap_or_else(|_| {
                panic!("action kind `{name}` has no stored name in db::ActionKind")
            });
            assert_eq!(stored.name(), *name);
        }
        assert!(
            ActionKind::NAMES.contains(&"look"),
            "{:?}",
            ActionKind::NAMES
        );
        let look = ActionKind::Look(Look {});
        assert_eq!(stored_kind(&look).unwrap(), db::ActionKind::Look);
    }
}
