//! Joint limits: property tests over arbitrary inputs, plus a closed-loop run into a bound.

use proptest::prelude::*;
use servoloop::kinematics::limits::JointLimits;
use servoloop::kinematics::{JointVec, joint_vec};

/// The default robot's limits without its jerk limits: `apply`'s acceleration stage is
/// what these tests pin (the jerk-limited output stage has its own, tests/integration/jerk.rs).
fn limits() -> JointLimits {
    let mut l = crate::common::irb1400().robot().limits;
    l.jerk = JointVec::zeros();
    l
}

const DT: f64 = 0.001;
/// Floating-point slack for "<=" checks on values of O(1..10): a few ulp.
const SLACK: f64 = 1e-12;

fn joints(range: f64) -> impl Strategy<Value = JointVec> {
    proptest::collection::vec(-range..range, 6).prop_map(|v| joint_vec(&v))
}

/// A previous command that the limits themselves could have produced: inside the box.
fn prev_command() -> impl Strategy<Value = JointVec> {
    proptest::collection::vec(-1.0..1.0f64, 6).prop_map(|v| {
        let l = limits();
        let mut p = JointVec::zeros();
        for i in 0..6 {
            p[i] = v[i] * l.velocity[i];
        }
        p
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    /// Velocity limits hold for any input, including huge and non-finite desired rates, and
    /// acceleration limits hold relative to the previous command whenever the position
    /// stage did not have to cut (position safety has precedence).
    #[test]
    fn velocity_and_acceleration_limits_hold(
        q in joints(3.5),
        desired in joints(1e3),
        nan_at in proptest::option::of(0usize..6),
        prev in prev_command(),
    ) {
        let l = limits();
        let mut desired = desired;
        if let Some(i) = nan_at { desired[i] = f64::NAN; }
        let out = l.apply(&q, &desired, Some(&prev), DT);
        for i in 0..6 {
            prop_assert!(out.qdot[i].is_finite());
            prop_assert!(out.qdot[i].abs() <= l.velocity[i] * (1.0 + SLACK));
            if out.position_limited == 0 {
                prop_assert!((out.qdot[i] - prev[i]).abs() <= l.acceleration[i] * DT * (1.0 + SLACK) + SLACK);
            }
        }
        prop_assert!(out.qdot.iter().skip(6).all(|x| *x == 0.0));
    }

    /// Inside the margin of a bound there is no motion further toward it; motion away is
    /// never blocked by the position stage.
    #[test]
    fn no_motion_toward_a_bound_inside_the_margin(
        joint in 0usize..6,
        depth in 0.0..1.0f64,
        at_upper in any::<bool>(),
        desired in joints(10.0),
    ) {
        let l = limits();
        let mut q = JointVec::zeros();
        // `depth` 0..1 of the margin, or past the bound itself.
        let inside = depth * 2.0 * l.position_margin;
        q[joint] = if at_upper { l.upper[joint] - l.position_margin + inside } else { l.lower[joint] + l.position_margin - inside };
        let out = l.apply(&q, &desired, None, DT);
        if at_upper {
            prop_assert!(out.qdot[joint] <= 0.0);
        } else {
            prop_assert!(out.qdot[joint] >= 0.0);
        }
        // Away from the bound: the velocity-limited rate passes unchanged.
        let away = if at_upper { desired[joint] < 0.0 } else { desired[joint] > 0.0 };
        if away {
            let expected = desired[joint] * out.velocity_scale;
            prop_assert!((out.qdot[joint] - expected).abs() <= SLACK * expected.abs().max(1.0));
        }
    }

    /// Velocity scaling keeps the direction: far from position bounds and without an
    /// acceleration limit, the output is `s * desired` with one scale `s` in (0, 1].
    #[test]
    fn velocity_scaling_keeps_direction(desired in joints(50.0)) {
        let l = limits();
        let out = l.apply(&JointVec::zeros(), &desired, None, DT);
        prop_assert!(out.velocity_scale > 0.0 && out.velocity_scale <= 1.0);
        let expected = desired * out.velocity_scale;
        prop_assert!((out.qdot - expected).norm() <= SLACK * desired.norm().max(1.0));
        // and the scale is the largest one that fits: some joint sits at its limit
        if out.velocity_scale < 1.0 {
            let at_limit = (0..6).any(|i| (out.qdot[i].abs() - l.velocity[i]).abs() < 1e-9);
            prop_assert!(at_limit);
        }
    }
}

/// Closed loop: each joint driven at full speed toward each bound, integrating the command
/// (q += qdot dt), never passes `bound - margin`, comes to rest there, and never needs more
/// than its acceleration limit (checked on every tick, position stage included).
#[test]
fn driving_into_a_bound_stops_at_the_margin_within_acceleration_limits() {
    let l = limits();
    for joint in 0..6 {
        for dir in [1.0, -1.0] {
            let mut q = JointVec::zeros();
            let mut prev = JointVec::zeros();
            let mut desired = JointVec::zeros();
            desired[joint] = dir * 100.0;
            let bound = if dir > 0.0 {
                l.upper[joint] - l.position_margin
            } else {
                l.lower[joint] + l.position_margin
            };
            for _ in 0..20_000 {
                let out = l.apply(&q, &desired, Some(&prev), DT);
                let dv = (out.qdot[joint] - prev[joint]).abs();
                assert!(
                    dv <= l.acceleration[joint] * DT * (1.0 + 1e-9),
                    "joint {joint}: dv {dv}"
                );
                prev = out.qdot;
                q += out.qdot * DT;
                assert!(
                    dir * (q[joint] - bound) <= 1e-12,
                    "joint {joint} passed its margin: {}",
                    q[joint]
                );
            }
            assert!(
                (q[joint] - bound).abs() < 1e-3,
                "joint {joint} stopped short: {} vs {bound}",
                q[joint]
            );
            assert!(prev[joint].abs() < 1e-6, "and is at rest");
        }
    }
}
