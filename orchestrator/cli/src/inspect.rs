//! `evovis export` and `evovis show`: an evolved detector as Rust code, and as pictures of its
//! program.

use anyhow::Context;
use detectors::export::{export_rust, ExportOptions};
use detectors::show::{graph_dot, node_strip};
use detectors::EvolvedCgp;
use orchestrator::files::{write_atomic, write_png};
use orchestrator::store::ArtifactKind;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// A detector.json written by `evovis evolve`, or a detector's id in the results database.
    detector: PathBuf,
    #[command(flatten)]
    db: crate::places::DbArg,
    /// The Rust file to write.
    #[arg(long)]
    out: PathBuf,
    /// Name of the public function (BGR `Mat` in, mask out).
    #[arg(long, default_value = "detect")]
    function: String,
    /// Also put the export into this artifact store (a folder or s3://BUCKET/PREFIX), named in
    /// the database as the detector's FUNCTION.rs, for everyone who shares the two (only for a
    /// detector of the database).
    #[arg(long)]
    store: Option<String>,
}

pub fn export(args: ExportArgs) -> anyhow::Result<()> {
    let (detector, origin, id) = load(&args.detector, &args.db)?;
    if let (Some(_), None) = (&args.store, id) {
        anyhow::bail!(
            "--store keeps a stored detector's export, named as the detector's in the database; \
             {} is a file, not a detector id of {}",
            args.detector.display(),
            args.db.location
        );
    }
    let valid_name = !args.function.is_empty()
        && args
            .function
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !args.function.starts_with(|c: char| c.is_ascii_digit());
    anyhow::ensure!(
        valid_name,
        "--function {:?} is not a Rust identifier",
        args.function
    );
    let code = export_rust(
        &detector.file,
        &ExportOptions {
            origin: &origin,
            function_name: &args.function,
        },
    );
    write_atomic(&args.out, code.as_bytes())?;
    println!(
        "wrote {} ({} active steps; needs only the opencv crate)",
        args.out.display(),
        detector.program().len()
    );
    if let (Some(location), Some(id)) = (&args.store, id) {
        let store = orchestrator::store::Store::open(location)?;
        let artifact = store.put(ArtifactKind::Export, code.into_bytes())?;
        let name = format!("{}.rs", args.function);
        args.db
            .open()?
            .record_artifact(db::ArtifactOwner::Detector(id), &name, &artifact)?;
        println!(
            "kept in {} as {} (detector {id}'s {name})",
            store.location(),
            artifact.key
        );
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct ShowArgs {
    /// A detector.json written by `evovis evolve`, or a detector's id in the results database.
    detector: PathBuf,
    #[command(flatten)]
    db: crate::places::DbArg,
    /// An image to run it on (its intermediate images are drawn).
    image: PathBuf,
    /// Folder for graph.dot (graph.svg and graph.png when Graphviz is installed) and nodes.png.
    #[arg(long)]
    out: PathBuf,
}

pub fn show(args: ShowArgs) -> anyhow::Result<()> {
    let (detector, _, _) = load(&args.detector, &args.db)?;
    let image = opencv::imgcodecs::imread(&args.image, opencv::imgcodecs::IMREAD_COLOR)
        .ok()
        .filter(|m| !opencv::prelude::MatTraitConst::empty(m))
        .with_context(|| format!("{}: cannot be read as an image", args.image.display()))?;
    let inputs = cgp::prepare_inputs(&image).with_context(|| args.image.display().to_string())?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let title = format!(
        "{} (seed {}, {} generations)",
        detector.name, detector.file.seed, detector.file.generations
    );
    let dot_path = args.out.join("graph.dot");
    write_atomic(
        &dot_path,
        graph_dot(&detector.file.genome, &title).as_bytes(),
    )?;
    write_png(
        &args.out.join("nodes.png"),
        &node_strip(&detector.file.genome, &image, &inputs)?,
    )?;
    let mut wrote = vec!["graph.dot".to_string(), "nodes.png".into()];
    for format in ["svg", "png"] {
        let target = args.out.join(format!("graph.{format}"));
        match std::process::Command::new("dot")
            .arg(format!("-T{format}"))
            .arg(&dot_path)
            .arg("-o")
            .arg(&target)
            .status()
        {
            Ok(status) if status.success() => wrote.push(format!("graph.{format}")),
            Ok(status) => eprintln!("warning: dot failed ({status}); graph.{format} not written"),
            Err(_) => {
                eprintln!("note: Graphviz `dot` is not installed; only graph.dot is written (apt-get install graphviz)");
                break;
            }
        }
    }
    println!("wrote {} in {}", wrote.join(", "), args.out.display());
    Ok(())
}

/// A detector from a file, or (when no such file exists and the argument is a number) from the
/// results database by id; with where it came from, and its id if it is stored.
fn load(
    detector: &std::path::Path,
    db: &crate::places::DbArg,
) -> anyhow::Result<(EvolvedCgp, String, Option<i64>)> {
    let stored_id = (!detector.exists())
        .then(|| detector.to_str().and_then(|s| s.parse::<i64>().ok()))
        .flatten();
    Ok(match stored_id {
        Some(id) => {
            let stored = db.open()?.detector(id)?;
            let file = cgp::EvolvedDetector::from_json(&stored.genome)
                .with_context(|| format!("detector {id} in the database"))?;
            let origin = format!(
                "detector {id} (job {}, target {}, step {}) of {}",
                stored.job_id, stored.target, stored.step, db.location
            );
            (EvolvedCgp::new(stored.target, file), origin, Some(id))
        }
        None => (
            EvolvedCgp::load(detector)?,
            detector.display().to_string(),
            None,
        ),
    })
}
