//! Input validation: every message is checked here before the step uses it; a bad one
//! becomes a [`RejectReason`], never a panic.

use super::{Command, Servo};
use crate::config::InputLimits;
use crate::contract::{
    Channel, JointJogCommand, JointState, MAX_JOINTS, POSE_FRAME_BASE, PoseCommand, RejectReason,
    TwistCommand, TwistFrame,
};
use crate::kinematics::{JointVec, Twist, quaternion_matrix};
use nalgebra::{Rotation3, Vector3};

impl Servo {
    /// The daemon's own checks of a joint configuration and a base-frame twist that a user
    /// typed (`servoloop analyze`): the same rules, the same reasons, so a tool never
    /// computes rates for a message the daemon would reject.
    pub fn check_user_input(
        &self,
        q: &JointVec,
        twist: Option<&Twist>,
    ) -> Result<(), (Channel, RejectReason)> {
        let n = self.robot.dof();
        let js = JointState {
            dof: n as u32,
            position: std::array::from_fn(|i| if i < n { q[i] } else { 0.0 }),
            ..JointState::default()
        };
        self.check_joint_state(&js, 0)
            .map_err(|r| (Channel::JointState, r))?;
        if let Some(t) = twist {
            let cmd = TwistCommand {
                frame: crate::contract::FRAME_BASE,
                linear: [t[0], t[1], t[2]],
                angular: [t[3], t[4], t[5]],
                ..TwistCommand::default()
            };
            self.check_twist(&cmd, 0).map_err(|r| (Channel::Twist, r))?;
        }
        Ok(())
    }

    pub(super) fn check_stamp(&self, stamp_ns: u64, now_ns: u64) -> Result<(), RejectReason> {
        if stamp_ns > now_ns.saturating_add(self.max_future_ns) {
            Err(RejectReason::FutureStamp)
        } else {
            Ok(())
        }
    }

    fn check_dof(&self, dof: u32) -> Result<usize, RejectReason> {
        let n = self.robot.dof();
        if dof as usize == n && n <= MAX_JOINTS {
            Ok(n)
        } else {
            Err(RejectReason::WrongDof)
        }
    }

    /// The step's check of a joint state received at `now_ns`: what a robot adapter
    /// applies before it publishes one, so a state the daemon would reject is refused at
    /// once instead of waiting for an answer that will not come.
    pub fn check_joint_state(&self, js: &JointState, now_ns: u64) -> Result<(), RejectReason> {
        if !js
            .position
            .iter()
            .chain(js.velocity.iter())
            .all(|x| x.is_finite())
        {
            return Err(RejectReason::NonFinite);
        }
        let n = self.check_dof(js.dof)?;
        self.check_stamp(js.stamp_ns, now_ns)?;
        let l = &self.robot.limits;
        let tol = self.settings.input.position_tolerance;
        for i in 0..n {
            let p = js.position[i];
            if p < l.lower[i] - tol || p > l.upper[i] + tol {
                return Err(RejectReason::OutOfRange);
            }
        }
        Ok(())
    }

    pub(super) fn check_twist(&self, t: &TwistCommand, now_ns: u64) -> Result<Command, RejectReason> {
        if !t.linear.iter().chain(t.angular.iter()).all(|x| x.is_finite()) {
            return Err(RejectReason::NonFinite);
        }
        let frame = TwistFrame::from_wire(t.frame).ok_or(RejectReason::BadFrame)?;
        self.check_stamp(t.stamp_ns, now_ns)?;
        let InputLimits {
            max_linear_speed,
            max_angular_speed,
            ..
        } = self.settings.input;
        let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if norm(&t.linear) > max_linear_speed || norm(&t.angular) > max_angular_speed {
            return Err(RejectReason::OutOfRange);
        }
        let twist = Twist::new(
            t.linear[0],
            t.linear[1],
            t.linear[2],
            t.angular[0],
            t.angular[1],
            t.angular[2],
        );
        Ok(Command::Twist {
            seq: t.seq,
            stamp_ns: t.stamp_ns,
            frame,
            twist,
        })
    }

    pub(super) fn check_pose(&self, p: &PoseCommand, now_ns: u64) -> Result<Command, RejectReason> {
        if !p
            .position
            .iter()
            .chain(p.orientation.iter())
            .all(|x| x.is_finite())
        {
            return Err(RejectReason::NonFinite);
        }
        if p.frame != POSE_FRAME_BASE {
            return Err(RejectReason::BadFrame);
        }
        self.check_stamp(p.stamp_ns, now_ns)?;
        let [x, y, z, w] = p.orientation;
        // |q| within 1e-3 of 1, compared squared (no square root on the hot path).
        const NORM_LO: f64 = (1.0 - 1e-3) * (1.0 - 1e-3);
        const NORM_HI: f64 = (1.0 + 1e-3) * (1.0 + 1e-3);
        let norm2 = w * w + x * x + y * y + z * z;
        if !(NORM_LO..=NORM_HI).contains(&norm2) {
            return Err(RejectReason::BadQuaternion);
        }
        let position = Vector3::from(p.position);
        let reach = self.settings.pose.max_distance;
        if position.norm_squared() > reach * reach {
            return Err(RejectReason::Unreachable);
        }
        Ok(Command::Pose {
            seq: p.seq,
            stamp_ns: p.stamp_ns,
            position,
            orientation: Rotation3::from_matrix_unchecked(quaternion_matrix(w, x, y, z)),
        })
    }

    pub(super) fn check_jog(&self, j: &JointJogCommand, now_ns: u64) -> Result<Command, RejectReason> {
        if !j.velocity.iter().all(|x| x.is_finite()) {
            return Err(RejectReason::NonFinite);
        }
        let n = self.check_dof(j.dof)?;
        self.check_stamp(j.stamp_ns, now_ns)?;
        let l = &self.robot.limits;
        let mut qdot = JointVec::zeros();
        for i in 0..n {
            if j.velocity[i].abs() > l.velocity[i] * self.settings.input.max_jog_factor {
                return Err(RejectReason::OutOfRange);
            }
            qdot[i] = j.velocity[i];
        }
        Ok(Command::Jog {
            seq: j.seq,
            stamp_ns: j.stamp_ns,
            qdot,
        })
    }
}
