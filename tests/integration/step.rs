//! The servo step as a pure function, with a simulated clock and no IPC.

use crate::common::home;
use servoloop::contract::{
    FRAME_BASE, FRAME_TOOL, JointJogCommand, JointRates, JointState, RejectReason, StatusCode, TwistCommand,
};
use servoloop::kinematics::{JointVec, Twist, joint_vec, tool_twist_to_base};
use servoloop::servo::step::{Inputs, Servo};

const TICK_NS: u64 = 1_000_000; // 1 kHz, the default rate

fn js(seq: u64, stamp_ns: u64, q: &JointVec) -> JointState {
    let mut position = [0.0; 8];
    position[..6].copy_from_slice(&q.as_slice()[..6]);
    JointState {
        seq,
        stamp_ns,
        dof: 6,
        reserved: 0,
        position,
        velocity: [0.0; 8],
    }
}

fn twist(seq: u64, stamp_ns: u64, frame: u32, v: [f64; 6]) -> TwistCommand {
    TwistCommand {
        seq,
        stamp_ns,
        frame,
        reserved: 0,
        linear: [v[0], v[1], v[2]],
        angular: [v[3], v[4], v[5]],
    }
}

fn jog(seq: u64, stamp_ns: u64, v: [f64; 6]) -> JointJogCommand {
    let mut velocity = [0.0; 8];
    velocity[..6].copy_from_slice(&v);
    JointJogCommand {
        seq,
        stamp_ns,
        dof: 6,
        reserved: 0,
        velocity,
    }
}

fn status(r: &JointRates) -> StatusCode {
    StatusCode::from_u32(r.status).unwrap()
}

fn vel(r: &JointRates) -> JointVec {
    joint_vec(&r.velocity[..6])
}

/// A servo plus a simulated clock and a joint-state source at the home pose.
struct Rig {
    servo: Servo,
    now: u64,
    js_seq: u64,
    q: JointVec,
}

impl Rig {
    fn new() -> Self {
        Self {
            servo: Servo::new(&crate::common::irb1400()),
            now: 1_000_000_000,
            js_seq: 0,
            q: home(),
        }
    }
    /// One tick with a fresh joint state and the given commands.
    fn tick(&mut self, twist: Option<TwistCommand>, jog: Option<JointJogCommand>) -> JointRates {
        self.now += TICK_NS;
        self.js_seq += 1;
        let inputs = Inputs {
            joint_state: Some(js(self.js_seq, self.now, &self.q)),
            twist,
            jog,
            pose: None,
        };
        self.servo.step(&inputs, self.now).rates
    }
    fn ticks(
        &mut self,
        n: usize,
        mut cmd: impl FnMut(u64, u64) -> (Option<TwistCommand>, Option<JointJogCommand>),
    ) -> JointRates {
        let mut last = JointRates::default();
        for k in 0..n {
            let (t, j) = cmd(k as u64 + 1, self.now + TICK_NS);
            last = self.tick(t, j);
        }
        last
    }
}

#[test]
fn no_joint_state_is_stale_and_zero() {
    let mut s = Servo::new(&crate::common::irb1400());
    let out = s.step(&Inputs::default(), 5_000_000_000);
    assert_eq!(status(&out.rates), StatusCode::StaleJointState);
    assert!(out.rates.velocity.iter().all(|v| *v == 0.0));
    assert_eq!(out.rates.sigma_min, -1.0);
}

#[test]
fn no_command_holds_zero() {
    let mut rig = Rig::new();
    let r = rig.tick(None, None);
    assert_eq!(status(&r), StatusCode::NoCommand);
    assert!(r.velocity.iter().all(|v| *v == 0.0));
    assert!(r.sigma_min > 0.0, "sigma_min reported even without a command");
}

/// A constant twist ramps up within the acceleration limit, then J qdot = V exactly.
#[test]
fn twist_ramps_up_then_reproduces_the_twist() {
    let mut rig = Rig::new();
    let v = [0.05, 0.02, -0.03, 0.1, 0.0, 0.05];
    let limits = crate::common::irb1400().robot().limits;
    let mut prev = JointVec::zeros();
    let mut saw_scaled = false;
    for k in 1..=200u64 {
        let now = rig.now + TICK_NS;
        let r = rig.tick(Some(twist(k, now, FRAME_BASE, v)), None);
        for i in 0..6 {
            assert!((r.velocity[i] - prev[i]).abs() <= limits.acceleration[i] * 1e-3 * (1.0 + 1e-12));
        }
        // The default robot is jerk-limited: its start is a ramp (RAMPING).
        saw_scaled |= status(&r) == StatusCode::Ramping;
        prev = vel(&r);
    }
    assert!(saw_scaled, "the start is jerk- and acceleration-limited");
    let r = rig.tick(Some(twist(201, rig.now + TICK_NS, FRAME_BASE, v)), None);
    assert_eq!(status(&r), StatusCode::Ok);
    let j = crate::common::irb1400().robot().chain.jacobian(&home());
    assert!((j * vel(&r) - Twist::from_row_slice(&v)).norm() < 1e-9);
}

#[test]
fn tool_frame_twist_uses_the_current_orientation() {
    let mut rig = Rig::new();
    let v = [0.0, 0.01, 0.03, 0.0, 0.0, 0.2];
    let r = rig.ticks(300, |k, now| (Some(twist(k, now, FRAME_TOOL, v)), None));
    let c = crate::common::irb1400();
    let (rot, _) = c.robot().chain.forward(&home());
    let want = tool_twist_to_base(&rot, &Twist::from_row_slice(&v));
    assert!((c.robot().chain.jacobian(&home()) * vel(&r) - want).norm() < 1e-9);
}

/// The newest command of either kind is in force.
#[test]
fn newest_command_of_either_kind_wins() {
    let mut rig = Rig::new();
    let j = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
    let r = rig.ticks(100, |k, now| (None, Some(jog(k, now, j))));
    assert!((r.velocity[0] - 0.1).abs() < 1e-12);
    let v = [0.0, 0.0, 0.0, 0.0, 0.0, 0.1];
    let r = rig.ticks(300, |k, now| (Some(twist(k, now, FRAME_BASE, v)), None));
    let c = crate::common::irb1400();
    assert!((c.robot().chain.jacobian(&home()) * vel(&r) - Twist::from_row_slice(&v)).norm() < 1e-9);
    // Both in one tick: the later stamp wins.
    let now = rig.now + TICK_NS;
    rig.tick(
        Some(twist(1000, now - 10, FRAME_BASE, v)),
        Some(jog(1001, now - 5, j)),
    );
    assert_eq!(rig.servo.last_output().command_seq, 1001);
}

/// Command timeout: deceleration within the acceleration and jerk limits, then zero; a
/// new command resumes.
#[test]
fn command_timeout_decelerates_and_resumes() {
    let mut rig = Rig::new();
    let j = [1.5, 0.0, 0.0, 4.0, 0.0, 0.0];
    let last_cmd = rig.now + 500 * TICK_NS;
    rig.ticks(500, |k, now| (None, Some(jog(k, now, j))));
    let limits = crate::common::irb1400().robot().limits;
    let mut prev = vel(rig.servo.last_output());
    let mut prev_accel = JointVec::zeros();
    let mut zero_at = None;
    for k in 0..1000u64 {
        let r = rig.tick(None, None);
        for i in 0..6 {
            let accel = (r.velocity[i] - prev[i]) / 1e-3;
            assert!(accel.abs() <= limits.acceleration[i] * (1.0 + 1e-9));
            assert!((accel - prev_accel[i]).abs() / 1e-3 <= limits.jerk[i] * (1.0 + 1e-9));
            prev_accel[i] = accel;
        }
        prev = vel(&r);
        let age = rig.now - last_cmd;
        if age <= 100_000_000 {
            assert_ne!(
                status(&r),
                StatusCode::CommandTimeout,
                "tick {k}: not before the timeout"
            );
        } else {
            assert_eq!(status(&r), StatusCode::CommandTimeout);
        }
        if zero_at.is_none() && r.velocity.iter().all(|v| *v == 0.0) {
            zero_at = Some(age);
        }
    }
    // One time law on the line: the tightest joint sets the pace, joint 4 with 4 rad/s at
    // 20 rad/s^2 and 1000 rad/s^3, V/A + A/J = 0.2 + 0.02 s (joint 1 alone: 0.1875 +
    // 0.02 s), after the 0.1 s timeout. Tolerance: 3 ticks.
    let zero_at = zero_at.expect("reaches zero") as f64 * 1e-9;
    assert!((zero_at - 0.32).abs() < 0.003, "zero after {zero_at} s");
    assert!(prev.iter().all(|v| *v == 0.0), "and holds zero");
    let r = rig.ticks(10, |k, now| (None, Some(jog(2000 + k, now, j))));
    assert!(r.velocity[0] > 0.0);
}

#[test]
fn stale_joint_state_gives_zero_at_once_and_recovers() {
    let mut rig = Rig::new();
    let j = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
    rig.ticks(200, |k, now| (None, Some(jog(k, now, j))));
    let last_js = rig.now;
    let mut s = rig.servo.clone();
    let mut now = rig.now;
    for k in 0..100u64 {
        now += TICK_NS;
        let out = s.step(
            &Inputs {
                jog: Some(jog(1000 + k, now, j)),
                ..Default::default()
            },
            now,
        );
        if now - last_js > 50_000_000 {
            assert_eq!(status(&out.rates), StatusCode::StaleJointState);
            assert!(out.rates.velocity.iter().all(|v| *v == 0.0));
        } else {
            assert_eq!(status(&out.rates), StatusCode::Ok);
        }
    }
    // Fresh samples resume, ramping from zero.
    let out = s.step(
        &Inputs {
            joint_state: Some(js(9999, now, &home())),
            jog: Some(jog(5000, now, j)),
            twist: None,
            pose: None,
        },
        now,
    );
    assert_eq!(status(&out.rates), StatusCode::Ramping);
    // Jerk-limited from rest: the first step is at most jmax dt^2 (400e-6 rad/s).
    assert!(out.rates.velocity[0] > 0.0 && out.rates.velocity[0] <= 400.0 * 1e-6 + 1e-12);
}

/// Every class of bad message is rejected, counted, reported, and the last good data kept.
#[test]
fn bad_messages_are_rejected_and_the_last_good_data_kept() {
    let mut rig = Rig::new();
    let j = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
    let good = rig.ticks(100, |k, now| (None, Some(jog(k, now, j))));
    let now = rig.now + TICK_NS;
    let mut nan_js = js(500, now, &home());
    nan_js.velocity[7] = f64::NAN; // even in the padding
    let mut wrong_dof = js(501, now, &home());
    wrong_dof.dof = 5;
    let mut far = js(502, now, &home());
    far.position[1] = 3.0; // joint 2's range is +-1.22 rad
    let future = js(503, now + 1_000_000_000, &home());
    let cases: Vec<(Inputs, u32, RejectReason)> = vec![
        (
            Inputs {
                joint_state: Some(nan_js),
                ..Default::default()
            },
            1,
            RejectReason::NonFinite,
        ),
        (
            Inputs {
                joint_state: Some(wrong_dof),
                ..Default::default()
            },
            1,
            RejectReason::WrongDof,
        ),
        (
            Inputs {
                joint_state: Some(far),
                ..Default::default()
            },
            1,
            RejectReason::OutOfRange,
        ),
        (
            Inputs {
                joint_state: Some(future),
                ..Default::default()
            },
            1,
            RejectReason::FutureStamp,
        ),
        (
            Inputs {
                twist: Some(twist(600, now, 7, [0.0; 6])),
                ..Default::default()
            },
            2,
            RejectReason::BadFrame,
        ),
        (
            Inputs {
                twist: Some(twist(601, now, 0, [50.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
                ..Default::default()
            },
            2,
            RejectReason::OutOfRange,
        ),
        (
            Inputs {
                twist: Some(twist(602, now, 0, [0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0])),
                ..Default::default()
            },
            2,
            RejectReason::NonFinite,
        ),
        (
            Inputs {
                jog: Some(JointJogCommand {
                    dof: 9,
                    ..jog(603, now, j)
                }),
                ..Default::default()
            },
            3,
            RejectReason::WrongDof,
        ),
        (
            Inputs {
                jog: Some(jog(604, now, [100.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
                ..Default::default()
            },
            3,
            RejectReason::OutOfRange,
        ),
    ];
    let n = cases.len() as u64;
    for (k, (mut inputs, channel, reason)) in cases.into_iter().enumerate() {
        let t = rig.now + TICK_NS;
        rig.now = t;
        // Keep a good joint state flowing unless the case is about the joint state.
        if inputs.joint_state.is_none() {
            rig.js_seq += 1;
            inputs.joint_state = Some(js(rig.js_seq, t, &home()));
        }
        let out = rig.servo.step(&inputs, t);
        assert_eq!(
            out.rejected.map(|(c, r)| (c as u32, r)),
            Some((channel, reason)),
            "case {k}"
        );
        assert_eq!(status(&out.rates), StatusCode::InvalidInput, "case {k}");
        assert_eq!(
            out.rates.command_seq, good.command_seq,
            "case {k}: last good command in force"
        );
        assert!(
            (out.rates.velocity[0] - 0.2).abs() < 1e-12,
            "case {k}: last good output kept"
        );
    }
    let c = rig.servo.counters;
    assert_eq!(c.rejected_joint_state + c.rejected_twist + c.rejected_jog, n);
    assert_eq!(
        (c.rejected_joint_state, c.rejected_twist, c.rejected_jog),
        (4, 3, 2)
    );
    // Good messages on every channel clear INVALID_INPUT.
    let r = rig.tick(
        Some(twist(700, rig.now + TICK_NS, 0, [0.0; 6])),
        Some(jog(701, rig.now + TICK_NS, j)),
    );
    assert_eq!(r.flags & StatusCode::InvalidInput.flag(), 0);
}

/// A seq that goes backwards is a restart: counted once, accepted, no rejection.
#[test]
fn seq_going_backwards_is_a_publisher_restart() {
    let mut rig = Rig::new();
    rig.ticks(10, |_, _| (None, None));
    rig.js_seq = 0; // the controller restarted
    rig.now += TICK_NS;
    let out = rig.servo.step(
        &Inputs {
            joint_state: Some(js(1, rig.now, &home())),
            ..Default::default()
        },
        rig.now,
    );
    assert!(out.restart_seen);
    assert!(out.rejected.is_none());
    assert_eq!(rig.servo.counters.publisher_restarts, 1);
    assert_eq!(out.rates.joint_state_seq, 1);
}

/// At the wrist singularity: DAMPED, finite, within velocity limits.
#[test]
fn wrist_singularity_is_damped() {
    let mut rig = Rig::new();
    rig.q = joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.0, 0.2]);
    let v = [0.0, 0.0, 0.0, 0.5, 0.3, 0.0];
    let r = rig.ticks(500, |k, now| (Some(twist(k, now, FRAME_BASE, v)), None));
    assert_ne!(r.flags & StatusCode::Damped.flag(), 0);
    assert!(r.damping > 0.0 && r.sigma_min < 1e-9);
    let l = crate::common::irb1400().robot().limits;
    for i in 0..6 {
        assert!(r.velocity[i].is_finite() && r.velocity[i].abs() <= l.velocity[i]);
    }
}

/// A jog into a bound, integrated: JOINT_LIMIT, and the joint stops at the margin.
#[test]
fn jog_into_a_limit_stops_at_the_margin() {
    let mut rig = Rig::new();
    let l = crate::common::irb1400().robot().limits;
    let j = [0.0, 0.0, 1.9, 0.0, 0.0, 0.0];
    let mut saw_limit = false;
    for k in 1..=3000u64 {
        let now = rig.now + TICK_NS;
        let r = rig.tick(None, Some(jog(k, now, j)));
        saw_limit |= r.flags & StatusCode::JointLimit.flag() != 0;
        rig.q[2] += r.velocity[2] * 1e-3;
        assert!(
            rig.q[2] <= l.upper[2] - l.position_margin + 1e-12,
            "tick {k}: q {} margin at {}",
            rig.q[2],
            l.upper[2] - l.position_margin
        );
    }
    assert!(saw_limit);
    // With jerk limits the braking profile starts early by the shaper's worst lag behind
    // it, (2/3) (1.5 amax)^3 / j^2 = (2/3) 12^3 / 400^2 = 7.2 mrad, plus one tick at the
    // speed where braking began, 1.9 mrad (see `JointLimits::jerk_lag`): the joint rests
    // between that and the margin, within 1 mrad.
    let lag = 2.0 / 3.0 * (1.5f64 * l.acceleration[2]).powi(3) / l.jerk[2].powi(2) + 1.9e-3;
    let stop = l.upper[2] - l.position_margin;
    assert!(
        rig.q[2] > stop - lag - 1e-3 && rig.q[2] <= stop,
        "rests at {}",
        rig.q[2]
    );
}

#[test]
fn status_changes_are_counted() {
    let mut rig = Rig::new();
    rig.tick(None, None); // STALE (initial) -> NO_COMMAND: first tick sees a fresh state
    let before = rig.servo.counters.status_changes;
    rig.ticks(5, |_, _| (None, None));
    assert_eq!(rig.servo.counters.status_changes, before, "no change, no count");
    rig.ticks(5, |k, now| (None, Some(jog(k, now, [0.0; 6]))));
    assert_eq!(rig.servo.counters.status_changes, before + 1, "NO_COMMAND -> OK");
}

/// The final message is zero, flagged FLAG_FINAL, and becomes the last output, so the
/// daemon's final status reports it too.
#[test]
fn final_rates_are_zero_flagged_and_the_last_output() {
    let mut rig = Rig::new();
    let v = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0];
    let moving = rig.ticks(300, |k, now| (Some(twist(k, now, FRAME_BASE, v)), None));
    assert!(vel(&moving).norm() > 0.0);
    let fin = rig.servo.final_rates(rig.now + TICK_NS);
    assert!(fin.velocity.iter().all(|x| *x == 0.0));
    assert_ne!(fin.flags & servoloop::contract::FLAG_FINAL, 0);
    assert_eq!(fin.seq, moving.seq + 1);
    assert_eq!(*rig.servo.last_output(), fin);
}

/// A triggered servo at the default 1 kHz, fed a sample every `cycle_ns` (the `late`
/// sample index, if any, comes 100 ms late: a pause) and a +x twist from the 20th sample:
/// the time (s) from the first commanded answer until the rates reach 99% of their
/// steady value, and the largest change of one joint's rate in one answer over `amax T`.
fn ramp_behind(cycle_ns: u64, late: Option<u64>) -> (f64, f64) {
    let text = crate::common::default_toml_with("mode = \"clocked\"", "mode = \"triggered\"");
    let config = servoloop::config::Config::from_toml(&text, "triggered", &Default::default()).unwrap();
    let amax = config.robot().limits.acceleration;
    let mut servo = Servo::new(&config);
    let q = home();
    let mut now = 1_000_000_000u64;
    let mut rates: Vec<(u64, JointVec)> = Vec::new();
    for k in 1..=1500u64 {
        now += cycle_ns + if Some(k) == late { 100_000_000 } else { 0 };
        let command = (k >= 20).then(|| twist(k, now, FRAME_BASE, [0.2, 0.0, 0.0, 0.0, 0.0, 0.0]));
        let inputs = Inputs {
            joint_state: Some(js(k, now, &q)),
            twist: command,
            jog: None,
            pose: None,
        };
        let r = servo.step(&inputs, now).rates;
        if k >= 20 {
            rates.push((now, vel(&r)));
        }
    }
    let steady = rates.last().unwrap().1;
    let start = rates[0].0;
    let settled = rates
        .iter()
        .find(|(_, v)| (v - steady).norm() <= 0.01 * steady.norm())
        .unwrap()
        .0;
    let mut per_answer: f64 = 0.0;
    for w in rates.windows(2) {
        for j in 0..6 {
            per_answer = per_answer.max((w[1].1[j] - w[0].1[j]).abs() / (amax[j] * 1e-3));
        }
    }
    ((settled - start) as f64 * 1e-9, per_answer)
}

/// Behind a controller slower than the rate (EGM's 4 ms cycle at the shipped 1 kHz) each
/// answer advances the time law by the cycle, so the arm ramps in the same wall-clock time
/// as behind a 1 kHz controller (within one 4 ms cycle: the answers' spacing), where one
/// step per sample took four times as long; one answer changes a rate by at most the
/// cycle's four steps. A 1.5 ms cycle gets one step per sample (a step more would change
/// the rates faster than the limits in the controller's own cycle): slower, never faster.
#[test]
fn a_slow_controller_ramps_in_the_time_a_fast_one_does() {
    let (fast, fast_step) = ramp_behind(1_000_000, None);
    let (slow, slow_step) = ramp_behind(4_000_000, None);
    assert!(
        fast > 0.02,
        "the ramp takes {fast} s at 1 kHz: too short to compare"
    );
    assert!(
        (slow - fast).abs() <= 0.004 + 1e-9,
        "ramp {slow} s behind 4 ms, {fast} s behind 1 ms"
    );
    assert!(
        fast_step <= 1.0 + 1e-9,
        "{fast_step} steps' change in one 1 ms answer"
    );
    assert!(
        slow_step <= 4.0 + 1e-9,
        "{slow_step} steps' change in one 4 ms answer"
    );
    assert!(
        slow_step > 3.0,
        "{slow_step} steps' change at most in one 4 ms answer"
    );
    let (odd, odd_step) = ramp_behind(1_500_000, None);
    assert!(
        odd_step <= 1.0 + 1e-9,
        "{odd_step} steps' change in one 1.5 ms answer"
    );
    assert!(odd >= fast, "ramp {odd} s behind 1.5 ms, {fast} s behind 1 ms");
}

/// The cycle is the median of the recent intervals: a 100 ms pause in the 4 ms samples
/// (before the command) neither makes the next answers take the pause's steps nor
/// forgets the cycle.
#[test]
fn a_pause_does_not_change_the_measured_cycle() {
    let (plain, plain_step) = ramp_behind(4_000_000, None);
    let (paused, paused_step) = ramp_behind(4_000_000, Some(10));
    assert!(
        paused_step <= 4.0 + 1e-9,
        "{paused_step} steps' change in one answer after a pause"
    );
    assert!(
        (paused - plain).abs() <= 1e-9,
        "ramp {paused} s after a pause, {plain} s without"
    );
    assert!((paused_step - plain_step).abs() <= 1e-9);
}
