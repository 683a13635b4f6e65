//! How the service answers on a big results database: 10,000 jobs in 50 experiments with
//! 1,000,000 metric rows (and their actions, attempts, detectors and events), generated in a
//! SQLite file (or the PostgreSQL database `EVOVIS_BENCH_POSTGRES_URL` names).
//!
//! Prints, per endpoint, the median and worst of 20 sequential requests, and each median as a
//! multiple of the median of a static asset served by the same process (the baseline); then a
//! bounded load test: 32 concurrent clients for 20 s (`EVOVIS_BENCH_SECS` to change) over a
//! mix of pages and API calls, with throughput, p50, p99 and errors.
//!
//! `cargo bench -p service --bench scale`

use std::time::{Duration, Instant};

const EXPERIMENTS: i64 = 50;
const JOBS: i64 = 10_000;
const STEPS: i64 = 10;

/// Fills the database with SQL that generates rows (one statement per table).
async fn generate(db: &db::AsyncDatabase) {
    let job_spec =
        serde_json::json!({"experiment": "bench", "targets": ["mug"], "labels": "oracle"})
            .to_string();
    let statements = [
        format!("WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < {EXPERIMENTS}) \
         INSERT INTO experiments (id, name, spec, created_at) SELECT i, 'bench_' || i, 'name = \"bench\"', 1.7e9 + i FROM n"),
        format!("WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < {JOBS}) \
         INSERT INTO jobs (id, experiment_id, label, scene, strategy, label_source, seed, spec, priority, state, attempts, max_attempts, not_before, epoch, created_at, finished_at) \
         SELECT i, 1 + (i - 1) % {EXPERIMENTS}, 'strategy=s' || (i % 4) || ' seed=' || i, 'sided_block', \
         CASE i % 4 WHEN 0 THEN 'static_only' WHEN 1 THEN 'random' WHEN 2 THEN 'ucb' ELSE 'round_robin' END, \
         'oracle', i, '{job_spec}', 0, CASE WHEN i % 10 = 0 THEN 'queued' ELSE 'succeeded' END, 1, 3, 0, 1, 1.7e9, 1.7e9 + 60 FROM n"),
        "INSERT INTO attempts (id, job_id, epoch, worker, started_at, ended_at, outcome) \
         SELECT id, id, 1, 'bench:1', 1.7e9, 1.7e9 + 60, 'succeeded' FROM jobs"
            .to_string(),
        format!("WITH RECURSIVE s(k) AS (SELECT 0 UNION ALL SELECT k + 1 FROM s WHERE k < {STEPS}) \
         INSERT INTO actions (job_id, step, attempt_id, name, kind, parameters, succeeded, detail, target_moved, frames) \
         SELECT j.id, s.k, j.id, CASE s.k % 3 WHEN 0 THEN 'rotate' WHEN 1 THEN 'push' ELSE 'lean_left' END, 'arm', '{{}}', 1, 'ok', 0.01, 4 \
         FROM jobs j, s WHERE s.k < {STEPS}"),
        // 10,000 jobs × 10 steps × 2 sets × 5 names = 1,000,000 rows.
        format!("WITH RECURSIVE s(k) AS (SELECT 0 UNION ALL SELECT k + 1 FROM s WHERE k < {STEPS} - 1), \
         e(set_name) AS (SELECT 'train' UNION ALL SELECT 'validation'), \
         m(name) AS (SELECT 'mcc' UNION ALL SELECT 'f1' UNION ALL SELECT 'iou' UNION ALL SELECT 'precision' UNION ALL SELECT 'recall') \
         INSERT INTO metrics (job_id, target, eval_set, step, name, value, attempt_id) \
         SELECT j.id, 'mug', e.set_name, s.k, m.name, 0.5 + 0.04 * s.k + 0.001 * (j.id % 7), j.id FROM jobs j, s, e, m"),
        "INSERT INTO detectors (job_id, attempt_id, target, step, genome_hash, genome, rust) \
         SELECT id, id, 'mug', 9, 'h' || id, '{}', '// rust' FROM jobs".to_string(),
        format!("WITH RECURSIVE s(k) AS (SELECT 0 UNION ALL SELECT k + 1 FROM s WHERE k < {STEPS} - 1) \
         INSERT INTO events (job_id, experiment_id, kind, state, step, at) \
         SELECT j.id, j.experiment_id, 'step', 'running', s.k, 1.7e9 + s.k FROM jobs j, s"),
    ];
    for sql in statements {
        db.execute_unchecked(&sql).await.expect("generating rows");
    }
    if db.backend() == db::Backend::Postgres {
        // Rows were inserted with explicit ids: move the identities past them.
        for table in ["experiments", "jobs", "attempts"] {
            db.execute_unchecked(&format!(
                "SELECT setval(pg_get_serial_sequence('{table}', 'id'), (SELECT MAX(id) FROM {table}))"
            ))
            .await
            .unwrap();
        }
    }
    db.execute_unchecked("ANALYZE").await.unwrap();
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

async fn time(client: &reqwest::Client, url: &str, token: &str, body: Option<&str>) -> (f64, u16) {
    let start = Instant::now();
    let request = match body {
        Some(b) => client
            .post(url)
            .header("authorization", format!("Bearer {token}"))
            .header("content-type", "application/json")
            .body(b.to_string()),
        None => client.get(url),
    };
    let response = request.send().await.expect("the server answers");
    let status = response.status().as_u16();
    let _ = response.bytes().await;
    (start.elapsed().as_secs_f64() * 1000.0, status)
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let url = std::env::var("EVOVIS_BENCH_POSTGRES_URL")
        .map(|base| db::testing::scratch_postgres(&base, "evovis_bench_scale").unwrap())
        .unwrap_or_else(|_| {
            // EVOVIS_BENCH_DB keeps the generated SQLite file there, to look into afterwards.
            let file = std::env::var("EVOVIS_BENCH_DB")
                .map(std::path::PathBuf::from)
                .unwrap_or_else(|_| dir.path().join("scale.db"));
            let _ = std::fs::remove_file(&file);
            format!("sqlite://{}", file.display())
        });
    let secs: u64 = std::env::var("EVOVIS_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let token = "bench-token-0123456789abcdef";
        let started = Instant::now();
        let db = db::AsyncDatabase::open(&url).await.unwrap();
        generate(&db).await;
        let rows = db.query("SELECT COUNT(*) FROM metrics").await.unwrap().rows[0][0].clone();
        println!(
            "generated {JOBS} jobs in {EXPERIMENTS} experiments, {rows} metric rows, on {:?} in {:.1} s",
            db.backend(),
            started.elapsed().as_secs_f64()
        );
        let store = orchestrator::store::Store::open("memory://").unwrap();
        let state = service::state(&url, store, service::auth::Auth::with_token(token)).await.unwrap();
        let address = service::spawn(state, "127.0.0.1:0".parse().unwrap(), std::future::pending())
            .await
            .unwrap();
        let base = format!("http://{address}");
        let client = reqwest::Client::builder().pool_max_idle_per_host(64).build().unwrap();
        let middle = JOBS / 2;
        let endpoints: Vec<(&str, String, Option<&str>)> = vec![
            ("baseline: GET /assets/style.css", format!("{base}/assets/style.css"), None),
            ("GET /api/v1/experiments", format!("{base}/api/v1/experiments"), None),
            ("GET /api/v1/experiments/{id}", format!("{base}/api/v1/experiments/25"), None),
            ("GET /api/v1/jobs (first page)", format!("{base}/api/v1/jobs?limit=100"), None),
            ("GET /api/v1/jobs?after= (middle)", format!("{base}/api/v1/jobs?after={middle}&limit=100"), None),
            ("GET /api/v1/jobs?experiment=&state=", format!("{base}/api/v1/jobs?experiment=7&state=queued"), None),
            ("GET /api/v1/jobs/{id}", format!("{base}/api/v1/jobs/{middle}"), None),
            ("GET /api/v1/detectors/{id}", format!("{base}/api/v1/detectors/{middle}"), None),
            ("GET /api/v1/workers", format!("{base}/api/v1/workers"), None),
            ("GET /api/v1/openapi.json", format!("{base}/api/v1/openapi.json"), None),
            ("POST /api/v1/query (count)", format!("{base}/api/v1/query"), Some(r#"{"sql": "SELECT COUNT(*) FROM metrics WHERE job_id = 5000"}"#)),
            ("GET / (experiments page)", format!("{base}/"), None),
            ("GET /experiments/{id} (page)", format!("{base}/experiments/25"), None),
            ("GET /jobs/{id} (page)", format!("{base}/jobs/{middle}"), None),
            ("GET /fragments/jobs/{id}", format!("{base}/fragments/jobs/{middle}"), None),
        ];
        println!("\n{:<40} {:>10} {:>10} {:>12}", "endpoint (20 requests each)", "median ms", "worst ms", "× baseline");
        let mut baseline = None;
        for (name, url, body) in &endpoints {
            let mut times = Vec::new();
            for _ in 0..20 {
                let (ms, status) = time(&client, url, token, *body).await;
                assert!(status < 400, "{name}: status {status}");
                times.push(ms);
            }
            times.sort_by(f64::total_cmp);
            let median = percentile(&times, 0.5);
            let base_ms = *baseline.get_or_insert(median);
            println!(
                "{name:<40} {median:>10.2} {:>10.2} {:>12.1}",
                times.last().unwrap(),
                median / base_ms
            );
        }

        // The load test: 32 clients, each request after the last answer, for `secs` seconds.
        let mix: Vec<String> = vec![
            format!("{base}/api/v1/jobs?after={middle}&limit=100"),
            format!("{base}/api/v1/jobs/1234"),
            format!("{base}/api/v1/experiments"),
            format!("{base}/fragments/jobs/4321"),
            format!("{base}/jobs/777"),
            format!("{base}/api/v1/experiments/11"),
        ];
        let deadline = Instant::now() + Duration::from_secs(secs);
        let mut clients = Vec::new();
        for k in 0..32usize {
            let (client, mix) = (client.clone(), mix.clone());
            clients.push(tokio::spawn(async move {
                let (mut times, mut errors, mut i) = (Vec::new(), 0usize, k);
                while Instant::now() < deadline {
                    let (ms, status) = time(&client, &mix[i % mix.len()], "", None).await;
                    if status >= 400 {
                        errors += 1;
                    }
                    times.push(ms);
                    i += 1;
                }
                (times, errors)
            }));
        }
        let (mut all, mut errors) = (Vec::new(), 0);
        for c in clients {
            let (t, e) = c.await.unwrap();
            all.extend(t);
            errors += e;
        }
        all.sort_by(f64::total_cmp);
        println!(
            "\nload: 32 clients for {secs} s: {} requests, {:.0} requests/s, p50 {:.1} ms, p99 {:.1} ms, worst {:.1} ms, errors {errors}",
            all.len(),
            all.len() as f64 / secs as f64,
            percentile(&all, 0.5),
            percentile(&all, 0.99),
            all.last().copied().unwrap_or(f64::NAN)
        );
    });
}
