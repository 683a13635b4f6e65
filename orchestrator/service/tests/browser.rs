//! The dashboard in a real headless Chromium (Debian's `chromium` and `chromium-driver`, which
//! `./setup` installs), driven over WebDriver by fantoccini: a spec submitted through the form,
//! its job seen going from queued to running to succeeded without a reload while a worker runs
//! it, then the job's and a detector's pages with their charts and pictures. Screenshots go
//! to `$CARGO_TARGET_TMPDIR/dashboard/`.

mod common;

use fantoccini::{Client, Locator};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn chromedriver() -> Option<(PathBuf, PathBuf)> {
    let driver = std::env::var_os("EVOVIS_CHROMEDRIVER")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromedriver"));
    let browser = std::env::var_os("EVOVIS_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    (driver.is_file() && browser.is_file()).then_some((driver, browser))
}

struct Driver(Child);
impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn wait_for<T>(what: &str, secs: u64, mut probe: impl AsyncFnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = probe().await {
            return v;
        }
        assert!(
            start.elapsed() < Duration::from_secs(secs),
            "waited {secs} s for {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn js(c: &Client, script: &str) -> serde_json::Value {
    c.execute(script, vec![]).await.unwrap()
}

async fn shot(c: &Client, dir: &Path, name: &str) {
    let png = c.screenshot().await.unwrap();
    std::fs::write(dir.join(name), png).unwrap();
}

#[test]
fn a_spec_submitted_in_the_browser_is_seen_running_and_finishing_live() {
    let Some((driver_path, browser)) = chromedriver() else {
        eprintln!(
            "NOTE: the browser test did NOT run: no /usr/bin/chromedriver and /usr/bin/chromium \
             (./setup installs Debian's chromium and chromium-driver)"
        );
        assert!(
            std::env::var_os("CI").is_none(),
            "under CI the browser test must run: install chromium and chromium-driver (./setup)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let shots = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard");
    std::fs::create_dir_all(&shots).unwrap();
    let db_url = format!("sqlite://{}", dir.path().join("browser.db").display());
    db::Database::open(&db_url).unwrap();
    let server = common::serve(&db_url, &dir.path().join("store"));
    let scene_file = dir.path().join("small_scene.toml");
    std::fs::write(&scene_file, common::small_scene()).unwrap();

    let port = free_port();
    let _driver = Driver(
        Command::new(&driver_path)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts"),
    );
    // Two TLS back-ends are linked (reqwest's and fantoccini's); WebDriver here is plain HTTP,
    // but rustls wants one chosen.
    let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            json!({
                "binary": browser,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,1100"]
            }),
        );
        let c = wait_for("chromedriver", 30, async || {
            fantoccini::ClientBuilder::rustls()
                .ok()?
                .capabilities(caps.clone())
                .connect(&format!("http://127.0.0.1:{port}"))
                .await
                .ok()
        })
        .await;
        let base = server.base.clone();

        // Log in with a one-time link, as `evovis serve` prints; the URL the browser is left
        // on carries nothing.
        c.goto(&format!("{base}/login?code={}", server.auth.login_code())).await.unwrap();
        let landed = c.current_url().await.unwrap();
        assert_eq!((landed.path(), landed.query()), ("/", None));

        // The submit form: check first (errors inline), then queue.
        c.goto(&format!("{base}/submit")).await.unwrap();
        let bad = common::spec("from_the_browser", "budget = 5000");
        c.execute("document.getElementById('spec').value = arguments[0]", vec![json!(bad)])
            .await
            .unwrap();
        c.find(Locator::Css("input[name=files]"))
            .await
            .unwrap()
            .send_keys(&scene_file.display().to_string())
            .await
            .unwrap();
        c.find(Locator::Id("check")).await.unwrap().click().await.unwrap();
        let error = wait_for("the inline error", 20, async || {
            let t = c.find(Locator::Id("check-result")).await.ok()?.text().await.ok()?;
            t.contains("budget").then_some(t)
        })
        .await;
        assert!(error.contains("`budget`"), "{error}");
        shot(&c, &shots, "submit_error.png").await;
        let good = common::spec("from_the_browser", "budget = 2");
        c.execute("document.getElementById('spec').value = arguments[0]", vec![json!(good)])
            .await
            .unwrap();
        c.find(Locator::Id("check")).await.unwrap().click().await.unwrap();
        wait_for("the check to pass", 20, async || {
            let t = c.find(Locator::Id("check-result")).await.ok()?.text().await.ok()?;
            t.contains("would queue 1 job").then_some(())
        })
        .await;
        shot(&c, &shots, "submit.png").await;
        c.find(Locator::Id("queue")).await.unwrap().click().await.unwrap();
        let experiment_url = wait_for("the experiment page", 20, async || {
            let u = c.current_url().await.ok()?;
            u.path().starts_with("/experiments/").then_some(u)
        })
        .await;
        let badge = "tr[data-job] [data-state]";
        let state = c.find(Locator::Css(badge)).await.unwrap().text().await.unwrap();
        assert_eq!(state, "queued");
        wait_for("the live stream", 20, async || {
            let t = c.find(Locator::Id("live")).await.ok()?.text().await.ok()?;
            t.contains("live").then_some(())
        })
        .await;

        // A worker runs it; the row changes without a reload (the marker survives).
        js(&c, "window.__same_page = 42; return 0").await;
        let work = common::worker(&db_url, &dir.path().join("store"));
        let mut seen = vec![state];
        wait_for("the job to succeed", 240, async || {
            let s = c.find(Locator::Css(badge)).await.ok()?.text().await.ok()?;
            if seen.last() != Some(&s) {
                if s == "running" {
                    // Only once: the page as a person watching it sees it.
                    let png = c.screenshot().await.ok()?;
                    std::fs::write(shots.join("experiment_running.png"), png).ok()?;
                }
                seen.push(s.clone());
            }
            (s == "succeeded" || s == "failed").then_some(())
        })
        .await;
        assert_eq!(work.join().unwrap().succeeded, 1);
        assert_eq!(seen, ["queued", "running", "succeeded"]);
        // The counts above the table follow too.
        wait_for("the counts to follow", 20, async || {
            let t = c.find(Locator::Css("p.counts .state-succeeded")).await.ok()?.text().await.ok()?;
            (t == "1 succeeded").then_some(())
        })
        .await;
        assert_eq!(js(&c, "return window.__same_page").await, json!(42), "the page reloaded");

        // The experiment page, reloaded: the gain table and the validation chart.
        c.goto(experiment_url.as_str()).await.unwrap();
        wait_for("the validation chart", 20, async || {
            c.find(Locator::Css("#curves .uplot canvas")).await.ok().map(|_| ())
        })
        .await;
        shot(&c, &shots, "experiment.png").await;

        // The job page: steps, both eyes' frames with their labels, the chart.
        c.find(Locator::Css("tr[data-job] a")).await.unwrap().click().await.unwrap();
        wait_for("the job chart", 20, async || {
            c.find(Locator::Css("#job-chart .uplot canvas")).await.ok().map(|_| ())
        })
        .await;
        let loaded = wait_for("the frames", 30, async || {
            let n = js(&c, "return [...document.images].filter(i => i.complete && i.naturalWidth > 0).length").await;
            n.as_u64().filter(|&n| n >= 8)
        })
        .await;
        assert!(loaded >= 8, "{loaded} pictures");
        let steps = c.find_all(Locator::Css("table.steps > tbody > tr:not(.frames)")).await.unwrap();
        assert_eq!(steps.len(), 3, "the baseline and two actions");
        shot(&c, &shots, "job.png").await;

        // A detector: its program, graph and contact sheet.
        c.find(Locator::Css("a[href^='/detectors/']")).await.unwrap().click().await.unwrap();
        let lines = c.find_all(Locator::Css("#program li")).await.unwrap();
        assert!(!lines.is_empty());
        assert!(lines.last().unwrap().text().await.unwrap().starts_with("mask ="));
        wait_for("the contact sheet", 30, async || {
            let ok = js(&c, "const i = document.getElementById('sheet'); return i.complete && i.naturalWidth > 0").await;
            (ok == json!(true)).then_some(())
        })
        .await;
        shot(&c, &shots, "detector.png").await;

        // The lists: experiments, the query page with a result, workers.
        c.goto(&format!("{base}/")).await.unwrap();
        let row = c.find(Locator::Css("tr[data-experiment] .state-succeeded")).await.unwrap();
        assert_eq!(row.text().await.unwrap(), "1");
        shot(&c, &shots, "experiments.png").await;
        c.goto(&format!("{base}/query")).await.unwrap();
        c.find(Locator::Css("#query-form button[value=table]")).await.unwrap().click().await.unwrap();
        wait_for("the query's answer", 20, async || {
            let cells = c.find_all(Locator::Css("table.list td")).await.ok()?;
            (cells.len() >= 3).then_some(())
        })
        .await;
        shot(&c, &shots, "query.png").await;
        c.goto(&format!("{base}/workers")).await.unwrap();
        shot(&c, &shots, "workers.png").await;
        c.close().await.unwrap();
    });
    println!("screenshots in {}", shots.display());
}
