//! Predictive mode and the phase-locked clocked mode through real processes: every joint
//! state answered, staleness published on time, no CPU while the controller is silent.
//! No timing assertions beyond the contract's own timeouts: what is measured here is
//! counts, and CPU time from /proc (a property of the wait strategy, not of the machine's
//! speed: a loop that spins shows whole percents, one that blocks shows almost nothing).

use crate::common::ipc::{Client, Daemon, PrefixGuard};
use servoloop::contract::{ServoStatus, StatusCode};
use servoloop::daemon::predict::{ArrivalPredictor, Seen};
use servoloop::ipc::receive_newest;
use servoloop::sys::clock::{Ticker, monotonic_ns};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(10);

/// A daemon with `args` and a controller alone (`common::ipc::started`).
fn started(tag: &str, args: &[&str]) -> (PrefixGuard, Daemon, Client) {
    crate::common::ipc::started(tag, args, true)
}

/// User + system CPU time of the loop thread of daemon `pid` (ns): its main thread,
/// /proc/PID/task/PID/stat. The loop thread alone, because that is where the wait
/// strategy runs; the telemetry thread's steady polling is the same in every mode.
fn cpu_ns(pid: u32) -> u64 {
    servoloop::sys::cputime::cpu_time_ns(pid, Some(pid)).expect("the daemon's loop thread")
}

fn newest_status(c: &Client, within: Duration) -> ServoStatus {
    let start = Instant::now();
    let mut last = None;
    while start.elapsed() < within {
        if let (Some(s), _) = receive_newest(&c.status) {
            last = Some(s);
        }
        if last.is_some() && start.elapsed() > Duration::from_millis(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    last.expect("a status")
}

/// A controller at `period_ns` for `n` samples; each sample's answer awaited with
/// `ipc::AnswerWait` (spin, then the event). Returns how many answers named their sample,
/// and each sample's (seq, stamp).
/// `cycle_spin`: the controller's cycle on time to the microsecond (it busy-waits that
/// long before each deadline, as one driven by a hardware clock), or with the OS timer's
/// jitter (zero).
fn control(
    c: &mut Client,
    period_ns: u64,
    n: u64,
    spin: Duration,
    cycle_spin: Duration,
) -> (u64, Vec<(u64, u64)>) {
    let mut wait = c.ports.answer_wait(spin).unwrap();
    let notifier = c.ports.joint_state_notifier().unwrap();
    let mut ticker = Ticker::new(period_ns, monotonic_ns());
    let mut named = 0;
    let mut sent = Vec::with_capacity(n as usize);
    for _ in 0..n {
        if cycle_spin.is_zero() {
            ticker.wait();
        } else {
            ticker.wait_precise(cycle_spin.as_nanos() as u64);
        }
        let stamp = c.publish_joint_state();
        sent.push((c.js_seq, stamp));
        notifier.notify().unwrap();
        // Every answer up to the one for this sample: a clocked daemon answers each
        // sample at least once when it ticks faster than the samples come.
        let want = c.js_seq;
        let deadline = Instant::now() + Duration::from_secs(1);
        while Instant::now() < deadline {
            match wait.wait_for(want, Duration::from_millis(100)) {
                Some(r) if r.joint_state_seq == want => {
                    named += 1;
                    break;
                }
                Some(_) => break, // a later sample already (only if we fell behind)
                None => {}
            }
        }
    }
    (named, sent)
}

/// Stops publishing (call it right after the last sample) and returns (how long after the
/// last sample's stamp the first STALE_JOINT_STATE was published, the loop thread's CPU
/// use over the next `quiet` as a fraction of one core, ticks during `quiet`).
fn go_silent(c: &mut Client, pid: u32, quiet: Duration) -> (Duration, f64, u64) {
    let stopped = Instant::now();
    c.last_rates = None;
    let stale_after = loop {
        assert!(stopped.elapsed() < T, "no STALE_JOINT_STATE within {T:?}");
        c.poll();
        if let Some(r) = c.last_rates
            && r.status == StatusCode::StaleJointState as u32
        {
            // When the daemon published it, after the last sample's stamp.
            break Duration::from_nanos(r.stamp_ns - r.joint_state_stamp_ns);
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let s0 = newest_status(c, T);
    let (t0, c0) = (Instant::now(), cpu_ns(pid));
    std::thread::sleep(quiet);
    let (t1, c1) = (Instant::now(), cpu_ns(pid));
    let s1 = newest_status(c, T);
    let cpu = (c1 - c0) as f64 / (t1 - t0).as_nanos() as f64;
    (stale_after, cpu, s1.ticks - s0.ticks)
}

/// The daemon learned the period of the stamps it was sent: within 25% of what the same
/// estimator (`daemon::predict`, whose accuracy `tests/integration/predict.rs` checks on
/// synthetic arrivals) learns from the stamps the test published, or of the nominal
/// period. 25% still catches a period off by a missed or doubled sample (50%, 100%),
/// what this checks. Not tighter: under two busy threads the daemon, which sees only some
/// of the samples, reports 1.07-1.2 ms where the replica fed all 600 gives 1.000 ms. A
/// sender held up and then catching up sends a burst that the median of the last 15
/// intervals can take for a new rate, and the fit restarts over a short history; the
/// daemon and the replica see different bursts. A known limit of the predictor (a 20%
/// period error makes predictions miss and the loop fall back to the event wait), not of
/// this test's jitter.
fn assert_learned(learned_s: f64, sent: &[(u64, u64)], nominal_s: f64) {
    let mut replica = ArrivalPredictor::new();
    for &(seq, stamp) in sent {
        replica.observe(seq, stamp, stamp, Seen::Unpredicted);
    }
    let replica_s = replica.period_ns().expect("a period from the stamps") * 1e-9;
    let near = |want: f64| (learned_s - want).abs() < 0.25 * want;
    assert!(
        near(nominal_s) || near(replica_s),
        "learned period {learned_s} s; the stamps sent give {replica_s} s (nominal {nominal_s} s)"
    );
}

/// Predictive mode: a 1 kHz controller (with the client side's fast wait) gets an answer
/// naming each of its 600 samples; the daemon learned the period the controller kept
/// (`assert_learned`); after the controller stops, STALE comes after `state_timeout`
/// (0.05 s) and within its watchdog (the same 0.05 s) plus the status period and the
/// client's polling (0.15 s in all); and the silent daemon's loop thread uses under 1% of
/// a core over 2 s (it blocks on the event: one that spun its 0.1 ms budget every
/// millisecond would use 10%).
#[test]
fn predictive_mode_answers_each_sample_and_rests_when_the_controller_stops() {
    let (_g, daemon, mut c) = started("predictive", &["--mode", "predictive"]);
    // The counts from here: the start-up pump's first sample may come before the first tick.
    let s0 = newest_status(&c, T);
    // A regular controller, what predictive mode is for (docs/commands.md).
    let (named, sent) = control(
        &mut c,
        1_000_000,
        600,
        Duration::from_micros(300),
        Duration::from_micros(200),
    );
    let (stale_after, cpu, ticks) = go_silent(&mut c, daemon.child.id(), Duration::from_secs(2));
    assert_eq!(named, 600, "every joint state answered by name");
    let s = newest_status(&c, T);
    assert_eq!(s.contract_version, servoloop::contract::CONTRACT_VERSION);
    assert_eq!(s.mode, 3, "predictive");
    assert_learned(s.joint_state_period, &sent, 1e-3);
    // Each sample after the first few (learned from before predictions begin) is counted
    // as caught by the spin, there before it, or after its window.
    // A machine whose wake-ups made the prediction not pay falls back to the event wait
    // (wake_fallbacks), after a verdict over 64 predicted samples each time; the samples
    // answered so are not classified.
    let counted = s.arrivals_on_time + s.arrivals_early + s.arrivals_late;
    if s.wake_fallbacks == 0 {
        assert!(counted >= 590, "{counted} arrivals counted");
    } else {
        assert!(
            counted >= 64 * s.wake_fallbacks,
            "{counted} arrivals counted, {} fallbacks",
            s.wake_fallbacks
        );
    }
    // Every sample was named by an answer, so the daemon's own count (contract v8) has
    // them all and no gap; whether an answer came late is the machine's, not asserted.
    let answered = s.samples_answered - s0.samples_answered;
    assert!(answered >= 600, "{answered} answered");
    assert_eq!(s.samples_skipped - s0.samples_skipped, 0);
    assert!(s.samples_answered_late - s0.samples_answered_late <= answered);
    assert!(
        stale_after >= Duration::from_millis(45) && stale_after < Duration::from_millis(150),
        "STALE after {stale_after:?}"
    );
    assert!(
        cpu < 0.01,
        "silent predictive daemon used {:.2}% of a core",
        cpu * 100.0
    );
    // Still ticking (the watchdog's ticks publish the staleness), about 20 a second.
    assert!(ticks >= 20, "{ticks} ticks in 2 s of silence");
}

/// The phase-locked clocked mode at 1 kHz with a 500 Hz controller: every sample named by
/// an answer; the ticks go on at the configured rate when the controller stops (the
/// phase lock never spins: its CPU while silent is the plain ticker's); STALE on time.
/// The CPU bound of the silent phase is checked at 25 Hz: a plain ticker's own cost is
/// per tick (on this kind of machine, a nested VM, about 1% of a core at 100 Hz in the
/// kernel's accounting, whose resolution over 2 s is 0.5%), and what is tested is that
/// the phase lock adds nothing to it once the samples stop.
#[test]
fn phase_locked_mode_answers_each_sample_and_keeps_its_rate_when_the_controller_stops() {
    let (_g, daemon, mut c) = started("phaselock", &["--mode", "clocked", "--phase-lock"]);
    let s0 = newest_status(&c, T);
    let (named, sent) = control(&mut c, 2_000_000, 300, Duration::ZERO, Duration::ZERO);
    let (stale_after, _, ticks) = go_silent(&mut c, daemon.child.id(), Duration::from_secs(2));
    assert_eq!(named, 300, "every joint state answered by name");
    let s = newest_status(&c, T);
    assert_eq!((s.mode, s.phase_lock), (0, 1), "clocked, phase-locked");
    assert!(s.samples_answered - s0.samples_answered >= 300);
    assert_eq!(s.samples_skipped - s0.samples_skipped, 0);
    assert_learned(s.joint_state_period, &sent, 2e-3);
    assert!(
        stale_after >= Duration::from_millis(45) && stale_after < Duration::from_millis(150),
        "STALE after {stale_after:?}"
    );
    // 2000 ticks in 2 s, less what the status-sampling window and missed periods take:
    // within 10%.
    assert!((1800..=2200).contains(&ticks), "{ticks} ticks in 2 s");
    drop(daemon);

    let (_g2, daemon, mut c) = started(
        "phaselock25",
        &["--mode", "clocked", "--phase-lock", "--rate", "25"],
    );
    // A 10 Hz controller: every sample named by one of the 25 Hz ticks.
    assert_eq!(
        control(&mut c, 100_000_000, 20, Duration::ZERO, Duration::ZERO).0,
        20
    );
    let (_, cpu, ticks) = go_silent(&mut c, daemon.child.id(), Duration::from_secs(2));
    assert!(
        cpu < 0.01,
        "silent phase-locked daemon used {:.2}% of a core",
        cpu * 100.0
    );
    assert!((45..=55).contains(&ticks), "{ticks} ticks in 2 s at 25 Hz");
}

/// The controller's wait on a cycle timer (`AnswerWait::wait_for_until`): against a
/// triggered daemon, 300 samples at 1 kHz each get the answer that names them, the timer
/// armed once per cycle (0.1 s after the sample: generous, so a loaded test machine's late
/// answer still counts; a controller would choose a fraction of its period); with no daemon answering, the
/// wait returns `None` once the timer fires (not before its time, and within 0.5 s of it:
/// a wait that ignored the timer would block on the event for ever).
#[test]
fn the_answer_wait_on_a_cycle_timer_gets_each_answer_and_ends_when_the_timer_fires() {
    use servoloop::sys::clock::CycleTimer;
    let (_g, daemon, mut c) = started("cycletimer", &["--mode", "triggered"]);
    let mut wait = c.ports.answer_wait(Duration::from_micros(20)).unwrap();
    let notifier = c.ports.joint_state_notifier().unwrap();
    let mut timer = CycleTimer::new().unwrap();
    let period = 1_000_000u64;
    let mut ticker = Ticker::new(period, monotonic_ns());
    let mut named = 0;
    for _ in 0..300 {
        ticker.wait();
        timer.arm_at(monotonic_ns() + 100_000_000);
        c.publish_joint_state();
        notifier.notify().unwrap();
        if wait
            .wait_for_until(c.js_seq, &timer)
            .is_some_and(|r| r.joint_state_seq == c.js_seq)
        {
            named += 1;
        }
    }
    assert_eq!(named, 300, "every joint state answered by name");
    drop(daemon);
    std::thread::sleep(Duration::from_millis(50));

    // Nobody answers now: the wait ends with the timer.
    let at = monotonic_ns() + 200_000_000;
    timer.arm_at(at);
    c.publish_joint_state();
    notifier.notify().unwrap();
    let got = wait.wait_for_until(c.js_seq, &timer);
    let ended = monotonic_ns();
    assert!(got.is_none(), "no daemon, no answer: {got:?}");
    assert!(
        ended >= at,
        "returned {} us before the timer",
        (at - ended) / 1000
    );
    assert!(
        ended < at + 500_000_000,
        "returned {} ms after the timer",
        (ended - at) / 1_000_000
    );
}

/// The daemon's answer counters (contract v8) with the shipped default mode (clocked,
/// phase-locked): a controller that skips seqs (its samples 2..=5 overwritten before any
/// tick, as seen from the daemon) shows them as never answered, and the samples around
/// them as answered.
#[test]
fn samples_the_daemon_never_saw_are_counted_as_skipped() {
    let (_g, _daemon, mut c) = started("answers", &[]);
    let s0 = newest_status(&c, T);
    let notifier = c.ports.joint_state_notifier().unwrap();
    let mut wait = c.ports.answer_wait(Duration::ZERO).unwrap();
    let mut send = |c: &mut Client| {
        c.publish_joint_state();
        notifier.notify().unwrap();
        let want = c.js_seq;
        let start = Instant::now();
        while start.elapsed() < T {
            if wait
                .wait_for(want, Duration::from_millis(100))
                .is_some_and(|r| r.joint_state_seq == want)
            {
                return;
            }
        }
        panic!("no answer to sample {want}");
    };
    send(&mut c);
    c.js_seq += 4; // samples 2..=5 never published: to the daemon, gaps
    send(&mut c);
    send(&mut c);
    let s = newest_status(&c, T);
    assert_eq!(s.phase_lock, 1, "the shipped default is the phase lock");
    assert_eq!(s.samples_answered - s0.samples_answered, 3);
    assert_eq!(s.samples_skipped - s0.samples_skipped, 4);
}
