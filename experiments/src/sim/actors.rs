//! The scene's actors, as a spec writes them: the robot's arm, and another agent that moves on
//! its own. They live apart from the rest of the scene spec because they are what moves things
//! besides physics.

use serde::{Deserialize, Serialize};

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

/// Another agent: a mocap-driven "hand" (a vertical capsule reaching down into the view from
/// above) that moves on its own and sometimes pushes an object, so that not everything that
/// moves is the robot or moved by it. Its body is `agent`; it has its own label.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSpec {
    /// Where it starts (x, y on the table, metres).
    pub start: [f64; 2],
    /// Radius of its capsule, metres.
    #[serde(default = "default_agent_radius")]
    pub radius: f64,
    #[serde(default = "default_agent_rgba")]
    pub rgba: [f64; 4],
}

fn default_agent_radius() -> f64 {
    0.02
}

fn default_agent_rgba() -> [f64; 4] {
    [0.85, 0.62, 0.5, 1.0]
}

fn default_home() -> [f64; 7] {
    [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
}
