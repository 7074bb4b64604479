//! One command source in control: the arbitration rule on its own (pure, simulated
//! clock), and through real processes: two `servoloop send` publishing opposite twists,
//! then a third that iceoryx2 refuses.

use crate::common::home;
use crate::common::ipc::{Client, Daemon, PrefixGuard, unique_prefix};
use servoloop::contract::{JointRates, StatusCode};
use servoloop::servo::arbiter::{SourceArbiter, SourceVerdict};
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;
const TIMEOUT: u64 = 100 * MS;

#[test]
fn the_first_source_keeps_control_while_it_is_live() {
    let mut a = SourceArbiter::new(TIMEOUT);
    assert_eq!(a.offer(1, 1000 * MS, 1000 * MS), SourceVerdict::Accept);
    for k in 1..50 {
        let t = (1000 + 5 * k) * MS;
        assert_eq!(a.offer(2, t, t), SourceVerdict::Foreign, "k {k}");
        assert_eq!(a.offer(1, t, t), SourceVerdict::Accept, "k {k}");
    }
    assert_eq!(a.owner(), Some(1));
}

#[test]
fn a_silent_source_loses_control_after_the_command_timeout() {
    let mut a = SourceArbiter::new(TIMEOUT);
    a.offer(1, 1000 * MS, 1000 * MS);
    // Exactly at the timeout the owner still counts as live; one ns later it does not.
    assert_eq!(a.offer(2, 1100 * MS, 1100 * MS), SourceVerdict::Foreign);
    assert_eq!(a.offer(2, 1100 * MS + 1, 1100 * MS + 1), SourceVerdict::TookOver);
    assert_eq!(a.owner(), Some(2));
    // The old owner is now the foreign one.
    assert_eq!(a.offer(1, 1101 * MS, 1101 * MS), SourceVerdict::Foreign);
}

#[test]
fn a_disconnected_source_hands_over_at_once() {
    let mut a = SourceArbiter::new(TIMEOUT);
    a.offer(1, 1000 * MS, 1000 * MS);
    assert_eq!(a.offer(2, 1001 * MS, 1001 * MS), SourceVerdict::Foreign);
    a.forget_owner();
    assert_eq!(a.offer(2, 1002 * MS, 1002 * MS), SourceVerdict::TookOver);
    assert_eq!(a.owner(), Some(2));
    assert_eq!(a.offer(1, 1003 * MS, 1003 * MS), SourceVerdict::Foreign);
}

#[test]
fn stamps_from_the_future_buy_no_extra_time() {
    let mut a = SourceArbiter::new(TIMEOUT);
    // A stamp an hour ahead counts as "now".
    a.offer(1, 3_600_000 * MS, 1000 * MS);
    assert_eq!(a.offer(2, 1101 * MS, 1101 * MS), SourceVerdict::TookOver);
}

#[test]
fn old_stamps_do_not_keep_a_source_in_control() {
    let mut a = SourceArbiter::new(TIMEOUT);
    a.offer(1, 1000 * MS, 1000 * MS);
    // Still publishing, but with stale stamps: it is judged by them.
    assert_eq!(a.offer(1, 1000 * MS, 1200 * MS), SourceVerdict::Accept);
    assert_eq!(a.offer(2, 1200 * MS, 1200 * MS), SourceVerdict::TookOver);
}

/// The x component of the tool-point velocity the rates produce (m/s, base frame).
fn vx(r: &JointRates) -> f64 {
    let q = home();
    let j = crate::common::irb1400().robot().closed_form.unwrap().jacobian(&q);
    let qdot = nalgebra::Vector6::from_column_slice(&r.velocity[..6]);
    (j * qdot)[0]
}

fn send(prefix: &str, vx: &str) -> servoloop::tools::child::Child {
    let twist = format!("{vx},0,0,0,0,0");
    crate::common::spawn(
        "send",
        &[
            "send",
            "--twist",
            &twist,
            "--rate",
            "200",
            "--iceoryx-prefix",
            prefix,
        ],
    )
}

/// Two real command sources publishing opposite twists: the rates follow the first while
/// it is live, the second is counted and flagged; a third cannot even publish; when the
/// first stops, the second takes over within the command timeout (plus its own send
/// period and a tick).
#[test]
fn two_send_processes_the_first_keeps_control() {
    let prefix = unique_prefix("sources");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, &[]);
    let mut c = Client::controller(&prefix, "test-controller");
    c.q = home();
    let first = send(&prefix, "0.02");
    c.pump_until(
        Duration::from_secs(10),
        "rates following the first",
        |_| {},
        |r, _| vx(r) > 0.019,
    );
    let second = send(&prefix, "-0.02");
    c.pump_until(
        Duration::from_secs(10),
        "the second source seen",
        |_| {},
        |_, s| s.is_some_and(|s| s.rejected_foreign_source > 20),
    );
    // For a second, every rates message still follows the first source.
    let start = Instant::now();
    let mut conflicts = 0;
    let mut seen = 0;
    while start.elapsed() < Duration::from_secs(1) {
        c.publish_joint_state();
        c.poll();
        if let Some(r) = c.last_rates.take() {
            seen += 1;
            assert!(vx(&r) > 0.019, "the second source moved the arm: vx {}", vx(&r));
            conflicts += (r.flags & StatusCode::SourceConflict.flag() != 0) as u32;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(seen > 200, "{seen} rates messages");
    assert_eq!(
        conflicts, seen,
        "SOURCE_CONFLICT flagged on every tick while both publish"
    );
    let status = c.last_status.unwrap();
    assert_eq!(status.source_takeovers, 0);
    // A third publisher on the same service: iceoryx2's limit (2) refuses it.
    let third = send(&prefix, "0.01").wait(Duration::from_secs(10));
    assert_eq!(third.code, Some(1), "{}", third.stderr);
    assert!(
        third.stderr.contains("ExceedsMaxSupportedPublishers"),
        "{}",
        third.stderr
    );
    // The first stops cleanly (SIGTERM: its publisher leaves the service): the second takes
    // over at its next sample, without waiting for the timeout.
    first.signal(libc::SIGTERM);
    let stopped = Instant::now();
    c.pump_until(
        Duration::from_secs(10),
        "the second in control",
        |_| {},
        |r, s| vx(r) < -0.019 && s.is_some_and(|s| s.source_takeovers == 1),
    );
    let took = stopped.elapsed();
    eprintln!("the second source in control {took:?} after the first stopped (SIGTERM)");
    // The flag stays up to command_timeout after the last rejected sample, then clears.
    let r = c.pump_until(
        Duration::from_secs(2),
        "the conflict flag cleared",
        |_| {},
        |r, _| r.flags & StatusCode::SourceConflict.flag() == 0,
    );
    assert!(vx(&r) < -0.019);
    // The ramp from +0.02 to -0.02 m/s under the acceleration limits and scheduling: a
    // generous bound; the exact rule is tested on the arbiter above.
    assert!(took < Duration::from_secs(2), "took {took:?}");
    // A new first source is now the foreign one; the second keeps control until it is
    // killed (SIGKILL: its publisher stays registered, so control passes on the timeout).
    let first = send(&prefix, "0.02");
    c.pump_until(
        Duration::from_secs(10),
        "the new source rejected",
        |_| {},
        |r, s| {
            vx(r) < -0.019
                && r.flags & StatusCode::SourceConflict.flag() != 0
                && s.is_some_and(|s| s.source_takeovers == 1)
        },
    );
    second.signal(libc::SIGKILL);
    let killed = Instant::now();
    c.pump_until(
        Duration::from_secs(10),
        "the new source in control",
        |_| {},
        |r, s| vx(r) > 0.019 && s.is_some_and(|s| s.source_takeovers == 2),
    );
    let took = killed.elapsed();
    eprintln!("the new source in control {took:?} after the second was killed (SIGKILL)");
    assert!(took < Duration::from_secs(2), "took {took:?}");
    drop(first);
}
