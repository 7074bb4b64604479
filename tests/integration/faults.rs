//! Faults with real processes: a daemon killed over and over, a command publisher killed
//! mid-stream, clients with the wrong payload type, both cores busy, real-time setup
//! failures. (The simulator killed mid-motion is in tests/demo.rs.)

use crate::common::home;
use crate::common::ipc::{Client, Daemon, PrefixGuard, count_prefix_files, unique_prefix};
use iceoryx2::prelude::*;
use servoloop::contract::{JointRates, StatusCode, TwistCommand};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(10);

/// 20 cycles of start, serve, SIGKILL: every new daemon cleans up its dead predecessor and
/// serves, and the shared-memory files do not pile up.
#[test]
fn daemon_kill_restart_cycles_leave_nothing_behind() {
    let prefix = unique_prefix("cycles");
    let _g = PrefixGuard(prefix.clone());
    let mut c = Client::new(&prefix, "test-client");
    c.q = home();
    let mut counts = Vec::new();
    for round in 0..20 {
        let d = Daemon::spawn(&prefix, &[]);
        let before = c.last_rates.map(|r| r.stamp_ns).unwrap_or(0);
        c.pump_until(
            T,
            "rates from the new daemon",
            |_| {},
            |r, _| r.stamp_ns > before && r.joint_state_seq > 0,
        );
        d.signal(libc::SIGKILL);
        let (code, _) = d.wait(T);
        assert_eq!(code, None, "round {round}: killed");
        counts.push(count_prefix_files(&prefix));
    }
    // The client's own files stay; a dead daemon's are removed by the next one, so the
    // count after 20 rounds equals the count after the first (one dead daemon's worth).
    assert!(counts[19] <= counts[0], "files pile up: {counts:?}");
}

/// The command publisher (a separate `servoloop send` process) killed with SIGKILL while
/// the arm moves: deceleration within the acceleration limits to zero, COMMAND_TIMEOUT.
#[test]
fn command_publisher_killed_mid_stream() {
    let prefix = unique_prefix("sender");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, &[]);
    let mut c = Client::new(&prefix, "test-controller");
    c.q = home();
    let sender = crate::common::spawn(
        "send",
        &[
            "send",
            "--jog",
            "1.0,0,0,2.0,0,0",
            "--rate",
            "200",
            "--iceoryx-prefix",
            &prefix,
        ],
    );
    c.pump_until(
        T,
        "full jog speed",
        |_| {},
        |r, _| r.flags == 0 && r.velocity[0] == 1.0,
    );
    sender.signal(libc::SIGKILL);
    let _ = sender.wait(Duration::from_secs(5));
    let limits = crate::common::irb1400().robot().limits;
    let mut prev: Option<JointRates> = None;
    let mut worst: f64 = 0.0;
    let r = c.pump_until(
        T,
        "zero after the timeout",
        |_| {},
        |r, _| {
            if let Some(p) = prev
                && r.seq > p.seq
            {
                for i in 0..6 {
                    let allowed = limits.acceleration[i] * 1e-3 * (r.seq - p.seq) as f64;
                    worst = worst.max((r.velocity[i] - p.velocity[i]).abs() / allowed);
                }
            }
            prev = Some(*r);
            r.status == StatusCode::CommandTimeout as u32 && r.velocity.iter().all(|v| *v == 0.0)
        },
    );
    assert!(worst <= 1.0 + 1e-9, "acceleration limit exceeded by {worst}");
    assert_ne!(r.flags & StatusCode::CommandTimeout.flag(), 0);
}

/// Same type name, wrong size.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("servoloop::TwistCommand")]
#[repr(C)]
struct ShortTwist {
    seq: u64,
    linear: [f64; 3],
}

/// Right size and layout, another type name.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("acme::Twist")]
#[repr(C)]
struct ForeignTwist {
    inner: [u64; 9],
}

/// A client whose payload type does not match gets a clear error naming the type; the
/// daemon is unaffected.
#[test]
fn mismatched_payload_types_are_refused_and_the_daemon_goes_on() {
    let prefix = unique_prefix("types");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, &[]);
    let mut c = Client::new(&prefix, "test-client");
    c.q = home();
    c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 0);
    assert_eq!(
        std::mem::size_of::<ForeignTwist>(),
        std::mem::size_of::<TwistCommand>()
    );
    let e = servoloop::ipc::publisher::<ShortTwist>(&c.ports.node, "irb1400", "twist_command")
        .err()
        .unwrap();
    let msg = e.to_string();
    assert!(msg.contains("\"servoloop::TwistCommand\" (32 bytes"), "{msg}");
    assert!(msg.contains("IncompatibleTypes"), "{msg}");
    let e = servoloop::ipc::publisher::<ForeignTwist>(&c.ports.node, "irb1400", "twist_command")
        .err()
        .unwrap();
    assert!(e.to_string().contains("\"acme::Twist\" (72 bytes"), "{e}");
    let before = c.last_rates.unwrap().seq;
    c.pump_until(T, "still serving", |_| {}, |r, _| r.seq > before + 50);
}

/// Both cores busy with a CPU hog: the daemon keeps running and its counters stay
/// consistent: every period is either a tick or a counted missed period.
#[test]
fn under_load_the_counters_stay_consistent() {
    let prefix = unique_prefix("load");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, &[]);
    let mut c = Client::new(&prefix, "test-client");
    c.q = home();
    c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 0);
    c.pump_until(T, "a status", |_| {}, |_, s| s.is_some());
    let s0 = c.last_status.unwrap();
    let t0 = Instant::now();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hogs: Vec<_> = (0..2)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                    std::hint::black_box(x);
                }
            })
        })
        .collect();
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        c.publish_joint_state();
        c.poll();
        std::thread::sleep(Duration::from_millis(1));
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for h in hogs {
        h.join().unwrap();
    }
    // A fresh status after the load.
    let seq = c.last_status.unwrap().seq;
    c.pump_until(
        T,
        "a fresh status",
        |_| {},
        |_, s| s.is_some_and(|s| s.seq > seq + 1),
    );
    let s1 = c.last_status.unwrap();
    let elapsed = (s1.stamp_ns - s0.stamp_ns) as f64 * 1e-9;
    let periods = (s1.ticks - s0.ticks) + (s1.missed_periods - s0.missed_periods);
    eprintln!(
        "under load: {:.2} s, {} ticks, {} missed periods (reported, not hidden), wake p99.9 {} us",
        elapsed,
        s1.ticks - s0.ticks,
        s1.missed_periods - s0.missed_periods,
        s1.latency[0].p999_ns / 1000
    );
    assert!(t0.elapsed() >= Duration::from_secs(3));
    // Every 1 ms period is a tick or a missed period: within 2% of the elapsed time (the
    // two status stamps are taken at ticks, up to one period off each).
    let expected = elapsed * 1000.0;
    assert!(
        (periods as f64 - expected).abs() <= 0.02 * expected + 2.0,
        "{periods} periods in {elapsed} s"
    );
}

/// A CPU the machine does not have, or a priority out of range, is a usage error (exit 2,
/// naming it) with or without --strict-rt. (The warn-and-continue path of a step that
/// fails for lack of privilege cannot be provoked here: the tests run as root.)
#[test]
fn impossible_realtime_settings_exit_2() {
    let prefix = unique_prefix("strict");
    let _g = PrefixGuard(prefix.clone());
    for extra in [&["--cpu", "1000", "--strict-rt"][..], &["--cpu", "1000"]] {
        let mut args = extra.to_vec();
        args.extend(["--duration", "5"]);
        let d = Daemon::spawn(&prefix, &args);
        let (code, stderr) = d.wait(T);
        assert_eq!(code, Some(2), "{extra:?}: {stderr}");
        assert!(
            stderr.contains("real-time setup: affinity [1000]: CPU 1000 does not exist on this machine"),
            "{stderr}"
        );
    }
    let d = Daemon::spawn(&prefix, &["--fifo-priority", "150"]);
    let (code, _) = d.wait(T);
    assert_eq!(code, Some(2));
}
