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

mod baselines;
#[cfg(feature = "zenoh")]
pub mod bridge;
mod plot;

pub use baselines::{pong_iceoryx, pong_udp, relay_udp, timer_floor, udp_pingpong};

use crate::cli::args::{BenchArgs, IpcArgs, RunArgs, SimArgs};
use crate::cli::argv::argv;
use crate::config::{Config, ConfigSource, LoopMode};
use crate::contract::{LatencySummary, ServoStatus, TOPIC_STATUS};
use crate::daemon::histlog::{NS_PER_US, read_interval_log, write_hgrm};
use crate::daemon::latency::{LATENCY_NAMES, new_histogram, summarize};
use crate::ipc::{self, IpcError, receive_newest};
use crate::tools::child::Child;
use crate::tools::report::{latency_header, latency_row};
use crate::tools::sim::SimSummary;
use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub duration: Duration,
    pub rate_hz: f64,
    pub mode: LoopMode,
    /// Clocked mode with the phase lock.
    pub phase_lock: bool,
    /// The simulator's spin for each answer (us).
    pub sim_spin_us: u64,
    /// The simulator's busy-wait before each publication (us).
    pub sim_cycle_spin_us: u64,
    pub daemon_cpu: Option<usize>,
    pub sim_cpu: Option<usize>,
    pub fifo_priority: Option<i64>,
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
            phase_lock: a.phase_lock,
            // The servo's fast modes are measured with a client that waits as fast: the
            // busy-poll baseline's ping spins for its pong too. Never past its next cycle.
            sim_cycle_spin_us: a.sim_cycle_spin_us,
            sim_spin_us: a.sim_spin_us.unwrap_or(
                if matches!(a.mode, LoopMode::Polling | LoopMode::Predictive) {
                    (0.9e6 / a.rate) as u64
                } else {
                    0
                },
            ),
            daemon_cpu: a.cpu,
            sim_cpu: a.sim_cpu,
            fifo_priority: a.fifo_priority,
            out_dir: a.out.clone(),
            source: source.clone(),
            robot: config.robot().name.clone(),
            cpu_dma_latency_us: config.realtime().cpu_dma_latency_us,
        }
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
    /// The idle-state exit latency limit (us) in force during the whole run (the bench's
    /// own request, `BenchOptions::cpu_dma_latency_us`), or `None` if none was held.
    pub cpu_dma_latency_us: Option<u32>,
    pub files: Vec<String>,
}

/// A percentile curve for the plot: (quantile, value in us).
type Curve = (String, Vec<(f64, f64)>);

fn pin(cpu: Option<usize>) {
    let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions::tool(cpu));
}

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
        let floor = std::thread::spawn(move || {
            pin(cpu);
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

    /// The children's arguments, typed (rendered to argv by `cli::argv`).
    fn children_args(&self, prefix: &str) -> (RunArgs, SimArgs) {
        let o = self.opts;
        let ipc = IpcArgs {
            robot: None,
            iceoryx_prefix: Some(prefix.into()),
        };
        let daemon = RunArgs {
            ipc: ipc.clone(),
            rate: Some(o.rate_hz),
            mode: Some(o.mode),
            phase_lock: o.phase_lock,
            summary_interval: 0.0,
            fifo_priority: o.fifo_priority,
            cpu: o.daemon_cpu.into_iter().collect(),
            histogram_dir: Some(o.out_dir.join("daemon")),
            ..RunArgs::default()
        };
        let sim = SimArgs {
            ipc,
            rate: o.rate_hz,
            summary_json: true,
            spin_us: o.sim_spin_us,
            cycle_spin_us: o.sim_cycle_spin_us,
            histogram_dir: Some(o.out_dir.join("sim")),
            cpu: o.sim_cpu,
            ..SimArgs::default()
        };
        (daemon, sim)
    }

    /// Runs daemon and simulator for the duration; returns the simulator's stdout.
    fn servo(&mut self, prefix: &str) -> Result<String, BenchError> {
        let (dargs, sargs) = self.children_args(prefix);
        let config = &self.opts.source;
        let daemon = Child::servoloop("daemon", &argv(config, &dargs))?;
        let sim = Child::servoloop("simulator", &argv(config, &sargs))?;
        let cfg = ipc::iceoryx_config(Some(prefix))?;
        let node = ipc::create_node("servoloop-bench", &cfg)?;
        let status = ipc::subscriber::<ServoStatus>(&node, &self.opts.robot, TOPIC_STATUS)?;
        // CPU per tick over the steady part only (start-up work excluded): from the first
        // status after 0.5 s to the last one.
        let mut last: Option<ServoStatus> = None;
        let mut first: Option<(ServoStatus, u64)> = None;
        let mut sim_first: Option<(Instant, u64)> = None;
        let t_start = Instant::now();
        while t_start.elapsed() < self.opts.duration {
            if let (Some(s), _) = receive_newest(&status) {
                if first.is_none() && t_start.elapsed() > Duration::from_millis(500) {
                    first = cpu_ns(daemon.id()).map(|c| (s, c));
                    sim_first = cpu_ns(sim.id()).map(|c| (Instant::now(), c));
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let cpu_end = cpu_ns(daemon.id());
        let t_end = Instant::now();
        if let (Some((t0, c0)), Some(c1)) = (sim_first, cpu_ns(sim.id())) {
            let wall = t_end.duration_since(t0).as_nanos().max(1) as f64;
            self.report
                .cpu
                .insert("simulator".into(), c1.saturating_sub(c0) as f64 / wall);
            if let (Some((_, d0)), Some(d1)) = (first, cpu_end) {
                self.report
                    .cpu
                    .insert("daemon".into(), d1.saturating_sub(d0) as f64 / wall);
            }
        }
        let sim_out = stop_child(sim)?;
        stop_child(daemon)?;
        if let Some(s) = last {
            self.report.ticks = s.ticks;
            self.report.missed_periods = s.missed_periods;
            if let (Some((s0, c0)), Some(c1)) = (first, cpu_end)
                && s.ticks > s0.ticks
            {
                self.report.daemon_cpu_ns_per_tick =
                    c1.saturating_sub(c0) as f64 / (s.ticks - s0.ticks) as f64;
            }
        }
        Ok(sim_out)
    }

    /// The daemon's interval log, read back and summed per tag; the simulator's summary.
    fn read_back(&mut self, sim_out: &str) -> Result<(), BenchError> {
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
        let sim: SimSummary = sim_out
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str(l).ok())
            .ok_or_else(|| BenchError::Failed("no summary from the simulator".into()))?;
        self.report.metrics.insert("round_trip".into(), sim.round_trip);
        self.report.sim_published = sim.published;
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

fn stop_child(child: Child) -> Result<String, BenchError> {
    let name = child.name().to_string();
    let out = child.stop(Duration::from_secs(10));
    if !out.success() {
        return Err(BenchError::Failed(format!(
            "{name} exited with {:?}: {}",
            out.code, out.stderr
        )));
    }
    Ok(out.stdout)
}

/// Runs the whole benchmark.
/// Holds the daemon's idle-state request in this process for the whole bench (the
/// baselines run before and after the daemon): what was held, if anything.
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
            ..Default::default()
        },
        curves: Vec::new(),
    };
    let result = bench
        .baselines(&prefix)
        .and_then(|()| bench.servo(&prefix))
        .and_then(|out| bench.read_back(&out));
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

/// The table as text.
/// The machine state every figure of a run was measured in.
pub fn idle_state_line(held: Option<u32>) -> String {
    match held {
        Some(us) => format!(
            "idle states: exit latency <= {us} us requested for the whole run (realtime.cpu_dma_latency_us)"
        ),
        None => "idle states: the machine's own (no cpu_dma_latency request held)".into(),
    }
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = self;
        writeln!(
            f,
            "servoloop bench: mode {}{}, {} Hz, {:.1} s",
            r.mode,
            if r.phase_lock { " (phase-locked)" } else { "" },
            r.rate_hz,
            r.duration_s
        )?;
        writeln!(f, "{}", idle_state_line(r.cpu_dma_latency_us))?;
        writeln!(f, "{}   ratio p50 / p99 (baseline)", latency_header("", 28))?;
        for (kind, map) in [("metric", &r.metrics), ("baseline", &r.baselines)] {
            for (name, row) in map.iter() {
                let ratio = match r.ratios.get(name) {
                    Some(x) if kind == "metric" => format!("   {:.2} / {:.2} ({})", x.p50, x.p99, x.baseline),
                    _ => String::new(),
                };
                writeln!(f, "{}{ratio}", latency_row(&format!("{kind}: {name}"), 28, row))?;
            }
        }
        if let Some(x) = r.ratios.get("round_trip_vs_busy_poll") {
            writeln!(
                f,
                "round trip vs busy-poll ping-pong: p50 {:.2}, p99 {:.2}",
                x.p50, x.p99
            )?;
        }
        if let Some(x) = r.ratios.get("round_trip_vs_udp") {
            writeln!(
                f,
                "round trip vs UDP ping-pong: p50 {:.2}, p99 {:.2}",
                x.p50, x.p99
            )?;
        }
        writeln!(
            f,
            "daemon CPU time per tick: {:.1} us; ticks {}, missed periods {} (bare timer loop: {}); joint states published {}",
            r.daemon_cpu_ns_per_tick / 1e3,
            r.ticks,
            r.missed_periods,
            r.timer_missed_periods,
            r.sim_published
        )?;
        let cpu: Vec<String> = r
            .cpu
            .iter()
            .map(|(k, v)| format!("{k} {:.1}%", v * 100.0))
            .collect();
        writeln!(f, "CPU (% of one core): {}", cpu.join(", "))?;
        writeln!(f, "files: {}", r.files.join(", "))
    }
}
