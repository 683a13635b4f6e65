//! Read-only SQL from users (`evovis query`): any SELECT, its result as a table of values.

use crate::{AsyncDatabase, DbError, Result};
use serde::Serialize;
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{Column, ConnectOptions, Connection, Decode, Row, Type, TypeInfo, ValueRef};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// One cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Value {
    Null,
    Integer(i64),
    Real(f64),
    Text(String),
    Bytes(#[serde(skip)] Vec<u8>),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Value::Null => write!(f, ""),
            Value::Integer(v) => write!(f, "{v}"),
            Value::Real(v) => write!(f, "{v:.4}"),
            Value::Text(v) => write!(f, "{v}"),
            Value::Bytes(v) => write!(f, "<{} bytes>", v.len()),
        }
    }
}

/// A query's result.
#[derive(Clone, Debug, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Value>>,
}

impl Table {
    /// The table as CSV: a header line, then a line per row, quoted where a cell needs it;
    /// NULL an empty cell, reals in full (the shortest text that reads back as the same
    /// number, where the table's text rounds them to four places), so that a result analysed
    /// elsewhere is the one the database holds.
    pub fn to_csv(&self) -> std::io::Result<String> {
        let mut out = csv::Writer::from_writer(Vec::new());
        out.write_record(&self.columns)?;
        for row in &self.rows {
            out.write_record(row.iter().map(|v| match v {
                Value::Real(x) => x.to_string(),
                other => other.to_string(),
            }))?;
        }
        let bytes = out.into_inner().map_err(|e| e.into_error())?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }
}

/// Statements that could change something, refused before they reach the database (which is
/// opened read-only as well, so this is for a clearer message, not the protection itself).
fn writes(sql: &str) -> bool {
    let first = sql
        .trim_start()
        .split(|c: char| !c.is_ascii_alphabetic())
        .next()
        .unwrap_or("")
        .to_ascii_uppercase();
    !matches!(first.as_str(), "SELECT" | "WITH" | "EXPLAIN" | "VALUES")
}

impl AsyncDatabase {
    /// Runs one read-only statement.
    pub async fn query(&self, sql: &str) -> Result<Table> {
        Ok(self
            .query_rows(sql, usize::MAX, std::time::Duration::ZERO)
            .await?
            .0)
    }

    /// The rows of read-only SQL, at most `max_rows` (and whether there were more), ended by
    /// the database after `time_limit` (none if zero): on PostgreSQL by `statement_timeout`,
    /// on SQLite by a progress handler on a connection of the query's own, which interrupts
    /// the statement inside SQLite. Dropping a future does not stop a statement that SQLite's
    /// worker thread is running, so only the database's own limit holds.
    pub(crate) async fn query_rows(
        &self,
        sql: &str,
        max_rows: usize,
        time_limit: Duration,
    ) -> Result<(Table, bool)> {
        if writes(sql) {
            return Err(DbError::ReadOnly(sql.trim().chars().take(60).collect()));
        }
        let ended = |e: sqlx::Error| {
            let text = e.to_string();
            let code = match &e {
                sqlx::Error::Database(d) => d.code().map(|c| c.into_owned()),
                _ => None,
            };
            if text.contains("readonly") || text.contains("read-only") {
                DbError::ReadOnly(sql.trim().chars().take(60).collect())
            } else if !time_limit.is_zero()
                // SQLITE_INTERRUPT (only the progress handler below raises it), PostgreSQL's
                // query_canceled.
                && matches!(code.as_deref(), Some("9" | "57014"))
            {
                DbError::TimeLimit(time_limit.as_secs_f64())
            } else {
                DbError::from(e)
            }
        };
        match self.backend() {
            crate::Backend::Postgres => {
                let mut tx = self.pool.begin().await?;
                // Users' SQL never writes, whatever it is: the transaction is read-only.
                sqlx::query("SET TRANSACTION READ ONLY")
                    .execute(&mut *tx)
                    .await?;
                if !time_limit.is_zero() {
                    sqlx::query(&format!(
                        "SET LOCAL statement_timeout = {}",
                        time_limit.as_millis().max(1)
                    ))
                    .execute(&mut *tx)
                    .await?;
                }
                let rows = fetch(sql, &mut *tx, max_rows).await.map_err(ended)?;
                tx.rollback().await?;
                table(rows)
            }
            crate::Backend::Sqlite => {
                let options = SqliteConnectOptions::from_str(self.url())
                    .map_err(|source| DbError::Connect {
                        url: self.url().to_string(),
                        source,
                    })?
                    .read_only(true)
                    .busy_timeout(Duration::from_secs(60));
                let mut conn = options.connect().await.map_err(|source| DbError::Connect {
                    url: self.url().to_string(),
                    source,
                })?;
                // The runtime's timer raises the flag (this crate reads no clock itself); the
                // handler looks at it every few thousand virtual-machine instructions, a few
                // microseconds, so the statement ends within a millisecond of its limit.
                let expired = Arc::new(AtomicBool::new(false));
                let _timer = (!time_limit.is_zero()).then(|| {
                    let expired = Arc::clone(&expired);
                    Timer(tokio::spawn(async move {
                        tokio::time::sleep(time_limit).await;
                        expired.store(true, Ordering::SeqCst);
                    }))
                });
                if !time_limit.is_zero() {
                    let expired = Arc::clone(&expired);
                    conn.lock_handle()
                        .await?
                        .set_progress_handler(4096, move || !expired.load(Ordering::SeqCst));
                }
                let rows = fetch(sql, &mut conn, max_rows).await.map_err(ended);
                // Closing waits for the connection's worker, so no statement outlives the call.
                conn.close().await?;
                table(rows?)
            }
        }
    }
}

/// A timer task, stopped when the query it limits is done.
struct Timer(tokio::task::JoinHandle<()>);

impl Drop for Timer {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// At most `max_rows` rows of `sql`, and whether there were more.
async fn fetch<'c, DB, E>(
    sql: &str,
    executor: E,
    max_rows: usize,
) -> sqlx::Result<(Vec<DB::Row>, bool)>
where
    DB: sqlx::Database,
    E: sqlx::Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: sqlx::IntoArguments<'q, DB>,
{
    use futures_util::TryStreamExt;
    let mut rows = Vec::new();
    let mut stream = sqlx::query::<DB>(sql).fetch(executor);
    while let Some(row) = stream.try_next().await? {
        if rows.len() == max_rows {
            return Ok((rows, true));
        }
        rows.push(row);
    }
    Ok((rows, false))
}

/// Rows as a table of values.
fn table<R: Row>((rows, truncated): (Vec<R>, bool)) -> Result<(Table, bool)>
where
    usize: sqlx::ColumnIndex<R>,
    for<'r> i64: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> bool: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> f64: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> Vec<u8>: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> String: Decode<'r, R::Database> + Type<R::Database>,
{
    let columns = rows
        .first()
        .map(|r| r.columns().iter().map(|c| c.name().to_string()).collect())
        .unwrap_or_default();
    let cell = |row: &R, i: usize| -> Result<Value> {
        let raw = row.try_get_raw(i)?;
        if raw.is_null() {
            return Ok(Value::Null);
        }
        let kind = raw.type_info().name().to_ascii_uppercase();
        Ok(if kind.contains("INT") || kind == "BOOLEAN" {
            match row.try_get::<i64, _>(i) {
                Ok(v) => Value::Integer(v),
                Err(_) => Value::Integer(row.try_get::<bool, _>(i)? as i64),
            }
        } else if kind.contains("REAL") || kind.contains("DOUBLE") || kind.contains("FLOAT") {
            Value::Real(row.try_get(i)?)
        } else if kind.contains("BLOB") || kind.contains("BYTEA") {
            Value::Bytes(row.try_get(i)?)
        } else {
            Value::Text(row.try_get(i)?)
        })
    };
    let rows = rows
        .iter()
        .map(|r| (0..r.len()).map(|i| cell(r, i)).collect::<Result<Vec<_>>>())
        .collect::<Result<Vec<_>>>()?;
    Ok((Table { columns, rows }, truncated))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_keeps_reals_in_full_and_quotes_what_needs_it() {
        let table = Table {
            columns: vec!["label".into(), "mcc".into(), "none".into(), "n".into()],
            rows: vec![vec![
                Value::Text("a, \"b\"".into()),
                Value::Real(0.1 + 0.2),
                Value::Null,
                Value::Integer(7),
            ]],
        };
        assert_eq!(
            table.to_csv().unwrap(),
            "label,mcc,none,n\n\"a, \"\"b\"\"\",0.30000000000000004,,7\n"
        );
        let back: f64 = "0.30000000000000004".parse().unwrap();
        assert_eq!(back, 0.1 + 0.2);
    }
}
