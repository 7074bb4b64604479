//! `servoloop bench`: the whole loop measured against the machine's own floor, in one run.
//!
//! 1. Baselines, each with the loop's wake-up mechanism and payload size (152 bytes, a
//!    JointState): a bare timer loop (the wake-latency floor, what cyclictest measures); a
//!    bare iceoryx2 ping-pong between two processes (the transport floor); a UDP loopback
//!    ping-pong (what external-guidance interfaces of robot controllers use).
//! 2. The servo: `servoloop run` and `servoloop sim` as separate processes, their
//!    histograms written to files and read back.
//! 3. One table (text or JSON), `.hgrm` files, and an SVG plot of the percentile
//!    distributions on log scales.

use crate::contract::{JointState, ServoStatus};
use crate::daemon::histlog::{NS_PER_US, read_interval_log, write_hgrm};
use crate::daemon::latency::{LATENCY_NAMES, new_histogram, summarize};
use crate::ipc::{self, IpcError, receive_newest};
use crate::sys::clock::{Ticker, monotonic_ns};
use hdrhistogram::Histogram;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub duration: Duration,
    pub rate_hz: f64,
    /// clocked, triggered or polling.
    pub mode: String,
    pub daemon_cpu: Option<usize>,
    pub sim_cpu: Option<usize>,
    pub fifo_priority: Option<i32>,
    pub out_dir: PathBuf,
    pub config_path: Option<PathBuf>,
    pub robot: String,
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

/// A histogram's summary in the table.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Row {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl From<crate::contract::LatencySummary> for Row {
    fn from(l: crate::contract::LatencySummary) -> Self {
        Self {
            count: l.count,
            p50_ns: l.p50_ns,
            p99_ns: l.p99_ns,
            p999_ns: l.p999_ns,
            max_ns: l.max_ns,
        }
    }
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
    pub mode: String,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub metrics: std::collections::BTreeMap<String, Row>,
    pub baselines: std::collections::BTreeMap<String, Row>,
    /// Each metric against the baseline that bounds it (p50, p99, p99.9 and max ratios).
    pub ratios: std::collections::BTreeMap<String, Ratio>,
    /// Daemon CPU time (user + system) per tick (ns).
    pub daemon_cpu_ns_per_tick: f64,
    pub missed_periods: u64,
    pub ticks: u64,
    pub files: Vec<String>,
}

/// 152 bytes, the size of a JointState.
const PAYLOAD: usize = std::mem::size_of::<JointState>();

fn row(h: &Histogram<u64>) -> Row {
    summarize(h).into()
}

fn pin(cpu: Option<usize>) {
    if let Some(c) = cpu {
        let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions {
            cpus: vec![c],
            timer_slack_ns: Some(1),
            ..Default::default()
        });
    } else {
        let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions {
            timer_slack_ns: Some(1),
            ..Default::default()
        });
    }
}

/// Baseline 1: a bare absolute-deadline timer loop, no work.
pub fn timer_floor(rate_hz: f64, duration: Duration) -> Histogram<u64> {
    let mut h = new_histogram();
    let start = monotonic_ns();
    let mut t = Ticker::new((1e9 / rate_hz) as u64, start);
    let end = start + duration.as_nanos() as u64;
    while monotonic_ns() < end {
        let tick = t.wait();
        h.saturating_record(tick.wake_ns.saturating_sub(tick.scheduled_ns).max(1));
    }
    h
}

fn exe() -> Result<PathBuf, BenchError> {
    Ok(std::env::current_exe()?)
}

fn spawn(args: &[String]) -> Result<Child, BenchError> {
    Ok(Command::new(exe()?)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?)
}

fn stop(child: Child) -> Result<String, BenchError> {
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output()?;
    if !out.status.success() {
        return Err(BenchError::Failed(format!(
            "child exited with {:?}: {}",
            out.status.code(),
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The pong side of the ping-pong baselines (`servoloop bench-pong`): answers every ping
/// with the same payload, waking the same way the servo does.
pub fn pong_iceoryx(
    prefix: &str,
    polling: bool,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<(), BenchError> {
    let cfg = ipc::iceoryx_config(Some(prefix))?;
    let node = ipc::create_node("servoloop-bench-pong", &cfg)?;
    let ping = ipc::subscriber::<JointState>(&node, "bench", "ping")?;
    let ping_ev = ipc::listener(&node, "bench", "ping")?;
    let pong = ipc::publisher::<JointState>(&node, "bench", "pong")?;
    let pong_ev = ipc::notifier(&node, "bench", "pong")?;
    while !shutdown.load(std::sync::atomic::Ordering::Relaxed) {
        if polling {
            if !ping.has_samples().unwrap_or(false) {
                std::hint::spin_loop();
                continue;
            }
        } else {
            let _ = ping_ev.timed_wait(|_| {}, Duration::from_millis(100));
        }
        if let (Some(s), _) = receive_newest(&ping) {
            ipc::send(&pong, s)?;
            let _ = pong_ev.notify();
        }
    }
    Ok(())
}

pub fn pong_udp(port: u16, shutdown: &std::sync::atomic::AtomicBool) -> Result<(), BenchError> {
    let sock = UdpSocket::bind(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let mut buf = [0u8; 2048];
    while !shutdown.load(std::sync::atomic::Ordering::Relaxed) {
        if let Ok((n, from)) = sock.recv_from(&mut buf) {
            sock.send_to(&buf[..n], from)?;
        }
    }
    Ok(())
}

/// Baseline 2: iceoryx2 ping-pong round trip, one ping per period.
fn iceoryx_pingpong(opts: &BenchOptions, prefix: &str, polling: bool) -> Result<Histogram<u64>, BenchError> {
    let cfg = ipc::iceoryx_config(Some(prefix))?;
    let node = ipc::create_node("servoloop-bench-ping", &cfg)?;
    let ping = ipc::publisher::<JointState>(&node, "bench", "ping")?;
    let ping_ev = ipc::notifier(&node, "bench", "ping")?;
    let pong = ipc::subscriber::<JointState>(&node, "bench", "pong")?;
    let pong_ev = ipc::listener(&node, "bench", "pong")?;
    let mut args = vec!["bench-pong".to_string(), "--iceoryx-prefix".into(), prefix.into()];
    if polling {
        args.push("--polling".into());
    }
    if let Some(c) = opts.daemon_cpu {
        args.extend(["--cpu".into(), c.to_string()]);
    }
    let child = spawn(&args)?;
    let mut h = new_histogram();
    let start = monotonic_ns();
    let mut t = Ticker::new((1e9 / opts.rate_hz) as u64, start);
    let end = start + opts.duration.as_nanos() as u64;
    let mut seq = 0u64;
    let ready_by = Instant::now() + Duration::from_secs(5);
    while monotonic_ns() < end {
        t.wait();
        seq += 1;
        let sent = monotonic_ns();
        ipc::send(
            &ping,
            JointState {
                seq,
                stamp_ns: sent,
                ..Default::default()
            },
        )?;
        let _ = ping_ev.notify();
        let deadline = sent + 100_000_000;
        loop {
            if let (Some(s), _) = receive_newest(&pong)
                && s.seq == seq
            {
                h.saturating_record(monotonic_ns().saturating_sub(sent).max(1));
                break;
            }
            if monotonic_ns() > deadline {
                break; // lost (the pong not up yet): not a latency sample
            }
            if polling {
                std::hint::spin_loop();
            } else {
                let _ = pong_ev.timed_wait(|_| {}, Duration::from_millis(10));
            }
        }
        if h.is_empty() && Instant::now() > ready_by {
            return Err(BenchError::Failed("the iceoryx2 pong never answered".into()));
        }
    }
    stop(child)?;
    Ok(h)
}

/// Baseline 3: UDP loopback ping-pong round trip.
fn udp_pingpong(opts: &BenchOptions) -> Result<Histogram<u64>, BenchError> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    let probe = UdpSocket::bind("127.0.0.1:0")?;
    let port = probe.local_addr()?.port();
    drop(probe);
    let mut args = vec!["bench-pong".to_string(), "--udp".into(), port.to_string()];
    if let Some(c) = opts.daemon_cpu {
        args.extend(["--cpu".into(), c.to_string()]);
    }
    let child = spawn(&args)?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let mut h = new_histogram();
    let buf = [0u8; PAYLOAD];
    let mut rx = [0u8; 2048];
    let start = monotonic_ns();
    let mut t = Ticker::new((1e9 / opts.rate_hz) as u64, start);
    let end = start + opts.duration.as_nanos() as u64;
    while monotonic_ns() < end {
        t.wait();
        let sent = monotonic_ns();
        if sock.send(&buf).is_ok() && sock.recv(&mut rx).is_ok() {
            h.saturating_record(monotonic_ns().saturating_sub(sent).max(1));
        }
    }
    stop(child)?;
    Ok(h)
}

fn cpu_ns(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (utime, stime): (u64, u64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    // SAFETY: sysconf is a plain query.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as u64;
    Some((utime + stime) * 1_000_000_000 / hz)
}

/// Percentile curve of a histogram: (quantile, value in us).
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

/// Runs the whole benchmark.
pub fn run(opts: &BenchOptions) -> Result<BenchReport, BenchError> {
    std::fs::create_dir_all(&opts.out_dir)?;
    let polling = opts.mode == "polling";
    let prefix = format!("slbench{}_", std::process::id());
    let mut report = BenchReport {
        mode: opts.mode.clone(),
        rate_hz: opts.rate_hz,
        duration_s: opts.duration.as_secs_f64(),
        ..Default::default()
    };
    let mut curves: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    let write = |name: &str, h: &Histogram<u64>, report: &mut BenchReport| -> Result<(), BenchError> {
        let path = opts.out_dir.join(format!("{name}.hgrm"));
        let mut f = std::fs::File::create(&path)?;
        write_hgrm(&mut f, h, NS_PER_US)?;
        report.files.push(path.display().to_string());
        Ok(())
    };

    // 1. Baselines.
    let floor = {
        let d = opts.duration;
        let cpu = opts.daemon_cpu;
        let rate = opts.rate_hz;
        std::thread::spawn(move || {
            pin(cpu);
            timer_floor(rate, d)
        })
        .join()
        .map_err(|_| BenchError::Failed("timer floor thread panicked".into()))?
    };
    write("baseline_timer", &floor, &mut report)?;
    report.baselines.insert("timer".into(), row(&floor));
    curves.push(("baseline: timer loop (wake)".into(), curve(&floor)));

    let result = (|| -> Result<(), BenchError> {
        let ice = iceoryx_pingpong(opts, &prefix, polling)?;
        write("baseline_iceoryx2_pingpong", &ice, &mut report)?;
        report.baselines.insert("iceoryx2_pingpong".into(), row(&ice));
        curves.push(("baseline: iceoryx2 ping-pong".into(), curve(&ice)));
        let udp = udp_pingpong(opts)?;
        write("baseline_udp_pingpong", &udp, &mut report)?;
        report.baselines.insert("udp_pingpong".into(), row(&udp));
        curves.push(("baseline: UDP ping-pong".into(), curve(&udp)));

        // 2. The servo.
        let ddir = opts.out_dir.join("daemon");
        let sdir = opts.out_dir.join("sim");
        let mut common = vec!["--iceoryx-prefix".to_string(), prefix.clone()];
        if let Some(p) = &opts.config_path {
            common.extend(["--config".into(), p.display().to_string()]);
        }
        let mut dargs = vec![
            "run".to_string(),
            "--summary-interval".into(),
            "0".into(),
            "--mode".into(),
            opts.mode.clone(),
        ];
        dargs.extend([
            "--rate".into(),
            opts.rate_hz.to_string(),
            "--histogram-dir".into(),
            ddir.display().to_string(),
        ]);
        dargs.extend(common.iter().cloned());
        if let Some(c) = opts.daemon_cpu {
            dargs.extend(["--cpu".into(), c.to_string()]);
        }
        if let Some(p) = opts.fifo_priority {
            dargs.extend(["--fifo-priority".into(), p.to_string()]);
        }
        let mut sargs = vec![
            "sim".to_string(),
            "--summary-json".into(),
            "--rate".into(),
            opts.rate_hz.to_string(),
        ];
        sargs.extend(["--histogram-dir".into(), sdir.display().to_string()]);
        sargs.extend(common.iter().cloned());
        if let Some(c) = opts.sim_cpu {
            sargs.extend(["--cpu".into(), c.to_string()]);
        }
        let daemon = spawn(&dargs)?;
        let sim = spawn(&sargs)?;
        let cfg = ipc::iceoryx_config(Some(&prefix))?;
        let node = ipc::create_node("servoloop-bench", &cfg)?;
        let status = ipc::subscriber::<ServoStatus>(&node, &opts.robot, crate::contract::TOPIC_STATUS)?;
        // CPU per tick over the steady part only (start-up work excluded): from the first
        // status after 0.5 s to the last one.
        let mut last: Option<ServoStatus> = None;
        let mut first: Option<(ServoStatus, u64)> = None;
        let t_start = Instant::now();
        let until = t_start + opts.duration;
        while Instant::now() < until {
            if let (Some(s), _) = receive_newest(&status) {
                if first.is_none() && t_start.elapsed() > Duration::from_millis(500) {
                    first = cpu_ns(daemon.id()).map(|c| (s, c));
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let cpu_end = cpu_ns(daemon.id());
        let sim_out = stop(sim)?;
        stop(daemon)?;
        if let Some(s) = last {
            report.ticks = s.ticks;
            report.missed_periods = s.missed_periods;
            if let (Some((s0, c0)), Some(c1)) = (first, cpu_end)
                && s.ticks > s0.ticks
            {
                report.daemon_cpu_ns_per_tick = c1.saturating_sub(c0) as f64 / (s.ticks - s0.ticks) as f64;
            }
        }
        // Daemon histograms: the interval log, read back and summed per tag.
        let log = std::fs::read(ddir.join("servoloop.hlog"))?;
        let mut sums: Vec<Histogram<u64>> = LATENCY_NAMES.iter().map(|_| new_histogram()).collect();
        for (tag, _, h) in read_interval_log(&log).map_err(BenchError::Failed)? {
            if let Some(i) = LATENCY_NAMES.iter().position(|n| *n == tag) {
                let _ = sums[i].add(&h);
            }
        }
        for (name, h) in LATENCY_NAMES.iter().zip(sums.iter()) {
            if !h.is_empty() {
                report.metrics.insert(name.to_string(), row(h));
            }
        }
        if opts.mode == "clocked" {
            curves.push(("servo: wake".into(), curve(&sums[0])));
        }
        curves.push(("servo: tick".into(), curve(&sums[2])));
        report
            .files
            .push(ddir.join("servoloop.hlog").display().to_string());
        for n in LATENCY_NAMES {
            report
                .files
                .push(ddir.join(format!("{n}.hgrm")).display().to_string());
        }
        let sim: crate::tools::sim::SimSummary = sim_out
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str(l).ok())
            .ok_or_else(|| BenchError::Failed("no summary from the simulator".into()))?;
        report.metrics.insert("round_trip".into(), sim.round_trip.into());
        let rt_file = sdir.join("round_trip.hgrm");
        curves.push((
            "servo: round trip (sim)".into(),
            curve_from_hgrm(&std::fs::read_to_string(&rt_file)?),
        ));
        report.files.push(rt_file.display().to_string());
        Ok(())
    })();
    crate::ipc::remove_prefix_files(&prefix);
    result?;

    // 3. Ratios: wake against the bare timer (clocked), the round trip against the bare
    // iceoryx2 ping-pong and against UDP.
    let ratio = |m: &Row, b: &Row, name: &str| Ratio {
        baseline: name.into(),
        p50: m.p50_ns as f64 / b.p50_ns.max(1) as f64,
        p99: m.p99_ns as f64 / b.p99_ns.max(1) as f64,
        p999: m.p999_ns as f64 / b.p999_ns.max(1) as f64,
        max: m.max_ns as f64 / b.max_ns.max(1) as f64,
    };
    let pairs: &[(&str, &str)] = &[
        ("wake", "timer"),
        ("round_trip", "iceoryx2_pingpong"),
        ("input_age", "iceoryx2_pingpong"),
    ];
    for (m, b) in pairs {
        if let (Some(mr), Some(br)) = (report.metrics.get(*m), report.baselines.get(*b)) {
            report.ratios.insert(m.to_string(), ratio(mr, br, b));
        }
    }
    if let (Some(mr), Some(br)) = (
        report.metrics.get("round_trip"),
        report.baselines.get("udp_pingpong"),
    ) {
        report
            .ratios
            .insert("round_trip_vs_udp".into(), ratio(mr, br, "udp_pingpong"));
    }
    let plot = opts.out_dir.join("latency.svg");
    std::fs::write(
        &plot,
        svg_plot(
            &format!("servoloop bench: {} at {} Hz", opts.mode, opts.rate_hz),
            &curves,
        ),
    )?;
    report.files.push(plot.display().to_string());
    Ok(report)
}

/// The table as text.
pub fn report_text(r: &BenchReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "servoloop bench: mode {}, {} Hz, {:.1} s",
        r.mode, r.rate_hz, r.duration_s
    );
    let _ = writeln!(
        s,
        "{:<28} {:>9} {:>10} {:>10} {:>10} {:>10}   ratio p50 / p99 (baseline)",
        "", "count", "p50 us", "p99 us", "p99.9 us", "max us"
    );
    let us = |v: u64| v as f64 / 1e3;
    for (kind, map) in [("metric", &r.metrics), ("baseline", &r.baselines)] {
        for (name, row) in map.iter() {
            let ratio = if kind == "metric" {
                r.ratios
                    .get(name)
                    .map(|x| format!("   {:.2} / {:.2} ({})", x.p50, x.p99, x.baseline))
                    .unwrap_or_default()
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "{:<28} {:>9} {:>10.1} {:>10.1} {:>10.1} {:>10.1}{ratio}",
                format!("{kind}: {name}"),
                row.count,
                us(row.p50_ns),
                us(row.p99_ns),
                us(row.p999_ns),
                us(row.max_ns)
            );
        }
    }
    if let Some(x) = r.ratios.get("round_trip_vs_udp") {
        let _ = writeln!(
            s,
            "round trip vs UDP ping-pong: p50 {:.2}, p99 {:.2}",
            x.p50, x.p99
        );
    }
    let _ = writeln!(
        s,
        "daemon CPU time per tick: {:.1} us; ticks {}, missed periods {}",
        r.daemon_cpu_ns_per_tick / 1e3,
        r.ticks,
        r.missed_periods
    );
    let _ = writeln!(s, "files: {}", r.files.join(", "));
    s
}

/// An SVG of percentile distributions: x = 1/(1-percentile) on a log axis (the usual
/// HdrHistogram plot), y = latency in us on a log axis.
pub fn svg_plot(title: &str, curves: &[(String, Vec<(f64, f64)>)]) -> String {
    use std::fmt::Write as _;
    let (w, h, ml, mr, mt, mb) = (900.0, 520.0, 70.0, 250.0, 40.0, 50.0);
    let (x_lo, x_hi) = (0.0f64, 5.0f64); // log10 of 1/(1-p): 1 .. 100000
    let all_y: Vec<f64> = curves
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.1))
        .filter(|v| *v > 0.0)
        .collect();
    let y_lo = all_y
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min)
        .max(0.01)
        .log10()
        .floor();
    let y_hi = all_y
        .iter()
        .cloned()
        .fold(0.0, f64::max)
        .max(1.0)
        .log10()
        .ceil()
        .max(y_lo + 1.0);
    let px = |x: f64| ml + (x.clamp(x_lo, x_hi) - x_lo) / (x_hi - x_lo) * (w - ml - mr);
    let py = |y: f64| h - mb - (y.max(10f64.powf(y_lo)).log10() - y_lo) / (y_hi - y_lo) * (h - mt - mb);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        s,
        r#"<rect width="100%" height="100%" fill="white"/><text x="{ml}" y="24" font-size="15">{title}</text>"#
    );
    for d in 0..=5 {
        let x = px(d as f64);
        let label = ["0%", "90%", "99%", "99.9%", "99.99%", "99.999%"][d];
        let _ = writeln!(
            s,
            r##"<line x1="{x}" y1="{mt}" x2="{x}" y2="{}" stroke="#ddd"/><text x="{x}" y="{}" text-anchor="middle">{label}</text>"##,
            h - mb,
            h - mb + 18.0
        );
    }
    let mut e = y_lo;
    while e <= y_hi {
        let y = py(10f64.powf(e));
        let _ = writeln!(
            s,
            r##"<line x1="{ml}" y1="{y}" x2="{}" y2="{y}" stroke="#ddd"/><text x="{}" y="{}" text-anchor="end">{} us</text>"##,
            w - mr,
            ml - 6.0,
            y + 4.0,
            10f64.powf(e)
        );
        e += 1.0;
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">percentile</text>"#,
        (ml + w - mr) / 2.0,
        h - 12.0
    );
    let colors = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
    ];
    for (i, (name, c)) in curves.iter().enumerate() {
        let color = colors[i % colors.len()];
        let pts: Vec<String> = c
            .iter()
            .filter(|(q, v)| *q < 1.0 && *v > 0.0)
            .map(|(q, v)| format!("{:.1},{:.1}", px((1.0 / (1.0 - q)).log10()), py(*v)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline fill="none" stroke="{color}" stroke-width="2" points="{}"/>"#,
            pts.join(" ")
        );
        let ly = mt + 20.0 + i as f64 * 20.0;
        let _ = writeln!(
            s,
            r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{color}" stroke-width="3"/><text x="{}" y="{}">{name}</text>"#,
            w - mr + 10.0,
            w - mr + 35.0,
            w - mr + 40.0,
            ly + 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}
