//! Kinematics: the DH Jacobian against the closed form, finite differences, and the
//! text's propagation formulas; determinant identities and singularity conditions.

use crate::common::{Rng, irb1400, vee};
use nalgebra::{Matrix6, Vector3};
use servoloop::config::{Config, Overrides};
use servoloop::kinematics::irb1400::{Irb1400Params, pad, reference_dh};
use servoloop::kinematics::{Chain, JointVec, Twist, joint_vec, shift_reference_point};
use servoloop::servo::analysis::analyze;
use servoloop::solver::SingularityClass;

fn params() -> Irb1400Params {
    irb1400()
        .robot()
        .closed_form
        .expect("default robot has the closed form")
}

/// The DH table in the default config is the reference page's, in metres.
#[test]
fn default_config_holds_the_reference_dh_table() {
    let c = irb1400();
    let reference = reference_dh();
    let servoloop::config::ModelSource::Dh(rows) = &c.robot().model else {
        panic!("the default robot is a DH table");
    };
    for (got, want) in rows.iter().zip(reference.iter()) {
        assert!((got.a - want.a).abs() < 1e-15);
        assert!((got.alpha - want.alpha).abs() < 1e-15);
        assert!((got.d - want.d).abs() < 1e-15);
        assert!((got.theta_offset - want.theta_offset).abs() < 1e-15);
    }
}

/// Reference page: at q = 0 the tool point is at (955, 0, 1195) mm, tool z along base +x.
#[test]
fn the_home_pose_is_the_reference_pages() {
    let c = irb1400();
    let (r, p) = c.robot().chain.forward(&JointVec::zeros());
    assert!((p - Vector3::new(0.955, 0.0, 1.195)).norm() < 1e-12, "{p}");
    assert!((r.column(2) - Vector3::x()).norm() < 1e-12);
}

/// Issue requirement: DH Jacobian equals the closed form to 1e-12 on 10,000 random
/// configurations. Entries are O(1) (m, or unitless), so 1e-12 absolute is ~1e4 ulp.
#[test]
fn dh_jacobian_equals_closed_form() {
    let c = irb1400();
    let p = params();
    let mut rng = Rng::new(1);
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        let q = rng.angles(6);
        let dh = c.robot().chain.jacobian(&q);
        let cf = pad(&p.jacobian(&q));
        worst = worst.max((dh - cf).abs().max());
    }
    assert!(worst < 1e-12, "max |J_dh - J_closed| = {worst:e}");
}

/// With a tool offset, the closed form moved to the tool point equals the DH Jacobian.
/// The servo reuses one Jacobian buffer across ticks: `fill_padded` must overwrite every
/// entry of the 6x6 block, whatever the buffer held (exact equality: same arithmetic).
#[test]
fn fill_padded_overwrites_the_whole_block() {
    let p = params();
    let mut rng = Rng::new(12);
    let mut j = servoloop::kinematics::Jacobian::zeros();
    for _ in 0..100 {
        j.fixed_columns_mut::<6>(0).fill(f64::NAN);
        let q = rng.angles(6);
        p.fill_padded(&q, &mut j);
        assert_eq!(j, pad(&p.jacobian(&q)), "q {q:?}");
    }
}

#[test]
fn tool_offset_shifts_reference_point() {
    let text = crate::common::default_toml_with(
        "translation = [0.0, 0.0, 0.0]",
        "translation = [0.05, -0.02, 0.15]",
    );
    let c = Config::from_toml(&text, "tool.toml", &Overrides::default()).unwrap();
    let p = params();
    let mut rng = Rng::new(2);
    for _ in 0..1000 {
        let q = rng.angles(6);
        let f = c.robot().chain.frames(&q);
        let flange = f.flange;
        let shifted = shift_reference_point(&pad(&p.jacobian(&q)), &(f.tool_point - flange));
        let dh = c.robot().chain.jacobian_from_frames(&f);
        assert!((dh - shifted).abs().max() < 1e-12);
    }
}

/// Linear rows = d(FK position)/dq; angular rows = vee(dR/dq R^T). Central differences with
/// h = 1e-6: truncation error ~ h^2 |p'''| ~ 1e-12, rounding ~ 1e-16 / h = 1e-10, so a
/// 1e-8 tolerance has two orders of margin and still catches any wrong entry (O(0.1)).
#[test]
fn the_jacobian_equals_the_derivative_of_forward_kinematics() {
    let c = irb1400();
    let chain = &c.robot().chain;
    let h = 1e-6;
    let mut rng = Rng::new(3);
    for _ in 0..500 {
        let q = rng.angles(6);
        let j = chain.jacobian(&q);
        let (r0, _) = chain.forward(&q);
        for i in 0..6 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (rp, pp) = chain.forward(&qp);
            let (rm, pm) = chain.forward(&qm);
            let dp = (pp - pm) / (2.0 * h);
            let w = vee(&(((rp - rm) / (2.0 * h)) * r0.transpose()));
            for k in 0..3 {
                assert!((j[(k, i)] - dp[k]).abs() < 1e-8, "linear row {k} col {i}");
                assert!((j[(k + 3, i)] - w[k]).abs() < 1e-8, "angular row {k} col {i}");
            }
        }
    }
}

/// The text's link-to-link velocity propagation gives J qdot, and force propagation gives
/// J^T F, with and without a tool offset. Both paths are O(10) flops deep in O(1)
/// numbers: 1e-12 is ample.
#[test]
fn velocity_and_force_propagation_match_the_jacobian() {
    let with_tool = Config::from_toml(
        &crate::common::default_toml_with(
            "rotation_rpy = [0.0, 0.0, 0.0]",
            "rotation_rpy = [0.3, -0.2, 1.0]\ntranslation = [0.02, 0.01, 0.2]",
        )
        .replacen("translation = [0.0, 0.0, 0.0]\n", "", 1),
        "tool.toml",
        &Overrides::default(),
    )
    .unwrap();
    for c in [irb1400(), with_tool] {
        let chain = &c.robot().chain;
        let mut rng = Rng::new(4);
        for _ in 0..2000 {
            let q = rng.angles(6);
            let qd = rng.angles(6);
            let f = rng.vec6(100.0);
            let j = chain.jacobian(&q);
            let twist = chain.propagate_velocity(&q, &qd);
            assert!((twist - j * qd).abs().max() < 1e-12);
            let tau = chain.propagate_wrench(&q, &f);
            assert!(
                (tau - j.transpose() * f).abs().max() < 1e-10,
                "torques (N m, |F| ~ 100)"
            );
            assert!((tau - chain.joint_torques(&q, &f)).abs().max() < 1e-10);
        }
    }
}

/// Also for a generic chain that is not an IRB 1400 (7 joints, arbitrary DH).
#[test]
fn propagation_and_derivative_on_a_generic_7_joint_chain() {
    let mut rng = Rng::new(5);
    let joints: Vec<_> = (0..7)
        .map(|_| servoloop::kinematics::DhJoint {
            a: rng.uniform(-0.5, 0.5),
            alpha: rng.uniform(-3.0, 3.0),
            d: rng.uniform(-0.5, 0.5),
            theta_offset: rng.uniform(-1.0, 1.0),
        })
        .collect();
    let chain = Chain::from_dh(&joints, nalgebra::Isometry3::translation(0.0, 0.0, 0.1)).unwrap();
    for _ in 0..500 {
        let q = rng.angles(7);
        let qd = rng.angles(7);
        let j = chain.jacobian(&q);
        assert!((chain.propagate_velocity(&q, &qd) - j * qd).abs().max() < 1e-12);
        for i in 0..7 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += 1e-6;
            qm[i] -= 1e-6;
            let dp = (chain.forward(&qp).1 - chain.forward(&qm).1) / 2e-6;
            assert!((j.fixed_view::<3, 1>(0, i) - dp).norm() < 1e-8);
        }
        assert_eq!(j.column(7).norm(), 0.0, "padding column stays zero");
    }
}

/// With d6 = 0: det J = det J11 det J22, with the text's closed forms for both.
/// Determinants are products of O(0.1..1) lengths; 1e-9 relative (as the reference page
/// checked) allows for cancellation in the 6x6 LU.
#[test]
fn determinant_identities_with_d6_zero() {
    let text = crate::common::default_toml_with("d = 0.085", "d = 0.0");
    let c = Config::from_toml(&text, "d6zero.toml", &Overrides::default()).unwrap();
    let p = c.robot().closed_form.unwrap();
    assert_eq!(p.d6, 0.0);
    let mut rng = Rng::new(6);
    for _ in 0..5000 {
        let q = rng.angles(6);
        let j = c.robot().chain.jacobian(&q);
        let j6: Matrix6<f64> = j.fixed_columns::<6>(0).into_owned();
        let det11 = j6.fixed_view::<3, 3>(0, 0).determinant();
        let det22 = j6.fixed_view::<3, 3>(3, 3).determinant();
        let det = j6.determinant();
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-3);
        assert!(
            rel(det11, p.det_j11(&q)) < 1e-9,
            "det J11 {det11} vs {}",
            p.det_j11(&q)
        );
        assert!(rel(det22, Irb1400Params::det_j22(&q)) < 1e-9);
        assert!(rel(det, det11 * det22) < 1e-9);
        // Block lower-triangular: J12 = 0 when d6 = 0.
        assert!(j6.fixed_view::<3, 3>(0, 3).abs().max() < 1e-15);
    }
}

/// Solves the shoulder condition for q2 (bisection) at a given q3.
fn shoulder_q2(p: &Irb1400Params, q3: f64) -> f64 {
    let f = |q2: f64| p.shoulder_term(&joint_vec(&[0.0, q2, q3]));
    let (mut lo, mut hi) = (-1.2, 1.2);
    assert!(f(lo) * f(hi) < 0.0, "bracket");
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(lo) * f(mid) <= 0.0 { hi = mid } else { lo = mid }
    }
    0.5 * (lo + hi)
}

fn class_and_sigma(c: &Config, q: &JointVec) -> (SingularityClass, f64) {
    let a = analyze(c, q, Some(&Twist::zeros()), None).unwrap();
    (a.singularity, a.solution.sigma_min)
}

/// Each singular condition of the text's section 2.4 gives sigma_min < 1e-9 (an exact zero
/// up to rounding of O(1) entries) and the right class.
#[test]
fn singular_configurations_are_found_and_classified() {
    let c = irb1400();
    let p = params();
    let wrist = joint_vec(&[0.4, 0.3, -0.2, 0.7, 0.0, -0.5]);
    let q3 = 0.3;
    let shoulder = joint_vec(&[0.2, shoulder_q2(&p, q3), q3, 0.4, 0.6, 0.1]);
    assert!(p.shoulder_term(&shoulder).abs() < 1e-12);
    let elbow = joint_vec(&[0.1, 0.2, p.d4.atan2(p.a3), 0.3, 0.7, 0.0]);
    assert!(p.elbow_term(&elbow).abs() < 1e-12);
    for (q, want) in [
        (wrist, SingularityClass::Wrist),
        (shoulder, SingularityClass::Shoulder),
        (elbow, SingularityClass::Elbow),
    ] {
        let (class, sigma) = class_and_sigma(&c, &q);
        assert!(sigma < 1e-9, "{want:?}: sigma_min {sigma:e}");
        assert_eq!(class, want);
    }
    let far = joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2]);
    let (class, sigma) = class_and_sigma(&c, &far);
    assert_eq!(class, SingularityClass::None);
    assert!(
        sigma > c.servo().damping.eps,
        "far configuration has sigma_min {sigma}"
    );
}

/// A generic chain reports `unknown` when near-singular and `none` otherwise.
#[test]
fn a_generic_chain_is_unknown_near_a_singularity_and_none_elsewhere() {
    let text = crate::common::default_toml_with("closed_form = \"irb1400\"", "closed_form = \"none\"");
    let c = Config::from_toml(&text, "generic.toml", &Overrides::default()).unwrap();
    let (class, _) = class_and_sigma(&c, &joint_vec(&[0.4, 0.3, -0.2, 0.7, 0.0, -0.5]));
    assert_eq!(class, SingularityClass::Unknown);
    let (class, _) = class_and_sigma(&c, &joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2]));
    assert_eq!(class, SingularityClass::None);
}

/// The flange pose read off the closed-form Jacobian (what the servo step uses for pose
/// targets and tool-frame twists on the IRB 1400) is the chain's forward kinematics, to
/// 1e-12 (m and rotation-matrix entries; measured about 1e-15), all over the ranges.
#[test]
fn flange_pose_from_the_closed_form_matches_the_chain() {
    let config = irb1400();
    let chain = &config.robot().chain;
    let p = params();
    let mut rng = Rng::new(77);
    for _ in 0..5000 {
        let q = rng.joints_in_range(&config);
        let mut j = servoloop::kinematics::Jacobian::zeros();
        p.fill_padded(&q, &mut j);
        let (rot, point) = p.flange_pose(&q, &j);
        let f = chain.frames(&q);
        assert!(
            (point - f.flange).norm() < 1e-12,
            "{q:?}: {point:?} vs {:?}",
            f.flange
        );
        assert!(
            (rot - f.flange_rot).abs().max() < 1e-12,
            "{q:?}: {rot} vs {}",
            f.flange_rot
        );
    }
}

/// `rotation_vector` (the pose error's, with a series below 8 degrees) is the rotation's
/// axis times its angle: to 1e-10 of the angle in the series' range (its first omitted
/// term, 63 s^10 / 2816, is 4e-11 at 8 degrees; there it is more accurate than
/// nalgebra's `scaled_axis`, whose `acos` near 1 loses digits: 1e-3 relative at 4e-7 rad),
/// and to 1e-9 rad above it (`scaled_axis` itself), for angles up to pi - 0.01.
#[test]
fn rotation_vector_is_axis_times_angle() {
    let mut rng = Rng::new(91);
    for k in 0..20_000 {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        ));
        let angle = match k % 4 {
            0 => rng.uniform(0.0, 1e-6),
            1 => rng.uniform(0.1, 0.16),
            2 => rng.uniform(0.0, 0.2),
            _ => rng.uniform(0.0, std::f64::consts::PI - 0.01),
        };
        let r = nalgebra::Rotation3::from_axis_angle(&axis, angle);
        let want = axis.into_inner() * angle;
        let got = servoloop::kinematics::rotation_vector(r.matrix());
        let tol = if angle < 0.14 { 1e-10 * angle + 1e-15 } else { 1e-9 };
        assert!((got - want).norm() < tol, "angle {angle}: {got:?} vs {want:?}");
    }
}

/// `rotation_between(a, b)` (the pose error's form, read off the factors) is
/// `rotation_vector(a b^T)`: the same series on the same quantities summed in another
/// order, so to 1e-12 rad (rounding of 27 products), on both sides of the series' 8-degree
/// edge and for large rotations (the fallback).
#[test]
fn rotation_between_is_rotation_vector_of_the_product() {
    let mut rng = Rng::new(92);
    let random_rotation = |rng: &mut Rng, max_angle: f64| {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        ));
        nalgebra::Rotation3::from_axis_angle(&axis, rng.uniform(0.0, max_angle))
    };
    for k in 0..20_000 {
        let b = random_rotation(&mut rng, std::f64::consts::PI);
        let max = [0.1, 0.16, 3.0][k % 3];
        let a = random_rotation(&mut rng, max) * b;
        let want = servoloop::kinematics::rotation_vector(&(a.matrix() * b.matrix().transpose()));
        let got = servoloop::kinematics::rotation_between(a.matrix(), b.matrix());
        assert!((got - want).norm() < 1e-12, "{got:?} vs {want:?}");
    }
}

/// `quaternion_matrix` (the pose command's orientation, normalised by one division) is
/// nalgebra's rotation of the normalised quaternion, to 1e-15 per entry, for quaternions
/// anywhere in the accepted band (norm within 1e-3 of 1).
#[test]
fn quaternion_matrix_is_the_normalised_rotation() {
    let mut rng = Rng::new(93);
    for _ in 0..20_000 {
        let q = nalgebra::Quaternion::new(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        );
        let q = q * (rng.uniform(0.999, 1.001) / q.norm());
        let want = nalgebra::UnitQuaternion::from_quaternion(q).to_rotation_matrix();
        let got = servoloop::kinematics::quaternion_matrix(q.w, q.i, q.j, q.k);
        assert!((got - want.matrix()).amax() < 1e-15, "{q:?}: {got} vs {want}");
    }
}
