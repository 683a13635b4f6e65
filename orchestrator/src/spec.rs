//! Experiment specs (TOML) and the jobs they expand into.
//!
//! A spec names a scene (a preset or a scene file), the targets, the actions the strategy may
//! choose from, the label source, the strategy, the action budget, the evolver's settings and a
//! seed; `[sweep]` (or `--sweep key=a,b`) lists values of seed, strategy, scene or labels, and
//! every combination becomes one job. Everything is checked at submit, so a job that reaches a
//! worker can run: an error names the spec file and the field.

use crate::strategy::Strategy;
use anyhow::{bail, Context};
use experiments::data::labels::LabelSource;
use experiments::data::repertoire::Repertoire;
use experiments::sim::scene::{names_of, SceneFiles};
use experiments::sim::SceneSpec;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

mod evolution;
pub use evolution::EvolutionSpec;

/// Where a spec's `scene`, `repertoire` and a scene's `mjcf` are read from.
#[derive(Clone, Copy, Debug)]
pub enum SpecFiles<'a> {
    /// Files on disk, relative to this folder (a spec file's own, on the command line).
    Disk(&'a Path),
    /// Only the texts sent with the spec, by name (the HTTP service): no path on the server
    /// is ever opened, so no error can show a server file's content.
    Sent(&'a BTreeMap<String, String>),
}

impl SpecFiles<'_> {
    /// The text of the file a field names.
    fn read(&self, file: &str, field: &str, name: &str) -> anyhow::Result<String> {
        match self {
            SpecFiles::Disk(base) => {
                let path = base.join(name);
                std::fs::read_to_string(&path).with_context(|| {
                    format!("{file}: field `{field}`: cannot read {}", path.display())
                })
            }
            SpecFiles::Sent(sent) => sent.get(name).cloned().with_context(|| {
                format!(
                    "{file}: field `{field}`: `{name}` is not among the files sent with the spec \
                     ({}); a spec sent to the service names no file on the server",
                    names_of(sent)
                )
            }),
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    pub name: String,
    /// A preset (one_object, three_objects, five_objects, three_objects_with_arm, household,
    /// sided_block, clutter_2, clutter_3, clutter_5) or a scene file, relative to the spec.
    pub scene: String,
    /// Objects to learn detectors for; the scene's target if empty.
    #[serde(default)]
    pub targets: Vec<String>,
    /// What the strategy may choose from, after the static baseline.
    #[serde(default = "default_actions")]
    pub actions: Vec<String>,
    /// A repertoire file (relative to the spec); the built-in one if absent.
    pub repertoire: Option<String>,
    #[serde(default = "default_labels")]
    pub labels: LabelSource,
    /// Where the object that `discovered` labels learn is said to be (x, y on the table,
    /// metres): the discovered object nearest this point is the target. Needed with
    /// discovered labels; the `targets` name is then only what validation scores against.
    pub target_near: Option<[f64; 2]>,
    #[serde(default = "default_strategy")]
    pub strategy: Strategy,
    #[serde(default)]
    pub seed: u64,
    /// Actions after the baseline.
    #[serde(default = "default_budget")]
    pub budget: usize,
    #[serde(default)]
    pub priority: i64,
    #[serde(default = "default_attempts")]
    pub max_attempts: i64,
    #[serde(default)]
    pub evolution: EvolutionSpec,
    #[serde(default)]
    pub sweep: Sweep,
}

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    #[serde(default)]
    pub seed: Vec<u64>,
    #[serde(default)]
    pub strategy: Vec<Strategy>,
    #[serde(default)]
    pub scene: Vec<String>,
    #[serde(default)]
    pub labels: Vec<LabelSource>,
}

fn default_actions() -> Vec<String> {
    ["static", "lean_left", "lean_right"]
        .map(String::from)
        .to_vec()
}
fn default_labels() -> LabelSource {
    LabelSource::Oracle
}
fn default_strategy() -> Strategy {
    Strategy::RoundRobin
}
fn default_budget() -> usize {
    4
}
fn default_attempts() -> i64 {
    3
}

/// One job: everything a worker needs, with the scene and repertoire texts inlined so that it
/// needs no files.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct JobSpec {
    pub experiment: String,
    pub scene_name: String,
    pub scene_toml: String,
    pub repertoire_toml: String,
    pub targets: Vec<String>,
    pub actions: Vec<String>,
    pub labels: LabelSource,
    /// See [`ExperimentSpec::target_near`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_near: Option<[f64; 2]>,
    pub strategy: Strategy,
    pub seed: u64,
    pub budget: usize,
    pub evolution: EvolutionSpec,
    /// The files the job's scene reads (its `mjcf`), sent with a spec that came over HTTP or
    /// read from the submitter's disk at submit: the job reads these and never the worker's
    /// disk. `None` when the scene needs none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub files: Option<BTreeMap<String, String>>,
    /// The files the scene's own MJCF reads for its assets (meshes, textures), by the name it
    /// gives them, put into the artifact store at submit (content-hashed) unless they came as
    /// texts sent with the spec: a worker fetches them, and needs nothing of the submitter's
    /// disk.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub scene_files: BTreeMap<String, db::Artifact>,
    /// Their bytes: read with the spec at submit, or fetched from the store when the job starts
    /// ([`JobSpec::fetch_scene_files`]).
    #[serde(skip)]
    pub scene_file_bytes: BTreeMap<String, Vec<u8>>,
}

impl JobSpec {
    pub fn scene(&self) -> anyhow::Result<SceneSpec> {
        let files = match &self.files {
            Some(sent) => SceneFiles::Sent(sent),
            None => SceneFiles::Disk,
        };
        let mut scene = SceneSpec::from_toml_in(&self.scene_toml, &self.scene_name, files)?;
        scene.mjcf_assets.extend(self.scene_file_bytes.clone());
        let missing = scene.missing_assets();
        if !missing.is_empty() {
            bail!(
                "the job's scene reads asset files it does not carry: {} (a job's own come from \
                 the artifact store when it starts)",
                missing.join(", ")
            );
        }
        Ok(scene)
    }

    /// Fetches the scene files the job names from `store`, each checked against its hash.
    pub fn fetch_scene_files(&mut self, store: &crate::store::Store) -> anyhow::Result<()> {
        for (name, artifact) in &self.scene_files {
            if !self.scene_file_bytes.contains_key(name) {
                let bytes = store
                    .get(artifact)
                    .with_context(|| format!("the scene's file `{name}`"))?;
                self.scene_file_bytes.insert(name.clone(), bytes.to_vec());
            }
        }
        Ok(())
    }
    pub fn repertoire(&self) -> anyhow::Result<Repertoire> {
        Ok(Repertoire::from_toml(
            &self.repertoire_toml,
            "the job's repertoire",
        )?)
    }

    /// A job's spec as the queue stores it (JSON); an error names the field that does not read.
    pub fn from_stored(json: &str) -> Result<JobSpec, StoredSpecError> {
        let mut de = serde_json::Deserializer::from_str(json);
        serde_path_to_error::deserialize(&mut de).map_err(|e| StoredSpecError {
            field: e.path().to_string(),
            source: e.into_inner(),
        })
    }

    /// The spec as the queue stores it.
    pub fn to_stored(&self) -> String {
        serde_json::to_string(self).expect("a job spec serialises")
    }
}

/// A stored job spec that does not read (written by another version, or damaged).
#[derive(Debug, thiserror::Error)]
#[error("its stored spec does not read at field `{field}`")]
pub struct StoredSpecError {
    pub field: String,
    #[source]
    pub source: serde_json::Error,
}

/// A spec's value for one of the enums, parsed as the spec file would spell it.
fn named<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    T::deserialize(serde::de::value::StrDeserializer::<serde::de::value::Error>::new(text))
        .map_err(|e| e.to_string())
}

/// Reads a spec and expands it (with `--sweep key=a,b` overrides) into checked jobs.
pub fn load(
    path: &Path,
    sweeps: &[String],
) -> anyhow::Result<(ExperimentSpec, String, Vec<JobSpec>)> {
    let file = path.display().to_string();
    let text =
        std::fs::read_to_string(path).with_context(|| format!("{file}: cannot read the spec"))?;
    let (spec, jobs) = load_text(
        &text,
        &file,
        path.parent().unwrap_or(Path::new(".")),
        sweeps,
    )?;
    Ok((spec, text, jobs))
}

/// Expands a spec given as TOML text (`name` for messages), reading the files it names
/// relative to `base`, as [`load`] does for a spec file in that folder.
pub fn load_text(
    text: &str,
    name: &str,
    base: &Path,
    sweeps: &[String],
) -> anyhow::Result<(ExperimentSpec, Vec<JobSpec>)> {
    parse(text, name, sweeps, SpecFiles::Disk(base))
}

/// Checks a spec sent to the service (TOML text) with the files sent with it, exactly as
/// [`load`] checks a spec file, but reading nothing from disk: its scene is a preset or one of
/// `files`, and so are its repertoire and its scene's `mjcf`.
pub fn load_sent(
    text: &str,
    name: &str,
    files: &BTreeMap<String, String>,
    sweeps: &[String],
) -> anyhow::Result<(ExperimentSpec, Vec<JobSpec>)> {
    let (spec, mut jobs) = parse(text, name, sweeps, SpecFiles::Sent(files))?;
    for j in &mut jobs {
        j.files = Some(files.clone());
    }
    Ok((spec, jobs))
}

fn parse(
    text: &str,
    file: &str,
    sweeps: &[String],
    files: SpecFiles,
) -> anyhow::Result<(ExperimentSpec, Vec<JobSpec>)> {
    let mut spec: ExperimentSpec =
        toml::from_str(text).map_err(|e| anyhow::anyhow!("{file}: {}", e.to_string().trim()))?;
    for s in sweeps {
        let (key, values) = s.split_once('=').with_context(|| {
            format!("--sweep `{s}`: write KEY=V1,V2 (KEY one of seed, strategy, scene, labels)")
        })?;
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
        match key.trim() {
            "seed" => {
                spec.sweep.seed = values
                    .iter()
                    .map(|v| {
                        v.parse()
                            .with_context(|| format!("--sweep seed: `{v}` is not a whole number"))
                    })
                    .collect::<anyhow::Result<_>>()?
            }
            "strategy" => {
                spec.sweep.strategy = values
                    .iter()
                    .map(|v| named(v).map_err(|e| anyhow::anyhow!("--sweep strategy: {e}")))
                    .collect::<anyhow::Result<_>>()?
            }
            "scene" => spec.sweep.scene = values,
            "labels" => {
                spec.sweep.labels = values
                    .iter()
                    .map(|v| named(v).map_err(|e| anyhow::anyhow!("--sweep labels: {e}")))
                    .collect::<anyhow::Result<_>>()?
            }
            other => bail!("--sweep `{other}`: not one of seed, strategy, scene, labels"),
        }
    }
    let jobs = expand(&spec, file, files)?;
    Ok((spec, jobs))
}

fn or_one<T: Clone>(values: &[T], default: T) -> Vec<T> {
    if values.is_empty() {
        vec![default]
    } else {
        values.to_vec()
    }
}

fn expand(spec: &ExperimentSpec, file: &str, files: SpecFiles) -> anyhow::Result<Vec<JobSpec>> {
    check_fields(spec, file)?;
    let repertoire_toml = match &spec.repertoire {
        Some(p) => files.read(file, "repertoire", p)?,
        None => experiments::data::repertoire::DEFAULT_REPERTOIRE.to_string(),
    };
    let repertoire = Repertoire::from_toml(&repertoire_toml, "the repertoire")
        .map_err(|err| anyhow::anyhow!("{file}: field `repertoire`: {err}"))?;
    if spec.actions.is_empty() {
        bail!("{file}: field `actions` is empty");
    }
    let no_arm_action = no_arm_action(&repertoire, spec, file)?;
    let mut jobs = Vec::new();
    for scene_name in or_one(&spec.sweep.scene, spec.scene.clone()) {
        let scene_toml = scene_text(&scene_name, file, files)?;
        // On disk, a scene's `mjcf` is relative to the scene file (not to where evovis runs).
        let (scene_files, scene_file) = match files {
            SpecFiles::Disk(base) => (
                SceneFiles::Disk,
                base.join(&scene_name).display().to_string(),
            ),
            SpecFiles::Sent(sent) => (SceneFiles::Sent(sent), scene_name.clone()),
        };
        let scene = SceneSpec::from_toml_in(&scene_toml, &scene_file, scene_files)
            .map_err(|err| anyhow::anyhow!("{file}: field `scene`: {err}"))?;
        // Asset files from disk go to the store at submit; sent ones must have been sent.
        let missing = scene.missing_assets();
        if !missing.is_empty() {
            bail!(
                "{file}: field `scene`: its mjcf reads {}, not among the files sent with the spec \
                 ({}); send each by the name the mjcf gives it",
                missing.join(", "),
                match files {
                    SpecFiles::Sent(sent) => names_of(sent),
                    SpecFiles::Disk(_) => String::new(),
                }
            );
        }
        let scene_file_bytes = match files {
            SpecFiles::Disk(_) => scene.mjcf_assets.clone(),
            SpecFiles::Sent(_) => BTreeMap::new(),
        };
        // A scene's own MJCF from the submitter's disk goes into the job, so that a worker on
        // another machine needs no file of the submitter's.
        let inlined = match (&files, &scene.mjcf, &scene.mjcf_text) {
            (SpecFiles::Disk(_), Some(path), Some(xml)) => {
                Some(BTreeMap::from([(path.clone(), xml.clone())]))
            }
            _ => None,
        };
        let targets = targets_of(spec, &scene, file)?;
        for source in or_one(&spec.sweep.labels, spec.labels) {
            check_label_source(
                source,
                spec,
                (&scene, &targets[..]),
                no_arm_action.as_deref(),
                file,
            )?;
            for strategy in or_one(&spec.sweep.strategy, spec.strategy) {
                if strategy.is_ceiling() && source.needs_self_model() {
                    bail!(
                        "{file}: field `strategy`: {strategy} tries every action from the same simulator state, which a robot watching itself (with {source} labels) cannot return to; use another label source for the ceiling"
                    );
                }
                for seed in or_one(&spec.sweep.seed, spec.seed) {
                    jobs.push(JobSpec {
                        experiment: spec.name.clone(),
                        scene_name: scene_name.clone(),
                        scene_toml: scene_toml.clone(),
                        repertoire_toml: repertoire_toml.clone(),
                        targets: targets.clone(),
                        actions: spec.actions.clone(),
                        labels: source,
                        target_near: spec.target_near,
                        strategy,
                        seed,
                        budget: spec.budget,
                        evolution: spec.evolution.clone(),
                        files: inlined.clone(),
                        scene_files: BTreeMap::new(),
                        scene_file_bytes: scene_file_bytes.clone(),
                    });
                }
            }
        }
    }
    Ok(jobs)
}

/// The fields a spec is refused for before anything is read: a name, a budget, attempts, and
/// the evolver's settings.
fn check_fields(spec: &ExperimentSpec, file: &str) -> anyhow::Result<()> {
    if spec.name.trim().is_empty() {
        bail!("{file}: field `name` is empty");
    }
    if spec.budget > 1000 {
        bail!(
            "{file}: field `budget` is {}; at most 1000 actions",
            spec.budget
        );
    }
    if spec.max_attempts < 1 {
        bail!("{file}: field `max_attempts` must be at least 1");
    }
    let e = &spec.evolution;
    if e.checkpoint_every == 0 {
        bail!("{file}: field `evolution.checkpoint_every` must be at least 1");
    }
    if !(0.0..=1.0).contains(&e.min_improvement) {
        bail!(
            "{file}: field `evolution.min_improvement` must lie in 0..=1 (got {})",
            e.min_improvement
        );
    }
    if !(e.ucb_exploration >= 0.0) {
        bail!("{file}: field `evolution.ucb_exploration` must be 0 or more");
    }
    e.retraining_settings(e.baseline_generations.max(1))
        .validate()
        .map_err(|err| anyhow::anyhow!("{file}: field `evolution`: {err}"))?;
    Ok(())
}

/// The targets a job learns (the scene's own unless the spec names some), each in the scene.
fn targets_of(spec: &ExperimentSpec, scene: &SceneSpec, file: &str) -> anyhow::Result<Vec<String>> {
    let targets = if spec.targets.is_empty() {
        vec![scene.target.clone()]
    } else {
        spec.targets.clone()
    };
    for t in &targets {
        if scene.label_of(t).is_none() {
            let names: Vec<&str> = scene.object.iter().map(|o| o.name.as_str()).collect();
            bail!(
                "{file}: field `targets`: `{t}` is not in scene `{}` (objects: {})",
                scene.name,
                names.join(", ")
            );
        }
    }
    Ok(targets)
}

/// A scene's TOML: a preset, or a file beside the spec (on disk, or sent with it).
fn scene_text(scene_name: &str, file: &str, files: SpecFiles) -> anyhow::Result<String> {
    Ok(match experiments::sim::scene::preset(scene_name) {
        Some(text) => text.to_string(),
        None => {
            let presets: Vec<&str> = experiments::sim::scene::PRESETS
                .iter()
                .map(|(n, _)| *n)
                .collect();
            match files {
                SpecFiles::Disk(base) => {
                    let path = base.join(scene_name);
                    std::fs::read_to_string(&path).with_context(|| {
                        format!(
                            "{file}: field `scene`: `{scene_name}` is neither a preset ({}) nor a readable file ({})",
                            presets.join(", "),
                            path.display()
                        )
                    })?
                }
                SpecFiles::Sent(sent) => sent.get(scene_name).cloned().with_context(|| {
                    format!(
                        "{file}: field `scene`: `{scene_name}` is neither a preset ({}) nor a file sent with the spec ({}); a spec sent to the service names no file on the server",
                        presets.join(", "),
                        names_of(sent)
                    )
                })?,
            }
        }
    })
}

/// If the spec's actions include no arm action, the repertoire's arm actions by name (for the
/// error that says one is needed).
fn no_arm_action(
    repertoire: &Repertoire,
    spec: &ExperimentSpec,
    file: &str,
) -> anyhow::Result<Option<String>> {
    let is_arm = |a: &experiments::data::repertoire::Action| a.kind.moves_things();
    let chosen = repertoire
        .select(&spec.actions, "the repertoire")
        .map_err(|err| anyhow::anyhow!("{file}: field `actions`: {err}"))?;
    if chosen.iter().any(is_arm) {
        return Ok(None);
    }
    let arm: Vec<&str> = repertoire
        .action
        .iter()
        .filter(|a| is_arm(a))
        .map(|a| a.name.as_str())
        .collect();
    Ok(Some(arm.join(", ")))
}

/// Whether a label source can label this scene's targets with these actions (`no_arm_action`: if
/// the spec's actions include none, the repertoire's arm actions by name):
/// motion and discovered labels need an arm action and learn the scene's target; discovered
/// labels need a point to look near.
fn check_label_source(
    source: LabelSource,
    spec: &ExperimentSpec,
    (scene, targets): (&SceneSpec, &[String]),
    no_arm_action: Option<&str>,
    file: &str,
) -> anyhow::Result<()> {
    if source.needs_motion() {
        // Motion and discovered labels come only from actions that move things, so
        // such a job needs one (it is also its baseline) and learns one target.
        if let Some(arm_actions) = no_arm_action {
            bail!(
                "{file}: field `labels`: {source} labels need an arm action among `actions` (the repertoire's: {arm_actions})"
            );
        }
        if scene.robot.is_none() {
            bail!(
                "{file}: field `labels`: {source} labels need a scene with a [robot] to act (scene `{}` has none)",
                scene.name
            );
        }
        if targets != [scene.target.clone()] {
            bail!(
                "{file}: field `targets`: with {source} labels the target is the object the arm moves, the scene's target `{}`",
                scene.target
            );
        }
    }
    if source.needs_point() {
        match spec.target_near {
            None => bail!(
                "{file}: field `target_near`: discovered labels learn the discovered object nearest a point you state: write target_near = [x, y] (metres on the table)"
            ),
            Some(p) if !p.iter().all(|v| v.is_finite() && v.abs() <= 10.0) => bail!(
                "{file}: field `target_near`: [{}, {}] is not a point on the table (metres, each within 10 of the origin)",
                p[0], p[1]
            ),
            Some(_) => {}
        }
    }
    Ok(())
}

impl JobSpec {
    /// What distinguishes this job within its experiment.
    pub fn label(&self) -> String {
        format!(
            "scene={} labels={} strategy={} seed={}",
            self.scene_name, self.labels, self.strategy, self.seed
        )
    }
}
