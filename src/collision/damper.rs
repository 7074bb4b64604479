//! The velocity damper's solve: the joint rates nearest the desired ones, in a metric `W`
//! the caller chooses (the step uses the damped least-squares solve's own for a twist,
//! the Euclidean one for a jog), that satisfy every row `a_i . qdot >= b_i`.
//!
//! The problem `min (x - x_d)^T W (x - x_d), A x >= b` is solved in its dual by Hildreth's
//! coordinate ascent: `x = x_d + sum_i lambda_i W^-1 a_i`, `lambda >= 0`, each sweep setting
//! each `lambda_i` to its optimum given the others. One active row is exact after the
//! first sweep (the projection onto one half-space); several converge geometrically, and
//! the sweeps stop when no row is violated by more than `TOL` or after `MAX_SWEEPS`.
//! The damper's own bounds are all `<= 0`, so `x = 0` meets them, and a rate vector that
//! meets them still does scaled by `s in [0, 1]`: whatever violation the sweeps leave is
//! removed by the largest such scale, which stops the approaching motion rather than break
//! a row. A row the lag compensation raised above zero (`world::lag_compensated`) and left
//! unmet scales the rates to zero.
//!
//! Invariant: no allocation, no panic, at most `MAX_SWEEPS * rows` row updates; the
//! result meets every uncompensated bound to `TOL` (m/s) for finite inputs.

use super::world::Row;
use crate::kinematics::JointVec;

/// Row violation accepted (m/s): far below any speed that matters to a distance kept in
/// centimetres at 1 kHz (1e-9 m/s moves a body 1e-12 m a tick).
pub const TOL: f64 = 1e-9;
/// Sweeps over the rows at most. Two or three rows at a corner converge in a few sweeps;
/// the bound keeps the worst case (a dozen rows, nearly parallel) at a fixed cost.
pub const MAX_SWEEPS: usize = 64;

/// The outcome of one projection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DamperOutcome {
    pub qdot: JointVec,
    /// Some row changed the rates (the status flag COLLISION_LIMITED).
    pub limited: bool,
    /// The sweeps did not converge and the rates were scaled down to meet every row (by
    /// this factor, `< 1`); 1 otherwise.
    pub scale: f64,
    /// Sweeps the ascent took (0: the desired rates met every row).
    pub sweeps: usize,
}

/// Per-joint bounds on the rates, `-down_i <= x_i <= up_i` (both >= 0): the position
/// stage's caps, solved with the rows so that the stage after cannot cut a joint and turn
/// the motion back toward an obstacle.
#[derive(Clone, Copy, Debug)]
pub struct JointBox {
    pub up: JointVec,
    pub down: JointVec,
    pub dof: usize,
}

/// Whether `x` meets every row and, when given, the joint box (to `TOL`).
pub fn satisfies(x: &JointVec, rows: &[Row], joints: Option<&JointBox>) -> bool {
    rows.iter().take(super::MAX_ROWS).all(|r| r.a.dot(x) >= r.b - TOL)
        && joints.is_none_or(|j| (0..j.dof).all(|i| x[i] <= j.up[i] + TOL && x[i] >= -j.down[i] - TOL))
}

/// The projection's metric, `W^-1` (padded with the identity past the robot's joints).
pub type MetricInverse =
    nalgebra::SMatrix<f64, { crate::kinematics::MAX_DOF }, { crate::kinematics::MAX_DOF }>;

/// The rates nearest `desired` (Euclidean) that satisfy every row and, when given, the
/// joint box.
pub fn project(desired: &JointVec, rows: &[Row], joints: Option<&JointBox>) -> DamperOutcome {
    project_in(desired, rows, joints, MetricInverse::identity)
}

/// The rates nearest `desired` in the metric `W` (`min (x - x_d)^T W (x - x_d)`, given
/// as `winv() = W^-1`, symmetric positive definite, computed only when `desired` breaks
/// a row) that satisfy every row and, when given, the joint box. In that metric the step of a row `a . x >= b` is along `W^-1 a`: the
/// dual ascent is Hildreth's with `a_i . W^-1 a_j` in place of `a_i . a_j`.
pub fn project_in(
    desired: &JointVec,
    rows: &[Row],
    joints: Option<&JointBox>,
    winv: impl FnOnce() -> MetricInverse,
) -> DamperOutcome {
    let mut x = *desired;
    let mut lambda = [0.0f64; super::MAX_ROWS];
    // The box's multipliers: `mu_up[i]` for `x_i <= up_i`, `mu_down[i]` for `x_i >= -down_i`.
    let (mut mu_up, mut mu_down) = (JointVec::zeros(), JointVec::zeros());
    let mut limited = false;
    let n = rows.len().min(super::MAX_ROWS);
    if satisfies(&x, &rows[..n], joints) {
        return DamperOutcome {
            qdot: x,
            limited: false,
            scale: 1.0,
            sweeps: 0,
        };
    }
    let winv = &winv();
    // Each row's step direction `W^-1 a` and its length in the metric, `a . W^-1 a`.
    let mut step = [JointVec::zeros(); super::MAX_ROWS];
    let mut weight = [0.0f64; super::MAX_ROWS];
    for (i, r) in rows[..n].iter().enumerate() {
        step[i] = winv * r.a;
        weight[i] = r.a.dot(&step[i]);
    }
    let mut sweeps = 0;
    for _ in 0..MAX_SWEEPS {
        sweeps += 1;
        let mut worst = 0.0f64;
        for (i, r) in rows[..n].iter().enumerate() {
            let aa = weight[i];
            if aa.is_nan() || aa <= 0.0 {
                continue;
            }
            let gap = r.b - r.a.dot(&x);
            worst = worst.max(gap);
            let new = (lambda[i] + gap / aa).max(0.0);
            if new != lambda[i] {
                x += step[i] * (new - lambda[i]);
                lambda[i] = new;
                limited = true;
            }
        }
        if let Some(j) = joints {
            // Rows -e_k (x_k <= up_k) and +e_k (x_k >= -down_k): steps along -+ column k
            // of W^-1, of length W^-1_kk.
            for k in 0..j.dof {
                let kk = winv[(k, k)];
                if kk.is_nan() || kk <= 0.0 {
                    continue;
                }
                let gap = x[k] - j.up[k];
                worst = worst.max(gap);
                let new = (mu_up[k] + gap / kk).max(0.0);
                if new != mu_up[k] {
                    x -= winv.column(k) * (new - mu_up[k]);
                    mu_up[k] = new;
                }
                let gap = -j.down[k] - x[k];
                worst = worst.max(gap);
                let new = (mu_down[k] + gap / kk).max(0.0);
                if new != mu_down[k] {
                    x += winv.column(k) * (new - mu_down[k]);
                    mu_down[k] = new;
                }
            }
        }
        if worst <= TOL {
            break;
        }
    }
    // What the sweeps left: the largest s in [0, 1] with a . (s x) >= b for every row.
    let mut scale = 1.0f64;
    for r in &rows[..n] {
        let ax = r.a.dot(&x);
        if ax < r.b - TOL {
            // ax < b: s <= b / ax when b <= 0, in [0, 1); 0 when b > 0.
            scale = scale.min((r.b / ax).clamp(0.0, 1.0));
        }
    }
    if let Some(j) = joints {
        for i in 0..j.dof {
            if x[i] > j.up[i] {
                scale = scale.min((j.up[i] / x[i]).clamp(0.0, 1.0));
            } else if x[i] < -j.down[i] {
                scale = scale.min((j.down[i] / -x[i]).clamp(0.0, 1.0));
            }
        }
    }
    if scale < 1.0 {
        x *= scale;
        limited = true;
    }
    if !x.iter().all(|v| v.is_finite()) {
        x = JointVec::zeros();
        limited = true;
        scale = 0.0;
    }
    DamperOutcome {
        qdot: x,
        limited,
        scale,
        sweeps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision::distance::Contact;
    use crate::collision::world::PairRef;
    use nalgebra::Vector3;

    fn row(a: &[f64], b: f64) -> Row {
        Row {
            a: crate::kinematics::joint_vec(a),
            b,
            slack: 0.0,
            distance: 0.05,
            pair: PairRef::Workspace(0, false),
            contact: Contact {
                distance: 0.05,
                normal: Vector3::z(),
                on_body: Vector3::zeros(),
                on_other: Vector3::zeros(),
            },
        }
    }

    #[test]
    fn one_violated_row_is_met_exactly_by_the_nearest_rates() {
        let d = crate::kinematics::joint_vec(&[1.0, 1.0]);
        // -x0 >= -0.25: x0 at most 0.25; the nearest point moves x0 alone.
        let out = project(&d, &[row(&[-1.0, 0.0], -0.25)], None);
        assert_eq!(out.qdot, crate::kinematics::joint_vec(&[0.25, 1.0]));
        assert!(out.limited);
    }

    #[test]
    fn in_another_metric_one_row_is_met_by_the_nearest_rates_of_that_metric() {
        // W = diag(1, 1/4): moving x1 costs a quarter of moving x0. The nearest point of
        // x0 + x1 <= 1 to (1, 1) moves x1 four times as far as x0: (0.8, 0.2), which the
        // Lagrange conditions 2 dx0 = mu, dx1 / 2 = mu, dx0 + dx1 = -1 give.
        let d = crate::kinematics::joint_vec(&[1.0, 1.0]);
        let mut winv = MetricInverse::identity();
        winv[(1, 1)] = 4.0;
        let out = project_in(&d, &[row(&[-1.0, -1.0], -1.0)], None, || winv);
        assert!(
            (out.qdot[0] - 0.8).abs() < 1e-12 && (out.qdot[1] - 0.2).abs() < 1e-12,
            "{:?}",
            out.qdot
        );
        assert!(out.limited);
    }

    #[test]
    fn rates_that_meet_every_row_pass_unchanged() {
        let d = crate::kinematics::joint_vec(&[1.0, -1.0]);
        let out = project(&d, &[row(&[1.0, 0.0], -2.0), row(&[0.0, 1.0], -1.0)], None);
        assert_eq!(out.qdot, d);
        assert!(!out.limited);
    }

    #[test]
    fn two_opposed_rows_allow_only_the_motion_along_them() {
        // Pinned between two walls: neither approach is allowed, the tangent is kept.
        let d = crate::kinematics::joint_vec(&[1.0, 0.5]);
        let out = project(&d, &[row(&[1.0, 0.0], 0.0), row(&[-1.0, 0.0], 0.0)], None);
        assert!(out.qdot[0].abs() <= TOL, "{:?}", out.qdot);
        assert!((out.qdot[1] - 0.5).abs() <= 1e-12);
    }
}
