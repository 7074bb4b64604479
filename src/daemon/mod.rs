//! `servoloop run`: the fixed-rate loop around the pure [`Servo::step`].
//!
//! Per tick: wait ([`wake`]: absolute deadline, the joint-state event, or busy-polling),
//! drain every input keeping the newest (of the command source in control,
//! `servo::arbiter`), step, publish JointRates and notify, record latencies, every
//! `STATUS_PERIOD_NS` publish the status, and hand the histograms to the telemetry
//! thread ([`tick`], [`handover`]). Every port, histogram and buffer is created before the
//! first tick. In steady state the loop thread formats nothing, logs nothing, touches no
//! file, takes no lock and allocates nothing of its own (iceoryx2 0.10's `loan_uninit`
//! allocates 48 bytes per sample: see docs/realtime.md); the telemetry thread
//! ([`telemetry`], normal priority, every CPU) does all of that.
//!
//! Threads: the calling thread is the loop (the real-time setup applies to it alone); one
//! telemetry thread, started before the real-time setup.
//!
//! Time and shutdown are injected: the loop reads CLOCK_MONOTONIC through
//! `sys::clock::monotonic_ns` and stops when the `shutdown` flag is set (by SIGINT/SIGTERM
//! in the binary, by the test that runs it in a thread) or the optional duration has passed.

pub mod answers;
pub mod handover;
pub mod lag;
mod lock;
pub mod predict;
pub mod record;
mod telemetry;
mod tick;
pub mod verdict;
mod wake;

use crate::config::{Config, LoopMode, RtOptions};
use crate::contract::{
    LATENCY_COUNT, LatencySummary, TOPIC_JOG_COMMAND, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_OBSTACLES,
    TOPIC_POSE_COMMAND, TOPIC_STATUS, TOPIC_TWIST_COMMAND,
};
use crate::ipc::{self, Ipc, IpcError};
use crate::servo::step::{Inputs, Servo, StepCounters};
use crate::solver::fast::FastStats;
use crate::sys::clock::CycleTimer;
use crate::sys::clock::monotonic_ns;
use handover::{Handover, IoCounters, LoopSide, Summaries, TelemetrySide};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SemanticString as _;
use lock::InstanceLock;
use record::thread::{Recorder, RecorderMode};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use telemetry::{Telemetry, TelemetryOptions, log_summary, summary_of};
use tick::{LoopState, Ports};
use wake::{Wake, WakeSettings};

/// The histograms go to the telemetry thread at least this often, so the status's
/// percentiles are at most about this old.
const HANDOVER_NS: u64 = 100_000_000;
/// At exit, the telemetry thread gets this long to take the last interval and to finish
/// (its last file writes included); past that the daemon exits without its figures
/// rather than not at all.
const TELEMETRY_EXIT_TIMEOUT: Duration = Duration::from_millis(500);
/// At exit, the recorder gets this long to write what is left, close its file and write a
/// pending black box (the newest records that fit: `record::thread::EXIT_WRITE_BUDGET`).
const RECORDER_EXIT_TIMEOUT: Duration = record::thread::EXIT_TIMEOUT;

/// Options that are not part of the robot configuration.
#[derive(Clone, Debug)]
pub struct DaemonOptions {
    /// iceoryx2 prefix isolating this daemon and its clients (validated).
    pub prefix: Option<String>,
    /// Stop after this long (as on SIGTERM).
    pub duration: Option<Duration>,
    /// Interval of the periodic summary in the log and of the interval-log entries
    /// (None: only at exit).
    pub summary_interval: Option<Duration>,
    /// Write `.hgrm` files and an interval log here.
    pub histogram_dir: Option<PathBuf>,
    /// The interval log is rotated (to `servoloop.hlog.1`) when it reaches this size.
    pub histogram_log_max_bytes: u64,
    /// The flight recorder: every tick to files, or the black box (None: off).
    pub recorder: Option<RecorderMode>,
}

impl Default for DaemonOptions {
    fn default() -> Self {
        Self {
            prefix: None,
            duration: None,
            summary_interval: None,
            histogram_dir: None,
            histogram_log_max_bytes: crate::histograms::log::DEFAULT_LOG_MAX_BYTES,
            recorder: Some(RecorderMode::BlackBox {
                seconds: record::DEFAULT_BLACK_BOX_SECONDS,
                dir: record::default_black_box_dir(),
            }),
        }
    }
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
    #[error("starting the recorder thread: {0}")]
    Recorder(std::io::Error),
}

impl DaemonError {
    /// An I/O error of the histogram directory `dir`.
    fn histograms(dir: Option<&std::path::Path>) -> impl Fn(std::io::Error) -> Self + '_ {
        move |source| Self::Histograms {
            path: dir.map(|p| p.display().to_string()).unwrap_or_default(),
            source,
        }
    }

    /// Errors of the user's making (a second daemon, a real-time setup refused, a
    /// histogram directory that cannot be written in strict mode): the binary exits 2 for
    /// these, 1 for the others.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            Self::AlreadyRunning { .. } | Self::Realtime(_) | Self::Histograms { .. }
        )
    }
}

/// What a run did, for the final report and for tests.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub counters: StepCounters,
    pub io: IoCounters,
    pub missed_periods: u64,
    pub latency: [LatencySummary; LATENCY_COUNT],
    pub dead_nodes_cleaned: u64,
    /// Which tier of the fast solver answered how often (all zero with the reference
    /// solver): SVD answers are the slow ticks (docs/benchmarks.md).
    pub solver_tiers: FastStats,
}

/// A started daemon: every port, histogram and thread exists; [`Daemon::tick`] runs the
/// loop one wake-up at a time on the calling thread.
pub struct Daemon {
    ports: Ports,
    servo: Servo,
    /// A second servo that replays the previous tick's inputs while the predictive wait
    /// spins, so the step's code and the model are in cache when the sample arrives. Its
    /// outputs are dropped.
    warm: Servo,
    last_inputs: Inputs,
    state: LoopState,
    hist: LoopSide,
    summaries: Arc<Summaries>,
    wake: Wake,
    telemetry: Telemetry,
    recorder: Option<Recorder>,
    end_ns: Option<u64>,
    dead_nodes_cleaned: u64,
    // Dropped last: the services outlive nothing that uses them.
    _node: Node<Ipc>,
    _lock: InstanceLock,
}

/// The recorder thread and the loop's end of its ring, when `--record` or the black box
/// asks for one.
fn spawn_recorder(
    config: &Config,
    opts: &DaemonOptions,
    prefix: &str,
) -> Result<Option<(Recorder, record::RecordTx, RecorderMode)>, DaemonError> {
    Ok(match &opts.recorder {
        None => None,
        Some(mode) => {
            let (tx, rx) = record::rings(config.servo().rate_hz);
            let r = Recorder::spawn(
                rx,
                mode.clone(),
                crate::recording::run_metadata(config, prefix),
                config.robot().joint_names.clone(),
                config.servo().rate_hz,
            )
            .map_err(DaemonError::Recorder)?;
            Some((r, tx, mode.clone()))
        }
    })
}

/// Polling mode at SCHED_FIFO under the kernel's real-time throttling skips about 5% of
/// the samples: said once at start.
fn warn_of_throttling(config: &Config) {
    if config.servo().mode == LoopMode::Polling
        && config.realtime().fifo_priority.is_some()
        && let Some(us) = crate::sys::rt::rt_throttling_us()
    {
        tracing::warn!(
            "polling mode at SCHED_FIFO with the kernel's real-time throttling on \
             (kernel.sched_rt_runtime_us = {us}): a loop that never sleeps is stopped for \
             the rest of each second once it has run that long (about 5% of the samples \
             skipped); set it to -1 on a machine with a CPU for the loop, or use predictive \
             mode (docs/realtime.md)"
        );
    }
}

impl Daemon {
    /// Takes the instance lock, starts the telemetry thread, applies the real-time setup
    /// to the calling thread (which becomes the loop), opens every port.
    pub fn start(config: &Config, opts: &DaemonOptions) -> Result<Self, DaemonError> {
        let robot = config.robot().name.as_str();
        let icfg = ipc::iceoryx_config(opts.prefix.as_deref())?;
        let prefix = String::from_utf8_lossy(icfg.global.prefix.as_bytes()).into_owned();
        let lock = InstanceLock::acquire(&icfg, &prefix, robot)?;
        let start = monotonic_ns();
        let shared = Arc::new(Handover::new());
        let summaries = Arc::new(Summaries::default());
        let summary_interval_ns = opts.summary_interval.map(|d| (d.as_nanos() as u64).max(1));
        let handover_ns = summary_interval_ns.map_or(HANDOVER_NS, |i| i.min(HANDOVER_NS));
        let telemetry_opts = TelemetryOptions {
            base_ns: start,
            summary_interval_ns,
            histogram_dir: opts.histogram_dir.clone(),
            log_max_bytes: opts.histogram_log_max_bytes,
            strict_files: config.realtime().strict,
            poll: Duration::from_nanos((handover_ns / 4).clamp(500_000, 20_000_000)),
        };
        let hist_err = DaemonError::histograms(opts.histogram_dir.as_deref());
        // Before any thread starts, so every thread inherits the mask: SIGUSR1 stays
        // pending for the recorder and interrupts no wait of the loop.
        record::thread::block_dump_signal();
        // Before the real-time setup, so it inherits none of it.
        let telemetry = Telemetry::spawn(
            TelemetrySide::new(shared.clone()),
            summaries.clone(),
            telemetry_opts,
        )
        .map_err(hist_err)?;
        let recorder = spawn_recorder(config, opts, &prefix)?;
        let mut hist = LoopSide::new(shared);
        let (node, ports, listener, timer, cleaned) = match open(config, &icfg) {
            Ok(opened) => opened,
            Err(e) => {
                // Stop the telemetry thread before reporting the error.
                hist.hand_over_last(handover::Snapshot::default(), TELEMETRY_EXIT_TIMEOUT);
                let _ = telemetry.join(TELEMETRY_EXIT_TIMEOUT);
                if let Some((r, _, _)) = recorder {
                    let _ = r.finish(RECORDER_EXIT_TIMEOUT);
                }
                return Err(e);
            }
        };
        let mode = config.servo().mode;
        warn_of_throttling(config);
        let servo = Servo::new(config);
        let warm = servo.clone();
        let mut state = LoopState::new(config, servo.command_timeout_ns(), handover_ns, start);
        let recorder = recorder.map(|(r, tx, mode)| {
            state.record = Some(tx);
            state.record_failures = Some(r.shared().clone());
            state.recorder_state = match mode {
                RecorderMode::Files(_) => crate::contract::RECORDER_FILES,
                RecorderMode::BlackBox { .. } => crate::contract::RECORDER_BLACK_BOX,
            };
            r
        });
        let period_ns = (1e9 / config.servo().rate_hz).round() as u64;
        let state_timeout_ns = (config.servo().state_timeout * 1e9) as u64;
        tracing::info!(
            robot,
            rate_hz = config.servo().rate_hz,
            mode = mode.as_str(),
            prefix = %prefix,
            config = %config.source(),
            "servoloop daemon started"
        );
        let wake = WakeSettings {
            mode,
            phase_lock: config.servo().phase_lock,
            period_ns,
            // The schedule starts now, after the setup: from `start`, the setup's time
            // (mlockall, the ports: tens of milliseconds) counted as missed periods.
            start_ns: monotonic_ns(),
            state_timeout_ns,
            max_spin_ns: (config.servo().max_spin * 1e9) as u64,
        };
        Ok(Self {
            wake: Wake::new(&wake, listener, timer),
            warm,
            last_inputs: Inputs::default(),
            end_ns: opts.duration.map(|d| start.saturating_add(d.as_nanos() as u64)),
            ports,
            servo,
            state,
            hist,
            summaries,
            telemetry,
            recorder,
            dead_nodes_cleaned: cleaned.cleanups,
            _node: node,
            _lock: lock,
        })
    }

    /// Waits for the next wake-up and runs one tick. False when the loop should stop
    /// (`shutdown` set, or the duration over).
    pub fn tick(&mut self, shutdown: &AtomicBool) -> bool {
        if shutdown.load(Ordering::Relaxed) || self.end_ns.is_some_and(|e| monotonic_ns() >= e) {
            return false;
        }
        let latency = &mut self.hist.active().latency;
        let (warm, replay, ports) = (&mut self.warm, &self.last_inputs, &self.ports);
        let mut warm_up = || {
            let _ = std::hint::black_box(warm.step(replay, monotonic_ns()));
            // The command channels' receive path too (looking, not taking).
            let _ = std::hint::black_box(ports.twist.has_samples());
            let _ = std::hint::black_box(ports.jog.has_samples());
            let _ = std::hint::black_box(ports.pose.has_samples());
        };
        let Some(woke) = self.wake.wait(
            &self.ports,
            latency,
            &mut self.state.missed_periods,
            shutdown,
            &mut warm_up,
        ) else {
            return false;
        };
        self.last_inputs = tick::tick(
            &self.ports,
            &mut self.servo,
            &mut self.state,
            &mut self.hist,
            &self.summaries,
            woke,
        );
        let sample = self.last_inputs.joint_state.map(|s| (s.seq, s.stamp_ns));
        self.wake.observe(sample, &mut self.hist.active().latency);
        if let Some(a) = self.wake.anticipation() {
            let c = a.predictor.counts;
            self.state.wake.joint_state_period_s = a.predictor.period_ns().unwrap_or(0.0) * 1e-9;
            (
                self.state.wake.on_time,
                self.state.wake.early,
                self.state.wake.late,
            ) = (c.exact, c.early, c.late);
            let v = a.verdict();
            (self.state.wake.fallbacks, self.state.wake.as_triggered) = (v.fallbacks, v.as_triggered);
        }
        true
    }

    /// Ticks and status messages so far (for tests that count what the loop did).
    pub fn counts(&self) -> (u64, u64) {
        (self.servo.counters.ticks, self.state.status_messages())
    }

    /// Final zero command, the last interval to the telemetry thread, the final status
    /// with the final percentiles, the summary.
    pub fn finish(mut self) -> Result<RunSummary, DaemonError> {
        let final_rates = self.servo.final_rates(monotonic_ns());
        let _ = ipc::send(&self.ports.rates, final_rates);
        let _ = self.ports.rates_event.notify();
        let now = monotonic_ns();
        let handed = self
            .hist
            .hand_over_last(self.state.snapshot(&self.servo, now), TELEMETRY_EXIT_TIMEOUT);
        let joined = if handed {
            self.telemetry.join(TELEMETRY_EXIT_TIMEOUT)
        } else {
            Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                "the telemetry thread did not take the last interval",
            ))
        };
        let done = match joined {
            Ok(done) => done,
            Err(e) => {
                // The percentiles the status last carried are the best there are.
                tracing::warn!("{e}: exiting with the last published percentiles");
                let mut latency = [LatencySummary::default(); LATENCY_COUNT];
                self.summaries.load_into(&mut latency);
                telemetry::Final {
                    latency,
                    rotations: 0,
                }
            }
        };
        if let Some(r) = self.recorder.take() {
            let _ = r.finish(RECORDER_EXIT_TIMEOUT);
        }
        self.summaries.store(&done.latency);
        self.state
            .publish_status(&self.ports, &self.servo, &self.summaries, monotonic_ns());
        let mut summary = summary_of(&self.state.snapshot(&self.servo, now), done.latency);
        summary.dead_nodes_cleaned = self.dead_nodes_cleaned;
        log_summary("final", &summary);
        if done.rotations > 0 {
            tracing::info!(rotations = done.rotations, "the interval log was rotated");
        }
        Ok(summary)
    }
}

/// Runs the daemon until `shutdown` is set or `opts.duration` passes.
pub fn run(config: &Config, opts: &DaemonOptions, shutdown: &AtomicBool) -> Result<RunSummary, DaemonError> {
    let mut daemon = Daemon::start(config, opts)?;
    while daemon.tick(shutdown) {}
    daemon.finish()
}

/// The opened parts of a daemon: its node, its ports, the joint-state listener and the
/// phase lock's timer (where the mode needs them) and the number of dead nodes removed.
type Opened = (
    Node<Ipc>,
    Ports,
    Option<Listener<Ipc>>,
    Option<CycleTimer>,
    iceoryx2::node::CleanupState,
);

/// The real-time setup of the calling thread, the node (after removing dead nodes that
/// processes killed with SIGKILL left behind) and every port.
fn open(config: &Config, icfg: &iceoryx2::config::Config) -> Result<Opened, DaemonError> {
    realtime_setup(config.realtime())?;
    let robot = config.robot().name.as_str();
    let node = ipc::create_node(&format!("servoloop-daemon-{robot}"), icfg)?;
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        tracing::info!(
            cleaned = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "removed dead iceoryx2 nodes"
        );
    }
    let (ports, (listener, timer)) =
        open_ports(&node, robot, config.servo().mode, config.servo().phase_lock)?;
    Ok((node, ports, listener, timer, cleaned))
}

/// What the wake strategy waits on, where its mode needs it: the joint-state listener and
/// the cycle timer (predictive mode and the phase lock).
type WaitPorts = (Option<Listener<Ipc>>, Option<CycleTimer>);

/// Every port the loop uses, the joint-state listener in the modes that wait on its event
/// (triggered, predictive, the phase lock), and the cycle timer of predictive mode and the
/// phase lock.
fn open_ports(
    node: &Node<Ipc>,
    robot: &str,
    mode: LoopMode,
    phase_lock: bool,
) -> Result<(Ports, WaitPorts), DaemonError> {
    let ports = Ports {
        twist_service: ipc::latest_value_service(node, robot, TOPIC_TWIST_COMMAND)?,
        jog_service: ipc::latest_value_service(node, robot, TOPIC_JOG_COMMAND)?,
        pose_service: ipc::latest_value_service(node, robot, TOPIC_POSE_COMMAND)?,
        joint_state: ipc::subscriber(node, robot, TOPIC_JOINT_STATE)?,
        twist: ipc::subscriber(node, robot, TOPIC_TWIST_COMMAND)?,
        jog: ipc::subscriber(node, robot, TOPIC_JOG_COMMAND)?,
        pose: ipc::subscriber(node, robot, TOPIC_POSE_COMMAND)?,
        obstacles: ipc::subscriber(node, robot, TOPIC_OBSTACLES)?,
        rates: ipc::publisher(node, robot, TOPIC_JOINT_RATES)?,
        rates_event: ipc::notifier(node, robot, TOPIC_JOINT_RATES)?,
        status: ipc::publisher(node, robot, TOPIC_STATUS)?,
    };
    let phase_locked = mode == LoopMode::Clocked && phase_lock;
    let listener = match mode {
        LoopMode::Triggered | LoopMode::Predictive => Some(ipc::listener(node, robot, TOPIC_JOINT_STATE)?),
        LoopMode::Clocked if phase_locked => Some(ipc::listener(node, robot, TOPIC_JOINT_STATE)?),
        LoopMode::Clocked | LoopMode::Polling => None,
    };
    let timer = if phase_locked || mode == LoopMode::Predictive {
        Some(CycleTimer::new().map_err(|e| IpcError {
            what: "creating the wait's cycle timer (timerfd)".into(),
            detail: e.to_string(),
        })?)
    } else {
        None
    };
    Ok((ports, (listener, timer)))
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
