//! Kinematics and solver benchmarks. `cargo bench --bench kinematics`.
//! Inputs are a fixed set of configurations cycled through, so every iteration does the
//! same work and the compiler cannot fold it away.

use criterion::{Criterion, criterion_group, criterion_main};
use servoloop::config::Config;
use servoloop::kinematics::{JointVec, Twist, joint_vec};
use servoloop::solver::solve_svd;
use std::hint::black_box;

fn configurations() -> Vec<JointVec> {
    // A deterministic spread over the workspace, including two near the wrist singularity.
    let mut out = Vec::new();
    for k in 0..64 {
        let t = k as f64 * 0.37;
        out.push(joint_vec(&[
            (t).sin() * 2.5,
            (1.3 * t).sin() * 1.0,
            (0.7 * t).cos() * 0.9,
            (2.1 * t).sin() * 2.0,
            if k % 32 == 0 { 0.01 } else { (0.9 * t).cos() * 1.5 },
            (1.7 * t).sin() * 4.0,
        ]));
    }
    out
}

fn benches(c: &mut Criterion) {
    let config = Config::default_irb1400();
    let chain = config.robot().chain;
    let cf = config.robot().closed_form.unwrap();
    let qs = configurations();
    let twist = Twist::new(0.1, -0.05, 0.02, 0.0, 0.1, 0.2);
    let dt = 1.0 / config.servo().rate_hz;

    let mut i = 0usize;
    let mut next = || {
        i = (i + 1) % qs.len();
        qs[i]
    };
    c.bench_function("kinematics/fk", |b| b.iter(|| chain.forward(black_box(&next()))));
    c.bench_function("kinematics/jacobian_dh", |b| {
        b.iter(|| chain.jacobian(black_box(&next())))
    });
    c.bench_function("kinematics/jacobian_closed_form", |b| {
        b.iter(|| cf.jacobian(black_box(&next())))
    });
    let prev = JointVec::zeros();
    c.bench_function("solver/svd_step", |b| {
        b.iter(|| {
            // The whole reference solve: DH Jacobian + SVD + adaptive damping + limits.
            let q = next();
            let j = chain.jacobian(&q);
            let s = solve_svd(&j, 6, black_box(&twist), &config.servo().damping).unwrap();
            config.robot().limits.apply(&q, &s.qdot, Some(&prev), dt)
        })
    });
}

/// One percentile summary (p50/p99/p99.9/max of one histogram): the daemon's telemetry
/// thread computes four at most once per 20 ms status period, off the loop (before issue
/// 17, the loop itself did one per status message).
fn latency_summary(c: &mut Criterion) {
    let mut h = servoloop::histograms::latency::new_histogram();
    // Mostly 1-50 us with a tail to 10 ms, a million samples.
    for i in 0..1_000_000u64 {
        let tail = if i % 1000 == 0 { (i * 31) % 10_000_000 } else { 0 };
        h.saturating_record(1_000 + (i * 7919) % 50_000 + tail);
    }
    c.bench_function("latency/summary", |b| {
        b.iter(|| servoloop::histograms::latency::summarize(black_box(&h)))
    });
}

criterion_group!(group, benches, latency_summary);
criterion_main!(group);
