//! The command-to-motion lag, estimated from what the daemon already sees: the rates it
//! published and the joint states that followed. Off the loop thread (the recorder's
//! thread feeds it every tick record and asks for an estimate once a second); pure, so
//! it is tested without a daemon.
//!
//! The model is first order plus dead time, per joint, with unit gain: over the interval
//! that ends at joint state `i`, the arm's mean velocity is
//!
//! ```text
//! v_i = (q_i - q_{i-1}) / (t_i - t_{i-1})
//! w_i = w_{i-1} + a * (u_{i-1-D} - w_{i-1}),   predicted v_i = w_i
//! ```
//!
//! where `u_k` is the rate the daemon published in answer to state `k` (a zero-order hold
//! over the next interval: with no lag at all, `D = 0` and `a = 1`). The fit is a search
//! over `D` (whole sample intervals, coarse then fine) and, for each, a golden-section
//! search over `a`, minimising the squared velocity error summed over the joints.
//!
//! The lag reported is the model's mean delay, the first moment of its impulse response:
//! the dead time `D * h` for a sample interval `h`, plus the time constant of the
//! continuous first-order lag whose exact discretization is the filter,
//! `tau = -h / ln(1 - a)` (a first-order actuator sampled every `h` is `a = 1 - e^(-h/tau)`).
//! The confidence is
//! the fit's R² against each joint's mean velocity: a window without changes in the
//! commanded motion (standing still, or a constant rate) carries no information about a
//! delay, and scores 0.

use crate::contract::MAX_JOINTS;

/// Samples kept: 2 s at 1 kHz, 8 s at EGM's 250 Hz.
pub const WINDOW: usize = 2048;
/// The shortest interval between samples kept (s): faster joint states are thinned, their
/// rates averaged over the interval.
pub const MIN_INTERVAL_S: f64 = 0.0005;
/// The longest dead time searched (s), and at most a quarter of the window.
pub const MAX_DEAD_S: f64 = 0.3;
/// The fewest samples an estimate needs.
pub const MIN_SAMPLES: usize = 256;
/// Below this mean square of the velocity's variation ((rad/s)²) the window is standing
/// still: no estimate.
const MIN_VARIATION: f64 = 1e-8;

/// One fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LagEstimate {
    /// Dead time plus time constant (s).
    pub lag_s: f64,
    pub dead_time_s: f64,
    pub time_constant_s: f64,
    /// R² of the fit, 0..=1.
    pub confidence: f64,
}

impl LagEstimate {
    /// The status's four fields (`lag`, `lag_dead_time`, `lag_time_constant`,
    /// `lag_confidence`): -1 for the times and confidence 0 without a fit (contract v10).
    pub fn wire(fit: Option<Self>) -> (f64, f64, f64, f64) {
        fit.map_or((-1.0, -1.0, -1.0, 0.0), |e| {
            (e.lag_s, e.dead_time_s, e.time_constant_s, e.confidence)
        })
    }
}

#[derive(Clone, Copy, Default)]
struct Sample {
    t: f64,
    q: [f64; MAX_JOINTS],
    /// The mean rate published from this sample until the next one.
    u: [f64; MAX_JOINTS],
}

/// The window of samples and the fit over it. Allocated once.
pub struct LagEstimator {
    ring: Vec<Sample>,
    head: usize,
    len: usize,
    dof: usize,
    last_seq: Option<u64>,
    /// Rates published since the newest sample: their sum and count.
    u_sum: [f64; MAX_JOINTS],
    u_count: u32,
    // Scratch for the fit, sized once.
    t: Vec<f64>,
    v: Vec<[f64; MAX_JOINTS]>,
    u: Vec<[f64; MAX_JOINTS]>,
}

impl Default for LagEstimator {
    fn default() -> Self {
        Self::new()
    }
}

impl LagEstimator {
    pub fn new() -> Self {
        Self {
            ring: vec![Sample::default(); WINDOW],
            head: 0,
            len: 0,
            dof: 0,
            last_seq: None,
            u_sum: [0.0; MAX_JOINTS],
            u_count: 0,
            t: Vec::with_capacity(WINDOW),
            v: Vec::with_capacity(WINDOW),
            u: Vec::with_capacity(WINDOW),
        }
    }

    /// One tick: the joint state it took, if any (`seq`, `stamp_ns`, positions), and the
    /// rates it published. A state already seen, or one sooner than [`MIN_INTERVAL_S`]
    /// after the last kept, adds only its rates to the current interval.
    pub fn push(&mut self, state: Option<(u64, u64, &[f64])>, rates: &[f64]) {
        let dof = rates.len().min(MAX_JOINTS);
        if let Some((seq, stamp_ns, q)) = state
            && self.last_seq != Some(seq)
            && q.len() >= dof
        {
            // A restarted source (seq back to 1) or a gap: the window starts again.
            let t = stamp_ns as f64 * 1e-9;
            let newest = self.newest();
            let restart =
                self.last_seq.is_some_and(|l| seq < l) || newest.is_some_and(|n| t <= n.t || t - n.t > 0.1);
            if restart || dof != self.dof {
                self.len = 0;
                self.dof = dof;
            }
            self.last_seq = Some(seq);
            if newest.is_none_or(|n| t - n.t >= MIN_INTERVAL_S) || self.len == 0 {
                self.close_interval();
                let mut s = Sample {
                    t,
                    ..Default::default()
                };
                s.q[..dof].copy_from_slice(&q[..dof]);
                self.head = (self.head + 1) % WINDOW;
                self.ring[self.head] = s;
                self.len = (self.len + 1).min(WINDOW);
            }
        }
        if self.len > 0 {
            for (s, r) in self.u_sum.iter_mut().zip(rates) {
                *s += r;
            }
            self.u_count += 1;
            self.close_interval_in_place();
        }
    }

    fn newest(&self) -> Option<Sample> {
        (self.len > 0).then(|| self.ring[self.head])
    }

    /// The newest sample's rate so far: the mean of what was published since it.
    fn close_interval_in_place(&mut self) {
        if self.u_count > 0 {
            let n = f64::from(self.u_count);
            let s = &mut self.ring[self.head];
            for (u, sum) in s.u.iter_mut().zip(&self.u_sum) {
                *u = sum / n;
            }
        }
    }

    /// Starts a new interval's rate sum.
    fn close_interval(&mut self) {
        self.close_interval_in_place();
        self.u_sum = [0.0; MAX_JOINTS];
        self.u_count = 0;
    }

    /// The fit over the window, or `None` with too few samples or no motion to learn from.
    pub fn estimate(&mut self) -> Option<LagEstimate> {
        if self.len < MIN_SAMPLES {
            return None;
        }
        // The window in time order: `v[m]` the velocity over the interval from sample m
        // to m + 1, `u[m]` the rate published in answer to sample m (in force over that
        // interval when there is no lag). The newest sample's rate is still being summed:
        // left out.
        let start = (self.head + WINDOW + 1 - self.len) % WINDOW;
        self.t.clear();
        self.v.clear();
        self.u.clear();
        for k in 1..self.len {
            let a = self.ring[(start + k - 1) % WINDOW];
            let b = self.ring[(start + k) % WINDOW];
            let dt = b.t - a.t;
            let mut v = [0.0; MAX_JOINTS];
            for j in 0..self.dof {
                v[j] = (b.q[j] - a.q[j]) / dt;
            }
            self.t.push(dt);
            self.v.push(v);
            self.u.push(a.u);
        }
        let n = self.v.len();
        // The mean interval, not the median: a controller's clock keeps its period on
        // average, and a late sample's long interval is made up by short ones after it
        // (the median of a skewed jitter sits below the period).
        let h = self.t.iter().sum::<f64>() / n as f64;
        if !(h.is_finite() && h > 0.0) {
            return None;
        }
        let sst = variation(&self.v, self.dof);
        if sst / ((n * self.dof.max(1)) as f64) < MIN_VARIATION {
            return None;
        }
        let max_dead = ((MAX_DEAD_S / h) as usize).min(n / 4);
        let fit = |d: usize| best_a(&self.u, &self.v, self.dof, d, max_dead);
        // Coarse in D, then every D around the best.
        let step = (max_dead / 32).max(1);
        let mut best = (0usize, 1.0, f64::INFINITY);
        for d in (0..=max_dead).step_by(step) {
            let (a, e) = fit(d);
            if e < best.2 {
                best = (d, a, e);
            }
        }
        let (lo, hi) = (best.0.saturating_sub(step), (best.0 + step).min(max_dead));
        for d in lo..=hi {
            let (a, e) = fit(d);
            if e < best.2 {
                best = (d, a, e);
            }
        }
        let (d, a, e) = best;
        // The error is summed over the samples after the largest dead time searched, so
        // every D is judged on the same samples; the variation over the same ones.
        let sst_tail = variation(&self.v[max_dead + 1..], self.dof);
        let tau = if a < 1.0 { -h / (1.0 - a).ln() } else { 0.0 };
        Some(LagEstimate {
            lag_s: d as f64 * h + tau,
            dead_time_s: d as f64 * h,
            time_constant_s: tau,
            confidence: (1.0 - e / sst_tail.max(f64::MIN_POSITIVE)).clamp(0.0, 1.0),
        })
    }
}

/// Σ over joints of Σ (v - mean v)².
fn variation(v: &[[f64; MAX_JOINTS]], dof: usize) -> f64 {
    let n = v.len().max(1) as f64;
    (0..dof)
        .map(|j| {
            let mean = v.iter().map(|x| x[j]).sum::<f64>() / n;
            v.iter().map(|x| (x[j] - mean).powi(2)).sum::<f64>()
        })
        .sum()
}

/// The squared error of the model with dead time `d` and filter gain `a`, over the
/// samples after `skip` (the filter starts from the measured velocity there).
fn error(u: &[[f64; MAX_JOINTS]], v: &[[f64; MAX_JOINTS]], dof: usize, d: usize, a: f64, skip: usize) -> f64 {
    let mut w = v[skip];
    let mut e = 0.0;
    for i in skip + 1..v.len() {
        let cmd = &u[i - d];
        for j in 0..dof {
            w[j] += a * (cmd[j] - w[j]);
            e += (v[i][j] - w[j]).powi(2);
        }
    }
    e
}

/// The gain in (0, 1] that fits best for dead time `d` (golden-section search on the
/// time constant in samples, `(1 - a) / a` from 0 to 300), and its error.
fn best_a(u: &[[f64; MAX_JOINTS]], v: &[[f64; MAX_JOINTS]], dof: usize, d: usize, skip: usize) -> (f64, f64) {
    let gain = |tau: f64| 1.0 / (1.0 + tau);
    let f = |tau: f64| error(u, v, dof, d, gain(tau), skip);
    let (mut lo, mut hi) = (0.0f64, 300.0f64);
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..30 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - r * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + r * (hi - lo);
            f2 = f(x2);
        }
    }
    // The bounds themselves: no filter at all is a common answer.
    let mut best = if f1 < f2 { (x1, f1) } else { (x2, f2) };
    let f0 = f(0.0);
    if f0 <= best.1 {
        best = (0.0, f0);
    }
    (gain(best.0), best.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plant with dead time `dead` samples and filter gain `a`, sampled every `h`, fed
    /// a command that changes (steps and a sine on two joints).
    fn run_plant(dead: usize, a: f64, h: f64, n: usize) -> LagEstimator {
        let mut est = LagEstimator::new();
        let (mut q, mut w) = ([0.0f64; 2], [0.0f64; 2]);
        let mut pipeline = std::collections::VecDeque::from(vec![[0.0f64; 2]; dead]);
        for k in 0..n {
            let t = k as f64 * h;
            est.push(Some((k as u64 + 1, (t * 1e9) as u64, &q[..])), &command(t));
            pipeline.push_back(command(t));
            let applied = pipeline.pop_front().unwrap();
            for j in 0..2 {
                w[j] += a * (applied[j] - w[j]);
                q[j] += w[j] * h;
            }
        }
        est
    }

    fn command(t: f64) -> [f64; 2] {
        let step = if ((t * 1.7) as u64).is_multiple_of(2) {
            0.3
        } else {
            -0.2
        };
        [step, 0.25 * (t * 5.0).sin()]
    }

    /// The fit recovers what made the data, to a tenth of a sample interval: a dead time
    /// and a filter apart and together, at 1 kHz and at EGM's 250 Hz.
    #[test]
    fn the_fit_recovers_the_dead_time_and_the_time_constant() {
        for (h, dead, tau_samples) in [
            (0.001f64, 0usize, 0.0f64),
            (0.001, 10, 0.0),
            (0.001, 0, 40.0),
            (0.001, 30, 90.0),
            (0.004, 3, 9.0),
        ] {
            let a = if tau_samples > 0.0 {
                1.0 - (-1.0f64 / tau_samples).exp()
            } else {
                1.0
            };
            let mut est = run_plant(dead, a, h, WINDOW + 100);
            let e = est.estimate().unwrap();
            let want = (dead as f64 + tau_samples) * h;
            assert!(
                (e.lag_s - want).abs() < 0.1 * h,
                "{h} {dead} {tau_samples}: {e:?}"
            );
            assert!((e.dead_time_s - dead as f64 * h).abs() < 1e-12, "{e:?}");
            assert!(e.confidence > 0.999, "{e:?}");
        }
    }

    #[test]
    fn standing_still_or_a_constant_rate_gives_no_estimate() {
        let mut still = LagEstimator::new();
        let mut moving = LagEstimator::new();
        for k in 0..1000u64 {
            let q = [0.1; 6];
            still.push(Some((k + 1, k * 1_000_000, &q[..])), &[0.0; 6]);
            let q = [0.2 * k as f64 * 1e-3; 6];
            moving.push(Some((k + 1, k * 1_000_000, &q[..])), &[0.2; 6]);
        }
        assert_eq!(still.estimate(), None);
        assert_eq!(moving.estimate(), None);
        assert_eq!(LagEstimator::new().estimate(), None);
    }

    /// A source that restarts (its seq goes back) or pauses starts the window again.
    #[test]
    fn a_restart_or_a_pause_empties_the_window() {
        let mut est = run_plant(5, 0.5, 0.001, 600);
        assert!(est.estimate().is_some());
        est.push(Some((1, 10_000_000_000, &[0.0; 2][..])), &[0.0; 2]);
        assert_eq!(est.len, 1);
        assert_eq!(est.estimate(), None);
    }
}
