//! The motion the daemon's lag estimate predicts: the rates it published, through a dead
//! time `theta` and a first-order lag of time constant `tau` (the model `daemon::lag`
//! fits), integrated into joint displacement over each interval on which the demo
//! measured the arm's velocity.
//!
//! With `u(s)` the published rate (linear between the samples the demo saw; zero before
//! the first, the last held after it) and `w` the filtered rate,
//!
//! ```text
//! dw/ds = (u(s - theta) - w) / tau,    Y(t) = integral of w up to t
//! predicted mean velocity over [a, b] = (Y(b) - Y(a)) / (b - a)
//! ```
//!
//! integrated with `u` held at its midpoint value over steps of at most [`STEP_S`] that
//! end at the rate samples (so `u` is linear within each):
//! over a step `d`, `w' = u + (w - u) e^(-d/tau)` and `Y' = Y + u d + (w - u) tau
//! (1 - e^(-d/tau))`. It is a different discretization from the estimator's (one filter
//! step per joint state), so a prediction that matches the motion checks the estimate,
//! not the estimator's arithmetic against itself.

use crate::kinematics::JointVec;

/// The longest integration step (s): a tenth of the shortest dead time that matters at
/// a 4 ms cycle; the midpoint rule's error on the smooth rates the demo commands is far
/// below the joints' noise at that step.
pub const STEP_S: f64 = 0.000_25;

/// The predicted mean joint velocity over each `(a, b)` of `intervals` (s, `a < b`, in
/// any order), from the rate samples `rates` (s, rad/s; in time order).
pub fn predicted_mean_velocity(
    rates: &[(f64, JointVec)],
    dead_s: f64,
    tau_s: f64,
    intervals: &[(f64, f64)],
) -> Vec<JointVec> {
    // Each interval's two ends, in the model's time (before the dead time), in order.
    let mut queries: Vec<(f64, usize, bool)> = intervals
        .iter()
        .enumerate()
        .flat_map(|(i, &(a, b))| [(a - dead_s, i, false), (b - dead_s, i, true)])
        .collect();
    queries.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut ends = vec![(JointVec::zeros(), JointVec::zeros()); intervals.len()];
    let Some(&(first, _)) = rates.first() else {
        return vec![JointVec::zeros(); intervals.len()];
    };
    let mut input = Input { rates, next: 0 };
    // From the earliest of the first rate and the first query, at rest.
    let mut s = first.min(queries.first().map_or(first, |q| q.0));
    let (mut w, mut y) = (JointVec::zeros(), JointVec::zeros());
    for (t, i, is_end) in queries {
        while s < t {
            // Steps end at the rate samples too, so the input is linear within each.
            let d = (t - s).min(STEP_S).min(input.next_sample_after(s) - s);
            let u = input.at(s + 0.5 * d);
            let (e, g) = if tau_s > 1e-12 {
                let e = (-d / tau_s).exp();
                (e, tau_s * (1.0 - e))
            } else {
                (0.0, 0.0)
            };
            y += u * d + (w - u) * g;
            w = u + (w - u) * e;
            s += d;
        }
        if is_end {
            ends[i].1 = y;
        } else {
            ends[i].0 = y;
        }
    }
    intervals
        .iter()
        .zip(ends)
        .map(|(&(a, b), (ya, yb))| (yb - ya) / (b - a))
        .collect()
}

/// The published rates as a function of time, read forwards.
struct Input<'a> {
    rates: &'a [(f64, JointVec)],
    /// The first sample after the last time read.
    next: usize,
}

impl Input<'_> {
    /// The time of the first sample after `s` (infinite after the last).
    fn next_sample_after(&mut self, s: f64) -> f64 {
        self.advance(s);
        self.rates.get(self.next).map_or(f64::INFINITY, |r| r.0)
    }

    fn advance(&mut self, s: f64) {
        while self.next < self.rates.len() && self.rates[self.next].0 <= s {
            self.next += 1;
        }
    }

    fn at(&mut self, s: f64) -> JointVec {
        self.advance(s);
        let r = self.rates;
        match (self.next.checked_sub(1).map(|k| r[k]), r.get(self.next)) {
            (None, _) => JointVec::zeros(),
            (Some((_, u)), None) => u,
            (Some((t0, u0)), Some(&(t1, u1))) => u0 + (u1 - u0) * ((s - t0) / (t1 - t0)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rate(v: f64) -> JointVec {
        let mut u = JointVec::zeros();
        u[0] = v;
        u
    }

    // Tolerances: without the filter the midpoint rule is exact for a rate linear within
    // each step, so 1e-9 (rounding); with it, holding the midpoint input inside the
    // filter is second order in the step (0.25 ms against tens of ms), and a step input
    // is exact, so 1e-6.
    #[test]
    fn without_lag_the_prediction_is_the_published_rate() {
        let rates: Vec<_> = (0..=100).map(|k| (k as f64 * 0.01, rate(0.3))).collect();
        let v = predicted_mean_velocity(&rates, 0.0, 0.0, &[(0.2, 0.21), (0.5, 0.9)]);
        assert!(
            (v[0][0] - 0.3).abs() < 1e-9 && (v[1][0] - 0.3).abs() < 1e-9,
            "{v:?}"
        );
    }

    #[test]
    fn a_dead_time_shifts_a_ramp_by_itself() {
        // u(t) = 2 t; the mean over [a, b] delayed by theta is 2 ((a + b) / 2 - theta).
        let rates: Vec<_> = (0..=200)
            .map(|k| (k as f64 * 0.005, rate(2.0 * k as f64 * 0.005)))
            .collect();
        let v = predicted_mean_velocity(&rates, 0.048, 0.0, &[(0.5, 0.51), (0.8, 0.804)]);
        assert!((v[0][0] - 2.0 * (0.505 - 0.048)).abs() < 1e-9, "{}", v[0][0]);
        assert!((v[1][0] - 2.0 * (0.802 - 0.048)).abs() < 1e-9, "{}", v[1][0]);
    }

    #[test]
    fn a_step_rises_as_a_first_order_lag_after_the_dead_time() {
        // A step of 1 at t = 0.1 s; theta 12 ms, tau 36 ms. The displacement after the
        // dead time is (s - tau (1 - e^(-s/tau))) for s past the step's arrival.
        let rates = vec![
            (0.0, rate(0.0)),
            (0.1 - 1e-12, rate(0.0)),
            (0.1, rate(1.0)),
            (2.0, rate(1.0)),
        ];
        let (theta, tau) = (0.012, 0.036);
        let y = |t: f64| {
            let s = (t - 0.1 - theta).max(0.0);
            s - tau * (1.0 - (-s / tau).exp())
        };
        for (a, b) in [(0.1, 0.112), (0.12, 0.13), (0.15, 0.16), (0.3, 0.31)] {
            let v = predicted_mean_velocity(&rates, theta, tau, &[(a, b)]);
            let want = (y(b) - y(a)) / (b - a);
            assert!(
                (v[0][0] - want).abs() < 1e-6,
                "[{a}, {b}]: {} against {want}",
                v[0][0]
            );
        }
    }
}
