//! One configuration, fully analysed: pose, Jacobian, singular values, damping,
//! singularity class, the damped rates for a twist and the torques for a wrench.
//! Used by `servoloop analyze` and by tests; the servo step uses the same functions.
//!
//! Invariant: pure; no clock, no I/O.

use crate::config::{Config, RobotModel};
use crate::kinematics::{Jacobian, JointVec, Twist, Wrench};
use crate::solver::{
    Damping, DlsSolution, SingularityClass, SolveError, solve_svd_task, task_singular_count,
};
use nalgebra::{Matrix3, Vector3};

/// Which singular set `q` is near. Near means `sigma_min < eps` (damping is on). For an
/// IRB 1400-like chain the class is the condition of the text's section 2.4 closest to
/// zero (all measured as lengths, see `Irb1400Params::singularity_distances`); for other
/// chains it is `Unknown`.
pub fn classify(robot: &RobotModel, q: &JointVec, sigma_min: f64, damping: &Damping) -> SingularityClass {
    if sigma_min >= damping.eps {
        return SingularityClass::None;
    }
    let Some(p) = robot.closed_form else {
        return SingularityClass::Unknown;
    };
    let d = p.singularity_distances(q);
    if d.wrist <= d.shoulder && d.wrist <= d.elbow {
        SingularityClass::Wrist
    } else if d.shoulder <= d.elbow {
        SingularityClass::Shoulder
    } else {
        SingularityClass::Elbow
    }
}

/// Everything `servoloop analyze` prints.
#[derive(Clone, Debug)]
pub struct Analysis {
    /// Tool frame orientation in the base frame.
    pub rotation: Matrix3<f64>,
    /// Tool point in the base frame (m).
    pub position: Vector3<f64>,
    pub jacobian: Jacobian,
    /// Solve of the given twist (or of a zero twist, for the singular values alone).
    pub solution: DlsSolution,
    pub singularity: SingularityClass,
    /// Damped least-squares rates before limits, if a twist was given (rad/s).
    pub dls_rates: Option<JointVec>,
    /// After velocity and position limits (no acceleration limit: no previous command).
    pub joint_rates: Option<JointVec>,
    /// Velocity scale the limits applied.
    pub velocity_scale: Option<f64>,
    /// `J^T F` for the given wrench (N m).
    pub joint_torques: Option<JointVec>,
    /// The null-space task's rates at `q` (rad/s), projected so the tracked twist is
    /// unchanged; `None` when `servo.nullspace` is off.
    pub nullspace_rates: Option<JointVec>,
    /// Dimension of the task's null space: joints minus tracked singular values.
    pub nullspace_dimension: usize,
}

/// Analyses `q` with an optional base-frame twist and wrench.
pub fn analyze(
    config: &Config,
    q: &JointVec,
    twist: Option<&Twist>,
    wrench: Option<&Wrench>,
) -> Result<Analysis, SolveError> {
    let robot = &config.robot();
    let servo = config.servo();
    let n = robot.dof();
    let frames = robot.chain.frames(q);
    let jacobian = robot.chain.jacobian_from_frames(&frames);
    let damping = &servo.damping;
    // The task's Jacobian and twist: the untracked rows of a task mask zeroed.
    let mask = servo.task_mask;
    let tasks = mask.iter().filter(|t| **t).count();
    let j_task = Jacobian::from_fn(|r, c| if mask[r] { jacobian[(r, c)] } else { 0.0 });
    let v = twist.copied().unwrap_or_else(Twist::zeros);
    let v = Twist::from_fn(|i, _| if mask[i] { v[i] } else { 0.0 });
    let solution = solve_svd_task(&j_task, n, tasks, &v, damping)?;
    let singularity = classify(robot, q, solution.sigma_min, damping);
    let ns = &servo.nullspace;
    let nullspace_rates = if ns.is_on() {
        let z = (ns.target - q).component_mul(&ns.weight) * ns.gain;
        Some(z - solve_svd_task(&j_task, n, tasks, &(j_task * z), damping)?.qdot)
    } else {
        None
    };
    let dt = 1.0 / servo.rate_hz;
    let limited = twist.map(|_| {
        let sec = nullspace_rates.unwrap_or_else(JointVec::zeros);
        let share = robot.limits.secondary_share(&solution.qdot, &sec, None, dt, 0.0);
        robot.limits.apply(q, &(solution.qdot + sec * share), None, dt)
    });
    Ok(Analysis {
        rotation: frames.tool_rot,
        position: frames.tool_point,
        jacobian,
        solution,
        singularity,
        dls_rates: twist.map(|_| solution.qdot),
        joint_rates: limited.map(|l| l.qdot),
        velocity_scale: limited.map(|l| l.velocity_scale),
        joint_torques: wrench.map(|w| jacobian.transpose() * w),
        nullspace_rates,
        nullspace_dimension: n - task_singular_count(n, tasks),
    })
}
