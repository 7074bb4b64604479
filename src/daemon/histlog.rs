//! Histogram files that HdrHistogram's own tools read:
//! - `NAME.hgrm`: the percentile distribution text of `outputPercentileDistribution`
//!   (what HdrHistogram's plotter and HistogramLogProcessor print), values in microseconds;
//! - `servoloop.hlog`: an HdrHistogram interval log (V2 deflate encoding, one tagged entry
//!   per histogram and interval), written with the hdrhistogram crate's writer.
//!
//! The daemon hands interval histograms to a writer thread ([`Exporter`]); the loop never
//! waits for it and does no file I/O itself.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializer};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Recorded values are ns; files show microseconds.
pub const NS_PER_US: f64 = 1000.0;

/// Writes `h` as a percentile distribution (`.hgrm`), values divided by `ratio`.
pub fn write_hgrm(out: &mut impl std::io::Write, h: &Histogram<u64>, ratio: f64) -> std::io::Result<()> {
    writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    writeln!(out)?;
    if !h.is_empty() {
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = h.highest_equivalent(v.value_iterated_to()) as f64 / ratio;
            if q < 1.0 {
                writeln!(out, "{value:12.3} {q:2.12} {total:10} {:14.2}", 1.0 / (1.0 - q))?;
            } else {
                writeln!(out, "{value:12.3} {q:2.12} {total:10}")?;
            }
        }
    }
    let (mean, sd, max) = if h.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (h.mean() / ratio, h.stdev() / ratio, h.max() as f64 / ratio)
    };
    writeln!(out, "#[Mean    = {mean:12.3}, StdDeviation   = {sd:12.3}]")?;
    writeln!(out, "#[Max     = {max:12.3}, Total count    = {:12}]", h.len())?;
    writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        h.distinct_values()
    )?;
    Ok(())
}

/// The total count a `.hgrm` file reports (its footer), and the last row's TotalCount.
pub fn hgrm_counts(text: &str) -> Option<(u64, u64)> {
    let footer = text.lines().find(|l| l.contains("Total count"))?;
    let total: u64 = footer
        .split('=')
        .next_back()?
        .trim()
        .trim_end_matches(']')
        .trim()
        .parse()
        .ok()?;
    let last_row = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .skip(1) // header
        .last()
        .and_then(|l| l.split_whitespace().nth(2)?.parse().ok())
        .unwrap_or(0);
    Some((total, last_row))
}

/// One interval: its start (since the log's base) and length, and a histogram per name.
#[derive(Clone)]
pub struct Interval {
    pub start: Duration,
    pub length: Duration,
    pub hist: Vec<Histogram<u64>>,
}

/// Writes an interval log with one entry per (interval, histogram), tagged by name.
pub fn write_interval_log(path: &Path, names: &[&str], intervals: &[Interval]) -> std::io::Result<()> {
    let mut buf = Vec::new();
    {
        let mut serializer = V2DeflateSerializer::new();
        let mut builder = IntervalLogWriterBuilder::new();
        builder.add_comment("servoloop latency histograms, values in ns");
        builder.with_max_value_divisor(NS_PER_US);
        let mut w = builder.begin_log_with(&mut buf, &mut serializer)?;
        for iv in intervals {
            for (name, h) in names.iter().zip(iv.hist.iter()) {
                w.write_histogram(h, iv.start, iv.length, Tag::new(name))
                    .map_err(|e| std::io::Error::other(format!("{e:?}")))?;
            }
        }
    }
    std::fs::write(path, buf)
}

/// Reads an interval log back: (tag, start, histogram) per entry.
pub fn read_interval_log(bytes: &[u8]) -> Result<Vec<(String, Duration, Histogram<u64>)>, String> {
    let mut out = Vec::new();
    let mut de = Deserializer::new();
    for entry in IntervalLogIterator::new(bytes) {
        // Other entries (start time, base time) carry no histogram.
        if let LogEntry::Interval(ih) = entry.map_err(|e| format!("{e:?}"))? {
            let raw = base64_decode(ih.encoded_histogram())?;
            let h: Histogram<u64> = de
                .deserialize(&mut raw.as_slice())
                .map_err(|e| format!("{e:?}"))?;
            out.push((
                ih.tag().map(|t| t.as_str().to_string()).unwrap_or_default(),
                ih.start_timestamp(),
                h,
            ));
        }
    }
    Ok(out)
}

fn base64_decode(s: &str) -> Result<Vec<u8>, String> {
    use base64::Engine as _;
    base64::engine::general_purpose::STANDARD
        .decode(s)
        .map_err(|e| e.to_string())
}

const EMPTY: u8 = 0;
const FULL: u8 = 1;
const FINAL: u8 = 2;

struct Slot {
    hist: Vec<Histogram<u64>>,
    start_ns: u64,
    end_ns: u64,
}

struct Shared {
    /// EMPTY: the loop may fill the slot. FULL/FINAL: the writer owns it. The lock below is
    /// therefore never contended: the loop only try-locks it in EMPTY, the writer only
    /// locks it in FULL or FINAL.
    state: AtomicU8,
    slot: Mutex<Slot>,
}

/// The writer thread for `--histogram-dir`.
pub struct Exporter {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    /// Intervals the loop could not hand over because the writer was still busy.
    pub skipped: u64,
}

impl Exporter {
    /// Starts the writer. `base_ns` is the CLOCK_MONOTONIC time the logs count from.
    pub fn start(dir: &Path, names: &'static [&'static str], base_ns: u64) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let shared = Arc::new(Shared {
            state: AtomicU8::new(EMPTY),
            slot: Mutex::new(Slot {
                hist: names
                    .iter()
                    .map(|_| crate::daemon::latency::new_histogram())
                    .collect(),
                start_ns: 0,
                end_ns: 0,
            }),
        });
        let dir: PathBuf = dir.to_path_buf();
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("servoloop-hist".into())
            .spawn(move || {
                let mut cumulative: Vec<Histogram<u64>> = names
                    .iter()
                    .map(|_| crate::daemon::latency::new_histogram())
                    .collect();
                let mut intervals: Vec<Interval> = Vec::new();
                loop {
                    let state = s.state.load(Ordering::Acquire);
                    if state == EMPTY {
                        std::thread::sleep(Duration::from_millis(20));
                        continue;
                    }
                    {
                        let slot = s.slot.lock().unwrap_or_else(|e| e.into_inner());
                        for (c, h) in cumulative.iter_mut().zip(slot.hist.iter()) {
                            let _ = c.add(h);
                        }
                        intervals.push(Interval {
                            start: Duration::from_nanos(slot.start_ns.saturating_sub(base_ns)),
                            length: Duration::from_nanos(slot.end_ns.saturating_sub(slot.start_ns)),
                            hist: slot.hist.clone(),
                        });
                    }
                    for (name, h) in names.iter().zip(cumulative.iter()) {
                        let mut f =
                            std::io::BufWriter::new(std::fs::File::create(dir.join(format!("{name}.hgrm")))?);
                        write_hgrm(&mut f, h, NS_PER_US)?;
                        f.flush()?;
                    }
                    write_interval_log(&dir.join("servoloop.hlog"), names, &intervals)?;
                    s.state.store(EMPTY, Ordering::Release);
                    if state == FINAL {
                        return Ok(());
                    }
                }
            })?;
        Ok(Self {
            shared,
            thread: Some(thread),
            skipped: 0,
        })
    }

    /// Loop side: copies the interval histograms into the slot if the writer is idle.
    /// Never blocks and never allocates (same-sized histograms, no resize). Returns
    /// whether it was handed over (the caller resets its interval histograms either way).
    pub fn offer(&mut self, hist: &[Histogram<u64>], start_ns: u64, end_ns: u64) -> bool {
        self.offer_as(hist, start_ns, end_ns, FULL)
    }

    fn offer_as(&mut self, hist: &[Histogram<u64>], start_ns: u64, end_ns: u64, state: u8) -> bool {
        if self.shared.state.load(Ordering::Acquire) != EMPTY {
            self.skipped += 1;
            return false;
        }
        let Ok(mut slot) = self.shared.slot.try_lock() else {
            self.skipped += 1;
            return false;
        };
        for (dst, src) in slot.hist.iter_mut().zip(hist.iter()) {
            dst.reset();
            let _ = dst.add(src);
        }
        slot.start_ns = start_ns;
        slot.end_ns = end_ns;
        drop(slot);
        self.shared.state.store(state, Ordering::Release);
        true
    }

    /// At exit: hands over the last interval (waiting for the writer, which is fine here)
    /// and waits until the files are written.
    pub fn finish(mut self, hist: &[Histogram<u64>], start_ns: u64, end_ns: u64) -> std::io::Result<()> {
        while self.shared.state.load(Ordering::Acquire) != EMPTY {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.offer_as(hist, start_ns, end_ns, FINAL);
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(std::io::Error::other("histogram writer panicked"))),
            None => Ok(()),
        }
    }
}
