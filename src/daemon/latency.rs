//! Latency histograms of the loop's stages, pre-allocated so recording never allocates.
//!
//! Values are nanoseconds, 3 significant digits, 1 ns .. 60 s; anything longer is
//! recorded as 60 s (saturating) rather than lost.

use crate::contract::{LATENCY_COUNT, LatencySummary};
use hdrhistogram::Histogram;

/// Highest trackable value: a minute. A stall longer than that is recorded as a minute.
pub const MAX_TRACKABLE_NS: u64 = 60_000_000_000;

/// Human names of the histograms, in `LATENCY_*` index order.
pub const LATENCY_NAMES: [&str; LATENCY_COUNT] = ["wake", "compute", "tick", "input_age"];

pub fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3).expect("static bounds are valid");
    h.auto(false); // a resize would allocate on the hot path
    h
}

/// The loop's histograms, indexed by `LATENCY_*`: since start, and optionally per
/// interval (for the interval log; reset by whoever exports them).
pub struct LatencySet {
    pub hist: [Histogram<u64>; LATENCY_COUNT],
    pub interval: Option<[Histogram<u64>; LATENCY_COUNT]>,
}

impl Default for LatencySet {
    fn default() -> Self {
        Self {
            hist: std::array::from_fn(|_| new_histogram()),
            interval: None,
        }
    }
}

impl LatencySet {
    /// With per-interval histograms too (pre-allocated like the others).
    pub fn with_interval() -> Self {
        Self {
            interval: Some(std::array::from_fn(|_| new_histogram())),
            ..Self::default()
        }
    }

    /// Records one value (ns). Allocation-free: the histograms never resize.
    #[inline]
    pub fn record(&mut self, which: usize, ns: u64) {
        if let Some(h) = self.hist.get_mut(which) {
            h.saturating_record(ns.max(1));
        }
        if let Some(h) = self.interval.as_mut().and_then(|i| i.get_mut(which)) {
            h.saturating_record(ns.max(1));
        }
    }

    /// p50/p99/p99.9/max of one histogram. O(buckets): call it off the per-tick path or
    /// rarely (the daemon refreshes one histogram per status message).
    pub fn summary(&self, which: usize) -> LatencySummary {
        self.hist.get(which).map(summarize).unwrap_or_default()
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
