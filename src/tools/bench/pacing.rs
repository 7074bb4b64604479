//! The pacing of the bench's round trips over a network path (`bench --bridge`): one
//! command a period, each timed from its send to its answer, given up after 100 ms.

use super::BenchError;
use crate::histograms::latency::new_histogram;
use crate::ipc::monotonic_ns;
use hdrhistogram::Histogram;
use std::sync::mpsc::Receiver;
use std::time::Duration;

/// When to send the next command: one per period; with `random_phase`, each a further
/// random part of a period after its slot (an answer that comes once per tick would
/// otherwise pace the sends onto the tick's phase: each command sent just after a tick,
/// waiting a whole period).
struct Pacer {
    period: u64,
    next: u64,
    random_phase: bool,
    /// xorshift64: the phases need only be spread evenly, not be unpredictable.
    rng: u64,
}

impl Pacer {
    fn new(rate_hz: f64, random_phase: bool) -> Self {
        let now = monotonic_ns();
        Self {
            period: (1e9 / rate_hz) as u64,
            next: now,
            random_phase,
            rng: now | 1,
        }
    }

    fn wait(&mut self) {
        let mut at = self.next;
        if self.random_phase {
            self.rng ^= self.rng << 13;
            self.rng ^= self.rng >> 7;
            self.rng ^= self.rng << 17;
            at = at.max(monotonic_ns()) + self.rng % self.period;
        }
        let now = monotonic_ns();
        if now < at {
            std::thread::sleep(Duration::from_nanos(at - now));
        }
        self.next = self.next.max(at) + self.period;
    }
}

/// One command a period for `duration` (seqs from `first_seq + 1`), each timed from its
/// send to the first answer that names it or a later one, and given up (counted lost)
/// after 100 ms. `send` sends seq k and returns when it did (ns); `answer` waits for the
/// answer to seq k until the deadline (ns) and returns when it came. `random_phase`: each
/// send waits a further random part of a period after its slot (an answer that comes once
/// per tick would otherwise pace the sends onto the tick's phase: each command sent just
/// after a tick, waiting a whole period).
pub(super) fn paced_round_trips(
    rate_hz: f64,
    duration: Duration,
    first_seq: u64,
    random_phase: bool,
    mut send: impl FnMut(u64) -> Result<u64, BenchError>,
    mut answer: impl FnMut(u64, u64) -> Result<Option<u64>, BenchError>,
) -> Result<(Histogram<u64>, u64), BenchError> {
    let mut h = new_histogram();
    let mut pacer = Pacer::new(rate_hz, random_phase);
    let end = monotonic_ns() + duration.as_nanos() as u64;
    let (mut seq, mut lost) = (first_seq, 0);
    while monotonic_ns() < end {
        pacer.wait();
        seq += 1;
        let sent = send(seq)?;
        match answer(seq, sent + 100_000_000)? {
            Some(at) => h.saturating_record(at.saturating_sub(sent).max(1)),
            None => lost += 1,
        }
    }
    Ok((h, lost))
}

/// Paced round trips for `duration` (see [`paced_round_trips`]): send seq k, wait for an
/// answer numbered k or later on `answers` (its number, when it came).
pub(super) fn answered_round_trips(
    rate_hz: f64,
    duration: Duration,
    first_seq: u64,
    random_phase: bool,
    send: impl Fn(u64) -> Result<(), BenchError>,
    answers: &Receiver<(u64, u64)>,
) -> Result<(Histogram<u64>, u64), BenchError> {
    paced_round_trips(
        rate_hz,
        duration,
        first_seq,
        random_phase,
        |seq| {
            let sent = monotonic_ns();
            send(seq)?;
            Ok(sent)
        },
        |seq, deadline| loop {
            let left = deadline.saturating_sub(monotonic_ns());
            match answers.recv_timeout(Duration::from_nanos(left)) {
                Ok((s, at)) if s >= seq => return Ok(Some(at)),
                Ok(_) => {}
                Err(_) => return Ok(None),
            }
        },
    )
}

/// Sends until an answer comes (the bridge is connected and its subscriptions known).
pub(super) fn warm_up(
    send: impl Fn(u64) -> Result<(), BenchError>,
    answers: &Receiver<(u64, u64)>,
) -> Result<(), BenchError> {
    for seq in 1..=200 {
        send(seq)?;
        if let Ok((s, _)) = answers.recv_timeout(Duration::from_millis(50))
            && s > 0
        {
            while answers.try_recv().is_ok() {}
            return Ok(());
        }
    }
    Err(BenchError::Failed("no answer over the bridge within 10 s".into()))
}
