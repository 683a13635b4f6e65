//! `evovis self-identify`: the arm babbles while another agent wanders; which moving things the
//! robot takes for its own body (Lyubova's mutual information with its joint angles), scored
//! against the simulator's labels, in its own colours and with gloves on its hand.

use anyhow::Context;
use detectors::picture::image_grid;
use experiments::papers::babbling::{
    film_babbling, identify, BabbleSettings, FilmLighting, SelfScores,
};
use experiments::perception::self_identification::SelfSettings;
use experiments::sim::SceneSpec;
use indicatif::{ProgressBar, ProgressStyle};
use orchestrator::files::{write_atomic, write_png};
use std::path::PathBuf;

/// The crease self-identification's films are cut at by default: 2 mm cut the arm's rounded
/// links into slivers (robot regions taken for the robot 0.72 against 0.92 without creases on
/// a 20-move film of seed 1), 4 mm keeps them whole and separates the box from the table.
const FILM_CREASE: f64 = 0.004;

/// The robot's hand colours, as the paper's gloves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum Glove {
    /// The robot's own colours.
    Own,
    Blue,
    Pink,
}

impl Glove {
    fn rgba(self) -> Option<[f64; 4]> {
        match self {
            Glove::Own => None,
            Glove::Blue => Some([0.1, 0.2, 0.9, 1.0]),
            Glove::Pink => Some([1.0, 0.45, 0.7, 1.0]),
        }
    }
}

#[derive(clap::Args)]
pub struct SelfIdentifyArgs {
    /// A scene spec with a [robot] (and an [agent], for something else that moves), e.g.
    /// experiments/scenes/arm_and_agent.toml.
    scene: PathBuf,
    /// Seeds to film (comma-separated): the arm's postures, the agent's walk, the objects.
    #[arg(long, default_value = "1", value_delimiter = ',')]
    seeds: Vec<u64>,
    /// Arm moves per film.
    #[arg(long, default_value_t = 30)]
    moves: usize,
    /// Postures the arm moves between, drawn at the start of each film.
    #[arg(long, default_value_t = BabbleSettings::default().postures)]
    postures: usize,
    /// A new configuration word when the nearest is farther than this (radians, L2 over the
    /// arm's seven joints).
    #[arg(long, default_value_t = SelfSettings::default().word_distance)]
    word_distance: f64,
    /// How the film is lit: lit (shadows and reflections, as every other capture) or plain
    /// (without them: several times cheaper to render, for films of minutes).
    #[arg(long, default_value = "lit")]
    lighting: FilmLighting,
    /// An entity is the robot's when MI/H(L) exceeds this (the paper's 0.4).
    #[arg(long, default_value_t = SelfSettings::default().self_share)]
    self_share: f64,
    /// Take out of MI and H(L) what a sample of an entity's size gives by chance, before the
    /// share is compared with --self-share (a thing seen in few frames otherwise looks
    /// coupled to the arm's configurations).
    #[arg(long)]
    chance_corrected: bool,
    /// Surfaces are cut where the depth's second difference exceeds this (metres; 0: not
    /// at all), so that an object is not one region with the table it stands on.
    #[arg(long, default_value_t = FILM_CREASE)]
    crease: f64,
    /// The hand's colours (comma-separated): own, blue, pink.
    #[arg(long, value_enum, default_value = "own", value_delimiter = ',')]
    gloves: Vec<Glove>,
    /// Folder for summary.json (the paper's figures per film and over all films), scores.json
    /// (every score of every film) and self.png (frames of the first film: green the pixels
    /// rightly taken for the robot's, red wrongly, cyan the robot's that were missed).
    #[arg(long, default_value = "runs/self-identify")]
    out: PathBuf,
}

pub fn run(args: SelfIdentifyArgs) -> anyhow::Result<()> {
    let spec = checked_scene(&args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create the folder", args.out.display()))?;
    let bar = ProgressBar::new((args.seeds.len() * args.gloves.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} films {msg}")
            .expect("a valid template"),
    );
    anyhow::ensure!(
        args.word_distance > 0.0 && args.postures >= 2,
        "--word-distance must be positive and --postures at least 2"
    );
    anyhow::ensure!(
        args.self_share > 0.0 && args.self_share < 1.0,
        "--self-share must lie between 0 and 1 (got {})",
        args.self_share
    );
    anyhow::ensure!(
        args.crease >= 0.0 && args.crease.is_finite(),
        "--crease must be a depth in metres, 0 or more (got {})",
        args.crease
    );
    let settings = SelfSettings {
        word_distance: args.word_distance,
        crease: (args.crease > 0.0).then_some(args.crease),
        sample_corrected: args.chance_corrected,
        self_share: args.self_share,
        ..SelfSettings::default()
    };
    let mut all: Vec<serde_json::Value> = Vec::new();
    let mut films: Vec<Film> = Vec::new();
    let mut tiles: Vec<(String, opencv::core::Mat)> = Vec::new();
    println!(
        "{:<6} {:>5} {:>8} {:>10} {:>10} {:>10} {:>10} {:>7} {:>7} {:>7} {:>8}",
        "glove",
        "seeds",
        "found s",
        "robot ok",
        "agent=self",
        "agent ok",
        "object ok",
        "prec",
        "recall",
        "IoU",
        "≥90% px"
    );
    for &glove in &args.gloves {
        let mut runs: Vec<SelfScores> = Vec::new();
        for &seed in &args.seeds {
            bar.set_message(format!("{} seed {seed}", <&str>::from(glove)));
            let babble = BabbleSettings {
                moves: args.moves,
                postures: args.postures,
                glove: glove.rgba(),
                lighting: args.lighting,
                ..BabbleSettings::default()
            };
            let frames = film_babbling(&spec, &babble, seed)?;
            let (scores, mine) = identify(&spec, &frames, &settings)?;
            if tiles.is_empty() {
                // Eight frames spread over the film, from the robot's identification on.
                let robot = spec.robot_label();
                let step = (frames.len() / 8).max(1);
                for (f, m) in frames.iter().zip(&mine).step_by(step).skip(1).take(8) {
                    let truth = experiments::data::frame::mask_of(&f.labels, robot)?;
                    let over = detectors::picture::overlay(&f.image, m, &truth)?;
                    tiles.push((format!("{:.1} s", f.time), over));
                }
            }
            all.push(serde_json::json!({
                "glove": <&str>::from(glove),
                "seed": seed,
                "moves": args.moves,
                "postures": args.postures,
                "word_distance": args.word_distance,
                "crease": args.crease,
                "self_share": args.self_share,
                "chance_corrected": args.chance_corrected,
                "lighting": <&str>::from(args.lighting),
                "scores": scores_json(&scores),
            }));
            films.push(Film {
                glove,
                seed,
                scores: scores.clone(),
            });
            runs.push(scores);
            bar.inc(1);
        }
        bar.suspend(|| print_row(glove, &runs));
    }
    bar.finish_and_clear();
    write_outputs(&args.out, &all, &films, &tiles)
}

/// `summary.json`, `scores.json` (`all`) and `self.png` (`tiles`) in `out`.
fn write_outputs(
    out: &std::path::Path,
    all: &[serde_json::Value],
    films: &[Film],
    tiles: &[(String, opencv::core::Mat)],
) -> anyhow::Result<()> {
    write_atomic(
        &out.join("scores.json"),
        serde_json::to_string_pretty(all)?.as_bytes(),
    )?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary_json(films))?.as_bytes(),
    )?;
    if !tiles.is_empty() {
        let refs: Vec<(&str, &opencv::core::Mat)> =
            tiles.iter().map(|(n, m)| (n.as_str(), m)).collect();
        let sheet = image_grid(
            "pixels taken for the robot's: green right, red wrong, cyan missed",
            &refs,
            4,
        )?;
        write_png(&out.join("self.png"), &sheet)?;
    }
    println!(
        "wrote {}, {} and {}",
        out.join("summary.json").display(),
        out.join("scores.json").display(),
        out.join("self.png").display()
    );
    Ok(())
}

/// One film: the hand's colours, its seed, and what self-identification made of it.
struct Film {
    glove: Glove,
    seed: u64,
    scores: SelfScores,
}

/// The paper's figures, per film and over all films: the share of the robot's moving regions
/// taken for the robot's, of the other agent's taken for the robot's, of the objects' taken for
/// objects (`null` in a film where no object moved), and the simulated seconds from the arm's
/// first motion until it took something for its body (`null` if it never did). Over all
/// films a share is the mean over the films that have it, with how many films those are.
fn summary_json(films: &[Film]) -> serde_json::Value {
    let objects = |s: &SelfScores| (s.object_regions > 0).then_some(s.object_as_object);
    let per_film: Vec<serde_json::Value> = films
        .iter()
        .map(|f| {
            let s = &f.scores;
            serde_json::json!({
                "glove": <&str>::from(f.glove),
                "seed": f.seed,
                "seconds_filmed": s.seconds,
                "robot_regions": s.robot_regions,
                "robot_regions_taken_for_robot": (s.robot_regions > 0).then_some(s.robot_recognised),
                "agent_regions": s.agent_regions,
                "agent_regions_taken_for_robot": (s.agent_regions > 0).then_some(s.agent_as_robot),
                "object_regions": s.object_regions,
                "objects_recognised": objects(s),
                "found_after_s": s.identified_after,
            })
        })
        .collect();
    // The mean of what the films that have it say, and how many films those are.
    let over = |of: &dyn Fn(&SelfScores) -> Option<f64>| {
        let had: Vec<f64> = films.iter().filter_map(|f| of(&f.scores)).collect();
        let mean = (!had.is_empty()).then(|| had.iter().sum::<f64>() / had.len() as f64);
        serde_json::json!({ "mean": mean, "films": had.len() })
    };
    let with_object = films
        .iter()
        .filter(|f| objects(&f.scores).is_some())
        .count();
    let recognised = films
        .iter()
        .filter(|f| objects(&f.scores).is_some_and(|share| share > 0.0))
        .count();
    serde_json::json!({
        "films": per_film,
        "all_films": {
            "films": films.len(),
            "robot_regions_taken_for_robot":
                over(&|s| (s.robot_regions > 0).then_some(s.robot_recognised)),
            "agent_regions_taken_for_robot":
                over(&|s| (s.agent_regions > 0).then_some(s.agent_as_robot)),
            "objects_recognised": over(&objects),
            "films_with_a_moving_object": with_object,
            "films_where_an_object_was_recognised": recognised,
            "found_after_s": over(&|s| s.identified_after),
        },
    })
}

fn scores_json(s: &SelfScores) -> serde_json::Value {
    serde_json::json!({
        "frames": s.frames,
        "seconds": s.seconds,
        "entities": s.entities,
        "configuration_words": s.words,
        "identified_after_seconds": s.identified_after,
        "robot_regions": s.robot_regions,
        "robot_recognised": s.robot_recognised,
        "agent_regions": s.agent_regions,
        "agent_taken_for_robot": s.agent_as_robot,
        "agent_taken_for_agent": s.agent_as_agent,
        "object_regions": s.object_regions,
        "object_taken_for_object": s.object_as_object,
        "object_moving_frames": s.object_moving_frames,
        "scored_frames": s.scored_frames,
        "precision": s.precision,
        "recall": s.recall,
        "iou": s.iou,
        "frames_at_least_90_percent_robot": s.frames_precise,
        "entities_at_the_end": s.summaries,
    })
}

fn print_row(glove: Glove, runs: &[SelfScores]) {
    let mean =
        |f: &dyn Fn(&SelfScores) -> f64| runs.iter().map(f).sum::<f64>() / runs.len().max(1) as f64;
    let found: Vec<f64> = runs.iter().filter_map(|s| s.identified_after).collect();
    let found = if found.len() == runs.len() {
        format!("{:.1}", found.iter().sum::<f64>() / found.len() as f64)
    } else {
        format!("{}/{} no", runs.len() - found.len(), runs.len())
    };
    println!(
        "{:<6} {:>5} {:>8} {:>10.3} {:>10.3} {:>10.3} {:>10.3} {:>7.3} {:>7.3} {:>7.3} {:>8.3}",
        <&str>::from(glove),
        runs.len(),
        found,
        mean(&|s| s.robot_recognised),
        mean(&|s| s.agent_as_robot),
        mean(&|s| s.agent_as_agent),
        mean(&|s| s.object_as_object),
        mean(&|s| s.precision),
        mean(&|s| s.recall),
        mean(&|s| s.iou),
        mean(&|s| s.frames_precise),
    );
}

/// The scene to film, and the arguments checked: a robot that moves, seeds, enough moves.
fn checked_scene(args: &SelfIdentifyArgs) -> anyhow::Result<SceneSpec> {
    let text = std::fs::read_to_string(&args.scene)
        .with_context(|| format!("{}: cannot read the scene", args.scene.display()))?;
    let spec = SceneSpec::from_toml(&text, &args.scene.display().to_string())?;
    if spec.robot.is_none() {
        anyhow::bail!(
            "{}: self-identification needs a robot that moves: the scene has no [robot]",
            args.scene.display()
        );
    }
    anyhow::ensure!(!args.seeds.is_empty(), "--seeds: give at least one seed");
    anyhow::ensure!(
        args.moves >= 2,
        "--moves must be at least 2, got {}",
        args.moves
    );
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn film(seed: u64, scores: SelfScores) -> Film {
        Film {
            glove: Glove::Own,
            seed,
            scores,
        }
    }

    #[test]
    fn the_summary_gives_each_film_s_figures_and_their_means_over_the_films_that_have_them() {
        let films = [
            film(
                1,
                SelfScores {
                    robot_regions: 10,
                    robot_recognised: 0.9,
                    agent_regions: 4,
                    agent_as_robot: 0.25,
                    object_regions: 2,
                    object_as_object: 0.5,
                    identified_after: Some(3.0),
                    ..SelfScores::default()
                },
            ),
            film(
                2,
                SelfScores {
                    robot_regions: 5,
                    robot_recognised: 0.7,
                    identified_after: None,
                    ..SelfScores::default()
                },
            ),
        ];
        let summary = summary_json(&films);
        let first = &summary["films"][0];
        assert_eq!(first["seed"], 1);
        assert_eq!(first["robot_regions_taken_for_robot"], 0.9);
        assert_eq!(first["agent_regions_taken_for_robot"], 0.25);
        assert_eq!(first["objects_recognised"], 0.5);
        assert_eq!(first["found_after_s"], 3.0);
        let second = &summary["films"][1];
        assert!(second["objects_recognised"].is_null(), "{second}");
        assert!(second["agent_regions_taken_for_robot"].is_null());
        assert!(second["found_after_s"].is_null());
        let all = &summary["all_films"];
        assert_eq!(all["films"], 2);
        let robot = all["robot_regions_taken_for_robot"]["mean"]
            .as_f64()
            .unwrap();
        assert!((robot - 0.8).abs() < 1e-12, "{all}");
        assert_eq!(all["agent_regions_taken_for_robot"]["films"], 1);
        assert_eq!(all["objects_recognised"]["mean"], 0.5);
        assert_eq!(all["films_with_a_moving_object"], 1);
        assert_eq!(all["films_where_an_object_was_recognised"], 1);
        assert_eq!(all["found_after_s"]["mean"], 3.0);
        assert_eq!(all["found_after_s"]["films"], 1);
    }
}
