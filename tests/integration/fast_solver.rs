//! The fast solve agrees with the reference SVD solve.
//!
//! Tolerances (justified in src/fast.rs and below):
//! - sigma_min: 1e-9 relative. The fast path certifies 5e-11; the reference computes from the
//!   DH Jacobian, the fast path from the closed form, and by Weyl's inequality the two
//!   Jacobians' singular values differ by at most ||J_dh - J_cf||_2 <= ||.||_F (~1e-16).
//!   Near a singularity the fast path's certified width in sigma^2 is not 1e-9 sigma^2 but
//!   the rounding floor `w = 16 eps trace(J^T J)` (~3e-14 for the IRB 1400), which bounds
//!   the error by `min(w / sigma, sqrt(w))`: 1e-9 relative above sigma ~ 5e-3, 6e-12
//!   absolute at 5e-3, at most 1.7e-7 absolute at the singular set itself, where the
//!   reference's own value is only meaningful to ~eps sigma_max. So the bound is
//!   `1e-9 sigma_ref + ||J_dh - J_cf||_F + min(w / sigma_ref, sqrt(w)) + 1e-15`. What the
//!   servo does with sigma_min is the damping, and there this is invisible (next item).
//! - damping: compared as lambda^2, which is smooth in sigma_min:
//!   |d lambda^2| = (lambda_max / eps)^2 |d sigma^2| <= (lambda_max / eps)^2 max(2e-9 sigma^2, w)
//!   <= 2e-9 lambda_max^2 (the floor w is ~1e-14 here, far below 2e-9 lambda_max^2 = 5e-12).
//! - qdot: 1e-9 relative to |qdot_ref| (the normal equations lose ~1e-13, see src/fast.rs),
//!   plus the sensitivity to the lambda^2 difference above, |dqdot| <= |d lambda^2| |qdot| /
//!   lambda_eff^2, which only matters where the two sides straddle eps.

use crate::common::Rng;
use servoloop::kinematics::irb1400::pad;
use servoloop::kinematics::{Jacobian, JointVec, Twist, joint_vec};
use servoloop::solver::fast::{FastSolution, FastSolver, Tier};
use servoloop::solver::{Damping, DlsSolution, solve_svd};

pub(crate) struct Compare {
    pub worst_sigma: f64,
    pub worst_qdot: f64,
    pub tiers: [u64; 3],
}

/// The IRB 1400's configuration, parsed once: each comparison is microseconds, a parse
/// is more.
fn irb1400() -> &'static servoloop::config::Config {
    static C: std::sync::OnceLock<servoloop::config::Config> = std::sync::OnceLock::new();
    C.get_or_init(crate::common::irb1400)
}

fn compare(f: &mut FastSolver, q: &JointVec, v: &Twist, cmp: &mut Compare) {
    let c = irb1400();
    let d = c.servo().damping;
    let j_dh = c.robot().chain.jacobian(q);
    let j_cf = pad(&c.robot().closed_form.unwrap().jacobian(q));
    let dj = (j_dh - j_cf).norm();
    let r = solve_svd(&j_dh, 6, v, &d).unwrap();
    let s = f.solve(&j_cf, 6, v, &d).unwrap();
    cmp.check(&s, &r, &j_cf, dj, &d, &format!("q {q:?}"));
}

impl Compare {
    /// Checks one fast solution `s` against the reference `r` with the module doc's
    /// tolerances; `j` is the fast side's Jacobian, `dj` the Frobenius distance between
    /// the two sides' Jacobians (0 when both use the same one).
    pub(crate) fn check(
        &mut self,
        s: &FastSolution,
        r: &DlsSolution,
        j: &Jacobian,
        dj: f64,
        d: &Damping,
        what: &str,
    ) {
        self.tiers[match s.tier {
            Tier::Predicted => 0,
            Tier::Iterated => 1,
            Tier::Svd => 2,
        }] += 1;
        let sigma_err = (s.sigma_min - r.sigma_min).abs();
        // Near a singularity the certified width in sigma^2 is the rounding floor
        // w = 16 eps trace(G) (src/solver/fast.rs), so |d sigma| <= w / (sigma_f + sigma) <=
        // min(w / sigma, sqrt(w)).
        let w = 16.0 * f64::EPSILON * j.norm_squared();
        let sigma_bound = 1e-9 * r.sigma_min + dj + (w / r.sigma_min).min(w.sqrt()) + 1e-15;
        assert!(
            sigma_err <= sigma_bound,
            "{what}: sigma {} vs {} (bound {sigma_bound:e})",
            s.sigma_min,
            r.sigma_min
        );
        self.worst_sigma = self.worst_sigma.max(sigma_err / r.sigma_min.max(1e-300));

        let lsq_err = (s.damping * s.damping - r.damping * r.damping).abs();
        assert!(
            lsq_err <= 2e-9 * d.lambda_max * d.lambda_max + 1e-18,
            "{what}: lambda^2 differs by {lsq_err:e}"
        );

        let scale = r.qdot.norm().max(1e-12);
        let lambda_eff_sq = (r.sigma_min * r.sigma_min).max(r.damping * r.damping).max(1e-12);
        let qdot_bound = 1e-9 * scale + lsq_err * scale / lambda_eff_sq + 1e-6 * dj * scale / lambda_eff_sq;
        let qdot_err = (s.qdot - r.qdot).norm();
        assert!(
            qdot_err <= qdot_bound,
            "{what}: |dqdot| {qdot_err:e} > {qdot_bound:e} (tier {:?})",
            s.tier
        );
        self.worst_qdot = self.worst_qdot.max(qdot_err / scale);
    }
}

pub(crate) fn new_cmp() -> Compare {
    Compare {
        worst_sigma: 0.0,
        worst_qdot: 0.0,
        tiers: [0; 3],
    }
}

/// 100,000 independent random configurations, each solved cold (no useful warm start:
/// the SVD tier) and then again one 1 kHz tick of motion later (warm: the cheap tiers).
#[test]
fn random_configurations_agree() {
    let c = crate::common::irb1400();
    let mut rng = Rng::new(40);
    let mut f = FastSolver::default();
    let mut cmp = new_cmp();
    for _ in 0..100_000 {
        let q = rng.joints_in_range(&c);
        let v = rng.vec6(0.5);
        compare(&mut f, &q, &v, &mut cmp);
        let step = rng.angles(6) * 1e-3; // up to ~3 rad/s for 1 ms
        compare(&mut f, &(q + step), &v, &mut cmp);
    }
    // Of the 100,000 warm solves, most must avoid the SVD (measured: ~70% with steps this
    // large; smaller steps take the predicted tier, see the trajectory test).
    assert!(
        cmp.tiers[0] + cmp.tiers[1] > 60_000,
        "warm solves mostly avoid the SVD: {:?}",
        cmp.tiers
    );
    eprintln!(
        "random: worst sigma rel {:.2e}, worst qdot rel {:.2e}, tiers {:?}",
        cmp.worst_sigma, cmp.worst_qdot, cmp.tiers
    );
}

/// Configurations near and at each singularity.
#[test]
fn near_and_at_singularities_agree() {
    let c = crate::common::irb1400();
    let p = c.robot().closed_form.unwrap();
    let mut f = FastSolver::default();
    let mut cmp = new_cmp();
    let mut rng = Rng::new(41);
    // Shoulder: q2 solving the condition at q3 (bisection).
    let shoulder_q2 = |q3: f64| {
        let g = |q2: f64| p.shoulder_term(&joint_vec(&[0.0, q2, q3]));
        let (mut lo, mut hi) = (-1.2, 1.2);
        for _ in 0..200 {
            let m = 0.5 * (lo + hi);
            if g(lo) * g(m) <= 0.0 { hi = m } else { lo = m }
        }
        0.5 * (lo + hi)
    };
    let elbow_q3 = p.d4.atan2(p.a3);
    for k in 0..3000 {
        let off = [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3, 1e-2, 0.05, 0.2][k % 9]
            * if k % 2 == 0 { 1.0 } else { -1.0 };
        let mut q = rng.joints_in_range(&c);
        match k % 3 {
            0 => q[4] = off,
            1 => q[1] = shoulder_q2(q[2]) + off,
            _ => q[2] = elbow_q3 + off,
        }
        let v = rng.vec6(0.5);
        compare(&mut f, &q, &v, &mut cmp);
        // and warm, a small step later
        let step = rng.angles(6) * 1e-5;
        compare(&mut f, &(q + step), &v, &mut cmp);
    }
    eprintln!(
        "singular: worst qdot rel {:.2e}, tiers {:?}",
        cmp.worst_qdot, cmp.tiers
    );
    // Near a singular set lambda_min / lambda_2 is small, so tier 2's unshifted lane
    // converges in a few steps even from an unrelated warm vector: the SVD should answer
    // only a small share (measured: 404 of 6,000, cold solves included).
    assert!(
        cmp.tiers[2] <= 900,
        "near singularities the SVD answered {:?}",
        cmp.tiers
    );
}

/// Continuous trajectories, where the warm start matters: a wandering path at 1 kHz that
/// passes through the wrist singularity and near the shoulder one. Most ticks must be
/// answered by the cheap tier (otherwise the fast path is not fast).
#[test]
fn continuous_trajectories_agree_and_use_the_fast_tier() {
    let mut f = FastSolver::default();
    let mut cmp = new_cmp();
    for k in 0..60_000 {
        let t = k as f64 * 1e-3;
        let q = joint_vec(&[
            0.3 + 0.5 * (0.7 * t).sin(),
            0.2 + 0.5 * (0.3 * t).sin(),
            -0.3 + 0.4 * (0.9 * t).cos(),
            0.4 + 0.8 * (1.3 * t).sin(),
            0.6 * (0.25 * t).sin(), // crosses q5 = 0 every ~12.6 s
            0.2 + 1.0 * (0.8 * t).cos(),
        ]);
        let v = Twist::new(
            0.05 * (0.2 * t).cos(),
            -0.02,
            0.03,
            0.1 * (0.3 * t).sin(),
            0.1,
            0.2,
        );
        compare(&mut f, &q, &v, &mut cmp);
    }
    let total: u64 = cmp.tiers.iter().sum();
    eprintln!(
        "trajectory: worst qdot rel {:.2e}, tiers {:?}",
        cmp.worst_qdot, cmp.tiers
    );
    assert!(
        cmp.tiers[0] as f64 >= 0.95 * total as f64,
        "cheap tier answered only {:?}",
        cmp.tiers
    );
    // Through the wrist singularity four times (q5 = 0 every ~12.6 s), without the SVD: the tick
    // costs the same near the singular set as away from it (at most the cold start may
    // need it; measured: none).
    assert!(
        cmp.tiers[2] <= 1,
        "the SVD answered on the trajectory: {:?}",
        cmp.tiers
    );
}

/// The selective variant and other chain lengths always go to the SVD (stated limitation).
#[test]
fn selective_variant_uses_the_svd() {
    let c = crate::common::irb1400();
    let mut d = c.servo().damping;
    d.variant = servoloop::solver::DampingVariant::Selective;
    let q = joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2]);
    let j = c.robot().chain.jacobian(&q);
    let v = Twist::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.1);
    let mut f = FastSolver::default();
    let s = f.solve(&j, 6, &v, &d).unwrap();
    assert_eq!(s.tier, Tier::Svd);
    assert_eq!(s.qdot, solve_svd(&j, 6, &v, &d).unwrap().qdot);
}
