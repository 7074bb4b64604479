//! The black box with a large window, through the recorder thread itself (its rings, its
//! thread, its files) fed synthetic 10 kHz records: a long write keeps draining the rings,
//! and a write pending at exit ends in time with the newest records.

use crate::common::TempDir;
use servoloop::contract::StatusCode;
use servoloop::daemon::record::thread::{EXIT_TIMEOUT, Recorder, RecorderMode};
use servoloop::daemon::record::{RecordTx, TickRecord, rings};
use std::time::{Duration, Instant};

const RATE_HZ: f64 = 10_000.0;
/// 40 s at 10 kHz: 400,000 records (237 MB), about 2 s to write on the machine this was
/// measured on (1M in 4.95 s), far more than the exit's budget.
const SECONDS: f64 = 40.0;

/// Record `tick` of a moving arm at 10 kHz: positions and rates that change every tick
/// (compressed as real records are, not as zeros), `status` in its rates.
fn record(tick: u64, status: StatusCode) -> TickRecord {
    let mut r = TickRecord {
        tick,
        wake_ns: tick * 100_000,
        sent_ns: tick * 100_000 + 20_000,
        present: servoloop::recording::HAS_JOINT_STATE,
        ..Default::default()
    };
    let t = tick as f64 * 1e-4;
    for j in 0..6 {
        r.joint_state.position[j] = (t * (j + 1) as f64).sin();
        r.rates.velocity[j] = (t * (j + 1) as f64).cos() * 0.1;
    }
    r.joint_state.seq = tick;
    r.joint_state.stamp_ns = r.wake_ns;
    r.rates.status = status as u32;
    r
}

/// Pushes records `from..to` at most `ring` at a time, waiting for the recorder to drain
/// between batches (nothing here may be dropped: the window must be full).
fn fill(tx: &mut RecordTx, from: u64, to: u64, status: StatusCode) {
    let mut tick = from;
    while tick < to {
        let batch = (to - tick).min(2048);
        for _ in 0..batch {
            tx.push(record(tick, status), None);
            tick += 1;
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    assert_eq!(tx.dropped(), 0, "the window filled without drops");
}

fn recorder(dir: &TempDir) -> (Recorder, RecordTx) {
    let config = crate::common::shipped("irb1400");
    let meta = servoloop::recording::run_metadata(&config, "black-box-test");
    let (tx, rx) = rings(RATE_HZ);
    let mode = RecorderMode::BlackBox {
        seconds: SECONDS,
        dir: dir.0.join("bb"),
    };
    let r = Recorder::spawn(rx, mode, meta, config.robot().joint_names.clone(), RATE_HZ).unwrap();
    // The thread allocates and fills its window (237 MB) before it drains the first time.
    std::thread::sleep(Duration::from_millis(500));
    (r, tx)
}

/// A fault entered just before the stop: the exit writes it within `EXIT_TIMEOUT` (0.7 s;
/// 1 s asserted, the margin being the test's own scheduling on a loaded machine), the
/// newest records contiguous up to the last one, and says how many older ones it left out.
#[test]
fn a_large_black_box_pending_at_exit_is_written_in_time_with_its_newest_records() {
    let dir = TempDir::new("bb-exit");
    let (r, mut tx) = recorder(&dir);
    let n = (SECONDS * RATE_HZ) as u64;
    fill(&mut tx, 1, n, StatusCode::Ok);
    fill(&mut tx, n, n + 1, StatusCode::StaleJointState);
    std::thread::sleep(Duration::from_millis(50));
    let t0 = Instant::now();
    let done = r.finish(Duration::from_secs(30)).expect("the recorder finished");
    let took = t0.elapsed();
    assert!(
        took < Duration::from_secs(1),
        "exit took {took:?} (budget {EXIT_TIMEOUT:?})"
    );
    assert_eq!(done.black_boxes.len(), 1, "{:?}", done.black_boxes);
    let rec = servoloop::recording::read(&done.black_boxes).unwrap();
    let ticks: Vec<u64> = rec.ticks.iter().map(|t| t.tick).collect();
    assert!(
        !ticks.is_empty() && ticks.len() < n as usize,
        "{} ticks",
        ticks.len()
    );
    assert_eq!(
        *ticks.last().unwrap(),
        n,
        "the newest record, the fault's, is in it"
    );
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "contiguous");
    let end = end_metadata(&done.black_boxes[0]);
    assert_eq!(
        end["ticks_left_out"].parse::<usize>().unwrap() + ticks.len(),
        n as usize,
        "what was left out is said: {end:?}"
    );
}

/// A fault while the arm runs: the window (400,000 records) is written while the loop
/// goes on at 10 kHz for 3 s; the recorder keeps draining during the write, so not one
/// record is dropped (its ring holds 0.8 s), and the window holds them afterwards.
#[test]
fn writing_a_large_black_box_does_not_stall_the_drain() {
    let dir = TempDir::new("bb-drain");
    let (r, mut tx) = recorder(&dir);
    let n = (SECONDS * RATE_HZ) as u64;
    fill(&mut tx, 1, n, StatusCode::Ok);
    // The fault, then what follows it: the write is due a second (10,000 ticks) later.
    let mut tick = n;
    let start = Instant::now();
    let mut next = start;
    while start.elapsed() < Duration::from_secs(3) {
        let status = if tick == n {
            StatusCode::StaleJointState
        } else {
            StatusCode::Ok
        };
        tx.push(record(tick, status), None);
        tick += 1;
        next += Duration::from_micros(100);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    assert_eq!(tx.dropped(), 0, "records dropped while the black box was written");
    let done = r.finish(Duration::from_secs(30)).expect("the recorder finished");
    assert_eq!(done.black_boxes.len(), 1, "{:?}", done.black_boxes);
}

/// The `servoloop.end` metadata of a file.
fn end_metadata(path: &std::path::Path) -> std::collections::BTreeMap<String, String> {
    let data = std::fs::read(path).unwrap();
    for record in mcap::read::LinearReader::new(&data).unwrap() {
        if let Ok(mcap::records::Record::Metadata(m)) = record
            && m.name == servoloop::recording::file::META_END
        {
            return m.metadata;
        }
    }
    panic!("{}: no end metadata", path.display());
}
