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

/// A scratch PostgreSQL database that is dropped (its connections closed by force) when this
/// is dropped, so a test run leaves none behind.
pub struct ScratchPostgres {
    pub url: String,
}

impl ScratchPostgres {
    /// A fresh, empty database named `name` beside the one `base_url` names.
    pub fn new(base_url: &str, name: &str) -> Result<ScratchPostgres> {
        Ok(ScratchPostgres {
            url: scratch_postgres(base_url, name)?,
        })
    }
}

impl Drop for ScratchPostgres {
    fn drop(&mut self) {
        use sqlx::migrate::MigrateDatabase;
        let Ok(runtime) = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        else {
            return;
        };
        if let Err(e) = runtime.block_on(sqlx::Any::force_drop_database(&self.url)) {
            eprintln!("could not drop the scratch database {}: {e}", self.url);
        }
    }
}

/// The databases a test suite should run against (see [`test_databases`]); iterating over it
/// keeps the scratch PostgreSQL database until the loop ends, then drops it.
pub struct TestDatabases {
    urls: Vec<String>,
    scratch: Vec<ScratchPostgres>,
}

/// [`TestDatabases`]' iterator: the URLs, and the scratch databases to drop with it.
pub struct TestDatabasesIter {
    urls: std::vec::IntoIter<String>,
    _scratch: Vec<ScratchPostgres>,
}

impl Iterator for TestDatabasesIter {
    type Item = String;
    fn next(&mut self) -> Option<String> {
        self.urls.next()
    }
}

impl IntoIterator for TestDatabases {
    type Item = String;
    type IntoIter = TestDatabasesIter;
    fn into_iter(self) -> TestDatabasesIter {
        TestDatabasesIter {
            urls: self.urls.into_iter(),
            _scratch: self.scratch,
        }
    }
}

/// Whether the PostgreSQL tests can run: the base URL from `EVOVIS_TEST_POSTGRES_URL`. Without
/// it, says loudly that `what` did not run, and fails under CI (`CI` set), where it must run.
pub fn postgres_base(what: &str) -> Option<String> {
    match std::env::var("EVOVIS_TEST_POSTGRES_URL") {
        Ok(base) => Some(base),
        Err(_) => {
            eprintln!(
                "NOTE: {what} did NOT run: set EVOVIS_TEST_POSTGRES_URL \
                 (e.g. postgres://postgres@127.0.0.1:5432/test) to run it"
            );
            assert!(
                std::env::var_os("CI").is_none(),
                "under CI the PostgreSQL tests must run: EVOVIS_TEST_POSTGRES_URL is not set"
            );
            None
        }
    }
}

/// The databases a test suite should run against: a SQLite file in `dir`, and a scratch
/// PostgreSQL database when `EVOVIS_TEST_POSTGRES_URL` names a server (dropped when the loop
/// over them ends). Without it the PostgreSQL half says loudly that it did not run, and fails
/// under CI (`CI` set), where it must run.
pub fn test_databases(dir: &std::path::Path, name: &str) -> TestDatabases {
    let mut urls = vec![format!(
        "sqlite://{}",
        dir.join(format!("{name}.db")).display()
    )];
    let mut scratch = Vec::new();
    if let Some(base) = postgres_base(&format!("the PostgreSQL half of `{name}`")) {
        let name = format!("evovis_{name}_{}", std::process::id());
        let db = ScratchPostgres::new(&base, &name).expect("a scratch PostgreSQL database");
        urls.push(db.url.clone());
        scratch.push(db);
    }
    TestDatabases { urls, scratch }
}

impl AsyncDatabase {
    /// Runs one statement unchecked and unfenced (to corrupt a stored job in a test, say);
    /// returns the rows it changed.
    pub async fn execute_unchecked(&self, sql: &str) -> Result<u64> {
        Ok(sqlx::query(sql).execute(&self.pool).await?.rows_affected())
    }
}
