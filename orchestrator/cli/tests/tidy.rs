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
        ("pyo3", &["experiments", "python"]),
        ("numpy", &["python"]),
        ("pythonize", &["python"]),
        ("sqlx", &["db"]),
        ("clap", &["cli"]),
        ("axum", &["service"]),
        ("askama", &["service"]),
        ("tower-http", &["service"]),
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
            "service",
            &["orchestrator", "cgp", "detectors", "experiments", "db"][..],
        ),
        (
            "cli",
            &[
                "service",
                "orchestrator",
                "cgp",
                "detectors",
                "experiments",
                "db",
            ][..],
        ),
        (
            "python",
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
    let binary = packages.iter().find(|p| p.name == "cli").unwrap();
    assert_eq!(
        binary.target_kinds,
        ["bench", "bin", "custom-build", "test"]
            .map(String::from)
            .into(),
        "the binary package has no library for others to depend on"
    );
    let python = packages.iter().find(|p| p.name == "python").unwrap();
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
    let mut discovery = rust_files(&root.join("experiments/src/perception"));
    discovery.push(root.join("experiments/src/data/discovered.rs"));
    for file in discovery {
        let text = code_of(&file);
        // A `View` carries the rendered labels so that a trial can score what a method found
        // in it; the file that defines it names them, nothing else here may.
        let defines_view = file.ends_with("perception/view.rs");
        for oracle in ["labels", "mask_of", "SceneSpec", "Session", "sim::"] {
            if defines_view && oracle == "labels" {
                continue;
            }
            assert!(
                !text.contains(oracle),
                "{}: uses {oracle}, but discovery never sees the simulator's truth",
                file.display()
            );
        }
    }
    // The reactive grasp sees and feels the target; it never reads where an object truly is
    // or how big it is.
    let grasping = root.join("experiments/src/sim/grasping.rs");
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
    let watching = root.join("experiments/src/data/watching.rs");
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

/// A file's code above its tests (`#[cfg(test)]` at the start of a line), without comments.
fn code_above_tests(file: &Path) -> String {
    let text = code_of(file);
    match text.find("\n#[cfg(test)]") {
        Some(at) => text[..at].to_string(),
        None => text,
    }
}

#[test]
fn no_two_source_files_share_a_name() {
    // A name says which file it is: `queue.rs` in three crates made every reader (and every
    // search) ask which queue. The Python bindings mirror the library's names on purpose.
    let shared = ["lib.rs", "main.rs", "mod.rs", "error.rs", "build.rs"];
    let mut seen: BTreeMap<String, PathBuf> = BTreeMap::new();
    for p in packages().iter().filter(|p| p.name != "python") {
        for file in rust_files(&p.dir.join("src")) {
            let name = file.file_name().unwrap().to_string_lossy().into_owned();
            if shared.contains(&name.as_str()) {
                continue;
            }
            if let Some(other) = seen.insert(name.clone(), file.clone()) {
                panic!(
                    "{} and {} share the name {name}: name each for what it holds",
                    other.display(),
                    file.display()
                );
            }
        }
    }
    assert!(seen.len() > 60, "only {} files were read", seen.len());
}

#[test]
fn each_crate_s_folder_is_named_as_its_package() {
    for p in packages() {
        let folder = p.dir.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(
            folder,
            p.name,
            "{}: the package is {}; name the folder and the package alike",
            p.dir.display(),
            p.name
        );
    }
}

#[test]
fn the_libraries_print_nothing() {
    // A job speaks through `Reporter`; the binary and the service decide what to show. The
    // scratch databases of `db`'s `testing` feature are test support: their `Drop` has no
    // caller to return an error to, and a PostgreSQL test that cannot run says so loudly.
    let allowed = ["db/src/testing.rs"];
    let root = workspace_root();
    let mut checked = 0;
    for crate_dir in ["cgp", "detectors", "experiments", "db", "orchestrator"] {
        let src = root.join(crate_dir).join("src");
        for file in rust_files(&src) {
            let relative = file
                .strip_prefix(&root)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            if allowed.contains(&relative.as_str()) {
                continue;
            }
            let code = code_above_tests(&file);
            for print in ["println!", "eprintln!", "print!(", "eprint!(", "dbg!("] {
                assert!(
                    !code.contains(print),
                    "{relative}: uses {print}, but the libraries print nothing (say it \
                     through the caller's Reporter, or return it)"
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 60, "only {checked} files were read");
}

/// The module path of each source file of a crate (`["sim", "scene"]` for `sim/scene.rs`,
/// `[]` for `lib.rs` or `main.rs`).
fn modules_of(src: &Path) -> BTreeMap<Vec<String>, PathBuf> {
    rust_files(src)
        .into_iter()
        .map(|file| {
            let relative = file.strip_prefix(src).unwrap().with_extension("");
            let mut path: Vec<String> = relative
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if matches!(
                path.last().map(String::as_str),
                Some("mod" | "lib" | "main")
            ) {
                path.pop();
            }
            (path, file)
        })
        .collect()
}

/// Every path a text names after `crate::`, with `use` groups flattened: `crate::{a, b::{c,
/// d}}` gives `a`, `b::c` and `b::d`.
fn crate_paths(code: &str) -> Vec<String> {
    fn flatten(prefix: &str, group: &str, out: &mut Vec<String>) {
        let Some(open) = group.find('{') else {
            out.push(format!("{prefix}{}", group.trim()));
            return;
        };
        let head = format!("{prefix}{}", group[..open].trim());
        let body = &group[open + 1..group.rfind('}').unwrap_or(group.len())];
        let (mut depth, mut start) = (0, 0);
        for (i, c) in body.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    flatten(&head, &body[start..i], out);
                    start = i + 1;
                }
                _ => {}
            }
        }
        flatten(&head, &body[start..], out);
    }
    let mut out = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        if at > 0 && code[..at].ends_with(|c: char| c.is_alphanumeric() || c == '_') {
            continue; // `mycrate::`, not `crate::`
        }
        let rest = &code[at + "crate::".len()..];
        let mut depth = 0;
        let end = rest
            .char_indices()
            .find(|&(_, c)| match c {
                '{' => {
                    depth += 1;
                    false
                }
                '}' if depth == 0 => true,
                '}' => {
                    depth -= 1;
                    false
                }
                _ => depth == 0 && !(c.is_alphanumeric() || c == '_' || c == ':'),
            })
            .map_or(rest.len(), |(i, _)| i);
        flatten("", &rest[..end], &mut out);
    }
    out
}

/// The files of a crate that each file uses (by `crate::` paths and `super::` siblings), not
/// counting the modules it lives in: a module's own parts may use it.
fn file_imports(src: &Path) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let modules = modules_of(src);
    let mut imports = BTreeMap::new();
    for (module, file) in &modules {
        let code = code_above_tests(file);
        let mut uses = BTreeSet::new();
        let mut named: Vec<Vec<String>> = crate_paths(&code)
            .iter()
            .map(|p| {
                p.split("::")
                    .filter(|s| !s.is_empty())
                    .map(String::from)
                    .collect()
            })
            .collect();
        // `super::x` in `a/b.rs` is `crate::a::x` (in `a/b/mod.rs` it would be the same).
        let parent = &module[..module.len().saturating_sub(1)];
        for (at, _) in code.match_indices("super::") {
            let sibling: String = code[at + "super::".len()..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            let mut path = parent.to_vec();
            path.push(sibling);
            named.push(path);
        }
        for path in named {
            let longest = (1..=path.len())
                .rev()
                .map(|n| path[..n].to_vec())
                .find(|prefix| modules.contains_key(prefix));
            if let Some(target) = longest {
                if !module.starts_with(&target) {
                    uses.insert(target);
                }
            }
        }
        imports.insert(module.clone(), uses);
    }
    imports
}

#[test]
fn no_circle_of_files_inside_a_crate() {
    // Files that use each other, directly or around a ring, are one idea split in two places
    // (or two ideas in one knot): a reader cannot read either alone. A module may use the
    // modules it lives in; nothing else may come back around.
    let mut checked = 0;
    for p in packages() {
        let imports = file_imports(&p.dir.join("src"));
        checked += imports.len();
        for start in imports.keys() {
            // A path of imports from `start` back to it, if any (depth-first).
            let mut stack = vec![(start.clone(), vec![start.clone()])];
            let mut visited = BTreeSet::new();
            while let Some((at, path)) = stack.pop() {
                for next in &imports[&at] {
                    if next == start {
                        let ring: Vec<String> = path
                            .iter()
                            .chain([start])
                            .map(|m| {
                                if m.is_empty() {
                                    "crate root".into()
                                } else {
                                    m.join("::")
                                }
                            })
                            .collect();
                        panic!("{}: files in a circle: {}", p.name, ring.join(" → "));
                    }
                    if visited.insert(next.clone()) {
                        let mut longer = path.clone();
                        longer.push(next.clone());
                        stack.push((next.clone(), longer));
                    }
                }
            }
        }
    }
    assert!(checked > 80, "only {checked} files were read");
}

/// Where the files of the experiments crate rooted at `src` use a room they may not, and how
/// many uses were read.
fn rooms_crossed(src: &Path) -> (Vec<String>, usize) {
    // The papers' experiments use the loop's data path, which uses the simulator, which uses
    // perception (what an eye sees, as the methods read it); never the other way, so that the
    // loop runs without any reproduction and the methods without the simulator.
    let below: BTreeMap<&str, &[&str]> = BTreeMap::from([
        ("perception", &[][..]),
        ("sim", &["perception"][..]),
        ("data", &["perception", "sim"][..]),
        ("papers", &["perception", "sim", "data"][..]),
    ]);
    let (mut crossed, mut read) = (Vec::new(), 0);
    for (file, used) in &file_imports(src) {
        let Some(room) = file.first() else {
            continue;
        };
        let Some(allowed) = below.get(room.as_str()) else {
            crossed.push(format!("experiments::{}: in no room", file.join("::")));
            continue;
        };
        for other in used {
            read += 1;
            let to = other.first().map(String::as_str).unwrap_or("crate root");
            if to != room && !allowed.contains(&to) {
                crossed.push(format!(
                    "experiments::{} uses experiments::{}: {room} may use only {allowed:?}",
                    file.join("::"),
                    other.join("::")
                ));
            }
        }
    }
    (crossed, read)
}

#[test]
fn the_loop_knows_its_world_only_as_a_world() {
    let dir = workspace_root().join("orchestrator/src/interaction");
    let files = rust_files(&dir);
    assert!(
        files.len() >= 5,
        "only {} files in {}",
        files.len(),
        dir.display()
    );
    for file in files {
        let text = code_of(&file);
        for simulator in ["Session", "Simulator", "validation_episode"] {
            assert!(
                !text.contains(simulator),
                "{}: names {simulator}; the loop acts through `World` and `Worlds` only",
                file.display()
            );
        }
    }
}

#[test]
fn the_experiments_rooms_point_one_way() {
    let (crossed, read) = rooms_crossed(&workspace_root().join("experiments/src"));
    assert!(crossed.is_empty(), "{crossed:#?}");
    assert!(read > 50, "only {read} uses were read");
}

#[test]
fn the_rooms_check_sees_a_use_that_points_back() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    for room in ["perception", "sim", "data", "papers"] {
        std::fs::create_dir_all(src.join(room)).unwrap();
    }
    std::fs::write(
        src.join("lib.rs"),
        "mod perception; mod sim; mod data; mod papers;\n",
    )
    .unwrap();
    std::fs::write(src.join("perception/mod.rs"), "pub mod view;\n").unwrap();
    std::fs::write(src.join("perception/view.rs"), "pub struct View;\n").unwrap();
    std::fs::write(
        src.join("sim/mod.rs"),
        "use crate::perception::view::View;\n",
    )
    .unwrap();
    std::fs::write(src.join("data/mod.rs"), "pub mod labels;\n").unwrap();
    std::fs::write(
        src.join("data/labels.rs"),
        "use crate::papers::trials::Trial;\n",
    )
    .unwrap();
    std::fs::write(src.join("papers/mod.rs"), "pub mod trials;\n").unwrap();
    std::fs::write(src.join("papers/trials.rs"), "use crate::data::labels;\n").unwrap();
    let (crossed, read) = rooms_crossed(src);
    assert_eq!(read, 3);
    assert_eq!(crossed.len(), 1, "{crossed:?}");
    assert!(crossed[0].starts_with("experiments::data::labels uses experiments::papers::trials"));
}

#[test]
fn the_circle_check_sees_a_circle() {
    // The check above, on a crate made for it: `a` uses `b` through a `use` group, `b` uses
    // `a` as a sibling; `c` uses its parent module and is no circle.
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::create_dir_all(src.join("m")).unwrap();
    std::fs::write(src.join("lib.rs"), "mod m;\n").unwrap();
    std::fs::write(src.join("m/mod.rs"), "mod a; mod b; mod c;\n").unwrap();
    std::fs::write(src.join("m/a.rs"), "use crate::{m::{b::B, c}, x};\n").unwrap();
    std::fs::write(src.join("m/b.rs"), "fn f() { super::a::g() }\n").unwrap();
    std::fs::write(src.join("m/c.rs"), "use crate::m::Thing;\n").unwrap();
    let imports = file_imports(src);
    let m = |s: &str| -> Vec<String> { s.split("::").map(String::from).collect() };
    assert_eq!(imports[&m("m::a")], [m("m::b"), m("m::c")].into());
    assert_eq!(imports[&m("m::b")], [m("m::a")].into());
    assert!(imports[&m("m::c")].is_empty(), "{:?}", imports[&m("m::c")]);
}

/// Every function of a source file above its tests, with its length in lines: from the `fn`
/// line to the `}` at the same indent (rustfmt's layout).
fn functions_of(file: &Path) -> Vec<(String, usize, usize)> {
    let text = std::fs::read_to_string(file).unwrap();
    let lines: Vec<&str> = text
        .lines()
        .take_while(|l| !l.starts_with("#[cfg(test)]"))
        .collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let body = line.trim_start();
        let indent = &line[..line.len() - body.len()];
        let signature = body
            .trim_start_matches("pub ")
            .trim_start_matches("pub(crate) ")
            .trim_start_matches("pub(super) ")
            .trim_start_matches("async ")
            .trim_start_matches("const ")
            .trim_start_matches("unsafe ");
        let Some(rest) = signature.strip_prefix("fn ") else {
            continue;
        };
        // A trait's declaration ends its signature with `;` where a definition opens `{`
        // (on the `fn` line, or on the line that closes a signature laid over several).
        let signature_end = lines[i..]
            .iter()
            .map(|l| l.trim_end())
            .find(|l| l.ends_with(';') || l.ends_with('{'));
        if signature_end.is_some_and(|l| l.ends_with(';')) {
            continue;
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let close = format!("{indent}}}");
        if let Some(end) = lines[i..].iter().position(|l| *l == close) {
            out.push((name, i + 1, end + 1));
        }
    }
    out
}

#[test]
fn no_function_runs_past_a_hundred_lines() {
    // A function a reader cannot hold in one view hides its steps: split it where its steps
    // are (as `Session::perform`, `SceneSpec::from_toml_in` and `spec::expand` were).
    let root = workspace_root();
    let mut checked = 0;
    for p in packages() {
        for file in rust_files(&p.dir.join("src")) {
            let relative = file
                .strip_prefix(&root)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            for (name, _, lines) in functions_of(&file) {
                checked += 1;
                assert!(
                    lines <= 100,
                    "{relative}: fn {name} is {lines} lines; split it where its steps are \
                     (at most 100)"
                );
            }
        }
    }
    assert!(checked > 500, "only {checked} functions were read");
}

#[test]
fn function_lengths_are_read_as_rustfmt_lays_them_out() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("f.rs");
    std::fs::write(
        &file,
        "fn a() {\n    1;\n}\n\nimpl X {\n    pub(crate) fn b(\n        x: u8,\n    ) {\n        \
         {\n        }\n    }\n    fn declared();\n    fn declared_long(\n        x: u8,\n    ) -> u8;\n}\n\
         #[cfg(test)]\nfn c() {\n}\n",
    )
    .unwrap();
    assert_eq!(
        functions_of(&file),
        [("a".to_string(), 1, 3), ("b".to_string(), 6, 6)]
    );
}

/// The type a line (its indent removed) opens a block of (`impl … for T {`, `impl T {`, `struct T`,
/// `enum T`, `trait T`), if it opens one.
fn block_type(line: &str) -> Option<String> {
    let line = ["pub(crate) ", "pub(super) ", "pub "]
        .iter()
        .find_map(|p| line.strip_prefix(p))
        .unwrap_or(line);
    let named = if let Some(rest) = line.strip_prefix("impl") {
        let mut rest = rest;
        // Generic parameters right after `impl`, balanced.
        if rest.starts_with('<') {
            let mut depth = 0;
            let end = rest.char_indices().find_map(|(i, c)| {
                depth += match c {
                    '<' => 1,
                    '>' => -1,
                    _ => 0,
                };
                (depth == 0).then_some(i)
            })?;
            rest = &rest[end + 1..];
        }
        let rest = rest.rsplit_once(" for ").map_or(rest, |(_, ty)| ty);
        rest.trim_start()
    } else {
        ["struct ", "enum ", "trait "]
            .iter()
            .find_map(|k| line.strip_prefix(k))?
    };
    let name: String = named
        .rsplit("::")
        .next()?
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect();
    (!name.is_empty() && name.starts_with(|c: char| c.is_ascii_uppercase())).then_some(name)
}

/// Every block of the workspace's sources that is of a type (from its opening line to the `}`
/// at the same indent that closes it, rustfmt's layout), by the type.
fn blocks_by_type() -> BTreeMap<String, Vec<String>> {
    let mut blocks: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for p in packages() {
        for file in rust_files(&p.dir.join("src")) {
            let text = code_above_tests(&file);
            let lines: Vec<&str> = text.lines().collect();
            for (i, line) in lines.iter().enumerate() {
                // At any indent: a macro's items (the function table's `impl Function`) too.
                let body = line.trim_start();
                let Some(ty) = block_type(body) else {
                    continue;
                };
                let close = format!("{}}}", &line[..line.len() - body.len()]);
                let end = if body.trim_end().ends_with(';') {
                    i
                } else {
                    lines[i..]
                        .iter()
                        .position(|l| l.starts_with(&close))
                        .map_or(lines.len() - 1, |e| i + e)
                };
                blocks
                    .entry(ty)
                    .or_default()
                    .push(lines[i..=end].join("\n"));
            }
        }
    }
    blocks
}

/// Whether `block` defines `member`: a function, a field, a constant or a variant.
fn defines(block: &str, member: &str) -> bool {
    [
        format!("fn {member}("),
        format!("fn {member}<"),
        format!(" {member}: "),
        format!("const {member}:"),
    ]
    .iter()
    .any(|d| block.contains(d.as_str()))
        || block.lines().any(|l| {
            l.trim_start()
                .strip_prefix(member)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with([',', ' ', '(', '{']))
        })
}

/// Every `` `Type::member` `` that `text` cites.
fn cited_members(text: &str) -> BTreeSet<(String, String)> {
    let mut cited = BTreeSet::new();
    for quoted in text.split('`').skip(1).step_by(2) {
        let Some((ty, member)) = quoted.split_once("::") else {
            continue;
        };
        let word = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_alphanumeric() || c == '_');
        if word(ty) && word(member) && ty.starts_with(|c: char| c.is_ascii_uppercase()) {
            cited.insert((ty.to_string(), member.to_string()));
        }
    }
    cited
}

#[test]
fn every_type_s_member_the_architecture_cites_exists() {
    // A map that names `LabelSource::mask` after it is gone sends a reader looking for it.
    let map = std::fs::read_to_string(workspace_root().join("ARCHITECTURE.md")).unwrap();
    let blocks = blocks_by_type();
    // Types of other crates the map cites by name.
    let outside = ["Python"];
    let cited = cited_members(&map);
    assert!(cited.len() > 30, "only {} citations were read", cited.len());
    for (ty, member) in cited {
        if outside.contains(&ty.as_str()) {
            continue;
        }
        let of = blocks
            .get(&ty)
            .unwrap_or_else(|| panic!("ARCHITECTURE.md cites `{ty}::{member}`: no type `{ty}`"));
        assert!(
            of.iter().any(|b| defines(b, &member)),
            "ARCHITECTURE.md cites `{ty}::{member}`: `{ty}` has no `{member}`"
        );
    }
}

#[test]
fn the_citation_check_reads_impls_structs_and_enums() {
    assert_eq!(
        block_type("impl<'r> FromRow<'r, AnyRow> for AttemptRow {"),
        Some("AttemptRow".into())
    );
    assert_eq!(block_type("impl Run<'_> {"), Some("Run".into()));
    assert_eq!(block_type("pub enum FrameStep {"), Some("FrameStep".into()));
    assert_eq!(block_type("fn main() {"), None);
    let block = "pub enum Pick {\n    Action(usize),\n    LookAgain,\n}";
    assert!(defines(block, "LookAgain") && defines(block, "Action"));
    assert!(!defines(block, "Look"));
    assert!(defines(
        "impl Session {\n    pub fn act(&mut self) {}\n}",
        "act"
    ));
    let cited = cited_members("see `Session::act`, `a::b` and `Pick::LookAgain`");
    assert_eq!(cited.len(), 2, "{cited:?}");
}
