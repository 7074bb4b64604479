//! When will the next joint state arrive? Learned from the samples themselves, for the
//! predictive wake and the phase-locked clocked mode (`daemon::wake`). Pure: times are
//! arguments (ns, CLOCK_MONOTONIC), nothing here reads a clock, allocates or fails;
//! tested on synthetic arrival sequences (`tests/integration/predict.rs`).
//!
//! The schedule is learned from each sample's `seq` and `stamp_ns`, which every sample
//! carries exactly, however late the loop saw it; when it arrived relative to its stamp
//! (the controller's own delay plus the transport, a few microseconds) from the samples
//! the spin caught as they arrived. A loop that sees samples late (it woke late, or they
//! came while it slept) learns nothing wrong from them.
//!
//! - **Period**: the least-squares slope of stamp over `seq` across the last [`HISTORY`]
//!   samples since the last phase jump or rate change (the median below until they span
//!   [`MIN_INTERVALS`]): a sample the latest-value buffer overwrote (or the loop did not
//!   see) does not look like a slower controller, and the fit averages the stamps'
//!   jitter (1 us of jitter over 1024 samples: well under 1 ppm; the clocks' drift is
//!   tracked to that). A rate change is seen by the median of the last [`INTERVALS`]
//!   per-sample intervals (longer than [`MAX_PERIOD_NS`]: a pause, left out): when it
//!   moves more than [`RATE_CHANGE`] away from the period, the median becomes the period
//!   and the history restarts at the newest sample.
//! - **Phase**: a tracker on the stamp of sample `seq`: predicted
//!   `anchor + (seq - anchor_seq) * period`, corrected by [`ALPHA`] of the error. An
//!   error beyond half a period is not jitter but a phase jump (a restart, a skipped
//!   cycle, a controller back after a pause): the tracker re-anchors on that sample.
//! - **Arrival**: predicted stamp plus the median delay (arrival minus stamp) of the
//!   recent samples seen exactly ([`Seen::Exact`]).
//! - **Guard and window**: the [`COVERAGE`] quantile of the recent early and late errors
//!   of the stamps ([`RecentQuantiles`], the last [`ERRORS`] samples).

/// Intervals in the period's median.
pub const INTERVALS: usize = 15;
/// Arrivals in the error quantiles.
pub const ERRORS: usize = 64;
/// The quantile of the recent errors the guard (before) and the window (after) cover.
pub const COVERAGE: f64 = 0.95;
/// Relative change of the median interval that counts as a new controller rate.
pub const RATE_CHANGE: f64 = 0.2;
/// Phase gain of the tracker (per arrival).
pub const ALPHA: f64 = 0.125;
/// Samples the period's fit spans.
pub const HISTORY: usize = 1024;
/// Samples between two fits once the history is long.
pub const SLOPE_EVERY: usize = 32;
/// Intervals longer than this are a controller that stopped, not a period.
pub const MAX_PERIOD_NS: u64 = 1_000_000_000;
/// Intervals needed before the predictor predicts.
pub const MIN_INTERVALS: usize = 4;
/// Samples the history must span after a phase jump before its fit replaces the period:
/// the rate did not change (the median would have said so), so the period fitted over the
/// history before the jump stays better than a fit over a few jittered stamps after it
/// (five samples with 0.2 ms of jitter: 20% off).
pub const REFIT_AFTER_JUMP: usize = 64;

/// Indices of the delay's quantiles.
const DELAY_MEDIAN: usize = 0;
const DELAY_LO: usize = 1;
const DELAY_HI: usize = 2;

/// How the loop saw a sample arrive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    /// Found by the spin after at least one empty poll: its arrival time, to within a poll.
    Exact,
    /// Already there when the spin began (or the loop woke): it arrived earlier.
    Early,
    /// Seen after the spin window ended: it arrived later than the window.
    Late,
    /// Seen with no prediction in force (learning, or after silence).
    Unpredicted,
}

/// The recent values of one quantity and `N` quantiles of them, recomputed every
/// `ERRORS / 8` values (a sort of 64 numbers on the stack: no allocation, about a
/// microsecond, one tick in eight). One ring however many quantiles are read from it.
#[derive(Clone, Debug)]
pub struct RecentQuantiles<const N: usize> {
    ring: [u64; ERRORS],
    len: usize,
    next: usize,
    since_update: usize,
    quantiles: [f64; N],
    values: [u64; N],
}

impl<const N: usize> RecentQuantiles<N> {
    pub fn new(quantiles: [f64; N]) -> Self {
        Self {
            ring: [0; ERRORS],
            len: 0,
            next: 0,
            since_update: 0,
            quantiles: quantiles.map(|q| q.clamp(0.0, 1.0)),
            values: [0; N],
        }
    }

    pub fn push(&mut self, v: u64) {
        let filling = self.len < ERRORS;
        self.ring[self.next] = v;
        self.next = (self.next + 1) % ERRORS;
        self.len = (self.len + 1).min(ERRORS);
        self.since_update += 1;
        // Early on, every value counts; later, one update per eighth of the ring.
        if filling || self.since_update >= ERRORS / 8 {
            self.update();
        }
    }

    fn update(&mut self) {
        self.since_update = 0;
        let mut sorted = self.ring;
        let s = &mut sorted[..self.len];
        s.sort_unstable();
        for (value, q) in self.values.iter_mut().zip(self.quantiles) {
            let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
            *value = s[rank - 1];
        }
    }

    /// Quantile `i` (in the order given to `new`) of the values so far (0 before the first).
    pub fn value(&self, i: usize) -> u64 {
        self.values[i]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn clear(&mut self) {
        *self = Self::new(self.quantiles);
    }
}

/// What the predictor has learned, for the status and the tests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PredictorCounts {
    pub exact: u64,
    pub early: u64,
    pub late: u64,
    /// Phase jumps (re-anchored) and rate changes (re-learned).
    pub phase_jumps: u64,
    pub rate_changes: u64,
}

/// The arrival predictor.
#[derive(Clone, Debug)]
pub struct ArrivalPredictor {
    /// Per-sample intervals (ns), a ring for the median.
    intervals: [u64; INTERVALS],
    n_intervals: usize,
    next_interval: usize,
    /// The previous observation (seq, time), for the intervals.
    last_obs: Option<(u64, u64)>,
    /// The last `HISTORY` observations (seq, time), a ring: the period is their slope.
    history: [(u64, u64); HISTORY],
    n_history: usize,
    since_slope: usize,
    next_history: usize,
    /// The seq span the history needs before its fit replaces the period: `MIN_INTERVALS`
    /// while learning and after a rate change, `REFIT_AFTER_JUMP` after a phase jump.
    fit_span: usize,
    /// The period (ns, fractional: the drift is ppm); 0 while learning.
    period_ns: f64,
    /// Predicted arrival of sample `anchor_seq` (ns), after its correction.
    anchor_ns: f64,
    anchor_seq: u64,
    /// How early (`predicted - stamp`) and how late (`stamp - predicted`) samples came.
    early: RecentQuantiles<1>,
    late: RecentQuantiles<1>,
    /// Arrival minus stamp of the samples seen exactly: the median, and the spread
    /// around it (`DELAY_*`: the median, the 1 - COVERAGE and COVERAGE quantiles).
    delay: RecentQuantiles<3>,
    pub counts: PredictorCounts,
}

impl Default for ArrivalPredictor {
    fn default() -> Self {
        Self::new()
    }
}

impl ArrivalPredictor {
    pub fn new() -> Self {
        Self {
            intervals: [0; INTERVALS],
            n_intervals: 0,
            next_interval: 0,
            last_obs: None,
            history: [(0, 0); HISTORY],
            n_history: 0,
            since_slope: 0,
            next_history: 0,
            fit_span: MIN_INTERVALS,
            period_ns: 0.0,
            anchor_ns: 0.0,
            anchor_seq: 0,
            early: RecentQuantiles::new([COVERAGE]),
            late: RecentQuantiles::new([COVERAGE]),
            delay: RecentQuantiles::new([0.5, 1.0 - COVERAGE, COVERAGE]),
            counts: PredictorCounts::default(),
        }
    }

    /// Forgets everything learned (a publisher restarted: its seq went backwards).
    pub fn reset(&mut self) {
        let counts = self.counts;
        *self = Self::new();
        self.counts = counts;
    }

    /// The tracked period (ns), once learned.
    pub fn period_ns(&self) -> Option<f64> {
        (self.period_ns > 0.0).then_some(self.period_ns)
    }

    /// The predicted arrival of sample `seq` (ns): its predicted stamp plus the usual
    /// delay, once learned.
    pub fn predicted(&self, seq: u64) -> Option<f64> {
        let p = self.period_ns()?;
        Some(
            self.anchor_ns
                + (seq as f64 - self.anchor_seq as f64) * p
                + self.delay.value(DELAY_MEDIAN) as f64,
        )
    }

    /// The first predicted arrival strictly after `t_ns`, and its seq.
    pub fn next_after(&self, t_ns: u64) -> Option<(u64, u64)> {
        let p = self.period_ns()?;
        let first = self.anchor_ns + self.delay.value(DELAY_MEDIAN) as f64;
        let k = (((t_ns as f64 - first) / p).floor() + 1.0).max(1.0);
        Some((self.anchor_seq + k as u64, (first + k * p).max(0.0) as u64))
    }

    /// The usual delay from stamp to arrival (ns): the median over recent exact sightings.
    pub fn delay_ns(&self) -> u64 {
        self.delay.value(DELAY_MEDIAN)
    }

    /// How long before the predicted arrival the spin should begin (ns): the recent
    /// early stamp errors' [`COVERAGE`] quantile, plus how much sooner than usual after
    /// its stamp a sample may arrive (the median delay less its low quantile).
    pub fn early_ns(&self) -> u64 {
        self.early.value(0)
            + self
                .delay
                .value(DELAY_MEDIAN)
                .saturating_sub(self.delay.value(DELAY_LO))
    }

    /// How long after the predicted arrival the spin should go on (ns): the late stamp
    /// errors' quantile, plus how much later than usual after its stamp a sample may
    /// arrive.
    pub fn late_ns(&self) -> u64 {
        self.late.value(0)
            + self
                .delay
                .value(DELAY_HI)
                .saturating_sub(self.delay.value(DELAY_MEDIAN))
    }

    /// One sample: `seq`, stamped `stamp_ns`, seen at `seen_ns`, `seen` telling whether
    /// that is its arrival time. Returns the prediction error of its stamp (`stamp -
    /// predicted`, ns) when there was a prediction.
    pub fn observe(&mut self, seq: u64, stamp_ns: u64, seen_ns: u64, seen: Seen) -> Option<i64> {
        if let Some((last_seq, _)) = self.last_obs
            && seq <= last_seq
        {
            if seq < last_seq {
                self.reset(); // a new publisher: nothing learned applies
            } else {
                return None; // the same sample again
            }
        }
        match seen {
            Seen::Exact => {
                self.counts.exact += 1;
                self.delay.push(seen_ns.saturating_sub(stamp_ns));
            }
            Seen::Early => self.counts.early += 1,
            Seen::Late => self.counts.late += 1,
            Seen::Unpredicted => {}
        }
        self.push_interval(seq, stamp_ns);
        let Some(median) = self.median_interval() else {
            self.push_history(seq, stamp_ns);
            return None;
        };
        if self.period_ns == 0.0 || (median - self.period_ns).abs() > RATE_CHANGE * self.period_ns {
            if self.period_ns != 0.0 {
                self.counts.rate_changes += 1;
                self.early.clear();
                self.late.clear();
            }
            self.period_ns = median;
            self.fit_span = MIN_INTERVALS;
            self.restart(seq, stamp_ns);
            return None;
        }
        let predicted = self.anchor_ns + (seq as f64 - self.anchor_seq as f64) * self.period_ns;
        let e = stamp_ns as f64 - predicted;
        if e.abs() > 0.5 * self.period_ns {
            // A skipped cycle or a pause moves the stamps against the seqs: a slope across
            // it would be off by the jump, so the history starts again too.
            self.counts.phase_jumps += 1;
            self.fit_span = REFIT_AFTER_JUMP;
            self.restart(seq, stamp_ns);
            return None;
        }
        self.push_history(seq, stamp_ns);
        // The fit is O(HISTORY): every sample while the history is short, then every
        // SLOPE_EVERY samples (a microsecond or two, one tick in 32).
        self.since_slope += 1;
        if (self.n_history < 64 || self.since_slope >= SLOPE_EVERY)
            && let Some(slope) = self.slope()
        {
            self.since_slope = 0;
            self.period_ns = slope;
        }
        self.anchor_ns = predicted + ALPHA * e;
        self.anchor_seq = seq;
        if e < 0.0 {
            self.early.push((-e) as u64);
            self.late.push(0);
        } else {
            self.late.push(e as u64);
            self.early.push(0);
        }
        Some(e.round() as i64)
    }

    /// Anchors the phase on this sample and starts the period's history at it.
    fn restart(&mut self, seq: u64, stamp_ns: u64) {
        self.anchor(seq, stamp_ns);
        self.n_history = 0;
        self.push_history(seq, stamp_ns);
    }

    fn anchor(&mut self, seq: u64, t_ns: u64) {
        self.anchor_ns = t_ns as f64;
        self.anchor_seq = seq;
    }

    fn push_interval(&mut self, seq: u64, t_ns: u64) {
        if let Some((last_seq, last_t)) = self.last_obs
            && t_ns > last_t
        {
            let per = (t_ns - last_t) / (seq - last_seq).max(1);
            if per <= MAX_PERIOD_NS {
                self.intervals[self.next_interval] = per;
                self.next_interval = (self.next_interval + 1) % INTERVALS;
                self.n_intervals = (self.n_intervals + 1).min(INTERVALS);
            }
        }
        self.last_obs = Some((seq, t_ns));
    }

    fn push_history(&mut self, seq: u64, t_ns: u64) {
        self.history[self.next_history] = (seq, t_ns);
        self.next_history = (self.next_history + 1) % HISTORY;
        self.n_history = (self.n_history + 1).min(HISTORY);
    }

    /// The least-squares slope of stamp over seq across the history, once it spans
    /// `fit_span` samples (the median stands in before). A least-squares fit, not the
    /// end points: one late stamp (a controller preempted for half a period) moves it by
    /// that lateness over the history's spread, not over its length.
    fn slope(&self) -> Option<f64> {
        if self.n_history < 3 {
            return None;
        }
        let first = (self.next_history + HISTORY - self.n_history) % HISTORY;
        let (x0, y0) = self.history[first];
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..self.n_history {
            let (seq, stamp) = self.history[(first + i) % HISTORY];
            let x = seq.wrapping_sub(x0) as f64;
            let y = stamp.wrapping_sub(y0) as i64 as f64;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let n = self.n_history as f64;
        let den = n * sxx - sx * sx;
        let newest = self.history[(self.next_history + HISTORY - 1) % HISTORY];
        (newest.0.wrapping_sub(x0) as usize >= self.fit_span && den > 0.0).then(|| (n * sxy - sx * sy) / den)
    }

    fn median_interval(&self) -> Option<f64> {
        if self.n_intervals < MIN_INTERVALS {
            return None;
        }
        let mut sorted = self.intervals;
        let s = &mut sorted[..self.n_intervals];
        s.sort_unstable();
        Some(s[s.len() / 2] as f64)
    }
}
