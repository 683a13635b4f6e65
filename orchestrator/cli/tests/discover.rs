//! `evovis discover` as a user runs it: a tiny discovery spec in two processes, its table, its
//! trials file and chart, learning from the discovered labels; and a bad spec named.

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
}
