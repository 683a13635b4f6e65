//! Scenes: a TOML spec (table, lights, objects, the robot's head with two eyes) turned into
//! MuJoCo's MJCF.
//!
//! Every field is checked when the spec is read: an unknown field, an object without a size, or a
//! target that is not among the objects is an error that names it. Objects get a free joint, so
//! they move only through contact and physics; the seed only jitters where they start.

use serde::{Deserialize, Serialize};

pub use super::actors::{AgentSpec, RobotModel, RobotSpec};
pub use super::user_mjcf::{names_of, SceneFiles};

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
    /// Another agent, if the scene has one: something that moves on its own.
    pub agent: Option<AgentSpec>,
    /// Where the validation views come from. Without it: the objects jittered anew in their
    /// places, seen once from four head angles.
    pub validation: Option<ValidationSpec>,
    /// A model of your own (an MJCF file, relative to the spec) instead of the generated one.
    /// It must hold a body `object:NAME` with a free joint for each `[[object]]` (whose `size`
    /// still serves placing boxes and actions), cameras `left_eye` and `right_eye`, a position
    /// actuator `lean` for lean actions, a frame `arm_mount` if there is a `[robot]`, and a
    /// mocap body `agent` if there is an `[agent]`. Objects start where the file puts them:
    /// the seed does not move them. Its `<include>`s (relative to it) are expanded into its
    /// text as it is read.
    pub mjcf: Option<String>,
    /// The text of `mjcf`, its includes expanded, read with the spec.
    #[serde(skip)]
    pub mjcf_text: Option<String>,
    /// The files `mjcf` reads for its assets (`user_mjcf::asset_files`: meshes, textures), by that
    /// name: read with the spec from beside it, or taken from the files sent with it, or
    /// (a job's) fetched from the artifact store.
    #[serde(skip)]
    pub mjcf_assets: std::collections::BTreeMap<String, Vec<u8>>,
}

/// Validation views drawn from what a deployed robot meets: the objects placed anew
/// `placements` times, each somewhere within `spread` of its place in the spec, at any yaw, and
/// lying on a side with probability `lying_down`; every placement seen from four head angles
/// under the other lights.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationSpec {
    pub placements: usize,
    /// Metres.
    pub spread: f64,
    #[serde(default)]
    pub lying_down: f64,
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
    /// Texels on a side of each light's shadow map (MuJoCo's `shadowsize`),
    /// [`DEFAULT_SHADOW_SIZE`] when unset. The software renderer spends most of a colour frame
    /// on these maps: 2048 renders one faster than MuJoCo's 4096 and moves shadows' edges by a
    /// texel (README, Speed). Only for scenes evovis builds; a model of your own sets it in its
    /// file.
    pub shadow_size: Option<u32>,
}

/// Half of MuJoCo's own 4096 on a side: a quarter of the texels, for the same images but at
/// shadows' edges. Every scene rendered at 4096 until 2026-12-24 (the README says which figures
/// were measured so); `shadow_size = 4096` in a scene's `[view]` renders as then, bit for bit.
pub const DEFAULT_SHADOW_SIZE: u32 = 2048;

impl ViewSpec {
    /// The shadow maps' size this view renders with.
    pub fn shadow_size(&self) -> u32 {
        self.shadow_size.unwrap_or(DEFAULT_SHADOW_SIZE)
    }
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
            shadow_size: None,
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
    /// A box only: a colour per face, in the order +x, -x, +y, -y, +z (top), -z, so that its
    /// sides look different. At yaw 0 the camera (at -y) sees the -y face and the top.
    pub faces: Option<[[f64; 4]; 6]>,
    /// A primitive only: the share (0 to 1) of its surface's texels, about 3 mm across, drawn
    /// at random in a darker shade of `rgba`. Feature matching needs texture (Schiebener et
    /// al.'s household objects had print on them); a flat colour gives it nothing but edges.
    pub speckle: Option<f64>,
    /// Which way it faces at the start, degrees about the vertical (turned by up to ±10 degrees
    /// at the default `jitter`, in proportion to it); without it, any way.
    pub yaw: Option<f64>,
    /// How far (metres, either way in x and y) a seed moves it from `position` in training
    /// scenes, and, with a `yaw`, how far it turns it (±10 degrees at 2 cm); touching clutter
    /// needs little, or objects would start inside each other.
    #[serde(default = "default_jitter")]
    pub jitter: f64,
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

fn default_jitter() -> f64 {
    0.02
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
    (
        "arm_and_agent",
        include_str!("../../scenes/arm_and_agent.toml"),
    ),
    ("sided_block", include_str!("../../scenes/sided_block.toml")),
    ("cereal_box", include_str!("../../scenes/cereal_box.toml")),
    ("clutter_2", include_str!("../../scenes/clutter_2.toml")),
    ("clutter_3", include_str!("../../scenes/clutter_3.toml")),
    ("clutter_5", include_str!("../../scenes/clutter_5.toml")),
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
        Self::from_toml_in(text, file, SceneFiles::Disk)
    }

    /// Parses and checks a spec whose `mjcf` comes from `files`.
    pub fn from_toml_in(
        text: &str,
        file: &str,
        files: SceneFiles,
    ) -> Result<SceneSpec, SceneError> {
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
            if let Err(message) = check_object(i, o, &spec.object[..i]) {
                return invalid(message);
            }
        }
        if let Some(a) = &spec.agent {
            let [hx, hy] = spec.table.size;
            if !(a.radius > 0.0 && a.radius <= 0.1) {
                return invalid(format!(
                    "agent: `radius` must lie in (0, 0.1] metres, got {}",
                    a.radius
                ));
            }
            if a.start[0].abs() > hx || a.start[1].abs() > hy {
                return invalid(format!(
                    "agent: `start` {:?} is off the table (half extents {hx} × {hy} m)",
                    a.start
                ));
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
        if let Some(path) = spec.mjcf.clone() {
            if let Err(message) = load_mjcf(&mut spec, &path, file, files) {
                return invalid(message);
            }
        }
        if let Some(v) = &spec.validation {
            if spec.mjcf.is_some() {
                return invalid(
                    "validation: a scene from your own `mjcf` cannot be placed anew (objects \
                     start where the file puts them); leave out [validation]"
                        .into(),
                );
            }
            if !(1..=32).contains(&v.placements)
                || !(0.0..=0.5).contains(&v.spread)
                || !(0.0..=1.0).contains(&v.lying_down)
            {
                return invalid(format!(
                    "validation: placements must lie in 1..=32, spread in 0..=0.5 metres and lying_down in 0..=1 (got {}, {}, {})",
                    v.placements, v.spread, v.lying_down
                ));
            }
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
        if let Some(size) = v.shadow_size {
            if spec.mjcf.is_some() {
                return invalid(format!(
                    "view: shadow_size ({size}) is for scenes evovis builds; a scene from your own \
                     `mjcf` sets it in its file (<visual><quality shadowsize=\"{size}\"/>)"
                ));
            }
            if !(256..=8192).contains(&size) {
                return invalid(format!(
                    "view: shadow_size must lie in 256..=8192 texels (got {size})"
                ));
            }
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

    /// Body names that the segmentation labels, in label order: the objects, the other agent
    /// if there is one, then the robot (its head and arm) last.
    pub fn labelled_bodies(&self) -> Vec<String> {
        let mut bodies: Vec<String> = self
            .object
            .iter()
            .map(|o| format!("object:{}", o.name))
            .collect();
        if self.agent.is_some() {
            bodies.push("agent".into());
        }
        bodies.push("robot".into());
        bodies
    }

    /// The robot's label in label images (the last).
    pub fn robot_label(&self) -> u8 {
        self.labelled_bodies().len() as u8
    }

    /// The other agent's label in label images, if the scene has one.
    pub fn agent_label(&self) -> Option<u8> {
        self.agent.as_ref().map(|_| self.object.len() as u8 + 1)
    }
}

/// What is wrong with the `i`th object (after the `earlier` ones), if anything.
fn check_object(i: usize, o: &ObjectSpec, earlier: &[ObjectSpec]) -> Result<(), String> {
    let n = o.shape.sizes();
    match (o.shape, o.model) {
        (Shape::Mesh, Some(_)) => {}
        (Shape::Mesh, None) => {
            return Err(format!(
                "object[{i}] `{}`: a mesh needs `model` (one of {})",
                o.name,
                <MeshModel as strum::VariantNames>::VARIANTS.join(", ")
            ))
        }
        (_, Some(_)) => {
            return Err(format!(
                "object[{i}] `{}`: `model` is for shape = \"mesh\" only",
                o.name
            ))
        }
        _ => {}
    }
    if o.size.len() != n || o.size.iter().any(|&s| !(s > 0.0)) {
        return Err(format!(
            "object[{i}] `{}`: a {} needs `size` with {n} positive values, got {:?}",
            o.name,
            o.shape.as_str(),
            o.size
        ));
    }
    if o.faces.is_some() && o.shape != Shape::Box {
        return Err(format!(
            "object[{i}] `{}`: `faces` is for shape = \"box\" only",
            o.name
        ));
    }
    if let Some(share) = o.speckle {
        if o.shape == Shape::Mesh || !(0.0..=1.0).contains(&share) {
            return Err(format!(
                "object[{i}] `{}`: `speckle` is a share in 0..=1 for a primitive, got {share} on a {}",
                o.name,
                o.shape.as_str()
            ));
        }
    }
    if earlier.iter().any(|p| p.name == o.name) {
        return Err(format!("object[{i}]: the name `{}` is used twice", o.name));
    }
    if !(0.0..=0.2).contains(&o.jitter) {
        return Err(format!(
            "object[{i}] `{}`: `jitter` must lie in 0..=0.2 metres, got {}",
            o.name, o.jitter
        ));
    }
    if !(o.mass > 0.0) {
        return Err(format!("object[{i}] `{}`: `mass` must be positive", o.name));
    }
    Ok(())
}

/// The scene's own MJCF at `path` (beside the scene `file`, or among the files sent), with its
/// includes expanded and its asset files read, checked for the names evovis needs in it.
fn load_mjcf(
    spec: &mut SceneSpec,
    path: &str,
    file: &str,
    files: SceneFiles,
) -> Result<(), String> {
    let (full, xml) = super::user_mjcf::read_expanded(path, file, files)?;
    let folder = full
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let mut needed: Vec<String> = spec
        .object
        .iter()
        .map(|o| format!("object:{}", o.name))
        .collect();
    needed.extend(["left_eye", "right_eye"].map(String::from));
    if spec.robot.is_some() {
        needed.push("arm_mount".into());
    }
    if spec.agent.is_some() {
        needed.push("agent".into());
    }
    for name in needed {
        if !xml.contains(&format!("name=\"{name}\"")) {
            return Err(format!(
                "mjcf `{}`: nothing is named `{name}` (see the `mjcf` field's documentation)",
                full.display()
            ));
        }
    }
    spec.mjcf_assets = match super::user_mjcf::read_assets(&xml, files, &folder) {
        Ok(assets) => assets,
        Err(e) => return Err(format!("mjcf `{}`: {e}", full.display())),
    };
    spec.mjcf_text = Some(xml);
    Ok(())
}
