//! How the loop waits for its next tick: one strategy per [`LoopMode`], and the phase
//! lock of the clocked mode.
//!
//! Predictive mode and the phase lock share [`Anticipation`]: the arrival predictor
//! (`daemon::predict`) and the measured lateness of the loop's own sleeps; predictive
//! mode adds a bounded spin (the phase lock never spins: see [`PhaseLock`]).
//!
//! A predictive wait waits on the joint-state event and a cycle timer at once until the
//! guard before the next expected arrival, less the sleep's usual lateness (so a sample
//! that comes early, or one the plan did not expect, ends the wait when it comes: no wait
//! of this mode is one a sample cannot end); busy-polls the joint-state buffer until the
//! sample arrives or the window after the expected time ends (at most `max_spin` of
//! polling per tick; the step is replayed and the command subscribers looked at once
//! meanwhile, to warm the caches); then waits on the event again, so a late sample still
//! wakes it at once. After [`SILENT_WINDOWS`] empty windows in a row the controller counts
//! as silent: the loop stops predicting and only blocks on the event (no CPU), with the
//! watchdog deadline, so staleness is still published on time.
//!
//! The rule that sizes the spin: it starts `guard + lead` before the expected arrival and
//! ends `window` after it, where `guard` and `window` are the recent early and late
//! errors of the arrivals ([`crate::daemon::predict::COVERAGE`] quantiles, plus the
//! spread of the transport's delay), and `lead` the [`OVERSHOOT_COVERAGE`] quantile of the
//! recent lateness of the loop's own timer wake-ups, capped so that `guard`, `window` and
//! the lateness from its [`OVERSHOOT_FLOOR`] quantile up fit in `max_spin`. Slower or more
//! irregular wake-ups widen it, up to the budget.
//!
//! When the prediction does not pay (the spin catches under half of the samples as they
//! arrive: wake-ups too slow or too irregular), the mode waits on the event alone, exactly
//! as triggered mode (`ServoStatus.wake_state` 1, `wake_fallbacks`, a log line), and tries
//! predicting again later: the rule is [`super::verdict`]'s.

use super::predict::{ArrivalPredictor, RecentQuantiles, Seen};
use super::tick::Ports;
use super::verdict::PredictionVerdict;
use crate::config::LoopMode;
use crate::contract::{COALESCE_PERIOD_FRACTION, LATENCY_PREDICTION_ERROR, LATENCY_SPIN, LATENCY_WAKE};
use crate::histograms::latency::LatencySet;
use crate::ipc::Ipc;
use crate::sys::clock::{CycleTimer, Ticker, monotonic_ns};
use iceoryx2::port::listener::Listener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Empty spin windows in a row after which the controller counts as silent.
pub const SILENT_WINDOWS: u32 = 3;
/// Added to the guard and the window (ns): the spin's own resolution and the first poll.
pub const SPIN_MARGIN_NS: u64 = 2_000;
/// How much of the sleeps' lateness the plan allows for. The loop wakes `lead` before the
/// guard, where `lead` is this quantile of the recent lateness, but at most the spin
/// budget (less the guard) above the [`OVERSHOOT_FLOOR`] quantile: the budget then covers
/// the wake-ups from the earliest usual one to this quantile. A wake-up later than that
/// finds the sample there (answered at once, just not the moment it came); one earlier
/// than that spends the budget before the sample comes (answered on its event).
pub const OVERSHOOT_COVERAGE: f64 = 0.9;
/// The quantile of the sleeps' lateness taken as the earliest usual wake-up.
pub const OVERSHOOT_FLOOR: f64 = 0.05;
/// Indices of the lateness quantiles in [`Anticipation`].
const LATE_FLOOR: usize = 0;
const LATE_HIGH: usize = 1;
/// The phase lock moves the tick grid by at most this fraction of a period per tick.
pub const MAX_SLEW: f64 = 0.125;
/// The phase lock's deadline comes a period divided by this (a fifth) after the arrival
/// window: a tick whose sample never came is that much later, one whose sample came is
/// not affected (its event ends the wait).
pub const DEADLINE_AFTER_WINDOW: u64 = 5;

/// What the loop does before the next arrival.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    /// The predicted arrival (ns).
    pub expected_ns: u64,
    /// Sleep until here (ns): the guard and the sleep's usual lateness before `expected`.
    pub sleep_until_ns: u64,
    /// Spin at most until here (ns): the window after `expected`.
    pub window_end_ns: u64,
}

/// The predictor and the measured lateness of the loop's sleeps, shared by predictive mode
/// and the phase lock, and the spin predictive mode adds.
pub struct Anticipation {
    pub predictor: ArrivalPredictor,
    /// Predictive mode spins (and records its spin time per tick); the phase lock does not.
    spins: bool,
    /// How late the loop's sleeps end (ns): the [`OVERSHOOT_FLOOR`] and
    /// [`OVERSHOOT_COVERAGE`] quantiles (`LATE_FLOOR`, `LATE_HIGH`).
    overshoot: RecentQuantiles<2>,
    max_spin_ns: u64,
    /// Consecutive windows that ended with no sample.
    empty_windows: u32,
    /// When the last sample arrived (ns), and how that was seen: for `observe` after the tick.
    pending: Option<(u64, Seen)>,
    /// The seq of the newest sample: the next one is planned from its predicted arrival,
    /// not from when it was seen (a late sighting must not skip the next sample).
    last_seq: u64,
    /// The end of the newest window that ended empty (ns).
    last_window_end_ns: u64,
    /// Polling time in this wait (ns).
    spin_ns: u64,
    /// Whether the prediction pays (predictive mode only).
    verdict: PredictionVerdict,
}

impl Anticipation {
    pub fn new(max_spin_ns: u64, spins: bool) -> Self {
        Self {
            predictor: ArrivalPredictor::new(),
            spins,
            overshoot: RecentQuantiles::new([OVERSHOOT_FLOOR, OVERSHOOT_COVERAGE]),
            max_spin_ns: max_spin_ns.max(1),
            empty_windows: 0,
            pending: None,
            last_seq: 0,
            last_window_end_ns: 0,
            spin_ns: 0,
            verdict: PredictionVerdict::default(),
        }
    }

    /// Whether predicting pays, and the fallbacks so far.
    pub fn verdict(&self) -> PredictionVerdict {
        self.verdict
    }

    /// True while the controller counts as silent (the loop only blocks).
    pub fn silent(&self) -> bool {
        self.empty_windows >= SILENT_WINDOWS
    }

    /// The plan for the next arrival after `now` that is still ahead of its window: none
    /// while learning, while the controller is silent, or while the verdict says the
    /// prediction does not pay.
    pub fn plan(&self, now: u64) -> Option<Plan> {
        if self.silent() || self.verdict.as_triggered {
            return None;
        }
        let period = self.predictor.period_ns()? as u64;
        let guard = (self.predictor.early_ns() + SPIN_MARGIN_NS).min(self.max_spin_ns);
        let window = self.predictor.late_ns() + SPIN_MARGIN_NS;
        // The arrival of the sample after the newest one, or the first later one whose
        // window has not ended yet.
        let next = self.predictor.predicted(self.last_seq + 1)? as u64;
        let after = next
            .saturating_sub(period / 2)
            .max(self.last_window_end_ns)
            .max(now.saturating_sub(window));
        let (_, expected) = self.predictor.next_after(after)?;
        Some(Plan {
            expected_ns: expected,
            sleep_until_ns: expected.saturating_sub(guard + self.lead(guard)),
            window_end_ns: expected + window,
        })
    }

    /// How long before the guard the loop asks to wake (ns): see [`OVERSHOOT_COVERAGE`].
    fn lead(&self, guard: u64) -> u64 {
        let cap = self.overshoot.value(LATE_FLOOR) + self.max_spin_ns.saturating_sub(guard);
        self.overshoot.value(LATE_HIGH).min(cap)
    }

    /// Records how late a sleep for `target` ended (woke at `woke`).
    fn slept(&mut self, target: u64, woke: u64, latency: &mut LatencySet) {
        let late = woke.saturating_sub(target);
        self.overshoot.push(late);
        latency.record(LATENCY_WAKE, late);
    }

    /// Busy-polls the joint-state buffer until a sample is there (`Ok`: its arrival time
    /// and how it was seen) or `until`, at most `max_spin` after the start (`Err`: when the
    /// spin ended). `warm` runs once after the first poll: the step's code and data back
    /// in cache before the sample.
    fn spin(
        &mut self,
        ports: &Ports,
        until: u64,
        stop: &AtomicBool,
        warm: &mut dyn FnMut(),
    ) -> Result<(u64, Seen), u64> {
        let start = monotonic_ns();
        let until = until.min(start + self.max_spin_ns);
        if ready(ports) {
            return Ok((start, Seen::Early));
        }
        warm();
        loop {
            let t = monotonic_ns();
            if ready(ports) {
                self.spin_ns += t - start;
                return Ok((t, Seen::Exact));
            }
            if t >= until || stop.load(Ordering::Relaxed) {
                self.spin_ns += t - start;
                return Err(t);
            }
            std::hint::spin_loop();
        }
    }

    /// The spin for `plan` ended with no sample. Its window is over even if the budget
    /// cut the spin short.
    fn window_ended(&mut self, plan: &Plan) {
        self.empty_windows += 1;
        self.last_window_end_ns = plan.window_end_ns;
    }

    fn arrived(&mut self, t: u64, seen: Seen) {
        self.pending = Some((t, seen));
    }

    /// After the tick: the sample it received (seq and stamp, if one arrived), the
    /// prediction error and the spin time recorded.
    pub fn observe(&mut self, sample: Option<(u64, u64)>, latency: &mut LatencySet) {
        if self.spins {
            latency.record(LATENCY_SPIN, self.spin_ns);
        }
        self.spin_ns = 0;
        let Some((t, seen)) = self.pending.take() else {
            return;
        };
        let Some((seq, stamp)) = sample else {
            return;
        };
        self.empty_windows = 0;
        if self.spins && seq != self.last_seq {
            self.verdict.seen(seen);
        }
        self.last_seq = seq;
        if let Some(e) = self.predictor.observe(seq, stamp, t, seen) {
            latency.record(LATENCY_PREDICTION_ERROR, e.unsigned_abs());
        }
    }
}

fn ready(ports: &Ports) -> bool {
    ports.joint_state.has_samples().unwrap_or(false)
}

/// Blocks on the joint-state event for at most `ns`, then consumes what else arrived (the
/// tick answers the newest sample anyway).
fn block(listener: &Listener<Ipc>, ns: u64) {
    crate::ipc::wait_event(listener, ns.max(1));
}

/// How the last wait of a predictive tick ended, to tell how an arrival was seen.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Last {
    Start,
    Slept,
    WindowEnded,
    Blocked,
}

/// The predictive wait (see the module's text).
pub(super) struct Predictive {
    pub a: Anticipation,
    listener: Listener<Ipc>,
    /// Ends the wait before the spin, beside the event (see `CycleTimer`).
    timer: CycleTimer,
    watchdog_ns: u64,
    last_tick_ns: u64,
}

impl Predictive {
    fn wait(
        &mut self,
        ports: &Ports,
        latency: &mut LatencySet,
        stop: &AtomicBool,
        warm: &mut dyn FnMut(),
    ) -> Option<u64> {
        // The events of samples the previous tick answered (no wait: off the latency path).
        let _ = self.listener.try_wait(|_| {});
        let watchdog_at = self.last_tick_ns + self.watchdog_ns;
        let mut last = Last::Start;
        let woke = loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let now = monotonic_ns();
            if ready(ports) {
                let seen = match last {
                    Last::Start | Last::Slept if self.a.plan(now).is_some() => Seen::Early,
                    Last::WindowEnded => Seen::Late,
                    _ => Seen::Unpredicted,
                };
                self.a.arrived(now, seen);
                break now;
            }
            if now >= watchdog_at {
                break now; // staleness on time
            }
            let Some(plan) = self.a.plan(now) else {
                // Learning, or the controller is silent: block (no CPU) until the watchdog.
                block(&self.listener, watchdog_at - now);
                last = if last == Last::Start { Last::Blocked } else { last };
                continue;
            };
            if now < plan.sleep_until_ns {
                // On the event and the clock at once: a sample that comes before the plan
                // (early, late from the window before, or one the plan skipped) ends the
                // wait when it comes.
                let target = plan.sleep_until_ns.min(watchdog_at);
                if self.timer.at_ns() != target {
                    self.timer.arm_at(target);
                }
                crate::ipc::wait_event_or_timer(&self.listener, &self.timer);
                let t = monotonic_ns();
                if t >= target {
                    // The timer's wake-up: its lateness sizes the next plans.
                    self.a.slept(target, t, latency);
                    if last != Last::WindowEnded {
                        last = Last::Slept;
                    }
                }
                continue;
            }
            match self
                .a
                .spin(ports, plan.window_end_ns.min(watchdog_at), stop, warm)
            {
                Ok((t, seen)) => {
                    self.a.arrived(t, seen);
                    break t;
                }
                Err(_) => {
                    self.a.window_ended(&plan);
                    last = Last::WindowEnded;
                }
            }
        };
        self.last_tick_ns = woke;
        Some(woke)
    }
}

/// The clocked mode's ticker with its phase locked to the predicted arrivals: each
/// period's deadline is slewed (at most [`MAX_SLEW`] of a period per tick) so it falls
/// after the next expected sample: the predicted arrival, plus the window (the late
/// quantile), plus [`DEADLINE_AFTER_WINDOW`]'s share of a period. The loop waits for that
/// deadline on the joint-state event and a cycle timer at once: a sample of this period
/// (one that came after the previous deadline, or after the previous tick once
/// [`COALESCE_PERIOD_FRACTION`] of a period has passed since it) ends the wait when it
/// comes, as in triggered mode; otherwise the deadline does, and the tick answers the
/// previous sample, as the plain clocked mode would. A tick per period on average, never
/// two closer than that fraction, and the same rate when the controller is silent (a plain
/// ticker). No spinning: it costs no CPU beyond
/// the ticks (a spin after an early timer wake-up was tried before the event: a wake-up
/// before the sample then found the previous one there half the time and answered it,
/// which locked the loop a period behind).
pub(super) struct PhaseLock {
    pub a: Anticipation,
    ticker: Ticker,
    listener: Listener<Ipc>,
    /// Armed at each period's deadline: the wait on the event ends there without a
    /// timeout of its own (see `CycleTimer`).
    timer: CycleTimer,
    /// When the previous tick ran (ns): a sample may end the wait from
    /// [`crate::contract::COALESCE_PERIOD_FRACTION`] of a period after it.
    last_tick_ns: u64,
}

impl PhaseLock {
    fn wait(
        &mut self,
        ports: &Ports,
        latency: &mut LatencySet,
        missed_periods: &mut u64,
        stop: &AtomicBool,
    ) -> Option<u64> {
        let period = self.ticker.period_ns();
        let deadline = self.ticker.next_deadline_ns();
        if let Some(plan) = self.a.plan(deadline.saturating_sub(period / 2)) {
            // The event ends the wait when the sample comes; the deadline only has to be
            // after the latest usual arrival, and far enough after it that the next wait
            // re-arms the timer before it fires: a timer that expires during the tick costs
            // it an interrupt (on a VM, an exit).
            let target = plan.window_end_ns + period / DEADLINE_AFTER_WINDOW;
            let offset = wrap(target as i64 - deadline as i64, period as i64);
            let max = (MAX_SLEW * period as f64) as i64;
            self.ticker.shift(offset.clamp(-max, max));
        }
        let deadline = self.ticker.next_deadline_ns();
        // Samples that came after this belong to this period; so does one that came
        // before it but after the previous tick, once the least spacing of two ticks has
        // passed (two samples in one period of the slewed grid: each gets its tick, as
        // the output stage's own spacing allows, instead of the first one overwritten).
        let opens = deadline.saturating_sub(period);
        let spaced = self.last_tick_ns + (COALESCE_PERIOD_FRACTION * period as f64) as u64;
        if self.timer.at_ns() != deadline {
            self.timer.arm_at(deadline);
        }
        let early = loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let now = monotonic_ns();
            if now >= deadline {
                break false;
            }
            if ready(ports) {
                if now > opens || now >= spaced {
                    break true;
                }
                // Too soon after the previous tick: wake when it no longer is.
                if self.timer.at_ns() != spaced {
                    self.timer.arm_at(spaced.min(deadline));
                }
            }
            crate::ipc::wait_event_or_timer(&self.listener, &self.timer);
        };
        let tick = if early {
            self.ticker.end_early()
        } else {
            // The deadline has passed: settles at once (no sleep), counting missed periods.
            let tick = self.ticker.wait();
            self.a.slept(tick.scheduled_ns, tick.wake_ns, latency);
            tick
        };
        *missed_periods += tick.missed;
        self.last_tick_ns = tick.wake_ns;
        let seen = if early {
            // Woken by its event: its arrival to within one wake-up.
            Seen::Exact
        } else if self.a.plan(tick.wake_ns).is_some() {
            Seen::Early
        } else {
            Seen::Unpredicted
        };
        self.a.arrived(tick.wake_ns, seen);
        Some(tick.wake_ns)
    }
}

/// `x` modulo `m`, in `(-m/2, m/2]`.
fn wrap(x: i64, m: i64) -> i64 {
    let r = x.rem_euclid(m);
    if r > m / 2 { r - m } else { r }
}

/// The wake-up strategy, built once before the first tick.
// One value per daemon, built once and never moved: boxing the listener would buy nothing.
#[allow(clippy::large_enum_variant)]
pub(super) enum Wake {
    /// Absolute deadlines at the configured rate.
    Clocked(Ticker),
    /// Clocked, its phase following the controller's.
    PhaseLocked(PhaseLock),
    /// The joint-state event, or the watchdog deadline so staleness is still published
    /// when samples stop.
    Triggered {
        listener: Listener<Ipc>,
        watchdog: Duration,
    },
    /// Busy-poll the joint-state buffer (one core, lowest latency), with the same watchdog.
    Polling { watchdog_ns: u64 },
    /// Sleep, spin briefly around the predicted arrival, then block on the event.
    Predictive(Predictive),
}

/// What [`Wake::new`] needs beside the mode.
pub(super) struct WakeSettings {
    pub mode: LoopMode,
    pub phase_lock: bool,
    pub period_ns: u64,
    pub start_ns: u64,
    pub state_timeout_ns: u64,
    pub max_spin_ns: u64,
}

impl Wake {
    /// `listener` is needed (and only used) in triggered and predictive mode and by the
    /// phase lock, `timer` by predictive mode and the phase lock (`daemon::open_ports`
    /// makes what the mode needs; without them a phase lock would be a plain ticker).
    pub(super) fn new(s: &WakeSettings, listener: Option<Listener<Ipc>>, timer: Option<CycleTimer>) -> Self {
        // Never wait less than 1 ms for a sample: a tiny state timeout must not make the
        // event wait spin.
        let watchdog_ns = s.state_timeout_ns.max(1_000_000);
        match (s.mode, listener, timer) {
            (LoopMode::Triggered, Some(listener), _) => Self::Triggered {
                listener,
                watchdog: Duration::from_nanos(watchdog_ns),
            },
            (LoopMode::Predictive, Some(listener), Some(timer)) => Self::Predictive(Predictive {
                a: Anticipation::new(s.max_spin_ns, true),
                listener,
                timer,
                watchdog_ns,
                last_tick_ns: s.start_ns,
            }),
            (LoopMode::Polling, _, _) => Self::Polling { watchdog_ns },
            (LoopMode::Clocked, Some(listener), Some(timer)) if s.phase_lock => {
                Self::PhaseLocked(PhaseLock {
                    a: Anticipation::new(s.max_spin_ns, false),
                    ticker: Ticker::new(s.period_ns, s.start_ns),
                    listener,
                    timer,
                    last_tick_ns: s.start_ns,
                })
            }
            _ => Self::Clocked(Ticker::new(s.period_ns, s.start_ns)),
        }
    }

    /// The predictor, in the modes that have one.
    pub(super) fn anticipation(&self) -> Option<&Anticipation> {
        match self {
            Self::Predictive(p) => Some(&p.a),
            Self::PhaseLocked(p) => Some(&p.a),
            _ => None,
        }
    }

    /// After the tick: the joint state it received (seq, stamp), if any.
    pub(super) fn observe(&mut self, sample: Option<(u64, u64)>, latency: &mut LatencySet) {
        match self {
            Self::Predictive(p) => p.a.observe(sample, latency),
            Self::PhaseLocked(p) => p.a.observe(sample, latency),
            _ => {}
        }
    }

    /// Waits for the next tick and returns its wake-up time (ns), or `None` when
    /// `shutdown` was set meanwhile. Records the wake latency and counts missed periods
    /// (clocked mode: the other modes have no schedule to miss). `warm` runs once per
    /// spin, before the sample is expected.
    pub(super) fn wait(
        &mut self,
        ports: &Ports,
        latency: &mut LatencySet,
        missed_periods: &mut u64,
        shutdown: &AtomicBool,
        warm: &mut dyn FnMut(),
    ) -> Option<u64> {
        let stop = || shutdown.load(Ordering::Relaxed);
        match self {
            Self::Clocked(ticker) => {
                let tick = ticker.wait();
                if stop() {
                    return None;
                }
                latency.record(LATENCY_WAKE, tick.wake_ns.saturating_sub(tick.scheduled_ns));
                *missed_periods += tick.missed;
                Some(tick.wake_ns)
            }
            Self::PhaseLocked(p) => p.wait(ports, latency, missed_periods, shutdown),
            Self::Predictive(p) => p.wait(ports, latency, shutdown, warm),
            Self::Triggered { listener, watchdog } => {
                // Consumes what else arrived too, so the next wait blocks (the tick answers
                // the newest sample anyway).
                crate::ipc::wait_event(listener, watchdog.as_nanos() as u64);
                (!stop()).then(monotonic_ns)
            }
            Self::Polling { watchdog_ns } => {
                let deadline = monotonic_ns() + *watchdog_ns;
                while !stop() && !ready(ports) && monotonic_ns() < deadline {
                    std::hint::spin_loop();
                }
                (!stop()).then(monotonic_ns)
            }
        }
    }
}
