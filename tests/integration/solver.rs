//! The adaptive DLS solver: exactness away from singularities, boundedness near them,
//! continuity where damping switches on, and agreement with the normal equations.

use crate::common::{Rng, irb1400};
use nalgebra::{Matrix6, SMatrix, Vector6};
use servoloop::kinematics::{Jacobian, JointVec, Twist, joint_vec};
use servoloop::solver::{Damping, DampingVariant, solve_svd};

fn uniform(eps: f64, lambda_max: f64) -> Damping {
    Damping {
        eps,
        lambda_max,
        variant: DampingVariant::Uniform,
    }
}

/// Away from singularities (sigma_min >= eps, no damping) the solution reproduces the twist:
/// J qdot = V within 1e-9 (|V| <= 1, cond(J) <= 2/eps ~ 40, so the SVD's backward error of
/// ~1e-15 grows to ~1e-13: 1e-9 is loose but far below any physical effect).
#[test]
fn reproduces_the_twist_away_from_singularities() {
    let c = irb1400();
    let d = c.servo().damping;
    let mut rng = Rng::new(10);
    let mut checked = 0;
    while checked < 5000 {
        let q = rng.joints_in_range(&c);
        let v = rng.vec6(1.0);
        let j = c.robot().chain.jacobian(&q);
        let s = solve_svd(&j, 6, &v, &d).unwrap();
        if s.sigma_min < d.eps {
            continue;
        }
        assert_eq!(s.damping, 0.0);
        assert!(
            (j * s.qdot - v).norm() < 1e-9,
            "residual {}",
            (j * s.qdot - v).norm()
        );
        checked += 1;
    }
}

/// The uniform solution equals (J^T J + lambda^2 I)^-1 J^T V everywhere, including at
/// singularities (there lambda > 0 makes the system positive definite). Relative 1e-9:
/// the normal equations square the condition number (<= (2.1/lambda)^2 ~ 2e3 with
/// lambda >= 0.05 near singularities), so their own error is ~1e-12.
#[test]
fn the_uniform_solution_equals_the_damped_normal_equations() {
    let c = irb1400();
    let d = c.servo().damping;
    let mut rng = Rng::new(11);
    let singular = [
        joint_vec(&[0.4, 0.3, -0.2, 0.7, 0.0, -0.5]),
        joint_vec(&[0.4, 0.3, -0.2, 0.7, 0.03, -0.5]),
        joint_vec(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ];
    let random = (0..3000).map(|_| rng.joints_in_range(&c)).collect::<Vec<_>>();
    let mut rng = Rng::new(12);
    for q in singular.iter().chain(random.iter()) {
        let v = rng.vec6(1.0);
        let j = c.robot().chain.jacobian(q);
        let s = solve_svd(&j, 6, &v, &d).unwrap();
        let j6: Matrix6<f64> = j.fixed_columns::<6>(0).into_owned();
        let lhs = j6.transpose() * j6 + Matrix6::identity() * s.damping * s.damping;
        let rhs = j6.transpose() * v;
        let Some(x) = lhs.lu().solve(&rhs) else {
            // Only an exactly singular, undamped system has no solution; sigma_min >= eps > 0
            // rules that out.
            panic!("normal equations singular at {q:?}");
        };
        let err = (x - s.qdot.fixed_rows::<6>(0)).norm() / x.norm().max(1e-12);
        assert!(
            err < 1e-9,
            "relative difference {err:e} at sigma_min {}",
            s.sigma_min
        );
    }
}

/// Near and at singularities the rates stay finite and, for the uniform variant,
/// |qdot| <= |V| / (2 lambda) (each component sigma/(sigma^2+lambda^2) <= 1/(2 lambda)).
#[test]
fn bounded_near_and_at_singularities() {
    let c = irb1400();
    let d = c.servo().damping;
    let mut rng = Rng::new(13);
    for k in 0..2000 {
        let mut q = rng.joints_in_range(&c);
        q[4] = (k as f64 - 1000.0) * 1e-4; // |q5| <= 0.1: through the wrist singularity
        let v = rng.vec6(1.0);
        let j = c.robot().chain.jacobian(&q);
        let s = solve_svd(&j, 6, &v, &d).unwrap();
        assert!(s.qdot.iter().all(|x| x.is_finite()));
        if s.damping > 0.0 {
            let bound = v.norm() / (2.0 * s.damping);
            assert!(
                s.qdot.norm() <= bound * (1.0 + 1e-12),
                "{} > {bound}",
                s.qdot.norm()
            );
        }
    }
    // Exactly singular: damping is lambda_max.
    let q = joint_vec(&[0.4, 0.3, -0.2, 0.7, 0.0, -0.5]);
    let s = solve_svd(
        &c.robot().chain.jacobian(&q),
        6,
        &Twist::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
        &d,
    )
    .unwrap();
    assert!((s.damping - d.lambda_max).abs() < 1e-9);
    assert!(s.qdot.norm() <= 1.0 / (2.0 * d.lambda_max) * (1.0 + 1e-12));
}

/// A Jacobian with chosen singular values: J = U diag(sigma) V^T with fixed random
/// orthonormal U (6x6) and V (6x6 block of the padded 8 columns).
fn synthetic(sigma: [f64; 6], seed: u64) -> Jacobian {
    let mut rng = Rng::new(seed);
    let a = Matrix6::from_fn(|_, _| rng.uniform(-1.0, 1.0));
    let b = Matrix6::from_fn(|_, _| rng.uniform(-1.0, 1.0));
    let u = a.qr().q();
    let v = b.qr().q();
    let j6 = u * Matrix6::from_diagonal(&Vector6::from(sigma)) * v.transpose();
    let mut j = SMatrix::<f64, 6, 8>::zeros();
    j.fixed_columns_mut::<6>(0).copy_from(&j6);
    j
}

/// Continuity where damping switches on. For the smallest direction the gain is
/// f(s) = s / (s^2 + lambda(s)^2): 1/s above eps, and below eps its slope at eps is
/// -1/eps^2 + 2 lambda_max^2 / eps^4. So f is continuous with Lipschitz constant
/// L = (1 + 2 lambda_max^2 / eps^2) / eps^2 around eps, and crossing from eps(1+delta) to
/// eps(1-delta) changes qdot by at most |V| L 2 delta eps (+ O(delta^2)). Tested with a
/// 2% allowance for the O(delta^2) term, for both variants, several delta.
#[test]
fn continuous_where_damping_switches_on() {
    for variant in [DampingVariant::Uniform, DampingVariant::Selective] {
        let d = Damping {
            eps: 0.05,
            lambda_max: 0.05,
            variant,
        };
        let lip = (1.0 + 2.0 * d.lambda_max.powi(2) / d.eps.powi(2)) / d.eps.powi(2);
        for delta in [1e-2, 1e-4, 1e-6] {
            let sig = |s: f64| [2.0, 1.5, 1.2, 0.8, 0.5, s];
            let above = synthetic(sig(d.eps * (1.0 + delta)), 20);
            let below = synthetic(sig(d.eps * (1.0 - delta)), 20);
            let v = Vector6::new(0.3, -0.2, 0.1, 0.5, -0.4, 0.2);
            let qa = solve_svd(&above, 6, &v, &d).unwrap();
            let qb = solve_svd(&below, 6, &v, &d).unwrap();
            assert_eq!(qa.damping, 0.0);
            assert!(qb.damping > 0.0);
            let jump = (qa.qdot - qb.qdot).norm();
            let bound = v.norm() * lip * 2.0 * delta * d.eps * 1.02;
            assert!(
                jump <= bound,
                "{variant:?} delta {delta}: jump {jump:e} > bound {bound:e}"
            );
        }
    }
}

/// The same on the robot: sweeping q5 through the value where sigma_min = eps, no step
/// between neighbouring samples is larger than twice the largest step elsewhere in the
/// sweep (a discontinuity would stand out by orders of magnitude as the step shrinks).
#[test]
fn robot_sweep_has_no_jump_at_eps() {
    let c = irb1400();
    let d = c.servo().damping;
    let v = Twist::new(0.0, 0.1, 0.0, 0.0, 0.0, 0.2);
    let mut prev: Option<(JointVec, f64)> = None;
    let mut steps = Vec::new();
    let mut crossing = None;
    for k in 0..=4000 {
        let q5 = 0.05 + 0.2 * k as f64 / 4000.0;
        let q = joint_vec(&[0.2, 0.1, -0.1, 0.3, q5, 0.1]);
        let s = solve_svd(&c.robot().chain.jacobian(&q), 6, &v, &d).unwrap();
        if let Some((pq, ps)) = prev {
            if (ps < d.eps) != (s.sigma_min < d.eps) {
                crossing = Some(steps.len());
            }
            steps.push((s.qdot - pq).norm());
        }
        prev = Some((s.qdot, s.sigma_min));
    }
    let at = crossing.expect("the sweep crosses sigma_min = eps");
    let elsewhere = steps
        .iter()
        .enumerate()
        .filter(|(i, _)| i.abs_diff(at) > 2)
        .map(|(_, s)| *s);
    let max_elsewhere = elsewhere.fold(0.0, f64::max);
    assert!(
        steps[at] <= 2.0 * max_elsewhere,
        "{} vs {}",
        steps[at],
        max_elsewhere
    );
}

/// Selective damping leaves well-conditioned directions exact: for singular directions
/// with sigma_i >= eps, u_i . (J qdot) = u_i . V.
#[test]
fn selective_damping_keeps_well_conditioned_directions() {
    let d = Damping {
        eps: 0.05,
        lambda_max: 0.05,
        variant: DampingVariant::Selective,
    };
    let j = synthetic([2.0, 1.5, 1.2, 0.8, 0.5, 0.01], 21);
    let v = Vector6::new(0.3, -0.2, 0.1, 0.5, -0.4, 0.2);
    let s = solve_svd(&j, 6, &v, &d).unwrap();
    let svd = j.fixed_columns::<6>(0).into_owned().svd(true, false);
    let u = svd.u.unwrap();
    let r = j * s.qdot - v;
    for i in 0..6 {
        let along = u.column(i).dot(&r).abs();
        if svd.singular_values[i] >= d.eps {
            assert!(along < 1e-12, "direction {i} residual {along:e}");
        } else {
            assert!(along > 1e-3, "the damped direction is not reproduced exactly");
        }
    }
    // The uniform variant loses accuracy in every direction instead.
    let su = solve_svd(&j, 6, &v, &uniform(0.05, 0.05)).unwrap();
    let ru = j * su.qdot - v;
    assert!(u.column(0).dot(&ru).abs() > 1e-6);
}

/// A chain with fewer than six joints: its padding does not count as singular values.
#[test]
fn short_chain_uses_its_own_singular_values() {
    let mut j = Jacobian::zeros();
    j[(0, 0)] = 1.0;
    j[(1, 1)] = 0.5;
    let s = solve_svd(
        &j,
        2,
        &Twist::new(0.2, 0.1, 0.0, 0.0, 0.0, 0.0),
        &uniform(0.05, 0.05),
    )
    .unwrap();
    assert_eq!(s.sigma_min, 0.5);
    assert_eq!(s.damping, 0.0);
    assert!((s.qdot[0] - 0.2).abs() < 1e-15 && (s.qdot[1] - 0.2).abs() < 1e-15);
    assert!(s.qdot.iter().skip(2).all(|x| *x == 0.0));
}

#[test]
fn non_finite_input_is_an_error_not_a_panic() {
    let c = irb1400();
    let j = c.robot().chain.jacobian(&JointVec::zeros());
    let v = Twist::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
    assert_eq!(
        solve_svd(&j, 6, &v, &c.servo().damping),
        Err(servoloop::solver::SolveError::NonFinite)
    );
}
