//! The architecture, checked (after rust-analyzer's tidy test): what ARCHITECTURE.md says of
//! the crates' boundaries, read off `cargo metadata` and the sources, so that it stays true.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The workspace's packages as `cargo metadata` describes them.
fn metadata() -> Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON")
}

struct Package {
    name: String,
    dir: PathBuf,
    /// (dependency, kind: "normal", "dev" or "build").
    deps: Vec<(String, String)>,
    target_kinds: BTreeSet<String>,
}

fn packages() -> Vec<Package> {
    let m = metadata();
    m["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| Package {
            name: p["name"].as_str().unwrap().to_string(),
            dir: Path::new(p["manifest_path"].as_str().unwrap())
                .parent()
                .unwrap()
                .to_path_buf(),
            deps: p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| {
                    (
                        d["name"].as_str().unwrap().to_string(),
                        d["kind"].as_str().unwrap_or("normal").to_string(),
                    )
                })
                .collect(),
            target_kinds: p["targets"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|t| t["kind"].as_array().unwrap().clone())
                .map(|k| k.as_str().unwrap().to_string())
                .collect(),
        })
        .collect()
}

/// The code of a file, without its comments' lines (docs may name what the code may not use).
fn code_of(file: &Path) -> String {
    std::fs::read_to_string(file)
        .unwrap()
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `.rs` file below `dir`.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.is_dir() {
            out.extend(rust_files(&path));
        } else if path.extension().is_some_and(|x| x == "rs") {
            out.push(path);
        }
    }
    out.sort();
    out
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

#[test]
fn each_outside_crate_is_known_to_one_crate_only() {
    // (crate from outside, the workspace packages that may depend on it): pyo3 in the
    // simulator (Rust driving Python) and in the Python package (Python driving Rust).
    let owners: [(&str, &[&str]); 8] = [
        ("pyo3", &["experiments", "evovis-python"]),
        ("numpy", &["evovis-python"]),
        ("pythonize", &["evovis-python"]),
        ("sqlx", &["db"]),
        ("clap", &["evovis"]),
        ("axum", &["evovis-service"]),
        ("askama", &["evovis-service"]),
        ("tower-http", &["evovis-service"]),
    ];
    let packages = packages();
    assert!(packages.len() >= 6, "the whole workspace is read");
    for p in &packages {
        for (dep, kind) in &p.deps {
            for (outside, owner) in owners {
                assert!(
                    dep != outside || owner.contains(&p.name.as_str()),
                    "{} depends on {outside} ({kind}); only {owner:?} may",
                    p.name
                );
            }
        }
    }
}

#[test]
fn dependencies_between_the_crates_point_one_way() {
    // What each crate may depend on: orchestrator → experiments, detectors, db → cgp, the
    // service over the libraries, and the binary over all of them; the Python package over
    // the libraries too. Nothing depends on the binary or the Python package, and no library
    // on the service.
    let allowed: BTreeMap<&str, &[&str]> = [
        ("cgp", &[][..]),
        ("detectors", &["cgp"][..]),
        ("experiments", &["cgp"][..]),
        ("db", &[][..]),
        (
            "orchestrator",
            &["cgp", "detectors", "experiments", "db"][..],
        ),
        (
            "evovis-service",
            &["orchestrator", "cgp", "detectors", "experiments", "db"][..],
        ),
        (
            "evovis",
            &[
                "evovis-service",
                "orchestrator",
                "cgp",
                "detectors",
                "experiments",
                "db",
            ][..],
        ),
        (
            "evovis-python",
            &["orchestrator", "cgp", "detectors", "experiments", "db"][..],
        ),
    ]
    .into();
    let packages = packages();
    let names: BTreeSet<&str> = packages.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        allowed.keys().copied().collect(),
        "a new crate needs a place in ARCHITECTURE.md and in this table"
    );
    for p in &packages {
        for (dep, kind) in &p.deps {
            if !names.contains(dep.as_str()) || (kind == "dev" && *dep == p.name) {
                continue; // outside crates, and a crate's own test features
            }
            assert!(
                allowed[p.name.as_str()].contains(&dep.as_str()),
                "{} depends on {dep} ({kind}): that arrow points the wrong way",
                p.name
            );
        }
    }
    let binary = packages.iter().find(|p| p.name == "evovis").unwrap();
    assert_eq!(
        binary.target_kinds,
        ["bench", "bin", "custom-build", "test"]
            .map(String::from)
            .into(),
        "the binary package has no library for others to depend on"
    );
    let python = packages.iter().find(|p| p.name == "evovis-python").unwrap();
    assert_eq!(
        python.target_kinds,
        ["cdylib"].map(String::from).into(),
        "the Python package is an extension module only, for Python to import"
    );
}

#[test]
fn every_source_file_says_why_it_exists_and_stays_short() {
    let mut checked = 0;
    for p in packages() {
        for file in rust_files(&p.dir.join("src")) {
            let text = std::fs::read_to_string(&file).unwrap();
            let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
            assert!(
                first.starts_with("//!"),
                "{}: starts without a `//!` module doc",
                file.display()
            );
            let lines = text.lines().count();
            assert!(
                lines <= 600,
                "{}: {lines} lines; split it by purpose (at most about 600)",
                file.display()
            );
            checked += 1;
        }
    }
    assert!(checked > 40, "only {checked} files were read");
}

#[test]
fn the_cli_and_the_python_package_evolve_one_way() {
    // `evovis evolve` and `evovis.evolve` give the same detector for the same seed because
    // both call `orchestrator::evolving`; neither splits, augments or starts a run itself.
    let root = workspace_root();
    let mut checked = 0;
    for dir in ["orchestrator/cli/src", "python/src"] {
        for file in rust_files(&root.join(dir)) {
            let text = code_of(&file);
            for own in [
                "Training::new",
                "held_out(",
                "best_start(",
                "augment::relit",
            ] {
                assert!(
                    !text.contains(own),
                    "{}: uses {own}; evolve through orchestrator::evolving",
                    file.display()
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 10, "only {checked} files were read");
}

#[test]
fn python_stays_in_the_simulator_and_the_evolver_does_no_io() {
    let root = workspace_root();
    for file in rust_files(&root.join("experiments/src")) {
        let text = code_of(&file);
        let in_sim = file.starts_with(root.join("experiments/src/sim"));
        assert!(
            in_sim || !text.contains("pyo3"),
            "{}: only experiments/src/sim knows Python",
            file.display()
        );
    }
    // Discovery finds objects from what the robot sees and does: nothing of it reads the
    // simulator's labels or knows the scene's objects (trials read labels only to score), and
    // neither does the `discovered` label source made from it, nor self-identification (the
    // robot's body from its images and joint angles; `babbling` scores it).
    let mut discovery = rust_files(&root.join("experiments/src/discovery"));
    discovery.push(root.join("experiments/src/discovered.rs"));
    discovery.push(root.join("experiments/src/self_identification.rs"));
    for file in discovery {
        let text = code_of(&file);
        for oracle in ["labels", "mask_of", "SceneSpec", "Session", "sim::"] {
            assert!(
                !text.contains(oracle),
                "{}: uses {oracle}, but discovery never sees the simulator's truth",
                file.display()
            );
        }
    }
    // The reactive grasp sees and feels the target; it never reads where an object truly is
    // or how big it is.
    let grasping = root.join("experiments/src/grasping.rs");
    let text = code_of(&grasping);
    for oracle in ["body_pose", "SceneSpec", "half_width", "Session"] {
        assert!(
            !text.contains(oracle),
            "{}: uses {oracle}, but the grasp works from what the robot sees and feels",
            grasping.display()
        );
    }
    // The robot watching itself feeds its self-model what its eyes and joints give (images,
    // depth, joint angles, time), never the simulator's labels or poses.
    let watching = root.join("experiments/src/watching.rs");
    let text = code_of(&watching);
    for oracle in [
        ".labels(",
        "mask_of",
        "body_pose",
        "SceneSpec",
        "robot_label",
    ] {
        assert!(
            !text.contains(oracle),
            "{}: uses {oracle}, but the self-model learns the body from what the robot senses",
            watching.display()
        );
    }
    for file in rust_files(&root.join("cgp/src")) {
        let text = code_of(&file);
        for io in [
            "std::fs",
            "std::io",
            "println!",
            "eprintln!",
            "std::env",
            "std::net",
        ] {
            assert!(
                !text.contains(io),
                "{}: uses {io}, but cgp does no I/O",
                file.display()
            );
        }
    }
}

#[test]
fn the_code_map_names_every_module() {
    let root = workspace_root();
    let map = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    for p in packages() {
        let src = p.dir.join("src");
        for file in rust_files(&src) {
            let relative = file
                .strip_prefix(&src)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            if relative == "lib.rs" || relative == "main.rs" {
                continue;
            }
            assert!(
                map.contains(&format!("`{relative}`")),
                "ARCHITECTURE.md's code map does not name `{relative}` (of {})",
                p.name
            );
        }
    }
}
