//! What the command asks for, before any limit: this tick's Jacobian (and the tool's pose
//! when a tool-frame twist or a pose target needs it), the twist of each command kind, the
//! damped least-squares solve of the tracked rows, and the null-space task's rates.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use super::pose::pose_twist;
use super::{Command, Servo};
use crate::config::SolverKind;
use crate::contract::{Channel, RejectReason, StatusCode, TwistFrame};
use crate::kinematics::{JointVec, Twist, shift_reference_point, tool_twist_to_base};
use crate::solver::solve_svd_task;
use nalgebra::{Matrix3, Vector3};

/// What the command asks for this tick, before any limit.
pub(super) struct Desired {
    /// The damped solve's rates (or the jog as given).
    pub qdot: JointVec,
    /// `Servo::secondary` holds this tick's null-space rates, to add as far as they fit.
    pub with_secondary: bool,
    /// The Jacobian's smallest singular value (of the tracked rows); -1 when the solve failed.
    pub sigma_min: f64,
    /// The damping the solve used.
    pub damping: f64,
}

impl Servo {
    /// The rates the command asks for before any limit, the null-space task's projected
    /// rates (when it is on and a twist is in force), sigma_min and the damping used: the
    /// damped solve of the twist (tool-frame twists rotated with this tick's FK; the
    /// untracked rows of a task mask zeroed), or the jog as given. Sets `self.jacobian`.
    /// Inlined: it is the body of the hot path, split out for reading only.
    #[inline(always)]
    pub(super) fn desired_rates(
        &mut self,
        q: &JointVec,
        command_expired: bool,
        now_ns: u64,
        flags: &mut u32,
    ) -> Desired {
        let n = self.robot.dof();
        let tool_frame_twist = matches!(
            self.command,
            Command::Twist {
                frame: TwistFrame::Tool,
                ..
            }
        );
        let pose_command = matches!(self.command, Command::Pose { .. });
        let tool_pose = self.update_jacobian(q, (tool_frame_twist || pose_command) && !command_expired);
        let tool_rot = tool_pose.as_ref().map(|(r, _)| r);
        let mask = self.settings.task_mask;
        if self.masked {
            for (r, tracked) in mask.iter().enumerate() {
                if !tracked {
                    self.jacobian.row_mut(r).fill(0.0);
                }
            }
        }
        let (twist, desired_jog) = match &self.command {
            Command::None => {
                *flags |= StatusCode::NoCommand.flag();
                (Twist::zeros(), None)
            }
            _ if command_expired => {
                *flags |= StatusCode::CommandTimeout.flag();
                (Twist::zeros(), None)
            }
            Command::Twist { frame, twist, .. } => match (frame, tool_rot) {
                (TwistFrame::Tool, Some(r)) => (tool_twist_to_base(r, twist), None),
                _ => (*twist, None),
            },
            Command::Jog { qdot, .. } => (Twist::zeros(), Some(*qdot)),
            Command::Pose {
                position,
                orientation,
                stamp_ns,
                ..
            } => match &tool_pose {
                Some(tool) => {
                    let (twist, error) = pose_twist(
                        &self.settings.pose,
                        &self.target_velocity,
                        tool,
                        (position, orientation, *stamp_ns),
                        now_ns,
                        flags,
                    );
                    self.pose_error = Some(error);
                    (twist, None)
                }
                None => (Twist::zeros(), None),
            },
        };
        // The secondary task moves the arm only while a twist is being tracked: with no
        // command, a jog or a timeout the arm holds still.
        let ns = &self.settings.nullspace;
        let z = (ns.is_on() && !command_expired && self.tracks_twist())
            .then(|| (ns.target - q).component_mul(&ns.weight) * ns.gain);
        // The solve runs every tick: sigma_min is reported whatever the command.
        let damping = self.settings.damping;
        let j = &self.jacobian;
        let solved = match self.settings.solver {
            SolverKind::Reference => {
                let tasks = mask.iter().filter(|t| **t).count();
                let v = Twist::from_fn(|i, _| if mask[i] { twist[i] } else { 0.0 });
                solve_svd_task(j, n, tasks, &v, &damping).and_then(|s| {
                    if let Some(z) = &z {
                        self.secondary = z - solve_svd_task(j, n, tasks, &(j * z), &damping)?.qdot;
                    }
                    Ok((s.qdot, s.sigma_min, s.damping))
                })
            }
            SolverKind::Fast => {
                let s = self.fast.solve_masked(j, n, &mask, &twist, &damping, z.as_ref());
                if z.is_some() {
                    self.secondary = self.fast.secondary;
                }
                s.map(|s| (s.qdot, s.sigma_min, s.damping))
            }
        };
        let desired = |qdot, with_secondary, sigma_min, damping| Desired {
            qdot,
            with_secondary,
            sigma_min,
            damping,
        };
        match (solved, desired_jog) {
            (Ok((qdot, sigma, lambda)), None) => desired(qdot, z.is_some(), sigma, lambda),
            (Ok((_, sigma, _)), Some(jog)) => desired(jog, false, sigma, 0.0),
            // A non-finite Jacobian or a non-convergent SVD: hold still, say why.
            (Err(_), _) => {
                *flags |= StatusCode::InvalidInput.flag();
                self.counters.solve_failures += 1;
                self.last_reject = Some((Channel::JointState, RejectReason::NonFiniteJacobian));
                desired(JointVec::zeros(), false, -1.0, 0.0)
            }
        }
    }

    /// A twist is being tracked: a twist command, or a pose command (which becomes one).
    pub(super) fn tracks_twist(&self) -> bool {
        matches!(self.command, Command::Twist { .. } | Command::Pose { .. })
    }

    /// Sets `self.jacobian` to the Jacobian at `q` (base frame, tool point) and returns,
    /// when `need_pose`, the tool's pose (rotation, tool point; base frame). The fast solver uses the closed form when the
    /// robot has one and computes FK only when it must (a tool offset, or a tool-frame
    /// twist); the reference, and every robot without a closed form, use the general
    /// chain (the Jacobian written in place during the walk). In place because the
    /// Jacobian is 384 bytes: returning it costs a memcpy call per tick.
    fn update_jacobian(&mut self, q: &JointVec, need_pose: bool) -> Option<(Matrix3<f64>, Vector3<f64>)> {
        let j = &mut self.jacobian;
        match (self.settings.solver, self.robot.closed_form) {
            (SolverKind::Fast, Some(cf)) => {
                cf.fill_padded(q, j);
                if !self.tool_offset && !need_pose {
                    return None;
                }
                if !self.tool_offset {
                    // The tool point is the flange: its pose comes off the Jacobian (a few
                    // cross products), no chain walk.
                    let (rot, point) = cf.flange_pose(q, j);
                    let rot = match &self.tool_rotation {
                        Some(r) => rot * r,
                        None => rot,
                    };
                    return Some((rot, point));
                }
                let f = self.robot.chain.frames(q);
                *j = shift_reference_point(j, &(f.tool_point - f.flange));
                Some((f.tool_rot, f.tool_point))
            }
            _ => self.robot.chain.jacobian_into(q, j, need_pose),
        }
    }
}
