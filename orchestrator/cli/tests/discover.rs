//! `evovis discover` as a user runs it: a tiny discovery spec in two processes, its table, its
//! trials file and chart, learning from the discovered labels; a bad spec named; and the
//! README's paired table printed again from the kept trials.

mod common;
use common::{evovis, text};

#[test]
fn discover_runs_trials_in_two_processes_and_learns_from_discovered_labels() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("tiny.toml");
    std::fs::write(
        &spec,
        "name = \"tiny\"\nobjects = [2]\nstrategies = [\"uncertainty\", \"random\"]\nseeds = 1\npushes = 1\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let run = evovis(&[
        "discover",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--concurrency",
        "2",
        "--learn",
        "--learn-generations",
        "100",
    ]);
    let printed = text(&run);
    assert!(run.status.success(), "{printed}");
    // A row per strategy, F1 after 0 and 1 pushes, and the learning table.
    for row in ["uncertainty", "random", "after 1", "from discovered"] {
        assert!(printed.contains(row), "no `{row}` in:\n{printed}");
    }
    let trials: Vec<serde_json::Value> = (0..2)
        .flat_map(|k| {
            let text = std::fs::read_to_string(out.join(format!("trials_{k}.jsonl"))).unwrap();
            text.lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(
        trials.len(),
        2,
        "one trial per strategy, shared between the processes"
    );
    for t in &trials {
        let f1 = t["f1"].as_array().unwrap();
        assert_eq!(f1.len(), 2);
        assert!(f1
            .iter()
            .all(|v| (0.0..=1.0).contains(&v.as_f64().unwrap())));
    }
    assert!(out.join("f1_2_objects.png").exists());
    // The strategies compared paired by seed, printed and in paired.json.
    assert!(printed.contains("uncertainty − random"), "{printed}");
    let paired: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("paired.json")).unwrap()).unwrap();
    assert_eq!(paired[0]["what"], "2 objects");
    assert_eq!(paired[0]["seeds"], 1);
}

#[test]
fn a_bad_discovery_spec_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("bad.toml");
    std::fs::write(
        &spec,
        "name = \"bad\"\nobjects = [0]\nstrategies = [\"uncertainty\"]\nseeds = 1\n",
    )
    .unwrap();
    let run = evovis(&[
        "discover",
        spec.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let printed = text(&run);
    assert!(!run.status.success());
    assert!(
        printed.contains("bad.toml") && printed.contains("objects"),
        "{printed}"
    );
    std::fs::write(
        &spec,
        "name = \"bad\"\nobjects = [2]\nstrategies = [\"sideways\"]\nseeds = 1\n",
    )
    .unwrap();
    let printed = text(&evovis(&["discover", spec.to_str().unwrap()]));
    assert!(
        printed.contains("bad.toml") && printed.contains("sideways"),
        "{printed}"
    );
    assert!(!printed.contains("panicked"), "{printed}");
    std::fs::write(
        &spec,
        "name = \"bad\"\nobjects = [2]\nstrategies = [\"uncertainty\"]\nseeds = 1\nend_early = 5.0\n",
    )
    .unwrap();
    let printed = text(&evovis(&["discover", spec.to_str().unwrap()]));
    assert!(
        printed.contains("bad.toml") && printed.contains("`end_early` = 5"),
        "{printed}"
    );
    for (line, named) in [
        (
            "eye_from = [0.0, 0.05, 0.1]",
            "`eye_from` = [0.0, 0.05, 0.1]",
        ),
        ("events_seen = \"sonar\"", "sonar"),
    ] {
        std::fs::write(
            &spec,
            format!("name = \"bad\"\nobjects = [2]\nstrategies = [\"uncertainty\"]\nseeds = 1\n{line}\n"),
        )
        .unwrap();
        let printed = text(&evovis(&["discover", spec.to_str().unwrap(), "--events"]));
        assert!(
            printed.contains("bad.toml") && printed.contains(named),
            "{printed}"
        );
        assert!(!printed.contains("panicked"), "{printed}");
    }
}

/// The README's paired comparison of `discovery_powered.toml` is what `discover --report`
/// prints of the run's trials, kept in `docs/`: the figures are the data's, not copied by hand.
#[test]
fn the_readme_s_paired_patten_table_is_the_kept_trials() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        format!("{root}/docs/discovery_powered_trials.jsonl"),
        dir.path().join("trials_0.jsonl"),
    )
    .unwrap();
    let run = evovis(&[
        "discover",
        &format!("{root}/experiments/specs/discovery_powered.toml"),
        "--out",
        dir.path().to_str().unwrap(),
        "--report",
    ]);
    let printed = text(&run);
    assert!(run.status.success(), "{printed}");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).unwrap();
    for row in ["2 objects", "4 objects", "5 objects", "declines 2→5"] {
        let line = readme
            .lines()
            .find(|l| l.trim_start().starts_with(row) && l.contains('['))
            .unwrap_or_else(|| panic!("the README's paired row `{row}`"));
        let cells: Vec<&str> = line
            .split("  ")
            .map(str::trim)
            .filter(|c| !c.is_empty())
            .collect();
        assert_eq!(cells.len(), 6, "{line}");
        let ours = printed
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("no `{row}` row in\n{printed}"));
        for cell in &cells[1..] {
            assert!(ours.contains(cell), "README's `{cell}` is not in `{ours}`");
        }
    }
}
