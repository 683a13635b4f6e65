//! `evovis report EXPERIMENT`: the report's tables printed, its charts written.

use db::Database;
use orchestrator::report::Report;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct ReportArgs {
    /// An experiment's id or name.
    experiment: String,
    /// Folder for validation_mcc.png and fitness.png.
    #[arg(long, default_value = "runs/report")]
    out: PathBuf,
    #[command(flatten)]
    db: crate::queue::DbArg,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    print(&args.db.open()?, &args.experiment, &args.out)
}

/// Prints the per-action and per-strategy tables and writes the charts.
pub fn print(db: &Database, experiment: &str, out: &Path) -> anyhow::Result<()> {
    let report = Report::of(db, experiment)?;
    print!("{}", report.text());
    report.write_charts(out)?;
    println!(
        "\nwrote {0}/validation_mcc.png and {0}/fitness.png",
        out.display()
    );
    Ok(())
}
