//! One configuration, fully analysed: pose, Jacobian, singular values, damping,
//! singularity class, the damped rates for a twist and the torques for a wrench.
//! Used by `servoloop analyze` and by tests; the servo step uses the same functions.
//!
//! Invariant: pure; no clock, no I/O.

use crate::config::{Config, RobotModel};
use crate::kinematics::{Jacobian, JointVec, Twist, Wrench};
use crate::solver::{Damping, DlsSolution, SingularityClass, SolveError, solve_svd};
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
}

/// Analyses `q` with an optional base-frame twist and wrench.
pub fn analyze(
    config: &Config,
    q: &JointVec,
    twist: Option<&Twist>,
    wrench: Option<&Wrench>,
) -> Result<Analysis, SolveError> {
    let robot = &config.robot();
    let frames = robot.chain.frames(q);
    let jacobian = robot.chain.jacobian_from_frames(&frames);
    let damping = &config.servo().damping;
    let v = twist.copied().unwrap_or_else(Twist::zeros);
    let solution = solve_svd(&jacobian, robot.dof(), &v, damping)?;
    let singularity = classify(robot, q, solution.sigma_min, damping);
    let dt = 1.0 / config.servo().rate_hz;
    let limited = twist.map(|_| robot.limits.apply(q, &solution.qdot, None, dt));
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
    })
}
