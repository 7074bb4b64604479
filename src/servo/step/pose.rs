//! Pose tracking: a target pose of the tool becomes a twist each tick (the error
//! through gains and caps, with the target's own velocity as a feedforward), and the
//! target's velocity is estimated from consecutive targets.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use super::{Command, Servo};
use crate::contract::StatusCode;
use crate::kinematics::{Twist, product_vee_trace, rotation_between};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// How far the tool is from a pose target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseError {
    /// The distance from the tool point to the target (m).
    pub linear: f64,
    /// The rotation angle from the tool orientation to the target's (rad).
    pub angular: f64,
}

/// The pose feedforward's low-pass time constant (s): about one frame of a 30 Hz camera.
const TARGET_VELOCITY_TAU: f64 = 0.033;

impl Servo {
    /// Updates the target velocity estimate from a new pose target: the difference to the
    /// previous target over their stamps, through a first-order low-pass in time (time
    /// constant `TARGET_VELOCITY_TAU`, so each sample weighs `dt / (dt + tau)`: at a
    /// camera's 30 Hz, one half; two targets 1 ms apart with independent noise cannot
    /// swing the estimate by `noise / 1 ms`, only by `noise / (1 ms + tau)`). A target after
    /// a gap longer than the command timeout (or the first one) starts from zero.
    pub(super) fn note_target(&mut self, cmd: &Command) {
        let Command::Pose {
            stamp_ns,
            position,
            orientation,
            ..
        } = *cmd
        else {
            return;
        };
        match self.last_target {
            Some((t, p, r)) if stamp_ns > t && stamp_ns - t <= self.command_timeout_ns => {
                let dt = (stamp_ns - t) as f64 * 1e-9;
                let v = (position - p) / dt;
                // Consecutive targets differ by a small rotation: its rotation vector to
                // first order, `vee(D - D^T) / 2` of `D = R_new R_old^T` (sin(angle) times
                // the axis; 4e-4 relative error at 0.05 rad), without an acos; a jump is a
                // bad velocity sample either way, which the low-pass and the speed caps bound.
                let (sin_axis, _) = product_vee_trace(orientation.matrix(), r.matrix());
                let w = sin_axis * (1.0 / dt);
                let gain = dt / (dt + TARGET_VELOCITY_TAU);
                let (fv, fw) = &mut self.target_velocity;
                *fv += (v - *fv) * gain;
                *fw += (w - *fw) * gain;
            }
            Some((t, ..)) if stamp_ns <= t => return,
            _ => self.target_velocity = (Vector3::zeros(), Vector3::zeros()),
        }
        self.last_target = Some((stamp_ns, position, orientation));
    }
}

/// The twist (base frame, tool point) that moves the tool toward the target pose, and the
/// pose error (m, rad): proportional to the position error and to the rotation error as
/// axis-angle, each capped (`servo.pose`), so the speed falls with the error and the tool
/// arrives without overshoot. Flags ARRIVED within the tolerances. `tool` is the tool's
/// (rotation, point), `target` the pose command's (position, orientation, stamp), all in the
/// base frame; `target_velocity` the feedforward's estimate (m/s, rad/s, base frame).
#[inline(always)]
pub fn pose_twist(
    p: &crate::config::PoseSettings,
    target_velocity: &(Vector3<f64>, Vector3<f64>),
    tool: &(Matrix3<f64>, Vector3<f64>),
    target: (&Vector3<f64>, &Rotation3<f64>, u64),
    now_ns: u64,
    flags: &mut u32,
) -> (Twist, PoseError) {
    let (tool_rot, tool_point) = tool;
    let (position, orientation, stamp_ns) = target;
    // With the feedforward, the target where it is now (moved on by its velocity since
    // its stamp), not where it was.
    let (ff_v, ff_w) = if p.feedforward {
        *target_velocity
    } else {
        (Vector3::zeros(), Vector3::zeros())
    };
    let age = now_ns.saturating_sub(stamp_ns) as f64 * 1e-9;
    let e_lin = position + ff_v * age - tool_point;
    // The orientation moved on to first order (`w age` is at most the angular speed cap
    // times the command timeout, and at a camera's 30 Hz about 0.05 rad): the rotation
    // vector of the error plus `w age`, not a composed rotation (two fewer sin/cos).
    let e_rot = rotation_between(orientation.matrix(), tool_rot) + ff_w * age;
    let (d_lin2, d_rot2) = (e_lin.norm_squared(), e_rot.norm_squared());
    if d_lin2 <= p.tolerance_linear * p.tolerance_linear
        && d_rot2 <= p.tolerance_angular * p.tolerance_angular
    {
        *flags |= StatusCode::Arrived.flag();
    }
    // Squared first: the square root and the division only when the cap acts.
    let cap = |v: Vector3<f64>, max: f64| {
        let n2 = v.norm_squared();
        if n2 > max * max { v * (max / n2.sqrt()) } else { v }
    };
    let v = cap(ff_v + e_lin * p.gain_linear, p.max_linear_speed);
    let w = cap(ff_w + e_rot * p.gain_angular, p.max_angular_speed);
    // The error's square roots are off the critical path: only reported.
    (
        Twist::new(v.x, v.y, v.z, w.x, w.y, w.z),
        PoseError {
            linear: d_lin2.sqrt(),
            angular: d_rot2.sqrt(),
        },
    )
}
