//! The daemon as a real process, driven by real iceoryx2 clients on an isolated prefix.

use crate::common::home;
use crate::common::ipc::{Client, Daemon, PrefixGuard};
use nalgebra::{Matrix3, Vector6};
use servoloop::contract::{FLAG_FINAL, FRAME_TOOL, JointRates, StatusCode};
use servoloop::kinematics::{JointVec, joint_vec, tool_twist_to_base};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(10);

/// A comfortable configuration, far from singularities and limits.
fn status_of(r: &JointRates) -> StatusCode {
    StatusCode::from_u32(r.status).expect("known status code")
}

fn velocity(r: &JointRates) -> JointVec {
    joint_vec(&r.velocity[..6])
}

/// Closed-form J (the second, independent implementation) at q.
fn jacobian(q: &JointVec) -> nalgebra::Matrix6<f64> {
    let c = crate::common::irb1400();
    c.robot().closed_form.unwrap().jacobian(q)
}

fn setup(tag: &str, extra: &[&str]) -> (PrefixGuard, Daemon, Client) {
    crate::common::ipc::started(tag, extra, false)
}

/// Steady-state residual |J qdot - V|: the DLS solution is exact away from singularities
/// (1e-9, see the solver tests); the IPC copies f64 bit for bit.
#[test]
fn twist_gives_rates_that_reproduce_it() {
    let (_g, _d, mut c) = setup("twist", &[]);
    let v = [0.05, 0.02, -0.03, 0.1, 0.0, 0.05];
    let seq = c.publish_base_twist(v);
    let r = c.pump_until(
        T,
        "OK rates for the twist",
        |c| {
            c.publish_base_twist(v);
        },
        |r, _| r.command_seq >= seq && r.flags == 0,
    );
    let got = jacobian(&home()) * velocity(&r).fixed_rows::<6>(0);
    let err = (got - Vector6::from_row_slice(&v)).norm();
    assert!(err < 1e-9, "|J qdot - V| = {err:e}");
    assert_eq!(r.dof, 6);
    assert_eq!(r.scale, 1.0);
    assert_eq!(r.damping, 0.0);
    assert!(r.sigma_min > 0.05);
}

/// A tool-frame twist is rotated into the base frame with the current FK.
#[test]
fn tool_frame_twist_is_rotated_into_the_base_frame() {
    let (_g, _d, mut c) = setup("tool", &[]);
    let (lin, ang) = ([0.0, 0.0, 0.05], [0.0, 0.0, 0.3]); // along and about the tool axis
    let r = c.pump_until(
        T,
        "OK rates for the tool twist",
        |c| {
            c.publish_twist(FRAME_TOOL, lin, ang);
        },
        |r, _| r.command_seq > 0 && r.flags == 0,
    );
    let cfg = crate::common::irb1400();
    let (rot, _): (Matrix3<f64>, _) = cfg.robot().chain.forward(&home());
    let v_base = tool_twist_to_base(
        &rot,
        &Vector6::new(lin[0], lin[1], lin[2], ang[0], ang[1], ang[2]),
    );
    let got = jacobian(&home()) * velocity(&r).fixed_rows::<6>(0);
    assert!((got - v_base).norm() < 1e-9, "{got} vs {v_base}");
}

/// A jog command is executed as given once the acceleration ramp is over.
#[test]
fn jog_command_moves_the_joints() {
    let (_g, _d, mut c) = setup("jog", &[]);
    let jog = [0.1, -0.2, 0.05, 0.3, 0.0, -0.4, 0.0, 0.0];
    let r = c.pump_until(
        T,
        "jog rates",
        |c| {
            c.publish_jog(jog, 6);
        },
        |r, _| r.command_seq > 0 && r.flags == 0,
    );
    for i in 0..6 {
        assert!(
            (r.velocity[i] - jog[i]).abs() < 1e-12,
            "joint {i}: {}",
            r.velocity[i]
        );
    }
    assert_eq!(&r.velocity[6..], &[0.0, 0.0]);
}

/// After the command stops: deceleration within the acceleration limits (checked between
/// every pair of consecutive messages we saw, scaled by how many ticks lay between them),
/// then zero, COMMAND_TIMEOUT; a new command resumes motion.
#[test]
fn command_timeout_decelerates_then_holds_zero() {
    let (_g, _d, mut c) = setup("timeout", &[]);
    let jog = [1.5, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0];
    c.pump_until(
        T,
        "full jog speed",
        |c| {
            c.publish_jog(jog, 6);
        },
        |r, _| r.flags == 0,
    );
    let limits = crate::common::irb1400().robot().limits;
    let mut prev: Option<JointRates> = None;
    let mut max_ratio: f64 = 0.0;
    let start = Instant::now();
    let r = c.pump_until(
        T,
        "zero after timeout",
        |_| {},
        |r, _| {
            if let Some(p) = prev
                && r.seq > p.seq
            {
                let ticks = (r.seq - p.seq) as f64;
                for i in 0..6 {
                    let dv = (r.velocity[i] - p.velocity[i]).abs();
                    max_ratio = max_ratio.max(dv / (limits.acceleration[i] * 0.001 * ticks));
                }
            }
            prev = Some(*r);
            status_of(r) == StatusCode::CommandTimeout && r.velocity.iter().all(|v| *v == 0.0)
        },
    );
    // 1.5 rad/s at 8 rad/s^2 takes 0.19 s; with the 0.1 s timeout, ~0.3 s in all.
    assert!(
        start.elapsed() > Duration::from_millis(150),
        "stopped too abruptly"
    );
    assert!(
        max_ratio <= 1.0 + 1e-9,
        "acceleration limit exceeded by {max_ratio}"
    );
    assert_eq!(
        r.flags & StatusCode::CommandTimeout.flag(),
        StatusCode::CommandTimeout.flag()
    );
    // Holds zero.
    for _ in 0..50 {
        c.publish_joint_state();
        std::thread::sleep(Duration::from_millis(1));
    }
    c.poll();
    assert!(c.last_rates.unwrap().velocity.iter().all(|v| *v == 0.0));
    // A new command resumes.
    c.pump_until(
        T,
        "resumed motion",
        |c| {
            c.publish_jog(jog, 6);
        },
        |r, _| r.velocity[0] > 0.0 && r.flags == 0,
    );
}

/// No joint state for longer than state_timeout (0.05 s): zero rates at once, STALE;
/// fresh samples resume.
#[test]
fn stale_joint_state_gives_zero_and_recovers() {
    let (_g, _d, mut c) = setup("stale", &[]);
    let jog = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    c.pump_until(
        T,
        "jog",
        |c| {
            c.publish_jog(jog, 6);
        },
        |r, _| r.flags == 0,
    );
    // Stop the joint state, keep the command fresh.
    let stopped = Instant::now();
    let mut stale_rates = None;
    while stopped.elapsed() < T {
        c.publish_jog(jog, 6);
        c.poll();
        if let Some(r) = c.last_rates
            && status_of(&r) == StatusCode::StaleJointState
        {
            stale_rates = Some((r, stopped.elapsed()));
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (r, after) = stale_rates.expect("STALE_JOINT_STATE reported");
    assert!(r.velocity.iter().all(|v| *v == 0.0), "zero rates when stale");
    assert!(
        after >= Duration::from_millis(45),
        "not before the timeout: {after:?}"
    );
    assert_eq!(r.sigma_min, -1.0);
    c.pump_until(
        T,
        "recovery",
        |c| {
            c.publish_jog(jog, 6);
        },
        |r, _| r.flags == 0 && r.velocity[0] > 0.0,
    );
}

/// A NaN twist is rejected and counted; the loop keeps its last good output and says
/// INVALID_INPUT; the next good message clears the condition.
#[test]
fn nan_input_is_rejected_counted_and_the_last_good_output_kept() {
    let (_g, _d, mut c) = setup("nan", &[]);
    let v = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0];
    let good = c.pump_until(
        T,
        "good rates",
        |c| {
            c.publish_base_twist(v);
        },
        |r, _| r.flags == 0,
    );
    let bad = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
    let r = c.pump_until(
        T,
        "INVALID_INPUT in status",
        |c| {
            c.publish_base_twist(bad);
        },
        |r, s| status_of(r) == StatusCode::InvalidInput && s.is_some_and(|s| s.rejected_twist >= 3),
    );
    assert_eq!(r.command_seq, good.command_seq, "still the last good command");
    for i in 0..6 {
        assert!(
            (r.velocity[i] - good.velocity[i]).abs() < 1e-12,
            "last good output kept"
        );
    }
    let s = c.last_status.unwrap();
    assert_eq!(s.last_reject_channel, servoloop::contract::CHANNEL_TWIST);
    assert_eq!(
        s.last_reject_reason,
        servoloop::contract::RejectReason::NonFinite as u32
    );
    // Wrong dof on the jog channel is rejected too.
    c.pump_until(
        T,
        "jog rejection",
        |c| {
            c.publish_jog([0.1; 8], 5);
        },
        |_, s| s.is_some_and(|s| s.rejected_jog >= 1),
    );
    // Good messages clear it.
    c.pump_until(
        T,
        "cleared",
        |c| {
            c.publish_base_twist(v);
            c.publish_jog([0.0; 8], 6);
        },
        |r, _| r.flags & StatusCode::InvalidInput.flag() == 0,
    );
}

/// SIGTERM: one final zero-rate message flagged FINAL, exit code 0.
#[test]
fn sigterm_publishes_a_final_zero_command() {
    let (_g, d, mut c) = setup("term", &[]);
    let jog = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    c.pump_until(
        T,
        "moving",
        |c| {
            c.publish_jog(jog, 6);
        },
        |r, _| r.velocity[0] > 0.1,
    );
    d.signal(libc::SIGTERM);
    let r = c.pump_until(T, "final message", |_| {}, |r, _| r.flags & FLAG_FINAL != 0);
    assert!(r.velocity.iter().all(|v| *v == 0.0));
    let (code, stderr) = d.wait(T);
    assert_eq!(code, Some(0), "{stderr}");
}

// Restart after `kill -9`: tests/faults.rs runs 20 kill/restart cycles.

/// A second daemon for the same robot and prefix is refused with exit code 2, and the
/// first keeps serving.
#[test]
fn second_daemon_is_refused() {
    let (_g, _d, mut c) = setup("second", &[]);
    let prefix = _g.0.clone();
    let second = Daemon::spawn(&prefix, &[]);
    let (code, stderr) = second.wait(T);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("already serving robot \"irb1400\""), "{stderr}");
    let before = c.last_rates.unwrap().seq;
    c.pump_until(
        T,
        "first daemon still serving",
        |_| {},
        |r, _| r.seq > before + 10,
    );
}

/// Triggered mode answers each joint-state sample.
#[test]
fn triggered_mode_answers_each_sample() {
    let (_g, _d, mut c) = setup("trig", &["--mode", "triggered"]);
    let notifier = c.ports.joint_state_notifier().unwrap();
    let mut answered = 0;
    for _ in 0..50 {
        c.publish_joint_state();
        notifier.notify().unwrap();
        let want = c.js_seq;
        let start = Instant::now();
        while start.elapsed() < T {
            c.poll();
            if c.last_rates.is_some_and(|r| r.joint_state_seq == want) {
                answered += 1;
                break;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    assert_eq!(answered, 50);
}

/// Rejections are logged by the telemetry thread once per channel (the first, with its
/// reason), however many arrive; the rest only count.
#[test]
fn the_first_rejection_per_channel_is_logged_once() {
    let (_g, d, mut c) = setup("logonce", &[]);
    let bad = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
    c.pump_until(
        T,
        "many rejected twists",
        |c| {
            c.publish_base_twist(bad);
        },
        |_, s| s.is_some_and(|s| s.rejected_twist >= 200),
    );
    d.signal(libc::SIGTERM);
    let (code, stderr) = d.wait(T);
    assert_eq!(code, Some(0), "{stderr}");
    let logged: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("rejected an input message"))
        .collect();
    assert_eq!(logged.len(), 1, "{stderr}");
    assert!(
        logged[0].contains("twist_command") && logged[0].contains("NaN"),
        "{}",
        logged[0]
    );
}
