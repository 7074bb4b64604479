//! Kinematics of a serial chain of 1 to `MAX_DOF` revolute or prismatic joints, in the
//! URDF convention: each joint has a fixed origin (a pose in the frame of the link before
//! it) and a unit axis in its own frame. A standard Denavit-Hartenberg table is one way
//! to build the same [`Chain`] ([`Chain::from_dh`]); a URDF file is another (`config`),
//! so nothing downstream depends on where a model came from.
//!
//! Conventions:
//! - joint `i` (0-based) moves about (revolute) or along (prismatic) its axis; the frames
//!   of the links between servo joints, fixed URDF joints included, are folded into the
//!   next joint's origin, and those after the last servo joint into the tip transform;
//! - standard (distal) DH rows `A_i = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`
//!   become joint `i` about `z_{i-1}`, the rest of row `i` folded into joint `i+1`'s origin;
//! - every vector returned here is expressed in the **base frame** (the base link's frame
//!   for a URDF) unless a name says otherwise; lengths in m, angles in rad;
//! - the Jacobian is the geometric one of the **tool point** (the tip link's origin plus
//!   the configured tool offset), rows `[vx vy vz wx wy wz]`, so `V = J * qdot`; a
//!   revolute column is `[a x (p_tool - p_joint); a]`, a prismatic one `[a; 0]`.
//!
//! Every joint's axis is stored as the local z axis: at build time each origin is
//! post-multiplied by a fixed rotation taking z onto the axis (and the next origin
//! pre-multiplied by its inverse), so the per-tick work is a rotation about z, two
//! columns' worth of arithmetic, whatever the model's axes.
//!
//! Invariant: nothing here allocates, reads a clock or does I/O (building a chain is done
//! once, at configuration time). All sizes are fixed (`MAX_DOF` columns); columns and
//! entries past `dof` are zero.

mod chain;
mod dh;
pub mod irb1400;
pub mod jerk;
pub mod limits;
mod rotations;

pub use chain::{Chain, ChainError, ChainFrames, JointKind, JointSpec, MovingFrames};
pub use dh::DhJoint;
pub use rotations::{
    product_vee_trace, quaternion_matrix, rotation_between, rotation_vector, shift_reference_point, skew,
    tool_twist_to_base,
};

use nalgebra::{SMatrix, SVector, Vector6};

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

/// Builds a `JointVec` from a slice of at most `MAX_DOF` values (rest zero).
pub fn joint_vec(values: &[f64]) -> JointVec {
    let mut q = JointVec::zeros();
    for (dst, src) in q.iter_mut().zip(values) {
        *dst = *src;
    }
    q
}
