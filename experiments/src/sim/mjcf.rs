//! A scene spec turned into MuJoCo's MJCF, and where its objects start.
//!
//! Training scenes jitter the spec's layout a little (so seeds differ, and a side the spec turns
//! to the camera stays turned to it); deployment placements, which validation views are drawn
//! from, move objects further, turn them any way and may lay them on a side, so that a detector
//! is scored on views it could not have trained on.
//!
//! A user's own MJCF is used as it is (`user_mjcf.rs`).

use super::scene::{SceneSpec, Shape, ValidationSpec};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;

/// How a scene's objects are placed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Placement {
    /// Where the spec puts them, within each object's `jitter` (2 cm unless it says).
    Training,
    /// Where a deployed robot might meet them (see `ValidationSpec`).
    Deployment(ValidationSpec),
}

/// Degrees of training yaw jitter per metre of an object's `jitter`.
const YAW_JITTER_PER_METRE: f64 = 500.0;

/// Where one object starts: on the table at `position`, its centre `height` above it.
struct Pose {
    position: [f64; 2],
    height: f64,
    /// About the vertical, radians, after `tilt`.
    yaw: f64,
    /// A quarter turn onto a side, if it lies down.
    tilt: Option<UnitQuaternion<f64>>,
}

impl SceneSpec {
    /// Every object's start, in object order, drawn from `rng`.
    fn poses(&self, rng: &mut ChaCha8Rng, placement: Placement) -> Vec<Pose> {
        let mut poses: Vec<Pose> = Vec::new();
        for o in &self.object {
            let pose = match placement {
                Placement::Training => {
                    let j = o.jitter;
                    let (dx, dy) = if j > 0.0 {
                        (rng.random_range(-j..j), rng.random_range(-j..j))
                    } else {
                        (0.0, 0.0)
                    };
                    // A turn in proportion to the object's jitter (±10 degrees at the default
                    // 2 cm), so that touching clutter, which barely moves, barely turns.
                    let turn = YAW_JITTER_PER_METRE * j;
                    let yaw = match o.yaw {
                        Some(y) if turn > 0.0 => (y + rng.random_range(-turn..turn)).to_radians(),
                        Some(y) => y.to_radians(),
                        None => rng.random_range(0.0..std::f64::consts::TAU),
                    };
                    Pose {
                        position: [o.position[0] + dx, o.position[1] + dy],
                        height: self.half_height(&o.name),
                        yaw,
                        tilt: None,
                    }
                }
                Placement::Deployment(v) => {
                    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                    // Lying on a side: a quarter turn about x or y first (a sphere looks the same).
                    let (tilt, height) = if rng.random_bool(v.lying_down) {
                        let about_x = rng.random_bool(0.5);
                        let axis = if about_x {
                            Vector3::x_axis()
                        } else {
                            Vector3::y_axis()
                        };
                        let height = match o.shape {
                            Shape::Box | Shape::Ellipsoid | Shape::Mesh => {
                                o.size[if about_x { 1 } else { 0 }]
                            }
                            Shape::Sphere | Shape::Cylinder | Shape::Capsule => o.size[0],
                        };
                        let quarter = std::f64::consts::FRAC_PI_2;
                        (
                            Some(UnitQuaternion::from_axis_angle(&axis, quarter)),
                            height,
                        )
                    } else {
                        (None, self.half_height(&o.name))
                    };
                    let radius = self.half_width(&o.name);
                    // On the table and 1 cm clear of every object placed before it.
                    let free = |p: [f64; 2]| {
                        poses.iter().zip(&self.object).all(|(q, other)| {
                            let gap = radius + self.half_width(&other.name) + 0.01;
                            (p[0] - q.position[0]).hypot(p[1] - q.position[1]) > gap
                        }) && p[0].abs() < self.table.size[0] - radius
                            && p[1].abs() < self.table.size[1] - radius
                    };
                    // Somewhere free within `spread` of its place (after 200 tries, its place).
                    let mut position = o.position;
                    for _ in 0..200 {
                        let r = v.spread * rng.random_range(0.0f64..1.0).sqrt();
                        let a = rng.random_range(0.0..std::f64::consts::TAU);
                        let p = [o.position[0] + r * a.cos(), o.position[1] + r * a.sin()];
                        if free(p) {
                            position = p;
                            break;
                        }
                    }
                    Pose {
                        position,
                        height,
                        yaw,
                        tilt,
                    }
                }
            };
            poses.push(pose);
        }
        poses
    }

    /// The asset files the scene's own MJCF reads that are not among its `mjcf_assets`.
    pub fn missing_assets(&self) -> Vec<String> {
        self.mjcf_text.as_deref().map_or_else(Vec::new, |xml| {
            super::user_mjcf::asset_files(xml)
                .into_iter()
                .filter(|name| !self.mjcf_assets.contains_key(name))
                .collect()
        })
    }

    /// The MJCF model of the training scene; `seed` jitters where objects start (each within
    /// its `jitter`, any yaw or its own turned by up to 500 degrees per metre of `jitter`).
    pub fn to_mjcf(&self, seed: u64) -> String {
        self.to_mjcf_placed(seed, Placement::Training)
    }

    /// The `<asset>` element: the table's texture, and a speckled object's.
    fn assets_mjcf(&self) -> String {
        let (t, f) = (&self.table, numbers);
        let mut x = String::new();
        writeln!(x, "  <asset>").unwrap();
        writeln!(x, "    <texture name=\"table\" type=\"2d\" builtin=\"{}\" rgb1=\"{}\" rgb2=\"{}\" width=\"256\" height=\"256\"/>", <&str>::from(t.texture), f(&t.rgb1), f(&t.rgb2)).unwrap();
        writeln!(
            x,
            "    <material name=\"table\" texture=\"table\" texrepeat=\"4 3\"/>"
        )
        .unwrap();
        for o in &self.object {
            if let Some(share) = o.speckle {
                let dark = [o.rgba[0] * 0.45, o.rgba[1] * 0.45, o.rgba[2] * 0.45];
                // 16 texels a face: about 3 mm on these objects, a few pixels in the eyes.
                writeln!(x, "    <texture name=\"speckle:{n}\" type=\"cube\" builtin=\"flat\" mark=\"random\" random=\"{share}\" rgb1=\"{}\" markrgb=\"{}\" width=\"16\" height=\"16\"/>", f(&o.rgba[..3]), f(&dark), n = o.name).unwrap();
                writeln!(
                    x,
                    "    <material name=\"speckle:{n}\" texture=\"speckle:{n}\"/>",
                    n = o.name
                )
                .unwrap();
            }
        }
        writeln!(x, "  </asset>").unwrap();
        x
    }

    /// The MJCF model with the objects placed as `placement` says, drawn from `seed`.
    pub fn to_mjcf_placed(&self, seed: u64, placement: Placement) -> String {
        if let Some(xml) = &self.mjcf_text {
            return xml.clone();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let v = &self.view;
        let t = &self.table;
        let mut x = String::new();
        let f = numbers;
        writeln!(x, "<mujoco model=\"{}\">", self.name).unwrap();
        writeln!(
            x,
            "  <option timestep=\"0.002\" cone=\"elliptic\" impratio=\"10\"/>"
        )
        .unwrap();
        writeln!(x, "  <visual><global offwidth=\"{}\" offheight=\"{}\"/><quality shadowsize=\"{}\"/><map znear=\"0.01\"/><headlight ambient=\"0.25 0.25 0.25\" diffuse=\"0.1 0.1 0.1\"/></visual>", v.width.max(640), v.height.max(480), v.shadow_size()).unwrap();
        x.push_str(&self.assets_mjcf());
        writeln!(x, "  <worldbody>").unwrap();
        for l in &self.light {
            let i = l.intensity;
            writeln!(x, "    <light directional=\"true\" pos=\"0 0 2\" dir=\"{}\" diffuse=\"{i} {i} {i}\" specular=\"0.1 0.1 0.1\"/>", f(&l.direction)).unwrap();
        }
        writeln!(x, "    <geom name=\"floor\" type=\"plane\" pos=\"0 0 -0.7\" size=\"3 3 0.1\" rgba=\"0.2 0.2 0.22 1\"/>").unwrap();
        writeln!(x, "    <geom name=\"table\" type=\"box\" pos=\"0 0 -0.02\" size=\"{} {} 0.02\" material=\"table\"/>", t.size[0], t.size[1]).unwrap();
        let poses = self.poses(&mut rng, placement);
        for (o, pose) in self.object.iter().zip(&poses) {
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
                None => {
                    // A speckled object's colour is its texture's (a geom's rgba would tint it).
                    let look = match o.speckle {
                        Some(_) => format!("material=\"speckle:{}\"", o.name),
                        None => format!("rgba=\"{}\"", f(&o.rgba)),
                    };
                    let mut geoms = format!("<geom type=\"{}\" size=\"{}\" {look} mass=\"{}\" friction=\"1 0.01 0.001\"/>", o.shape.as_str(), f(&o.size), o.mass);
                    if let Some(faces) = &o.faces {
                        geoms.push_str(&face_plates(&o.size, faces));
                    }
                    (geoms, 0.0005)
                }
            };
            // A quaternion, not `euler`: MJCF reads angles in degrees unless told otherwise,
            // and the yaw here is in radians.
            let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.yaw);
            let q = match pose.tilt {
                None => yaw,
                Some(tilt) => yaw * tilt,
            };
            let orientation = format!("quat=\"{:.8} {:.8} {:.8} {:.8}\"", q.w, q.i, q.j, q.k);
            writeln!(
                x,
                "    <body name=\"object:{}\" pos=\"{:.6} {:.6} {:.6}\" {orientation}><freejoint/>{content}</body>",
                o.name,
                pose.position[0],
                pose.position[1],
                pose.height + clearance,
            )
            .unwrap();
        }
        x.push_str(&head(v));
        if let Some(r) = &self.robot {
            writeln!(x, "    <frame name=\"arm_mount\" pos=\"{}\"/>", f(&r.mount)).unwrap();
        }
        if let Some(a) = &self.agent {
            // Its lowest point just above the table, so that it pushes what it passes through.
            writeln!(x, "    <body name=\"agent\" mocap=\"true\" pos=\"{} {} {:.6}\"><geom type=\"capsule\" fromto=\"0 0 0 0 0 0.5\" size=\"{}\" rgba=\"{}\"/></body>", a.start[0], a.start[1], a.radius + 0.004, a.radius, f(&a.rgba)).unwrap();
        }
        writeln!(x, "  </worldbody>").unwrap();
        writeln!(x, "  <actuator><position name=\"lean\" joint=\"lean\" kp=\"200\" ctrlrange=\"-{l:.6} {l:.6}\"/></actuator>", l = v.lean_degrees.abs().to_radians()).unwrap();
        writeln!(x, "</mujoco>").unwrap();
        x
    }
}

/// The robot's head as MJCF: a body on a waist hinge whose axis points along the view, and the
/// two eyes on it, `baseline` apart.
fn head(v: &super::scene::ViewSpec) -> String {
    let f = numbers;
    let mut x = String::new();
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
    writeln!(
        x,
        "      <joint name=\"lean\" type=\"hinge\" axis=\"{}\" range=\"-{l} {l}\" damping=\"5\"/>",
        f(&axis),
        l = v.lean_degrees.abs().max(0.1)
    )
    .unwrap();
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
    x
}

/// Numbers as MJCF writes them: six decimals, space-separated.
fn numbers(a: &[f64]) -> String {
    a.iter()
        .map(|v| format!("{v:.6}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Thin, visual-only plates on a box's six faces, each its own colour: what the eyes see of a
/// box with `faces` (the box underneath still collides). They belong to the object's body, so
/// they carry its label.
fn face_plates(size: &[f64], faces: &[[f64; 4]; 6]) -> String {
    const T: f64 = 0.0005;
    let [sx, sy, sz] = [size[0], size[1], size[2]];
    let plates = [
        ([sx + T, 0.0, 0.0], [T, sy, sz]),
        ([-sx - T, 0.0, 0.0], [T, sy, sz]),
        ([0.0, sy + T, 0.0], [sx, T, sz]),
        ([0.0, -sy - T, 0.0], [sx, T, sz]),
        ([0.0, 0.0, sz + T], [sx, sy, T]),
        ([0.0, 0.0, -sz - T], [sx, sy, T]),
    ];
    let mut s = String::new();
    for ((pos, half), rgba) in plates.iter().zip(faces) {
        write!(
            s,
            "<geom type=\"box\" pos=\"{:.6} {:.6} {:.6}\" size=\"{:.6} {:.6} {:.6}\" rgba=\"{:.4} {:.4} {:.4} {:.4}\" contype=\"0\" conaffinity=\"0\" mass=\"0\"/>",
            pos[0], pos[1], pos[2], half[0], half[1], half[2], rgba[0], rgba[1], rgba[2], rgba[3]
        )
        .unwrap();
    }
    s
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
