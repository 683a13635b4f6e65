//! Scenes: a TOML spec (table, lights, objects, the robot's head with two eyes) turned into
//! MuJoCo's MJCF.
//!
//! Every field is checked when the spec is read: an unknown field, an object without a size, or a
//! target that is not among the objects is an error that names it. Objects get a free joint, so
//! they move only through contact and physics; the seed only jitters where they start.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// A scene as written in a spec file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    pub name: String,
    /// The object the detectors learn (one of `object`).
    pub target: String,
    #[serde(default)]
    pub view: ViewSpec,
    #[serde(default)]
    pub table: TableSpec,
    #[serde(default = "default_lights")]
    pub light: Vec<LightSpec>,
    pub object: Vec<ObjectSpec>,
    /// The arm, if the scene has one.
    pub robot: Option<RobotSpec>,
    /// A model of your own (an MJCF file, relative to the spec) instead of the generated one.
    /// It must hold a body `object:NAME` with a free joint for each `[[object]]` (whose `size`
    /// still serves placing boxes and actions), cameras `left_eye` and `right_eye`, a position
    /// actuator `lean` for lean actions, and a frame `arm_mount` if there is a `[robot]`.
    /// Objects start where the file puts them: the seed does not move them.
    pub mjcf: Option<String>,
    /// The text of `mjcf`, read with the spec.
    #[serde(skip)]
    pub mjcf_text: Option<String>,
}

/// The robots a scene can have.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum RobotModel {
    /// robosuite's Franka Panda with its gripper (the one model composed so far).
    Panda,
}

/// robosuite's Franka Panda with its gripper, standing at `mount` facing +x.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub model: RobotModel,
    pub mount: [f64; 3],
    /// Joint angles at the start, radians.
    #[serde(default = "default_home")]
    pub home: [f64; 7],
}

fn default_home() -> [f64; 7] {
    [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
}

/// The head: two eyes `baseline` apart at `position`, looking at `look_at`, on a waist joint
/// that leans the head left and right by up to `lean_degrees`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewSpec {
    pub width: u32,
    pub height: u32,
    pub fovy: f64,
    pub position: [f64; 3],
    pub look_at: [f64; 3],
    pub baseline: f64,
    pub lean_degrees: f64,
}

impl Default for ViewSpec {
    fn default() -> Self {
        ViewSpec {
            width: 160,
            height: 120,
            fovy: 45.0,
            position: [0.0, -0.55, 0.5],
            look_at: [0.0, 0.0, 0.05],
            baseline: 0.06,
            lean_degrees: 12.0,
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableSpec {
    /// Half extents (x, y) of the top, metres.
    pub size: [f64; 2],
    pub texture: TableTexture,
    pub rgb1: [f64; 3],
    pub rgb2: [f64; 3],
}

impl Default for TableSpec {
    fn default() -> Self {
        TableSpec {
            size: [0.4, 0.3],
            texture: TableTexture::Checker,
            rgb1: [0.55, 0.5, 0.45],
            rgb2: [0.75, 0.72, 0.68],
        }
    }
}

/// The table top's pattern (MuJoCo's builtin 2-D textures).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum TableTexture {
    Checker,
    Flat,
}

/// A directional light.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightSpec {
    pub direction: [f64; 3],
    pub intensity: f64,
}

fn default_lights() -> Vec<LightSpec> {
    vec![LightSpec {
        direction: [0.3, 0.4, -1.0],
        intensity: 0.8,
    }]
}

/// An object on the table: a primitive with MuJoCo's size convention for its shape, or one of
/// robosuite's textured household meshes.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    pub name: String,
    pub shape: Shape,
    /// For `mesh`: which of robosuite's objects.
    pub model: Option<MeshModel>,
    /// Half sizes as MuJoCo reads them (box: 3, sphere: 1, cylinder and capsule: radius and half
    /// length, ellipsoid: 3; mesh: its half extents x, y, z, roughly, for placing and boxes).
    pub size: Vec<f64>,
    /// Colour of a primitive (a mesh has its own texture).
    #[serde(default = "default_rgba")]
    pub rgba: [f64; 4],
    /// Where it stands on the table (x, y), metres.
    pub position: [f64; 2],
    #[serde(default = "default_mass")]
    pub mass: f64,
}

fn default_rgba() -> [f64; 4] {
    [0.5, 0.5, 0.5, 1.0]
}

/// An object's shape: one of MuJoCo's primitives (named as MJCF names them), or a mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Shape {
    Box,
    Sphere,
    Cylinder,
    Capsule,
    Ellipsoid,
    /// One of robosuite's household objects (the object's `model`).
    Mesh,
}

impl Shape {
    pub fn as_str(self) -> &'static str {
        self.into()
    }
    /// How many half sizes `size` holds for this shape.
    pub fn sizes(self) -> usize {
        match self {
            Shape::Sphere => 1,
            Shape::Cylinder | Shape::Capsule => 2,
            Shape::Box | Shape::Ellipsoid | Shape::Mesh => 3,
        }
    }
}

/// robosuite's household objects (`models/assets/objects/NAME.xml`).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Deserialize,
    Serialize,
    strum::IntoStaticStr,
    strum::VariantNames,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum MeshModel {
    Can,
    Milk,
    Bread,
    Lemon,
    Bottle,
    Cereal,
}

impl MeshModel {
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

fn default_mass() -> f64 {
    0.2
}

/// The scene presets shipped in `experiments/scenes/`, by name.
pub const PRESETS: &[(&str, &str)] = &[
    ("one_object", include_str!("../../scenes/one_object.toml")),
    (
        "three_objects",
        include_str!("../../scenes/three_objects.toml"),
    ),
    (
        "five_objects",
        include_str!("../../scenes/five_objects.toml"),
    ),
    (
        "three_objects_with_arm",
        include_str!("../../scenes/three_objects_with_arm.toml"),
    ),
    ("household", include_str!("../../scenes/household.toml")),
];

/// The text of a preset scene.
pub fn preset(name: &str) -> Option<&'static str> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A spec that cannot be built, naming what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

impl SceneSpec {
    /// Parses and checks a spec; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<SceneSpec, SceneError> {
        let mut spec: SceneSpec = toml::from_str(text).map_err(|e| SceneError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        let invalid = |message: String| {
            Err(SceneError::Invalid {
                file: file.into(),
                message,
            })
        };
        if spec.object.is_empty() {
            return invalid("a scene needs at least one [[object]]".into());
        }
        for (i, o) in spec.object.iter().enumerate() {
            let n = o.shape.sizes();
            match (o.shape, o.model) {
                (Shape::Mesh, Some(_)) => {}
                (Shape::Mesh, None) => {
                    return invalid(format!(
                        "object[{i}] `{}`: a mesh needs `model` (one of {})",
                        o.name,
                        <MeshModel as strum::VariantNames>::VARIANTS.join(", ")
                    ))
                }
                (_, Some(_)) => {
                    return invalid(format!(
                        "object[{i}] `{}`: `model` is for shape = \"mesh\" only",
                        o.name
                    ))
                }
                _ => {}
            }
            if o.size.len() != n || o.size.iter().any(|&s| !(s > 0.0)) {
                return invalid(format!(
                    "object[{i}] `{}`: a {} needs `size` with {n} positive values, got {:?}",
                    o.name,
                    o.shape.as_str(),
                    o.size
                ));
            }
            if spec.object[..i].iter().any(|p| p.name == o.name) {
                return invalid(format!("object[{i}]: the name `{}` is used twice", o.name));
            }
            if !(o.mass > 0.0) {
                return invalid(format!("object[{i}] `{}`: `mass` must be positive", o.name));
            }
        }
        if !spec.object.iter().any(|o| o.name == spec.target) {
            let names: Vec<&str> = spec.object.iter().map(|o| o.name.as_str()).collect();
            return invalid(format!(
                "target `{}` is not in the scene (objects: {})",
                spec.target,
                names.join(", ")
            ));
        }
        if let Some(path) = &spec.mjcf {
            let full = std::path::Path::new(file)
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join(path);
            let xml = match std::fs::read_to_string(&full) {
                Ok(xml) => xml,
                Err(e) => {
                    return invalid(format!("mjcf `{}`: cannot read it: {e}", full.display()))
                }
            };
            let mut needed: Vec<String> = spec
                .object
                .iter()
                .map(|o| format!("object:{}", o.name))
                .collect();
            needed.extend(["left_eye", "right_eye"].map(String::from));
            if spec.robot.is_some() {
                needed.push("arm_mount".into());
            }
            for name in needed {
                if !xml.contains(&format!("name=\"{name}\"")) {
                    return invalid(format!(
                        "mjcf `{}`: nothing is named `{name}` (see the `mjcf` field's documentation)",
                        full.display()
                    ));
                }
            }
            spec.mjcf_text = Some(xml);
        }
        let v = &spec.view;
        if !(16..=4096).contains(&v.width)
            || !(16..=4096).contains(&v.height)
            || !(1.0..179.0).contains(&v.fovy)
        {
            return invalid(format!(
                "view: width and height must lie in 16..=4096 and fovy in 1..179 (got {}x{}, {})",
                v.width, v.height, v.fovy
            ));
        }
        Ok(spec)
    }

    /// The arm's starting joint angles, if the scene has an arm.
    pub fn robot_home(&self) -> Option<[f64; 7]> {
        self.robot.as_ref().map(|r| r.home)
    }

    /// The horizontal half size of an object (its radius, or its larger half extent).
    pub fn half_width(&self, name: &str) -> f64 {
        self.object
            .iter()
            .find(|o| o.name == name)
            .map(|o| match o.shape {
                Shape::Box | Shape::Ellipsoid | Shape::Mesh => o.size[0].max(o.size[1]),
                Shape::Sphere | Shape::Cylinder | Shape::Capsule => o.size[0],
            })
            .unwrap_or(0.0)
    }

    /// The label value (1-based index, as in label images) of the object called `name`.
    pub fn label_of(&self, name: &str) -> Option<u8> {
        self.object
            .iter()
            .position(|o| o.name == name)
            .map(|i| 1 + i as u8)
    }

    /// The vertical half size of an object (from its centre to the table when it stands).
    pub fn half_height(&self, name: &str) -> f64 {
        self.object
            .iter()
            .find(|o| o.name == name)
            .map(|o| match o.shape {
                Shape::Box | Shape::Ellipsoid | Shape::Mesh => o.size[2],
                Shape::Sphere => o.size[0],
                Shape::Capsule => o.size[1] + o.size[0],
                Shape::Cylinder => o.size[1],
            })
            .unwrap_or(0.0)
    }

    /// Index (1-based, as in label images) of the target among the objects.
    pub fn target_label(&self) -> u8 {
        1 + self
            .object
            .iter()
            .position(|o| o.name == self.target)
            .expect("checked when read") as u8
    }

    /// Body names that the segmentation labels, in label order: the objects, then the head.
    pub fn labelled_bodies(&self) -> Vec<String> {
        let mut bodies: Vec<String> = self
            .object
            .iter()
            .map(|o| format!("object:{}", o.name))
            .collect();
        bodies.push("robot".into());
        bodies
    }

    /// The MJCF model; `seed` jitters where objects start (±2 cm, any yaw).
    pub fn to_mjcf(&self, seed: u64) -> String {
        if let Some(xml) = &self.mjcf_text {
            return xml.clone();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let v = &self.view;
        let t = &self.table;
        let mut x = String::new();
        let f = |a: &[f64]| {
            a.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        writeln!(x, "<mujoco model=\"{}\">", self.name).unwrap();
        writeln!(
            x,
            "  <option timestep=\"0.002\" cone=\"elliptic\" impratio=\"10\"/>"
        )
        .unwrap();
        writeln!(x, "  <visual><global offwidth=\"{}\" offheight=\"{}\"/><quality shadowsize=\"4096\"/><map znear=\"0.01\"/><headlight ambient=\"0.25 0.25 0.25\" diffuse=\"0.1 0.1 0.1\"/></visual>", v.width.max(640), v.height.max(480)).unwrap();
        writeln!(x, "  <asset>").unwrap();
        writeln!(x, "    <texture name=\"table\" type=\"2d\" builtin=\"{}\" rgb1=\"{}\" rgb2=\"{}\" width=\"256\" height=\"256\"/>", <&str>::from(t.texture), f(&t.rgb1), f(&t.rgb2)).unwrap();
        writeln!(
            x,
            "    <material name=\"table\" texture=\"table\" texrepeat=\"4 3\"/>"
        )
        .unwrap();
        writeln!(x, "  </asset>").unwrap();
        writeln!(x, "  <worldbody>").unwrap();
        for l in &self.light {
            let i = l.intensity;
            writeln!(x, "    <light directional=\"true\" pos=\"0 0 2\" dir=\"{}\" diffuse=\"{i} {i} {i}\" specular=\"0.1 0.1 0.1\"/>", f(&l.direction)).unwrap();
        }
        writeln!(x, "    <geom name=\"floor\" type=\"plane\" pos=\"0 0 -0.7\" size=\"3 3 0.1\" rgba=\"0.2 0.2 0.22 1\"/>").unwrap();
        writeln!(x, "    <geom name=\"table\" type=\"box\" pos=\"0 0 -0.02\" size=\"{} {} 0.02\" material=\"table\"/>", t.size[0], t.size[1]).unwrap();
        for o in &self.object {
            let (dx, dy) = (rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02));
            let yaw: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            // What the body carries, and how far above the table it starts (a mesh's size is
            // only roughly its extent, so it gets more room to drop into place).
            let (content, clearance) = match &o.model {
                // The mesh is attached into the frame by the bridge (MjSpec), from robosuite.
                Some(model) => {
                    let inertia = o.mass * o.size[0] * o.size[0] / 4.0;
                    (
                        format!("<inertial pos=\"0 0 0\" mass=\"{}\" diaginertia=\"{inertia:.8} {inertia:.8} {inertia:.8}\"/><frame name=\"mesh:{}:{}\"/>", o.mass, o.name, model.as_str()),
                        0.002,
                    )
                }
                None => (
                    format!("<geom type=\"{}\" size=\"{}\" rgba=\"{}\" mass=\"{}\" friction=\"1 0.01 0.001\"/>", o.shape.as_str(), f(&o.size), f(&o.rgba), o.mass),
                    0.0005,
                ),
            };
            writeln!(
                x,
                "    <body name=\"object:{}\" pos=\"{:.6} {:.6} {:.6}\" euler=\"0 0 {yaw:.6}\"><freejoint/>{content}</body>",
                o.name,
                o.position[0] + dx,
                o.position[1] + dy,
                self.half_height(&o.name) + clearance,
            )
            .unwrap();
        }
        // The head rides on a waist hinge below it, whose axis points along the view: leaning
        // moves the eyes sideways and rolls them, for a new viewpoint.
        let p = v.position;
        let forward = normalise([
            v.look_at[0] - p[0],
            v.look_at[1] - p[1],
            v.look_at[2] - p[2],
        ]);
        let right = normalise(cross(forward, [0.0, 0.0, 1.0]));
        let up = cross(right, forward);
        let axis = normalise([forward[0], forward[1], 0.0]);
        writeln!(
            x,
            "    <body name=\"robot\" pos=\"{} {} 0\">",
            f(&p[..1]),
            f(&p[1..2])
        )
        .unwrap();
        writeln!(x, "      <joint name=\"lean\" type=\"hinge\" axis=\"{}\" range=\"-{l} {l}\" damping=\"5\"/>", f(&axis), l = v.lean_degrees.abs().max(0.1)).unwrap();
        writeln!(x, "      <geom type=\"capsule\" fromto=\"0 0 0 0 0 {:.6}\" size=\"0.015\" rgba=\"0.3 0.3 0.3 1\" contype=\"0\" conaffinity=\"0\" mass=\"1\"/>", p[2] - 0.08).unwrap();
        writeln!(x, "      <body name=\"head\" pos=\"0 0 {:.6}\">", p[2]).unwrap();
        for (name, side) in [("left_eye", -0.5), ("right_eye", 0.5)] {
            let offset = [
                right[0] * side * v.baseline,
                right[1] * side * v.baseline,
                right[2] * side * v.baseline,
            ];
            writeln!(
                x,
                "        <camera name=\"{name}\" pos=\"{}\" xyaxes=\"{} {}\" fovy=\"{}\"/>",
                f(&offset),
                f(&right),
                f(&up),
                v.fovy
            )
            .unwrap();
        }
        writeln!(x, "      </body>").unwrap();
        writeln!(x, "    </body>").unwrap();
        if let Some(r) = &self.robot {
            writeln!(x, "    <frame name=\"arm_mount\" pos=\"{}\"/>", f(&r.mount)).unwrap();
        }
        writeln!(x, "  </worldbody>").unwrap();
        writeln!(x, "  <actuator><position name=\"lean\" joint=\"lean\" kp=\"200\" ctrlrange=\"-{l:.6} {l:.6}\"/></actuator>", l = v.lean_degrees.abs().to_radians()).unwrap();
        writeln!(x, "</mujoco>").unwrap();
        x
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalise(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-12);
    [a[0] / n, a[1] / n, a[2] / n]
}
