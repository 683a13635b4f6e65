//! The event log on both backends: a reader that follows it by id while many writers commit
//! at once sees every event, in id order, with none skipped; on PostgreSQL, where writers do
//! not take turns, a writer left open holds readers back until it ends.

use db::testing::test_databases;
use db::{AsyncDatabase, NewJob};

fn job(k: usize) -> NewJob {
    NewJob {
        label: format!("seed={k}"),
        scene: "one_object".into(),
        strategy: "random".into(),
        label_source: "oracle".into(),
        seed: k as u64,
        spec: "{}".into(),
        priority: 0,
        max_attempts: 1,
    }
}

#[test]
fn a_reader_following_by_id_misses_no_event_while_writers_commit_at_once() {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), "events_order") {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(4)
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async {
            let db = AsyncDatabase::open(&url).await.unwrap();
            let writers: Vec<_> = (0..8)
                .map(|w| {
                    let db = db.clone();
                    tokio::spawn(async move {
                        for k in 0..25 {
                            let (_, ids) = db
                                .submit(&format!("w{w}"), "", &[job(k), job(k + 100)])
                                .await
                                .unwrap();
                            db.cancel(ids[0]).await.unwrap();
                        }
                    })
                })
                .collect();
            let mut seen = Vec::new();
            let mut after = 0;
            loop {
                let done = writers.iter().all(|w| w.is_finished());
                let batch = db.events_after(after, 1000).await.unwrap();
                if let Some(last) = batch.last() {
                    after = last.id;
                }
                seen.extend(batch.iter().map(|e| e.id));
                if done && batch.is_empty() {
                    break;
                }
            }
            for w in writers {
                w.await.unwrap();
            }
            let all: Vec<i64> = db
                .events_after(0, 100_000)
                .await
                .unwrap()
                .iter()
                .map(|e| e.id)
                .collect();
            // 8 writers × 25 submits × (2 queued + 1 cancelled).
            assert_eq!(all.len(), 8 * 25 * 3);
            assert_eq!(seen, all, "{url}: the reader skipped events");
        });
    }
}

/// A writer whose transaction stays open after it took an event id holds the readers back:
/// an event committed after it is not read before it (nor is it skipped), and one that rolls
/// back leaves a gap that readers pass once it has ended. Writers do not take turns on
/// PostgreSQL; this is what keeps the log in order without it.
#[test]
fn on_postgres_an_event_committed_after_an_open_writer_waits_for_it() {
    use sqlx::Connection;
    let dir = tempfile::tempdir().unwrap();
    let mut ran = false;
    for url in test_databases(dir.path(), "events_open_writer") {
        if !url.starts_with("postgres") {
            continue; // SQLite's writers take turns: no writer is open beside another.
        }
        ran = true;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async {
            let db = AsyncDatabase::open(&url).await.unwrap();
            let (_, ids) = db.submit("e", "", &[job(1), job(2), job(3)]).await.unwrap();
            let mut from = db.events_after(0, 100).await.unwrap().last().unwrap().id;
            for ends_with_commit in [true, false] {
                // The writer's side of the log, as `log_event` writes it: a transaction id
                // first, then the event.
                let mut other = sqlx::PgConnection::connect(&url).await.unwrap();
                let mut open = other.begin().await.unwrap();
                sqlx::query("SELECT pg_current_xact_id()::text")
                    .execute(&mut *open)
                    .await
                    .unwrap();
                let (slow,): (i64,) = sqlx::query_as(
                    "INSERT INTO events (job_id, experiment_id, kind, state, at) \
                     SELECT id, experiment_id, 'state', state, 0 FROM jobs WHERE id = $1 \
                     RETURNING id",
                )
                .bind(ids[0])
                .fetch_one(&mut *open)
                .await
                .unwrap();
                let job = if ends_with_commit { ids[1] } else { ids[2] };
                db.cancel(job).await.unwrap();
                let after = db.last_event().await.unwrap();
                assert!(
                    after > slow,
                    "the cancel's event ({after}) came after {slow}"
                );
                let reader = {
                    let db = db.clone();
                    tokio::spawn(async move { db.events_after(from, 100).await.unwrap() })
                };
                tokio::time::sleep(std::time::Duration::from_millis(300)).await;
                if ends_with_commit {
                    open.commit().await.unwrap();
                } else {
                    open.rollback().await.unwrap();
                }
                let got: Vec<i64> = reader.await.unwrap().iter().map(|e| e.id).collect();
                let want = if ends_with_commit {
                    vec![slow, after]
                } else {
                    vec![after]
                };
                assert_eq!(
                    got,
                    want,
                    "{url}: with a writer open on event {slow} (then {}), the reader read {got:?}",
                    if ends_with_commit {
                        "committed"
                    } else {
                        "rolled back"
                    }
                );
                from = after;
            }
        });
    }
    if !ran {
        eprintln!("NOTE: no PostgreSQL database: the open-writer test did NOT run");
    }
}
