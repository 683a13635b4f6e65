//! What the loop tests share: a small scene, a spec beside it, and a reporter that keeps what a
//! worker says.

use orchestrator::interaction::Reporter;
use orchestrator::worker::WorkerReporter;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// A one-object scene at 80×60, so that a job takes seconds.
pub fn small_scene(dir: &Path) -> PathBuf {
    let text = format!(
        "{}\n[view]\nwidth = 80\nheight = 60\n",
        experiments::sim::scene::preset("one_object").unwrap()
    );
    let path = dir.join("small_scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A spec named `name` on [`small_scene`], with `body` after its name and scene.
pub fn write_spec(dir: &Path, name: &str, body: &str) -> PathBuf {
    small_scene(dir);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("name = \"{name}\"\nscene = \"small_scene.toml\"\n{body}"),
    )
    .unwrap();
    path
}

/// Keeps every line a worker says, for the assertions.
#[derive(Default)]
pub struct Said(Mutex<Vec<String>>);

impl Reporter for Said {
    fn line(&self, text: String) {
        self.0.lock().unwrap().push(text);
    }
}
impl WorkerReporter for Said {}

impl Said {
    pub fn text(&self) -> String {
        self.0.lock().unwrap().join("\n")
    }
}

/// Few generations, so that a job on the small scene takes seconds.
pub const QUICK: &str = "[evolution]\nbaseline_generations = 40\ngenerations_per_action = 15\n";

/// The job's validation views with their masks moved on by one view (the first view's labels
/// on the second, and so on): the same images, scored against the wrong masks.
pub fn permuted(views: Vec<db::FrameRecord>) -> Vec<db::FrameRecord> {
    let labels: Vec<Vec<u8>> = views.iter().map(|f| f.labels_png.clone()).collect();
    let n = labels.len();
    views
        .into_iter()
        .enumerate()
        .map(|(i, f)| db::FrameRecord {
            labels_png: labels[(i + 1) % n].clone(),
            ..f
        })
        .collect()
}
