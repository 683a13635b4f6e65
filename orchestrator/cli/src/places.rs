//! `--db` and `--store`: where the results database and the artifact store are, as every
//! command that reads or writes them takes them (flags, or `EVOVIS_DB` / `EVOVIS_STORE`).

use anyhow::Context as _;
use db::Database;
use orchestrator::store::Store;
use std::path::Path;

/// Where the results database is.
#[derive(clap::Args, Clone)]
pub struct DbArg {
    /// The results database: a SQLite file, or sqlite://… / postgres://… (or set EVOVIS_DB).
    #[arg(long = "db", env = "EVOVIS_DB", default_value = "runs/evovis.db")]
    pub location: String,
}

impl DbArg {
    pub fn open(&self) -> anyhow::Result<Database> {
        if !self.location.contains("://") {
            if let Some(dir) = Path::new(&self.location).parent() {
                if !dir.as_os_str().is_empty() {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("{}: cannot create", dir.display()))?;
                }
            }
        }
        Ok(Database::open(&self.location)?)
    }
}

/// Where the artifacts (the jobs' MCAP recordings) are.
#[derive(clap::Args, Clone)]
pub struct StoreArg {
    /// The artifact store: a folder, or s3://BUCKET/PREFIX (AWS_* variables, AWS_ENDPOINT_URL
    /// for an S3 API other than Amazon's), or set EVOVIS_STORE. Every machine's workers and
    /// the service must name the same one.
    #[arg(
        id = "store",
        long = "store",
        env = "EVOVIS_STORE",
        default_value = "runs"
    )]
    pub location: String,
}

impl StoreArg {
    pub fn open(&self) -> anyhow::Result<Store> {
        Ok(Store::open(&self.location)?)
    }
}
