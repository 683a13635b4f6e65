//! Databases for test suites (feature `testing`): a SQLite file in a folder, a scratch
//! PostgreSQL database when a server is named, and raw statements to damage one on purpose.

use crate::{AsyncDatabase, DbError, NewJob, Result};

/// A job for queue tests: only its label and priority matter to them.
pub fn job(label: &str, priority: i64) -> NewJob {
    NewJob {
        label: label.into(),
        scene: "one_object".into(),
        strategy: "random".into(),
        label_source: "oracle".into(),
        seed: 7,
        spec: "{}".into(),
        priority,
        max_attempts: 2,
    }
}

/// A fresh, empty PostgreSQL database beside the one `base_url` names; returns its URL.
pub fn scratch_postgres(base_url: &str, name: &str) -> Result<String> {
    use sqlx::migrate::MigrateDatabase;
    sqlx::any::install_default_drivers();
    let (server, _) = base_url
        .rsplit_once('/')
        .ok_or_else(|| DbError::Url(base_url.to_string()))?;
    let url = format!("{server}/{name}");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(DbError::Runtime)?;
    runtime.block_on(async {
        if sqlx::Any::database_exists(&url).await? {
            sqlx::Any::force_drop_database(&url).await?;
        }
        sqlx::Any::create_database(&url).await
    })?;
    Ok(url)
}

/// The databases a test suite should run against: a SQLite file in `dir`, and a scratch
/// PostgreSQL database when `EVOVIS_TEST_POSTGRES_URL` names a server. Without it the
/// PostgreSQL half says loudly that it did not run, and fails under CI (`CI` set), where it
/// must run.
pub fn test_databases(dir: &std::path::Path, name: &str) -> Vec<String> {
    let mut urls = vec![format!(
        "sqlite://{}",
        dir.join(format!("{name}.db")).display()
    )];
    match std::env::var("EVOVIS_TEST_POSTGRES_URL") {
        Ok(base) => {
            let scratch = format!("evovis_{name}_{}", std::process::id());
            urls.push(scratch_postgres(&base, &scratch).expect("a scratch PostgreSQL database"));
        }
        Err(_) => {
            eprintln!(
                "NOTE: the PostgreSQL half of `{name}` did NOT run: set EVOVIS_TEST_POSTGRES_URL \
                 (e.g. postgres://postgres@127.0.0.1:5432/test) to run it"
            );
            assert!(
                std::env::var_os("CI").is_none(),
                "under CI the PostgreSQL tests must run: EVOVIS_TEST_POSTGRES_URL is not set"
            );
        }
    }
    urls
}

impl AsyncDatabase {
    /// Runs one statement unchecked and unfenced (to corrupt a stored job in a test, say);
    /// returns the rows it changed.
    pub async fn execute_unchecked(&self, sql: &str) -> Result<u64> {
        Ok(sqlx::query(sql).execute(&self.pool).await?.rows_affected())
    }
}
