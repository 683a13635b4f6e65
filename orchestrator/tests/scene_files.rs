//! A scene of one's own whose MJCF reads files (a mesh, a texture) runs on a worker that has
//! none of them: submit sends them into the store, content-hashed, and the worker fetches
//! them and hands them to MuJoCo by name.

mod common;

use common::hosts::walk;
use common::jobs::{Said, QUICK};
use db::{Database, JobState};
use orchestrator::queue;
use orchestrator::store::Store;
use orchestrator::worker::{self, WorkerSettings};
use std::path::Path;

/// A binary STL: a small square pyramid (6 triangles), `h` metres high.
fn pyramid_stl(h: f32) -> Vec<u8> {
    let (a, b, c, d, top) = (
        [-0.03f32, -0.03, 0.0],
        [0.03, -0.03, 0.0],
        [0.03, 0.03, 0.0],
        [-0.03, 0.03, 0.0],
        [0.0, 0.0, h],
    );
    let triangles = [
        [a, c, b],
        [a, d, c],
        [a, b, top],
        [b, c, top],
        [c, d, top],
        [d, a, top],
    ];
    let mut stl = vec![0u8; 80];
    stl.extend((triangles.len() as u32).to_le_bytes());
    for t in triangles {
        stl.extend([0u8; 12]); // MuJoCo computes the normals
        for v in t {
            for x in v {
                stl.extend(x.to_le_bytes());
            }
        }
        stl.extend([0u8; 2]);
    }
    stl
}

/// A 16×16 PNG in two colours.
fn texture_png() -> Vec<u8> {
    let image = opencv::core::Mat::new_rows_cols_with_default(
        16,
        16,
        opencv::core::CV_8UC3,
        opencv::core::Scalar::new(40.0, 120.0, 200.0, 0.0),
    )
    .unwrap();
    orchestrator::files::png(&image).unwrap()
}

/// The submitter's folder: `mine.toml` whose MJCF (`mine.xml`) gives the target a mesh from
/// `meshes/` and a texture from `textures/`; returns the spec's path.
fn submitter(dir: &Path) -> std::path::PathBuf {
    let one = experiments::sim::SceneSpec::from_toml(
        experiments::sim::scene::preset("one_object").unwrap(),
        "one_object",
    )
    .unwrap();
    let xml = one.to_mjcf(3);
    let assets = "  <asset>\n";
    let body = "<body name=\"object:mug\"";
    assert!(xml.contains(assets) && xml.contains(body), "{xml}");
    let body_end = xml[xml.find(body).unwrap()..].find('>').unwrap() + xml.find(body).unwrap() + 1;
    let xml = format!(
        "{}<geom name=\"pyramid\" type=\"mesh\" mesh=\"pyramid\" material=\"painted\" pos=\"0 0 0.045\" mass=\"0.01\"/>{}",
        &xml[..body_end],
        &xml[body_end..]
    )
    .replacen(
        assets,
        "  <asset>\n    <mesh name=\"pyramid\" file=\"pyramid.stl\"/>\n    \
         <texture name=\"paint\" type=\"2d\" file=\"paint.png\"/>\n    \
         <material name=\"painted\" texture=\"paint\"/>\n",
        1,
    )
    .replacen(
        "<mujoco model=\"one_object\">",
        "<mujoco model=\"one_object\">\n  <compiler meshdir=\"meshes\" texturedir=\"textures\"/>",
        1,
    );
    assert!(
        xml.contains("<compiler meshdir"),
        "the model's name changed: {xml}"
    );
    std::fs::create_dir_all(dir.join("meshes")).unwrap();
    std::fs::create_dir_all(dir.join("textures")).unwrap();
    std::fs::write(dir.join("meshes/pyramid.stl"), pyramid_stl(0.04)).unwrap();
    std::fs::write(dir.join("textures/paint.png"), texture_png()).unwrap();
    std::fs::write(dir.join("mine.xml"), xml).unwrap();
    std::fs::write(
        dir.join("mine.toml"),
        "name = \"mine\"\ntarget = \"mug\"\nmjcf = \"mine.xml\"\n[view]\nwidth = 80\nheight = 60\n\
         [[object]]\nname = \"mug\"\nshape = \"cylinder\"\nsize = [0.03, 0.045]\n\
         rgba = [0.15, 0.25, 0.85, 1.0]\nposition = [0.0, 0.0]\n",
    )
    .unwrap();
    let path = dir.join("own.toml");
    std::fs::write(
        &path,
        format!("name = \"own\"\nscene = \"mine.toml\"\nbudget = 1\nmax_attempts = 1\n{QUICK}"),
    )
    .unwrap();
    path
}

#[test]
fn a_mesh_and_a_texture_on_the_submitter_s_disk_alone_reach_the_worker_through_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let submitting = dir.path().join("submitter");
    let path = submitter(&submitting);
    let db = Database::open(&format!("sqlite://{}", dir.path().join("q.db").display())).unwrap();
    let store_dir = dir.path().join("store");
    let location = store_dir.to_str().unwrap();
    let store = Store::open(location).unwrap();

    // Without a store they have nowhere to go: nothing is queued, and the error says why.
    let err = format!("{:#}", queue::submit(&db, &path, &[]).unwrap_err());
    assert!(
        err.contains("meshes/pyramid.stl") && err.contains("--store"),
        "{err}"
    );
    assert!(db.jobs().unwrap().is_empty());
    // A file the MJCF names that is not there is named at submit.
    std::fs::rename(
        submitting.join("textures/paint.png"),
        submitting.join("paint.png"),
    )
    .unwrap();
    let err = format!(
        "{:#}",
        queue::submit_with_store(&db, location, &path, &[]).unwrap_err()
    );
    assert!(err.contains("textures/paint.png"), "{err}");
    std::fs::rename(
        submitting.join("paint.png"),
        submitting.join("textures/paint.png"),
    )
    .unwrap();

    let submitted =
        queue::submit_with_store(&db, location, &path, &["seed=1,2".to_string()]).unwrap();
    // The two jobs name the same two objects: each file is stored once, by its hash.
    let stored: Vec<_> = walk(&store_dir.join("scene-files"));
    assert_eq!(stored.len(), 2, "{stored:?}");
    let specs: Vec<String> = submitted
        .jobs
        .iter()
        .map(|id| db.job(*id).unwrap().spec)
        .collect();
    assert!(specs[0].contains("meshes/pyramid.stl") && specs[0].contains("scene-files/"));
    // The submitter's disk is gone: the worker (another machine) has the store alone.
    std::fs::remove_dir_all(&submitting).unwrap();
    let said = Said::default();
    let summary = worker::work(&db, &store, &WorkerSettings::new("elsewhere"), &said).unwrap();
    assert_eq!(summary.succeeded, 2, "{}", said.text());
    for id in &submitted.jobs {
        let job = db.job(*id).unwrap();
        assert_eq!(job.state, JobState::Succeeded, "{:?}", job.error);
    }

    // A store that lost a file fails the job with the file's name, not MuJoCo's guess.
    let again = queue::submit_with_store(
        &db,
        location,
        &submitter(&submitting),
        &["seed=3".to_string()],
    )
    .unwrap();
    for f in walk(&store_dir.join("scene-files")) {
        std::fs::remove_file(f).unwrap();
    }
    let said = Said::default();
    worker::work(&db, &store, &WorkerSettings::new("elsewhere"), &said).unwrap();
    let job = db.job(again.jobs[0]).unwrap();
    let error = job.error.unwrap_or_default();
    assert!(
        job.state != JobState::Succeeded && error.contains("the scene's file"),
        "{:?}: {error}",
        job.state
    );
}

#[test]
fn a_spec_sent_to_the_service_sends_the_files_its_mjcf_reads_or_is_refused_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    submitter(dir.path());
    let text = |name: &str| std::fs::read_to_string(dir.path().join(name)).unwrap();
    let mut files: std::collections::BTreeMap<String, String> = ["mine.toml", "mine.xml"]
        .into_iter()
        .map(|n| (n.to_string(), text(n)))
        .collect();
    let spec = text("own.toml");
    let err = format!(
        "{:#}",
        orchestrator::spec::load_sent(&spec, "the spec", &files, &[]).unwrap_err()
    );
    assert!(
        err.contains("meshes/pyramid.stl")
            && err.contains("textures/paint.png")
            && err.contains("not among the files sent"),
        "{err}"
    );
    // Sent as texts by the names the MJCF gives them, they travel in the job itself.
    files.insert(
        "meshes/pyramid.stl".into(),
        "solid pyramid\nendsolid pyramid\n".into(),
    );
    files.insert("textures/paint.png".into(), "not really a PNG".into());
    let (_, jobs) = orchestrator::spec::load_sent(&spec, "the spec", &files, &[]).unwrap();
    let back = orchestrator::spec::JobSpec::from_stored(&jobs[0].to_stored()).unwrap();
    assert!(back.scene_files.is_empty());
    let scene = back.scene().unwrap();
    assert_eq!(
        scene.mjcf_assets["meshes/pyramid.stl"],
        b"solid pyramid\nendsolid pyramid\n"
    );
    assert!(scene.missing_assets().is_empty());
}
