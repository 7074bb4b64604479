//! Pose tracking through the pure step, closed loop with the simulator's robot model
//! (`SimModel`: a first-order actuator lag, integration, its own limit checks), no IPC;
//! and the pose command's validation. The real-process runs: `demo::the_pose_scenario_arrives_and_tracks_the_camera`
//! and the Python suite's `test_a_pose_step_converges_through_real_processes`.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use servoloop::config::Config;
use servoloop::contract::{JointJogCommand, PoseCommand, RejectReason, StatusCode, TwistCommand};
use servoloop::servo::step::{Inputs, Servo};
use servoloop::tools::sim::SimModel;

const TICK_NS: u64 = 1_000_000;
const DT: f64 = 1e-3;

fn pose(seq: u64, stamp_ns: u64, p: Vector3<f64>, r: &Rotation3<f64>) -> PoseCommand {
    let q = UnitQuaternion::from_rotation_matrix(r);
    PoseCommand {
        seq,
        stamp_ns,
        frame: 0,
        reserved: 0,
        position: [p.x, p.y, p.z],
        orientation: [q.i, q.j, q.k, q.w],
    }
}

use crate::common::joint_state as state;

/// A servo and a simulated arm (20 ms actuator lag: a sluggish drive, the simulator's
/// lag model) ticking together.
struct Loop {
    config: Config,
    servo: Servo,
    arm: SimModel,
    now: u64,
    seq: u64,
}

impl Loop {
    fn new(config: Config) -> Self {
        let q0 = *config.sim_initial();
        Self {
            servo: Servo::new(&config),
            arm: SimModel::new(&config, q0, 0.02, 0),
            config,
            now: 1_000_000_000,
            seq: 0,
        }
    }
    fn tool(&self) -> (Vector3<f64>, Rotation3<f64>) {
        let f = self.config.robot().chain.frames(&self.arm.q);
        (f.tool_point, Rotation3::from_matrix_unchecked(f.tool_rot))
    }
    fn tick(&mut self, pose: Option<PoseCommand>) -> servoloop::contract::JointRates {
        self.now += TICK_NS;
        self.seq += 1;
        let n = self.config.robot().dof();
        let inputs = Inputs {
            joint_state: Some(state(self.seq, self.now, &self.arm.q, n)),
            pose,
            ..Inputs::default()
        };
        let r = self.servo.step(&inputs, self.now).rates;
        let cmd = self.arm.check_command(&r);
        self.arm.advance(&cmd, DT);
        r
    }
}

/// Errors of the tool against a target: distance (m) and rotation angle (rad).
fn error(tool: &(Vector3<f64>, Rotation3<f64>), p: &Vector3<f64>, r: &Rotation3<f64>) -> (f64, f64) {
    ((p - tool.0).norm(), (r * tool.1.transpose()).angle())
}

/// The step: a target 5 cm and 0.2 rad away, published at 100 Hz. It converges
/// within 1 mm and 0.01 rad (the default tolerances: ARRIVED), overshoots under 1 mm
/// along the initial error, and the status's pose error is the independently computed
/// one. Run on the default robot and on the Panda (7 joints, null-space task on).
#[test]
fn a_step_target_converges_without_overshoot() {
    for config in [crate::common::irb1400(), crate::common::shipped("panda")] {
        let Step {
            lp,
            target_p,
            target_r,
            overshoot,
            arrived_at,
            last,
        } = step(config);
        let name = &lp.config.robot().name;
        let (e_lin, e_ang) = error(&lp.tool(), &target_p, &target_r);
        assert!(
            e_lin < 1e-3 && e_ang < 0.01,
            "{name}: error {e_lin} m, {e_ang} rad after 3 s"
        );
        assert!(overshoot < 1e-3, "{name}: overshoot {overshoot} m");
        assert!(arrived_at.is_some(), "{name}: ARRIVED flagged");
        assert_ne!(last.flags & StatusCode::Arrived.flag(), 0);
        // The step's error is measured at the joint state it answered (one tick before the
        // arm's latest advance): within a tick's motion of ours.
        let e = lp.servo.pose_error().expect("a pose command in force");
        let (lin, ang) = (e.linear, e.angular);
        assert!(
            (lin - e_lin).abs() < 1e-4 && (ang - e_ang).abs() < 1e-3,
            "{lin} {ang} vs {e_lin} {e_ang}"
        );
        assert_eq!(lp.arm.violations.total(), 0, "{name}: {:?}", lp.arm.violations);
    }
}

/// The step, 3 s of it: a target 5 cm and 0.2 rad away, published at 100 Hz.
struct Step {
    lp: Loop,
    target_p: Vector3<f64>,
    target_r: Rotation3<f64>,
    /// How far the tool point passed the target along the initial error (m).
    overshoot: f64,
    arrived_at: Option<u64>,
    last: servoloop::contract::JointRates,
}

fn step(config: Config) -> Step {
    let mut lp = Loop::new(config);
    let (p0, r0) = lp.tool();
    let dir = Vector3::new(0.6, -0.48, 0.64).normalize();
    let target_p = p0 + dir * 0.05;
    let target_r = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.2) * r0;
    let mut overshoot: f64 = 0.0;
    let mut arrived_at = None;
    let mut last = lp.tick(None);
    for k in 0..3000u64 {
        let cmd = (k % 10 == 0).then(|| pose(k + 1, lp.now + TICK_NS, target_p, &target_r));
        last = lp.tick(cmd);
        overshoot = overshoot.max((lp.tool().0 - target_p).dot(&dir));
        if arrived_at.is_none() && last.flags & StatusCode::Arrived.flag() != 0 {
            arrived_at = Some(k);
        }
    }
    Step {
        lp,
        target_p,
        target_r,
        overshoot,
        arrived_at,
        last,
    }
}

/// A target streamed at 30 Hz, moving at 0.25 m/s, with 0.5 mm of noise (a camera):
/// tracked, with the feedforward, to an RMS error well under the lag a pure proportional
/// law would leave (speed / gain = 50 mm at the default gain of 5/s; measured without the
/// feedforward: 53 mm). The bound, 10 mm, is that lag divided by 5: it fails if the
/// feedforward does nothing (measured with it: 3.1 mm).
#[test]
fn a_streamed_moving_target_is_tracked() {
    let (rms, violations) = streamed_rms(crate::common::irb1400());
    assert!(rms < 10e-3, "rms tracking error {rms} m");
    assert_eq!(violations, 0);
}

/// 1.2 s of a 30 Hz camera target moving at 0.25 m/s along base y with 0.5 mm of
/// (uniform) noise: the RMS distance of the tool point from the true target after 0.3 s,
/// and the simulator's limit violations.
fn streamed_rms(config: Config) -> (f64, u64) {
    let mut lp = Loop::new(config);
    let (p0, r0) = lp.tool();
    let v = Vector3::new(0.0, 0.25, 0.0);
    let mut rng = crate::common::Rng::new(7);
    let (mut sum2, mut count) = (0.0, 0u64);
    let mut last_frame = None;
    for k in 0..1200u64 {
        let t = k as f64 * DT;
        // A new camera frame every 1/30 s, of the target where it was at that frame.
        let frame = (t * 30.0).floor();
        let new_frame = last_frame != Some(frame);
        last_frame = Some(frame);
        let cmd = new_frame.then(|| {
            let noise = Vector3::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            ) * 0.5e-3;
            pose(k + 1, lp.now + TICK_NS, p0 + v * (frame / 30.0) + noise, &r0)
        });
        lp.tick(cmd);
        if t > 0.3 {
            let e = (lp.tool().0 - (p0 + v * (t + DT))).norm();
            sum2 += e * e;
            count += 1;
        }
    }
    ((sum2 / count as f64).sqrt(), lp.arm.violations.total())
}

/// Why the defaults are what they are, as docs/configuration.md and the configuration reference say:
/// with the same 20 ms actuator lag, a gain of 10/s overshoots the step by more than 1 mm
/// (measured 4.3 mm) where the default 5/s does not; and without the feedforward the
/// streamed target is tracked with an RMS error above the bound the test above holds
/// (measured 53 mm against 3.1 mm).
#[test]
fn a_higher_gain_overshoots_and_no_feedforward_lags() {
    let with = |keys: &str| {
        let text = crate::common::default_toml_with(
            "[servo.damping]",
            &format!("[servo.pose]\n{keys}\n\n[servo.damping]"),
        );
        Config::from_toml(&text, "pose-test", &Default::default()).unwrap()
    };
    let fast = step(with("gain_linear = 10.0\ngain_angular = 10.0"));
    assert!(fast.overshoot > 1e-3, "gain 10 overshoots {} m", fast.overshoot);
    let (rms, _) = streamed_rms(with("feedforward = false"));
    assert!(rms > 10e-3, "without the feedforward: rms {rms} m");
}

/// Bad pose commands are rejected, counted and reported; the last good one stays in force.
#[test]
fn bad_pose_commands_are_rejected_and_counted() {
    let mut lp = Loop::new(crate::common::irb1400());
    let (p0, r0) = lp.tool();
    let good = pose(1, lp.now + TICK_NS, p0 + Vector3::new(0.0, 0.0, 0.02), &r0);
    lp.tick(Some(good));
    type Spoil = fn(&mut PoseCommand);
    let cases: [(Spoil, RejectReason); 5] = [
        (|c| c.position[1] = f64::NAN, RejectReason::NonFinite),
        (|c| c.orientation[3] = f64::INFINITY, RejectReason::NonFinite),
        (|c| c.frame = 1, RejectReason::BadFrame),
        (
            |c| c.orientation = [0.0, 0.0, 0.0, 1.002],
            RejectReason::BadQuaternion,
        ),
        (|c| c.position = [3.0, 0.0, 0.0], RejectReason::Unreachable),
    ];
    for (i, (spoil, reason)) in cases.iter().enumerate() {
        let mut bad = pose(10 + i as u64, lp.now + TICK_NS, p0, &r0);
        spoil(&mut bad);
        let r = lp.tick(Some(bad));
        assert_eq!(lp.servo.last_reject.map(|x| x.1), Some(*reason), "case {i}");
        assert_eq!(r.status, StatusCode::InvalidInput as u32);
        assert_eq!(r.command_seq, 1, "the good target stays in force");
    }
    assert_eq!(lp.servo.counters.rejected_pose, 5);
    // A quaternion off by less than 1e-3 is accepted (and normalised).
    let mut nearly = pose(20, lp.now + TICK_NS, p0, &r0);
    nearly.orientation.iter_mut().for_each(|x| *x *= 1.0005);
    let r = lp.tick(Some(nearly));
    assert_eq!(r.command_seq, 20);
    assert_eq!(lp.servo.counters.rejected_pose, 5);
}

/// The newest command of any kind wins; a pose target that stops being published stops
/// the motion (COMMAND_TIMEOUT, then zero), as a twist does.
#[test]
fn pose_commands_take_part_in_command_selection_and_time_out() {
    let mut lp = Loop::new(crate::common::irb1400());
    let (p0, r0) = lp.tool();
    let target = p0 + Vector3::new(0.1, 0.0, 0.0);
    let mut r = lp.tick(Some(pose(1, lp.now + TICK_NS, target, &r0)));
    for _ in 0..50 {
        r = lp.tick(None);
    }
    assert!(r.velocity.iter().any(|v| *v != 0.0), "moving toward the target");
    assert_eq!(r.command_seq, 1);
    // A twist and a jog after it: the newest wins, and the pose error is no longer reported.
    lp.now += TICK_NS;
    lp.seq += 1;
    let n = 6;
    let inputs = Inputs {
        joint_state: Some(state(lp.seq, lp.now, &lp.arm.q, n)),
        twist: Some(TwistCommand::new(2, lp.now - 10, Default::default(), [0.0; 6])),
        jog: Some(JointJogCommand {
            seq: 3,
            stamp_ns: lp.now - 5,
            dof: 6,
            reserved: 0,
            velocity: [0.0; 8],
        }),
        pose: Some(pose(4, lp.now - 20, target, &r0)),
    };
    let out = lp.servo.step(&inputs, lp.now).rates;
    assert_eq!(out.command_seq, 3, "the jog has the latest stamp");
    assert_eq!(lp.servo.pose_error(), None);
    // A fresh pose takes over again, then goes silent: timeout after 0.1 s, then zero.
    lp.tick(Some(pose(5, lp.now + TICK_NS, target, &r0)));
    let sent = lp.now;
    let mut stopped = None;
    for _ in 0..1000 {
        let r = lp.tick(None);
        if r.status == StatusCode::CommandTimeout as u32 && r.velocity.iter().all(|v| *v == 0.0) {
            stopped = Some(lp.now - sent);
            break;
        }
    }
    let stopped = stopped.expect("stops after the timeout") as f64 * 1e-9;
    assert!(
        stopped > 0.1 && stopped < 0.6,
        "stopped {stopped} s after the last target"
    );
    assert_eq!(lp.arm.violations.total(), 0, "{:?}", lp.arm.violations);
}

/// The fast and the reference solver give the same published rates through the whole
/// step (pose error, solve, limits, the jerk-limited output stage), tick by tick, on the
/// same joint states: a pose step, then a twist, then a jog. Tolerance 1e-9 rad/s: the two
/// solves agree to 1e-9 (tests/integration/fast_solver.rs), and the later stages are
/// continuous functions of the solve, evaluated identically.
#[test]
fn fast_and_reference_steps_agree_with_jerk_limits_and_pose_commands() {
    let fast_cfg = crate::common::irb1400();
    let overrides = servoloop::config::Overrides {
        solver: Some(servoloop::config::SolverKind::Reference),
        ..Default::default()
    };
    let ref_cfg = Config::from_toml(servoloop::config::DEFAULT_CONFIG_TOML, "ref", &overrides).unwrap();
    let mut lp = Loop::new(fast_cfg);
    let mut reference = Servo::new(&ref_cfg);
    let (p0, r0) = lp.tool();
    let target = p0 + Vector3::new(0.03, 0.02, -0.02);
    let target_r = Rotation3::from_axis_angle(&Vector3::x_axis(), 0.1) * r0;
    let mut worst: f64 = 0.0;
    for k in 0..2000u64 {
        lp.now += TICK_NS;
        lp.seq += 1;
        let inputs = Inputs {
            joint_state: Some(state(lp.seq, lp.now, &lp.arm.q, 6)),
            pose: (k < 800 && k % 10 == 0).then(|| pose(k + 1, lp.now, target, &target_r)),
            twist: (800..1400).contains(&k).then(|| {
                TwistCommand::new(
                    k + 1,
                    lp.now,
                    Default::default(),
                    [0.05, 0.0, -0.03, 0.0, 0.2, 0.0],
                )
            }),
            jog: (k >= 1400).then(|| JointJogCommand {
                seq: k + 1,
                stamp_ns: lp.now,
                dof: 6,
                reserved: 0,
                velocity: [0.3, -0.2, 0.1, 0.5, -0.4, 0.6, 0.0, 0.0],
            }),
        };
        let a = lp.servo.step(&inputs, lp.now).rates;
        let b = reference.step(&inputs, lp.now).rates;
        assert_eq!(a.status, b.status, "tick {k}");
        for i in 0..6 {
            worst = worst.max((a.velocity[i] - b.velocity[i]).abs());
        }
        let cmd = lp.arm.check_command(&a);
        lp.arm.advance(&cmd, DT);
    }
    assert!(worst < 1e-9, "fast and reference differ by {worst} rad/s");
    assert_eq!(lp.arm.violations.total(), 0, "{:?}", lp.arm.violations);
}
