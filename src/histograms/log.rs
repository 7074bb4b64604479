//! Histogram files that HdrHistogram's own tools read:
//! - `NAME.hgrm`: the percentile distribution text of `outputPercentileDistribution`
//!   (what HdrHistogram's plotter and HistogramLogProcessor print), values in microseconds;
//! - `servoloop.hlog`: an HdrHistogram interval log (V2 deflate encoding, one tagged entry
//!   per histogram and interval), written with the hdrhistogram crate's writer.
//!
//! [`HistogramFiles`] is used by the daemon's telemetry thread (never by the loop): the
//! interval log is appended, one entry per histogram and interval, as intervals arrive (an
//! interval log is append-only by design), and rotated to `servoloop.hlog.1` when it
//! passes a size cap, so the disk never fills; the cumulative `.hgrm` files are rewritten
//! (their size does not grow with time). Memory is constant: nothing is kept per interval.

use super::latency::LatencySet;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializer};
use std::io::Write as _;
use std::path::{Path, PathBuf};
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

/// The interval log's file name in the histogram directory.
pub const INTERVAL_LOG: &str = "servoloop.hlog";
/// Where a full interval log goes when it is rotated (the previous one is replaced).
pub const INTERVAL_LOG_ROTATED: &str = "servoloop.hlog.1";
/// Default cap of the interval log (bytes): about 60,000 intervals of the four histograms
/// (at the default 10 s interval, a week), so at most twice this on disk.
pub const DEFAULT_LOG_MAX_BYTES: u64 = 64 << 20;

fn log_error(e: impl std::fmt::Debug) -> std::io::Error {
    std::io::Error::other(format!("{e:?}"))
}

/// Appends one entry per histogram, tagged by name, to an interval log without a header
/// (the header is written once, when the file is created).
pub fn append_interval(
    out: &mut impl std::io::Write,
    serializer: &mut V2DeflateSerializer,
    names: &[&str],
    set: &LatencySet,
    start: Duration,
    length: Duration,
) -> std::io::Result<()> {
    let mut w = IntervalLogWriterBuilder::new().begin_log_with(out, serializer)?;
    for (name, h) in names.iter().zip(set.hist.iter()) {
        w.write_histogram(h, start, length, Tag::new(name))
            .map_err(log_error)?;
    }
    Ok(())
}

/// Starts an interval log: its header only.
pub fn begin_interval_log(out: &mut impl std::io::Write) -> std::io::Result<()> {
    let mut serializer = V2DeflateSerializer::new();
    let mut builder = IntervalLogWriterBuilder::new();
    builder.add_comment("servoloop latency histograms, values (and the max column) in ns");
    builder.begin_log_with(out, &mut serializer)?;
    Ok(())
}

use crate::sys::files::create_new;
pub use crate::sys::files::replace_file;

/// The histogram directory of a daemon, written by its telemetry thread.
pub struct HistogramFiles {
    dir: PathBuf,
    names: &'static [&'static str],
    log: std::fs::File,
    log_bytes: u64,
    max_log_bytes: u64,
    serializer: V2DeflateSerializer,
    /// Times the interval log was rotated.
    pub rotations: u64,
}

impl HistogramFiles {
    /// Creates `dir` and a fresh interval log in it (a previous run's log is replaced).
    pub fn create(dir: &Path, names: &'static [&'static str], max_log_bytes: u64) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let log = Self::new_log(dir)?;
        let files = Self {
            dir: dir.to_path_buf(),
            names,
            log_bytes: log.1,
            log: log.0,
            max_log_bytes: max_log_bytes.max(1),
            serializer: V2DeflateSerializer::new(),
            rotations: 0,
        };
        Ok(files)
    }

    /// A new interval log with its header, put in place by rename; the file kept open
    /// for appending, and its size.
    fn new_log(dir: &Path) -> std::io::Result<(std::fs::File, u64)> {
        let mut buf = Vec::new();
        begin_interval_log(&mut buf)?;
        let tmp = dir.join(format!(".{INTERVAL_LOG}.tmp"));
        let mut f = create_new(&tmp)?;
        f.write_all(&buf)?;
        std::fs::rename(&tmp, dir.join(INTERVAL_LOG))?;
        Ok((f, buf.len() as u64))
    }

    /// Appends one interval (`start` counted from the log's base time), rotating the log
    /// first when it has reached its cap.
    pub fn append(&mut self, set: &LatencySet, start: Duration, length: Duration) -> std::io::Result<()> {
        if self.log_bytes >= self.max_log_bytes {
            std::fs::rename(self.dir.join(INTERVAL_LOG), self.dir.join(INTERVAL_LOG_ROTATED))?;
            (self.log, self.log_bytes) = Self::new_log(&self.dir)?;
            self.rotations += 1;
        }
        // One write per interval: the entry is complete in the file or not there at all.
        let mut buf = Vec::with_capacity(4096);
        append_interval(&mut buf, &mut self.serializer, self.names, set, start, length)?;
        self.log.write_all(&buf)?;
        self.log_bytes += buf.len() as u64;
        Ok(())
    }

    /// Rewrites `NAME.hgrm` from the cumulative histograms (values in us).
    pub fn write_hgrm(&self, cumulative: &LatencySet) -> std::io::Result<()> {
        for (name, h) in self.names.iter().zip(cumulative.hist.iter()) {
            let mut text = Vec::with_capacity(16 * 1024);
            write_hgrm(&mut text, h, NS_PER_US)?;
            replace_file(&self.dir, &format!("{name}.hgrm"), &text)?;
        }
        Ok(())
    }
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
