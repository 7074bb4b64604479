//! Allocation-free tick, measured with a counting global allocator, and a 1,000,000-tick
//! soak of the step function with a simulated clock.
//!
//! The allocator counts only on threads that switched counting on, so tests running in
//! parallel in this binary do not see each other's allocations.

use servoloop::contract::{
    FRAME_BASE, FRAME_TOOL, JointJogCommand, JointRates, JointState, PoseCommand, StatusCode, TwistCommand,
};
use servoloop::histograms::latency::LatencySet;
use servoloop::kinematics::MAX_DOF;
use servoloop::servo::step::{Inputs, Servo};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static BYTES: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNTING.try_with(|c| {
            if c.get() {
                ALLOCATIONS.with(|a| a.set(a.get() + 1));
                BYTES.with(|b| b.set(b.get() + layout.size() as u64));
            }
        });
        // SAFETY: forwarding to the system allocator with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = COUNTING.try_with(|c| {
            if c.get() {
                ALLOCATIONS.with(|a| a.set(a.get() + 1));
            }
        });
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with counting on; returns (allocations, bytes).
fn count<R>(f: impl FnOnce() -> R) -> (u64, u64, R) {
    ALLOCATIONS.with(|a| a.set(0));
    BYTES.with(|b| b.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (ALLOCATIONS.with(|a| a.get()), BYTES.with(|b| b.get()), r)
}

const TICK_NS: u64 = 1_000_000;

/// A deterministic, adversarial input stream: a wandering twist through the wrist and
/// shoulder regions, tool-frame phases, jogs, NaN and wrong-dof garbage, gaps in the joint
/// state (stale) and in the commands (timeouts), and seq restarts.
struct Stream {
    k: u64,
    js_seq: u64,
}

impl Stream {
    fn inputs(&mut self, now: u64) -> Inputs {
        self.k += 1;
        let k = self.k;
        let t = k as f64 * 1e-3;
        let phase = (k / 5000) % 10; // a different situation every 5 s of simulated time
        // Joint positions wander through q5 = 0 and toward the shoulder (q2 ~ 0.75).
        let mut position = [0.0; MAX_DOF];
        let q = [
            0.5 * (0.3 * t).sin(),
            0.45 + 0.3 * (0.21 * t).sin(),
            0.3 + 0.2 * (0.17 * t).cos(),
            0.8 * (0.13 * t).sin(),
            0.5 * (0.11 * t).sin(),
            1.5 * (0.07 * t).cos(),
        ];
        position[..6].copy_from_slice(&q);
        let joint_state = match phase {
            3 if k % 5000 > 2500 => None, // 2.5 s without joint states: stale
            _ => {
                self.js_seq += 1;
                if phase == 7 && k.is_multiple_of(5000) {
                    self.js_seq = 1; // controller restart
                }
                let mut js = JointState {
                    seq: self.js_seq,
                    stamp_ns: now,
                    dof: 6,
                    reserved: 0,
                    position,
                    velocity: [0.0; 8],
                };
                if phase == 5 && k.is_multiple_of(97) {
                    js.position[k as usize % 8] = f64::NAN;
                }
                if phase == 5 && k.is_multiple_of(89) {
                    js.dof = 7;
                }
                Some(js)
            }
        };
        let scale = if phase == 9 { 1e6 } else { 1.0 }; // huge twists: rejected as out of range
        let twist = (k.is_multiple_of(10) && phase != 4).then(|| {
            let mut tw = TwistCommand {
                seq: k,
                stamp_ns: now,
                frame: if phase == 2 { FRAME_TOOL } else { FRAME_BASE },
                reserved: 0,
                linear: [0.1 * (0.5 * t).cos() * scale, 0.05 * (0.3 * t).sin(), -0.05],
                angular: [0.2 * (0.7 * t).sin(), 0.3, 0.1 * (0.2 * t).cos()],
            };
            if phase == 6 && k.is_multiple_of(30) {
                tw.angular[1] = f64::INFINITY;
            }
            tw
        });
        let jog = (phase == 8 && k % 10 == 5).then(|| JointJogCommand {
            seq: k,
            stamp_ns: now,
            dof: if k % 70 == 5 { 5 } else { 6 },
            reserved: 0,
            velocity: [0.5, -0.5, 0.3, 2.0, -2.0, 3.0, 0.0, 0.0],
        });
        // Pose targets in phases 3 and 4 (4 has no twists: the pose is the command in force),
        // every tenth one unreachable or with a bad quaternion (rejected).
        let pose = ((phase == 3 || phase == 4) && k % 10 == 3).then(|| PoseCommand {
            seq: k,
            stamp_ns: now,
            frame: 0,
            reserved: 0,
            position: if k % 100 == 3 {
                [5.0, 0.0, 0.0]
            } else {
                [0.9, 0.1 * (0.4 * t).sin(), 0.9]
            },
            orientation: if k % 100 == 13 {
                [0.0, 0.0, 0.0, 2.0]
            } else {
                [
                    0.0,
                    std::f64::consts::FRAC_1_SQRT_2,
                    0.0,
                    std::f64::consts::FRAC_1_SQRT_2,
                ]
            },
        });
        Inputs {
            joint_state,
            twist,
            jog,
            pose,
        }
    }
}

/// The invariants every published message keeps; `prev2` is the message before `prev`.
fn check_output(
    r: &JointRates,
    prev: &JointRates,
    prev2: &JointRates,
    limits: &servoloop::kinematics::limits::JointLimits,
) {
    for i in 0..6 {
        let v = r.velocity[i];
        assert!(v.is_finite(), "non-finite rate at seq {}", r.seq);
        assert!(
            v.abs() <= limits.velocity[i] * (1.0 + 1e-12),
            "joint {i} over its velocity limit"
        );
        // The acceleration limit holds between consecutive commands, except for the
        // designed hard stops: a stale joint state (position unknown) and the hard-bound
        // case of the position limit (JOINT_LIMIT).
        // With jerk limits (the default robot has them) the position limit never cuts at
        // once: only a stale joint state does, and the jerk bound holds on every other
        // triple of consecutive messages.
        let stale = |m: &JointRates| m.status == StatusCode::StaleJointState as u32;
        let designed_stop = stale(r)
            || stale(prev)
            || (!limits.jerk_limited() && r.flags & StatusCode::JointLimit.flag() != 0);
        if !designed_stop {
            let dv = (v - prev.velocity[i]).abs();
            assert!(
                dv <= limits.acceleration[i] * 1e-3 * (1.0 + 1e-9) + 1e-12,
                "joint {i} dv {dv} at seq {}",
                r.seq
            );
            if limits.jerk_limited() && !stale(prev2) && prev2.seq + 2 == r.seq {
                let jerk = (v - 2.0 * prev.velocity[i] + prev2.velocity[i]).abs() / 1e-6;
                assert!(
                    jerk <= limits.jerk[i] * (1.0 + 1e-9) + 1e-6,
                    "joint {i} jerk {jerk} at seq {}",
                    r.seq
                );
            }
        }
    }
    assert!(r.velocity[6..].iter().all(|v| *v == 0.0));
}

/// 100,000 ticks of the step function (solver, limits, watchdogs), histogram recording and
/// the hand-over of the histograms to the telemetry side (here a consumer thread that
/// folds them into cumulative histograms, as the daemon's does), after a warm-up, allocate
/// nothing on the loop's thread. Both solver implementations.
#[test]
fn the_step_and_histogram_recording_allocate_nothing() {
    use servoloop::daemon::handover::{Handover, LoopSide, Snapshot, TelemetrySide};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    for solver in [
        servoloop::config::SolverKind::Fast,
        servoloop::config::SolverKind::Reference,
    ] {
        let overrides = servoloop::config::Overrides {
            solver: Some(solver),
            ..Default::default()
        };
        let config =
            servoloop::config::Config::from_toml(servoloop::config::DEFAULT_CONFIG_TOML, "alloc", &overrides)
                .unwrap();
        let mut servo = Servo::new(&config);
        let shared = Arc::new(Handover::new());
        let mut hist = LoopSide::new(shared.clone());
        let stop = Arc::new(AtomicBool::new(false));
        let taken = Arc::new(AtomicU64::new(0));
        let consumer = {
            let (stop, taken) = (stop.clone(), taken.clone());
            std::thread::spawn(move || {
                let mut side = TelemetrySide::new(shared);
                let mut cumulative = LatencySet::default();
                while !stop.load(Ordering::Relaxed) {
                    if side.take(|l, _| cumulative.add(l)).is_some() {
                        taken.fetch_add(1, Ordering::Relaxed);
                    } else {
                        std::thread::sleep(std::time::Duration::from_micros(200));
                    }
                }
                cumulative
            })
        };
        let mut stream = Stream { k: 0, js_seq: 0 };
        let mut now = 1_000_000_000u64;
        // Warm-up: one pass through every phase.
        for _ in 0..50_000 {
            now += TICK_NS;
            let inputs = stream.inputs(now);
            servo.step(&inputs, now);
        }
        let n = if solver == servoloop::config::SolverKind::Fast {
            100_000
        } else {
            20_000
        };
        let inputs: Vec<Inputs> = (0..n)
            .map(|i| stream.inputs(now + (i as u64 + 1) * TICK_NS))
            .collect();
        let (allocs, bytes, handed) = count(|| {
            let mut handed = 0u64;
            for inp in &inputs {
                now += TICK_NS;
                let out = servo.step(inp, now);
                let latency = &mut hist.active().latency;
                latency.record(0, out.rates.seq % 1000 + 1);
                latency.record(1, 350);
                latency.record(3, now % 77_777);
                // Every 100 ticks the histograms go over, as the loop does (100 ms at 1 kHz).
                if out.rates.seq.is_multiple_of(100) && hist.try_hand_over(Snapshot::default()) {
                    handed += 1;
                }
            }
            handed
        });
        assert!(hist.hand_over_last(Snapshot::default(), Duration::from_secs(5)));
        while taken.load(Ordering::Relaxed) < handed + 1 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        stop.store(true, Ordering::Relaxed);
        let cumulative = consumer.join().unwrap();
        assert_eq!(
            (allocs, bytes),
            (0, 0),
            "{solver:?}: {allocs} allocations ({bytes} bytes) in {n} ticks"
        );
        // The hand-over really happened, and lost nothing: every recorded value arrived.
        assert!(handed > 0, "{solver:?}: no hand-over");
        assert_eq!(cumulative.hist[1].len(), n as u64, "{solver:?}");
    }
}

/// The real loop (`daemon::Daemon`, real iceoryx2 ports, the telemetry thread running) with
/// `servoloop run`'s default options plus a histogram directory, fed by a controller and a
/// command source on other threads, for longer than the default 10 s summary interval:
/// the loop thread allocates exactly one block per published sample (iceoryx2's loan, see
/// the next test), one per JointRates and one per status message, and nothing else: no
/// summary, log line or file write allocates on it.
#[test]
fn the_real_loop_with_default_options_allocates_only_iceoryx2_loans() {
    use servoloop::cli::args::RunArgs;
    use servoloop::daemon::Daemon;
    let prefix = format!("sltallocloop{}_", std::process::id());
    let _g = Cleanup(prefix.clone());
    let dir = std::env::temp_dir().join(format!("servoloop-alloc-loop-{}", std::process::id()));
    let mut args = RunArgs::default();
    args.ipc.iceoryx_prefix = Some(prefix.clone());
    args.histogram_dir = Some(dir.clone());
    let opts = args.daemon_options();
    assert_eq!(
        opts.summary_interval,
        Some(std::time::Duration::from_secs(10)),
        "the default"
    );
    let config = servoloop::config::Config::default_irb1400();
    let mut daemon = Daemon::start(&config, &opts).unwrap();
    let (allocs, samples, ticks) = loop_allocations(&mut daemon, &prefix, Duration::from_millis(10_500));
    assert!(ticks > 5_000, "{ticks} ticks");
    assert_eq!(
        allocs, samples,
        "{allocs} allocations for {samples} published samples"
    );
    let summary = daemon.finish().unwrap();
    assert!(summary.counters.ticks > 5_000);
    // The default summary interval wrote interval-log entries meanwhile (off the loop).
    let log = std::fs::read(dir.join("servoloop.hlog")).unwrap();
    let entries = servoloop::histograms::log::read_interval_log(&log).unwrap();
    assert!(entries.len() >= 8, "{} entries", entries.len());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The real loop recording every tick to MCAP files (`run --record`): the push into the
/// recorder's ring allocates nothing; the loop thread's allocations are iceoryx2's loans.
#[test]
fn the_real_loop_recording_every_tick_allocates_only_iceoryx2_loans() {
    use servoloop::cli::args::RunArgs;
    use servoloop::daemon::Daemon;
    let prefix = format!("sltallocrec{}_", std::process::id());
    let _g = Cleanup(prefix.clone());
    let dir = std::env::temp_dir().join(format!("servoloop-alloc-rec-{}", std::process::id()));
    let mut args = RunArgs::default();
    args.ipc.iceoryx_prefix = Some(prefix.clone());
    args.recording.record = Some(dir.clone());
    let config = servoloop::config::Config::default_irb1400();
    let mut daemon = Daemon::start(&config, &args.daemon_options()).unwrap();
    let (allocs, samples, ticks) = loop_allocations(&mut daemon, &prefix, Duration::from_secs(3));
    assert!(ticks > 1_500, "{ticks} ticks");
    assert_eq!(
        allocs, samples,
        "{allocs} allocations for {samples} published samples"
    );
    daemon.finish().unwrap();
    // The recorder did write them (off the loop).
    let files = servoloop::recording::file::recordings(&dir, "servoloop-").unwrap();
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = servoloop::recording::read(std::slice::from_ref(&dir)).unwrap();
    assert!(
        rec.ticks.len() as u64 > ticks,
        "{} ticks recorded",
        rec.ticks.len()
    );
    assert_eq!(rec.records_dropped, 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The real loop in one of the modes that wait on the joint-state event, with `mode` and
/// `phase_lock` (0 = off) from the command line's overrides, fed for 3 s after a 1 s
/// warm-up: the loop thread allocates one block per published sample and nothing else.
/// Returns the daemon's summary.
fn event_mode_allocations(
    tag: &str,
    mode: servoloop::config::LoopMode,
    phase_lock: bool,
) -> servoloop::daemon::RunSummary {
    use servoloop::config::{Config, Overrides};
    use servoloop::daemon::{Daemon, DaemonOptions};
    let prefix = format!("sltalloc{tag}{}_", std::process::id());
    let _g = Cleanup(prefix.clone());
    let overrides = Overrides {
        mode: Some(mode),
        phase_lock,
        ..Overrides::default()
    };
    let config =
        Config::from_toml(servoloop::config::DEFAULT_CONFIG_TOML, "irb1400.toml", &overrides).unwrap();
    let opts = DaemonOptions {
        prefix: Some(prefix.clone()),
        ..DaemonOptions::default()
    };
    let mut daemon = Daemon::start(&config, &opts).unwrap();
    let (allocs, samples, ticks) = loop_allocations(&mut daemon, &prefix, Duration::from_secs(3));
    // One tick per joint state or per period (about 1 kHz either way).
    assert!(ticks > 1_500, "{tag}: {ticks} ticks");
    assert_eq!(
        allocs, samples,
        "{tag}: {allocs} allocations for {samples} published samples"
    );
    daemon.finish().unwrap()
}

/// Predictive mode (the spin, the warm-up replay of the step on a second `Servo`, the
/// predictor and its quantiles, the event fallback). After the 1 s warm-up the predictor
/// is learned (it predicts after a few samples) and its quantiles have been recomputed
/// many times (every 8 samples).
#[test]
fn the_predictive_loop_allocates_only_iceoryx2_loans() {
    let summary = event_mode_allocations("pred", servoloop::config::LoopMode::Predictive, false);
    assert!(summary.latency[servoloop::contract::LATENCY_PREDICTION_ERROR].count > 1_000);
}

/// The phase lock (the slewed ticker, the wait on the event and the cycle timer, the
/// predictor) and triggered mode (the event wait with its watchdog).
#[test]
fn the_phase_locked_and_triggered_loops_allocate_only_iceoryx2_loans() {
    let summary = event_mode_allocations("phase", servoloop::config::LoopMode::Clocked, true);
    assert!(summary.latency[servoloop::contract::LATENCY_PREDICTION_ERROR].count > 1_000);
    event_mode_allocations("trig", servoloop::config::LoopMode::Triggered, false);
}

/// Runs `daemon`'s loop on this thread, fed by [`feed`] on another, for a 1 s warm-up (the
/// feeder connects, the first status and hand-overs happen), then counts this thread's
/// allocations for `window`. Returns (allocations, samples published meanwhile: ticks plus
/// status messages, ticks).
fn loop_allocations(
    daemon: &mut servoloop::daemon::Daemon,
    prefix: &str,
    window: Duration,
) -> (u64, u64, u64) {
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = AtomicBool::new(false);
    let never = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| feed(prefix, &stop));
        let t0 = std::time::Instant::now();
        while t0.elapsed() < Duration::from_secs(1) {
            daemon.tick(&never);
        }
        let (ticks0, status0) = daemon.counts();
        let (allocs, _, ()) = count(|| {
            let t1 = std::time::Instant::now();
            while t1.elapsed() < window {
                daemon.tick(&never);
            }
        });
        let (ticks1, status1) = daemon.counts();
        stop.store(true, Ordering::Relaxed);
        (allocs, (ticks1 - ticks0) + (status1 - status0), ticks1 - ticks0)
    })
}

/// Removes a prefix's files when dropped.
struct Cleanup(String);
impl Drop for Cleanup {
    fn drop(&mut self) {
        servoloop::ipc::remove_prefix_files(&self.0);
    }
}

/// A controller (joint states about every millisecond, notified) and a command source (a small twist) on
/// `prefix` until `stop`.
fn feed(prefix: &str, stop: &std::sync::atomic::AtomicBool) {
    use servoloop::ipc::{ClientPorts, monotonic_ns, send};
    let ports = ClientPorts::new("alloc-feeder", "irb1400", Some(prefix)).unwrap();
    let js = ports.joint_state_publisher().unwrap();
    let js_event = ports.joint_state_notifier().unwrap();
    let twist = ports.twist_publisher().unwrap();
    let mut seq = 0;
    let mut position = [0.0; MAX_DOF];
    position[..6].copy_from_slice(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2]);
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        seq += 1;
        let now = monotonic_ns();
        let state = JointState {
            seq,
            stamp_ns: now,
            dof: 6,
            reserved: 0,
            position,
            velocity: [0.0; MAX_DOF],
        };
        let _ = send(&js, state);
        let _ = js_event.notify();
        let cmd = TwistCommand::new(
            seq,
            now,
            servoloop::contract::TwistFrame::Base,
            [0.01, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        let _ = send(&twist, cmd);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

/// The loop's IPC calls, measured the same way on a real iceoryx2 node: receiving from an
/// empty or a full latest-value buffer and notifying allocate nothing; each published
/// sample allocates once (iceoryx2 0.10 creates a reference-counted handle per loan in
/// `Publisher::loan_uninit`, and `send_copy` goes through the same path; no other send
/// method exists for typed payloads). So a tick allocates exactly one block for its
/// JointRates, plus one per status message (every 20 ms).
#[test]
fn ipc_calls_per_tick_allocate_as_documented() {
    use servoloop::ipc::{self, ClientPorts};
    // This binary's own prefix (pid: unique on the machine), its files removed at the end.
    let prefix = format!("sltalloc{}_", std::process::id());
    let _g = Cleanup(prefix.clone());
    let ports = ClientPorts::new("alloc-test", "irb1400", Some(&prefix)).unwrap();
    let js_pub = ports.joint_state_publisher().unwrap();
    let js_sub = ports.joint_state_subscriber().unwrap();
    let rates_pub = ipc::publisher::<JointRates, _>(&ports.node, "irb1400", "joint_rates").unwrap();
    let rates_event = ipc::notifier(&ports.node, "irb1400", "joint_rates").unwrap();
    for _ in 0..100 {
        ipc::send(&js_pub, JointState::default()).unwrap();
        let _ = ipc::receive_newest(&js_sub);
        ipc::send(&rates_pub, JointRates::default()).unwrap();
        rates_event.notify().unwrap();
    }
    let ticks = 10_000u64;
    let (empty_receive, _, _) = count(|| {
        for _ in 0..ticks {
            let (s, r) = ipc::receive_newest(&js_sub);
            assert!(s.is_none() && r.is_ok());
        }
    });
    let (full_receive, _, _) = count(|| {
        for _ in 0..ticks {
            COUNTING.with(|c| c.set(false));
            ipc::send(&js_pub, JointState::default()).unwrap();
            COUNTING.with(|c| c.set(true));
            let (s, _) = ipc::receive_newest(&js_sub);
            assert!(s.is_some());
        }
    });
    let (notify, _, _) = count(|| {
        for _ in 0..ticks {
            rates_event.notify().unwrap();
        }
    });
    let (sends, bytes, _) = count(|| {
        for _ in 0..ticks {
            ipc::send(&rates_pub, JointRates::default()).unwrap();
        }
    });
    eprintln!(
        "per tick: receive(empty) {}, receive(sample) {}, notify {}, send {} ({} bytes)",
        empty_receive as f64 / ticks as f64,
        full_receive as f64 / ticks as f64,
        notify as f64 / ticks as f64,
        sends as f64 / ticks as f64,
        bytes / ticks
    );
    assert_eq!(empty_receive, 0);
    assert_eq!(full_receive, 0);
    assert_eq!(notify, 0);
    assert_eq!(sends, ticks, "one allocation per published sample");
}

/// Soak: 1,000,000 ticks with a simulated clock through every phase of the adversarial
/// stream: no non-finite output, limits kept, counters consistent with what was injected,
/// and no allocation (so no memory growth) after the first pass.
#[test]
fn soak_a_million_ticks() {
    let config = servoloop::config::Config::default_irb1400();
    let limits = config.robot().limits;
    let mut servo = Servo::new(&config);
    let mut stream = Stream { k: 0, js_seq: 0 };
    let mut now = 1_000_000_000u64;
    let mut prev = JointRates::default();
    let mut prev2 = JointRates::default();
    assert!(limits.jerk_limited(), "the default robot is jerk-limited");
    let mut status_changes = 0u64;
    let mut last_status = None;
    let mut rejections = 0u64;
    let mut allocs = 0u64;
    for k in 0..1_000_000u64 {
        now += TICK_NS;
        let inputs = stream.inputs(now);
        let (a, _, out) = count(|| servo.step(&inputs, now));
        if k >= 50_000 {
            allocs += a;
        }
        check_output(&out.rates, &prev, &prev2, &limits);
        assert_eq!(out.rates.seq, k + 1, "one message per tick, numbered");
        if last_status.is_some_and(|s| s != out.rates.status) {
            status_changes += 1;
        }
        last_status = Some(out.rates.status);
        rejections += out.rejected.is_some() as u64;
        prev2 = prev;
        prev = out.rates;
    }
    let c = servo.counters;
    assert_eq!(c.ticks, 1_000_000);
    assert_eq!(allocs, 0, "allocations after warm-up");
    // The first tick's change from the initial state is counted by the servo, not here.
    assert!(c.status_changes == status_changes || c.status_changes == status_changes + 1);
    // Rejections: each tick rejects at most one message per channel; the total the servo
    // counts is at least the ticks that reported one.
    let rejected = c.rejected_joint_state + c.rejected_twist + c.rejected_jog + c.rejected_pose;
    assert!(
        rejected >= rejections && rejections > 1000,
        "rejected {rejected}, ticks with a rejection {rejections}"
    );
    assert!(c.publisher_restarts >= 1);
}

/// The step of every shipped URDF robot (general kinematics, the `J J^T` form, the Panda's
/// and the iiwa's null-space task on) allocates nothing either.
#[test]
fn the_step_of_every_shipped_robot_allocates_nothing() {
    use servoloop::contract::{JointState, TwistCommand};
    for robot in ["ur5e", "panda", "iiwa14", "irb1400"] {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("config/robots/{robot}.toml"));
        let config = servoloop::config::Config::load(
            &servoloop::config::ConfigSource::toml(path),
            &servoloop::config::Overrides::default(),
        )
        .unwrap();
        let mut servo = Servo::new(&config);
        let dof = config.robot().dof();
        let q0 = *config.sim_initial();
        let f = config.robot().chain.frames(&q0);
        let r = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
            f.tool_rot,
        ));
        let start = (f.tool_point, [r.i, r.j, r.k, r.w]);
        let inputs = |k: u64| {
            let t = k as f64 * 1e-3;
            let position = std::array::from_fn(|i| {
                if i < dof {
                    q0[i] + 0.2 * (0.5 * t + i as f64).sin()
                } else {
                    0.0
                }
            });
            Inputs {
                joint_state: Some(JointState {
                    seq: k,
                    stamp_ns: 1_000_000_000 + k * TICK_NS,
                    dof: dof as u32,
                    reserved: 0,
                    position,
                    velocity: [0.0; 8],
                }),
                twist: Some(TwistCommand {
                    seq: k,
                    stamp_ns: 1_000_000_000 + k * TICK_NS,
                    frame: (k / 5000 % 2) as u32, // base and tool frames in turn
                    reserved: 0,
                    linear: [0.05, -0.02, 0.03],
                    angular: [0.0, 0.1, 0.2],
                }),
                jog: None,
                // The tool's start pose, 2 cm up, in every third block of 5000 ticks (the
                // newest command wins: pose and twist in turn).
                pose: (k / 5000 % 3 == 2).then(|| PoseCommand {
                    seq: k,
                    stamp_ns: 1_000_000_000 + k * TICK_NS + 1,
                    frame: 0,
                    reserved: 0,
                    position: [start.0[0], start.0[1], start.0[2] + 0.02],
                    orientation: start.1,
                }),
            }
        };
        for k in 1..=20_000 {
            servo.step(&inputs(k), 1_000_000_000 + k * TICK_NS);
        }
        let batch: Vec<Inputs> = (20_001..=40_000).map(inputs).collect();
        let (allocs, bytes, _) = count(|| {
            for (k, inp) in (20_001..=40_000u64).zip(&batch) {
                servo.step(inp, 1_000_000_000 + k * TICK_NS);
            }
        });
        assert_eq!(
            (allocs, bytes),
            (0, 0),
            "{robot}: {allocs} allocations ({bytes} bytes) in 20,000 ticks"
        );
    }
}

/// The step with the default robot's body model (self-collision), obstacles and a
/// workspace box near the stream's motion allocates nothing either, nor does taking or
/// rejecting an obstacle table: the damper ran (rows changed the rates) on ticks inside
/// the counted window.
#[test]
fn the_step_with_a_body_model_and_obstacles_allocates_nothing() {
    let base = servoloop::config::Config::from_toml(
        servoloop::config::DEFAULT_CONFIG_TOML,
        "alloc",
        &Default::default(),
    )
    .unwrap();
    let q = servoloop::kinematics::joint_vec(&[0.0, 0.45, 0.3, 0.0, 0.0, 1.5]);
    let p = base.robot().chain.moving_frames(&q).tool_point;
    let text = format!(
        "{}\n[[collision.obstacles]]\nname = \"table\"\nhalfspace = {{ point = [0.0, 0.0, {}], normal = [0.0, 0.0, 1.0] }}\n\
         [[collision.obstacles]]\nname = \"ball\"\nsphere = {{ center = [{}, {}, {}], radius = 0.05 }}\n\
         [collision.workspace]\nmin = [{}, {}, {}]\nmax = [{}, {}, {}]\n",
        servoloop::config::DEFAULT_CONFIG_TOML,
        p.z - 0.15,
        p.x + 0.15,
        p.y,
        p.z,
        p.x - 0.3,
        p.y - 0.3,
        p.z - 0.3,
        p.x + 0.1,
        p.y + 0.3,
        p.z + 0.3,
    );
    let config = servoloop::config::Config::from_toml(&text, "alloc", &Default::default()).unwrap();
    assert!(config.collision().is_on());
    let mut servo = Servo::new(&config);
    let mut stream = Stream { k: 0, js_seq: 0 };
    let mut now = 1_000_000_000u64;
    for _ in 0..50_000 {
        now += TICK_NS;
        let inputs = stream.inputs(now);
        servo.step(&inputs, now);
    }
    let inputs: Vec<Inputs> = (0..50_000)
        .map(|i| stream.inputs(now + (i as u64 + 1) * TICK_NS))
        .collect();
    // Obstacle tables offered inside the window (the obstacles service): a good one
    // (a second ball beside the first) and a rejected one (a NaN radius), in turn.
    use servoloop::contract::{ObstacleEntry, ObstacleTable};
    let ball = ObstacleEntry::sphere(1, [p.x + 0.15, p.y + 0.1, p.z], 0.05);
    let mut bad = ball;
    bad.params[3] = f64::NAN;
    let tables = [
        ObstacleTable::new(1, 0, &[ball]),
        ObstacleTable::new(2, 0, &[ball, bad]),
    ];
    let before = servo.counters.collision_limited_ticks;
    let (allocs, bytes, _) = count(|| {
        for (i, inp) in inputs.iter().enumerate() {
            now += TICK_NS;
            if i % 1000 == 0 {
                let _ = std::hint::black_box(servo.offer_obstacles(&tables[(i / 1000) % 2], now));
            }
            std::hint::black_box(servo.step(std::hint::black_box(inp), now));
        }
    });
    assert_eq!(
        (allocs, bytes),
        (0, 0),
        "the step with collision checking allocated"
    );
    assert!(
        servo.counters.collision_limited_ticks > before,
        "the damper changed no rate in the counted window: the test would prove nothing"
    );
    assert_eq!(
        (servo.counters.obstacle_tables, servo.counters.rejected_obstacles),
        (25, 25),
        "every table offered was taken or rejected"
    );
}
