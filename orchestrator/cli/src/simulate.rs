//! `evovis simulate`: run an episode in MuJoCo and keep what the eyes saw, with exact labels.

use anyhow::Context;
use detectors::picture::image_grid;
use experiments::data::collect::{run_episode, Episode};
use experiments::data::labels::LabelSource;
use experiments::data::repertoire::Repertoire;
use experiments::perception::camera::Camera;
use experiments::perception::self_identification::SelfSettings;
use experiments::sim::SceneSpec;
use experiments::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use orchestrator::files::{write_atomic, write_png};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SimulateArgs {
    /// A scene spec (TOML), e.g. experiments/scenes/three_objects.toml.
    scene: PathBuf,
    /// Actions in order, comma-separated, from the repertoire (static, lean_left, lean_right, and
    /// push and poke in scenes with a [robot]).
    #[arg(
        long,
        default_value = "static,lean_left,lean_right",
        value_delimiter = ','
    )]
    actions: Vec<String>,
    /// An action repertoire (TOML); the built-in one is experiments/actions.toml.
    #[arg(long)]
    repertoire: Option<PathBuf>,
    /// Seed of the objects' starting poses.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for episode.mcap, dataset/ (oracle labels of the target), frames.json and
    /// contact_sheet.png.
    #[arg(long, default_value = "runs/simulate")]
    out: PathBuf,
    /// Also score `discovered` labels: the discovered object nearest this point (X,Y on the
    /// table, metres).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    target_near: Option<[f64; 2]>,
    /// The robot watches itself act (a self-model per eye, Lyubova's), and `self_motion`
    /// labels are scored too: motion labels without the pixels it takes for its own body.
    #[arg(long)]
    watch_self: bool,
}

/// `X,Y` as a point on the table.
pub fn parse_point(text: &str) -> Result<[f64; 2], String> {
    let values: Vec<&str> = text.split(',').map(str::trim).collect();
    match values[..] {
        [x, y] => match (x.parse::<f64>(), y.parse::<f64>()) {
            (Ok(x), Ok(y)) if x.is_finite() && y.is_finite() => Ok([x, y]),
            _ => Err(format!("`{text}`: X and Y must be numbers (metres)")),
        },
        _ => Err(format!("`{text}`: write X,Y (metres on the table)")),
    }
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.scene)
        .with_context(|| format!("{}: cannot read the scene", args.scene.display()))?;
    let spec = SceneSpec::from_toml(&text, &args.scene.display().to_string())?;
    let (repertoire, repertoire_name) = repertoire_of(&args)?;
    // Unknown actions are reported before anything is simulated.
    repertoire.select(&args.actions, &repertoire_name)?;
    let bar = ProgressBar::new(args.actions.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} actions {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let watch = args.watch_self.then(SelfSettings::default);
    let episode = run_episode(
        &spec,
        &repertoire,
        &args.actions,
        args.seed,
        watch,
        |action| {
            bar.set_message(action.to_string());
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let dataset = Dataset {
        name: spec.name.clone(),
        train: episode.oracle_split()?,
        test: Default::default(),
        warnings: vec![],
    };
    dataset.write(&args.out.join("dataset"))?;
    print_outcomes(&episode);
    let label_tiles = label_quality(&args, &spec, &episode)?;
    stereo_check(&spec, &episode)?;
    let captioned: Vec<(&str, &opencv::core::Mat)> =
        label_tiles.iter().map(|(c, m)| (c.as_str(), m)).collect();
    write_png(
        &args.out.join("labels.png"),
        &image_grid(
            "labels against the oracle: hits green, false alarms red, misses cyan",
            &captioned,
            4,
        )?,
    )?;
    write_files(&args, &spec, &text, &episode)?;
    println!(
        "{}: {} actions, {} frames in {:.1} s ({:.1} frames/s with labels); state {}",
        spec.name,
        args.actions.len(),
        episode.frames.len(),
        secs,
        episode.frames.len() as f64 / secs,
        &episode.state_hash[..16]
    );
    println!(
        "wrote {}/episode.mcap, dataset (oracle labels of `{}`), frames.json, actions.json, contact_sheet.png, labels.png, validation.png",
        args.out.display(),
        spec.target
    );
    Ok(())
}

/// The episode's recording, frames and outcomes as JSON, its contact sheet, and the scene's
/// validation views, under `args.out`.
fn write_files(
    args: &SimulateArgs,
    spec: &SceneSpec,
    text: &str,
    episode: &experiments::data::collect::Episode,
) -> anyhow::Result<()> {
    experiments::data::recording::write_episode(
        &args.out.join("episode.mcap"),
        episode,
        spec,
        text,
    )?;
    let infos: Vec<_> = episode.frames.iter().map(|f| &f.info).collect();
    write_atomic(
        &args.out.join("frames.json"),
        serde_json::to_string_pretty(&infos)?.as_bytes(),
    )?;
    write_atomic(
        &args.out.join("actions.json"),
        serde_json::to_string_pretty(&episode.outcomes)?.as_bytes(),
    )?;
    let title = format!(
        "{}: {} (seed {}), target `{}`",
        spec.name,
        args.actions.join(", "),
        args.seed,
        spec.target
    );
    write_png(
        &args.out.join("contact_sheet.png"),
        &frame_grid(&title, &episode.frames, 2)?,
    )?;
    // What the detectors are scored on: the scene's validation views, never trained on.
    let validation = experiments::data::validation::validation_episode(spec, args.seed)?;
    write_png(
        &args.out.join("validation.png"),
        &frame_grid(
            &format!("{}: the validation views (seed {})", spec.name, args.seed),
            &validation.frames,
            4,
        )?,
    )?;
    Ok(())
}

/// The repertoire the actions come from, and its name for errors.
fn repertoire_of(args: &SimulateArgs) -> anyhow::Result<(Repertoire, String)> {
    Ok(match &args.repertoire {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read the repertoire", path.display()))?;
            (
                Repertoire::from_toml(&text, &path.display().to_string())?,
                path.display().to_string(),
            )
        }
        None => (
            Repertoire::builtin(),
            "the built-in repertoire (experiments/actions.toml)".to_string(),
        ),
    })
}

/// What became of each action.
fn print_outcomes(episode: &Episode) {
    println!(
        "{:<12} {:<9} {:>10}  detail",
        "action", "success", "moved cm"
    );
    for o in &episode.outcomes {
        println!(
            "{:<12} {:<9} {:>10.1}  {}",
            o.action,
            if o.succeeded { "yes" } else { "no" },
            o.target_moved * 100.0,
            o.detail
        );
    }
}

/// Each label source's mask of the target against the oracle's, per frame, printed; the
/// masks over the oracle's as tiles for a picture.
fn label_quality(
    args: &SimulateArgs,
    spec: &SceneSpec,
    episode: &Episode,
) -> anyhow::Result<Vec<(String, opencv::core::Mat)>> {
    println!(
        "{:<12} {:<10} {:>8} {:>8} {:>8} {:>11} {:>10}  (label MCC against oracle; motion, self_motion and discovered only after arm actions)",
        "action", "eye", "oracle", "bbox", "motion", "self_motion", "discovered"
    );
    let mut label_tiles: Vec<(String, opencv::core::Mat)> = Vec::new();
    // Every source's labels of the whole episode (a discovered one follows its object from
    // action to action), by frame.
    let all: Vec<&experiments::data::collect::Frame> =
        episode.frames.iter().chain(&episode.before).collect();
    let mut labelled = std::collections::HashMap::new();
    for &source in <LabelSource as strum::VariantArray>::VARIANTS {
        if (source.needs_point() && args.target_near.is_none())
            || (source.needs_self_model() && !args.watch_self)
        {
            continue;
        }
        for i in source
            .split(spec, &spec.target, args.target_near, &all)?
            .images
        {
            labelled.insert((source, i.name), i.mask);
        }
    }
    for frame in &episode.frames {
        let (info, image) = (&frame.info, &frame.image);
        let oracle = experiments::data::collect::mask_of(&frame.labels, episode.target_label)?;
        let truth = cgp::Sample::new(image, &oracle)?;
        if let Some(own) = &frame.own_body {
            let robot = experiments::data::collect::mask_of(&frame.labels, spec.robot_label())?;
            label_tiles.push((
                format!("{} {} own body", info.action, info.eye),
                detectors::picture::overlay(image, own, &robot)?,
            ));
        }
        let mut scores = Vec::new();
        for &source in <LabelSource as strum::VariantArray>::VARIANTS {
            match labelled.remove(&(source, info.name.clone())) {
                Some(mask) => {
                    if !source.is_exact() {
                        label_tiles.push((
                            format!("{} {} {}", info.action, info.eye, source.name()),
                            detectors::picture::overlay(image, &mask, &oracle)?,
                        ));
                    }
                    scores.push(format!("{:.3}", truth.confusion_of_mask(&mask).mcc()));
                }
                None => scores.push("-".into()),
            }
        }
        println!(
            "{:<12} {:<10} {:>8} {:>8} {:>8} {:>11} {:>10}",
            info.action, info.eye, scores[0], scores[1], scores[2], scores[3], scores[4]
        );
    }
    Ok(label_tiles)
}

/// The target's mask centroids in both eyes, triangulated, against its true place.
fn stereo_check(spec: &SceneSpec, episode: &Episode) -> anyhow::Result<()> {
    println!(
        "{:<12} {:>28} {:>28} {:>9}",
        "action", "located (m)", "true (m)", "error mm"
    );
    for pair in episode.frames.chunks(2) {
        let views = pair
            .iter()
            .map(|f| {
                let mask = experiments::data::collect::mask_of(&f.labels, episode.target_label)?;
                let centroid = detectors::summarise(&mask)?
                    .centroid
                    .map(|(u, v)| nalgebra::Point2::new(u, v));
                Ok((f.camera()?, centroid))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let truth = pair[0].info.object_position(&spec.target);
        match (Camera::locate(&views), truth) {
            (Some(p), Some(t)) => println!(
                "{:<12} {:>28} {:>28} {:>9.1}",
                pair[0].info.action,
                format!("({:.3}, {:.3}, {:.3})", p.x, p.y, p.z),
                format!("({:.3}, {:.3}, {:.3})", t.x, t.y, t.z),
                (p - t).norm() * 1e3
            ),
            _ => println!("{:<12} target not seen by both eyes", pair[0].info.action),
        }
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct DatasetArgs {
    /// An episode.mcap written by `evovis simulate`.
    recording: PathBuf,
    /// Where the masks come from: `oracle` (the recording's exact segmentation labels), `bbox`
    /// (a box of the target's size around its recorded position) or `motion` (what moved in
    /// the arm actions; other frames are left out) or `discovered` (the object discovery
    /// finds nearest `--target-near` after each arm action).
    #[arg(long, default_value = "oracle", value_parser = crate::names::<LabelSource>())]
    labels: LabelSource,
    /// Where the object of `discovered` labels is (X,Y on the table, metres).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    target_near: Option<[f64; 2]>,
    /// Dataset folder to write (train/images, train/masks).
    #[arg(long)]
    out: PathBuf,
}

/// The frames' images in a grid, each captioned with its action and eye.
fn frame_grid(
    title: &str,
    frames: &[experiments::data::collect::Frame],
    columns: usize,
) -> opencv::Result<opencv::core::Mat> {
    let captions: Vec<String> = frames
        .iter()
        .map(|f| format!("{} {}", f.info.action, f.info.eye))
        .collect();
    let tiles: Vec<(&str, &opencv::core::Mat)> = captions
        .iter()
        .zip(frames)
        .map(|(c, f)| (c.as_str(), &f.image))
        .collect();
    image_grid(title, &tiles, columns)
}

/// `evovis dataset`: a dataset rebuilt from a recording, without simulating.
pub fn dataset(args: DatasetArgs) -> anyhow::Result<()> {
    let recording = experiments::data::recording::read_episode(&args.recording)?;
    if args.labels.needs_point() && args.target_near.is_none() {
        anyhow::bail!(
            "--labels {}: say where the object is with --target-near X,Y (metres on the table)",
            args.labels
        );
    }
    let split = recording.split(args.labels, args.target_near, &args.recording)?;
    let n = split.len();
    Dataset {
        name: recording.target.clone(),
        train: split,
        test: Default::default(),
        warnings: vec![],
    }
    .write(&args.out)?;
    println!(
        "wrote {} ({n} frames, {} labels of `{}`) from {}",
        args.out.display(),
        args.labels,
        recording.target,
        args.recording.display()
    );
    Ok(())
}
