//! `servoloop run`: the fixed-rate loop around the pure [`Servo::step`].
//!
//! Per tick: wait ([`wake`]: absolute deadline, the joint-state event, or busy-polling),
//! drain every input keeping the newest, step, publish JointRates and notify, record
//! latencies, and every `STATUS_PERIOD_NS` publish the status ([`tick`]). Every port,
//! histogram and buffer is created before the first tick; the loop takes no locks of its
//! own and allocates nothing of its own (iceoryx2 0.10's `loan_uninit` allocates 48 bytes
//! per sample: see docs/realtime.md). Known gap, stated in ARCHITECTURE.md: the periodic
//! summary (`--summary-interval`) is still formatted and logged on the loop thread.
//!
//! Time and shutdown are injected: the loop reads CLOCK_MONOTONIC through
//! `sys::clock::monotonic_ns` and stops when the `shutdown` flag is set (by SIGINT/SIGTERM
//! in the binary, by the test that runs it in a thread) or the optional duration has passed.

pub mod histlog;
pub mod latency;
mod lock;
mod tick;
mod wake;

use crate::config::{Config, LoopMode, RtOptions};
use crate::contract::{
    LATENCY_COUNT, LatencySummary, TOPIC_JOG_COMMAND, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_STATUS,
    TOPIC_TWIST_COMMAND,
};
use crate::ipc::{self, Ipc, IpcError};
use crate::servo::step::{Servo, StepCounters};
use crate::solver::fast::FastStats;
use crate::sys::clock::monotonic_ns;
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SemanticString as _;
use latency::{LATENCY_NAMES, LatencySet};
use lock::InstanceLock;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tick::{LoopState, Ports, log_summary};
use wake::Wake;

/// Options that are not part of the robot configuration.
#[derive(Clone, Debug, Default)]
pub struct DaemonOptions {
    /// iceoryx2 prefix isolating this daemon and its clients (validated).
    pub prefix: Option<String>,
    /// Stop after this long (as on SIGTERM).
    pub duration: Option<Duration>,
    /// Interval of the periodic summary through tracing (None: only at exit).
    pub summary_interval: Option<Duration>,
    /// Write `.hgrm` files and an interval log here, at each summary interval and at exit.
    pub histogram_dir: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error(
        "another servoloop daemon (pid {pid}) is already serving robot {robot:?} on this iceoryx2 \
         prefix (lock file {lock})"
    )]
    AlreadyRunning {
        robot: String,
        pid: String,
        lock: String,
    },
    #[error("lock file {path}: {source}")]
    Lock { path: String, source: std::io::Error },
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Realtime(#[from] crate::sys::rt::RtError),
    #[error("histogram directory {path}: {source}")]
    Histograms { path: String, source: std::io::Error },
}

impl DaemonError {
    /// Errors of the user's making (a second daemon, a real-time setup refused in strict
    /// mode): the binary exits 2 for these, 1 for the others.
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::AlreadyRunning { .. } | Self::Realtime(_))
    }
}

/// What a run did, for the final report and for tests.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub counters: StepCounters,
    pub missed_periods: u64,
    pub latency: [LatencySummary; LATENCY_COUNT],
    pub dead_nodes_cleaned: u64,
    /// Which tier of the fast solver answered how often (all zero with the reference
    /// solver): SVD answers are the ticks that cost microseconds instead of ~250 ns.
    pub solver_tiers: FastStats,
}

/// Runs the daemon until `shutdown` is set or `opts.duration` passes.
pub fn run(config: &Config, opts: &DaemonOptions, shutdown: &AtomicBool) -> Result<RunSummary, DaemonError> {
    let robot = config.robot().name.as_str();
    let icfg = ipc::iceoryx_config(opts.prefix.as_deref())?;
    let prefix = String::from_utf8_lossy(icfg.global.prefix.as_bytes()).into_owned();
    let _lock = InstanceLock::acquire(&icfg, &prefix, robot)?;
    realtime_setup(config.realtime())?;

    let node = ipc::create_node(&format!("servoloop-daemon-{robot}"), &icfg)?;
    // A previous daemon or client killed with SIGKILL leaves its node and port slots behind.
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        tracing::info!(
            cleaned = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "removed dead iceoryx2 nodes"
        );
    }
    let mode = config.servo().mode;
    let (ports, listener) = open_ports(&node, robot, mode)?;
    let mut servo = Servo::new(config);
    let mut latency = if opts.histogram_dir.is_some() {
        LatencySet::with_interval()
    } else {
        LatencySet::default()
    };
    let start = monotonic_ns();
    let hist_err = |source| DaemonError::Histograms {
        path: opts
            .histogram_dir
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
        source,
    };
    let mut exporter = match &opts.histogram_dir {
        Some(dir) => Some(histlog::Exporter::start(dir, &LATENCY_NAMES, start).map_err(hist_err)?),
        None => None,
    };
    let summary_interval_ns = opts.summary_interval.map(|d| d.as_nanos() as u64);
    let mut loop_state = LoopState::new(config, summary_interval_ns, start);
    tracing::info!(
        robot,
        rate_hz = config.servo().rate_hz,
        mode = mode.as_str(),
        prefix = %prefix,
        config = %config.source(),
        "servoloop daemon started"
    );

    let end = opts.duration.map(|d| start.saturating_add(d.as_nanos() as u64));
    let period_ns = (1e9 / config.servo().rate_hz).round() as u64;
    let state_timeout_ns = (config.servo().state_timeout * 1e9) as u64;
    let mut wake = Wake::new(mode, period_ns, start, state_timeout_ns, listener);
    while !shutdown.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        let Some(woke) = wake.wait(&ports, &mut latency, &mut loop_state.missed_periods, shutdown) else {
            break;
        };
        tick::tick(
            &ports,
            &mut servo,
            &mut latency,
            &mut loop_state,
            woke,
            exporter.as_mut(),
        );
    }

    // Final zero-rate command, then the report.
    let final_rates = servo.final_rates(monotonic_ns());
    let _ = ipc::send(&ports.rates, final_rates);
    let _ = ports.rates_event.notify();
    loop_state.publish_status(&ports, &servo, &latency, monotonic_ns(), true);
    if let (Some(e), Some(interval)) = (exporter, latency.interval.as_ref()) {
        e.finish(interval, loop_state.interval_start_ns, monotonic_ns())
            .map_err(hist_err)?;
    }
    let summary = RunSummary {
        counters: servo.counters,
        missed_periods: loop_state.missed_periods,
        latency: std::array::from_fn(|i| latency.summary(i)),
        dead_nodes_cleaned: cleaned.cleanups,
        solver_tiers: servo.fast.stats,
    };
    log_summary("final", &summary);
    Ok(summary)
}

/// Every port the loop uses, and the joint-state listener in triggered mode.
fn open_ports(
    node: &Node<Ipc>,
    robot: &str,
    mode: LoopMode,
) -> Result<(Ports, Option<Listener<Ipc>>), DaemonError> {
    let ports = Ports {
        joint_state: ipc::subscriber(node, robot, TOPIC_JOINT_STATE)?,
        twist: ipc::subscriber(node, robot, TOPIC_TWIST_COMMAND)?,
        jog: ipc::subscriber(node, robot, TOPIC_JOG_COMMAND)?,
        rates: ipc::publisher(node, robot, TOPIC_JOINT_RATES)?,
        rates_event: ipc::notifier(node, robot, TOPIC_JOINT_RATES)?,
        status: ipc::publisher(node, robot, TOPIC_STATUS)?,
    };
    let listener = match mode {
        LoopMode::Triggered => Some(ipc::listener(node, robot, TOPIC_JOINT_STATE)?),
        LoopMode::Clocked | LoopMode::Polling => None,
    };
    Ok((ports, listener))
}

/// Real-time setup of the calling (loop) thread, before any port exists: `MCL_FUTURE`
/// then also locks the shared-memory mappings.
fn realtime_setup(rt: &RtOptions) -> Result<(), DaemonError> {
    let report = crate::sys::rt::apply(rt)?;
    tracing::info!("real-time setup: {}", report.summary());
    for e in &report.failed {
        tracing::warn!("{e} (continuing; --strict-rt makes this fatal)");
    }
    Ok(())
}
