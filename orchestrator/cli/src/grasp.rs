//! `evovis grasp`: the reactive grasp (Schiebener et al.) tried on every object of some scenes,
//! over seeds: how many corrections each grasp took, and how many failed, against the paper's
//! 60% held after 0–3 corrections, 30% after more, 10% failed.

use anyhow::Context;
use detectors::picture::image_grid;
use experiments::data::collect::Session;
use experiments::data::repertoire::Repertoire;
use experiments::sim::arm::ArmControl;
use experiments::sim::grasping::{
    self, Correction, GraspOutcome, GraspRecord, GraspSettings, GraspStep, GraspTarget, Sight,
};
use experiments::sim::{Placement, SceneSpec, Simulator};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use opencv::core::Mat;
use orchestrator::files::{write_atomic, write_png};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct GraspArgs {
    /// Scene specs with a [robot]; every object in each is grasped in turn, e.g.
    /// experiments/scenes/three_objects_with_arm.toml experiments/scenes/household.toml.
    #[arg(required = true)]
    scenes: Vec<PathBuf>,
    /// Seeds (comma-separated): each places the scene's objects anew.
    #[arg(long, default_value = "1,2,3,4", value_delimiter = ',')]
    seeds: Vec<u64>,
    /// The action that grasps (from the built-in repertoire).
    #[arg(long, default_value = "lift_and_drop")]
    action: String,
    /// Errors of where the eyes see the target (comma-separated, metres: the radius of a
    /// disc the aim is drawn in, from the attempt's seed); one table each.
    #[arg(long, default_value = "0", value_delimiter = ',')]
    aim_errors: Vec<f64>,
    /// Corrections after which a grasp has failed (0: the grasp as planned, without touch).
    #[arg(long, default_value_t = GraspSettings::default().max_corrections)]
    max_corrections: usize,
    /// Also draw grasp.png: a grasp of the first scene's target aimed 3 cm off along the
    /// fingers' axis, step by step (a fingertip lands on it, the hand corrects), left eye.
    #[arg(long)]
    picture: bool,
    /// Folder for grasps.json (every attempt: its corrections, in order, and its outcome).
    #[arg(long, default_value = "runs/grasp")]
    out: PathBuf,
}

/// One grasp tried.
struct Attempt {
    object: String,
    record: Option<GraspRecord>,
    succeeded: bool,
}

pub fn run(args: GraspArgs) -> anyhow::Result<()> {
    anyhow::ensure!(!args.seeds.is_empty(), "--seeds: give at least one seed");
    if let Some(bad) = args.aim_errors.iter().find(|e| !(**e >= 0.0 && **e < 0.2)) {
        anyhow::bail!("--aim-errors: {bad} is not an error in metres between 0 and 0.2");
    }
    let repertoire = Repertoire::builtin();
    let action = repertoire
        .select(
            std::slice::from_ref(&args.action),
            "the built-in repertoire",
        )?
        .remove(0);
    let specs = scenes_with_an_arm(&args.scenes)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create the folder", args.out.display()))?;
    let total: usize = specs.iter().map(|s| s.object.len()).sum::<usize>()
        * args.seeds.len()
        * args.aim_errors.len();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} grasps {msg}")
            .expect("a valid template"),
    );
    let mut json: Vec<serde_json::Value> = Vec::new();
    let mut tables = Vec::new();
    for &aim_error in &args.aim_errors {
        let mut attempts: Vec<Attempt> = Vec::new();
        for spec in &specs {
            for object in &spec.object {
                let kind = object
                    .model
                    .map(|m| m.as_str())
                    .unwrap_or(object.shape.as_str());
                let mut target = spec.clone();
                target.target = object.name.clone();
                for &seed in &args.seeds {
                    bar.set_message(format!("{} {} seed {seed}", spec.name, object.name));
                    let mut session = Session::new(&target, seed)?;
                    let settings = GraspSettings {
                        aim_error,
                        aim_seed: seed,
                        max_corrections: args.max_corrections,
                        ..GraspSettings::default()
                    };
                    session.set_grasping(settings.clone());
                    let acted = session.act(&action, 0, false)?;
                    let outcome = acted.outcome;
                    json.push(serde_json::json!({
                        "scene": spec.name,
                        "object": object.name,
                        "kind": kind,
                        "seed": seed,
                        "settings": settings,
                        "action": action.name,
                        "succeeded": outcome.succeeded,
                        "detail": outcome.detail,
                        "target_moved": outcome.target_moved,
                        "grasp": outcome.grasp,
                    }));
                    bar.suspend(|| {
                        println!(
                            "aim ±{:.0} mm  {:<24} {:<8} seed {seed}: {}",
                            aim_error * 1e3,
                            spec.name,
                            object.name,
                            outcome.detail
                        )
                    });
                    attempts.push(Attempt {
                        object: format!("{} ({kind})", object.name),
                        record: outcome.grasp,
                        succeeded: outcome.succeeded,
                    });
                    bar.inc(1);
                }
            }
        }
        tables.push((aim_error, attempts));
    }
    bar.finish_and_clear();
    for (aim_error, attempts) in &tables {
        println!(
            "\naim error within {:.0} mm, at most {} corrections:",
            aim_error * 1e3,
            args.max_corrections
        );
        print_table(attempts);
    }
    let path = args.out.join("grasps.json");
    write_atomic(&path, serde_json::to_string_pretty(&json)?.as_bytes())?;
    println!("wrote {}", path.display());
    if args.picture {
        let path = args.out.join("grasp.png");
        write_png(&path, &picture(&specs[0])?)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The scenes named, read and checked: each must have an arm.
fn scenes_with_an_arm(paths: &[PathBuf]) -> anyhow::Result<Vec<SceneSpec>> {
    let mut specs = Vec::new();
    for path in paths {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read the scene", path.display()))?;
        let spec = SceneSpec::from_toml(&text, &path.display().to_string())?;
        if spec.robot.is_none() {
            anyhow::bail!(
                "{}: grasping needs an arm: the scene has no [robot]",
                path.display()
            );
        }
        specs.push(spec);
    }
    Ok(specs)
}

/// A grasp of `spec`'s target aimed 3 cm off, as the left eye saw each of its steps.
fn picture(spec: &SceneSpec) -> anyhow::Result<Mat> {
    let sim = Simulator::of_scene(spec, 1, Placement::Training)?;
    sim.step(300)?;
    let settings = GraspSettings::default();
    let plan = grasping::look(&sim, spec.target_label())?
        .with_context(|| format!("{}: the eyes see too little of the target", spec.name))?;
    let aimed = plan.shifted(plan.across * 0.03);
    let mut tiles: Vec<(String, Mat)> = Vec::new();
    let mut watch = |sim: &Simulator, step: GraspStep| {
        tiles.push((step.caption().to_string(), sim.rgb("left_eye")?));
        Ok(())
    };
    let mut control = ArmControl::new(&sim)?;
    let body = format!("object:{}", spec.target);
    let mut target = GraspTarget {
        body: &body,
        sight: Sight::new(spec.target_label(), &settings),
        watch: Some(&mut watch),
    };
    let record = grasping::grasp(
        &sim,
        &mut control,
        &mut target,
        aimed,
        0.018,
        0.15,
        &settings,
    )?;
    if record.outcome == GraspOutcome::Held {
        let (grip, _) = sim.grip_pose()?;
        control.move_to(&sim, Vector3::from(grip) + Vector3::z() * 0.1, 0.15)?;
        tiles.push(("lifted".into(), sim.rgb("left_eye")?));
    }
    let refs: Vec<(&str, &Mat)> = tiles.iter().map(|(n, m)| (n.as_str(), m)).collect();
    Ok(image_grid(
        &format!(
            "grasping {} aimed 3 cm off: {} corrections, {}",
            spec.target,
            record.corrections.len(),
            record.detail
        ),
        &refs,
        4,
    )?)
}

/// Shares of held after 0–3 corrections, held after more, and failed; with the mean number of
/// corrections and of fingertip touches.
fn shares(attempts: &[&Attempt]) -> (usize, [f64; 3], f64, f64) {
    let n = attempts.len();
    let mut counts = [0usize; 3];
    let (mut corrections, mut fingertips) = (0usize, 0usize);
    for a in attempts {
        match &a.record {
            Some(r) if r.outcome == GraspOutcome::Held => {
                counts[if r.corrections.len() <= 3 { 0 } else { 1 }] += 1;
            }
            _ => counts[2] += 1,
        }
        if let Some(r) = &a.record {
            corrections += r.corrections.len();
            fingertips += r
                .corrections
                .iter()
                .filter(|c| matches!(c, Correction::Fingertip { .. }))
                .count();
        }
    }
    let share = |c: usize| c as f64 / n.max(1) as f64;
    (
        n,
        [share(counts[0]), share(counts[1]), share(counts[2])],
        corrections as f64 / n.max(1) as f64,
        fingertips as f64 / n.max(1) as f64,
    )
}

fn print_table(attempts: &[Attempt]) {
    println!(
        "{:<20} {:>8} {:>9} {:>9} {:>7} {:>12} {:>11} {:>9}",
        "object",
        "attempts",
        "held 0-3",
        "held >3",
        "failed",
        "corrections",
        "fingertips",
        "action ok"
    );
    let mut objects: Vec<&str> = attempts.iter().map(|a| a.object.as_str()).collect();
    objects.dedup();
    let row = |name: &str, of: Vec<&Attempt>| {
        let ok = of.iter().filter(|a| a.succeeded).count() as f64 / of.len().max(1) as f64;
        let (n, [held, more, failed], corrections, fingertips) = shares(&of);
        println!(
            "{name:<20} {n:>8} {held:>9.2} {more:>9.2} {failed:>7.2} {corrections:>12.2} {fingertips:>11.2} {ok:>9.2}"
        );
    };
    for object in objects {
        row(
            object,
            attempts.iter().filter(|a| a.object == object).collect(),
        );
    }
    row("all", attempts.iter().collect());
    println!("(Schiebener et al.: 0.60 held after 0-3 corrections, 0.30 after more, 0.10 failed)");
}
