//! The daemon's telemetry thread: everything slow that the loop must not do. It takes the
//! intervals the loop hands over ([`super::handover`]), keeps the cumulative histograms,
//! computes the percentiles for the status message and gives them back, formats and
//! logs the periodic summary and the rare events (the first rejection per channel,
//! publisher restarts, source takeovers, failed sends: each logged at most once per
//! `EVENT_LOG_PERIOD`), and writes the histogram files. It runs at normal priority on
//! every CPU ([`crate::sys::rt::normal_thread`]). Its memory is constant: three histogram
//! sets, allocated at start.

use super::RunSummary;
use super::handover::{Snapshot, Summaries, TelemetrySide};
use crate::contract::{Channel, LATENCY_COUNT, LatencySummary, STATUS_PERIOD_NS};
use crate::histograms::latency::{LATENCY_NAMES, LatencySet};
use crate::histograms::log::HistogramFiles;
use crate::servo::step::StepCounters;
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Rare events are logged at most this often, each kind on its own.
const EVENT_LOG_PERIOD_NS: u64 = 10_000_000_000;
/// The cumulative `.hgrm` files are rewritten at most this often (and at exit).
const HGRM_PERIOD_NS: u64 = 1_000_000_000;
/// After a failed histogram write, the directory is set up again at most this often.
const FILE_RETRY_PERIOD_NS: u64 = 1_000_000_000;

/// What the telemetry thread is told at start.
pub(super) struct TelemetryOptions {
    /// CLOCK_MONOTONIC time the interval log counts from (ns).
    pub base_ns: u64,
    /// Periodic summary in the log, and interval-log entries, this often (ns).
    pub summary_interval_ns: Option<u64>,
    pub histogram_dir: Option<PathBuf>,
    pub log_max_bytes: u64,
    /// A histogram directory that cannot be set up at start is an error (`realtime.strict`),
    /// not a warning.
    pub strict_files: bool,
    /// How long to sleep when there is nothing to take.
    pub poll: Duration,
}

/// What the thread returns at the end.
pub(super) struct Final {
    pub latency: [LatencySummary; LATENCY_COUNT],
    pub rotations: u64,
}

pub(super) struct Telemetry {
    thread: JoinHandle<Final>,
}

impl Telemetry {
    /// Starts the thread. Call it before the loop thread's real-time setup; it also
    /// resets itself to normal scheduling, whatever it inherited.
    pub fn spawn(
        side: TelemetrySide,
        summaries: Arc<Summaries>,
        opts: TelemetryOptions,
    ) -> std::io::Result<Self> {
        let mut files = opts
            .histogram_dir
            .clone()
            .map(|dir| Files::new(dir, opts.log_max_bytes));
        if let Some(f) = &mut files
            && let Err(e) = f.open()
        {
            if opts.strict_files {
                return Err(e);
            }
            summaries.count_write_failure();
            tracing::warn!(
                dir = %f.dir.display(),
                "histogram directory: {e}; driving the robot without histogram files \
                 (retried every second; realtime.strict makes this an error)"
            );
        }
        let thread = std::thread::Builder::new()
            .name("servoloop-telem".into())
            .spawn(move || {
                if let Err(e) = crate::sys::rt::normal_thread() {
                    tracing::warn!("telemetry thread: {e}");
                }
                Worker::new(opts, files).run(side, &summaries)
            })?;
        Ok(Self { thread })
    }

    /// Waits for the thread (after the loop handed over its last interval), at most
    /// `timeout`: a thread that does not finish by then is left behind (the process is
    /// exiting) and its figures are lost, but the shutdown is not.
    pub fn join(self, timeout: Duration) -> std::io::Result<Final> {
        let deadline = std::time::Instant::now() + timeout;
        while !self.thread.is_finished() {
            if std::time::Instant::now() >= deadline {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    format!("the telemetry thread did not finish within {timeout:?}"),
                ));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.thread
            .join()
            .map_err(|_| std::io::Error::other("telemetry thread panicked"))
    }
}

/// The histogram directory and its files, set up again after a failed write.
struct Files {
    dir: PathBuf,
    max_log_bytes: u64,
    /// None while broken (or not yet set up).
    files: Option<HistogramFiles>,
    /// When the next attempt to set them up again is allowed (ns).
    retry_at_ns: u64,
    rotations: u64,
}

impl Files {
    fn new(dir: PathBuf, max_log_bytes: u64) -> Self {
        Self {
            dir,
            max_log_bytes,
            files: None,
            retry_at_ns: 0,
            rotations: 0,
        }
    }

    fn open(&mut self) -> std::io::Result<()> {
        self.files = Some(HistogramFiles::create(
            &self.dir,
            &LATENCY_NAMES,
            self.max_log_bytes,
        )?);
        Ok(())
    }

    /// The files to write at `now`, set up again when broken and a retry is due.
    fn get(&mut self, now: u64, failures: &Summaries) -> Option<&mut HistogramFiles> {
        if self.files.is_none() && now >= self.retry_at_ns {
            if let Err(e) = self.open() {
                self.failed(now, failures, &e);
            } else {
                tracing::info!(dir = %self.dir.display(), "histogram files written again");
            }
        }
        self.files.as_mut()
    }

    /// A write failed: count it, log it when the files were working until now (a run of
    /// failed retries is one line: the counter says the rest), drop the files and retry
    /// later.
    fn failed(&mut self, now: u64, failures: &Summaries, e: &std::io::Error) {
        let first = failures.count_write_failure() == 1 || self.files.is_some();
        if let Some(f) = self.files.take() {
            self.rotations += f.rotations;
        }
        if first {
            tracing::warn!(
                dir = %self.dir.display(),
                "writing the histogram files failed: {e} (retried every second; \
                 histogram_write_failures in the status counts the failed attempts)"
            );
        }
        self.retry_at_ns = now + FILE_RETRY_PERIOD_NS;
    }

    fn rotations(&self) -> u64 {
        self.rotations + self.files.as_ref().map_or(0, |f| f.rotations)
    }
}

/// Logging state: what was already said, and when.
#[derive(Default)]
struct Events {
    seen: Snapshot,
    logged_first_reject: [bool; Channel::COUNT],
    /// When each kind was last logged (ns): restarts, takeovers, send, notify, receive,
    /// foreign commands.
    last_logged: [Option<u64>; 7],
}

impl Events {
    fn due(&mut self, kind: usize, now: u64) -> bool {
        let due = self.last_logged[kind].is_none_or(|t| now.saturating_sub(t) >= EVENT_LOG_PERIOD_NS);
        if due {
            self.last_logged[kind] = Some(now);
        }
        due
    }

    /// Logs what changed since the previous snapshot.
    fn log(&mut self, s: &Snapshot) {
        let seen = self.seen;
        let (c, p) = (&s.counters, &seen.counters);
        let rejected = |c: &StepCounters| {
            [
                c.rejected_joint_state,
                c.rejected_twist,
                c.rejected_jog,
                c.rejected_pose,
                c.rejected_obstacles,
            ]
        };
        for ch in Channel::ALL {
            let i = ch.index();
            if rejected(c)[i] > rejected(p)[i] && !self.logged_first_reject[i] {
                self.logged_first_reject[i] = true;
                let reason = s
                    .last_reject
                    .filter(|(rc, _)| *rc == ch)
                    .map(|(_, r)| r.to_string());
                tracing::warn!(
                    channel = ch.topic(),
                    reason = reason.as_deref().unwrap_or("?"),
                    "rejected an input message (further ones are only counted)"
                );
            }
        }
        let now = s.end_ns;
        let (io, pio) = (&s.io, &seen.io);
        let changes = [
            (
                c.publisher_restarts,
                p.publisher_restarts,
                "an input's seq went backwards: publisher restarted",
            ),
            (
                io.source_takeovers,
                pio.source_takeovers,
                "another command source took control",
            ),
            (io.send_failures, pio.send_failures, "publishing a sample failed"),
            (
                io.notify_failures,
                pio.notify_failures,
                "notifying joint_rates failed",
            ),
            (
                io.receive_failures,
                pio.receive_failures,
                "receiving an input failed",
            ),
        ];
        for (kind, (new, old, what)) in changes.into_iter().enumerate() {
            if new > old && self.due(kind, now) {
                tracing::warn!(
                    total = new,
                    "{what} (logged at most every 10 s; see the status counters)"
                );
            }
        }
        if c.rejected_foreign_source > p.rejected_foreign_source && self.due(5, now) {
            tracing::warn!(
                total = c.rejected_foreign_source,
                "rejected commands from a second source while another is in control"
            );
        }
        if s.wake_fallbacks > seen.wake_fallbacks && self.due(6, now) {
            tracing::warn!(
                total = s.wake_fallbacks,
                "predictive mode: this machine's wake-ups are too slow or too irregular for \
                 the prediction to pay (the spin caught under half of the samples it \
                 expected): waiting on the event alone, as triggered mode, and trying again \
                 every {} samples (status wake_state; logged at most every 10 s)",
                super::verdict::RETRY_AFTER
            );
        }
        self.seen = *s;
    }
}

struct Worker {
    opts: TelemetryOptions,
    files: Option<Files>,
    cumulative: LatencySet,
    /// What goes into the next interval-log entry.
    file_interval: LatencySet,
    file_interval_start_ns: u64,
    next_summary_ns: u64,
    next_hgrm_ns: u64,
    events: Events,
}

impl Worker {
    fn new(opts: TelemetryOptions, files: Option<Files>) -> Self {
        let base = opts.base_ns;
        Self {
            next_summary_ns: base + opts.summary_interval_ns.unwrap_or(u64::MAX / 2),
            file_interval_start_ns: base,
            next_hgrm_ns: base,
            opts,
            files,
            cumulative: LatencySet::default(),
            file_interval: LatencySet::default(),
            events: Events::default(),
        }
    }

    fn run(mut self, mut side: TelemetrySide, summaries: &Summaries) -> Final {
        let mut published_ns = 0;
        loop {
            let Some((snapshot, ())) = side.take(|latency, s| self.fold(latency, s, summaries)) else {
                std::thread::sleep(self.opts.poll);
                continue;
            };
            // The status carries the percentiles; it is published every STATUS_PERIOD_NS,
            // so computing them more often than that is wasted (O(buckets) each).
            if snapshot.last || snapshot.end_ns.saturating_sub(published_ns) >= STATUS_PERIOD_NS {
                published_ns = snapshot.end_ns;
                summaries.store(&self.cumulative.summaries());
            }
            self.events.log(&snapshot);
            if self.summary_due(&snapshot) {
                log_summary("periodic", &summary_of(&snapshot, self.cumulative.summaries()));
            }
            if snapshot.last {
                return Final {
                    latency: self.cumulative.summaries(),
                    rotations: self.files.as_ref().map_or(0, Files::rotations),
                };
            }
        }
    }

    /// Whether the periodic summary (and an interval-log entry) is due at `s`.
    fn due(&self, s: &Snapshot) -> bool {
        self.opts.summary_interval_ns.is_some() && s.end_ns >= self.next_summary_ns
    }

    /// Moves the summary schedule on; true when the summary is due now.
    fn summary_due(&mut self, s: &Snapshot) -> bool {
        let due = self.due(s);
        if due {
            let interval = self.opts.summary_interval_ns.unwrap_or(1);
            self.next_summary_ns = super::tick::next_on_grid(self.next_summary_ns, interval, s.end_ns);
        }
        due
    }

    /// Folds a handed interval into the cumulative histograms and, when an interval-log
    /// entry is due, writes it: straight from the handed interval when it is the whole
    /// entry (the hand-over period equals the summary interval: no copy), else from the
    /// accumulated one. A failed write is counted and retried later; nothing is lost from
    /// the cumulative histograms, and an entry that could not be written is carried into
    /// the next one.
    fn fold(&mut self, latency: &LatencySet, s: &Snapshot, summaries: &Summaries) {
        self.cumulative.add(latency);
        let due = self.due(s) || s.last;
        let Some(files) = self.files.as_mut() else {
            return;
        };
        if !due {
            self.file_interval.add(latency);
            return;
        }
        let Some(f) = files.get(s.end_ns, summaries) else {
            self.file_interval.add(latency);
            return;
        };
        let base = self.opts.base_ns;
        let start = Duration::from_nanos(self.file_interval_start_ns.saturating_sub(base));
        let length = Duration::from_nanos(s.end_ns.saturating_sub(self.file_interval_start_ns));
        let appended = if self.file_interval.is_empty() {
            f.append(latency, start, length)
        } else {
            self.file_interval.add(latency);
            f.append(&self.file_interval, start, length)
        };
        if let Err(e) = appended {
            if self.file_interval.is_empty() {
                self.file_interval.add(latency);
            }
            files.failed(s.end_ns, summaries, &e);
            return;
        }
        self.file_interval.reset();
        self.file_interval_start_ns = s.end_ns;
        if s.last || s.end_ns >= self.next_hgrm_ns {
            self.next_hgrm_ns = s.end_ns + HGRM_PERIOD_NS;
            if let Err(e) = f.write_hgrm(&self.cumulative) {
                files.failed(s.end_ns, summaries, &e);
            }
        }
    }
}

/// The run's figures as of a snapshot.
pub(super) fn summary_of(s: &Snapshot, latency: [LatencySummary; LATENCY_COUNT]) -> RunSummary {
    RunSummary {
        counters: s.counters,
        io: s.io,
        missed_periods: s.missed_periods,
        latency,
        dead_nodes_cleaned: 0,
        solver_tiers: s.solver_tiers,
    }
}

/// The run's figures, logged at each summary interval (by the telemetry thread) and at
/// exit (by the daemon after its loop).
pub(super) fn log_summary(label: &str, s: &RunSummary) {
    let (c, io) = (&s.counters, &s.io);
    tracing::info!(
        ticks = c.ticks,
        missed_periods = s.missed_periods,
        rejected_joint_state = c.rejected_joint_state,
        rejected_twist = c.rejected_twist,
        rejected_jog = c.rejected_jog,
        rejected_pose = c.rejected_pose,
        rejected_obstacles = c.rejected_obstacles,
        obstacle_tables = c.obstacle_tables,
        hard_stops = c.hard_stops,
        rejected_foreign_source = c.rejected_foreign_source,
        source_takeovers = io.source_takeovers,
        send_failures = io.send_failures,
        notify_failures = io.notify_failures,
        receive_failures = io.receive_failures,
        status_changes = c.status_changes,
        publisher_restarts = c.publisher_restarts,
        fast_solver_predicted = s.solver_tiers.predicted,
        fast_solver_iterated = s.solver_tiers.iterated,
        fast_solver_svd = s.solver_tiers.svd,
        "{label} summary"
    );
    for (name, l) in LATENCY_NAMES.iter().zip(s.latency.iter()) {
        if l.count > 0 {
            tracing::info!("{label} {name}: {l}");
        }
    }
}
