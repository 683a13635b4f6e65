//! Frames per second of collection against a bare loop of the Python bindings alone.
//!
//! `cargo bench -p experiments` loads the three-object preset and, at 160×120 and 320×240,
//! times (a) evovis' path — 10 physics steps, then an RGB frame into an OpenCV `Mat` and an exact
//! label image — and (b) a loop written in Python with `mujoco` alone doing the same steps and
//! renders, in the same process. It prints both rates and our overhead.
//!
//! Then, on `sided_block` with its arm at 320×240, it times a capture's rendering (colour,
//! depth and labels of both eyes) one image at a time against `Simulator::images`, which
//! renders the second eye on a renderer of its own beside the first, and prints the ratio.

use experiments::sim::{Placement, SceneSpec, Simulator};
use pyo3::prelude::*;
use std::ffi::CString;
use std::time::Instant;

const FRAMES: usize = 60;

fn main() {
    bare_loop();
    side_by_side();
}

/// Captures per second of both eyes' three images, one at a time and side by side.
fn side_by_side() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/sided_block.toml");
    let mut spec = SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    spec.view.width = 320;
    spec.view.height = 240;
    let sim = Simulator::of_scene(&spec, 1, Placement::Training).unwrap();
    sim.step(300).unwrap();
    let eyes = ["left_eye", "right_eye"];
    let captures = 10;
    let one_at_a_time = || {
        let t = Instant::now();
        for _ in 0..captures {
            for eye in eyes {
                std::hint::black_box((
                    sim.rgb(eye).unwrap(),
                    sim.depth(eye).unwrap(),
                    sim.labels(eye).unwrap(),
                ));
            }
        }
        captures as f64 / t.elapsed().as_secs_f64()
    };
    let together = || {
        let t = Instant::now();
        for _ in 0..captures {
            std::hint::black_box(sim.images(&eyes).unwrap());
        }
        captures as f64 / t.elapsed().as_secs_f64()
    };
    together(); // the helper's renderer is made at the first call
    let (mut alone, mut paired) = (0.0f64, 0.0f64);
    for _ in 0..3 {
        alone = alone.max(one_at_a_time());
        paired = paired.max(together());
    }
    println!(
        "\nsided_block with its arm, 320x240: both eyes' colour, depth and labels, captures/s"
    );
    println!(
        "one image at a time {alone:.2}, side by side {paired:.2}: {:.2}x",
        paired / alone
    );
}

/// Our collection path against a bare loop of the bindings.
fn bare_loop() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/three_objects.toml");
    let mut spec = SceneSpec::from_toml(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    // The bare loop loads plain MJCF, so the comparison uses the scene without the arm.
    spec.robot = None;
    println!("collection of {FRAMES} frames (10 steps + RGB + labels each), three_objects preset");
    println!(
        "{:>9}  {:>12}  {:>14}  {:>9}",
        "size", "evovis fps", "bare loop fps", "overhead"
    );
    for (w, h) in [(160u32, 120u32), (320, 240)] {
        spec.view.width = w;
        spec.view.height = h;
        let mjcf = spec.to_mjcf(0);
        let sim = Simulator::new(
            &mjcf,
            &spec.mjcf_assets,
            w,
            h,
            &spec.labelled_bodies(),
            spec.robot_home(),
        )
        .unwrap();
        let ours = || {
            let t = Instant::now();
            for _ in 0..FRAMES {
                sim.step(10).unwrap();
                std::hint::black_box(sim.rgb("left_eye").unwrap());
                std::hint::black_box(sim.labels("left_eye").unwrap());
            }
            FRAMES as f64 / t.elapsed().as_secs_f64()
        };
        ours(); // warm-up
                // The same work with the bindings alone: step, render RGB, render segmentation.
        let code = format!(
            r#"
import time, mujoco
m = mujoco.MjModel.from_xml_string(MJCF)
d = mujoco.MjData(m)
r = mujoco.Renderer(m, {h}, {w})
def loop():
    t = time.time()
    for _ in range({FRAMES}):
        mujoco.mj_step(m, d, nstep=10)
        r.disable_segmentation_rendering(); r.update_scene(d, "left_eye"); r.render()
        r.enable_segmentation_rendering(); r.update_scene(d, "left_eye"); r.render()
    return {FRAMES} / (time.time() - t)
loop()
FPS = loop()
r.close()
"#
        );
        let bare = || -> f64 {
            Python::initialize();
            Python::attach(|py| {
                let globals = pyo3::types::PyDict::new(py);
                globals.set_item("MJCF", &mjcf).unwrap();
                py.run(&CString::new(code.clone()).unwrap(), Some(&globals), None)
                    .unwrap();
                globals.get_item("FPS").unwrap().unwrap().extract().unwrap()
            })
        };
        // Interleaved rounds, best of each: this machine's speed drifts between runs.
        let (mut our_fps, mut bare_fps) = (0.0f64, 0.0f64);
        for _ in 0..3 {
            our_fps = our_fps.max(ours());
            bare_fps = bare_fps.max(bare());
        }
        println!(
            "{:>9}  {:>12.1}  {:>14.1}  {:>8.1}%",
            format!("{w}x{h}"),
            our_fps,
            bare_fps,
            100.0 * (bare_fps / our_fps - 1.0)
        );
    }
}
