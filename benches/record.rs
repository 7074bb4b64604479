//! The flight recorder's cost on the loop thread (docs/recording.md):
//!
//! - `record/push`: one tick's record (a full 608-byte `TickRecord`, every input present)
//!   pushed into the ring, the consumer draining between batches outside the timing, as
//!   the recorder thread does between the loop's ticks;
//! - `record/push_full`: a push into a full ring (the record dropped and counted), the
//!   cost when the recorder falls behind;
//! - `record/encode`: the recorder thread's work per tick (every message's CDR), which
//!   is off the loop thread; beside it for scale.

use criterion::{Criterion, criterion_group, criterion_main};
use servoloop::daemon::record::messages::Encoder;
use servoloop::daemon::record::{self, HAS_JOG, HAS_JOINT_STATE, HAS_POSE, HAS_TWIST, TickRecord};
use std::hint::black_box;
use std::time::{Duration, Instant};

fn a_record(tick: u64) -> TickRecord {
    let mut r = TickRecord {
        tick,
        wake_ns: tick * 100_000,
        input_ns: tick * 100_000 + 2_000,
        output_ns: tick * 100_000 + 9_000,
        sent_ns: tick * 100_000 + 11_000,
        present: HAS_JOINT_STATE | HAS_TWIST | HAS_JOG | HAS_POSE,
        ..TickRecord::default()
    };
    r.joint_state.position = [0.1; 8];
    r.rates.velocity = [0.2; 8];
    r
}

fn bench_record(c: &mut Criterion) {
    let mut group = c.benchmark_group("record");
    let (mut tx, mut rx) = record::rings(10_000.0);
    let batch = record::ring_capacity(10_000.0) as u64 / 2;
    group.bench_function("push", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut done = 0;
            while done < iters {
                let n = batch.min(iters - done);
                let r = a_record(done);
                let t = Instant::now();
                for i in 0..n {
                    let mut r = r;
                    r.tick = i;
                    tx.push(black_box(r), None);
                }
                total += t.elapsed();
                while rx.ticks.pop().is_ok() {}
                done += n;
            }
            assert_eq!(tx.dropped(), 0);
            total
        })
    });
    let (mut full, _keep) = record::rings(10_000.0);
    for i in 0..record::ring_capacity(10_000.0) as u64 {
        full.push(a_record(i), None);
    }
    group.bench_function("push_full", |b| {
        b.iter(|| full.push(black_box(a_record(1)), None))
    });
    let names: Vec<String> = (1..=6).map(|i| format!("joint_{i}")).collect();
    let mut enc = Encoder::new(&names);
    let r = a_record(7);
    group.bench_function("encode", |b| {
        b.iter(|| {
            let mut bytes = 0;
            enc.each::<()>(black_box(&r), |_, data| {
                bytes += data.len();
                Ok(())
            })
            .unwrap();
            bytes
        })
    });
    group.finish();
}

criterion_group!(group, bench_record);
criterion_main!(group);
