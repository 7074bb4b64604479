//! How the loop hands its latency histograms and counters to the telemetry thread without
//! waiting, locking or copying, and gets the percentiles back.
//!
//! Two pre-allocated [`Interval`]s. The loop records into one (the *active* one); to hand
//! it over it needs the other to be free: then it publishes the active index to the
//! telemetry thread and switches to the other. The telemetry thread folds the handed
//! interval into its cumulative histograms, resets it, and marks it free again. Each
//! `Interval` is touched by one thread at a time, ownership passing through the two
//! atomics with release/acquire ordering. If the telemetry thread is late, the loop keeps
//! recording into its active interval (it just gets longer): nothing is lost, nothing waits.
//!
//! The percentiles come back as plain atomics ([`Summaries`]): the telemetry thread writes
//! them under a sequence counter, the loop reads them when it publishes a status, retrying
//! once at most if a write was under way (then it keeps the previous values).

use crate::contract::{Channel, LATENCY_COUNT, LatencySummary, RejectReason};
use crate::histograms::latency::LatencySet;
use crate::servo::step::StepCounters;
use crate::solver::fast::FastStats;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};

/// Counters of the loop's own I/O, beside the step's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IoCounters {
    /// A rates or status sample could not be loaned or sent.
    pub send_failures: u64,
    /// The `joint_rates` notification failed.
    pub notify_failures: u64,
    /// A receive on an input channel failed.
    pub receive_failures: u64,
    /// Control of a command kind passed to another publisher.
    pub source_takeovers: u64,
}

/// What the loop knew at the end of an interval: every counter the telemetry thread logs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Snapshot {
    /// The interval's end (CLOCK_MONOTONIC ns); the telemetry thread knows where each of
    /// its interval-log entries starts.
    pub end_ns: u64,
    pub counters: StepCounters,
    pub io: IoCounters,
    pub missed_periods: u64,
    pub solver_tiers: FastStats,
    pub last_reject: Option<(Channel, RejectReason)>,
    /// Predictive mode's fallbacks to the event wait so far (logged when it grows).
    pub wake_fallbacks: u64,
    /// The daemon is stopping: this is the last interval.
    pub last: bool,
}

/// One interval's histograms and the counters at its end.
pub struct Interval {
    pub latency: LatencySet,
    pub snapshot: Snapshot,
}

const NONE: u8 = u8::MAX;

/// The two intervals and the hand-over state.
pub struct Handover {
    intervals: [UnsafeCell<Interval>; 2],
    /// Index of the interval handed to the telemetry thread, or `NONE`.
    handed: AtomicU8,
    /// The interval that is not active is reset and free for the loop.
    spare_free: AtomicBool,
}

// SAFETY: each `Interval` is accessed by one thread at a time. The loop owns the active
// one (its index is known only to the loop side); the other is owned by the telemetry
// thread from the moment the loop stores its index in `handed` (Release; the telemetry
// side takes it with Acquire) until the telemetry thread stores `spare_free = true`
// (Release; the loop reads it with Acquire before touching that interval again).
unsafe impl Sync for Handover {}

impl Handover {
    pub fn new() -> Self {
        let interval = || {
            UnsafeCell::new(Interval {
                latency: LatencySet::default(),
                snapshot: Snapshot::default(),
            })
        };
        Self {
            intervals: [interval(), interval()],
            handed: AtomicU8::new(NONE),
            spare_free: AtomicBool::new(true),
        }
    }
}

impl Default for Handover {
    fn default() -> Self {
        Self::new()
    }
}

/// The loop's side: the active interval and the hand-over.
pub struct LoopSide {
    shared: std::sync::Arc<Handover>,
    active: usize,
}

impl LoopSide {
    pub fn new(shared: std::sync::Arc<Handover>) -> Self {
        Self { shared, active: 0 }
    }

    /// The interval the loop records into.
    #[inline]
    pub fn active(&mut self) -> &mut Interval {
        // SAFETY: the active interval belongs to the loop (see `Handover`'s Sync impl), and
        // `&mut self` makes this the only reference on the loop side.
        unsafe { &mut *self.shared.intervals[self.active].get() }
    }

    /// Hands the active interval over if the other one is free; returns whether it did.
    /// Never blocks, never allocates.
    pub fn try_hand_over(&mut self, snapshot: Snapshot) -> bool {
        if !self.shared.spare_free.load(Ordering::Acquire) {
            return false;
        }
        self.shared.spare_free.store(false, Ordering::Relaxed);
        self.active().snapshot = snapshot;
        self.shared.handed.store(self.active as u8, Ordering::Release);
        self.active = 1 - self.active;
        true
    }

    /// At exit: hands the last interval over, waiting (by sleeping, off the hot path) for
    /// the telemetry thread to free the other one first, at most `timeout`. False when the
    /// thread never took it: it is stuck or gone, and the shutdown goes on without it.
    pub fn hand_over_last(&mut self, mut snapshot: Snapshot, timeout: std::time::Duration) -> bool {
        snapshot.last = true;
        let deadline = std::time::Instant::now() + timeout;
        while !self.try_hand_over(snapshot) {
            if std::time::Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        true
    }
}

/// The telemetry thread's side.
pub struct TelemetrySide {
    shared: std::sync::Arc<Handover>,
}

impl TelemetrySide {
    pub fn new(shared: std::sync::Arc<Handover>) -> Self {
        Self { shared }
    }

    /// Runs `f` on the handed interval, if there is one, then resets it and frees it for
    /// the loop. Returns the interval's snapshot and what `f` returned.
    pub fn take<R>(&mut self, f: impl FnOnce(&LatencySet, &Snapshot) -> R) -> Option<(Snapshot, R)> {
        let idx = self.shared.handed.swap(NONE, Ordering::Acquire);
        if idx == NONE {
            return None;
        }
        // SAFETY: the loop handed this interval over (`handed`, Acquire above) and will not
        // touch it until `spare_free` is set below.
        let interval = unsafe { &mut *self.shared.intervals[idx as usize].get() };
        let r = f(&interval.latency, &interval.snapshot);
        let snapshot = interval.snapshot;
        interval.latency.reset();
        self.shared.spare_free.store(true, Ordering::Release);
        Some((snapshot, r))
    }
}

/// The latency summaries for the status message, written by the telemetry thread.
pub struct Summaries {
    /// Even: stable; odd: a write is under way.
    seq: AtomicU64,
    /// count, p50, p99, p99.9, max per histogram.
    values: [[AtomicU64; 5]; LATENCY_COUNT],
    /// Failed attempts to write the histogram files (the status's
    /// `histogram_write_failures`): the one figure of the telemetry thread's own health.
    write_failures: AtomicU64,
}

impl Default for Summaries {
    fn default() -> Self {
        Self {
            seq: AtomicU64::new(0),
            values: std::array::from_fn(|_| std::array::from_fn(|_| AtomicU64::new(0))),
            write_failures: AtomicU64::new(0),
        }
    }
}

impl Summaries {
    /// Telemetry side: one more failed histogram write; the new total.
    pub fn count_write_failure(&self) -> u64 {
        self.write_failures.fetch_add(1, Ordering::Relaxed) + 1
    }

    /// Loop side: failed histogram writes so far.
    pub fn write_failures(&self) -> u64 {
        self.write_failures.load(Ordering::Relaxed)
    }

    /// Telemetry side (one writer).
    pub fn store(&self, s: &[LatencySummary; LATENCY_COUNT]) {
        let seq = self.seq.load(Ordering::Relaxed);
        self.seq.store(seq + 1, Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        for (v, l) in self.values.iter().zip(s.iter()) {
            for (a, x) in v.iter().zip([l.count, l.p50_ns, l.p99_ns, l.p999_ns, l.max_ns]) {
                a.store(x, Ordering::Relaxed);
            }
        }
        self.seq.store(seq + 2, Ordering::Release);
    }

    /// Loop side: a consistent copy into `out`, or `out` unchanged when a write kept
    /// overlapping (two tries). Wait-free.
    pub fn load_into(&self, out: &mut [LatencySummary; LATENCY_COUNT]) -> bool {
        for _ in 0..2 {
            let before = self.seq.load(Ordering::Acquire);
            if before % 2 == 1 {
                continue;
            }
            let mut copy = [LatencySummary::default(); LATENCY_COUNT];
            for (l, v) in copy.iter_mut().zip(self.values.iter()) {
                let [count, p50_ns, p99_ns, p999_ns, max_ns] =
                    std::array::from_fn(|k| v[k].load(Ordering::Relaxed));
                *l = LatencySummary {
                    count,
                    p50_ns,
                    p99_ns,
                    p999_ns,
                    max_ns,
                };
            }
            std::sync::atomic::fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == before {
                *out = copy;
                return true;
            }
        }
        false
    }
}
