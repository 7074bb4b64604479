//! How the loop waits for its next tick: one strategy per [`LoopMode`].

use super::tick::Ports;
use crate::config::LoopMode;
use crate::contract::LATENCY_WAKE;
use crate::daemon::latency::LatencySet;
use crate::ipc::Ipc;
use crate::sys::clock::{Ticker, monotonic_ns};
use iceoryx2::port::listener::Listener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The wake-up strategy, built once before the first tick.
// One value per daemon, built once and never moved: boxing the listener would buy nothing.
#[allow(clippy::large_enum_variant)]
pub(super) enum Wake {
    /// Absolute deadlines at the configured rate.
    Clocked(Ticker),
    /// The joint-state event, or the watchdog deadline so staleness is still published
    /// when samples stop.
    Triggered {
        listener: Listener<Ipc>,
        watchdog: Duration,
    },
    /// Busy-poll the joint-state buffer (one core, lowest latency), with the same watchdog.
    Polling { watchdog_ns: u64 },
}

impl Wake {
    /// `listener` is needed (and only used) in triggered mode.
    pub(super) fn new(
        mode: LoopMode,
        period_ns: u64,
        start_ns: u64,
        state_timeout_ns: u64,
        listener: Option<Listener<Ipc>>,
    ) -> Self {
        // Never wait less than 1 ms for a sample: a tiny state timeout must not make the
        // event wait spin.
        let watchdog_ns = state_timeout_ns.max(1_000_000);
        match (mode, listener) {
            (LoopMode::Triggered, Some(listener)) => Self::Triggered {
                listener,
                watchdog: Duration::from_nanos(watchdog_ns),
            },
            (LoopMode::Polling, _) => Self::Polling { watchdog_ns },
            _ => Self::Clocked(Ticker::new(period_ns, start_ns)),
        }
    }

    /// Waits for the next tick and returns its wake-up time (ns), or `None` when
    /// `shutdown` was set meanwhile. Records the wake latency and counts missed periods
    /// (clocked mode: the other modes have no schedule to miss).
    pub(super) fn wait(
        &mut self,
        ports: &Ports,
        latency: &mut LatencySet,
        missed_periods: &mut u64,
        shutdown: &AtomicBool,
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
            Self::Triggered { listener, watchdog } => {
                let _ = listener.timed_wait(|_| {}, *watchdog);
                // Consume what else arrived, so the next wait blocks (the tick answers the
                // newest sample anyway).
                let _ = listener.try_wait(|_| {});
                (!stop()).then(monotonic_ns)
            }
            Self::Polling { watchdog_ns } => {
                let deadline = monotonic_ns() + *watchdog_ns;
                while !stop()
                    && !ports.joint_state.has_samples().unwrap_or(false)
                    && monotonic_ns() < deadline
                {
                    std::hint::spin_loop();
                }
                (!stop()).then(monotonic_ns)
            }
        }
    }
}
