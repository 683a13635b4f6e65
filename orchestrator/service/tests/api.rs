//! The API in process, on SQLite and PostgreSQL: submitting (and a bad spec queueing nothing),
//! refusing writes without the token, pagination, cancelling, read-only queries with limits,
//! the event stream delivering a step a worker finished, resumable by event id, and the query
//! page's CSV download.

mod common;

use common::{bearer, client, serve, spec, worker};
use db::testing::test_databases;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};

fn files() -> Value {
    json!({ "small_scene.toml": common::small_scene() })
}

fn jobs_of(c: &reqwest::blocking::Client, base: &str, query: &str) -> Value {
    c.get(format!("{base}/api/v1/jobs?{query}"))
        .send()
        .unwrap()
        .json()
        .unwrap()
}

#[test]
fn the_api_checks_submits_pages_cancels_and_refuses_what_it_must() {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), "service_api") {
        let server = serve(&url, &dir.path().join("store"));
        let (c, base) = (client(), server.base.clone());
        let post = |path: &str, body: Value| {
            c.post(format!("{base}{path}"))
                .header("authorization", bearer())
                .json(&body)
        };

        // Without the token nothing is queued.
        let body = json!({ "spec": spec("sweep", "budget = 1\n[sweep]\nseed = [1, 2, 3]"), "files": files() });
        let r = c
            .post(format!("{base}/api/v1/experiments"))
            .json(&body)
            .send()
            .unwrap();
        assert_eq!(r.status(), 401);
        assert_eq!(jobs_of(&c, &base, "")["jobs"].as_array().unwrap().len(), 0);

        // A bad spec: 400 naming the field, nothing queued.
        let bad = json!({ "spec": spec("bad", "budget = 5000"), "files": files() });
        let r = post("/api/v1/experiments", bad).send().unwrap();
        assert_eq!(r.status(), 400);
        let error = r.json::<Value>().unwrap()["error"]
            .as_str()
            .unwrap()
            .to_string();
        assert!(error.contains("`budget`"), "{error}");
        // A path on the server is refused, and no error shows a server file's content.
        let sneaky = json!({ "spec": "name = \"x\"\nscene = \"/etc/passwd\"\n" });
        let r = post("/api/v1/experiments", sneaky).send().unwrap();
        assert_eq!(r.status(), 400);
        let error = r.text().unwrap();
        assert!(error.contains("names no file on the server"), "{error}");
        assert!(!error.contains("root:"), "{error}");
        assert_eq!(jobs_of(&c, &base, "")["jobs"].as_array().unwrap().len(), 0);

        // A good one, as JSON with its scene sent along: 201 with the ids.
        let r = post("/api/v1/experiments", body).send().unwrap();
        assert_eq!(r.status(), 201);
        let made: Value = r.json().unwrap();
        let experiment = made["experiment"].as_i64().unwrap();
        let ids: Vec<i64> = made["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap())
            .collect();
        assert_eq!(ids.len(), 3);
        // The same spec as a JSON object rather than TOML text.
        let object = json!({ "spec": { "name": "object", "scene": "small_scene.toml", "budget": 1 }, "files": files() });
        assert_eq!(
            post("/api/v1/experiments", object).send().unwrap().status(),
            201
        );

        // Pages by id.
        let first = jobs_of(&c, &base, &format!("experiment={experiment}&limit=2"));
        let page: Vec<i64> = first["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["id"].as_i64().unwrap())
            .collect();
        assert_eq!(page, ids[..2]);
        let after = first["next_after"].as_i64().unwrap();
        let second = jobs_of(
            &c,
            &base,
            &format!("experiment={experiment}&limit=2&after={after}"),
        );
        assert_eq!(second["jobs"][0]["id"].as_i64().unwrap(), ids[2]);
        assert!(second["next_after"].is_null());
        let r = c
            .get(format!("{base}/api/v1/jobs?state=bogus"))
            .send()
            .unwrap();
        assert_eq!(r.status(), 400);
        assert_eq!(
            c.get(format!("{base}/api/v1/jobs?limit=100000"))
                .send()
                .unwrap()
                .status(),
            400
        );
        assert_eq!(
            c.get(format!("{base}/api/v1/jobs/999999"))
                .send()
                .unwrap()
                .status(),
            404
        );

        // Cancelling: without the token, refused; with it, once.
        let cancel = format!("{base}/api/v1/jobs/{}/cancel", ids[0]);
        assert_eq!(c.post(&cancel).send().unwrap().status(), 401);
        let r: Value = c
            .post(&cancel)
            .header("authorization", bearer())
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert_eq!(
            (r["cancelled"].as_bool(), r["was"].as_str()),
            (Some(true), Some("queued"))
        );
        let r: Value = c
            .post(&cancel)
            .header("authorization", bearer())
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert_eq!(r["cancelled"].as_bool(), Some(false));
        let cancelled = jobs_of(&c, &base, "state=cancelled");
        assert_eq!(cancelled["jobs"].as_array().unwrap().len(), 1);

        // The experiment's page data.
        let detail: Value = c
            .get(format!("{base}/api/v1/experiments/{experiment}"))
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert_eq!(detail["experiment"]["queued"].as_i64(), Some(2));
        assert_eq!(detail["experiment"]["cancelled"].as_i64(), Some(1));
        assert!(detail["spec"].as_str().unwrap().contains("[sweep]"));

        // Users' SQL: read-only, whatever its first word, and limited.
        assert_eq!(
            post("/api/v1/query", json!({"sql": "SELECT 1"}))
                .send()
                .unwrap()
                .status(),
            200
        );
        let r = c
            .post(format!("{base}/api/v1/query"))
            .json(&json!({"sql": "SELECT 1"}))
            .send()
            .unwrap();
        assert_eq!(r.status(), 401);
        for write in ["DELETE FROM jobs", "WITH x AS (SELECT 1) DELETE FROM jobs"] {
            let r = post("/api/v1/query", json!({ "sql": write }))
                .send()
                .unwrap();
            assert_eq!(r.status(), 400, "{write}");
        }
        let r: Value = post(
            "/api/v1/query",
            json!({"sql": "SELECT id, state FROM jobs ORDER BY id"}),
        )
        .send()
        .unwrap()
        .json()
        .unwrap();
        assert_eq!(
            r["rows"].as_array().unwrap().len(),
            4,
            "nothing was deleted: {r}"
        );
        let many = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < 20000) SELECT i FROM n";
        let r: Value = post("/api/v1/query", json!({ "sql": many }))
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert_eq!(
            r["rows"].as_array().unwrap().len(),
            service::QUERY_ROW_LIMIT
        );
        assert_eq!(r["truncated"].as_bool(), Some(true));
        // A query that never ends by itself is ended by the database at the time limit (408),
        // and the next query is answered.
        let runaway = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT count(*) FROM c";
        let r = post("/api/v1/query", json!({ "sql": runaway }))
            .send()
            .unwrap();
        assert_eq!(r.status(), 408);
        let said = r.text().unwrap();
        assert!(said.contains("the database ended it"), "{said}");
        let r = post(
            "/api/v1/query",
            json!({"sql": "SELECT count(*) AS n FROM jobs"}),
        )
        .send()
        .unwrap();
        assert_eq!(r.status(), 200);
        let r = post(
            "/api/v1/query",
            json!({"sql": "SELECT nothing FROM nowhere"}),
        )
        .send()
        .unwrap();
        assert_eq!(r.status(), 400);
        assert!(
            !r.text().unwrap().contains(&url),
            "an error leaked the database URL"
        );

        // A body past the limit is refused before it is read whole.
        // (The headers alone announce it: the server answers without waiting for the body.)
        let mut raw = std::net::TcpStream::connect(base.trim_start_matches("http://")).unwrap();
        use std::io::{Read, Write};
        write!(
            raw,
            "POST /api/v1/specs/check HTTP/1.1\r\nHost: x\r\nContent-Type: application/toml\r\nContent-Length: {}\r\n\r\n",
            service::BODY_LIMIT + 1
        )
        .unwrap();
        let mut answer = [0u8; 12];
        raw.read_exact(&mut answer).unwrap();
        assert_eq!(&answer, b"HTTP/1.1 413");

        // The OpenAPI document describes the API.
        let doc: Value = c
            .get(format!("{base}/api/v1/openapi.json"))
            .send()
            .unwrap()
            .json()
            .unwrap();
        for path in [
            "/api/v1/experiments",
            "/api/v1/jobs/{id}",
            "/api/v1/events",
            "/api/v1/query",
        ] {
            assert!(
                doc["paths"][path].is_object(),
                "no {path} in the OpenAPI document"
            );
        }
        assert!(doc["components"]["securitySchemes"]["bearer"].is_object());
    }
}

/// The next SSE message of a stream: (id, event, data).
fn next_event(lines: &mut impl BufRead) -> Option<(i64, String, Value)> {
    let (mut id, mut event, mut data) = (None, String::new(), String::new());
    loop {
        let mut line = String::new();
        if lines.read_line(&mut line).ok()? == 0 {
            return None;
        }
        let line = line.trim_end();
        if line.is_empty() {
            if let Some(id) = id {
                return Some((id, event, serde_json::from_str(&data).ok()?));
            }
            continue;
        }
        if let Some(v) = line.strip_prefix("id:") {
            id = v.trim().parse().ok();
        } else if let Some(v) = line.strip_prefix("event:") {
            event = v.trim().to_string();
        } else if let Some(v) = line.strip_prefix("data:") {
            data.push_str(v.trim());
        }
    }
}

#[test]
fn the_event_stream_delivers_a_step_a_worker_finished_and_resumes_by_id() {
    let dir = tempfile::tempdir().unwrap();
    for url in test_databases(dir.path(), "service_events") {
        let server = serve(&url, &dir.path().join("store"));
        let (c, base) = (client(), server.base.clone());
        let stream = c.get(format!("{base}/api/v1/events")).send().unwrap();
        assert_eq!(stream.status(), 200);
        let mut lines = BufReader::new(stream);
        let body = json!({ "spec": spec("events", "budget = 1"), "files": files() });
        let made: Value = c
            .post(format!("{base}/api/v1/experiments"))
            .header("authorization", bearer())
            .json(&body)
            .send()
            .unwrap()
            .json()
            .unwrap();
        let job = made["jobs"][0].as_i64().unwrap();
        let work = worker(&url, &dir.path().join("store"));
        let mut seen = Vec::new();
        while let Some((id, event, data)) = next_event(&mut lines) {
            assert_eq!(data["job_id"].as_i64(), Some(job));
            seen.push((
                id,
                event.clone(),
                data["state"].as_str().unwrap().to_string(),
                data["step"].as_i64(),
            ));
            if event == "state" && data["state"] == "succeeded" {
                break;
            }
        }
        let summary = work.join().unwrap();
        assert_eq!(summary.succeeded, 1);
        let states: Vec<&str> = seen
            .iter()
            .filter(|e| e.1 == "state")
            .map(|e| e.2.as_str())
            .collect();
        assert_eq!(states, ["queued", "running", "succeeded"], "{seen:?}");
        let steps: Vec<i64> = seen
            .iter()
            .filter(|e| e.1 == "step")
            .filter_map(|e| e.3)
            .collect();
        assert_eq!(steps, [0, 1], "{seen:?}");
        assert!(
            seen.windows(2).all(|w| w[0].0 < w[1].0),
            "ids rise: {seen:?}"
        );

        // A client that reconnects after the first event gets everything after it, once.
        let resumed = c
            .get(format!("{base}/api/v1/events"))
            .header("last-event-id", seen[0].0.to_string())
            .send()
            .unwrap();
        let mut lines = BufReader::new(resumed);
        let again: Vec<i64> = (1..seen.len())
            .map(|_| next_event(&mut lines).unwrap().0)
            .collect();
        assert_eq!(again, seen[1..].iter().map(|e| e.0).collect::<Vec<_>>());

        // What the job page shows: frames, labels, a detector, its export and the recording.
        let detail: Value = c
            .get(format!("{base}/api/v1/jobs/{job}"))
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert!(detail["note"].is_null(), "{}", detail["note"]);
        assert_eq!(detail["steps"].as_array().unwrap().len(), 2);
        assert_eq!(detail["attempts"][0]["outcome"].as_str(), Some("succeeded"));
        let frame = detail["frames"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["step"] == 1)
            .unwrap();
        let name = frame["name"].as_str().unwrap();
        for path in [
            format!("/api/v1/jobs/{job}/frames/1/{name}.png"),
            format!("/api/v1/jobs/{job}/labels/1/{name}.png"),
            format!("/api/v1/jobs/{job}/validation.png"),
        ] {
            let r = c.get(format!("{base}{path}")).send().unwrap();
            assert_eq!(r.status(), 200, "{path}");
            assert_eq!(&r.bytes().unwrap()[..4], b"\x89PNG", "{path}");
        }
        let detector = detail["detectors"].as_array().unwrap().last().unwrap()["id"]
            .as_i64()
            .unwrap();
        let file: Value = c
            .get(format!("{base}/api/v1/detectors/{detector}"))
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert!(file["genome"].is_object());
        let rust = c
            .get(format!("{base}/api/v1/detectors/{detector}/export.rs"))
            .send()
            .unwrap()
            .text()
            .unwrap();
        assert!(
            rust.contains("pub fn detect"),
            "{}",
            &rust[..rust.len().min(200)]
        );
        let sheet = c
            .get(format!("{base}/api/v1/detectors/{detector}/sheet.png"))
            .send()
            .unwrap();
        assert_eq!(sheet.status(), 200);
        let recording = format!("{base}/api/v1/jobs/{job}/recordings/1.mcap");
        let r = c
            .get(&recording)
            .header("range", "bytes=0-7")
            .header("origin", "https://app.foxglove.dev")
            .send()
            .unwrap();
        assert_eq!(r.status(), 206);
        assert_eq!(r.headers()["access-control-allow-origin"], "*");
        assert!(r.headers()["content-range"]
            .to_str()
            .unwrap()
            .starts_with("bytes 0-7/"));
        assert_eq!(&r.bytes().unwrap()[..], b"\x89MCAP0\r\n");
        // A finished experiment's gains.
        let e: Value = c
            .get(format!("{base}/api/v1/experiments/{}", made["experiment"]))
            .send()
            .unwrap()
            .json()
            .unwrap();
        assert_eq!(e["actions"].as_array().unwrap().len(), 1, "{e}");
        assert_eq!(e["curves"][0]["strategy"].as_str(), Some("round_robin"));
    }
}

#[test]
fn a_private_server_reads_only_for_callers_and_a_login_link_works_once() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("private.db").display());
    let auth = service::auth::Auth::with_token(common::TOKEN).private(true);
    let server = common::serve_with(&url, &dir.path().join("store"), auth);
    let base = server.base.clone();
    let c = reqwest::blocking::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap();
    let get = |path: &str| c.get(format!("{base}{path}")).send().unwrap();

    // Without the token or a session: the API says 401, a page sends the browser to log in,
    // and only the login page and the assets are open.
    for path in [
        "/api/v1/jobs",
        "/api/v1/experiments",
        "/api/v1/events",
        "/fragments/jobs/1",
    ] {
        assert_eq!(get(path).status(), 401, "{path}");
    }
    for path in ["/", "/jobs/1", "/query"] {
        let r = get(path);
        assert_eq!(r.status(), 303, "{path}");
        assert_eq!(r.headers()["location"], "/login", "{path}");
    }
    assert_eq!(get("/login").status(), 200);
    assert_eq!(get("/assets/style.css").status(), 200);
    let r = c
        .get(format!("{base}/api/v1/jobs"))
        .header("authorization", common::bearer())
        .send()
        .unwrap();
    assert_eq!(r.status(), 200);

    // A token in a link is refused and starts no session.
    let r = get(&format!("/login?token={}", common::TOKEN));
    assert_eq!(r.status(), 400);
    assert!(r.headers().get("set-cookie").is_none());

    // A one-time link starts a session once; the cookie is not the token.
    let code = server.auth.login_code();
    let r = get(&format!("/login?code={code}"));
    assert_eq!(r.status(), 303);
    assert_eq!(r.headers()["location"], "/");
    let cookie = r.headers()["set-cookie"].to_str().unwrap().to_string();
    let cookie = cookie.split(';').next().unwrap().to_string();
    assert!(!cookie.contains(common::TOKEN), "{cookie}");
    let with_cookie = |path: &str| {
        c.get(format!("{base}{path}"))
            .header("cookie", &cookie)
            .send()
            .unwrap()
    };
    assert_eq!(with_cookie("/").status(), 200);
    assert_eq!(with_cookie("/api/v1/jobs").status(), 200);
    let again = get(&format!("/login?code={code}"));
    assert_eq!(again.status(), 401);
    assert!(again.headers().get("set-cookie").is_none());
    assert!(again.text().unwrap().contains("used already"));

    // The form takes the token in its body.
    let r = c
        .post(format!("{base}/login"))
        .form(&[("token", common::TOKEN)])
        .send()
        .unwrap();
    assert_eq!(r.status(), 303);
    assert!(r.headers().get("set-cookie").is_some());
    let r = c
        .post(format!("{base}/login"))
        .form(&[("token", "not-the-token-at-all")])
        .send()
        .unwrap();
    assert_eq!(r.status(), 401);
}

#[test]
fn the_query_page_downloads_its_answer_as_csv() {
    // The query page's "download CSV" button posts the form with `format=csv`, from a browser's
    // session with the page's CSRF token: the answer comes back as a CSV attachment, quoted
    // where a value needs it, and a query that fails says why instead of a file.
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("csv.db").display());
    let server = serve(&url, &dir.path().join("store"));
    let base = server.base.clone();
    let c = reqwest::blocking::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap();
    let r = c
        .get(format!("{base}/login?code={}", server.auth.login_code()))
        .send()
        .unwrap();
    assert_eq!(r.status(), 303);
    let cookie = r.headers()["set-cookie"].to_str().unwrap();
    let cookie = cookie.split(';').next().unwrap().to_string();
    let csrf = server.auth.csrf().to_string();
    let form = |sql: &str, format: &str, csrf: &str| {
        c.post(format!("{base}/query"))
            .header("cookie", &cookie)
            .form(&[("sql", sql), ("csrf", csrf), ("format", format)])
            .send()
            .unwrap()
    };

    let sql = "SELECT 1 AS n, 'a, \"b\"' AS text, 0.123456 AS x UNION ALL SELECT 2, 'plain', NULL";
    let r = form(sql, "csv", &csrf);
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "text/csv; charset=utf-8");
    assert_eq!(
        r.headers()["content-disposition"],
        "attachment; filename=\"query.csv\""
    );
    let body = r.text().unwrap();
    let mut lines = body.lines();
    assert_eq!(lines.next(), Some("n,text,x"), "{body}");
    assert_eq!(lines.next(), Some("1,\"a, \"\"b\"\"\",0.123456"), "{body}");
    // A NULL is an empty field; reals keep their full precision (the table shows four places).
    assert_eq!(lines.next(), Some("2,plain,"), "{body}");
    assert_eq!(lines.next(), None, "{body}");

    // The same form as a table shows the answer on the page.
    let r = form(sql, "table", &csrf);
    assert_eq!(r.status(), 200);
    assert!(r.text().unwrap().contains("plain"));

    // A query that fails is an error that names the problem, not a file.
    let r = form("SELECT * FROM no_such_table", "csv", &csrf);
    assert_eq!(r.status(), 400);
    assert!(r.headers().get("content-disposition").is_none());
    assert!(r.text().unwrap().contains("no_such_table"));

    // Without the page's CSRF token the session may not run it.
    let r = form(sql, "csv", "not-the-csrf-token");
    assert_eq!(r.status(), 403);
}
