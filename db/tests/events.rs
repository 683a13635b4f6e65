//! The event log on both backends: a reader that follows it by id while many writers commit
//! at once sees every event, in id order, with none skipped.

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
