//! Moving the gripper to Cartesian targets: inverse kinematics by damped least squares on
//! MuJoCo's Jacobians, with `nalgebra`.
//!
//! Each control tick reads the gripper site's pose and its 6×7 Jacobian, and asks the joint
//! servos for q + Δq with Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, where e stacks the position error and the
//! orientation error to "fingers pointing down", weighted down so that position wins. Straight-line motions are followed by moving the
//! target along the segment at the requested speed.

use super::{SimError, Simulator};
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};

/// Damping of the least-squares step (larger: slower but steadier near singularities).
const LAMBDA: f64 = 0.05;
/// Physics steps per control tick (10 × 2 ms).
const TICK: u32 = 10;
/// Weight of the orientation error against the position error (metres against radians).
const ORIENTATION_WEIGHT: f64 = 0.1;
/// Largest joint change per tick, radians.
const MAX_STEP: f64 = 0.15;

/// Orientation of a gripper pointing straight down (its z axis along −z of the world).
fn down() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

/// The arm's commanded joint targets (the measured joints plus the latest IK step).
pub struct ArmControl {
    command: [f64; 7],
}

impl ArmControl {
    /// Starts from where the arm is.
    pub fn new(sim: &Simulator) -> Result<ArmControl, SimError> {
        Ok(ArmControl {
            command: sim.arm_joints()?,
        })
    }

    /// One damped-least-squares step towards `target`; returns the position error before it.
    pub fn ik_step(&mut self, sim: &Simulator, target: &Vector3<f64>) -> Result<f64, SimError> {
        self.step_towards(sim, target, false)
    }

    /// One step; with `integrate`, the step adds to the previous command (kept within 0.05 rad
    /// of the measured joints), which removes the servos' steady-state lag when holding a target.
    fn step_towards(
        &mut self,
        sim: &Simulator,
        target: &Vector3<f64>,
        integrate: bool,
    ) -> Result<f64, SimError> {
        let (p, r) = sim.grip_pose()?;
        let position = Vector3::from(p);
        let rotation = Matrix3::from_row_slice(&r);
        let e_pos = target - position;
        // Orientation error to "pointing down" (half the sum of crossed columns, a small-angle
        // axis-angle), weighted well below position: the position is what actions need.
        let desired = down();
        let mut e_rot = Vector3::zeros();
        for c in 0..3 {
            e_rot += rotation.column(c).cross(&desired.column(c));
        }
        e_rot *= 0.5 * ORIENTATION_WEIGHT;
        let e = Vector6::new(e_pos.x, e_pos.y, e_pos.z, e_rot.x, e_rot.y, e_rot.z);
        let j = SMatrix::<f64, 6, 7>::from_row_slice(&sim.grip_jacobian()?);
        let jjt = j * j.transpose() + Matrix6::identity() * LAMBDA * LAMBDA;
        let inverse = jjt
            .try_inverse()
            .ok_or_else(|| SimError::Python("singular IK system".into()))?;
        let dq = j.transpose() * inverse * e;
        let largest = dq.amax();
        let dq = if largest > MAX_STEP {
            dq * (MAX_STEP / largest)
        } else {
            dq
        };
        // The servos are asked for the measured joints plus the step (or, holding a target, the
        // previous command plus the step).
        let q = sim.arm_joints()?;
        for i in 0..7 {
            self.command[i] = if integrate {
                (self.command[i] + dq[i]).clamp(q[i] - 0.05, q[i] + 0.05)
            } else {
                q[i] + dq[i]
            };
        }
        sim.set_arm_targets(&self.command)?;
        sim.step(TICK)?;
        Ok(e_pos.norm())
    }

    /// Brings the arm back to joint angles `home` smoothly (joint-space interpolation over
    /// `secs` seconds): commanding them at once would swing the arm through the scene.
    pub fn return_home(
        &mut self,
        sim: &Simulator,
        home: &[f64; 7],
        secs: f64,
    ) -> Result<(), SimError> {
        let start = self.command;
        let ticks = (secs / (TICK as f64 * 0.002)).ceil().max(1.0) as usize;
        for k in 1..=ticks {
            let t = k as f64 / ticks as f64;
            for i in 0..7 {
                self.command[i] = start[i] + (home[i] - start[i]) * t;
            }
            sim.set_arm_targets(&self.command)?;
            sim.step(TICK)?;
        }
        Ok(())
    }

    /// Moves the gripper in a straight line to `target` at `speed` (m/s), then settles; returns
    /// the remaining position error in metres.
    pub fn move_to(
        &mut self,
        sim: &Simulator,
        target: Vector3<f64>,
        speed: f64,
    ) -> Result<f64, SimError> {
        let (p, _) = sim.grip_pose()?;
        let start = Vector3::from(p);
        let distance = (target - start).norm();
        let tick_secs = TICK as f64 * 0.002;
        let ticks = ((distance / speed.max(1e-3)) / tick_secs).ceil().max(1.0) as usize;
        for k in 1..=ticks {
            let along = start + (target - start) * (k as f64 / ticks as f64);
            self.ik_step(sim, &along)?;
        }
        let mut error = f64::INFINITY;
        for _ in 0..150 {
            error = self.step_towards(sim, &target, true)?;
            if error < 0.004 {
                break;
            }
        }
        Ok(error)
    }
}
