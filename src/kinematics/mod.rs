//! Kinematics of a serial chain of revolute joints described by a standard
//! Denavit-Hartenberg table.
//!
//! Conventions (see `docs/` and the reference page `irb1400.md`):
//! - standard (distal) DH: `A_i = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`,
//!   joint `i` turns about `z_{i-1}`;
//! - every vector returned here is expressed in the **base frame** unless a name says
//!   otherwise; lengths in m, angles in rad;
//! - the Jacobian is the geometric one of the **tool point** (the origin of the tool
//!   frame), rows `[vx vy vz wx wy wz]`, so `V = J * qdot`.
//!
//! Invariant: nothing here allocates, reads a clock or does I/O. All sizes are fixed
//! (`MAX_DOF` columns); columns and entries past `dof` are zero.

pub mod irb1400;
pub mod limits;

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Vector3, Vector6};

/// Largest chain the crate supports. Fixed so that every hot-path type lives on the stack.
pub const MAX_DOF: usize = 8;

/// Joint-space vector (positions, rates or torques). Entries past `dof` are zero.
pub type JointVec = SVector<f64, MAX_DOF>;
/// Geometric Jacobian, base frame, tool point. Columns past `dof` are zero.
pub type Jacobian = SMatrix<f64, 6, MAX_DOF>;
/// Twist `[vx vy vz wx wy wz]` (m/s, rad/s) or wrench `[fx fy fz mx my mz]` (N, N m).
pub type Twist = Vector6<f64>;
/// A wrench has the same shape as a twist; the name says which one is meant.
pub type Wrench = Vector6<f64>;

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
}

/// Error building a chain: only its length can be wrong (values are checked by `config`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ChainError {
    #[error("a chain needs 1 to {MAX_DOF} joints, got {0}")]
    BadLength(usize),
}

/// Frames of one configuration, computed once and shared by FK, J and the propagations.
///
/// Rotations are kept as matrices (not quaternions) because every consumer multiplies
/// vectors with them and the matrix form is exact and cheap.
#[derive(Clone, Copy, Debug)]
pub struct ChainFrames {
    /// `rot[i]`, `origin[i]`: frame `i` in the base frame, `i = 0..=dof` (0 is the base).
    pub rot: [Matrix3<f64>; MAX_DOF + 1],
    pub origin: [Vector3<f64>; MAX_DOF + 1],
    /// Tool frame in the base frame.
    pub tool_rot: Matrix3<f64>,
    pub tool_point: Vector3<f64>,
}

/// A serial chain of revolute joints plus a fixed tool transform on the last frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chain {
    joints: [DhJoint; MAX_DOF],
    dof: usize,
    /// Tool frame in the last DH frame (the flange). Identity: tool point = flange.
    tool: Isometry3<f64>,
    /// The tool rotation as a matrix, cached because FK multiplies with it every call.
    tool_rot: Matrix3<f64>,
}

impl Chain {
    pub fn new(joints: &[DhJoint], tool: Isometry3<f64>) -> Result<Self, ChainError> {
        if joints.is_empty() || joints.len() > MAX_DOF {
            return Err(ChainError::BadLength(joints.len()));
        }
        let mut table = [DhJoint {
            a: 0.0,
            alpha: 0.0,
            d: 0.0,
            theta_offset: 0.0,
        }; MAX_DOF];
        table[..joints.len()].copy_from_slice(joints);
        Ok(Self {
            joints: table,
            dof: joints.len(),
            tool,
            tool_rot: tool.rotation.to_rotation_matrix().into_inner(),
        })
    }

    pub fn dof(&self) -> usize {
        self.dof
    }

    pub fn joints(&self) -> &[DhJoint] {
        &self.joints[..self.dof]
    }

    /// Tool frame in the flange frame.
    pub fn tool(&self) -> &Isometry3<f64> {
        &self.tool
    }

    /// All frames of configuration `q` in the base frame.
    pub fn frames(&self, q: &JointVec) -> ChainFrames {
        let mut rot = [Matrix3::identity(); MAX_DOF + 1];
        let mut origin = [Vector3::zeros(); MAX_DOF + 1];
        for i in 0..self.dof {
            let (r, p) = self.joints[i].rot_trans(q[i]);
            origin[i + 1] = origin[i] + rot[i] * p;
            rot[i + 1] = rot[i] * r;
        }
        let flange_rot = rot[self.dof];
        let flange = origin[self.dof];
        ChainFrames {
            rot,
            origin,
            tool_rot: flange_rot * self.tool_rot,
            tool_point: flange + flange_rot * self.tool.translation.vector,
        }
    }

    /// Forward kinematics: the tool frame's rotation and the tool point, base frame.
    pub fn forward(&self, q: &JointVec) -> (Matrix3<f64>, Vector3<f64>) {
        let f = self.frames(q);
        (f.tool_rot, f.tool_point)
    }

    /// Geometric Jacobian from precomputed frames.
    pub fn jacobian_from_frames(&self, f: &ChainFrames) -> Jacobian {
        let mut j = Jacobian::zeros();
        for i in 0..self.dof {
            // Joint i+1 (1-based) turns about z_i; column i.
            let z = f.rot[i].column(2).into_owned();
            let lin = z.cross(&(f.tool_point - f.origin[i]));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// Geometric Jacobian of the tool point in the base frame.
    pub fn jacobian(&self, q: &JointVec) -> Jacobian {
        self.jacobian_from_frames(&self.frames(q))
    }

    /// Static map from a tool wrench (force at the tool point and moment about it, base
    /// frame) to the joint torques that hold it: `tau = J^T F` (text's eqs. 2.56-2.60).
    pub fn joint_torques(&self, q: &JointVec, wrench: &Wrench) -> JointVec {
        self.jacobian(q).transpose() * wrench
    }

    /// Link-to-link velocity propagation (text's eqs. 2.50-2.53), outward from a base at
    /// rest, in each link's own frame. Returns the tool-point twist in the base frame.
    /// An independent check of `jacobian`: the result equals `J * qdot`.
    pub fn propagate_velocity(&self, q: &JointVec, qdot: &JointVec) -> Twist {
        let mut w = Vector3::zeros(); // angular velocity of frame i, in frame i
        let mut v = Vector3::zeros(); // linear velocity of origin i, in frame i
        let z = Vector3::z();
        let mut r_base = Matrix3::identity();
        for i in 0..self.dof {
            let (r, p) = self.joints[i].rot_trans(q[i]);
            // Joint i+1 turns about z of frame i (standard DH index mapping).
            let w_prev_plus = w + qdot[i] * z;
            v = r.transpose() * (v + w_prev_plus.cross(&p));
            w = r.transpose() * w_prev_plus;
            r_base *= r;
        }
        // Rigid tool: no joint, only the lever arm to the tool point.
        let p = self.tool.translation.vector;
        let v_tool = v + w.cross(&p);
        let v_base = r_base * v_tool;
        let w_base = r_base * w;
        Twist::new(v_base.x, v_base.y, v_base.z, w_base.x, w_base.y, w_base.z)
    }

    /// Static force propagation (text's eqs. 2.56-2.60), inward from a tool wrench
    /// (base frame, moment about the tool point). Returns the joint torques, `J^T F`.
    pub fn propagate_wrench(&self, q: &JointVec, wrench: &Wrench) -> JointVec {
        let frames = self.frames(q);
        // Express the wrench in the flange frame and move the moment to the flange origin.
        let r_flange = frames.rot[self.dof];
        let f_base = Vector3::new(wrench[0], wrench[1], wrench[2]);
        let m_base = Vector3::new(wrench[3], wrench[4], wrench[5]);
        let mut f = r_flange.transpose() * f_base;
        let mut n = r_flange.transpose() * m_base + self.tool.translation.vector.cross(&f);
        let mut tau = JointVec::zeros();
        for i in (0..self.dof).rev() {
            let (r, p) = self.joints[i].rot_trans(q[i]);
            // From frame i+1 to frame i: f_i = R f_{i+1}, n_i = R n_{i+1} + p x f_i.
            f = r * f;
            n = r * n + p.cross(&f);
            tau[i] = n.z; // joint i+1 turns about z_i
        }
        tau
    }
}

/// Skew-symmetric matrix `[r]x`, so that `[r]x * w = r x w`.
pub fn skew(r: &Vector3<f64>) -> Matrix3<f64> {
    #[rustfmt::skip]
    let m = Matrix3::new(
        0.0, -r.z,  r.y,
        r.z,  0.0, -r.x,
        -r.y, r.x,  0.0,
    );
    m
}

/// Moves the reference point of a Jacobian: given `J` for point `p` and `r = p' - p`
/// (base frame), returns `J` for point `p'`: `v' = v + w x r = v - [r]x w`.
pub fn shift_reference_point(j: &Jacobian, r: &Vector3<f64>) -> Jacobian {
    let mut out = *j;
    let s = skew(r);
    let lin = j.fixed_rows::<3>(0) - s * j.fixed_rows::<3>(3);
    out.fixed_rows_mut::<3>(0).copy_from(&lin);
    out
}

/// Rotates a twist given in the tool frame into the base frame.
pub fn tool_twist_to_base(tool_rot: &Matrix3<f64>, twist_tool: &Twist) -> Twist {
    let v = tool_rot * twist_tool.fixed_rows::<3>(0);
    let w = tool_rot * twist_tool.fixed_rows::<3>(3);
    Twist::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// Builds a `JointVec` from a slice of at most `MAX_DOF` values (rest zero).
pub fn joint_vec(values: &[f64]) -> JointVec {
    let mut q = JointVec::zeros();
    for (dst, src) in q.iter_mut().zip(values) {
        *dst = *src;
    }
    q
}
