//! Latency histograms of the loop's stages, pre-allocated so recording never allocates.
//!
//! Values are nanoseconds, 3 significant digits, 1 ns .. 60 s; anything longer is
//! recorded as 60 s (saturating) rather than lost.

use crate::contract::{LATENCY_COUNT, LatencySummary};
use hdrhistogram::Histogram;

/// Highest trackable value: a minute. A stall longer than that is recorded as a minute.
pub const MAX_TRACKABLE_NS: u64 = 60_000_000_000;

pub use crate::contract::LATENCY_NAMES;

pub fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3).expect("static bounds are valid");
    h.auto(false); // a resize would allocate on the hot path
    h
}

/// One histogram per stage, indexed by `LATENCY_*`.
pub struct LatencySet {
    pub hist: [Histogram<u64>; LATENCY_COUNT],
}

impl Default for LatencySet {
    fn default() -> Self {
        Self {
            hist: std::array::from_fn(|_| new_histogram()),
        }
    }
}

impl LatencySet {
    /// Records one value (ns). Allocation-free: the histograms never resize.
    #[inline]
    pub fn record(&mut self, which: usize, ns: u64) {
        if let Some(h) = self.hist.get_mut(which) {
            h.saturating_record(ns.max(1));
        }
    }

    /// p50/p99/p99.9/max of one histogram. O(buckets): the telemetry thread computes
    /// these, never the loop.
    pub fn summary(&self, which: usize) -> LatencySummary {
        self.hist.get(which).map(summarize).unwrap_or_default()
    }

    pub fn summaries(&self) -> [LatencySummary; LATENCY_COUNT] {
        std::array::from_fn(|i| self.summary(i))
    }

    /// Adds every histogram of `other` into this one (same bounds: never allocates).
    pub fn add(&mut self, other: &LatencySet) {
        for (a, b) in self.hist.iter_mut().zip(other.hist.iter()) {
            let _ = a.add(b);
        }
    }

    pub fn reset(&mut self) {
        for h in self.hist.iter_mut() {
            h.reset();
        }
    }

    pub fn is_empty(&self) -> bool {
        self.hist.iter().all(|h| h.is_empty())
    }
}

pub fn summarize(h: &Histogram<u64>) -> LatencySummary {
    if h.is_empty() {
        return LatencySummary::default();
    }
    LatencySummary {
        count: h.len(),
        p50_ns: h.value_at_quantile(0.50),
        p99_ns: h.value_at_quantile(0.99),
        p999_ns: h.value_at_quantile(0.999),
        max_ns: h.max(),
    }
}
