//! The jerk-limited output stage through the servo step (no IPC): adversarial command
//! sequences in the style of `step_props`, with the joint state integrated from the
//! published rates (as a robot would follow them) or thrown anywhere; ramps toward a
//! constant target keep their direction; a target changed mid-ramp is followed without a
//! stop. The bounds are the issue's: at the nominal period dt, for every joint and tick,
//! `|qdot_k - qdot_{k-1}| / dt <= amax` and `|qdot_k - 2 qdot_{k-1} + qdot_{k-2}| / dt^2 <=
//! jmax`, relative tolerance 1e-9 (the rates are O(1) rad/s, so rounding in the
//! differences is ~1e-13 of the bound; 1e-9 leaves room and still catches any real
//! violation, which would be of the order of the bound itself).

use proptest::prelude::*;
use servoloop::config::Config;
use servoloop::contract::{JointJogCommand, JointRates, JointState, StatusCode, TwistCommand};
use servoloop::kinematics::JointVec;
use servoloop::servo::step::{Inputs, Servo};

const DT: f64 = 1e-3;
const TICK_NS: u64 = 1_000_000;
const REL: f64 = 1e-9;

/// Checks one published sequence tick by tick; `stale` exempts the designed exception
/// (the tick that drops to zero at once, and the next one, whose jerk is measured against
/// that drop). Returns the number of exempted drops.
#[derive(Default)]
struct Checker {
    v1: Option<JointVec>,
    a1: Option<JointVec>,
    drops: u64,
}

impl Checker {
    fn check(&mut self, config: &Config, r: &JointRates) -> Result<(), TestCaseError> {
        let l = &config.robot().limits;
        let n = config.robot().dof();
        let v = JointVec::from_fn(|i, _| r.velocity[i]);
        let stale = r.status == StatusCode::StaleJointState as u32;
        for i in 0..n {
            prop_assert!(
                v[i].is_finite() && v[i].abs() <= l.velocity[i] * (1.0 + REL),
                "joint {i}: rate {}",
                v[i]
            );
        }
        let Some(v1) = self.v1 else {
            self.v1 = Some(v);
            return Ok(());
        };
        let a = (v - v1) / DT;
        if stale && v == JointVec::zeros() && v1 != JointVec::zeros() {
            self.drops += 1;
            self.v1 = Some(v);
            self.a1 = None;
            return Ok(());
        }
        for i in 0..n {
            prop_assert!(
                a[i].abs() <= l.acceleration[i] * (1.0 + REL),
                "joint {i}: acceleration {} > {}",
                a[i],
                l.acceleration[i]
            );
            if let Some(a1) = self.a1 {
                let j = (a[i] - a1[i]) / DT;
                prop_assert!(
                    j.abs() <= l.jerk[i] * (1.0 + REL),
                    "joint {i}: jerk {j} > {}",
                    l.jerk[i]
                );
            }
        }
        self.v1 = Some(v);
        self.a1 = Some(a);
        Ok(())
    }
}

#[derive(Clone, Debug)]
enum Msg {
    /// Twist in the base frame (m/s, rad/s), often at or past the speed limits.
    Twist([f64; 6]),
    /// Jog (rad/s), up to twice the velocity limits.
    Jog([f64; 8]),
    /// A joint state thrown anywhere in range (the robot "jumps": a reset, a bad encoder).
    Jump([f64; 8]),
    /// The joint states stop for this run (they go stale after `state_timeout`).
    Silence,
    /// A garbage twist (rejected: the last good command stays in force).
    Garbage,
    Nothing,
}

fn message(n: usize) -> impl Strategy<Value = Msg> {
    prop_oneof![
        4 => proptest::array::uniform6(-1.5..1.5f64).prop_map(Msg::Twist),
        3 => proptest::array::uniform8(-2.0..2.0f64).prop_map(move |mut v| {
            v.iter_mut().skip(n).for_each(|x| *x = 0.0);
            Msg::Jog(v)
        }),
        1 => proptest::array::uniform8(0.0..1.0f64).prop_map(Msg::Jump),
        1 => Just(Msg::Silence),
        1 => Just(Msg::Garbage),
        2 => Just(Msg::Nothing),
    ]
}

/// Runs a sequence; the joint state follows the published rates except after a `Jump`
/// (it restarts from there) or during `Silence`.
fn run(config: &Config, msgs: &[(Msg, u64)]) -> Result<(Servo, Checker), TestCaseError> {
    let l = config.robot().limits;
    let n = config.robot().dof();
    let mut servo = Servo::new(config);
    let mut q = *config.sim_initial();
    let mut now = 10_000_000_000u64;
    let mut seq = 0;
    let mut checker = Checker::default();
    // A jump can land a moving joint closer to a bound than any jerk-limited stop (the
    // designed case where the jerk bound wins), and during a silence the servo plans on
    // an old position while the robot moves on: the position check pauses for 0.5 s after
    // either, longer than any stop of these robots takes (amax / j + vmax / amax < 0.3 s).
    let mut jumped_at: Option<u64> = None;
    for (msg, ticks) in msgs {
        for k in 0..*ticks {
            now += TICK_NS;
            seq += 1;
            let mut inputs = Inputs::default();
            if k == 0 {
                match msg {
                    Msg::Twist(v) => {
                        inputs.twist = Some(TwistCommand::new(seq, now, Default::default(), *v));
                    }
                    Msg::Jog(v) => {
                        let mut velocity = *v;
                        for i in 0..n {
                            velocity[i] *= l.velocity[i];
                        }
                        inputs.jog = Some(JointJogCommand {
                            seq,
                            stamp_ns: now,
                            dof: n as u32,
                            reserved: 0,
                            velocity,
                        });
                    }
                    Msg::Jump(u) => {
                        jumped_at = Some(now);
                        for i in 0..n {
                            q[i] = l.lower[i] + u[i] * (l.upper[i] - l.lower[i]);
                        }
                    }
                    Msg::Silence => jumped_at = Some(now + ticks * TICK_NS),
                    Msg::Garbage => {
                        inputs.twist = Some(TwistCommand::new(seq, now, Default::default(), [f64::NAN; 6]));
                    }
                    Msg::Nothing => {}
                }
            }
            // Commands are re-sent every 20 ticks (a live source); some runs let them time out.
            if k > 0
                && k % 20 == 0
                && *ticks < 150
                && let Msg::Twist(v) = msg
            {
                inputs.twist = Some(TwistCommand::new(seq, now, Default::default(), *v));
            }
            if !matches!(msg, Msg::Silence) {
                let mut position = [0.0; 8];
                position[..n].copy_from_slice(&q.as_slice()[..n]);
                inputs.joint_state = Some(JointState {
                    seq,
                    stamp_ns: now,
                    dof: n as u32,
                    reserved: 0,
                    position,
                    velocity: [0.0; 8],
                });
            }
            let r = servo.step(&inputs, now).rates;
            checker.check(config, &r)?;
            let settled = jumped_at.is_none_or(|t| now > t + 500 * TICK_NS);
            for i in 0..n {
                let outside = |q: f64| (q - l.upper[i]).max(l.lower[i] - q).max(0.0);
                let before = outside(q[i]);
                q[i] += r.velocity[i] * DT;
                // A robot that follows the rates never crosses a hard bound, and one that
                // is past it (a jump) never moves further out.
                if settled {
                    prop_assert!(
                        outside(q[i]) <= before + 1e-12,
                        "joint {i} at {} outside [{}, {}]",
                        q[i],
                        l.lower[i],
                        l.upper[i]
                    );
                }
            }
        }
    }
    Ok((servo, checker))
}

fn sequence(n: usize) -> impl Strategy<Value = Vec<(Msg, u64)>> {
    proptest::collection::vec((message(n), prop_oneof![3 => 1u64..40, 1 => 100u64..400]), 10..60)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(120))]

    #[test]
    fn acceleration_and_jerk_hold_on_every_tick_on_the_default_robot(msgs in sequence(6)) {
        let config = crate::common::irb1400();
        prop_assert!(config.robot().limits.jerk_limited());
        let (servo, checker) = run(&config, &msgs)?;
        // Every drop to zero at once is a designed one, and counted.
        prop_assert_eq!(servo.counters.hard_stops, checker.drops);
    }

    #[test]
    fn acceleration_and_jerk_hold_on_every_tick_on_the_panda(msgs in sequence(7)) {
        let config = crate::common::shipped("panda");
        let (servo, checker) = run(&config, &msgs)?;
        prop_assert_eq!(servo.counters.hard_stops, checker.drops);
    }

    /// From a steady rate (reached through an earlier jog) to a new constant target: every
    /// change of the rate vector points along `target - start` (the tool's direction of
    /// motion is the commanded one while the speed ramps), and the target is reached.
    #[test]
    fn a_ramp_toward_a_constant_target_keeps_its_direction(
        start in proptest::array::uniform6(-0.9..0.9f64),
        target in proptest::array::uniform6(-0.9..0.9f64),
    ) {
        let config = crate::common::irb1400();
        let l = config.robot().limits;
        let scaled = |u: [f64; 6]| {
            let mut v = [0.0; 8];
            for i in 0..6 { v[i] = u[i] * l.velocity[i]; }
            v
        };
        let mut servo = Servo::new(&config);
        let q = crate::common::home();
        let mut now = 1_000_000_000u64;
        let mut tick = |servo: &mut Servo, seq: u64, jog: [f64; 8]| {
            now += TICK_NS;
            let mut position = [0.0; 8];
            position[..6].copy_from_slice(&q.as_slice()[..6]);
            let inputs = Inputs {
                joint_state: Some(JointState { seq, stamp_ns: now, dof: 6, reserved: 0, position, velocity: [0.0; 8] }),
                twist: None,
                jog: Some(JointJogCommand { seq, stamp_ns: now, dof: 6, reserved: 0, velocity: jog }),
                pose: None,
            };
            let r = servo.step(&inputs, now).rates;
            JointVec::from_fn(|i, _| r.velocity[i])
        };
        let (s, t) = (scaled(start), scaled(target));
        let mut v = JointVec::zeros();
        for k in 0..1000 { v = tick(&mut servo, k + 1, s); }
        let v_start = JointVec::from_fn(|i, _| s[i]);
        prop_assert!((v - v_start).norm() < 1e-12, "steady at the start rate");
        let line = JointVec::from_fn(|i, _| t[i]) - v_start;
        let u = line / line.norm();
        let mut reached = None;
        for k in 0..1000 {
            let next = tick(&mut servo, 2000 + k, t);
            let dv = next - v;
            if dv.norm() > 1e-9 {
                let off = (dv - u * dv.dot(&u)).norm();
                // Relative 1e-9, and an absolute floor of 1e-9 rad/s for the last steps of a
                // ramp, whose size is down to the rounding of the rates (a change of 1e-8
                // rad/s is 1e-16 of the speed): far below any drive's resolution.
                prop_assert!(off <= 1e-9 * dv.norm() + 1e-9, "tick {k}: change {dv:?} leaves the line by {off}");
                prop_assert!(dv.dot(&u) > 0.0, "tick {k}: moves backwards along the line: {dv:?}, left {:?}", JointVec::from_fn(|i, _| t[i]) - v);
            }
            v = next;
            if reached.is_none() && (v - JointVec::from_fn(|i, _| t[i])).norm() < 1e-12 {
                reached = Some(k);
            }
        }
        prop_assert!(reached.is_some(), "the target is reached within 1 s");
    }

    /// A new target mid-ramp, in a similar direction: followed without a stop (the speed
    /// never falls below half the smaller of the speed at the switch and the new target's),
    /// and the bounds hold through the switch. (At most 0.8 of the velocity limits: faster,
    /// the position stage would cap joint 5 held at home, 1.1 rad from its bound.)
    #[test]
    fn a_target_changed_mid_ramp_is_followed_without_a_stop(
        first in proptest::array::uniform6(0.2..0.6f64),
        factor in 0.4..1.0f64,
        tilt in proptest::array::uniform6(-0.2..0.2f64),
        switch_at in 5u64..200,
    ) {
        let config = crate::common::irb1400();
        let l = config.robot().limits;
        let jog = |u: &[f64]| {
            let mut v = [0.0; 8];
            for i in 0..6 { v[i] = (u[i]).clamp(-1.0, 1.0) * l.velocity[i]; }
            v
        };
        let second: Vec<f64> = (0..6).map(|i| first[i] * factor + tilt[i]).collect();
        let (a, b) = (jog(&first), jog(&second));
        let mut servo = Servo::new(&config);
        let mut checker = Checker::default();
        let q = crate::common::home();
        let mut position = [0.0; 8];
        position[..6].copy_from_slice(&q.as_slice()[..6]);
        let mut speed_at_switch = 0.0;
        for k in 1..=1500u64 {
            let now = 1_000_000_000 + k * TICK_NS;
            let cmd = if k < switch_at { a } else { b };
            let inputs = Inputs {
                joint_state: Some(JointState { seq: k, stamp_ns: now, dof: 6, reserved: 0, position, velocity: [0.0; 8] }),
                twist: None,
                jog: Some(JointJogCommand { seq: k, stamp_ns: now, dof: 6, reserved: 0, velocity: cmd }),
                pose: None,
            };
            let r = servo.step(&inputs, now).rates;
            checker.check(&config, &r)?;
            let speed = r.velocity.iter().map(|x| x * x).sum::<f64>().sqrt();
            if k == switch_at { speed_at_switch = speed; }
            if k > switch_at {
                let target = b.iter().map(|x| x * x).sum::<f64>().sqrt();
                prop_assert!(speed >= 0.5 * speed_at_switch.min(target), "tick {k}: speed {speed} (at the switch {speed_at_switch})");
            }
            if k == 1500 {
                for i in 0..6 { prop_assert!((r.velocity[i] - b[i]).abs() < 1e-12, "joint {i}: {} for {}", r.velocity[i], b[i]); }
            }
        }
    }
}
