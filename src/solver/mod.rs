//! Damped least squares with adaptive damping, from the SVD of the Jacobian.
//!
//! `J = sum_i sigma_i u_i v_i^T`. The uniform variant (text's eq. 2.75) solves
//! `(J^T J + lambda^2 I) qdot = J^T V`, i.e. `qdot = sum_i sigma_i / (sigma_i^2 + lambda^2)
//! (u_i . V) v_i` with one `lambda` for all singular values, driven by `sigma_min`:
//!
//! ```text
//! lambda^2 = 0                                          if sigma_min >= eps
//! lambda^2 = (1 - (sigma_min / eps)^2) * lambda_max^2   otherwise
//! ```
//!
//! The selective variant applies the same rule to each singular value separately, so
//! only the directions that are actually near-singular lose accuracy.
//!
//! Units: the rows of J are m/rad (linear) and 1 (angular), so singular values, `eps` and
//! `lambda` are in the mixed unit of an unweighted twist `[m/s, rad/s]`; see docs/configuration.md, "Damping and units".
//!
//! Invariant: no allocation (fixed-size nalgebra types), no clock, no I/O, no panic on
//! finite input; non-finite input is an error value.

pub mod fast;
mod lanes;
mod packed;

use crate::kinematics::{Jacobian, JointVec, MAX_DOF, Twist};
use nalgebra::SVD;

/// Which singular values get damped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingVariant {
    /// One lambda for every singular value (text's eq. 2.75).
    Uniform,
    /// Each singular value below eps gets its own lambda from the same rule.
    Selective,
}

/// Adaptive damping parameters (validated by `config`: `eps > 0`, `lambda_max > 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Damping {
    /// Singular value below which damping switches on (mixed m / rad units, see module doc).
    pub eps: f64,
    /// Damping at an exact singularity; bounds `|qdot| <= |V| / (2 lambda_max)` there.
    pub lambda_max: f64,
    pub variant: DampingVariant,
}

impl Damping {
    /// `lambda^2` for a singular value `sigma`.
    pub fn lambda_sq(&self, sigma: f64) -> f64 {
        if sigma >= self.eps {
            0.0
        } else {
            let r = sigma / self.eps;
            (1.0 - r * r) * self.lambda_max * self.lambda_max
        }
    }
}

/// Number of singular values of a `6 x dof` Jacobian.
pub fn singular_count(dof: usize) -> usize {
    dof.min(6)
}

/// Number of singular values of a Jacobian with `tasks` tracked rows (the others zeroed
/// by a task mask) and `dof` columns.
pub fn task_singular_count(dof: usize, tasks: usize) -> usize {
    dof.min(tasks).min(6)
}

/// The result of one damped solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DlsSolution {
    /// Joint rates before any limit (rad/s); entries past `dof` are zero.
    pub qdot: JointVec,
    /// Singular values, descending; the first `singular_count(dof)` are meaningful.
    pub singular_values: [f64; 6],
    pub sigma_min: f64,
    /// The lambda applied to the smallest singular value (0 when undamped).
    pub damping: f64,
    /// Yoshikawa's manipulability, the product of the singular values.
    pub manipulability: f64,
    /// The right singular vector of `sigma_min` (first six joints), which seeds the fast
    /// solver's warm start for chains of up to six joints; `None` for longer chains.
    pub min_right_vector: Option<[f64; 6]>,
    /// The left singular vector of `sigma_min`: the task-space direction (base frame, rows
    /// `[vx vy vz wx wy wz]`) closest to being lost. Seeds the warm start of chains of
    /// more than six joints.
    pub min_left_vector: [f64; 6],
}

/// Why a solve produced nothing. Small and `Copy`: it travels on the hot path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SolveError {
    #[error("non-finite value in the Jacobian or the twist")]
    NonFinite,
    #[error("the SVD did not converge")]
    SvdNoConvergence,
}

/// Cap on SVD sweeps: a 6x8 matrix converges in far fewer; the cap turns a pathological
/// input into an error instead of an endless loop.
const SVD_MAX_ITER: usize = 200;

/// The reference solver: full SVD of the (padded) Jacobian, then damped inversion. For
/// more than six joints the result is the minimum-norm one (undamped: `J^+ V`).
pub fn solve_svd(j: &Jacobian, dof: usize, v: &Twist, damping: &Damping) -> Result<DlsSolution, SolveError> {
    solve_svd_task(j, dof, 6, v, damping)
}

/// [`solve_svd`] for a Jacobian of which only `tasks` rows are tracked: the others are
/// zero (a task mask), so only `min(dof, tasks)` singular values are the task's own.
pub fn solve_svd_task(
    j: &Jacobian,
    dof: usize,
    tasks: usize,
    v: &Twist,
    damping: &Damping,
) -> Result<DlsSolution, SolveError> {
    if !j.iter().all(|x| x.is_finite()) || !v.iter().all(|x| x.is_finite()) {
        return Err(SolveError::NonFinite);
    }
    let k = task_singular_count(dof, tasks).max(1);
    let svd = SVD::try_new_unordered(*j, true, true, f64::EPSILON, SVD_MAX_ITER)
        .ok_or(SolveError::SvdNoConvergence)?;
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(SolveError::SvdNoConvergence);
    };
    // Sort indices by descending singular value (nalgebra's own sort panics on NaN).
    let mut order = [0usize, 1, 2, 3, 4, 5];
    let sv = &svd.singular_values;
    order.sort_unstable_by(|&a, &b| sv[b].total_cmp(&sv[a]));
    let mut singular_values = [0.0; 6];
    for (dst, &i) in singular_values.iter_mut().zip(order.iter()) {
        *dst = sv[i];
    }
    // The padding columns of a chain with fewer than 6 joints add zero singular values
    // that are not the chain's own; only the first `k` sorted values are.
    let sigma_min = singular_values[k - 1];
    let uniform_lambda_sq = damping.lambda_sq(sigma_min);
    let mut qdot = JointVec::zeros();
    for &i in order.iter().take(k) {
        let sigma = sv[i];
        let lambda_sq = match damping.variant {
            DampingVariant::Uniform => uniform_lambda_sq,
            DampingVariant::Selective => damping.lambda_sq(sigma),
        };
        let denom = sigma * sigma + lambda_sq;
        if denom <= 0.0 {
            continue; // sigma = 0 and no damping: cannot happen with lambda_max > 0
        }
        let coeff = sigma / denom * u.column(i).dot(v);
        qdot += coeff * v_t.row(i).transpose();
    }
    for x in qdot.iter_mut().skip(dof.min(MAX_DOF)) {
        *x = 0.0;
    }
    let manipulability = singular_values.iter().take(k).product();
    let min_right_vector = (dof <= 6).then(|| {
        let row = v_t.row(order[k - 1]);
        std::array::from_fn(|c| row[c])
    });
    let min_left_vector = {
        let col = u.column(order[k - 1]);
        std::array::from_fn(|r| col[r])
    };
    Ok(DlsSolution {
        qdot,
        singular_values,
        sigma_min,
        damping: uniform_lambda_sq.sqrt(),
        manipulability,
        min_right_vector,
        min_left_vector,
    })
}

/// Which singular set a configuration is near.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SingularityClass {
    None,
    Wrist,
    Shoulder,
    Elbow,
    /// Near-singular (sigma_min < eps) on a chain without closed-form conditions.
    Unknown,
}

impl SingularityClass {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Wrist => "wrist",
            Self::Shoulder => "shoulder",
            Self::Elbow => "elbow",
            Self::Unknown => "unknown",
        }
    }
}
