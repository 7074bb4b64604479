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
use super::histlog::HistogramFiles;
use super::latency::{LATENCY_NAMES, LatencySet};
use crate::contract::{Channel, LATENCY_COUNT, LatencySummary, STATUS_PERIOD_NS};
use crate::servo::step::StepCounters;
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Rare events are logged at most this often, each kind on its own.
const EVENT_LOG_PERIOD_NS: u64 = 10_000_000_000;
/// The cumulative `.hgrm` files are rewritten at most this often (and at exit).
const HGRM_PERIOD_NS: u64 = 1_000_000_000;

/// What the telemetry thread is told at start.
pub(super) struct TelemetryOptions {
    /// CLOCK_MONOTONIC time the interval log counts from (ns).
    pub base_ns: u64,
    /// Periodic summary in the log, and interval-log entries, this often (ns).
    pub summary_interval_ns: Option<u64>,
    pub histogram_dir: Option<PathBuf>,
    pub log_max_bytes: u64,
    /// How long to sleep when there is nothing to take.
    pub poll: Duration,
}

/// What the thread returns at the end.
pub(super) struct Final {
    pub latency: [LatencySummary; LATENCY_COUNT],
    pub rotations: u64,
}

pub(super) struct Telemetry {
    thread: JoinHandle<std::io::Result<Final>>,
}

impl Telemetry {
    /// Starts the thread. Call it before the loop thread's real-time setup; it also
    /// resets itself to normal scheduling, whatever it inherited.
    pub fn spawn(
        side: TelemetrySide,
        summaries: Arc<Summaries>,
        opts: TelemetryOptions,
    ) -> std::io::Result<Self> {
        let files = match &opts.histogram_dir {
            Some(dir) => Some(HistogramFiles::create(dir, &LATENCY_NAMES, opts.log_max_bytes)?),
            None => None,
        };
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

    /// Waits for the thread (after the loop handed over its last interval).
    pub fn join(self) -> std::io::Result<Final> {
        self.thread
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("telemetry thread panicked")))
    }
}

/// Logging state: what was already said, and when.
#[derive(Default)]
struct Events {
    seen: Snapshot,
    logged_first_reject: [bool; Channel::COUNT],
    /// When each kind was last logged (ns): restarts, takeovers, send, notify, receive,
    /// foreign commands.
    last_logged: [Option<u64>; 6],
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
        self.seen = *s;
    }
}

struct Worker {
    opts: TelemetryOptions,
    files: Option<HistogramFiles>,
    cumulative: LatencySet,
    /// What goes into the next interval-log entry.
    file_interval: LatencySet,
    file_interval_start_ns: u64,
    next_summary_ns: u64,
    next_hgrm_ns: u64,
    events: Events,
}

impl Worker {
    fn new(opts: TelemetryOptions, files: Option<HistogramFiles>) -> Self {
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

    fn run(mut self, mut side: TelemetrySide, summaries: &Summaries) -> std::io::Result<Final> {
        let mut published_ns = 0;
        loop {
            let Some((snapshot, written)) = side.take(|latency, s| self.fold(latency, s)) else {
                std::thread::sleep(self.opts.poll);
                continue;
            };
            written?;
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
                return Ok(Final {
                    latency: self.cumulative.summaries(),
                    rotations: self.files.as_ref().map_or(0, |f| f.rotations),
                });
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
    /// accumulated one.
    fn fold(&mut self, latency: &LatencySet, s: &Snapshot) -> std::io::Result<()> {
        self.cumulative.add(latency);
        let due = self.due(s) || s.last;
        let base = self.opts.base_ns;
        let Some(files) = self.files.as_mut() else {
            return Ok(());
        };
        if !due {
            self.file_interval.add(latency);
            return Ok(());
        }
        let start = Duration::from_nanos(self.file_interval_start_ns.saturating_sub(base));
        let length = Duration::from_nanos(s.end_ns.saturating_sub(self.file_interval_start_ns));
        if self.file_interval.is_empty() {
            files.append(latency, start, length)?;
        } else {
            self.file_interval.add(latency);
            files.append(&self.file_interval, start, length)?;
            self.file_interval.reset();
        }
        self.file_interval_start_ns = s.end_ns;
        if s.last || s.end_ns >= self.next_hgrm_ns {
            self.next_hgrm_ns = s.end_ns + HGRM_PERIOD_NS;
            files.write_hgrm(&self.cumulative)?;
        }
        Ok(())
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
