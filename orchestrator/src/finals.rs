//! Strategies compared from their jobs' final scores alone, pooled from several files.
//!
//! A question that needs hundreds of paired seeds is run in chunks: over several days, on
//! machines with databases of their own, or on a machine that does not outlive the run. What
//! the paired comparison needs of a job is small, and `job_results` holds it: its scene, label
//! source, strategy, seed, state and final validation MCC. So each chunk is kept as that view's
//! CSV (`evovis query --format csv "SELECT * FROM job_results"`), and `evovis compare` pools
//! the files and prints what `evovis report` prints of the finals: the paired comparison with
//! the control and `random`, and the reviewer's table with its Holm-corrected p and the power
//! line. (The per-action and per-step tables need every step's scores, which the files leave
//! out.)
//!
//! Pooling is where a comparison goes quietly wrong, so it is strict: a job that pairs as
//! another already read does (the same strategy, scene, label source and seed) is refused with
//! both places named, since which of the two belongs to the question only its author knows.
//! Jobs that did not succeed are left out, as the report leaves them out, and counted.

use crate::report::{compare, comparisons_text};
use crate::strategy::Strategy;
use crate::verdicts::Verdicts;
use anyhow::{bail, Context};
use db::{Job, JobState, ValidationPoint};
use std::collections::BTreeMap;
use std::path::Path;

/// One job's final validation MCC, and where it was read.
#[derive(Clone, Debug, PartialEq)]
pub struct Final {
    pub scene: String,
    pub label_source: String,
    pub strategy: Strategy,
    pub seed: i64,
    pub final_mcc: f64,
    /// `file:line`, for errors.
    pub source: String,
}

/// What was read from a set of files: the succeeded jobs' finals, pooled.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pool {
    pub finals: Vec<Final>,
    /// Rows of jobs that did not succeed, left out.
    pub left_out: usize,
    pub files: usize,
}

/// The columns a file must have (any others, and any order, are fine): job_results' names.
#[derive(Clone, Copy, strum::VariantArray, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
enum Column {
    Scene,
    LabelSource,
    Strategy,
    Seed,
    State,
    FinalMcc,
}

impl Pool {
    /// Reads and pools `paths`, refusing a job that pairs as one already read.
    pub fn read(paths: &[impl AsRef<Path>]) -> anyhow::Result<Pool> {
        let mut pool = Pool::default();
        let mut seen: BTreeMap<(String, String, Strategy, i64), String> = BTreeMap::new();
        for path in paths {
            let path = path.as_ref();
            let (finals, left_out) = read_file(path)?;
            for f in finals {
                let key = (f.scene.clone(), f.label_source.clone(), f.strategy, f.seed);
                if let Some(first) = seen.get(&key) {
                    bail!(
                        "{}: the job of strategy {} on {} with {} labels and seed {} is already \
                         at {first}; pooled files must hold each job once (keep the run that \
                         belongs to the question)",
                        f.source,
                        f.strategy,
                        f.scene,
                        f.label_source,
                        f.seed
                    );
                }
                seen.insert(key, f.source.clone());
                pool.finals.push(f);
            }
            pool.left_out += left_out;
            pool.files += 1;
        }
        Ok(pool)
    }

    /// The paired comparison and the reviewer's table, as `evovis report` prints them.
    pub fn text(&self) -> String {
        // Each final stands as a job whose last validation score is that final.
        let jobs: Vec<Job> = self
            .finals
            .iter()
            .zip(1..)
            .map(|(f, id)| succeeded_job(id, &f.scene, &f.label_source, f.strategy.name(), f.seed))
            .collect();
        let curves: Vec<ValidationPoint> = jobs
            .iter()
            .zip(&self.finals)
            .map(|(j, f)| ValidationPoint {
                job_id: j.id,
                strategy: j.strategy.clone(),
                seed: j.seed,
                step: 0,
                mcc: f.final_mcc,
            })
            .collect();
        let mut verdicts = Verdicts::of(&jobs, &curves, &[]);
        // What the learner did between steps is not in the files.
        verdicts.learner.clear();
        let mut out = format!(
            "\n{} jobs' finals from {} file{} ({} jobs that did not succeed left out)\n",
            self.finals.len(),
            self.files,
            if self.files == 1 { "" } else { "s" },
            self.left_out
        );
        out.push_str(&comparisons_text(&compare(&jobs, &curves)));
        out.push_str(&verdicts.text());
        out
    }
}

/// A succeeded job of `strategy` on `scene` with `labels` and `seed`, standing for a final
/// (and for the report's tests).
pub(crate) fn succeeded_job(id: i64, scene: &str, labels: &str, strategy: &str, seed: i64) -> Job {
    Job {
        id,
        experiment_id: 0,
        label: String::new(),
        scene: scene.into(),
        strategy: strategy.into(),
        label_source: labels.into(),
        seed,
        spec: String::new(),
        priority: 0,
        state: JobState::Succeeded,
        attempts: 1,
        max_attempts: 1,
        epoch: 0,
        lease_owner: None,
        lease_expires: None,
        progress: None,
        error: None,
        created_at: 0.0,
        finished_at: None,
    }
}

/// One file's succeeded finals, and how many rows it left out.
fn read_file(path: &Path) -> anyhow::Result<(Vec<Final>, usize)> {
    let name = path.display();
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("{name}: cannot read"))?;
    let header = reader
        .headers()
        .with_context(|| format!("{name}: no header line"))?
        .clone();
    let column = |c: &str| {
        header.iter().position(|h| h == c).with_context(|| {
            format!(
                "{name}: no column `{c}`; a file of finals has the columns of job_results \
                 (evovis query --format csv \"SELECT * FROM job_results\"), at least {}",
                <Column as strum::VariantArray>::VARIANTS
                    .iter()
                    .map(|&c| <&str>::from(c))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
    };
    // Where each column is, in `Column`'s order.
    let at: Vec<usize> = <Column as strum::VariantArray>::VARIANTS
        .iter()
        .map(|&c| column(c.into()))
        .collect::<Result<_, _>>()?;
    let mut finals = Vec::new();
    let mut left_out = 0;
    for record in reader.records() {
        let record = record.with_context(|| format!("{name}: not CSV"))?;
        let line = record.position().map_or(0, |p| p.line());
        let source = format!("{name}:{line}");
        let cell = |c: Column| record.get(at[c as usize]).unwrap_or("");
        if cell(Column::State) != JobState::Succeeded.to_string() {
            left_out += 1;
            continue;
        }
        let strategy = Strategy::of_stored(cell(Column::Strategy)).with_context(|| {
            format!(
                "{source}: strategy `{}` is none evovis knows",
                cell(Column::Strategy)
            )
        })?;
        let seed = cell(Column::Seed).parse().with_context(|| {
            format!(
                "{source}: seed `{}` is not a whole number",
                cell(Column::Seed)
            )
        })?;
        let final_mcc: f64 = cell(Column::FinalMcc)
            .parse()
            .ok()
            .filter(|m: &f64| m.is_finite())
            .with_context(|| {
                format!(
                    "{source}: final_mcc `{}` of a succeeded job is not a number",
                    cell(Column::FinalMcc)
                )
            })?;
        finals.push(Final {
            scene: cell(Column::Scene).to_string(),
            label_source: cell(Column::LabelSource).to_string(),
            strategy,
            seed,
            final_mcc,
            source,
        });
    }
    Ok((finals, left_out))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "job_id,scene,strategy,label_source,seed,state,final_mcc\n";

    fn write(dir: &Path, name: &str, body: &str) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, format!("{HEADER}{body}")).unwrap();
        path
    }

    #[test]
    fn files_pool_into_one_paired_comparison() {
        let dir = tempfile::tempdir().unwrap();
        let a = write(
            dir.path(),
            "a.csv",
            "1,s,random,oracle,1,succeeded,0.5\n2,s,greedy,oracle,1,succeeded,0.6\n\
             3,s,greedy,oracle,2,failed,\n",
        );
        let b = write(
            dir.path(),
            "b.csv",
            "1,s,random,oracle,2,succeeded,0.5\n2,s,greedy,oracle,2,succeeded,0.8\n",
        );
        let pool = Pool::read(&[&a, &b]).unwrap();
        assert_eq!((pool.finals.len(), pool.left_out, pool.files), (4, 1, 2));
        let text = pool.text();
        // greedy − random: +0.1 and +0.3 over two seeds.
        assert!(text.contains("+0.200 ["), "{text}");
        assert!(
            text.contains("4 jobs' finals from 2 files (1 jobs"),
            "{text}"
        );
    }

    #[test]
    fn a_job_read_twice_is_refused_with_both_places_named() {
        let dir = tempfile::tempdir().unwrap();
        let a = write(dir.path(), "a.csv", "1,s,random,oracle,1,succeeded,0.5\n");
        let b = write(dir.path(), "b.csv", "9,s,random,oracle,1,succeeded,0.7\n");
        let e = Pool::read(&[&a, &b]).unwrap_err().to_string();
        assert!(e.contains("b.csv:2") && e.contains("a.csv:2"), "{e}");
        // Another scene or label source pairs apart.
        let c = write(dir.path(), "c.csv", "9,t,random,oracle,1,succeeded,0.7\n");
        assert_eq!(Pool::read(&[&a, &c]).unwrap().finals.len(), 2);
    }

    #[test]
    fn bad_files_are_refused_with_the_file_line_and_value_named() {
        let dir = tempfile::tempdir().unwrap();
        let no_column = dir.path().join("n.csv");
        std::fs::write(&no_column, "seed,strategy\n1,random\n").unwrap();
        let e = Pool::read(&[&no_column]).unwrap_err().to_string();
        assert!(e.contains("n.csv: no column `scene`"), "{e}");
        for (body, want) in [
            (
                "1,s,rand,oracle,1,succeeded,0.5\n",
                "x.csv:2: strategy `rand`",
            ),
            (
                "1,s,random,oracle,one,succeeded,0.5\n",
                "x.csv:2: seed `one`",
            ),
            ("1,s,random,oracle,1,succeeded,\n", "x.csv:2: final_mcc ``"),
            (
                "1,s,random,oracle,1,succeeded,NaN\n",
                "x.csv:2: final_mcc `NaN`",
            ),
        ] {
            let path = write(dir.path(), "x.csv", body);
            let e = format!("{:#}", Pool::read(&[&path]).unwrap_err());
            assert!(e.contains(want), "{e}");
        }
        let missing = dir.path().join("missing.csv");
        let e = format!("{:#}", Pool::read(&[&missing]).unwrap_err());
        assert!(e.contains("missing.csv: cannot read"), "{e}");
    }
}
