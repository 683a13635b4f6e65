//! Opening the database: which backend a location names, the pool and its per-connection
//! settings, migrations, and the write transaction every write runs in.

use crate::{schema, DbError, Result};
use sqlx::any::AnyPoolOptions;
use sqlx::AnyPool;
use std::time::Duration;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// A database URL from what a user typed: a URL as it is, a plain path as a SQLite file.
pub fn url_of(location: &str) -> String {
    if location.contains("://") || location.starts_with("sqlite:") {
        location.to_string()
    } else {
        format!("sqlite://{location}")
    }
}

fn backend_of(url: &str) -> Result<Backend> {
    if url.starts_with("sqlite:") {
        Ok(Backend::Sqlite)
    } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Backend::Postgres)
    } else {
        Err(DbError::Url(url.to_string()))
    }
}

fn with_param(url: &str, param: &str) -> String {
    let sep = if url.contains('?') { '&' } else { '?' };
    format!("{url}{sep}{param}")
}

/// The file a SQLite URL names (without its query).
fn sqlite_path(url: &str) -> &str {
    let path = url
        .trim_start_matches("sqlite://")
        .trim_start_matches("sqlite:");
    path.split('?').next().unwrap_or(path)
}

/// A file that exists and is not a SQLite database is not ours to open: say so, rather than
/// letting every pooled connection fail until the pool times out.
///
/// SQLite itself reads the header, on a connection of its own. Reading it with a file handle of
/// ours was a data-loss bug: closing *any* descriptor of a file drops every POSIX lock the
/// process holds on it, so each open of the database in a process that already had it open
/// (a second `Database`, the CLI's export after its read) silently dropped the locks of that
/// process's live SQLite connections. Another process closing the file then took itself for
/// the last connection, checkpointed and deleted the WAL under them: their next reads came up
/// short (SQLITE_IOERR_SHORT_READ) and a commit made into the deleted WAL was gone, after the
/// command had said it was stored (`export --store`'s missing row). SQLite's own descriptors
/// are closed only once none of its connections to the file holds a lock.
async fn check_sqlite_file(url: &str) -> Result<()> {
    use sqlx::sqlite::SqliteConnectOptions;
    use sqlx::{ConnectOptions, Connection};
    use std::str::FromStr;
    let path = sqlite_path(url);
    if !std::path::Path::new(path).exists() {
        return Ok(()); // not there yet: SQLite creates it (or says why it cannot)
    }
    let connect = |source| DbError::Connect {
        url: url.to_string(),
        source,
    };
    let mut conn = SqliteConnectOptions::from_str(url)
        .map_err(connect)?
        .read_only(true)
        .busy_timeout(Duration::from_secs(60))
        .connect()
        .await
        .map_err(connect)?;
    let read = sqlx::query("SELECT count(*) FROM sqlite_schema")
        .fetch_one(&mut conn)
        .await;
    conn.close().await.map_err(connect)?;
    match read {
        Ok(_) => Ok(()),
        // SQLITE_NOTADB: the header is not SQLite's.
        Err(sqlx::Error::Database(e)) if e.code().as_deref() == Some("26") => {
            Err(DbError::NotADatabase {
                path: path.to_string(),
            })
        }
        Err(source) => Err(connect(source)),
    }
}

/// A connection pool to the results database: the async core every other module extends.
#[derive(Clone)]
pub struct AsyncDatabase {
    pub(crate) pool: AnyPool,
    backend: Backend,
    url: String,
}

impl AsyncDatabase {
    /// Opens (creating a SQLite file if needed) and brings the schema up to date.
    pub async fn open(location: &str) -> Result<AsyncDatabase> {
        let url = url_of(location);
        let backend = backend_of(&url)?;
        let connect_url = match backend {
            Backend::Sqlite => with_param(&url, "mode=rwc"),
            Backend::Postgres => url.clone(),
        };
        let db = Self::connect(&url, &connect_url, backend, false).await?;
        db.migrate().await?;
        Ok(db)
    }

    /// Opens for reading only: SQLite in read-only mode, PostgreSQL with read-only transactions.
    pub async fn open_read_only(location: &str) -> Result<AsyncDatabase> {
        let url = url_of(location);
        let backend = backend_of(&url)?;
        let connect_url = match backend {
            Backend::Sqlite => with_param(&url, "mode=ro"),
            Backend::Postgres => url.clone(),
        };
        Self::connect(&url, &connect_url, backend, true).await
    }

    async fn connect(
        url: &str,
        connect_url: &str,
        backend: Backend,
        read_only: bool,
    ) -> Result<AsyncDatabase> {
        sqlx::any::install_default_drivers();
        if backend == Backend::Sqlite {
            check_sqlite_file(url).await?;
        }
        let pool = AnyPoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(120))
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    use sqlx::Executor;
                    match backend {
                        Backend::Sqlite => {
                            // WAL lets readers work while one writer writes; the busy timeout
                            // makes a second writer wait instead of failing.
                            if !read_only {
                                conn.execute("PRAGMA journal_mode = WAL").await?;
                            }
                            conn.execute("PRAGMA busy_timeout = 60000").await?;
                            conn.execute("PRAGMA foreign_keys = ON").await?;
                            conn.execute("PRAGMA synchronous = NORMAL").await?;
                        }
                        Backend::Postgres => {
                            if read_only {
                                conn.execute(
                                    "SET SESSION CHARACTERISTICS AS TRANSACTION READ ONLY",
                                )
                                .await?;
                            }
                        }
                    }
                    Ok(())
                })
            })
            .connect(connect_url)
            .await
            .map_err(|source| DbError::Connect {
                url: url.to_string(),
                source,
            })?;
        Ok(AsyncDatabase {
            pool,
            backend,
            url: url.to_string(),
        })
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub fn url(&self) -> &str {
        &self.url
    }

    async fn migrate(&self) -> Result<()> {
        // Workers starting together on one SQLite file may race to create the schema (SQLite
        // migrations take no lock); the loser sees "already exists" and tries again, by which
        // time the winner's migration is recorded.
        let mut tries = 0;
        loop {
            let migrator = sqlx::migrate::Migrator::new(schema::Migrations(self.backend))
                .await
                .map_err(|source| DbError::Migrate {
                    url: self.url.clone(),
                    source,
                })?;
            match migrator.run(&self.pool).await {
                Ok(()) => return Ok(()),
                Err(_) if tries < 5 => {
                    tries += 1;
                    tokio::time::sleep(Duration::from_millis(200 * tries)).await;
                }
                Err(source) => {
                    return Err(DbError::Migrate {
                        url: self.url.clone(),
                        source,
                    })
                }
            }
        }
    }

    /// A write transaction: on SQLite it takes the write lock up front (`BEGIN IMMEDIATE`).
    pub(crate) async fn begin_write(&self) -> Result<sqlx::Transaction<'static, sqlx::Any>> {
        let statement = match self.backend {
            Backend::Sqlite => "BEGIN IMMEDIATE",
            Backend::Postgres => "BEGIN",
        };
        Ok(self.pool.begin_with(statement).await?)
    }
}
