//! Read-only SQL from users (`evovis query`): any SELECT, its result as a table of values.

use crate::{AsyncDatabase, DbError, Result};
use serde::Serialize;
use sqlx::{Column, Row, TypeInfo, ValueRef};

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

    /// The rows of read-only SQL, at most `max_rows` (and whether there were more); on
    /// PostgreSQL the server ends the statement after `time_limit` (none if zero).
    pub(crate) async fn query_rows(
        &self,
        sql: &str,
        max_rows: usize,
        time_limit: std::time::Duration,
    ) -> Result<(Table, bool)> {
        use futures_util::TryStreamExt;
        if writes(sql) {
            return Err(DbError::ReadOnly(sql.trim().chars().take(60).collect()));
        }
        let read_only = |e: sqlx::Error| {
            let text = e.to_string();
            if text.contains("readonly") || text.contains("read-only") {
                DbError::ReadOnly(sql.trim().chars().take(60).collect())
            } else {
                DbError::from(e)
            }
        };
        let mut tx = self.pool.begin().await?;
        if self.backend() == crate::Backend::Postgres {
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
        }
        let mut rows = Vec::new();
        let mut truncated = false;
        {
            let mut stream = sqlx::query(sql).fetch(&mut *tx);
            while let Some(row) = stream.try_next().await.map_err(read_only)? {
                if rows.len() == max_rows {
                    truncated = true;
                    break;
                }
                rows.push(row);
            }
        }
        tx.rollback().await?;
        let columns = rows
            .first()
            .map(|r| r.columns().iter().map(|c| c.name().to_string()).collect())
            .unwrap_or_default();
        let rows = rows
            .iter()
            .map(|r| (0..r.len()).map(|i| cell(r, i)).collect::<Result<Vec<_>>>())
            .collect::<Result<Vec<_>>>()?;
        Ok((Table { columns, rows }, truncated))
    }
}

fn cell(row: &sqlx::any::AnyRow, i: usize) -> Result<Value> {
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
}
