//! The ABB IRB 1400: closed-form Jacobian (text's Figure 2.12) and singularity conditions
//! (text's section 2.4), written from `shared/reference/irb1400.md`.
//!
//! This is a second, independent implementation next to the DH Jacobian in
//! `kinematics`: tests require the two to agree to 1e-12. It applies to any chain with the
//! IRB 1400's *structure* (alphas, offsets and zero entries below); the lengths are read
//! from the configured DH table.
//!
//! Invariant: pure functions, no allocation, no clock, no I/O.

use crate::kinematics::{DhJoint, JointVec, MAX_DOF};
use nalgebra::Matrix6;
use std::f64::consts::FRAC_PI_2;

/// Link lengths of an IRB 1400-like arm (m). `d1` does not enter the Jacobian (only the
/// flange position, [`Irb1400Params::flange_pose`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Irb1400Params {
    pub d1: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
    pub d4: f64,
    pub d6: f64,
}

/// The reference DH table of the IRB 1400, converted from mm to m.
pub fn reference_dh() -> [DhJoint; 6] {
    let j = |a: f64, alpha: f64, d: f64, theta_offset: f64| DhJoint {
        a,
        alpha,
        d,
        theta_offset,
    };
    [
        j(0.150, FRAC_PI_2, 0.475, 0.0),
        j(0.600, 0.0, 0.0, FRAC_PI_2),
        j(0.120, FRAC_PI_2, 0.0, 0.0),
        j(0.0, -FRAC_PI_2, 0.720, 0.0),
        j(0.0, FRAC_PI_2, 0.0, 0.0),
        j(0.0, 0.0, 0.085, 0.0),
    ]
}

impl Irb1400Params {
    /// Reads the lengths from a DH table if it has the IRB 1400's structure (six joints,
    /// alphas +90/0/+90/-90/+90/0 deg, offsets 0/+90/0/0/0/0 deg, d2 = d3 = d5 = 0,
    /// a4 = a5 = a6 = 0), to within `tol` (rad or m). `None` otherwise.
    pub fn from_dh(joints: &[DhJoint], tol: f64) -> Option<Self> {
        if joints.len() != 6 {
            return None;
        }
        let alphas = [FRAC_PI_2, 0.0, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0];
        let offsets = [0.0, FRAC_PI_2, 0.0, 0.0, 0.0, 0.0];
        let near = |x: f64, y: f64| (x - y).abs() <= tol;
        let structure = joints
            .iter()
            .zip(alphas.iter().zip(offsets.iter()))
            .all(|(j, (al, off))| near(j.alpha, *al) && near(j.theta_offset, *off));
        let zeros = [
            joints[1].d,
            joints[2].d,
            joints[4].d,
            joints[3].a,
            joints[4].a,
            joints[5].a,
        ];
        if !structure || !zeros.iter().all(|z| near(*z, 0.0)) {
            return None;
        }
        Some(Self {
            d1: joints[0].d,
            a1: joints[0].a,
            a2: joints[1].a,
            a3: joints[2].a,
            d4: joints[3].d,
            d6: joints[5].d,
        })
    }

    /// Closed-form geometric Jacobian of the flange point (origin of frame 6), base frame,
    /// rows `[vx vy vz wx wy wz]` (text's Figure 2.12).
    pub fn jacobian(&self, q: &JointVec) -> Matrix6<f64> {
        let mut j = Matrix6::zeros();
        self.fill(q, &mut j);
        j
    }

    /// The same, written into the crate's padded `6 x MAX_DOF` form in place: the first six
    /// columns are overwritten entirely, the columns past the sixth are not touched (they
    /// must already be zero).
    pub fn fill_padded(&self, q: &JointVec, j: &mut crate::kinematics::Jacobian) {
        self.fill(q, j);
    }

    /// The flange's pose (rotation, origin of frame 6; base frame) at `q`, read off the
    /// closed-form Jacobian `j` at the same `q` (as `fill_padded` wrote it) instead of a
    /// chain walk: the first column is `z0 x p` with `z0 = e_z`, so `p_x = J[1,0]` and
    /// `p_y = -J[0,0]`; the second is `z1 x (p - o1)` with `z1 = (s1, -c1, 0)` and `o1` at
    /// height `d1`, so `p_z = d1 - (c1 J[0,1] + s1 J[1,1])`. The rotation: `z6 = z5` (the
    /// last angular column), `x5 = z4 x z5` (alpha5 = +90 deg), and `x6` is `x5` turned by
    /// `q6` about `z5`. Tested against the chain's forward kinematics to 1e-12.
    #[inline]
    pub fn flange_pose(
        &self,
        q: &JointVec,
        j: &crate::kinematics::Jacobian,
    ) -> (nalgebra::Matrix3<f64>, nalgebra::Vector3<f64>) {
        use nalgebra::Vector3;
        // z1 = (s1, -c1, 0) is the second angular column: no second sin_cos of q1.
        let (s1, c1) = (j[(3, 1)], -j[(4, 1)]);
        let (s6, c6) = q[5].sin_cos();
        let p = Vector3::new(j[(1, 0)], -j[(0, 0)], self.d1 - (c1 * j[(0, 1)] + s1 * j[(1, 1)]));
        let z4 = Vector3::new(j[(3, 4)], j[(4, 4)], j[(5, 4)]);
        let z5 = Vector3::new(j[(3, 5)], j[(4, 5)], j[(5, 5)]);
        let x5 = z4.cross(&z5);
        let y5 = z5.cross(&x5);
        let x6 = x5 * c6 + y5 * s6;
        let y6 = z5.cross(&x6);
        (nalgebra::Matrix3::from_columns(&[x6, y6, z5]), p)
    }

    /// Writes all 36 entries of the closed form into `j`.
    #[inline(always)]
    fn fill<M: std::ops::IndexMut<(usize, usize), Output = f64>>(&self, q: &JointVec, j: &mut M) {
        let Self {
            a1, a2, a3, d4, d6, ..
        } = *self;
        let (s1, c1) = q[0].sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        let (s4, c4) = q[3].sin_cos();
        let (s5, c5) = q[4].sin_cos();

        // Shared sub-expressions of the wrist terms.
        let k = c23 * c4 * s5 + s23 * c5; // z5 . z0 (J66)
        j[(0, 0)] =
            (a2 * s2 - a1 + a3 * s23 - d4 * c23) * s1 + d6 * ((s1 * c4 * s23 + c1 * s4) * s5 - s1 * c23 * c5);
        j[(0, 1)] = ((-a2 * c2 - d4 * s23 - a3 * c23) - d6 * k) * c1;
        j[(0, 2)] = c1 * ((-d4 * s23 - a3 * c23) - d6 * k);
        j[(0, 3)] = d6 * (s1 * c4 * s5 + c1 * s4 * s5 * s23);
        j[(0, 4)] = d6 * (s1 * c5 * s4 - c1 * c23 * s5 - c1 * c4 * c5 * s23);

        j[(1, 0)] = (a1 - a2 * s2 + d4 * c23 - a3 * s23) * c1
            + ((-c1 * s23 * c4 + s1 * s4) * s5 + c1 * c23 * c5) * d6;
        j[(1, 1)] = -((a2 * c2 + d4 * s23 + a3 * c23) + d6 * k) * s1;
        j[(1, 2)] = -(d4 * s23 + a3 * c23) * s1 - d6 * s1 * k;
        j[(1, 3)] = d6 * (s23 * s1 * s4 * s5 - c1 * c4 * s5);
        j[(1, 4)] = -d6 * (c23 * s1 * s5 + c1 * s4 * c5 + s1 * c4 * c5 * s23);

        j[(2, 1)] = (c23 * c5 - s23 * c4 * s5) * d6 + d4 * c23 - a3 * s23 - a2 * s2;
        j[(2, 2)] = (c23 * c5 - s23 * c4 * s5) * d6 + d4 * c23 - a3 * s23;
        j[(2, 3)] = -s5 * s4 * c23 * d6;
        j[(2, 4)] = (c23 * c5 * c4 - s5 * s23) * d6;

        j[(3, 1)] = s1;
        j[(3, 2)] = s1;
        j[(3, 3)] = c1 * c23;
        j[(3, 4)] = c1 * s23 * s4 + s1 * c4;
        j[(3, 5)] = (-c1 * s23 * c4 + s1 * s4) * s5 + c1 * c23 * c5;

        j[(4, 1)] = -c1;
        j[(4, 2)] = -c1;
        j[(4, 3)] = s1 * c23;
        j[(4, 4)] = s1 * s23 * s4 - c1 * c4;
        j[(4, 5)] = -((s1 * s23 * c4 + c1 * s4) * s5 - s1 * c23 * c5);

        j[(5, 0)] = 1.0;
        j[(5, 3)] = s23;
        j[(5, 4)] = -c23 * s4;
        j[(5, 5)] = k;
        // The structural zeros too: every entry of the 6x6 block is written, so
        // `fill_padded` needs no zeroing pass.
        j[(0, 5)] = 0.0;
        j[(1, 5)] = 0.0;
        j[(2, 0)] = 0.0;
        j[(2, 5)] = 0.0;
        j[(3, 0)] = 0.0;
        j[(4, 0)] = 0.0;
        j[(5, 1)] = 0.0;
        j[(5, 2)] = 0.0;
    }

    /// `det(J11)` with d6 = 0 (text's eq. 2.71).
    pub fn det_j11(&self, q: &JointVec) -> f64 {
        -self.a2 * self.elbow_term(q) * self.shoulder_term(q)
    }

    /// `det(J22) = -s5` (text's eq. 2.68).
    pub fn det_j22(q: &JointVec) -> f64 {
        -q[4].sin()
    }

    /// `d4 c3 - a3 s3`: zero at the elbow singularity (arm stretched).
    pub fn elbow_term(&self, q: &JointVec) -> f64 {
        let (s3, c3) = q[2].sin_cos();
        self.d4 * c3 - self.a3 * s3
    }

    /// `a3 s23 - d4 c23 + a2 s2 - a1`: minus the wrist centre's distance from axis 1 (m);
    /// zero at the shoulder singularity.
    pub fn shoulder_term(&self, q: &JointVec) -> f64 {
        let s2 = q[1].sin();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        self.a3 * s23 - self.d4 * c23 + self.a2 * s2 - self.a1
    }

    /// How far a configuration is from each singular set, each as a length (m) so the three
    /// compare: wrist `|s5| * d4` (the lever of the lost wrist direction), shoulder the
    /// wrist centre's distance from axis 1, elbow `|d4 c3 - a3 s3|` (the forearm's reach
    /// perpendicular to the upper arm, a signed length that is zero when stretched).
    pub fn singularity_distances(&self, q: &JointVec) -> SingularityDistances {
        SingularityDistances {
            wrist: q[4].sin().abs() * self.d4,
            shoulder: self.shoulder_term(q).abs(),
            elbow: self.elbow_term(q).abs(),
        }
    }
}

/// See [`Irb1400Params::singularity_distances`]. All in m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SingularityDistances {
    pub wrist: f64,
    pub shoulder: f64,
    pub elbow: f64,
}

/// Pads a 6x6 Jacobian into the crate's fixed `6 x MAX_DOF` form.
pub fn pad(j6: &Matrix6<f64>) -> crate::kinematics::Jacobian {
    const { assert!(MAX_DOF >= 6) };
    let mut j = crate::kinematics::Jacobian::zeros();
    j.fixed_columns_mut::<6>(0).copy_from(j6);
    j
}
