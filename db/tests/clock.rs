//! Leases are kept on the database's clock, and on PostgreSQL a claim skips a job that
//! another claim has locked instead of waiting for it.

use db::testing::{job, test_databases};
use db::{AsyncDatabase, Backend};
use sqlx::Connection;
use std::time::Duration;

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn a_lease_runs_from_the_database_clock() {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), "clock") {
        runtime().block_on(async {
            let db = AsyncDatabase::open(&url).await.unwrap();
            let (_, ids) = db.submit("e", "spec", &[job("a", 0)]).await.unwrap();
            let before = db.clock().await.unwrap();
            let lease = db.claim("w", 30.0).await.unwrap().expect("a job");
            let after = db.clock().await.unwrap();
            let expires = db.job(ids[0]).await.unwrap().lease_expires.unwrap();
            assert!(
                before + 30.0 <= expires && expires <= after + 30.0,
                "{url}: the lease expires at {expires}, not 30 s after the claim on the database's clock ({before}..{after})"
            );
            db.heartbeat(&lease).await.unwrap();
            let renewed = db.job(ids[0]).await.unwrap().lease_expires.unwrap();
            assert!(renewed >= expires && renewed <= db.clock().await.unwrap() + 30.0);
        });
    }
}

#[test]
fn on_postgres_a_claim_skips_a_locked_job_instead_of_waiting() {
    let dir = tempfile::tempdir().unwrap();
    let mut ran = false;
    for url in test_databases(dir.path(), "skip_locked") {
        runtime().block_on(async {
            let db = AsyncDatabase::open(&url).await.unwrap();
            if db.backend() != Backend::Postgres {
                return; // SQLite's writers take turns: there are no row locks to skip.
            }
            ran = true;
            let (_, ids) = db
                .submit("e", "spec", &[job("first", 5), job("second", 0)])
                .await
                .unwrap();
            // Another claim holds the most urgent job's row.
            let mut other = sqlx::PgConnection::connect(&url).await.unwrap();
            let mut holding = other.begin().await.unwrap();
            sqlx::query("SELECT id FROM jobs WHERE id = $1 FOR UPDATE")
                .bind(ids[0])
                .execute(&mut *holding)
                .await
                .unwrap();
            let lease = tokio::time::timeout(Duration::from_secs(10), db.claim("w", 30.0))
                .await
                .expect("the claim waited for the locked row instead of skipping it")
                .unwrap()
                .expect("a job");
            assert_eq!(lease.job.id, ids[1], "the locked job was not skipped");
            holding.rollback().await.unwrap();
            let next = db.claim("w", 30.0).await.unwrap().expect("the other job");
            assert_eq!(next.job.id, ids[0]);
        });
    }
    if !ran {
        eprintln!("NOTE: no PostgreSQL database: the SKIP LOCKED half did NOT run");
    }
}

/// The invariant that lets the above hold everywhere: nothing in `db` reads the local clock.
#[test]
fn the_database_crate_never_reads_the_local_clock() {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for entry in std::fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        for clock in ["SystemTime::now", "Instant::now", "Utc::now"] {
            assert!(
                !text.contains(clock),
                "{} reads the local clock ({clock}): leases must use the database's",
                path.display()
            );
        }
    }
}
