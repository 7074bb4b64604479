//! The standard (distal) Denavit-Hartenberg convention, `A_i = Rz(q_i + offset_i) Tz(d_i)
//! Tx(a_i) Rx(alpha_i)`, as one way to build a [`Chain`]: joint `i` turns about `z_{i-1}`,
//! and the rest of row `i` is folded into joint `i+1`'s origin.

use super::chain::pose;
use super::{Chain, ChainError, JointKind, JointSpec, MAX_DOF};
use nalgebra::{Isometry3, Matrix3, Vector3};

/// One row of a standard DH table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhJoint {
    /// Link length along x_i (m).
    pub a: f64,
    /// Link twist about x_i (rad).
    pub alpha: f64,
    /// Link offset along z_{i-1} (m).
    pub d: f64,
    /// Constant added to the joint angle (rad): the text's "+90 deg" on joint 2.
    pub theta_offset: f64,
}

impl DhJoint {
    /// `A_i(q)` as (rotation, translation): the pose of frame `i` in frame `i-1`.
    pub fn rot_trans(&self, q: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let (st, ct) = (q + self.theta_offset).sin_cos();
        let (sa, ca) = self.alpha.sin_cos();
        #[rustfmt::skip]
        let r = Matrix3::new(
            ct, -st * ca,  st * sa,
            st,  ct * ca, -ct * sa,
            0.0,      sa,       ca,
        );
        (r, Vector3::new(self.a * ct, self.a * st, self.d))
    }

    /// The constant part of the row, `Rz(offset) Tz(d) Tx(a) Rx(alpha)`: `A_i(0)`.
    pub fn fixed_part(&self) -> Isometry3<f64> {
        let (r, p) = self.rot_trans(0.0);
        pose(&r, &p)
    }
}

impl Chain {
    /// The chain of a standard DH table of revolute joints, with a tool on the last frame.
    pub fn from_dh(rows: &[DhJoint], tool: Isometry3<f64>) -> Result<Self, ChainError> {
        if rows.is_empty() || rows.len() > MAX_DOF {
            return Err(ChainError::BadLength(rows.len()));
        }
        let mut joints = [JointSpec {
            origin: Isometry3::identity(),
            axis: Vector3::z(),
            kind: JointKind::Revolute,
        }; MAX_DOF];
        for i in 1..rows.len() {
            joints[i].origin = rows[i - 1].fixed_part();
        }
        let tip = rows[rows.len() - 1].fixed_part();
        Self::new(&joints[..rows.len()], tip, tool)
    }
}
