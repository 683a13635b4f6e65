//! Moving the gripper to Cartesian targets: inverse kinematics by damped least squares on
//! MuJoCo's Jacobians, with `nalgebra`.
//!
//! IK is solved on the model's kinematics alone (a scratch state: trial joint angles, their
//! gripper pose and Jacobian), iterating Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e within the joint limits, where
//! e stacks the position error and the orientation error to "fingers pointing down". The
//! solution is then handed to the joint servos. Solving on the live, moving arm instead (one
//! step per control tick) mixes the servos' lag and contact forces into the IK's error, and
//! near the table that drove the gripper centimetres off. Straight-line motions are followed by
//! solving for points along the segment at the requested speed, each from the previous answer.

use super::{SimError, Simulator};
use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};
use std::ops::ControlFlow;

/// Damping of the least-squares step (larger: slower but steadier near singularities).
const LAMBDA: f64 = 0.03;
/// Physics steps per control tick (10 × 2 ms).
const TICK: u32 = 10;
/// Weight of the orientation error against the position error (metres against radians).
const ORIENTATION_WEIGHT: f64 = 0.3;
/// Largest joint change per IK iteration, radians.
const MAX_STEP: f64 = 0.2;
/// Pull towards the resting posture per IK iteration, in the task's null space.
const POSTURE_GAIN: f64 = 0.1;
/// Largest change of a commanded joint per control tick while following a path, radians.
const MAX_TICK_STEP: f64 = 0.04;
/// Kept between the solution and a joint's limit, radians.
const LIMIT_MARGIN: f64 = 0.02;

/// Orientation of a gripper pointing straight down (its z axis along −z of the world).
fn down() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

/// The arm's commanded joint targets.
pub struct ArmControl {
    command: [f64; 7],
    limits: [[f64; 2]; 7],
    /// The posture the solver prefers: where the arm was when control began (its home).
    rest: [f64; 7],
    /// A horizontal direction for the fingers' opening axis, when the hand's turn matters.
    across: Option<Vector3<f64>>,
}

impl ArmControl {
    /// Starts from where the arm is.
    pub fn new(sim: &Simulator) -> Result<ArmControl, SimError> {
        let q = sim.arm_joints()?;
        Ok(ArmControl {
            command: q,
            limits: sim.arm_limits()?,
            rest: q,
            across: None,
        })
    }

    /// The posture control began in (the arm's home, as actions start there).
    pub fn home(&self) -> [f64; 7] {
        self.rest
    }

    /// Turns the hand so that its fingers open along `direction` (horizontal; either sign), or
    /// leaves the turn free with `None`. The Panda hand is 20 cm wide along that axis and 6 cm
    /// thin across it: pushing along its thin side keeps the rest of the hand off the objects.
    pub fn set_across(&mut self, direction: Option<Vector3<f64>>) {
        self.across = direction.map(|d| Vector3::new(d.x, d.y, 0.0).normalize());
    }

    /// Joint angles that put the gripper at `target` pointing down, searched from `seed`;
    /// with the position error left, metres.
    pub fn solve(
        &self,
        sim: &Simulator,
        target: &Vector3<f64>,
        seed: [f64; 7],
        iterations: usize,
    ) -> Result<([f64; 7], f64), SimError> {
        let mut q = seed;
        let mut error = f64::INFINITY;
        for _ in 0..iterations {
            let (p, r, jac) = sim.kinematics(&q)?;
            let e_pos = target - Vector3::from(p);
            error = e_pos.norm();
            // The gripper points down (its z axis); its turn about that axis is free unless an
            // action asks for one (`across`: the opening axis, the site's x).
            let rotation = Matrix3::from_row_slice(&r);
            let mut e_rot = rotation.column(2).cross(&down().column(2));
            if let Some(across) = self.across {
                let y = rotation.column(0).into_owned();
                let wanted = if y.dot(&across) < 0.0 {
                    -across
                } else {
                    across
                };
                e_rot += y.cross(&wanted);
            }
            if error < 2e-4 && e_rot.norm() < 0.01 {
                break;
            }
            let e_rot = e_rot * ORIENTATION_WEIGHT;
            let e = Vector6::new(e_pos.x, e_pos.y, e_pos.z, e_rot.x, e_rot.y, e_rot.z);
            let mut j = SMatrix::<f64, 6, 7>::from_row_slice(&jac);
            for row in 3..6 {
                for col in 0..7 {
                    j[(row, col)] *= ORIENTATION_WEIGHT;
                }
            }
            // A joint held at a limit that the step would push further is taken out of the
            // problem (its column zeroed) and the step solved again, so the other joints make up
            // for it instead of the step being lost to the clamp.
            let mut locked = [false; 7];
            let dq =
                loop {
                    let mut jl = j;
                    for (col, &l) in locked.iter().enumerate() {
                        if l {
                            jl.column_mut(col).fill(0.0);
                        }
                    }
                    let jjt = jl * jl.transpose() + Matrix6::identity() * LAMBDA * LAMBDA;
                    let inverse = jjt
                        .try_inverse()
                        .ok_or_else(|| SimError::Bridge("singular IK system".into()))?;
                    let pseudo_inverse = jl.transpose() * inverse;
                    // Within what the task leaves free, drift back towards the resting posture, so
                    // the solution stays a natural one (elbow up, wrist unwound).
                    let rest = SVector::<f64, 7>::from_fn(|i, _| {
                        if locked[i] {
                            0.0
                        } else {
                            self.rest[i] - q[i]
                        }
                    });
                    let null = (SMatrix::<f64, 7, 7>::identity() - pseudo_inverse * jl)
                        * rest
                        * POSTURE_GAIN;
                    let mut dq = pseudo_inverse * e + null;
                    for (i, &l) in locked.iter().enumerate() {
                        if l {
                            dq[i] = 0.0;
                        }
                    }
                    let newly = (0..7).find(|&i| {
                        let [lo, hi] = self.limits[i];
                        !locked[i]
                            && ((q[i] <= lo + LIMIT_MARGIN + 1e-9 && dq[i] < 0.0)
                                || (q[i] >= hi - LIMIT_MARGIN - 1e-9 && dq[i] > 0.0))
                    });
                    match newly {
                        Some(i) => locked[i] = true,
                        None => break dq,
                    }
                };
            let largest = dq.amax();
            let dq = if largest > MAX_STEP {
                dq * (MAX_STEP / largest)
            } else {
                dq
            };
            for i in 0..7 {
                let [lo, hi] = self.limits[i];
                q[i] = (q[i] + dq[i]).clamp(lo + LIMIT_MARGIN, hi - LIMIT_MARGIN);
            }
        }
        Ok((q, error))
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

    /// Moves the gripper in a straight line to `target` at `speed` (m/s), then lets the servos
    /// settle; returns the remaining position error of the real gripper, metres.
    pub fn move_to(
        &mut self,
        sim: &Simulator,
        target: Vector3<f64>,
        speed: f64,
    ) -> Result<f64, SimError> {
        self.move_to_watched(sim, target, speed, &mut |_| Ok(ControlFlow::Continue(())))
            .map(|(error, _)| error)
    }

    /// [`ArmControl::move_to`], calling `watch` after every control tick (20 ms of simulated
    /// time): what a camera filming the motion needs. `watch` may stop the motion where it is
    /// (`Break`, returned with the error from the target then).
    pub fn move_to_watched(
        &mut self,
        sim: &Simulator,
        target: Vector3<f64>,
        speed: f64,
        watch: &mut dyn FnMut(&Simulator) -> Result<ControlFlow<()>, SimError>,
    ) -> Result<(f64, ControlFlow<()>), SimError> {
        let (p, _) = sim.grip_pose()?;
        let start = Vector3::from(p);
        let distance = (target - start).norm();
        let tick_secs = TICK as f64 * 0.002;
        let ticks = ((distance / speed.max(1e-3)) / tick_secs).ceil().max(1.0) as usize;
        for k in 1..=ticks {
            let along = start + (target - start) * (k as f64 / ticks as f64);
            let (q, _) = self.solve(sim, &along, self.command, 15)?;
            for (c, q) in self.command.iter_mut().zip(q.iter()) {
                *c += (q - *c).clamp(-MAX_TICK_STEP, MAX_TICK_STEP);
            }
            sim.set_arm_targets(&self.command)?;
            sim.step(TICK)?;
            if watch(sim)?.is_break() {
                let (p, _) = sim.grip_pose()?;
                return Ok(((target - Vector3::from(p)).norm(), ControlFlow::Break(())));
            }
        }
        let (goal, _) = self.solve(sim, &target, self.command, 200)?;
        let mut error = f64::INFINITY;
        for _ in 0..150 {
            for (c, g) in self.command.iter_mut().zip(goal.iter()) {
                *c += (g - *c).clamp(-MAX_TICK_STEP, MAX_TICK_STEP);
            }
            sim.set_arm_targets(&self.command)?;
            sim.step(TICK)?;
            let stop = watch(sim)?;
            let (p, _) = sim.grip_pose()?;
            error = (target - Vector3::from(p)).norm();
            if stop.is_break() {
                return Ok((error, stop));
            }
            if error < 0.004 {
                break;
            }
        }
        Ok((error, ControlFlow::Continue(())))
    }
}
