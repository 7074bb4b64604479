//! `servoloop bench`: the whole loop measured against the machine's own floor, in one run.
//!
//! 1. [`baselines`], each with the loop's wake-up mechanism and payload size: a bare timer
//!    loop (the wake-latency floor, what cyclictest measures); a bare iceoryx2 ping-pong
//!    between two processes (the transport floor); a UDP loopback ping-pong (what
//!    external-guidance interfaces of robot controllers use).
//! 2. The servo: `servoloop run` and `servoloop sim` as separate processes (children of
//!    this binary, `tools::child`). What it reads back from them is documented in
//!    docs/benchmarks.md ("What bench reads from its children"): the daemon's status
//!    service (the contract), its `--histogram-dir` interval log `servoloop.hlog`, and the
//!    simulator's `--summary-json` line (`tools::sim::SimSummary`) and `round_trip.hgrm`.
//! 3. One table (text or JSON), `.hgrm` files, and an SVG plot ([`plot`]) of the
//!    percentile distributions on log scales.

#[cfg(any(feature = "egm", feature = "rsi"))]
pub mod adapters;
mod arms;
mod baselines;
#[cfg(feature = "zenoh")]
pub mod bridge;
#[cfg(feature = "zenoh")]
pub mod bridge_ros2;
mod load;
mod modes;
#[cfg(feature = "zenoh")]
mod pacing;
mod plot;
mod table;

pub use table::{answers_line, idle_state_line};

pub use baselines::{pong_iceoryx, pong_udp, relay_udp, timer_floor, udp_pingpong};

use crate::cli::args::BenchArgs;
use crate::config::{Config, ConfigSource, LoopMode};
use crate::contract::{LatencySummary, ServoStatus};
use crate::histograms::latency::{LATENCY_NAMES, new_histogram, summarize};
use crate::histograms::log::{NS_PER_US, read_interval_log, write_hgrm};
use crate::ipc::IpcError;
use crate::tools::sim::{AnswerTally, SimSummary};
use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub duration: Duration,
    pub rate_hz: f64,
    pub mode: LoopMode,
    /// Clocked mode with the phase lock.
    pub phase_lock: bool,
    /// The simulator's spin for each answer (us) as given; none: per mode
    /// ([`modes::sim_spin_us`]).
    pub sim_spin_us: Option<u64>,
    /// `--all-modes`: every mode after the main run, against the same floors.
    pub all_modes: bool,
    /// The simulator's busy-wait before each publication (us).
    pub sim_cycle_spin_us: u64,
    pub daemon_cpu: Option<usize>,
    pub sim_cpu: Option<usize>,
    pub fifo_priority: Option<i64>,
    /// The daemon's effective SCHED_FIFO priority (the configuration's, after the
    /// overrides): the timer floor and the pong side of the baselines run at it.
    pub daemon_fifo: Option<i64>,
    /// The simulator's and the baselines' ping side's SCHED_FIFO priority.
    pub sim_fifo: Option<i64>,
    /// Busy threads per CPU for the whole run, and whether they stream through memory.
    pub load: usize,
    pub load_memory: bool,
    /// Daemon and simulator pairs run at once.
    pub arms: u32,
    pub out_dir: PathBuf,
    /// Passed to the children.
    pub source: ConfigSource,
    pub robot: String,
    /// The daemon's `realtime.cpu_dma_latency_us`: the bench holds the same request for its
    /// whole run, so that the baselines and the servo see the same machine state.
    pub cpu_dma_latency_us: Option<u32>,
}

impl BenchOptions {
    /// From the command line; `config` is the configuration with the bench's overrides,
    /// already validated (so a bad value never reaches a child).
    pub fn new(a: &BenchArgs, source: &ConfigSource, config: &Config) -> Self {
        Self {
            duration: Duration::from_secs_f64(a.duration),
            rate_hz: a.rate,
            mode: a.mode,
            phase_lock: config.servo().phase_lock,
            sim_cycle_spin_us: a.sim_cycle_spin_us,
            sim_spin_us: a.sim_spin_us,
            all_modes: a.all_modes,
            daemon_cpu: a.cpu,
            sim_cpu: a.sim_cpu,
            fifo_priority: a.fifo_priority,
            daemon_fifo: config.realtime().fifo_priority.map(i64::from),
            // A controller's co-process beside other work is a real-time task too.
            sim_fifo: a
                .sim_fifo_priority
                .or((a.load > 0).then_some(SIM_FIFO_UNDER_LOAD))
                .filter(|p| *p > 0),
            load: a.load,
            load_memory: a.load_memory,
            arms: a.arms,
            out_dir: a.out.clone(),
            source: source.clone(),
            robot: config.robot().name.clone(),
            cpu_dma_latency_us: config.realtime().cpu_dma_latency_us,
        }
    }
}

impl BenchOptions {
    /// Just enough to measure one ping-pong floor (`demo`): the loop's rate, the
    /// daemon's priority, everything else as a bench without options.
    pub fn floor_only(rate_hz: f64, duration: Duration, daemon_fifo: Option<i64>) -> Self {
        Self {
            duration,
            rate_hz,
            mode: LoopMode::Triggered,
            phase_lock: false,
            sim_spin_us: None,
            all_modes: false,
            sim_cycle_spin_us: 0,
            daemon_cpu: None,
            sim_cpu: None,
            fifo_priority: None,
            daemon_fifo,
            sim_fifo: None,
            load: 0,
            load_memory: false,
            arms: 1,
            out_dir: PathBuf::new(),
            source: ConfigSource::default(),
            robot: String::new(),
            cpu_dma_latency_us: None,
        }
    }
}

/// The iceoryx2 ping-pong floor alone (event wake-ups, or both sides busy-polling) on
/// `prefix`: what `demo` prints its round trip beside.
pub fn pingpong_floor(
    opts: &BenchOptions,
    prefix: &str,
    polling: bool,
) -> Result<LatencySummary, BenchError> {
    let (h, _) = baselines::iceoryx_pingpong(opts, prefix, polling)?;
    Ok(summarize(&h))
}

/// The simulator's SCHED_FIFO priority under `--load` unless given: below the daemon's
/// shipped 80, above every normal task.
pub const SIM_FIFO_UNDER_LOAD: i64 = 70;

/// `servoloop bench-pong`: the far end of one baseline (Zenoh, a UDP relay into the
/// robot's services, UDP, or iceoryx2) until `shutdown`.
pub fn pong(
    a: &crate::cli::args::BenchPongArgs,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<(), BenchError> {
    let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions::tool_fifo(a.cpu, a.fifo_priority));
    if let Some(endpoint) = &a.zenoh {
        #[cfg(feature = "zenoh")]
        return bridge::pong_zenoh(endpoint, shutdown);
        #[cfg(not(feature = "zenoh"))]
        return Err(BenchError::Failed(format!(
            "bench-pong --zenoh {endpoint}: this build has no Zenoh (build with --features zenoh)"
        )));
    }
    let prefix = a.iceoryx_prefix.as_deref();
    match (a.udp, &a.relay) {
        (Some(port), Some(robot)) => relay_udp(port, prefix, robot, shutdown),
        (Some(port), None) => pong_udp(port, shutdown),
        (None, _) => pong_iceoryx(prefix.unwrap_or("slbenchpong_"), a.polling, shutdown),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{0}")]
    Failed(String),
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Ratio {
    pub baseline: String,
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct BenchReport {
    pub mode: LoopMode,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub metrics: BTreeMap<String, LatencySummary>,
    pub baselines: BTreeMap<String, LatencySummary>,
    /// Each metric against the baseline that bounds it (p50, p99, p99.9 and max ratios).
    pub ratios: BTreeMap<String, Ratio>,
    /// Daemon CPU time (user + system) per tick (ns).
    pub daemon_cpu_ns_per_tick: f64,
    /// CPU use as a fraction of one core (user + system time over wall time): `daemon`
    /// and `simulator` over the servo run's steady part, and each baseline's two sides
    /// (`<baseline>.ping`, `<baseline>.pong`).
    pub cpu: BTreeMap<String, f64>,
    pub phase_lock: bool,
    pub missed_periods: u64,
    /// Periods the bare timer loop missed in the same time: the machine's own share.
    pub timer_missed_periods: u64,
    pub ticks: u64,
    /// Joint states the simulator published (at `rate_hz` for `duration_s`, if it kept up).
    pub sim_published: u64,
    /// What the controller felt: each sample from the servo's first answer on, answered
    /// before the next sample, after it, or never (the simulator's count).
    pub answers: AnswerTally,
    /// The same from the daemon's side (its status counters, contract v8): samples
    /// answered, answered after the next was due, never answered (gaps in the seqs it saw);
    /// and predictive mode's fallbacks to the event wait.
    pub daemon_answers: DaemonAnswers,
    /// `--load`: busy threads in all (per CPU times CPUs), and whether they hog memory.
    pub load_threads: usize,
    pub load_memory: bool,
    /// The SCHED_FIFO priorities of the daemon and of the simulator (none: normal).
    pub daemon_fifo: Option<i64>,
    pub sim_fifo: Option<i64>,
    /// `--arms N` (N > 1): each arm, run all at once after the single arm of the table.
    pub arms: Vec<arms::ArmReport>,
    /// `--all-modes`: every mode, one after the other, against the floors of this run.
    pub modes: Vec<modes::ModeReport>,
    /// The idle-state exit latency limit (us) in force during the whole run (the bench's
    /// own request, `BenchOptions::cpu_dma_latency_us`), or `None` if none was held.
    pub cpu_dma_latency_us: Option<u32>,
    pub files: Vec<String>,
}

/// The daemon's answer counters, from its last status.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct DaemonAnswers {
    pub answered: u64,
    pub late: u64,
    pub skipped: u64,
    pub wake_fallbacks: u64,
    pub wake_state: u32,
}

impl DaemonAnswers {
    pub fn of(s: &ServoStatus) -> Self {
        Self {
            answered: s.samples_answered,
            late: s.samples_answered_late,
            skipped: s.samples_skipped,
            wake_fallbacks: s.wake_fallbacks,
            wake_state: s.wake_state,
        }
    }
}

/// A percentile curve for the plot: (quantile, value in us).
type Curve = (String, Vec<(f64, f64)>);

/// A child's CPU time so far (ns).
pub(super) fn cpu_ns(pid: u32) -> Option<u64> {
    crate::sys::cputime::cpu_time_ns(pid, None)
}

fn curve(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    h.iter_quantiles(5)
        .map(|v| (v.quantile_iterated_to(), v.value_iterated_to() as f64 / NS_PER_US))
        .collect()
}

/// Percentile curve from a `.hgrm` file.
fn curve_from_hgrm(text: &str) -> Vec<(f64, f64)> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            let v: f64 = it.next()?.parse().ok()?;
            let q: f64 = it.next()?.parse().ok()?;
            Some((q, v))
        })
        .collect()
}

/// A run under way: the report filled in as measurements arrive, and the plot's curves.
struct Bench<'a> {
    opts: &'a BenchOptions,
    report: BenchReport,
    curves: Vec<Curve>,
}

impl Bench<'_> {
    /// Records a baseline: its `.hgrm` file, its row and its curve.
    fn baseline(&mut self, key: &str, label: &str, h: &Histogram<u64>) -> Result<(), BenchError> {
        let path = self.opts.out_dir.join(format!("baseline_{key}.hgrm"));
        let mut f = std::fs::File::create(&path)?;
        write_hgrm(&mut f, h, NS_PER_US)?;
        self.report.files.push(path.display().to_string());
        self.report.baselines.insert(key.into(), summarize(h));
        self.curves.push((format!("baseline: {label}"), curve(h)));
        Ok(())
    }

    fn baselines(&mut self, prefix: &str) -> Result<(), BenchError> {
        let (d, cpu, rate) = (self.opts.duration, self.opts.daemon_cpu, self.opts.rate_hz);
        let fifo = self.opts.daemon_fifo;
        let floor = std::thread::spawn(move || {
            // The daemon's wake-up: its CPU and priority.
            let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions::tool_fifo(cpu, fifo));
            timer_floor(rate, d)
        })
        .join()
        .map_err(|_| BenchError::Failed("timer floor thread panicked".into()))?;
        let (floor, missed) = floor;
        self.report.timer_missed_periods = missed;
        self.baseline("timer", "timer loop (wake)", &floor)?;
        // Both transport floors, whatever the mode: the event wake-up and busy polling.
        let (ev, cpu) = baselines::iceoryx_pingpong(self.opts, prefix, false)?;
        self.baseline("iceoryx2_pingpong", "iceoryx2 event ping-pong", &ev)?;
        self.cpu("iceoryx2_pingpong", cpu);
        let (poll, cpu) = baselines::iceoryx_pingpong(self.opts, prefix, true)?;
        self.baseline("iceoryx2_busy_poll", "iceoryx2 busy-poll ping-pong", &poll)?;
        self.cpu("iceoryx2_busy_poll", cpu);
        let (udp, cpu) = baselines::udp_pingpong(self.opts)?;
        self.baseline("udp_pingpong", "UDP ping-pong", &udp)?;
        self.cpu("udp_pingpong", cpu);
        Ok(())
    }

    fn cpu(&mut self, key: &str, (ping, pong): (f64, f64)) {
        self.report.cpu.insert(format!("{key}.ping"), ping);
        self.report.cpu.insert(format!("{key}.pong"), pong);
    }

    /// Runs one arm (daemon and simulator) for the duration; returns the simulator's
    /// summary.
    fn servo(&mut self, prefix: &str) -> Result<SimSummary, BenchError> {
        let arm = arms::Arm {
            robot: None,
            dir: self.opts.out_dir.clone(),
        };
        let mut out = arms::run(self.opts, prefix, &[arm])?;
        let a = out.pop().ok_or_else(|| BenchError::Failed("no arm ran".into()))?;
        if let Some(c) = a.sim_cpu {
            self.report.cpu.insert("simulator".into(), c);
        }
        if let Some(c) = a.daemon_cpu {
            self.report.cpu.insert("daemon".into(), c);
        }
        if let Some(s) = a.last_status {
            self.report.ticks = s.ticks;
            self.report.missed_periods = s.missed_periods;
            self.report.daemon_answers = DaemonAnswers::of(&s);
        }
        self.report.daemon_cpu_ns_per_tick = a.cpu_ns_per_tick;
        Ok(a.sim)
    }

    /// `--arms N` (N > 1): N arms at once, after the single one, each against it.
    fn several_arms(&mut self, prefix: &str) -> Result<(), BenchError> {
        let n = self.opts.arms;
        let names: Vec<String> = (1..=n).map(|i| format!("arm{i}")).collect();
        let list: Vec<arms::Arm> = names
            .iter()
            .map(|name| arms::Arm {
                robot: Some(name.clone()),
                dir: self.opts.out_dir.join(name),
            })
            .collect();
        let outcomes = arms::run(self.opts, prefix, &list)?;
        let single = self.report.metrics.get("round_trip").copied().unwrap_or_default();
        self.report.arms = names
            .iter()
            .zip(&outcomes)
            .map(|(name, a)| arms::ArmReport {
                robot: name.clone(),
                figures: arms::ArmFigures::of(a, &single),
            })
            .collect();
        Ok(())
    }

    /// The daemon's interval log, read back and summed per tag; the simulator's summary.
    fn read_back(&mut self, sim: SimSummary) -> Result<(), BenchError> {
        let (ddir, sdir) = (self.opts.out_dir.join("daemon"), self.opts.out_dir.join("sim"));
        let log = std::fs::read(ddir.join("servoloop.hlog"))?;
        let mut sums: Vec<Histogram<u64>> = LATENCY_NAMES.iter().map(|_| new_histogram()).collect();
        for (tag, _, h) in read_interval_log(&log).map_err(BenchError::Failed)? {
            if let Some(i) = LATENCY_NAMES.iter().position(|n| *n == tag) {
                let _ = sums[i].add(&h);
            }
        }
        for (name, h) in LATENCY_NAMES.iter().zip(sums.iter()) {
            if !h.is_empty() {
                self.report.metrics.insert(name.to_string(), summarize(h));
            }
        }
        if self.opts.mode == LoopMode::Clocked {
            self.curves.push(("servo: wake".into(), curve(&sums[0])));
        }
        self.curves.push(("servo: tick".into(), curve(&sums[2])));
        let files = &mut self.report.files;
        files.push(ddir.join("servoloop.hlog").display().to_string());
        files.extend(
            LATENCY_NAMES
                .iter()
                .map(|n| ddir.join(format!("{n}.hgrm")).display().to_string()),
        );
        self.report.metrics.insert("round_trip".into(), sim.round_trip);
        self.report.sim_published = sim.published;
        self.report.answers = sim.answers;
        let rt_file = sdir.join("round_trip.hgrm");
        let rt_curve = curve_from_hgrm(&std::fs::read_to_string(&rt_file)?);
        self.curves.push(("servo: round trip (sim)".into(), rt_curve));
        self.report.files.push(rt_file.display().to_string());
        Ok(())
    }

    /// Wake against the bare timer (clocked), the round trip against the bare iceoryx2
    /// ping-pong and against UDP.
    fn ratios(&mut self) {
        let ratio = |m: &LatencySummary, b: &LatencySummary, name: &str| Ratio {
            baseline: name.into(),
            p50: m.p50_ns as f64 / b.p50_ns.max(1) as f64,
            p99: m.p99_ns as f64 / b.p99_ns.max(1) as f64,
            p999: m.p999_ns as f64 / b.p999_ns.max(1) as f64,
            max: m.max_ns as f64 / b.max_ns.max(1) as f64,
        };
        let pairs: &[(&str, &str, &str)] = &[
            ("wake", "wake", "timer"),
            ("round_trip", "round_trip", "iceoryx2_pingpong"),
            ("round_trip_vs_busy_poll", "round_trip", "iceoryx2_busy_poll"),
            ("input_age", "input_age", "iceoryx2_pingpong"),
            ("round_trip_vs_udp", "round_trip", "udp_pingpong"),
        ];
        let r = &mut self.report;
        for (key, m, b) in pairs {
            if let (Some(mr), Some(br)) = (r.metrics.get(*m), r.baselines.get(*b)) {
                r.ratios.insert(key.to_string(), ratio(mr, br, b));
            }
        }
    }
}

/// Runs the whole benchmark.
/// Holds the daemon's idle-state request in this process for the whole bench (the
/// baselines run before and after the daemon): what was held, if anything.
/// A table of round trips (us), one row per entry: count, p50, p99, p99.9, max, and a
/// last column `extra_name` whose value `extra` gives per row (`bench --bridge`,
/// `bench --interface`).
pub fn round_trip_table(
    f: &mut std::fmt::Formatter<'_>,
    rows: &std::collections::BTreeMap<String, crate::contract::LatencySummary>,
    extra_name: &str,
    extra: impl Fn(&str) -> String,
) -> std::fmt::Result {
    writeln!(
        f,
        "{:<20} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "round trip", "count", "p50", "p99", "p99.9", "max", extra_name
    )?;
    for (name, s) in rows {
        let [p50, p99, p999, max] = s.percentiles_us();
        writeln!(
            f,
            "{name:<20} {:>8} {p50:>9.1} {p99:>9.1} {p999:>9.1} {max:>9.1} {:>9}",
            s.count,
            extra(name)
        )?;
    }
    Ok(())
}

pub fn hold_machine_state(opts: &BenchOptions) -> Option<u32> {
    let us = opts.cpu_dma_latency_us?;
    match crate::sys::rt::hold_cpu_dma_latency(us) {
        Ok(held) => Some(held),
        Err(e) => {
            tracing::warn!("the baselines run without the daemon's idle-state request: {e}");
            None
        }
    }
}

pub fn run(opts: &BenchOptions) -> Result<BenchReport, BenchError> {
    std::fs::create_dir_all(&opts.out_dir)?;
    let cpu_dma_latency_us = hold_machine_state(opts);
    let prefix = format!("slbench{}_", std::process::id());
    let mut bench = Bench {
        opts,
        report: BenchReport {
            mode: opts.mode,
            phase_lock: opts.phase_lock,
            rate_hz: opts.rate_hz,
            duration_s: opts.duration.as_secs_f64(),
            cpu_dma_latency_us,
            daemon_fifo: opts.daemon_fifo,
            sim_fifo: opts.sim_fifo,
            ..Default::default()
        },
        curves: Vec::new(),
    };
    // The load runs from before the first baseline to after the last arm.
    let load = load::Load::start(opts.load, opts.load_memory)?;
    bench.report.load_threads = load.threads();
    bench.report.load_memory = opts.load_memory;
    let result = bench
        .baselines(&prefix)
        .and_then(|()| bench.servo(&prefix))
        .and_then(|sim| bench.read_back(sim))
        .and_then(|()| {
            if opts.arms > 1 {
                bench.several_arms(&prefix)
            } else {
                Ok(())
            }
        })
        .and_then(|()| {
            if opts.all_modes {
                modes::run(opts, &prefix, &mut bench.report)
            } else {
                Ok(())
            }
        });
    load.stop();
    crate::ipc::remove_prefix_files(&prefix);
    result?;
    bench.ratios();
    let plot = opts.out_dir.join("latency.svg");
    let cpu: Vec<String> = bench
        .report
        .cpu
        .iter()
        .filter(|(k, _)| !k.ends_with(".ping"))
        .map(|(k, v)| format!("{} {:.0}%", k.trim_end_matches(".pong"), v * 100.0))
        .collect();
    let title = format!(
        "servoloop bench: {}{} at {} Hz; CPU of one core: {}",
        opts.mode,
        if opts.phase_lock { " (phase-locked)" } else { "" },
        opts.rate_hz,
        cpu.join(", ")
    );
    std::fs::write(&plot, plot::svg_plot(&title, &bench.curves))?;
    bench.report.files.push(plot.display().to_string());
    Ok(bench.report)
}
