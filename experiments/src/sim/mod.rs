//! The MuJoCo simulator, driven from Rust through MuJoCo's official Python bindings.
//!
//! Only this module (and `bridge.py` beside it) knows Python. The interpreter is embedded with
//! pyo3; the project's venv (made by `./setup`, or named by `EVOVIS_VENV`) is put on `sys.path`,
//! and a missing or broken install is an error that names the set-up command. Rendering is
//! headless: the bridge sets `MUJOCO_GL` to `egl` unless it is already set, and there is no
//! automatic fallback. Set `MUJOCO_GL=osmesa` yourself to render with OSMesa (both are Mesa's
//! software renderers, installed by `./setup`).
//!
//! Beside the bridge: [`scene`] (scene specs in TOML), [`mjcf`] and [`user_mjcf`] (the model
//! they make, or a user's own), [`arm`] (the arm's inverse kinematics and motions),
//! [`grasping`] (the reactive grasp, from what the eyes see and the fingers feel), [`actors`]
//! (the other agent), and [`view_of`] (what an eye sees, as [`crate::perception`] reads it).

pub mod actors;
pub mod arm;
mod camera_images;
pub mod grasping;
pub mod mjcf;
pub mod scene;
pub mod user_mjcf;

use opencv::core::Mat;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBytes, PyDict, PyModule};
use std::collections::BTreeMap;
use std::ffi::CString;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

pub use camera_images::Images;
pub use mjcf::Placement;
pub use scene::{SceneError, SceneSpec, Shape};

use crate::perception::camera::Camera;
use crate::perception::view::{Eye, View};

/// What went wrong in the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("MuJoCo is not available ({problem}). Run ./setup (it installs MuJoCo into the project's .venv), or point EVOVIS_VENV at a venv that has it")]
    Setup {
        problem: String,
        #[source]
        source: Option<PyErr>,
    },
    #[error("MuJoCo")]
    Python(#[source] PyErr),
    /// The bridge answered something the Rust side did not expect.
    #[error("MuJoCo's bridge: {0}")]
    Bridge(String),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
    /// The flag given to [`Simulator::halt_when`] was raised: the physics stopped where it was.
    #[error("the simulation was halted (its job was cancelled or taken over)")]
    Halted,
}

/// Python could not give what the set-up should have installed.
fn setup(source: PyErr) -> SimError {
    SimError::Setup {
        problem: "Python cannot load it".into(),
        source: Some(source),
    }
}

/// A Python exception as our error: a missing module means the set-up is missing.
fn python_error(e: PyErr) -> SimError {
    if e.to_string().contains("No module named") {
        setup(e)
    } else {
        SimError::Python(e)
    }
}

/// The venv whose site-packages hold `mujoco`.
pub fn venv() -> PathBuf {
    std::env::var_os("EVOVIS_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv")))
}

const BRIDGE: &str = include_str!("bridge.py");

/// Imports the bridge module, with the venv on `sys.path` and a headless GL chosen.
fn bridge(py: Python<'_>) -> Result<Bound<'_, PyModule>, SimError> {
    let sys = py.import("sys").map_err(setup)?;
    let version: (u32, u32) = sys
        .getattr("version_info")
        .and_then(|v| Ok((v.get_item(0)?.extract()?, v.get_item(1)?.extract()?)))
        .map_err(setup)?;
    let site = venv().join(format!(
        "lib/python{}.{}/site-packages",
        version.0, version.1
    ));
    if !site.is_dir() {
        return Err(SimError::Setup {
            problem: format!("{} does not exist", site.display()),
            source: None,
        });
    }
    let path = sys.getattr("path").map_err(setup)?;
    let site_text = site.to_string_lossy().into_owned();
    if !path.contains(&site_text).unwrap_or(false) {
        path.call_method1("insert", (0, &site_text))
            .map_err(setup)?;
    }
    // Loaded once per process: threads that ask while it loads wait for it (importing mujoco
    // releases the interpreter lock, so a half-loaded module must never be visible).
    static MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    let module = MODULE.get_or_try_init(py, || {
        Python::attach(|py| {
            let code = CString::new(BRIDGE).expect("no NUL in bridge.py");
            PyModule::from_code(py, &code, c"evovis_bridge.py", c"evovis_bridge")
                .map(Bound::unbind)
                .map_err(python_error)
        })
    })?;
    Ok(module.bind(py).clone())
}

/// A MuJoCo model and its state, with a renderer for its cameras.
pub struct Simulator {
    sim: Py<PyAny>,
    pub width: u32,
    pub height: u32,
    /// What is called as simulated time passes, if anything ([`Simulator::film`]).
    film: Mutex<Option<Film>>,
    /// Raised by someone else to stop the physics ([`Simulator::halt_when`]).
    halt: Mutex<Option<Arc<AtomicBool>>>,
}

/// Called with the simulator every so many timesteps, whatever advanced the physics.
pub type Watcher = Box<dyn FnMut(&Simulator) -> Result<(), SimError> + Send>;

struct Film {
    every: u32,
    /// Timesteps since it was last called.
    since: u32,
    watcher: Watcher,
}

impl Simulator {
    /// Loads an MJCF model. `labelled_bodies` are the bodies label images distinguish, in order
    /// (label k + 1 for body k; child bodies take their parent's label; 0 is everything else).
    ///
    /// With `robot_home` (seven joint angles), robosuite's Franka Panda with its gripper is
    /// composed into the scene at its `arm_mount` frame, starting at those angles; a body named
    /// `robot` then labels the arm too. `assets` are the files the model reads (its meshes and
    /// textures), by the name it gives them: nothing is read from disk.
    pub fn new(
        mjcf: &str,
        assets: &BTreeMap<String, Vec<u8>>,
        width: u32,
        height: u32,
        labelled_bodies: &[String],
        robot_home: Option<[f64; 7]>,
    ) -> Result<Simulator, SimError> {
        // (MUJOCO_GL defaults to egl in the bridge itself: setting the environment from Rust
        // here raced with other threads reading it, and crashed parallel tests.)
        let _one_at_a_time = gl_lock();
        // The interpreter is started here, the first time (inside a Python process, such as
        // the evovis Python package's, it is already running and this does nothing).
        Python::initialize();
        Python::attach(|py| {
            let module = bridge(py)?;
            let files = PyDict::new(py);
            let sim = assets
                .iter()
                .try_for_each(|(name, bytes)| files.set_item(name, PyBytes::new(py, bytes)))
                .and_then(|()| module.getattr("Sim"))
                .and_then(|c| {
                    c.call1((
                        mjcf,
                        width,
                        height,
                        labelled_bodies.to_vec(),
                        robot_home.map(|h| h.to_vec()),
                        files,
                    ))
                })
                .map_err(python_error)?;
            Ok(Simulator {
                sim: sim.unbind(),
                width,
                height,
                film: Mutex::new(None),
                halt: Mutex::new(None),
            })
        })
    }

    /// The scene `spec` as its spec says (its eyes' image size, its labelled bodies, its robot
    /// at home), with the objects placed as `placement` says from `seed`; not yet settled.
    pub fn of_scene(
        spec: &SceneSpec,
        seed: u64,
        placement: Placement,
    ) -> Result<Simulator, SimError> {
        Simulator::new(
            &spec.to_mjcf_placed(seed, placement),
            &spec.mjcf_assets,
            spec.view.width,
            spec.view.height,
            &spec.labelled_bodies(),
            spec.robot_home(),
        )
    }

    fn call<T>(
        &self,
        f: impl for<'py> FnOnce(&Bound<'py, PyAny>) -> PyResult<T>,
    ) -> Result<T, SimError> {
        let _one_at_a_time = gl_lock();
        Python::attach(|py| f(self.sim.bind(py)).map_err(python_error))
    }

    /// Advances the physics by `steps` timesteps (calling the film's watcher on the way, if
    /// one is set: the same physics, in pieces).
    pub fn step(&self, steps: u32) -> Result<(), SimError> {
        // Taken out while it runs: a watcher that steps the physics itself films nothing.
        let taken = self.film.lock().unwrap_or_else(|e| e.into_inner()).take();
        let Some(mut film) = taken else {
            return self.step_physics(steps);
        };
        let mut run = || {
            let mut left = steps;
            while left > 0 {
                let n = left.min(film.every - film.since);
                self.step_physics(n)?;
                left -= n;
                film.since += n;
                if film.since == film.every {
                    film.since = 0;
                    (film.watcher)(self)?;
                }
            }
            Ok(())
        };
        let done = run();
        let mut slot = self.film.lock().unwrap_or_else(|e| e.into_inner());
        if slot.is_none() {
            *slot = Some(film);
        }
        done
    }

    fn step_physics(&self, steps: u32) -> Result<(), SimError> {
        let halted = self.halt.lock().unwrap_or_else(|e| e.into_inner());
        if halted.as_ref().is_some_and(|h| h.load(Ordering::SeqCst)) {
            return Err(SimError::Halted);
        }
        drop(halted);
        self.call(|s| s.call_method1("step", (steps,)).map(|_| ()))
    }

    /// From now on every advance of the physics first looks at `flag`, and fails with
    /// [`SimError::Halted`] once it is raised: a motion of thousands of control ticks ends
    /// within one (20 ms of simulated time) of it.
    pub fn halt_when(&self, flag: Arc<AtomicBool>) {
        *self.halt.lock().unwrap_or_else(|e| e.into_inner()) = Some(flag);
    }

    /// Calls `watcher` every `every` timesteps of simulated time from now on (counted across
    /// calls of [`Simulator::step`], so whatever moves the robot is filmed alike), instead of
    /// any watcher set before. Rendering in it does not touch the physics.
    pub fn film(&self, every: u32, watcher: Watcher) {
        *self.film.lock().unwrap_or_else(|e| e.into_inner()) = Some(Film {
            every: every.max(1),
            since: 0,
            watcher,
        });
    }

    /// Simulated time, seconds.
    pub fn time(&self) -> Result<f64, SimError> {
        self.call(|s| s.call_method0("time")?.extract())
    }

    pub fn set_control(&self, actuator: &str, value: f64) -> Result<(), SimError> {
        self.call(|s| s.call_method1("set_control", (actuator, value)).map(|_| ()))
    }

    /// Position (x, y, z) and orientation (w, x, y, z) of a body.
    pub fn body_pose(&self, body: &str) -> Result<[f64; 7], SimError> {
        let v: Vec<f64> = self.call(|s| s.call_method1("body_pose", (body,))?.extract())?;
        v.try_into()
            .map_err(|_| SimError::Bridge("body_pose gave the wrong length".into()))
    }

    /// A camera's position, its 3×3 orientation (row-major, MuJoCo's axes: x right, y up, looking
    /// along −z) and its vertical field of view in degrees.
    pub fn camera_pose(&self, camera: &str) -> Result<([f64; 3], [f64; 9], f64), SimError> {
        let v: Vec<f64> = self.call(|s| s.call_method1("camera_pose", (camera,))?.extract())?;
        if v.len() != 13 {
            return Err(SimError::Bridge("camera_pose gave the wrong length".into()));
        }
        Ok((
            [v[0], v[1], v[2]],
            v[3..12].try_into().expect("nine"),
            v[12],
        ))
    }

    /// The arm's seven joint angles.
    pub fn arm_joints(&self) -> Result<[f64; 7], SimError> {
        let v: Vec<f64> = self.call(|s| s.call_method0("arm_joints")?.extract())?;
        v.try_into()
            .map_err(|_| SimError::Bridge("the scene has no arm".into()))
    }

    /// Joint position targets of the arm's servos.
    pub fn set_arm_targets(&self, q: &[f64; 7]) -> Result<(), SimError> {
        self.call(|s| s.call_method1("set_arm_targets", (q.to_vec(),)).map(|_| ()))
    }

    /// Finger opening per finger, metres (0 closed, 0.04 open).
    pub fn set_gripper(&self, opening: f64) -> Result<(), SimError> {
        self.call(|s| s.call_method1("set_gripper", (opening,)).map(|_| ()))
    }

    /// The gripper site's position and orientation (row-major 3×3).
    pub fn grip_pose(&self) -> Result<([f64; 3], [f64; 9]), SimError> {
        let v: Vec<f64> = self.call(|s| s.call_method0("grip_pose")?.extract())?;
        if v.len() != 12 {
            return Err(SimError::Bridge("grip_pose gave the wrong length".into()));
        }
        Ok(([v[0], v[1], v[2]], v[3..12].try_into().expect("nine")))
    }

    /// The gripper site's position, orientation (row-major 3×3) and 6×7 Jacobian (row-major,
    /// translation rows first) with the arm at joint angles `q`, from MuJoCo's kinematics on a
    /// scratch state: the simulation itself is untouched.
    pub fn kinematics(&self, q: &[f64; 7]) -> Result<([f64; 3], [f64; 9], Vec<f64>), SimError> {
        let v: Vec<f64> = self.call(|s| s.call_method1("kinematics", (q.to_vec(),))?.extract())?;
        if v.len() != 54 {
            return Err(SimError::Bridge("kinematics gave the wrong length".into()));
        }
        Ok((
            [v[0], v[1], v[2]],
            v[3..12].try_into().expect("nine"),
            v[12..].to_vec(),
        ))
    }

    /// The bodies in contact now, as pairs of body names.
    pub fn contacts(&self) -> Result<Vec<(String, String)>, SimError> {
        self.call(|s| s.call_method0("contacts")?.extract())
    }

    /// (name, position) of every hinge and slide joint: the head's lean, the arm's joints, the
    /// fingers.
    pub fn joint_positions(&self) -> Result<Vec<(String, f64)>, SimError> {
        self.call(|s| s.call_method0("joint_positions")?.extract())
    }

    /// Welds `body` to the hand where it is, if both fingers touch it; whether it did.
    pub fn grasp(&self, body: &str) -> Result<bool, SimError> {
        self.call(|s| s.call_method1("grasp", (body,))?.extract())
    }

    /// Which fingers (left, right) touch `body`.
    pub fn touching(&self, body: &str) -> Result<(bool, bool), SimError> {
        self.call(|s| s.call_method1("touching", (body,))?.extract())
    }

    /// The hand's touch sensors now: the normal force on each fingertip's end and on the palm
    /// between the fingers.
    pub fn touch(&self) -> Result<Touch, SimError> {
        let v: Vec<f64> = self.call(|s| s.call_method0("touch")?.extract())?;
        match v.as_slice() {
            &[left_tip, right_tip, palm] => Ok(Touch {
                left_tip,
                right_tip,
                palm,
            }),
            _ => Err(SimError::Bridge("touch gave the wrong length".into())),
        }
    }

    /// Where the left and right fingers are (their bodies' world positions).
    pub fn finger_positions(&self) -> Result<[[f64; 3]; 2], SimError> {
        let v: Vec<[f64; 3]> = self.call(|s| s.call_method0("finger_positions")?.extract())?;
        v.try_into()
            .map_err(|_| SimError::Bridge("finger_positions gave the wrong length".into()))
    }

    /// Lets go of whatever is welded to the hand.
    pub fn release(&self) -> Result<(), SimError> {
        self.call(|s| s.call_method0("release").map(|_| ()))
    }

    /// Puts the mocap body `body` (the scene's other agent) at `position` (x, y, z, metres);
    /// it pushes what it meets on the next steps.
    pub fn set_mocap(&self, body: &str, position: [f64; 3]) -> Result<(), SimError> {
        self.call(|s| {
            s.call_method1("set_mocap", (body, position.to_vec()))
                .map(|_| ())
        })
    }

    /// Paints the bodies whose names start with `prefix` in `rgba` (a glove on the robot's
    /// hand: `arm/hand`); only what the eyes see changes.
    pub fn recolour(&self, prefix: &str, rgba: [f64; 4]) -> Result<(), SimError> {
        self.call(|s| {
            s.call_method1("recolour", (prefix, rgba.to_vec()))
                .map(|_| ())
        })
    }

    /// MuJoCo's no-slip iterations (raised while an object is lifted).
    pub fn set_noslip(&self, iterations: u32) -> Result<(), SimError> {
        self.call(|s| s.call_method1("set_noslip", (iterations,)).map(|_| ()))
    }

    /// Each arm joint's (low, high) limits, radians.
    pub fn arm_limits(&self) -> Result<[[f64; 2]; 7], SimError> {
        let v: Vec<[f64; 2]> = self.call(|s| s.call_method0("arm_limits")?.extract())?;
        v.try_into()
            .map_err(|_| SimError::Bridge("the scene has no arm".into()))
    }

    /// Where the simulation is now, to come back to with [`Simulator::restore`].
    pub fn snapshot(&self) -> Result<Snapshot, SimError> {
        self.call(|s| s.call_method0("snapshot").map(|o| Snapshot(o.unbind())))
    }

    /// Back to `snapshot` (of this simulator): what follows is what followed it the first time,
    /// bit for bit.
    pub fn restore(&self, snapshot: &Snapshot) -> Result<(), SimError> {
        self.call(|s| {
            s.call_method1("restore", (snapshot.0.bind(s.py()),))
                .map(|_| ())
        })
    }

    /// A digest of the physics state (positions, velocities, activations, time): equal digests
    /// mean equal simulations, without resting on rendered pixels.
    pub fn state_hash(&self) -> Result<String, SimError> {
        self.call(|s| s.call_method0("state_hash")?.extract())
    }
}

impl Drop for Simulator {
    fn drop(&mut self) {
        // Free the renderers' GL objects while Python is still there to do it.
        let _ = self.call(|s| s.call_method0("close").map(|_| ()));
    }
}

/// A simulator's state at one moment ([`Simulator::snapshot`]), held by Python.
pub struct Snapshot(Py<PyAny>);

/// What the hand's touch sensors read, newtons.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Touch {
    pub left_tip: f64,
    pub right_tip: f64,
    pub palm: f64,
}

/// Simulators in one process take turns: MuJoCo's bindings let go of Python's lock while they
/// render, and two renderers' GL work at once is not something to rely on. The lock is taken
/// before Python's, never after, so the two cannot deadlock.
fn gl_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Whether a camera frame is non-trivial: not a single colour (a cheap check that rendering works).
pub fn has_content(image: &Mat) -> bool {
    let mut mean = opencv::core::Scalar::default();
    let mut std = opencv::core::Scalar::default();
    opencv::core::mean_std_dev(image, &mut mean, &mut std, &opencv::core::no_array()).is_ok()
        && std[0] + std[1] + std[2] > 1.0
}

/// `eye` as a calibrated camera where it is now.
pub(crate) fn camera_of(sim: &Simulator, eye: Eye) -> Result<Camera, SimError> {
    let (position, orientation, fovy) = sim.camera_pose(eye.camera())?;
    Ok(Camera::from_mujoco(
        position,
        orientation,
        fovy,
        sim.width,
        sim.height,
    ))
}

/// What `eye` sees in `sim` now, labels included.
pub(crate) fn view_of(sim: &Simulator, eye: Eye) -> Result<View, SimError> {
    Ok(View {
        eye,
        camera: camera_of(sim, eye)?,
        image: sim.rgb(eye.camera())?,
        depth: sim.depth(eye.camera())?,
        labels: sim.labels(eye.camera())?,
    })
}
