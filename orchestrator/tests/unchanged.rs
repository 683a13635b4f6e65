//! Results that a change of the code's shape must not change: a fixed small experiment (the
//! `sided_block` world at 80×60, one seed, the control and `round_robin` through a rotation, a
//! push and a lean) gives the actions, genome hashes and metrics it gave when this test was
//! written, bit for bit. Rearranging code (issue 34) must leave the digest as it is; a change
//! that means to change results changes it, and its commit says so and why. Its scene keeps
//! the 4096-texel shadow maps it was written with (the default became 2048 on 2026-12-24, a
//! change of the images, not of the code's shape).

mod common;

use common::jobs::Said;
use db::Database;
use orchestrator::queue;
use orchestrator::store::Store;
use orchestrator::worker::{self, WorkerSettings};

/// The digest of the experiment below, as 17c3ab7 (before the untangling of issue 34) and
/// every commit since computed it.
const DIGEST: &str = "13dc1cd27e4b67723c950bf0f8bb7ce06fe3894c98e41a4749e154911ae5a6e0";

/// Every row a job's results are made of, as text with each number's bits.
fn results_of(db: &Database, experiment: &str) -> String {
    let mut text = String::new();
    for (what, sql) in [
        (
            "actions",
            "SELECT j.strategy, a.step, a.name, a.succeeded, a.detail, a.target_moved, a.frames \
             FROM actions a JOIN jobs j ON j.id = a.job_id ORDER BY j.strategy, a.step",
        ),
        (
            "detectors",
            "SELECT j.strategy, d.step, d.target, d.genome_hash \
             FROM detectors d JOIN jobs j ON j.id = d.job_id ORDER BY j.strategy, d.step, d.target",
        ),
        (
            "metrics",
            "SELECT j.strategy, m.step, m.target, m.eval_set, m.name, m.value \
             FROM metrics m JOIN jobs j ON j.id = m.job_id \
             ORDER BY j.strategy, m.step, m.target, m.eval_set, m.name",
        ),
    ] {
        let table = db.query(sql).unwrap();
        assert!(!table.rows.is_empty(), "{experiment}: no {what}");
        text.push_str(&format!("{what}\n"));
        for row in table.rows {
            let cells: Vec<String> = row
                .iter()
                .map(|v| match v {
                    db::Value::Real(x) => format!("{:016x}", x.to_bits()),
                    v => v.to_string(),
                })
                .collect();
            text.push_str(&cells.join(" "));
            text.push('\n');
        }
    }
    text
}

#[test]
fn a_fixed_small_experiment_gives_the_results_it_always_gave() {
    let dir = tempfile::tempdir().unwrap();
    let scene = format!(
        "{}\n[view]\nwidth = 80\nheight = 60\nshadow_size = 4096\n",
        experiments::sim::scene::preset("sided_block").unwrap()
    );
    std::fs::write(dir.path().join("small_block.toml"), scene).unwrap();
    let spec = dir.path().join("unchanged.toml");
    std::fs::write(
        &spec,
        "name = \"unchanged\"\nscene = \"small_block.toml\"\n\
         actions = [\"rotate\", \"push\", \"lean_left\"]\nlabels = \"oracle\"\nbudget = 3\nseed = 2\n\
         [evolution]\nbaseline_generations = 40\ngenerations_per_action = 15\n\
         [sweep]\nstrategy = [\"static_only\", \"round_robin\"]\n",
    )
    .unwrap();
    let db = Database::open(dir.path().join("unchanged.db").to_str().unwrap()).unwrap();
    queue::submit(&db, &spec, &[]).unwrap();
    let said = Said::default();
    let store = Store::open("memory://").unwrap();
    let summary = worker::work(&db, &store, &WorkerSettings::new("test"), &said).unwrap();
    assert_eq!(summary.succeeded, 2, "{}", said.text());
    let results = results_of(&db, "unchanged");
    let digest = orchestrator::store::sha256_hex(results.as_bytes());
    println!("{results}digest {digest}");
    assert_eq!(
        digest, DIGEST,
        "the fixed experiment's results changed (printed above): if the change meant to \
         change them, say why in its commit and record the new digest here"
    );
}
