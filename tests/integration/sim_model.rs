//! The simulator's pure model: integration, lag, delay, and the violations it counts.

use servoloop::contract::{FLAG_FINAL, JointRates, StatusCode};
use servoloop::kinematics::{JointVec, joint_vec};
use servoloop::tools::sim::SimModel;

fn rates(seq: u64, v: [f64; 6]) -> JointRates {
    let mut velocity = [0.0; 8];
    velocity[..6].copy_from_slice(&v);
    JointRates {
        seq,
        velocity,
        dof: 6,
        ..Default::default()
    }
}

fn start() -> JointVec {
    joint_vec(&[0.0, 0.3, 0.2, 0.0, 0.8, 0.0])
}

#[test]
fn ideal_robot_integrates_exactly() {
    let c = crate::common::irb1400();
    let mut m = SimModel::new(&c, start(), 0.0, 0);
    let cmd = m.check_command(&rates(1, [0.1, 0.0, 0.0, 0.0, 0.0, -0.2]));
    for _ in 0..1000 {
        m.advance(&cmd, 1e-3);
    }
    assert!((m.q[0] - 0.1).abs() < 1e-12 && (m.q[5] + 0.2).abs() < 1e-12);
    assert_eq!(m.violations.total(), 0);
}

/// First-order lag: after one time constant the rate is at 1 - 1/e of the command (Euler
/// at dt = tau/100 is within 0.5% of that).
#[test]
fn lag_and_delay_shape_the_response() {
    let c = crate::common::irb1400();
    let mut m = SimModel::new(&c, start(), 0.1, 0);
    let cmd = joint_vec(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    for _ in 0..100 {
        m.advance(&cmd, 1e-3);
    }
    let expected = 1.0 - (-1.0f64).exp();
    assert!((m.qdot[0] - expected).abs() < 0.005 * expected, "{}", m.qdot[0]);
    // A 5-tick transport delay: nothing moves for 5 ticks.
    let mut m = SimModel::new(&c, start(), 0.0, 5);
    for k in 0..6 {
        m.advance(&cmd, 1e-3);
        if k < 5 {
            assert_eq!(m.qdot[0], 0.0, "tick {k}");
        }
    }
    assert_eq!(m.qdot[0], 1.0);
}

#[test]
fn violations_are_counted() {
    let c = crate::common::irb1400();
    let l = c.robot().limits;
    let mut m = SimModel::new(&c, start(), 0.0, 0);
    // Over the velocity limit (and clamped to it).
    let cmd = m.check_command(&rates(1, [l.velocity[0] * 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(cmd[0], l.velocity[0]);
    assert_eq!(m.violations.velocity, 1);
    // A jump larger than amax * dt between consecutive commands.
    m.check_command(&rates(2, [0.0; 6]));
    assert_eq!(m.violations.acceleration, 1);
    // ... but two servo ticks apart allow twice the change.
    m.check_command(&rates(4, [0.015, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(m.violations.acceleration, 1);
    // The daemon's final zero and its stale stop are exempt.
    let mut fin = rates(5, [0.0; 6]);
    fin.flags = FLAG_FINAL;
    m.check_command(&rates(5, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    m.check_command(&JointRates { seq: 6, ..fin });
    let mut stale = rates(7, [0.0; 6]);
    stale.status = StatusCode::StaleJointState as u32;
    m.check_command(&rates(7, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    m.check_command(&JointRates { seq: 8, ..stale });
    assert_eq!(m.violations.acceleration, 3, "only the two jumps up to 1.0 count");
    // NaN.
    let mut bad = rates(9, [0.0; 6]);
    bad.velocity[2] = f64::NAN;
    assert_eq!(m.check_command(&bad)[2], 0.0);
    assert_eq!(m.violations.non_finite, 1);
    // Driving past a bound stops at it and counts.
    let mut m = SimModel::new(
        &c,
        joint_vec(&[l.upper[0] - 0.001, 0.3, 0.2, 0.0, 0.8, 0.0]),
        0.0,
        0,
    );
    m.advance(&joint_vec(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.01);
    assert_eq!(m.q[0], l.upper[0]);
    assert_eq!(m.violations.position, 1);
}

/// `sim --limits franka` with the Panda behind a real daemon: a twist passes FCI's checks
/// (no limit broken, no abort); killing the daemon mid-motion aborts it once, after 20
/// missed cycles.
#[test]
fn the_panda_passes_fcis_checks_and_a_dead_servo_aborts_the_motion_once() {
    use crate::common::ipc::{PrefixGuard, unique_prefix};
    use std::time::Duration;
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/config/robots/panda.toml");
    let prefix = unique_prefix("franka");
    let _g = PrefixGuard(prefix.clone());
    fn with<'a>(config: &'a str, args: &[&'a str]) -> Vec<&'a str> {
        [&["--config", config], args].concat()
    }
    let d = crate::common::spawn(
        "daemon",
        &with(
            config,
            // Real-time, as a Franka control loop runs (the URDF defaults have no FIFO):
            // FCI's checks are per cycle, and a normal-priority servo beside the rest of
            // the suite on two CPUs misses cycles that are the machine's, not the servo's.
            &[
                "run",
                "--iceoryx-prefix",
                &prefix,
                "--summary-interval",
                "0",
                "--fifo-priority",
                "80",
            ],
        ),
    );
    std::thread::sleep(Duration::from_millis(300));
    let send = crate::common::spawn(
        "send",
        &with(
            config,
            &[
                "send",
                "--iceoryx-prefix",
                &prefix,
                "--twist",
                "0.05,0,0,0,0,0.1",
                "--duration",
                "1.5",
            ],
        ),
    );
    let sim = crate::common::spawn(
        "sim",
        &with(
            config,
            &[
                "sim",
                "--iceoryx-prefix",
                &prefix,
                "--limits",
                "franka",
                "--duration",
                "2.5",
                "--summary-json",
                "--fifo-priority",
                "70",
            ],
        ),
    );
    std::thread::sleep(Duration::from_millis(1800));
    let _ = d.stop(Duration::from_secs(5));
    let out = sim.wait(Duration::from_secs(20));
    let _ = send.stop(Duration::from_secs(5));
    assert!(out.success(), "{}", out.stderr);
    let s: serde_json::Value = serde_json::from_str(out.stdout.lines().last().unwrap()).unwrap();
    let f = &s["franka"];
    assert_eq!(f["velocity_violations"], 0, "{s}");
    // The servo's output is within FCI's limits in every cycle it came on time: the
    // acceleration and jerk violations, if any, are all right after a missed cycle (a
    // stall of this shared machine, not the output stage; CI saw 2 and 4 of them once).
    let n = |k: &str| f[k].as_u64().unwrap();
    assert!(
        n("acceleration_violations") + n("jerk_violations") <= 2 * n("violations_after_missed"),
        "{s}"
    );
    assert!(n("violations_after_missed") <= 5, "{s}");
    assert_eq!(f["aborts"], 1, "the dead servo aborts the motion once: {s}");
    assert!(f["missed_cycles"].as_u64().unwrap() >= 20, "{s}");
}
