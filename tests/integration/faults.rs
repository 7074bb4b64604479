//! Faults with real processes: a daemon killed over and over, a command publisher killed
//! mid-stream, clients with the wrong payload type, both cores busy, real-time setup
//! failures. (The simulator killed mid-motion is in tests/demo.rs.)

use crate::common::home;
use crate::common::ipc::{Client, Daemon, PrefixGuard, count_prefix_files, unique_prefix};
use iceoryx2::prelude::*;
use servoloop::contract::{JointRates, ServoStatus, StatusCode, TwistCommand};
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
    let (_g, _d, mut c) = crate::common::ipc::started("types", &[], false);
    assert_eq!(
        std::mem::size_of::<ForeignTwist>(),
        std::mem::size_of::<TwistCommand>()
    );
    let e = servoloop::ipc::publisher::<ShortTwist, _>(&c.ports.node, "irb1400", "twist_command")
        .err()
        .unwrap();
    let msg = e.to_string();
    assert!(msg.contains("\"servoloop::TwistCommand\" (32 bytes"), "{msg}");
    assert!(msg.contains("IncompatibleTypes"), "{msg}");
    let e = servoloop::ipc::publisher::<ForeignTwist, _>(&c.ports.node, "irb1400", "twist_command")
        .err()
        .unwrap();
    assert!(e.to_string().contains("\"acme::Twist\" (72 bytes"), "{e}");
    let before = c.last_rates.unwrap().seq;
    c.pump_until(T, "still serving", |_| {}, |r, _| r.seq > before + 50);
}

/// Two CPU hogs at normal priority for 3 s beside a daemon started with `args` and a
/// client publishing a joint state about every millisecond. Returns the statuses from
/// before and after the load.
fn under_load(args: &[&str]) -> (ServoStatus, ServoStatus) {
    let prefix = unique_prefix("load");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, args);
    let mut c = Client::new(&prefix, "test-client");
    c.q = home();
    c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 0);
    c.pump_until(T, "a status", |_| {}, |_, s| s.is_some());
    let s0 = c.last_status.unwrap();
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
    // Each sample notified, as the contract asks of a joint-state publisher.
    let notifier = c.ports.joint_state_notifier().unwrap();
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        c.publish_joint_state();
        notifier.notify().unwrap();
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
        |_| {
            notifier.notify().unwrap();
        },
        |_, s| s.is_some_and(|s| s.seq > seq + 1),
    );
    let s1 = c.last_status.unwrap();
    // The two statuses bracket the whole loaded stretch (a status left over from before it
    // would make the counts vacuous); the 0.1 s allows for their 20 ms publication.
    let elapsed = (s1.stamp_ns - s0.stamp_ns) as f64 * 1e-9;
    assert!(
        elapsed >= 2.9,
        "the statuses span {elapsed:.2} s of the 3 s under load"
    );
    (s0, s1)
}

/// The plain clocked mode under load: the daemon keeps running and its counters stay
/// consistent: every period of its fixed grid is either a tick or a counted missed period.
#[test]
fn under_load_the_counters_stay_consistent() {
    let (s0, s1) = under_load(&["--no-phase-lock"]);
    let elapsed = (s1.stamp_ns - s0.stamp_ns) as f64 * 1e-9;
    let periods = (s1.ticks - s0.ticks) + (s1.missed_periods - s0.missed_periods);
    eprintln!(
        "under load: {:.2} s, {} ticks, {} missed periods (reported, not hidden), wake p99.9 {} us",
        elapsed,
        s1.ticks - s0.ticks,
        s1.missed_periods - s0.missed_periods,
        s1.latency[0].p999_ns / 1000
    );
    // Every 1 ms period is a tick or a missed period: within 2% of the elapsed time (the
    // two status stamps are taken at ticks, up to one period off each).
    let expected = elapsed * 1000.0;
    assert!(
        (periods as f64 - expected).abs() <= 0.02 * expected + 2.0,
        "{periods} periods in {elapsed} s"
    );
}

/// The shipped default (clocked, phase-locked, SCHED_FIFO 80) under the same load: every
/// joint state the client published is answered, each by a tick of its own, but for the
/// machine's own stalls (below). (The client's own period, about 1.1 ms at normal priority beside the hogs, is
/// what the phase lock follows, so its ticks are not counted against the 1 kHz grid.)
#[test]
fn under_load_the_default_mode_answers_every_sample() {
    let (s0, s1) = under_load(&[]);
    assert_eq!(s1.phase_lock, 1);
    let answered = s1.samples_answered - s0.samples_answered;
    eprintln!(
        "under load, phase-locked: {answered} answered, {} late, {} skipped, {} ticks, {} missed periods",
        s1.samples_answered_late - s0.samples_answered_late,
        s1.samples_skipped - s0.samples_skipped,
        s1.ticks - s0.ticks,
        s1.missed_periods - s0.missed_periods
    );
    // At least one sample per 1.5 ms of the 3 s: the client kept publishing.
    assert!(answered >= 2000, "{answered} answered");
    // At most 0.1% never answered, beyond the periods the loop itself missed: the
    // machine's own stalls (on a VM the vCPU is sometimes descheduled for milliseconds)
    // skip a sample per missed period in any mode. A phase lock that ended its wait only
    // on a sample of its grid's current period (two in one period: the first
    // overwritten) skipped up to 0.46% here (13 of 2808) with no missed period.
    let skipped = s1.samples_skipped - s0.samples_skipped;
    let missed = s1.missed_periods - s0.missed_periods;
    assert!(
        skipped * 1000 <= answered + 1000 * missed,
        "{skipped} of {answered} skipped, {missed} periods missed"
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

/// The instance lock file: removed at a clean exit; left by SIGKILL, and then no obstacle
/// to the next start (the kernel dropped the lock with the process).
#[test]
fn lock_file_is_removed_at_exit_and_a_stale_one_never_blocks() {
    let prefix = unique_prefix("lockfile");
    let _g = PrefixGuard(prefix.clone());
    let lock = servoloop::ipc::root_path(&servoloop::ipc::iceoryx_config(Some(&prefix)).unwrap())
        .join(format!("{prefix}servoloop_irb1400.lock"));
    let serve = |d: &Daemon| {
        let mut c = Client::controller(&prefix, "test-lock");
        c.q = home();
        c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 10);
        assert!(lock.exists(), "lock file while running");
        let pid = std::fs::read_to_string(&lock).unwrap();
        assert_eq!(pid.trim(), d.child.id().to_string());
    };
    let d = Daemon::spawn(&prefix, &[]);
    serve(&d);
    d.signal(libc::SIGKILL);
    let _ = d.wait(T);
    assert!(lock.exists(), "SIGKILL leaves the file behind");
    let d = Daemon::spawn(&prefix, &[]);
    serve(&d);
    d.signal(libc::SIGTERM);
    let (code, stderr) = d.wait(T);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!lock.exists(), "a clean exit removes the lock file");
}

/// Threads of the daemon and their scheduling (`/proc/PID/task`): (tid, name, policy,
/// allowed CPUs).
fn threads(pid: u32) -> Vec<(u32, String, u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap().flatten() {
        let tid: u32 = e.file_name().to_string_lossy().parse().unwrap();
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap();
        let name = stat[stat.find('(').unwrap() + 1..stat.rfind(')').unwrap()].to_string();
        // Fields after the name, 1-based from field 3: policy is field 41.
        let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split_whitespace().collect();
        let policy: u32 = fields[41 - 3].parse().unwrap();
        let status = std::fs::read_to_string(e.path().join("status")).unwrap();
        let cpus = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim()
            .to_string();
        out.push((tid, name, policy, cpus));
    }
    out
}

/// With the default configuration the daemon holds its idle-state request
/// (`realtime.cpu_dma_latency_us = 0`) while it runs: `/dev/cpu_dma_latency` is open in it,
/// and the machine's limit read back is 0 us (any daemon of a test running beside this one
/// could hold that too: the open file is what shows this daemon's request). (This machine
/// runs the tests as root; without the privilege the step is a warning, as the other
/// real-time steps.)
#[test]
fn the_daemon_holds_its_idle_state_request_while_it_runs() {
    let (_g, d, mut c) = crate::common::ipc::started("dmalat", &[], true);
    c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 20);
    let pid = d.child.id();
    let open: Vec<_> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .filter(|p| p == std::path::Path::new("/dev/cpu_dma_latency"))
        .collect();
    assert_eq!(open.len(), 1, "the daemon holds /dev/cpu_dma_latency open once");
    assert_eq!(servoloop::sys::rt::current_cpu_dma_latency(), Some(0));
}

/// With `--fifo-priority 80 --cpu 1`, only the loop thread runs SCHED_FIFO on CPU 1; every
/// other thread of the daemon (the telemetry thread, and any iceoryx2 might start) runs
/// SCHED_OTHER on every CPU.
#[test]
fn only_the_loop_thread_is_real_time() {
    let cpus = servoloop::sys::rt::configured_cpus();
    if cpus < 2 {
        // --cpu 1 needs a second CPU; say so instead of passing silently.
        panic!("this test needs 2 CPUs, the machine has {cpus}");
    }
    let prefix = unique_prefix("threads");
    let _g = PrefixGuard(prefix.clone());
    let d = Daemon::spawn(
        &prefix,
        &[
            "--fifo-priority",
            "80",
            "--cpu",
            "1",
            "--histogram-dir",
            "/tmp/servoloop-threads-test",
        ],
    );
    let mut c = Client::controller(&prefix, "test-threads");
    c.q = home();
    c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 50);
    let pid = d.child.id();
    let all = format!("0-{}", cpus - 1);
    let threads = threads(pid);
    assert!(threads.len() >= 2, "{threads:?}");
    for (tid, name, policy, allowed) in &threads {
        if *tid == pid {
            assert_eq!(
                (*policy, allowed.as_str()),
                (libc::SCHED_FIFO as u32, "1"),
                "loop thread {name}"
            );
        } else {
            assert_eq!(
                (*policy, allowed.as_str()),
                (libc::SCHED_OTHER as u32, all.as_str()),
                "thread {tid} {name}"
            );
        }
    }
    assert!(threads.iter().any(|t| t.1 == "servoloop-telem"), "{threads:?}");
    // The default black box's recorder: normal priority, every CPU, like the telemetry.
    assert!(threads.iter().any(|t| t.1 == "servoloop-rec"), "{threads:?}");
    drop(d);
    let _ = std::fs::remove_dir_all("/tmp/servoloop-threads-test");
}

/// The loop thread's read/write-class system calls (`syscr`, `syscw` in
/// /proc/PID/task/TID/io): every write to a file, a pipe or the terminal, and every read of
/// one, is counted there; shared-memory access and the clock are not system calls of
/// either class, and iceoryx2's event notification (a socket `sendto`) is not counted.
fn loop_io(pid: u32) -> (u64, u64) {
    let io = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/io")).unwrap();
    let field = |k: &str| -> u64 {
        io.lines()
            .find_map(|l| l.strip_prefix(k))
            .unwrap()
            .trim()
            .parse()
            .unwrap()
    };
    (field("syscr:"), field("syscw:"))
}

/// `servoloop run` with its default options (a 10 s summary interval, the log at info),
/// histograms on, served by a controller for 12 s: the periodic summary is logged and the
/// interval log written meanwhile, and the loop thread makes no read or write system
/// call at all in that time: the telemetry thread does all of it.
#[test]
fn the_loop_thread_does_no_io_with_the_default_options() {
    loop_thread_io_check("loopio", &[]);
}

/// The same with `--record`: the recorder thread writes the MCAP files meanwhile, the
/// loop thread still makes no read or write system call.
#[test]
fn the_loop_thread_does_no_io_while_every_tick_is_recorded() {
    let dir = std::env::temp_dir().join(format!("servoloop-loopio-rec-{}", std::process::id()));
    loop_thread_io_check("loopiorec", &["--record".into(), dir.display().to_string()]);
    let rec = servoloop::recording::read(std::slice::from_ref(&dir)).unwrap();
    assert!(rec.ticks.len() > 10_000, "{} ticks recorded", rec.ticks.len());
    let _ = std::fs::remove_dir_all(&dir);
}

fn loop_thread_io_check(tag: &str, extra: &[String]) {
    let prefix = unique_prefix(tag);
    let _g = PrefixGuard(prefix.clone());
    let dir = std::env::temp_dir().join(format!("servoloop-{tag}-{}", std::process::id()));
    let mut args = vec![
        "run".into(),
        "--iceoryx-prefix".into(),
        prefix.clone(),
        "--histogram-dir".into(),
        dir.display().to_string(),
    ];
    args.extend_from_slice(extra);
    let d = servoloop::tools::child::Child::spawn(
        "daemon",
        std::path::Path::new(env!("CARGO_BIN_EXE_servoloop")),
        &args,
        Some("info"),
    )
    .unwrap();
    let mut c = Client::controller(&prefix, &format!("test-{tag}"));
    c.q = home();
    c.pump_until(T, "serving", |_| {}, |r, _| r.joint_state_seq > 100);
    let pid = d.id();
    let before = loop_io(pid);
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(12) {
        c.publish_joint_state();
        std::thread::sleep(Duration::from_millis(1));
    }
    let after = loop_io(pid);
    // The counter does count this thread's writes: it logged its start-up lines.
    assert!(before.1 > 0, "no write counted at start-up: {before:?}");
    let out = d.stop(T);
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stderr.contains("periodic summary"),
        "no periodic summary: {}",
        out.stderr
    );
    let log =
        servoloop::histograms::log::read_interval_log(&std::fs::read(dir.join("servoloop.hlog")).unwrap())
            .unwrap();
    assert!(log.len() >= 4, "interval log entries: {}", log.len());
    assert_eq!(after, before, "loop thread (syscr, syscw) before and after 12 s");
    let _ = std::fs::remove_dir_all(&dir);
}
