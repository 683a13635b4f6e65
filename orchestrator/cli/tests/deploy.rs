//! The launch files in `deploy/` (systemd, Kubernetes, Slurm) start workers with flags this
//! binary accepts: each file's worker command line, run against an empty queue, exits cleanly.

mod common;
use common::{evovis, text};
use std::path::Path;

/// The arguments after `worker` in a launch file's command line.
fn worker_args(file: &str, content: &str) -> Vec<String> {
    let line = content
        .lines()
        .find(|l| {
            !l.trim_start().starts_with('#') && l.contains("worker") && l.contains("--lease-secs")
        })
        .unwrap_or_else(|| panic!("{file}: no worker command line"));
    let tokens: Vec<String> = if line.contains("args:") {
        // YAML flow sequence: args: ["worker", "--lease-secs", "30", ...]
        let inside = line.split_once('[').unwrap().1.rsplit_once(']').unwrap().0;
        inside
            .split(',')
            .map(|t| t.trim().trim_matches('"').to_string())
            .collect()
    } else {
        line.split_whitespace().map(str::to_string).collect()
    };
    let at = tokens.iter().position(|t| t == "worker").unwrap();
    tokens[at + 1..].to_vec()
}

#[test]
fn every_launch_file_starts_a_worker_with_flags_that_exist() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = tempfile::tempdir().unwrap();
    for file in [
        "deploy/systemd/evovis-worker@.service",
        "deploy/kubernetes/workers.yaml",
        "deploy/slurm/workers.sbatch",
    ] {
        let content = std::fs::read_to_string(root.join(file)).unwrap();
        let mut args = worker_args(file, &content);
        assert!(
            args.iter().any(|a| a == "--stop-within"),
            "{file}: {args:?}"
        );
        if !args.iter().any(|a| a == "--until-idle") {
            args.push("--until-idle".into());
        }
        let db = dir.path().join("empty.db");
        let store = dir.path().join("store");
        let mut all = vec!["worker".to_string()];
        all.extend(args);
        all.extend(["--db".into(), db.display().to_string()]);
        all.extend(["--store".into(), store.display().to_string()]);
        let all: Vec<&str> = all.iter().map(String::as_str).collect();
        let out = evovis(&all);
        assert!(
            out.status.success(),
            "{file}: evovis {all:?}: {}",
            text(&out)
        );
    }
}
