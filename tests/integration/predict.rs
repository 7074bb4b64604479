//! The arrival predictor (`daemon::predict`) on synthetic sample sequences: steady,
//! jittered, with missed samples, a skipped cycle, a rate change, a controller that stops
//! and restarts, and a publisher restart. Pure: no clock, no IPC.

use crate::common::Rng;
use servoloop::daemon::predict::{ArrivalPredictor, RecentQuantiles, Seen};

const MS: u64 = 1_000_000;
/// An arbitrary CLOCK_MONOTONIC origin (a machine up for about three hours).
const T0: u64 = 10_000_000_000_000;

/// Feeds samples `seqs` with stamps `stamp(seq)`, each seen exactly `delay` ns later.
fn feed(p: &mut ArrivalPredictor, seqs: impl Iterator<Item = u64>, stamp: impl Fn(u64) -> u64, delay: u64) {
    for s in seqs {
        let t = stamp(s);
        p.observe(s, t, t + delay, Seen::Exact);
    }
}

#[test]
fn steady_samples_give_the_period_the_phase_and_the_delay() {
    let mut p = ArrivalPredictor::new();
    assert_eq!(p.period_ns(), None, "nothing to predict from yet");
    feed(&mut p, 1..=2000, |s| T0 + s * MS, 3_000);
    let period = p.period_ns().unwrap();
    // Exact stamps: the slope is exact up to float rounding.
    assert!((period - MS as f64).abs() < 1e-3, "period {period}");
    assert_eq!(p.delay_ns(), 3_000);
    // The next sample's arrival: its stamp plus the delay, to float rounding (1 ns).
    let next = p.predicted(2001).unwrap();
    assert!((next - (T0 + 2001 * MS + 3_000) as f64).abs() < 1.0, "{next}");
    let (seq, at) = p.next_after(T0 + 2000 * MS + 3_000).unwrap();
    assert_eq!(seq, 2001);
    assert!(at.abs_diff(T0 + 2001 * MS + 3_000) <= 1);
    // No jitter: the guard and the window are nothing.
    assert_eq!((p.early_ns(), p.late_ns()), (0, 0));
    assert_eq!(p.counts.phase_jumps + p.counts.rate_changes, 0);
}

#[test]
fn jitter_averages_out_of_the_phase_and_sets_the_guard() {
    // Stamps uniformly jittered by +-50 us around a 1 ms grid.
    let mut rng = Rng::new(7);
    let jitter: Vec<i64> = (0..=4000)
        .map(|_| rng.uniform(-50_000.0, 50_000.0) as i64)
        .collect();
    let stamp = |s: u64| (T0 as i64 + (s * MS) as i64 + jitter[s as usize]) as u64;
    let mut p = ArrivalPredictor::new();
    feed(&mut p, 1..=4000, stamp, 2_000);
    // A least-squares slope over 1024 samples whose stamps are uniform within +-50 us
    // (standard deviation 28.9 us): its standard error is 28.9 us * sqrt(12 / 1024^3),
    // about 3 ns (3 ppm of the period). Allow 30 ns, ten of those.
    let period = p.period_ns().unwrap();
    assert!((period - MS as f64).abs() < 30.0, "period {period}");
    // The phase tracker averages the jitter: its prediction of the next grid point is
    // within 25 us (the tracker's standard deviation is 50 us / sqrt(3) * sqrt(ALPHA /
    // (2 - ALPHA)), about 7.3 us; 25 us is over three of those).
    let next = p.predicted(4001).unwrap() - 2_000.0;
    let grid = (T0 + 4001 * MS) as f64;
    assert!((next - grid).abs() < 25_000.0, "phase error {} ns", next - grid);
    // The 95% quantile of uniform +-50 us errors is about 45 us either way; the tracker's
    // own error shifts it by its 7 us: between 30 and 60 us.
    for (name, v) in [("early", p.early_ns()), ("late", p.late_ns())] {
        assert!((30_000..60_000).contains(&v), "{name} {v}");
    }
}

#[test]
fn missed_samples_do_not_change_the_period() {
    // Every seventh sample never seen (overwritten in the latest-value buffer).
    let mut p = ArrivalPredictor::new();
    feed(&mut p, (1..=3000).filter(|s| s % 7 != 0), |s| T0 + s * MS, 1_000);
    let period = p.period_ns().unwrap();
    assert!((period - MS as f64).abs() < 1e-3, "period {period}");
    assert_eq!(p.counts.phase_jumps + p.counts.rate_changes, 0);
    let next = p.predicted(3001).unwrap();
    assert!((next - (T0 + 3001 * MS + 1_000) as f64).abs() < 1.0);
}

#[test]
fn a_skipped_cycle_is_a_phase_jump_not_a_new_period() {
    // The controller skips one cycle without counting it: from seq 1001 on, stamps are a
    // period later than the seqs say.
    let stamp = |s: u64| T0 + s * MS + if s > 1000 { MS } else { 0 };
    let mut p = ArrivalPredictor::new();
    feed(&mut p, 1..=1500, stamp, 0);
    assert_eq!(p.counts.phase_jumps, 1);
    assert_eq!(p.counts.rate_changes, 0);
    let period = p.period_ns().unwrap();
    assert!((period - MS as f64).abs() < 1e-3, "period {period}");
    assert!((p.predicted(1501).unwrap() - stamp(1501) as f64).abs() < 1.0);
}

#[test]
fn a_rate_change_is_learned_within_the_median_window() {
    // 1 kHz until seq 1000, then 500 Hz.
    let stamp = |s: u64| {
        if s <= 1000 {
            T0 + s * MS
        } else {
            T0 + 1000 * MS + (s - 1000) * 2 * MS
        }
    };
    let mut p = ArrivalPredictor::new();
    feed(&mut p, 1..=1000, stamp, 0);
    // The median of 15 intervals has flipped after 8 new ones; give it 20.
    feed(&mut p, 1001..=1020, stamp, 0);
    assert_eq!(p.counts.rate_changes, 1);
    let period = p.period_ns().unwrap();
    assert!((period - 2.0 * MS as f64).abs() < 1e-3, "period {period}");
    assert!((p.predicted(1021).unwrap() - stamp(1021) as f64).abs() < 1.0);
    // And back.
    let back = |s: u64| stamp(1020) + (s - 1020) * MS;
    feed(&mut p, 1021..=1040, back, 0);
    assert_eq!(p.counts.rate_changes, 2);
    assert!((p.period_ns().unwrap() - MS as f64).abs() < 1e-3);
}

#[test]
fn a_controller_that_stops_and_restarts_is_picked_up_again() {
    let mut p = ArrivalPredictor::new();
    feed(&mut p, 1..=500, |s| T0 + s * MS, 0);
    // Silent for 2.3456 s, then the same publisher goes on (its seq continues).
    let pause = 2_345_600_000;
    let later = |s: u64| T0 + s * MS + pause;
    feed(&mut p, 501..=520, later, 0);
    assert_eq!(p.counts.phase_jumps, 1, "one re-anchoring after the pause");
    assert!((p.period_ns().unwrap() - MS as f64).abs() < 1e-3);
    assert!((p.predicted(521).unwrap() - later(521) as f64).abs() < 1.0);
    // A new publisher (its seq starts again at 1): everything learned is dropped.
    let fresh = |s: u64| T0 + 10_000 * MS + s * 4 * MS;
    p.observe(1, fresh(1), fresh(1), Seen::Unpredicted);
    assert_eq!(p.period_ns(), None);
    feed(&mut p, 2..=40, fresh, 0);
    assert!((p.period_ns().unwrap() - 4.0 * MS as f64).abs() < 1e-3);
}

#[test]
fn late_and_early_sightings_teach_nothing_about_the_delay() {
    // Seen long after arrival (the loop woke late): the stamps still give the schedule,
    // and the delay comes only from the exact sightings.
    let mut p = ArrivalPredictor::new();
    for s in 1..=1000u64 {
        let t = T0 + s * MS;
        let (seen, kind) = if s % 2 == 0 {
            (t + 400_000, Seen::Late)
        } else {
            (t + 5_000, Seen::Exact)
        };
        p.observe(s, t, seen, kind);
    }
    assert_eq!(p.delay_ns(), 5_000);
    assert_eq!((p.counts.exact, p.counts.late), (500, 500));
    assert!((p.period_ns().unwrap() - MS as f64).abs() < 1e-3);
}

#[test]
fn the_same_sample_twice_is_ignored() {
    let mut p = ArrivalPredictor::new();
    feed(&mut p, 1..=100, |s| T0 + s * MS, 0);
    let before = (p.predicted(101), p.counts);
    assert_eq!(
        p.observe(100, T0 + 100 * MS, T0 + 100 * MS + 999, Seen::Exact),
        None
    );
    assert_eq!((p.predicted(101), p.counts), before);
}

#[test]
fn recent_quantile_is_the_rank_of_the_last_values() {
    let mut q = RecentQuantiles::new([0.95, 0.5]);
    assert_eq!((q.value(0), q.value(1)), (0, 0));
    for v in 1..=64u64 {
        q.push(v);
    }
    // ceil(0.95 * 64) = 61st and ceil(0.5 * 64) = 32nd smallest of 1..=64.
    assert_eq!((q.value(0), q.value(1)), (61, 32));
    // Old values leave the ring: 64 more of 1000 make it 1000.
    for _ in 0..64 {
        q.push(1000);
    }
    assert_eq!((q.value(0), q.value(1)), (1000, 1000));
    assert_eq!(q.len(), 64);
}

/// A phase jump near the end of a run (the controller held up 0.7 ms, its stamps late
/// from then on) followed by a few jittered samples: the period fitted over the 595
/// samples before it stands until the new history spans `REFIT_AFTER_JUMP` samples, where
/// a fit over the six after it would be off by the jitter over their short spread (the
/// wake_modes test saw 1.2086 ms learned from a 1 ms controller).
#[test]
fn a_phase_jump_keeps_the_period_until_the_new_history_is_long() {
    let mut rng = Rng::new(7);
    let jitter: Vec<i64> = (0..=600)
        .map(|_| rng.uniform(-250_000.0, 250_000.0) as i64)
        .collect();
    let stamp = |s: u64| {
        let late = if s >= 595 { 700_000 } else { 0 };
        (T0 as i64 + (s * MS) as i64 + late + if s >= 595 { jitter[s as usize] } else { 0 }) as u64
    };
    let mut p = ArrivalPredictor::new();
    feed(&mut p, 1..=600, stamp, 0);
    assert_eq!(p.counts.phase_jumps, 1, "{:?}", p.counts);
    let period = p.period_ns().unwrap();
    assert!((period - MS as f64).abs() < 1e-3 * MS as f64, "period {period}");
}
