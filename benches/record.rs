//! The flight recorder's cost on the loop thread (docs/recording.md):
//!
//! - `record/push`: what the loop adds to a tick: the record built from the tick's inputs
//!   and output (`TickRecord::of`, every input present: all 592 bytes copied) and pushed
//!   into the ring, the consumer draining between batches outside the timing, as the
//!   recorder thread does between the loop's ticks;
//! - `record/push_full`: a push into a full ring (the record dropped and counted), the
//!   cost when the recorder falls behind;
//! - `record/encode`: the recorder thread's work per tick (every message's CDR), which
//!   is off the loop thread; beside it for scale.

use criterion::{Criterion, criterion_group, criterion_main};
use servoloop::contract::{JointJogCommand, JointRates, JointState, PoseCommand, TwistCommand};
use servoloop::daemon::record::{self, TickRecord};
use servoloop::recording::messages::Encoder;
use servoloop::servo::step::Inputs;
use std::hint::black_box;
use std::time::{Duration, Instant};

fn inputs() -> Inputs {
    let mut js = JointState {
        seq: 9,
        stamp_ns: 1_000,
        dof: 6,
        ..JointState::default()
    };
    js.position = [0.1; 8];
    Inputs {
        joint_state: Some(js),
        twist: Some(TwistCommand::default()),
        jog: Some(JointJogCommand::default()),
        pose: Some(PoseCommand::default()),
    }
}

fn a_record(tick: u64) -> TickRecord {
    let rates = JointRates {
        velocity: [0.2; 8],
        ..JointRates::default()
    };
    TickRecord::of(
        &inputs(),
        0,
        false,
        &rates,
        tick,
        [tick, tick + 2, tick + 9, tick + 11],
    )
}

fn bench_record(c: &mut Criterion) {
    let mut group = c.benchmark_group("record");
    let (mut tx, mut rx) = record::rings(10_000.0);
    let batch = record::ring_capacity(10_000.0) as u64 / 2;
    group.bench_function("push", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut done = 0;
            let (inputs, mut rates) = (inputs(), JointRates::default());
            while done < iters {
                let n = batch.min(iters - done);
                let t = Instant::now();
                for i in 0..n {
                    rates.seq = i;
                    let r = TickRecord::of(black_box(&inputs), 0, false, black_box(&rates), i, [i, i, i, i]);
                    tx.push(r, None);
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
