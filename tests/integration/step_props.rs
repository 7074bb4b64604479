//! Property tests of the servo step over random and adversarial input sequences: huge
//! twists, NaN/inf in any field, configurations exactly at singularities and at the
//! joint limits, dof mismatches, stamps from the future. Whatever arrives, every published
//! rate is finite and within the velocity limits, and the acceleration limit holds between
//! consecutive commands (except the designed hard stops: a stale joint state, and the
//! position limit's hard-bound case, flagged JOINT_LIMIT).

use proptest::prelude::*;
use servoloop::contract::{JointJogCommand, JointRates, JointState, StatusCode, TwistCommand};
use servoloop::servo::step::{Inputs, Servo};

const TICK_NS: u64 = 1_000_000;

/// A float that is often ordinary, sometimes huge, sometimes not a number at all.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -2.0..2.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => -1e12..1e12f64,
        1 => Just(0.0),
    ]
}

/// Joint positions: random in range, exactly singular, or exactly at a bound.
fn joints() -> impl Strategy<Value = [f64; 8]> {
    let c = crate::common::irb1400();
    let (lo, hi) = (c.robot().limits.lower, c.robot().limits.upper);
    (
        proptest::collection::vec(0.0..1.0f64, 6),
        0usize..5,
        proptest::collection::vec(wild(), 8),
    )
        .prop_map(move |(u, special, noise)| {
            let mut q = [0.0; 8];
            for i in 0..6 {
                q[i] = lo[i] + u[i] * (hi[i] - lo[i]);
            }
            match special {
                0 => q[4] = 0.0,   // wrist singularity
                1 => q[0] = hi[0], // exactly at a bound
                2 => q[2] = lo[2],
                3 => q[(noise[0].abs() as usize) % 8] = noise[1], // anything, anywhere
                _ => {}
            }
            q
        })
}

#[derive(Clone, Debug)]
enum Msg {
    State { q: [f64; 8], dof: u32, future: bool },
    Twist { v: [f64; 6], frame: u32 },
    Jog { v: [f64; 8], dof: u32 },
    Nothing,
}

fn message() -> impl Strategy<Value = Msg> {
    prop_oneof![
        4 => (joints(), prop_oneof![8 => Just(6u32), 1 => 0u32..10], proptest::bool::weighted(0.05))
            .prop_map(|(q, dof, future)| Msg::State { q, dof, future }),
        3 => (proptest::array::uniform6(wild()), prop_oneof![8 => 0u32..2, 1 => 2u32..5])
            .prop_map(|(v, frame)| Msg::Twist { v, frame }),
        2 => (proptest::array::uniform8(wild()), prop_oneof![8 => Just(6u32), 1 => 0u32..10])
            .prop_map(|(v, dof)| Msg::Jog { v, dof }),
        1 => Just(Msg::Nothing),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn every_published_rate_is_safe(msgs in proptest::collection::vec((message(), 1u64..40), 20..200)) {
        let config = crate::common::irb1400();
        let l = config.robot().limits;
        let mut servo = Servo::new(&config);
        let mut now = 10_000_000_000u64;
        let mut prev = JointRates::default();
        let mut seq = 0;
        for (msg, ticks) in msgs {
            for k in 0..ticks {
                now += TICK_NS;
                seq += 1;
                let mut inputs = Inputs::default();
                // The message arrives on the first tick of its run, then nothing new.
                if k == 0 {
                    match &msg {
                        Msg::State { q, dof, future } => {
                            let stamp_ns = if *future { now + 10_000_000_000 } else { now };
                            inputs.joint_state = Some(JointState { seq, stamp_ns, dof: *dof, reserved: 0, position: *q, velocity: [0.0; 8] });
                        }
                        Msg::Twist { v, frame } => {
                            inputs.twist = Some(TwistCommand { seq, stamp_ns: now, frame: *frame, reserved: 0, linear: [v[0], v[1], v[2]], angular: [v[3], v[4], v[5]] });
                        }
                        Msg::Jog { v, dof } => {
                            inputs.jog = Some(JointJogCommand { seq, stamp_ns: now, dof: *dof, reserved: 0, velocity: *v });
                        }
                        Msg::Nothing => {}
                    }
                }
                let r = servo.step(&inputs, now).rates;
                let hard_stop = r.status == StatusCode::StaleJointState as u32
                    || prev.status == StatusCode::StaleJointState as u32
                    || r.flags & StatusCode::JointLimit.flag() != 0;
                for i in 0..8 {
                    let v = r.velocity[i];
                    prop_assert!(v.is_finite(), "non-finite rate {v}");
                    if i < 6 {
                        prop_assert!(v.abs() <= l.velocity[i] * (1.0 + 1e-12), "joint {i}: {v}");
                        if !hard_stop {
                            prop_assert!((v - prev.velocity[i]).abs() <= l.acceleration[i] * 1e-3 * (1.0 + 1e-9) + 1e-12, "joint {i}: {v} after {} flags {:b} -> {:b}", prev.velocity[i], prev.flags, r.flags);
                        }
                    } else {
                        prop_assert_eq!(v, 0.0);
                    }
                }
                prop_assert!(r.sigma_min.is_finite() && r.damping.is_finite() && r.scale.is_finite());
                prev = r;
            }
        }
    }
}
