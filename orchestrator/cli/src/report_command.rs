//! `evovis report EXPERIMENT`: the report's tables printed, its charts written. `evovis compare
//! FILES`: the report's paired comparison of finals, pooled from CSV files of `job_results`.

use db::Database;
use orchestrator::finals::Pool;
use orchestrator::report::Report;
use orchestrator::store::Store;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct ReportArgs {
    /// An experiment's id or name.
    experiment: String,
    /// Folder for validation_mcc.png and fitness.png.
    #[arg(long, default_value = "runs/report")]
    out: PathBuf,
    #[command(flatten)]
    db: crate::places::DbArg,
    /// The charts also go to the artifact store, named in the database as the experiment's.
    #[command(flatten)]
    store: crate::places::StoreArg,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    print(
        &args.db.open()?,
        &args.experiment,
        &args.out,
        &args.store.open()?,
    )
}

/// Prints the per-action and per-strategy tables, writes the charts and keeps them in the
/// store.
pub fn print(db: &Database, experiment: &str, out: &Path, store: &Store) -> anyhow::Result<()> {
    let report = Report::of(db, experiment)?;
    print!("{}", report.text());
    let charts = report.write_charts(out)?;
    let stored = report.store_charts(charts, db, store)?;
    println!(
        "\nwrote {0}/validation_mcc.png and {0}/fitness.png (in {1} as {2})",
        out.display(),
        store.location(),
        stored
            .iter()
            .map(|(_, a)| a.key.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct CompareArgs {
    /// CSV files of job_results (`evovis query --format csv "SELECT * FROM job_results"`),
    /// one per chunk of seeds; each job may appear in one of them only.
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

pub fn compare(args: CompareArgs) -> anyhow::Result<()> {
    print!("{}", Pool::read(&args.files)?.text());
    Ok(())
}
