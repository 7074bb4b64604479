//! Writing the black box's window to a file: every `DRAIN_EVERY` records the rings are
//! drained (through a callback), so a long write never lets the loop's pushes find them
//! full; with a deadline (at exit), the newest records that fit in the time left are
//! written, measured on this machine beforehand, and the file says how many were left
//! out.

use super::blackbox::Window;
use crate::recording::file::{McapFile, RecordError};
use crate::recording::messages::Encoder;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Records written between two drains of the rings: at the 5 us a record takes here
/// (1M records in 4.95 s), about 2.5 ms, under the recorder's own drain period.
pub const DRAIN_EVERY: usize = 512;
/// Records written to memory to time the write before one with a deadline.
pub const PROBE: usize = 1024;
/// The share of the time left that the write plans to use (the rest is the margin for a
/// machine that slows down during it; past the deadline the write stops anyway).
pub const PLANNED_SHARE: f64 = 0.7;

/// What a write of the window did.
#[derive(Debug)]
pub struct Dumped {
    pub path: PathBuf,
    pub written: usize,
    /// The oldest records not written: those that would not fit before the deadline.
    pub left_out: usize,
    /// The newest records not written: the deadline came before them.
    pub cut: usize,
}

/// Where the window's write starts so that the newest records fit in `budget_s` at
/// `rate` records a second, planning [`PLANNED_SHARE`] of it: all of them when they fit.
/// Pure.
pub fn first_that_fits(len: usize, budget_s: f64, rate: f64) -> usize {
    let fit = (budget_s.max(0.0) * rate.max(0.0) * PLANNED_SHARE).floor();
    if fit >= len as f64 { 0 } else { len - fit as usize }
}

/// Records a second this machine writes, from [`PROBE`] of the window's newest records
/// written to memory (the same encoder, compression and chunking as the file).
pub fn measured_rate(window: &Window, enc: &mut Encoder, meta: &BTreeMap<String, String>) -> f64 {
    let n = window.len().min(PROBE);
    let Ok(mut f) = McapFile::in_memory(meta) else {
        return 0.0;
    };
    let t0 = Instant::now();
    for r in window.iter().skip(window.len() - n) {
        if f.write_tick(enc, r).is_err() {
            return 0.0;
        }
    }
    let _ = f.finish(&BTreeMap::new());
    n as f64 / t0.elapsed().as_secs_f64().max(1e-9)
}

/// Writes the window (from its `start`-th record) into `f`, its tables with their ticks,
/// calling `drain` every [`DRAIN_EVERY`] records and stopping at `deadline`. Returns the
/// records written.
pub fn write_from(
    f: &mut McapFile,
    window: &Window,
    start: usize,
    enc: &mut Encoder,
    deadline: Option<Instant>,
    drain: &mut dyn FnMut(),
) -> Result<usize, RecordError> {
    let first = window.iter().nth(start).map_or(0, |r| r.tick);
    let mut tables = window.tables_since(first).peekable();
    let mut written = 0;
    for r in window.iter().skip(start) {
        if written % DRAIN_EVERY == DRAIN_EVERY - 1 {
            drain();
            if deadline.is_some_and(|d| Instant::now() >= d) {
                break;
            }
        }
        while let Some(t) = tables.next_if(|t| t.tick <= r.tick) {
            if t.tick == r.tick {
                f.write_table(enc, t, r.wake_ns)?;
            }
        }
        f.write_tick(enc, r)?;
        written += 1;
    }
    Ok(written)
}

/// Creates the black box's file in `dir`: `{prefix}{stamp}-{first:010}-{n:03}.mcap`, the
/// first `n` from `n0` whose name is free (unique however many dumps come in one second:
/// SIGUSR1 twice, two daemons of one robot).
pub fn create(
    dir: &Path,
    prefix: &str,
    stamp: &str,
    first: u64,
    n0: usize,
    meta: &BTreeMap<String, String>,
) -> Result<McapFile, RecordError> {
    let mut n = n0;
    loop {
        let path = dir.join(format!("{prefix}{stamp}-{first:010}-{n:03}.mcap"));
        match McapFile::create(&path, meta) {
            Err(RecordError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::AlreadyExists && n < n0 + 1000 =>
            {
                n += 1;
            }
            made => return made,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::first_that_fits;

    #[test]
    fn the_newest_records_that_fit_are_written_and_all_when_all_fit() {
        // 1M records, 0.6 s at 200k a second: 0.7 * 120,000 = 84,000 fit.
        assert_eq!(first_that_fits(1_000_000, 0.6, 200_000.0), 1_000_000 - 84_000);
        assert_eq!(first_that_fits(10_000, 0.6, 200_000.0), 0);
        assert_eq!(first_that_fits(10_000, 0.0, 200_000.0), 10_000);
        assert_eq!(first_that_fits(10_000, 0.6, f64::NAN), 10_000);
    }
}
