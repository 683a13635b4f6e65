//! The `evovis` binary as a user runs it.

use std::path::Path;
use std::process::Command;

mod common;
use common::{evovis, text};

/// `evovis simulate` on a preset scene.
fn simulate(preset: &str, actions: &str, seed: u64, out: &Path) -> std::process::Output {
    let scene = format!(
        "{}/../../experiments/scenes/{preset}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let seed = seed.to_string();
    evovis(&[
        "simulate",
        &scene,
        "--actions",
        actions,
        "--seed",
        &seed,
        "--out",
        out.to_str().unwrap(),
    ])
}

fn detector(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("detector.json")).unwrap()).unwrap()
}

#[test]
fn evolve_writes_a_detector_pictures_and_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = evovis(&[
        "evolve",
        "--synthetic",
        "--generations",
        "40",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let printed = text(&o);
    assert!(
        printed.contains("train  MCC") && printed.contains("test   MCC"),
        "{printed}"
    );
    for f in [
        "detector.json",
        "checkpoint.json",
        "contact_sheet.png",
        "fitness.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let d = detector(&out);
    assert_eq!(d["format"], "evovis-detector");
    assert_eq!(d["seed"], 3);
    assert_eq!(d["history"].as_array().unwrap().len(), 40);
    // Functions are stored by name.
    assert!(d["genome"]["nodes"][0]["function"].is_string());
    let png = std::fs::read(out.join("contact_sheet.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn reposed_copies_of_the_held_out_images_only_judge_and_the_file_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, variation: &str| {
        let out = dir.path().join(name);
        let o = evovis(&[
            "evolve",
            "--synthetic",
            "--generations",
            "60",
            "--check-every",
            "20",
            "--holdout-variation",
            variation,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        (detector(&out), text(&o))
    };
    let (plain, _) = run("plain", "0");
    let (varied, printed) = run("varied", "2");
    assert!(
        printed.contains("with 2 reposed copies of each"),
        "{printed}"
    );
    assert_eq!(varied["selection"]["reposed_copies"], 2);
    assert!(plain["selection"].get("reposed_copies").is_none());
    // They never enter fitness: evolution went exactly as without them, and only the
    // candidates' holdout scores (the held-out images and now their copies) differ.
    assert_eq!(plain["history"], varied["history"]);
    let holdout = |d: &serde_json::Value| -> Vec<(f64, f64)> {
        let candidates = d["selection"]["candidates"].as_array().unwrap();
        candidates
            .iter()
            .map(|c| {
                (
                    c["fit_mcc"].as_f64().unwrap(),
                    c["holdout_mcc"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    let (p, v) = (holdout(&plain), holdout(&varied));
    assert_eq!(p.len(), v.len());
    assert!(p.iter().zip(&v).all(|(a, b)| a.0 == b.0));
    assert!(p.iter().zip(&v).any(|(a, b)| a.1 != b.1), "{p:?}");
}

#[test]
fn a_resumed_run_ends_where_an_uninterrupted_one_does() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, split) = (dir.path().join("whole"), dir.path().join("split"));
    let base = [
        "evolve",
        "--synthetic",
        "--seed",
        "5",
        "--checkpoint-every",
        "10",
    ];
    let run = |out: &Path, gens: &str, resume: bool| {
        let mut args: Vec<&str> = base.to_vec();
        args.extend(["--generations", gens, "--out", out.to_str().unwrap()]);
        if resume {
            args.push("--resume");
        }
        let o = evovis(&args);
        assert!(o.status.success(), "{}", text(&o));
    };
    run(&whole, "50", false);
    run(&split, "20", false);
    run(&split, "50", true);
    assert_eq!(detector(&whole)["genome"], detector(&split)["genome"]);
    assert_eq!(detector(&whole)["history"], detector(&split)["history"]);
}

#[test]
fn bad_input_is_named_and_nothing_panics() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let o = evovis(&[
        "evolve",
        missing.to_str().unwrap(),
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains("nope") && t.contains("no such dataset folder") && !t.contains("panicked"),
        "{t}"
    );

    let o = evovis(&[
        "evolve",
        "--synthetic",
        "--mutation-rate",
        "2",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("mutation_rate"), "{}", text(&o));

    // Resuming without a checkpoint names the file it looked for.
    let o = evovis(&[
        "evolve",
        "--synthetic",
        "--resume",
        "--out",
        dir.path().join("empty").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("checkpoint.json"), "{}", text(&o));
}

#[test]
fn ctrl_c_stops_cleanly_and_writes_the_best_so_far() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let child = Command::new(env!("CARGO_BIN_EXE_evovis"))
        .args([
            "evolve",
            "--synthetic",
            "--generations",
            "100000000",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until evolution has started (the first checkpoint exists), then interrupt.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !out.join("checkpoint.json").exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "evolution never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let d = detector(&out);
    assert_eq!(d["stop_reason"], "interrupted");
    assert!(d["generations"].as_u64().unwrap() >= 25);
}

/// A generated dataset and a detector evolved on it, for the commands that use detectors.
fn dataset_and_detector(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let data = dir.join("data");
    let o = evovis(&[
        "generate",
        data.to_str().unwrap(),
        "--width",
        "80",
        "--height",
        "60",
        "--seed",
        "2",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let run = dir.join("run");
    let o = evovis(&[
        "evolve",
        data.to_str().unwrap(),
        "--generations",
        "60",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    (data, run.join("detector.json"))
}

#[test]
fn generate_then_evolve_on_the_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (data, detector_file) = dataset_and_detector(dir.path());
    assert!(
        data.join("train/images/000.png").is_file() && data.join("test/masks/011.png").is_file()
    );
    assert_eq!(detector(detector_file.parent().unwrap())["generations"], 60);
}

#[test]
fn evaluate_scores_evolved_and_baseline_detectors_on_one_table() {
    let dir = tempfile::tempdir().unwrap();
    let (data, detector) = dataset_and_detector(dir.path());
    let o = evovis(&[
        "evaluate",
        data.to_str().unwrap(),
        "--detector",
        detector.to_str().unwrap(),
        "--detector",
        "colour-band",
        "--detector",
        "otsu",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("run ")
            && t.contains("colour band")
            && t.contains("Otsu")
            && t.contains("ms/frame"),
        "{t}"
    );
    let o = evovis(&["evaluate", data.to_str().unwrap(), "--detector", "magic"]);
    assert!(
        !o.status.success() && text(&o).contains("magic"),
        "{}",
        text(&o)
    );
}

#[test]
fn detect_runs_several_detectors_over_a_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (data, detector) = dataset_and_detector(dir.path());
    let out = dir.path().join("detections");
    let d = detector.to_str().unwrap();
    let o = evovis(&[
        "detect",
        data.join("test/images").to_str().unwrap(),
        "--detector",
        d,
        "--detector",
        d,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("frames/s"));
    let csv = std::fs::read_to_string(out.join("detections.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 12 * 2, "{csv}");
    assert!(out.join("run/000.png").is_file() && out.join("run-2/011.png").is_file());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("detections.json")).unwrap())
            .unwrap();
    assert_eq!(json.as_array().unwrap().len(), 24);
}

#[test]
fn export_and_show_an_evolved_detector() {
    let dir = tempfile::tempdir().unwrap();
    let (data, detector) = dataset_and_detector(dir.path());
    let rs = dir.path().join("mug.rs");
    let o = evovis(&[
        "export",
        detector.to_str().unwrap(),
        "--out",
        rs.to_str().unwrap(),
        "--function",
        "find_mug",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let code = std::fs::read_to_string(&rs).unwrap();
    assert!(
        code.contains("pub fn find_mug(bgr: &opencv::core::Mat)") && code.contains("// node "),
        "{code}"
    );
    let o = evovis(&[
        "export",
        detector.to_str().unwrap(),
        "--out",
        rs.to_str().unwrap(),
        "--function",
        "not valid",
    ]);
    assert!(!o.status.success() && text(&o).contains("not a Rust identifier"));

    let shown = dir.path().join("show");
    let image = data.join("test/images/000.png");
    let o = evovis(&[
        "show",
        detector.to_str().unwrap(),
        image.to_str().unwrap(),
        "--out",
        shown.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let dot = std::fs::read_to_string(shown.join("graph.dot")).unwrap();
    assert!(
        dot.starts_with("digraph detector") && dot.contains("-> mask"),
        "{dot}"
    );
    assert!(shown.join("nodes.png").is_file());
    // Graphviz is installed by ./setup; where it is on the PATH, the rendered graph must exist.
    if Command::new("dot").arg("-V").output().is_ok() {
        assert!(shown.join("graph.svg").is_file() && shown.join("graph.png").is_file());
    }
}

#[test]
fn simulate_writes_a_labelled_dataset_of_both_eyes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let scene = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/scenes/three_objects.toml"
    );
    let o = evovis(&[
        "simulate",
        scene,
        "--actions",
        "static,lean_left",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // The stereo check: each action's target, triangulated from both eyes' masks, lies within
    // 2 cm of the body's true position (the mask's centroid is the visible surface's, not the
    // body's centre).
    let errors: Vec<f64> = text(&o)
        .lines()
        .filter(|l| {
            (l.starts_with("static") || l.starts_with("lean_left")) && l.matches('(').count() == 2
        })
        .map(|l| l.split_whitespace().last().unwrap().parse().unwrap())
        .collect();
    assert_eq!(errors.len(), 2, "{}", text(&o));
    // Both actions are reported as done, and the outcomes are written.
    let outcomes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("actions.json")).unwrap()).unwrap();
    assert!(
        outcomes
            .as_array()
            .unwrap()
            .iter()
            .all(|a| a["succeeded"] == true),
        "{outcomes}"
    );
    assert!(
        errors.iter().all(|&e| e < 20.0),
        "localisation errors {errors:?} mm"
    );
    let images: Vec<_> = std::fs::read_dir(out.join("dataset/train/images"))
        .unwrap()
        .collect();
    assert_eq!(images.len(), 4, "two actions, two eyes");
    assert!(out
        .join("dataset/train/masks/001_lean_left_right_eye.png")
        .is_file());
    assert!(out.join("contact_sheet.png").is_file());
    let frames: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("frames.json")).unwrap()).unwrap();
    assert!(frames
        .as_array()
        .unwrap()
        .iter()
        .all(|f| f["target_pixels"].as_u64().unwrap() > 50));
    // The dataset trains a detector as any other does.
    let o = evovis(&[
        "evolve",
        out.join("dataset").to_str().unwrap(),
        "--generations",
        "20",
        "--out",
        dir.path().join("run").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));

    let o = evovis(&[
        "simulate",
        scene,
        "--actions",
        "static,juggle",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("action `juggle` is not in the built-in repertoire")
            && !text(&o).contains("repertoire the repertoire"),
        "{}",
        text(&o)
    );
}

/// The recording opens with an independent reader (the Python `mcap` package in the venv) with
/// the channels, Foxglove schemas and message counts it should have, and a dataset rebuilt from
/// it equals the one written while simulating.
#[test]
fn recordings_read_back_independently_and_rebuild_the_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = simulate("one_object", "static,lean_right,static", 0, &out);
    assert!(o.status.success(), "{}", text(&o));
    let mcap = out.join("episode.mcap");
    let python = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv/bin/python");
    let script = r#"
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    channels = {c.topic: [summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding, c.message_encoding, summary.statistics.channel_message_counts[c.id]] for c in summary.channels.values()}
print(json.dumps(channels))
"#;
    let o = Command::new(python)
        .args(["-c", script, mcap.to_str().unwrap()])
        .output()
        .expect("the venv's python runs");
    assert!(o.status.success(), "{}", text(&o));
    let channels: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let frames = 3; // per eye
    for eye in ["left_eye", "right_eye"] {
        assert_eq!(
            channels[format!("/{eye}/image")],
            serde_json::json!(["foxglove.RawImage", "protobuf", "protobuf", frames])
        );
        assert_eq!(
            channels[format!("/{eye}/labels")],
            serde_json::json!(["foxglove.RawImage", "protobuf", "protobuf", frames])
        );
        assert_eq!(
            channels[format!("/{eye}/depth")],
            serde_json::json!(["foxglove.RawImage", "protobuf", "protobuf", frames])
        );
        assert_eq!(
            channels[format!("/{eye}/calibration")],
            serde_json::json!(["foxglove.CameraCalibration", "protobuf", "protobuf", frames])
        );
    }
    assert_eq!(
        channels["/tf"],
        serde_json::json!([
            "foxglove.FrameTransforms",
            "protobuf",
            "protobuf",
            2 * frames
        ])
    );
    assert_eq!(
        channels["/action"],
        serde_json::json!(["evovis.Action", "jsonschema", "json", 2 * frames])
    );

    let rebuilt = dir.path().join("rebuilt");
    let o = evovis(&[
        "dataset",
        mcap.to_str().unwrap(),
        "--labels",
        "oracle",
        "--out",
        rebuilt.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for sub in ["images", "masks"] {
        let mut names: Vec<_> = std::fs::read_dir(out.join("dataset/train").join(sub))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        assert_eq!(names.len(), 2 * frames);
        for name in names {
            let a = std::fs::read(out.join("dataset/train").join(sub).join(&name)).unwrap();
            let b = std::fs::read(rebuilt.join("train").join(sub).join(&name)).unwrap();
            assert!(a == b, "{sub}/{name:?} differs after the round trip");
        }
    }
    let o = evovis(&[
        "dataset",
        out.join("frames.json").to_str().unwrap(),
        "--out",
        rebuilt.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success()
            && text(&o).contains("frames.json")
            && text(&o).contains("not an MCAP file"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_recording_of_a_push_rebuilds_datasets_with_every_label_source() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = simulate("three_objects_with_arm", "static,push", 2, &out);
    let printed = text(&o);
    assert!(o.status.success(), "{printed}");
    assert!(
        printed.contains("motion") && out.join("labels.png").is_file(),
        "{printed}"
    );
    let mcap = out.join("episode.mcap");
    // Where the target stood at the first look: what a user would state for discovered labels.
    let infos: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("frames.json")).unwrap()).unwrap();
    let start = &infos[0]["objects"][0][1];
    let near = format!("{},{}", start[0], start[1]);
    let rebuilt = |labels: &str| {
        let ds = dir.path().join(labels);
        let o = evovis(&[
            "dataset",
            mcap.to_str().unwrap(),
            "--labels",
            labels,
            "--target-near",
            &near,
            "--out",
            ds.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{labels}: {}", text(&o));
        experiments::Dataset::load(&ds).unwrap().train
    };
    let oracle = rebuilt("oracle");
    let bbox = rebuilt("bbox");
    let motion = rebuilt("motion");
    let discovered = rebuilt("discovered");
    // Both eyes after each action; motion and discovered labels only after the push (its
    // before-frames are in the recording, not in the datasets).
    assert_eq!(
        (oracle.len(), bbox.len(), motion.len(), discovered.len()),
        (4, 4, 2, 2)
    );
    let ds = dir.path().join("unsaid");
    let o = evovis(&[
        "dataset",
        mcap.to_str().unwrap(),
        "--labels",
        "discovered",
        "--out",
        ds.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("--target-near") && !ds.exists(),
        "{}",
        text(&o)
    );
    for (kind, split) in [
        ("bbox", &bbox),
        ("motion", &motion),
        ("discovered", &discovered),
    ] {
        for image in &split.images {
            let truth = oracle.images.iter().find(|o| o.name == image.name).unwrap();
            let mcc = cgp::Sample::new(&truth.image, &truth.mask)
                .unwrap()
                .confusion_of_mask(&image.mask)
                .mcc();
            println!("{kind} {}: MCC {mcc:.3} against oracle", image.name);
            assert!(mcc > 0.5, "{kind} {}: MCC {mcc:.3}", image.name);
        }
    }
}

#[test]
fn a_query_whose_reader_goes_away_ends_quietly() {
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("q.db");
    db::Database::open(db.to_str().unwrap()).unwrap();
    // 200,000 rows, far more than a pipe holds, read by a reader that takes one block and goes
    // (as `evovis query … | head` does).
    let mut child = Command::new(env!("CARGO_BIN_EXE_evovis"))
        .args([
            "query",
            "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c WHERE x < 200000) \
             SELECT x FROM c",
            "--db",
            db.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut block = [0u8; 4096];
    stdout.read_exact(&mut block).unwrap();
    drop(stdout);
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
        "{stderr}"
    );
    // Ended by the closed pipe, as a Unix filter is, not by an error of its own.
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        output.status.signal(),
        Some(13),
        "{:?}: {stderr}",
        output.status
    );
}

/// The README's 200-seed comparison is what `evovis compare` prints of the file it names:
/// the figures are the data's, not copied by hand.
#[test]
fn the_readme_s_pooled_comparison_is_the_kept_file_s() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let file = format!("{root}/docs/choosing_matters_greedy_random.csv");
    let o = evovis(&["compare", &file]);
    let printed = text(&o);
    assert!(o.status.success(), "{printed}");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).unwrap();
    let line = readme
        .lines()
        .find(|l| l.trim_start().starts_with("6       greedy     200"))
        .expect("the README's 200-seed table");
    // jobs, final, vs random with its interval, P(> random) with its interval, p
    let cells: Vec<&str> = line
        .split("  ")
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .collect();
    assert_eq!(cells.len(), 7, "{line}");
    for cell in &cells[2..] {
        assert!(
            printed.contains(cell),
            "README's `{cell}` is not in\n{printed}"
        );
    }
    assert!(
        printed.contains("400 jobs' finals from 1 file (0 jobs"),
        "{printed}"
    );
}
