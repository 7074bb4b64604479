//! Rotations and the small frame algebra around them: skew matrices, moving a Jacobian's
//! reference point, rotation vectors (axis times angle) and the error between two
//! rotations, quaternions to matrices, tool-frame twists to the base frame.

use super::{Jacobian, Twist};
use nalgebra::{Matrix3, Vector3};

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

/// The rotation vector (axis times angle, rad) of a rotation matrix `m`: what
/// `Rotation3::scaled_axis` gives, without its `acos` below 8 degrees, where the pose
/// tracking spends its time. There `v = vee(m - m^T) / 2 = sin(angle) axis` and the
/// angle's ratio to its sine is the series `asin(s) / s = 1 + s^2/6 + 3 s^4/40 +
/// 5 s^6/112 + 35 s^8/1152 + ...` in `s = |v| <= 0.14`, whose first omitted term is below
/// 5e-11 of the result (tested against axis times angle over every angle).
pub fn rotation_vector(m: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5;
    let trace = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    small_rotation_vector(&v, trace)
        .unwrap_or_else(|| nalgebra::Rotation3::from_matrix_unchecked(*m).scaled_axis())
}

/// `rotation_vector(a * b^T)` (`a`, `b` rotations): the rotation from `b` to `a` in the
/// frame both are expressed in, the pose error's form. Below 8 degrees it reads the product's
/// antisymmetric part and trace straight off the factors (27 products, the matrix product
/// itself never formed).
#[inline]
pub fn rotation_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Vector3<f64> {
    let (v, trace) = product_vee_trace(a, b);
    small_rotation_vector(&v, trace).unwrap_or_else(|| rotation_vector(&(a * b.transpose())))
}

/// Of `m = a * b^T`: `vee(m - m^T) / 2` (sine of the angle times the axis) and the trace.
#[inline(always)]
pub fn product_vee_trace(a: &Matrix3<f64>, b: &Matrix3<f64>) -> (Vector3<f64>, f64) {
    // m_ij = row i of a . row j of b.
    let dot = |i: usize, j: usize| a[(i, 0)] * b[(j, 0)] + a[(i, 1)] * b[(j, 1)] + a[(i, 2)] * b[(j, 2)];
    let v = Vector3::new(
        dot(2, 1) - dot(1, 2),
        dot(0, 2) - dot(2, 0),
        dot(1, 0) - dot(0, 1),
    ) * 0.5;
    (v, dot(0, 0) + dot(1, 1) + dot(2, 2))
}

/// The series branch of `rotation_vector`: from `v = sin(angle) axis` and the trace, the
/// rotation vector when the angle is below about 8 degrees, else `None`.
#[inline(always)]
fn small_rotation_vector(v: &Vector3<f64>, trace: f64) -> Option<Vector3<f64>> {
    let cos = (trace - 1.0) * 0.5;
    let s2 = v.norm_squared();
    (cos > 0.99 && s2 < 0.02).then(|| {
        let ratio = 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0 + s2 * (35.0 / 1152.0))));
        v * ratio
    })
}

/// The rotation matrix of the unit quaternion `q / |q|` (`q` non-zero): one division,
/// no square root (the products are scaled by `2 / |q|^2`).
pub fn quaternion_matrix(w: f64, x: f64, y: f64, z: f64) -> Matrix3<f64> {
    let s = 2.0 / (w * w + x * x + y * y + z * z);
    let (xx, yy, zz) = (x * x * s, y * y * s, z * z * s);
    let (xy, xz, yz) = (x * y * s, x * z * s, y * z * s);
    let (wx, wy, wz) = (w * x * s, w * y * s, w * z * s);
    #[rustfmt::skip]
    let m = Matrix3::new(
        1.0 - yy - zz, xy - wz,       xz + wy,
        xy + wz,       1.0 - xx - zz, yz - wx,
        xz - wy,       yz + wx,       1.0 - xx - yy,
    );
    m
}

/// Rotates a twist given in the tool frame into the base frame.
pub fn tool_twist_to_base(tool_rot: &Matrix3<f64>, twist_tool: &Twist) -> Twist {
    let v = tool_rot * twist_tool.fixed_rows::<3>(0);
    let w = tool_rot * twist_tool.fixed_rows::<3>(3);
    Twist::new(v.x, v.y, v.z, w.x, w.y, w.z)
}
