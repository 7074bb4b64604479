//! `servoloop run`: the fixed-rate loop around the pure [`Servo::step`].
//!
//! Per tick: wait (absolute deadline, or the joint-state event), drain every input keeping
//! the newest, step, publish JointRates and notify, record latencies, and every
//! `STATUS_PERIOD_NS` publish the status. Everything is created before the first tick;
//! the loop itself logs nothing in steady state, takes no locks of its own and allocates
//! nothing of its own (iceoryx2 0.10's `loan_uninit` allocates 48 bytes per sample: see
//! docs/realtime.md).
//!
//! Time and shutdown are injected: the loop reads CLOCK_MONOTONIC through `ipc::monotonic_ns`
//! and stops when the `shutdown` flag is set (by SIGINT/SIGTERM in the binary, by the test
//! that runs it in a thread) or the optional duration has passed.

pub mod histlog;
pub mod latency;

use crate::config::{Config, LoopMode};
use crate::contract::{
    CONTRACT_VERSION, JointJogCommand, JointRates, JointState, LATENCY_COMPUTE, LATENCY_COUNT,
    LATENCY_INPUT_AGE, LATENCY_TICK, LATENCY_WAKE, STATUS_PERIOD_NS, ServoStatus, TOPIC_JOG_COMMAND,
    TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_STATUS, TOPIC_TWIST_COMMAND, TwistCommand,
};
use crate::daemon::latency::{LATENCY_NAMES, LatencySet, format_summary};
use crate::ipc::{self, Ipc, IpcError, Pub, Sub};
use crate::servo::step::{Inputs, Servo, StepCounters};
use crate::sys::clock::{Ticker, monotonic_ns};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::SemanticString as _;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Options that are not part of the robot configuration.
#[derive(Clone, Debug, Default)]
pub struct DaemonOptions {
    /// iceoryx2 prefix isolating this daemon and its clients (validated).
    pub prefix: Option<String>,
    /// Stop after this long (as on SIGTERM).
    pub duration: Option<Duration>,
    /// Interval of the periodic summary through tracing (None: only at exit).
    pub summary_interval: Option<Duration>,
    /// Real-time setup (from the config, with command-line overrides).
    pub realtime: crate::sys::rt::RtOptions,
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

/// What a run did, for the final report and for tests.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub counters: StepCounters,
    pub missed_periods: u64,
    pub latency: [crate::contract::LatencySummary; LATENCY_COUNT],
    pub dead_nodes_cleaned: u64,
    /// Which tier of the fast solver answered how often (all zero with the reference
    /// solver): SVD answers are the ticks that cost microseconds instead of ~250 ns.
    pub solver_tiers: crate::solver::fast::FastStats,
}

/// Set by the binary's SIGINT/SIGTERM handler.
pub static SHUTDOWN: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Installs SIGINT and SIGTERM handlers that set [`SHUTDOWN`].
pub fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe. No
    // SA_RESTART: a blocking wait returns EINTR and the loop sees the flag at once.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_signal as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
}

/// One daemon per robot and prefix: an exclusive `flock` on a file under the iceoryx2
/// root path. The kernel drops it when the process dies, even by SIGKILL, so a restart
/// after a crash is never blocked by a stale lock.
struct InstanceLock {
    _file: std::fs::File,
}

impl InstanceLock {
    fn acquire(cfg: &iceoryx2::config::Config, prefix: &str, robot: &str) -> Result<Self, DaemonError> {
        let root = String::from_utf8_lossy(cfg.global.root_path().as_bytes()).into_owned();
        let dir = PathBuf::from(&root);
        let path = dir.join(format!("{prefix}servoloop_{robot}.lock"));
        let shown = path.display().to_string();
        let lock_err = |source| DaemonError::Lock {
            path: shown.clone(),
            source,
        };
        std::fs::create_dir_all(&dir).map_err(lock_err)?;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(lock_err)?;
        // SAFETY: flock on a descriptor we own.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let pid = std::fs::read_to_string(&path)
                .unwrap_or_default()
                .trim()
                .to_string();
            return Err(DaemonError::AlreadyRunning {
                robot: robot.to_string(),
                pid: if pid.is_empty() { "unknown".into() } else { pid },
                lock: shown,
            });
        }
        let _ = file.set_len(0);
        let _ = std::io::Write::write_all(&mut &file, std::process::id().to_string().as_bytes());
        Ok(Self { _file: file })
    }
}

/// Every port the loop uses, created before the first tick.
struct Ports {
    joint_state: Sub<JointState>,
    twist: Sub<TwistCommand>,
    jog: Sub<JointJogCommand>,
    rates: Pub<JointRates>,
    rates_event: Notifier<Ipc>,
    status: Pub<ServoStatus>,
    /// Only in triggered mode.
    joint_state_event: Option<Listener<Ipc>>,
}

/// Runs the daemon until `shutdown` is set or `opts.duration` passes.
pub fn run(config: &Config, opts: &DaemonOptions, shutdown: &AtomicBool) -> Result<RunSummary, DaemonError> {
    let robot = config.robot.name.as_str();
    let icfg = ipc::iceoryx_config(opts.prefix.as_deref())?;
    let prefix = String::from_utf8_lossy(icfg.global.prefix.as_bytes()).into_owned();
    let _lock = InstanceLock::acquire(&icfg, &prefix, robot)?;
    // Before any port exists: MCL_FUTURE then also locks the shared-memory mappings.
    let rt = crate::sys::rt::apply(&opts.realtime)?;
    tracing::info!("real-time setup: {}", rt.summary());
    for e in &rt.failed {
        tracing::warn!("{e} (continuing; --strict-rt makes this fatal)");
    }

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
    let mode = config.servo.mode;
    let ports = Ports {
        joint_state: ipc::subscriber(&node, robot, TOPIC_JOINT_STATE)?,
        twist: ipc::subscriber(&node, robot, TOPIC_TWIST_COMMAND)?,
        jog: ipc::subscriber(&node, robot, TOPIC_JOG_COMMAND)?,
        rates: ipc::publisher(&node, robot, TOPIC_JOINT_RATES)?,
        rates_event: ipc::notifier(&node, robot, TOPIC_JOINT_RATES)?,
        status: ipc::publisher(&node, robot, TOPIC_STATUS)?,
        joint_state_event: match mode {
            LoopMode::Triggered => Some(ipc::listener(&node, robot, TOPIC_JOINT_STATE)?),
            LoopMode::Clocked | LoopMode::Polling => None,
        },
    };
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
        Some(dir) => {
            Some(crate::daemon::histlog::Exporter::start(dir, &LATENCY_NAMES, start).map_err(hist_err)?)
        }
        None => None,
    };
    let mut loop_state = LoopState::new(config, opts);
    loop_state.interval_start_ns = start;
    tracing::info!(
        robot,
        rate_hz = config.servo.rate_hz,
        mode = mode.as_str(),
        prefix = %prefix,
        config = %config.source,
        "servoloop daemon started"
    );

    let end = opts.duration.map(|d| start.saturating_add(d.as_nanos() as u64));
    let mut ticker = Ticker::new((1e9 / config.servo.rate_hz).round() as u64, start);
    let state_timeout_ns = (config.servo.state_timeout * 1e9) as u64;

    while !shutdown.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        let wake = match (&ports.joint_state_event, mode) {
            (None, LoopMode::Polling) => {
                // Busy-poll the joint-state buffer (one core, lowest latency), with the same
                // watchdog deadline as the triggered mode.
                let deadline = monotonic_ns() + state_timeout_ns.max(1_000_000);
                loop {
                    if shutdown.load(Ordering::Relaxed)
                        || ports.joint_state.has_samples().unwrap_or(false)
                        || monotonic_ns() >= deadline
                    {
                        break;
                    }
                    std::hint::spin_loop();
                }
                if shutdown.load(Ordering::Relaxed) {
                    break;
                }
                monotonic_ns()
            }
            (None, _) => {
                let tick = ticker.wait();
                if shutdown.load(Ordering::Relaxed) {
                    break;
                }
                latency.record(LATENCY_WAKE, tick.wake_ns.saturating_sub(tick.scheduled_ns));
                loop_state.missed_periods += tick.missed;
                tick.wake_ns
            }
            (Some(listener), _) => {
                // Wake on a joint-state event, or at the watchdog deadline so staleness is
                // still published when samples stop.
                let _ = listener.timed_wait(|_| {}, Duration::from_nanos(state_timeout_ns.max(1_000_000)));
                if shutdown.load(Ordering::Relaxed) {
                    break;
                }
                monotonic_ns()
            }
        };
        tick(
            &ports,
            &mut servo,
            &mut latency,
            &mut loop_state,
            wake,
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

fn log_summary(label: &str, s: &RunSummary) {
    let c = &s.counters;
    tracing::info!(
        ticks = c.ticks,
        missed_periods = s.missed_periods,
        rejected_joint_state = c.rejected_joint_state,
        rejected_twist = c.rejected_twist,
        rejected_jog = c.rejected_jog,
        status_changes = c.status_changes,
        publisher_restarts = c.publisher_restarts,
        fast_solver_predicted = s.solver_tiers.predicted,
        fast_solver_iterated = s.solver_tiers.iterated,
        fast_solver_svd = s.solver_tiers.svd,
        "{label} summary"
    );
    for (name, l) in LATENCY_NAMES.iter().zip(s.latency.iter()) {
        if l.count > 0 {
            tracing::info!("{label} {}", format_summary(name, l));
        }
    }
}

/// The loop's own bookkeeping beside the servo state.
struct LoopState {
    missed_periods: u64,
    status_seq: u64,
    next_status_ns: u64,
    /// The status carries one freshly computed latency summary per message, round-robin,
    /// so the O(buckets) percentile walk costs one histogram per 20 ms, not four per tick.
    latency_cache: [crate::contract::LatencySummary; LATENCY_COUNT],
    next_latency: usize,
    summary_interval_ns: Option<u64>,
    next_summary_ns: u64,
    /// Rejections already reported in the log; the first per channel is logged at once, the
    /// rest only as counts in the periodic summary.
    logged_first_reject: [bool; 3],
    /// Start of the current histogram interval (ns).
    interval_start_ns: u64,
    mode: LoopMode,
    rate_hz: f64,
    dof: u32,
}

impl LoopState {
    fn new(config: &Config, opts: &DaemonOptions) -> Self {
        let summary_interval_ns = opts.summary_interval.map(|d| d.as_nanos() as u64);
        Self {
            missed_periods: 0,
            status_seq: 0,
            next_status_ns: 0,
            latency_cache: Default::default(),
            next_latency: 0,
            summary_interval_ns,
            next_summary_ns: monotonic_ns() + summary_interval_ns.unwrap_or(u64::MAX / 2),
            logged_first_reject: [false; 3],
            interval_start_ns: 0,
            mode: config.servo.mode,
            rate_hz: config.servo.rate_hz,
            dof: config.robot.dof() as u32,
        }
    }

    fn publish_status(&mut self, ports: &Ports, servo: &Servo, latency: &LatencySet, now: u64, all: bool) {
        if all {
            for i in 0..LATENCY_COUNT {
                self.latency_cache[i] = latency.summary(i);
            }
        } else {
            self.latency_cache[self.next_latency] = latency.summary(self.next_latency);
            self.next_latency = (self.next_latency + 1) % LATENCY_COUNT;
        }
        self.status_seq += 1;
        let c = &servo.counters;
        let last = servo.last_output();
        let (reject_channel, reject_reason) =
            servo.last_reject.map(|(ch, r)| (ch, r as u32)).unwrap_or((0, 0));
        let status = ServoStatus {
            seq: self.status_seq,
            stamp_ns: now,
            contract_version: CONTRACT_VERSION,
            status: last.status,
            flags: last.flags,
            dof: self.dof,
            mode: match self.mode {
                LoopMode::Clocked => 0,
                LoopMode::Triggered => 1,
                LoopMode::Polling => 2,
            },
            last_reject_reason: reject_reason,
            last_reject_channel: reject_channel,
            reserved: 0,
            rate_hz: self.rate_hz,
            ticks: c.ticks,
            missed_periods: self.missed_periods,
            rejected_joint_state: c.rejected_joint_state,
            rejected_twist: c.rejected_twist,
            rejected_jog: c.rejected_jog,
            status_changes: c.status_changes,
            publisher_restarts: c.publisher_restarts,
            last_joint_state_seq: last.joint_state_seq,
            last_command_seq: last.command_seq,
            sigma_min: last.sigma_min,
            damping: last.damping,
            scale: last.scale,
            latency: self.latency_cache,
        };
        let _ = ipc::send(&ports.status, status);
    }
}

/// One tick after the wake-up at `wake` (ns).
fn tick(
    ports: &Ports,
    servo: &mut Servo,
    latency: &mut LatencySet,
    ls: &mut LoopState,
    wake: u64,
    exporter: Option<&mut crate::daemon::histlog::Exporter>,
) {
    if let Some(l) = &ports.joint_state_event {
        // Consume the notifications so the next wait blocks (we answer the newest sample).
        let _ = l.try_wait(|_| {});
    }
    let (joint_state, e1) = ipc::receive_newest(&ports.joint_state);
    let (twist, e2) = ipc::receive_newest(&ports.twist);
    let (jog, e3) = ipc::receive_newest(&ports.jog);
    let inputs = Inputs {
        joint_state,
        twist,
        jog,
    };
    let t_in = monotonic_ns();
    let out = servo.step(&inputs, wake);
    let t_out = monotonic_ns();
    let _ = ipc::send(&ports.rates, out.rates);
    let _ = ports.rates_event.notify();
    let t_sent = monotonic_ns();

    latency.record(LATENCY_COMPUTE, t_out - t_in);
    latency.record(LATENCY_TICK, t_sent.saturating_sub(wake));
    if out.rates.joint_state_stamp_ns != 0 {
        latency.record(
            LATENCY_INPUT_AGE,
            t_sent.saturating_sub(out.rates.joint_state_stamp_ns),
        );
    }

    // Rare events only: nothing below fires in steady state.
    if out.restart_seen {
        tracing::info!(
            seq = out.rates.joint_state_seq,
            "an input's seq went backwards: publisher restarted"
        );
    }
    if let Some((channel, reason)) = out.rejected {
        let idx = (channel as usize).saturating_sub(1).min(2);
        if !ls.logged_first_reject[idx] {
            ls.logged_first_reject[idx] = true;
            tracing::warn!(channel, %reason, "rejected an input message (further ones are only counted)");
        }
    }
    for e in [e1, e2, e3].into_iter().filter_map(Result::err) {
        tracing::debug!(%e, "receive failed");
    }
    if t_sent >= ls.next_status_ns {
        ls.next_status_ns = t_sent + STATUS_PERIOD_NS;
        ls.publish_status(ports, servo, latency, t_sent, false);
    }
    if let Some(interval) = ls.summary_interval_ns
        && t_sent >= ls.next_summary_ns
    {
        ls.next_summary_ns = t_sent + interval;
        if let (Some(e), Some(hist)) = (exporter, latency.interval.as_mut()) {
            // Hands the interval to the writer thread without waiting; the copy is
            // allocation-free. Then the interval starts over either way.
            e.offer(hist, ls.interval_start_ns, t_sent);
            for h in hist.iter_mut() {
                h.reset();
            }
            ls.interval_start_ns = t_sent;
        }
        let summary = RunSummary {
            counters: servo.counters,
            missed_periods: ls.missed_periods,
            latency: ls.latency_cache,
            dead_nodes_cleaned: 0,
            solver_tiers: servo.fast.stats,
        };
        log_summary("periodic", &summary);
    }
}
