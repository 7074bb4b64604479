//! The general serial chain: joint origins and axes (each axis stored as local z), the
//! walk that gives every frame, the geometric Jacobian of the tool point, and the
//! velocity and force propagation recursions that check it independently.

use super::{Jacobian, JointVec, MAX_DOF, Twist, Wrench};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// What a joint does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Turns about its axis (rad). URDF `revolute` and `continuous` (a continuous joint is a
    /// revolute joint without position bounds; the bounds live in `limits`).
    Revolute,
    /// Slides along its axis (m).
    Prismatic,
}

impl JointKind {
    /// The URDF's word for it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Prismatic => "prismatic",
        }
    }
}

/// One joint as a model describes it (URDF `<joint>`): where its frame sits in the frame
/// of the link before it, and its axis in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSpec {
    /// Pose of the joint frame in the previous link's frame (URDF `<origin xyz rpy>`, with
    /// any fixed joints before it already composed in).
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame (URDF `<axis xyz>`).
    pub axis: Vector3<f64>,
    pub kind: JointKind,
}

/// Error building a chain: its length, or an axis that is not a direction (values are
/// otherwise checked by `config`, which names the file and element).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ChainError {
    #[error("a chain needs 1 to {MAX_DOF} joints, got {0}")]
    BadLength(usize),
    #[error("joint {0}'s axis is zero or not finite")]
    BadAxis(usize),
}

/// Frames of one configuration, computed once and shared by FK, J and the propagations.
///
/// Only what the Jacobian needs per joint (its axis and a point on it) is kept: 48 bytes a
/// joint instead of a whole frame.
#[derive(Clone, Copy, Debug)]
pub struct ChainFrames {
    /// `axis[i]`: unit axis of joint `i` in the base frame.
    pub axis: [Vector3<f64>; MAX_DOF],
    /// `point[i]`: the origin of joint `i`'s frame (a point on its axis), base frame.
    pub point: [Vector3<f64>; MAX_DOF],
    /// The tip link's frame (the flange) in the base frame.
    pub flange_rot: Matrix3<f64>,
    pub flange: Vector3<f64>,
    /// Tool frame in the base frame.
    pub tool_rot: Matrix3<f64>,
    pub tool_point: Vector3<f64>,
}

/// The moving frame of every joint at one configuration, and the tool point (base frame).
#[derive(Clone, Copy, Debug)]
pub struct MovingFrames {
    /// `rot[i]`: joint `i`'s moving frame; its z column is the joint axis.
    pub rot: [Matrix3<f64>; MAX_DOF],
    /// `pos[i]`: its origin (a point on the axis).
    pub pos: [Vector3<f64>; MAX_DOF],
    pub tool_point: Vector3<f64>,
}

/// A rigid transform as a rotation matrix and a translation: the form every tick
/// multiplies with (exact and cheaper than a quaternion for repeated vector products).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rigid {
    rot: Matrix3<f64>,
    trans: Vector3<f64>,
}

impl Rigid {
    fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            trans: Vector3::zeros(),
        }
    }
    fn from_iso(iso: &Isometry3<f64>) -> Self {
        Self {
            rot: iso.rotation.to_rotation_matrix().into_inner(),
            trans: iso.translation.vector,
        }
    }
    fn rotate_first(rot: &Matrix3<f64>, next: &Rigid) -> Rigid {
        Rigid {
            rot: rot * next.rot,
            trans: rot * next.trans,
        }
    }
}

/// The isometry of a rotation matrix and a translation.
pub(super) fn pose(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(*r);
    Isometry3::from_parts(Translation3::from(*p), UnitQuaternion::from_rotation_matrix(&rot))
}

/// A rotation whose z column is the unit vector `a`. Exact (entries 0 and +-1) when `a` is
/// a signed coordinate axis, which is what almost every model uses.
fn frame_with_z(a: &Vector3<f64>) -> Matrix3<f64> {
    let e = [Vector3::x(), Vector3::y(), Vector3::z()];
    for (k, ek) in e.iter().enumerate() {
        for sign in [1.0, -1.0] {
            if *a == ek * sign {
                // x' and y' from the cyclic successors, so that x' x y' = a exactly.
                let (x, y) = (e[(k + 1) % 3] * sign, e[(k + 2) % 3]);
                return Matrix3::from_columns(&[x, y, *a]);
            }
        }
    }
    // The coordinate axis least aligned with `a`, made orthogonal to it.
    let k = (0..3)
        .min_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs()))
        .unwrap_or(0);
    let x = (e[k] - a * a[k]).normalize();
    let y = a.cross(&x);
    Matrix3::from_columns(&[x, y, *a])
}

/// A rotation matrix within `tol` (entrywise) of a signed permutation: which column of
/// the identity each column is and its sign. Quarter turns are what almost every model's
/// fixed rotations are (rpy of +-pi/2, DH alphas of +-90 deg), but `cos(pi/2)` is 6e-17,
/// not 0: they are made exact, a change of the model below 1e-14, and a frame product
/// with one is then a column shuffle instead of 27 multiplications.
fn as_signed_perm(m: &Matrix3<f64>, tol: f64) -> Option<SignedPerm> {
    let mut cols = [(0usize, 0.0f64); 3];
    for (k, col) in cols.iter_mut().enumerate() {
        let c = m.column(k);
        let mut found = None;
        for r in 0..3 {
            if (c[r].abs() - 1.0).abs() <= tol && (0..3).all(|o| o == r || c[o].abs() <= tol) {
                found = Some((r, c[r].signum()));
            }
        }
        *col = found?;
    }
    let mut used = [false; 3];
    for (r, _) in cols {
        if used[r] {
            return None;
        }
        used[r] = true;
    }
    Some(SignedPerm { cols })
}

/// Column `k` of the rotation is `sign * e_row`: `cols[k] = (row, sign)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SignedPerm {
    cols: [(usize, f64); 3],
}

impl SignedPerm {
    fn matrix(&self) -> Matrix3<f64> {
        let mut m = Matrix3::zeros();
        for (k, (r, sign)) in self.cols.iter().enumerate() {
            m[(*r, k)] = *sign;
        }
        m
    }
}

/// How a fixed rotation is applied per tick: the two quarter turns about x that DH alphas
/// and URDF rpy of +-pi/2 give as fixed patterns (the frame's columns stay in registers),
/// other signed permutations as a column shuffle, anything else as a matrix product.
#[derive(Clone, Copy, Debug, PartialEq)]
enum FixedRot {
    Identity,
    /// Rx(+90 deg): columns (c0, c2, -c1).
    XPlus90,
    /// Rx(-90 deg): columns (c0, -c2, c1).
    XMinus90,
    Perm(SignedPerm),
    General,
}

impl FixedRot {
    fn of(m: &Matrix3<f64>) -> (Self, Matrix3<f64>) {
        let Some(p) = as_signed_perm(m, PERM_TOL) else {
            return (Self::General, *m);
        };
        let kind = match p.cols {
            [(0, 1.0), (1, 1.0), (2, 1.0)] => Self::Identity,
            [(0, 1.0), (2, 1.0), (1, -1.0)] => Self::XPlus90,
            [(0, 1.0), (2, -1.0), (1, 1.0)] => Self::XMinus90,
            _ => Self::Perm(p),
        };
        (kind, p.matrix())
    }
}

/// Entrywise tolerance for treating a fixed rotation as an exact quarter-turn product.
const PERM_TOL: f64 = 1e-14;

/// A serial chain plus a fixed tool transform on its tip link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chain {
    /// `fixed[i]`: pose of joint `i`'s canonical frame (z = the joint axis) in the moving
    /// frame of joint `i - 1` (or the base, for `i = 0`).
    fixed: [Rigid; MAX_DOF],
    /// How `fixed[i].rot` is applied (quarter turns exactly, as column patterns).
    fixed_kind: [FixedRot; MAX_DOF],
    kinds: [JointKind; MAX_DOF],
    dof: usize,
    /// Pose of the tip link (the flange) in the last joint's moving frame.
    tip: Rigid,
    /// The joints as given, for reports and for re-export.
    specs: [JointSpec; MAX_DOF],
    tip_spec: Isometry3<f64>,
    /// Tool frame in the tip link's frame. Identity: tool point = flange.
    tool: Isometry3<f64>,
    tool_rigid: Rigid,
    /// The tool frame in the last joint's moving frame (`tip` then `tool`), precomputed:
    /// the servo step needs the tool point, not the flange.
    tool_in_last: Rigid,
}

impl Chain {
    /// A chain from joint specifications (base to tip), the tip link's pose in the last
    /// joint's frame, and the tool in the tip link's frame. Axes are normalised.
    pub fn new(joints: &[JointSpec], tip: Isometry3<f64>, tool: Isometry3<f64>) -> Result<Self, ChainError> {
        if joints.is_empty() || joints.len() > MAX_DOF {
            return Err(ChainError::BadLength(joints.len()));
        }
        let mut fixed = [Rigid::identity(); MAX_DOF];
        let mut fixed_kind = [FixedRot::Identity; MAX_DOF];
        let mut specs = [JointSpec {
            origin: Isometry3::identity(),
            axis: Vector3::z(),
            kind: JointKind::Revolute,
        }; MAX_DOF];
        let mut kinds = [JointKind::Revolute; MAX_DOF];
        // The inverse of the previous joint's canonicalising rotation, applied first.
        let mut pending = Matrix3::identity();
        for (i, j) in joints.iter().enumerate() {
            let norm = j.axis.norm();
            if !(norm.is_finite() && norm > 0.0) {
                return Err(ChainError::BadAxis(i));
            }
            // Exactly unit axes stay bit-identical (so coordinate axes stay exact).
            let axis = if norm == 1.0 { j.axis } else { j.axis / norm };
            let c = frame_with_z(&axis);
            let origin = Rigid::rotate_first(&pending, &Rigid::from_iso(&j.origin));
            fixed[i] = Rigid {
                rot: origin.rot * c,
                trans: origin.trans,
            };
            (fixed_kind[i], fixed[i].rot) = FixedRot::of(&fixed[i].rot);
            pending = c.transpose();
            kinds[i] = j.kind;
            specs[i] = JointSpec { axis, ..*j };
        }
        let tip_spec = tip;
        let mut tip = Rigid::rotate_first(&pending, &Rigid::from_iso(&tip));
        if let Some(p) = as_signed_perm(&tip.rot, PERM_TOL) {
            tip.rot = p.matrix();
        }
        Ok(Self {
            fixed,
            fixed_kind,
            kinds,
            dof: joints.len(),
            tip,
            specs,
            tip_spec,
            tool,
            tool_rigid: Rigid::from_iso(&tool),
            tool_in_last: Rigid {
                rot: tip.rot * Rigid::from_iso(&tool).rot,
                trans: tip.trans + tip.rot * Rigid::from_iso(&tool).trans,
            },
        })
    }

    pub fn dof(&self) -> usize {
        self.dof
    }

    /// An upper bound on how far the tool point can be from the base origin (m): the sum
    /// of every link offset, the tip's and the tool's, plus each prismatic joint's largest
    /// extension within `[lower, upper]`.
    pub fn reach(&self, lower: &JointVec, upper: &JointVec) -> f64 {
        let mut r = self.tip_spec.translation.vector.norm() + self.tool.translation.vector.norm();
        for (i, j) in self.joints().iter().enumerate() {
            r += j.origin.translation.vector.norm();
            if j.kind == JointKind::Prismatic {
                r += lower[i].abs().max(upper[i].abs());
            }
        }
        r
    }

    /// The joints as given (origins, axes normalised, kinds).
    pub fn joints(&self) -> &[JointSpec] {
        &self.specs[..self.dof]
    }

    /// Pose of the tip link (the flange) in the last joint's frame.
    pub fn tip(&self) -> &Isometry3<f64> {
        &self.tip_spec
    }

    pub fn kind(&self, i: usize) -> JointKind {
        self.kinds[i]
    }

    /// Tool frame in the tip link's (the flange's) frame.
    pub fn tool(&self) -> &Isometry3<f64> {
        &self.tool
    }

    /// The Jacobian at `q` written into the first `dof` columns of `j` (the rest untouched),
    /// and, when `need_pose`, the tool's pose (rotation, tool point; base frame): `frames`
    /// and `jacobian_from_frames` fused, for the servo step, so no 576-byte frame record is
    /// returned and copied per tick.
    #[inline]
    pub fn jacobian_into(
        &self,
        q: &JointVec,
        j: &mut Jacobian,
        need_pose: bool,
    ) -> Option<(Matrix3<f64>, Vector3<f64>)> {
        // The walk leaves each joint's point in the linear rows and its axis in the angular
        // rows of its column; once the tool point is known, one pass makes them the
        // Jacobian's entries.
        let (rot, pos) = self.walk(q, |i, z, p| {
            let col = &mut j.as_mut_slice()[6 * i..6 * i + 6];
            col.copy_from_slice(&[p[0], p[1], p[2], z[0], z[1], z[2]]);
        });
        let tool_point = pos + rot * self.tool_in_last.trans;
        for i in 0..self.dof {
            let col = &mut j.as_mut_slice()[6 * i..6 * i + 6];
            let z = Vector3::new(col[3], col[4], col[5]);
            let p = Vector3::new(col[0], col[1], col[2]);
            let (lin, ang) = self.column(i, &z, &p, &tool_point);
            col.copy_from_slice(&[lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]);
        }
        need_pose.then(|| (rot * self.tool_in_last.rot, tool_point))
    }

    /// All frames of configuration `q` in the base frame.
    #[inline(always)]
    pub fn frames(&self, q: &JointVec) -> ChainFrames {
        let mut axis = [Vector3::zeros(); MAX_DOF];
        let mut point = [Vector3::zeros(); MAX_DOF];
        let (rot, pos) = self.walk(q, |i, z, p| {
            axis[i] = Vector3::from(*z);
            point[i] = Vector3::from(*p);
        });
        let (flange_rot, flange) = (rot * self.tip.rot, pos + rot * self.tip.trans);
        ChainFrames {
            axis,
            point,
            flange_rot,
            flange,
            tool_rot: flange_rot * self.tool_rigid.rot,
            tool_point: flange + flange_rot * self.tool_rigid.trans,
        }
    }

    /// The chain walked base to tip at `q`: `at_joint(i, axis, point)` for each joint (its
    /// axis and a point on it, base frame); returns the last joint's moving frame. The
    /// running frame is three column arrays: plain arithmetic kept in registers.
    #[inline(always)]
    fn walk(
        &self,
        q: &JointVec,
        mut at_joint: impl FnMut(usize, &[f64; 3], &[f64; 3]),
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut c: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut pos = [0.0; 3];
        let mv = |c: &[[f64; 3]; 3], v: &Vector3<f64>| -> [f64; 3] {
            std::array::from_fn(|r| c[0][r] * v[0] + c[1][r] * v[1] + c[2][r] * v[2])
        };
        let neg = |v: [f64; 3]| [-v[0], -v[1], -v[2]];
        for i in 0..self.dof {
            let f = &self.fixed[i];
            let t = mv(&c, &f.trans);
            pos = [pos[0] + t[0], pos[1] + t[1], pos[2] + t[2]];
            c = match &self.fixed_kind[i] {
                FixedRot::Identity => c,
                FixedRot::XPlus90 => [c[0], c[2], neg(c[1])],
                FixedRot::XMinus90 => [c[0], neg(c[2]), c[1]],
                FixedRot::Perm(p) => std::array::from_fn(|k| {
                    let (src, sign) = p.cols[k];
                    let col = c[src];
                    [col[0] * sign, col[1] * sign, col[2] * sign]
                }),
                FixedRot::General => std::array::from_fn(|k| mv(&c, &f.rot.column(k).into_owned())),
            };
            let z = c[2];
            at_joint(i, &z, &pos);
            match self.kinds[i] {
                JointKind::Revolute => {
                    // rot * Rz(q): only the x and y columns change.
                    let (s, co) = q[i].sin_cos();
                    let (x, y) = (c[0], c[1]);
                    c[0] = std::array::from_fn(|r| x[r] * co + y[r] * s);
                    c[1] = std::array::from_fn(|r| y[r] * co - x[r] * s);
                }
                JointKind::Prismatic => {
                    pos = std::array::from_fn(|r| pos[r] + z[r] * q[i]);
                }
            }
        }
        let rot = Matrix3::from_columns(&[Vector3::from(c[0]), Vector3::from(c[1]), Vector3::from(c[2])]);
        (rot, Vector3::from(pos))
    }

    /// Every joint's moving frame at `q` (after its motion; z along its axis, the frame
    /// bodies on the links it moves are fixed in) and the tool point, base frame.
    pub fn moving_frames(&self, q: &JointVec) -> MovingFrames {
        let mut out = MovingFrames {
            rot: [Matrix3::identity(); MAX_DOF],
            pos: [Vector3::zeros(); MAX_DOF],
            tool_point: Vector3::zeros(),
        };
        let (mut rot, mut pos) = (Matrix3::identity(), Vector3::zeros());
        for i in 0..self.dof {
            let f = &self.fixed[i];
            pos += rot * f.trans;
            rot *= f.rot;
            match self.kinds[i] {
                JointKind::Revolute => {
                    let (s, c) = q[i].sin_cos();
                    let (x, y) = (rot.column(0).into_owned(), rot.column(1).into_owned());
                    rot.set_column(0, &(x * c + y * s));
                    rot.set_column(1, &(y * c - x * s));
                }
                JointKind::Prismatic => pos += rot.column(2) * q[i],
            }
            out.rot[i] = rot;
            out.pos[i] = pos;
        }
        out.tool_point = pos + rot * self.tool_in_last.trans;
        out
    }

    /// The rotation that takes a vector in joint `i`'s URDF child-link frame into its
    /// moving frame as stored here (z along the axis): bodies given in a URDF link frame
    /// are turned by it once, at load time.
    pub fn link_to_moving(&self, i: usize) -> Matrix3<f64> {
        frame_with_z(&self.specs[i].axis).transpose()
    }

    /// Forward kinematics: the tool frame's rotation and the tool point, base frame.
    pub fn forward(&self, q: &JointVec) -> (Matrix3<f64>, Vector3<f64>) {
        let f = self.frames(q);
        (f.tool_rot, f.tool_point)
    }

    /// Geometric Jacobian from precomputed frames.
    #[inline]
    pub fn jacobian_from_frames(&self, f: &ChainFrames) -> Jacobian {
        let mut j = Jacobian::zeros();
        for i in 0..self.dof {
            let (lin, ang) = self.column(i, &f.axis[i], &f.point[i], &f.tool_point);
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        j
    }

    /// Column `i` of the Jacobian, (linear, angular) rows, from joint `i`'s axis and a point
    /// on it and the tool point (base frame): `[a x (p_tool - p); a]` revolute, `[a; 0]`
    /// prismatic. The one place the formula is written.
    #[inline(always)]
    fn column(
        &self,
        i: usize,
        z: &Vector3<f64>,
        p: &Vector3<f64>,
        tool_point: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        match self.kinds[i] {
            JointKind::Revolute => (z.cross(&(tool_point - p)), *z),
            JointKind::Prismatic => (*z, Vector3::zeros()),
        }
    }

    /// Geometric Jacobian of the tool point in the base frame.
    pub fn jacobian(&self, q: &JointVec) -> Jacobian {
        self.jacobian_from_frames(&self.frames(q))
    }

    /// Static map from a tool wrench (force at the tool point and moment about it, base
    /// frame) to the joint torques (N m) or forces (N) that hold it: `tau = J^T F`.
    pub fn joint_torques(&self, q: &JointVec, wrench: &Wrench) -> JointVec {
        self.jacobian(q).transpose() * wrench
    }

    /// Link-to-link velocity propagation, outward from a base at rest, in each link's own
    /// frame (the recursion of Craig's eqs. 5.45-5.48, for revolute and prismatic joints).
    /// Returns the tool-point twist in the base frame. An independent check of
    /// `jacobian`: the result equals `J * qdot`.
    pub fn propagate_velocity(&self, q: &JointVec, qdot: &JointVec) -> Twist {
        let mut w = Vector3::zeros(); // angular velocity of the current frame, in it
        let mut v = Vector3::zeros(); // linear velocity of its origin, in it
        let mut r_base = Matrix3::identity();
        let z = Vector3::z();
        let to_child = |w: &Vector3<f64>, v: &Vector3<f64>, f: &Rigid| {
            let r_t = f.rot.transpose();
            (r_t * w, r_t * (v + w.cross(&f.trans)))
        };
        for i in 0..self.dof {
            let f = &self.fixed[i];
            (w, v) = to_child(&w, &v, f);
            r_base *= f.rot;
            match self.kinds[i] {
                JointKind::Revolute => {
                    w += qdot[i] * z;
                    let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), q[i]).into_inner();
                    (w, v) = (rz.transpose() * w, rz.transpose() * v);
                    r_base *= rz;
                }
                JointKind::Prismatic => {
                    // The moving frame sits q along z and slides at qdot.
                    v += qdot[i] * z + w.cross(&(q[i] * z));
                }
            }
        }
        (w, v) = to_child(&w, &v, &self.tip);
        r_base *= self.tip.rot;
        (w, v) = to_child(&w, &v, &self.tool_rigid);
        r_base *= self.tool_rigid.rot;
        let (v_base, w_base) = (r_base * v, r_base * w);
        Twist::new(v_base.x, v_base.y, v_base.z, w_base.x, w_base.y, w_base.z)
    }

    /// Static force propagation (Craig's eqs. 5.80-5.82), inward from a tool wrench (base
    /// frame, moment about the tool point). Returns the joint torques or forces, `J^T F`.
    pub fn propagate_wrench(&self, q: &JointVec, wrench: &Wrench) -> JointVec {
        let frames = self.frames(q);
        // The wrench in the tool frame, at the tool point.
        let r_tool = frames.tool_rot.transpose();
        let mut f = r_tool * Vector3::new(wrench[0], wrench[1], wrench[2]);
        let mut n = r_tool * Vector3::new(wrench[3], wrench[4], wrench[5]);
        // From a child frame to its parent: f_p = R f_c, n_p = R n_c + p x f_p.
        let to_parent = |f: &Vector3<f64>, n: &Vector3<f64>, t: &Rigid| {
            let fp = t.rot * f;
            (fp, t.rot * n + t.trans.cross(&fp))
        };
        (f, n) = to_parent(&f, &n, &self.tool_rigid);
        (f, n) = to_parent(&f, &n, &self.tip);
        let mut tau = JointVec::zeros();
        for i in (0..self.dof).rev() {
            match self.kinds[i] {
                JointKind::Revolute => {
                    let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), q[i]).into_inner();
                    (f, n) = (rz * f, rz * n);
                    tau[i] = n.z;
                }
                JointKind::Prismatic => {
                    let p = q[i] * Vector3::z();
                    n += p.cross(&f);
                    tau[i] = f.z;
                }
            }
            (f, n) = to_parent(&f, &n, &self.fixed[i]);
        }
        tau
    }
}
