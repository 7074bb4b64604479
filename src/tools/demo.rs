//! `servoloop demo`: the daemon and the simulator as separate processes (this same
//! binary) on their own iceoryx2 prefix, a scenario played against them, and a report.
//!
//! The demo process is a client of the public contract like any other: it publishes the
//! scenario's commands and watches joint_state, joint_rates and status.

use crate::config::Config;
use crate::contract::{
    FRAME_TOOL, JointJogCommand, JointRates, JointState, ServoStatus, StatusCode, TwistCommand,
};
use crate::daemon::latency::LATENCY_NAMES;
use crate::ipc::{ClientPorts, IpcError, receive_newest, send};
use crate::kinematics::{JointVec, Twist, tool_twist_to_base};
use crate::sys::clock::{Ticker, monotonic_ns};
use crate::tools::scenario::{Command, Scenario, SegmentKind};
use crate::tools::sim::SimSummary;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct DemoOptions {
    pub scenario: Scenario,
    /// Passed to both children (None: the embedded default).
    pub config_path: Option<PathBuf>,
    pub rate_hz: Option<f64>,
    pub mode: Option<String>,
    pub sim_lag: f64,
    pub sim_delay: f64,
    pub sim_noise: f64,
    /// Progress line on stderr.
    pub progress: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("starting {what}: {source}")]
    Spawn {
        what: &'static str,
        source: std::io::Error,
    },
    #[error("{0} did not come up within 10 s")]
    NotReady(&'static str),
    #[error("{what} exited with {code:?}: {stderr}")]
    ChildFailed {
        what: &'static str,
        code: Option<i32>,
        stderr: String,
    },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Per-segment results.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SegmentReport {
    pub name: String,
    pub kind: String,
    pub start_s: f64,
    pub duration_s: f64,
    /// Status names seen in the rates during the segment, in order of first appearance.
    pub statuses: Vec<String>,
    pub joints_start: Vec<f64>,
    pub joints_end: Vec<f64>,
    /// Tool point tracking for twist and circle segments (m): the largest distance between
    /// the achieved tool point and the commanded path integrated from the segment start.
    pub path_error_max_m: Option<f64>,
    /// Achieved minus commanded tool velocity, RMS, after `SETTLE_S` into the segment.
    pub linear_velocity_error_rms: Option<f64>,
    pub angular_velocity_error_rms: Option<f64>,
    /// Medians of the same errors: what tracking looks like without the host's hiccups.
    pub linear_velocity_error_median: Option<f64>,
    pub angular_velocity_error_median: Option<f64>,
    /// Samples left out of the tracking figures because the servo was not serving a fresh
    /// command on fresh data at that moment (COMMAND_TIMEOUT, STALE_JOINT_STATE, INVALID_INPUT,
    /// or no rates for 20 ms: a stalled process on a busy host). The path reference restarts
    /// after each.
    pub untracked_samples: u64,
    pub sigma_min_min: Option<f64>,
}

/// The whole report; `--json` prints it as is.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DemoReport {
    pub scenario: String,
    pub duration_s: f64,
    pub segments: Vec<SegmentReport>,
    /// Closest approach over the run: smallest sigma_min seen, and the IRB 1400's
    /// singularity distances (m; see `Irb1400Params::singularity_distances`).
    pub sigma_min_min: Option<f64>,
    pub wrist_distance_min_m: Option<f64>,
    pub shoulder_distance_min_m: Option<f64>,
    pub elbow_distance_min_m: Option<f64>,
    /// max over time and joints of |rate| / velocity limit.
    pub max_rate_ratio: f64,
    pub max_rate_joint: usize,
    pub non_finite_rates: u64,
    /// (time s, status) at every change.
    pub status_transitions: Vec<(f64, String)>,
    pub rejected_joint_state: u64,
    pub rejected_twist: u64,
    pub rejected_jog: u64,
    pub missed_periods: u64,
    pub ticks: u64,
    /// name -> [p50, p99, p99.9, max] in ns, from the daemon's status.
    pub latency_ns: Vec<(String, [u64; 4])>,
    pub sim: Option<SimSummary>,
    /// What made the run fail (empty: passed).
    pub failures: Vec<String>,
}

/// How long into a segment before velocity errors count (s): the acceleration ramp.
pub const SETTLE_S: f64 = 0.3;

struct Children {
    daemon: Child,
    sim: Child,
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in [&mut self.daemon, &mut self.sim] {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(what: &'static str, args: &[String]) -> Result<Child, DemoError> {
    let exe = std::env::current_exe().map_err(|source| DemoError::Spawn { what, source })?;
    Process::new(exe)
        .args(args)
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| DemoError::Spawn { what, source })
}

fn terminate(child: &mut Child) {
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
}

fn wait_output(child: &mut Child, timeout: Duration) -> (Option<i32>, String, String) {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Ok(Some(status)) = child.try_wait() {
            let mut out = String::new();
            let mut err = String::new();
            if let Some(mut s) = child.stdout.take() {
                let _ = std::io::Read::read_to_string(&mut s, &mut out);
            }
            if let Some(mut s) = child.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut s, &mut err);
            }
            return (status.code(), out, err);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    (None, String::new(), "did not exit in time".into())
}

/// Runs the demo and returns its report (the caller prints it and picks the exit code).
pub fn run(config: &Config, opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    let prefix = format!("sldemo{}_", std::process::id());
    let result = run_on_prefix(config, opts, &prefix);
    crate::ipc::remove_prefix_files(&prefix);
    result
}

fn run_on_prefix(config: &Config, opts: &DemoOptions, prefix: &str) -> Result<DemoReport, DemoError> {
    let sc = &opts.scenario;
    let mut common = vec!["--iceoryx-prefix".to_string(), prefix.to_string()];
    if let Some(p) = &opts.config_path {
        common.extend(["--config".into(), p.display().to_string()]);
    }
    let mut daemon_args = vec!["run".to_string(), "--summary-interval".into(), "0".into()];
    daemon_args.extend(common.iter().cloned());
    if let Some(r) = opts.rate_hz {
        daemon_args.extend(["--rate".into(), r.to_string()]);
    }
    if let Some(m) = &opts.mode {
        daemon_args.extend(["--mode".into(), m.clone()]);
    }
    let initial: Vec<f64> = match &sc.initial_joints {
        Some(q) => q.clone(),
        None => config
            .sim_initial
            .iter()
            .take(config.robot.dof())
            .copied()
            .collect(),
    };
    let mut sim_args = vec!["sim".to_string(), "--summary-json".into()];
    sim_args.extend(common.iter().cloned());
    sim_args.extend([
        "--initial".into(),
        initial
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(","),
        "--lag".into(),
        opts.sim_lag.to_string(),
        "--delay".into(),
        opts.sim_delay.to_string(),
        "--noise".into(),
        opts.sim_noise.to_string(),
    ]);
    let ports = ClientPorts::new("servoloop-demo", &config.robot.name, Some(prefix))?;
    let twist_pub = ports.twist_publisher()?;
    let jog_pub = ports.jog_publisher()?;
    let js_sub = ports.joint_state_subscriber()?;
    let rates_sub = ports.rates_subscriber()?;
    let status_sub = ports.status_subscriber()?;

    let mut children = Children {
        daemon: spawn("the daemon", &daemon_args)?,
        sim: spawn("the simulator", &sim_args)?,
    };

    // Ready: rates that answer a joint state.
    let ready_by = Instant::now() + Duration::from_secs(10);
    loop {
        if let (Some(r), _) = receive_newest(&rates_sub)
            && r.joint_state_seq > 0
        {
            break;
        }
        for (what, child) in [
            ("the daemon", &mut children.daemon),
            ("the simulator", &mut children.sim),
        ] {
            if let Ok(Some(_)) = child.try_wait() {
                let (code, _, stderr) = wait_output(child, Duration::from_secs(1));
                return Err(DemoError::ChildFailed { what, code, stderr });
            }
        }
        if Instant::now() > ready_by {
            return Err(DemoError::NotReady("the daemon and simulator"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }

    let mut rec = Recorder::new(config, sc);
    let period_ns = (1e9 / sc.command_rate_hz).round() as u64;
    let t0 = monotonic_ns();
    let mut ticker = Ticker::new(period_ns, t0);
    let mut seq = 0u64;
    let total = sc.duration();
    let mut next_progress = 0.0;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    loop {
        let tick = ticker.wait();
        let t = (tick.wake_ns - t0) as f64 * 1e-9;
        if t >= total {
            break;
        }
        seq += 1;
        let now = monotonic_ns();
        match sc.command_at(t) {
            Some(Command::Twist { frame, twist }) => {
                let _ = send(
                    &twist_pub,
                    TwistCommand {
                        seq,
                        stamp_ns: now,
                        frame,
                        reserved: 0,
                        linear: [twist[0], twist[1], twist[2]],
                        angular: [twist[3], twist[4], twist[5]],
                    },
                );
            }
            Some(Command::Jog { dof_offset, velocity }) => {
                let dof = config.robot.dof() as u32 + dof_offset;
                let _ = send(
                    &jog_pub,
                    JointJogCommand {
                        seq,
                        stamp_ns: now,
                        dof,
                        reserved: 0,
                        velocity,
                    },
                );
            }
            None => {}
        }
        while let Ok(Some(s)) = js_sub.receive() {
            rec.joint_state(t0, s.payload());
        }
        if let (Some(r), _) = receive_newest(&rates_sub) {
            rec.rates(t0, &r);
        }
        if let (Some(s), _) = receive_newest(&status_sub) {
            rec.status = Some(s);
        }
        if opts.progress && t >= next_progress {
            // Rewritten in place on a terminal; one line a second into a log.
            next_progress = t + if tty { 0.25 } else { 1.0 };
            let seg = sc.segment_at(t).map(|(_, s)| s.name.as_str()).unwrap_or("");
            let st = rec.last_status.map(StatusCode::name).unwrap_or("-");
            let line = format!("[demo] {t:5.1}/{total:.1} s  {seg:<24} {st:<18}");
            if tty {
                eprint!("\r{line}");
                let _ = std::io::stderr().flush();
            } else {
                eprintln!("{line}");
            }
        }
    }
    if opts.progress && tty {
        eprintln!();
    }
    // Stop both: the daemon publishes its final zero, the simulator reports.
    terminate(&mut children.daemon);
    let (dcode, _, derr) = wait_output(&mut children.daemon, Duration::from_secs(5));
    if let (Some(s), _) = receive_newest(&status_sub) {
        rec.status = Some(s);
    }
    terminate(&mut children.sim);
    let (scode, sout, serr) = wait_output(&mut children.sim, Duration::from_secs(5));
    if dcode != Some(0) {
        return Err(DemoError::ChildFailed {
            what: "the daemon",
            code: dcode,
            stderr: derr,
        });
    }
    if scode != Some(0) {
        return Err(DemoError::ChildFailed {
            what: "the simulator",
            code: scode,
            stderr: serr,
        });
    }
    let sim: Option<SimSummary> = sout.lines().rev().find_map(|l| serde_json::from_str(l).ok());
    Ok(rec.finish(sim))
}

/// Accumulates the report from what the demo observes.
struct Recorder<'a> {
    config: &'a Config,
    scenario: &'a Scenario,
    report: DemoReport,
    last_js: Option<(f64, JointVec)>,
    /// Integrated commanded tool point per segment (base frame), the segment index, and
    /// the commanded linear velocity at the previous sample (trapezoidal integration).
    path_ref: Option<(usize, nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)>,
    vel_err: Vec<(f64, f64, u64)>,
    /// Per segment, every (linear, angular) velocity error sample, for the medians.
    vel_samples: Vec<Vec<(f64, f64)>>,
    last_status: Option<StatusCode>,
    last_rates_stamp_ns: u64,
    last_rates_seq: u64,
    status: Option<ServoStatus>,
}

impl<'a> Recorder<'a> {
    fn new(config: &'a Config, scenario: &'a Scenario) -> Self {
        let segments = scenario
            .segments
            .iter()
            .map(|s| SegmentReport {
                name: s.name.clone(),
                kind: format!("{:?}", s.kind)
                    .split([' ', '{'])
                    .next()
                    .unwrap_or("")
                    .to_lowercase(),
                start_s: s.start,
                duration_s: s.duration,
                ..Default::default()
            })
            .collect();
        Self {
            config,
            scenario,
            report: DemoReport {
                scenario: scenario.name.clone(),
                duration_s: scenario.duration(),
                segments,
                ..Default::default()
            },
            last_js: None,
            path_ref: None,
            vel_err: vec![(0.0, 0.0, 0); scenario.segments.len()],
            vel_samples: vec![Vec::new(); scenario.segments.len()],
            last_status: None,
            last_rates_stamp_ns: 0,
            last_rates_seq: 0,
            status: None,
        }
    }

    fn joint_state(&mut self, t0: u64, js: &JointState) {
        let n = self.config.robot.dof();
        let t = js.stamp_ns.saturating_sub(t0) as f64 * 1e-9;
        let q = crate::kinematics::joint_vec(&js.position[..n]);
        let qv: Vec<f64> = q.iter().take(n).copied().collect();
        let chain = &self.config.robot.chain;
        if let Some(p) = self.config.robot.closed_form {
            let d = p.singularity_distances(&q);
            let min = |a: Option<f64>, b: f64| Some(a.map_or(b, |a: f64| a.min(b)));
            self.report.wrist_distance_min_m = min(self.report.wrist_distance_min_m, d.wrist);
            self.report.shoulder_distance_min_m = min(self.report.shoulder_distance_min_m, d.shoulder);
            self.report.elbow_distance_min_m = min(self.report.elbow_distance_min_m, d.elbow);
        }
        let Some((idx, seg)) = self.scenario.segment_at(t) else {
            self.last_js = Some((t, q));
            return;
        };
        let sr = &mut self.report.segments[idx];
        if sr.joints_start.is_empty() {
            sr.joints_start = qv.clone();
        }
        sr.joints_end = qv;
        let frames = chain.frames(&q);
        // Commanded base-frame twist at t, for twist-like segments.
        let commanded: Option<Twist> = match self.scenario.command_at(t) {
            Some(Command::Twist { frame, twist }) if !matches!(seg.kind, SegmentKind::Nan) => {
                let v = Twist::from_row_slice(&twist);
                Some(if frame == FRAME_TOOL {
                    tool_twist_to_base(&frames.tool_rot, &v)
                } else {
                    v
                })
            }
            _ => None,
        };
        // Only judge tracking while the servo serves a fresh command on fresh data.
        let serving = matches!(
            self.last_status,
            Some(StatusCode::Ok | StatusCode::Scaled | StatusCode::Damped | StatusCode::JointLimit)
        ) && js.stamp_ns.saturating_sub(self.last_rates_stamp_ns) < 20_000_000;
        if commanded.is_some() && !serving {
            sr.untracked_samples += 1;
            self.path_ref = None;
        }
        if let (Some(v), Some((tp, qp)), true) = (commanded, self.last_js, serving) {
            let dt = t - tp;
            if dt > 0.0 {
                // Tool point path against the commanded path, integrated from the segment start.
                let p = frames.tool_point;
                let v_lin: nalgebra::Vector3<f64> = v.fixed_rows::<3>(0).into_owned();
                let reference = match self.path_ref {
                    Some((i, r, v_prev)) if i == idx => r + (v_prev + v_lin) * (0.5 * dt),
                    _ => p,
                };
                self.path_ref = Some((idx, reference, v_lin));
                let err = (p - reference).norm();
                let e = sr.path_error_max_m.get_or_insert(0.0);
                *e = e.max(err);
                // Achieved velocity from consecutive samples.
                if t - seg.start >= SETTLE_S {
                    let qdot = (q - qp) / dt;
                    let achieved = chain.jacobian_from_frames(&frames) * qdot;
                    let d = achieved - v;
                    let acc = &mut self.vel_err[idx];
                    let (lin, ang) = (d.fixed_rows::<3>(0).norm(), d.fixed_rows::<3>(3).norm());
                    acc.0 += lin * lin;
                    acc.1 += ang * ang;
                    acc.2 += 1;
                    self.vel_samples[idx].push((lin, ang));
                }
            }
        }
        self.last_js = Some((t, q));
    }

    fn rates(&mut self, t0: u64, r: &JointRates) {
        if r.seq == self.last_rates_seq {
            return;
        }
        self.last_rates_seq = r.seq;
        self.last_rates_stamp_ns = r.stamp_ns;
        let t = r.stamp_ns.saturating_sub(t0) as f64 * 1e-9;
        let n = self.config.robot.dof();
        let limits = &self.config.robot.limits;
        for i in 0..n {
            let v = r.velocity[i];
            if !v.is_finite() {
                self.report.non_finite_rates += 1;
                continue;
            }
            let ratio = v.abs() / limits.velocity[i];
            if ratio > self.report.max_rate_ratio {
                self.report.max_rate_ratio = ratio;
                self.report.max_rate_joint = i;
            }
        }
        if r.sigma_min >= 0.0 {
            let m = self.report.sigma_min_min.get_or_insert(f64::INFINITY);
            *m = m.min(r.sigma_min);
        }
        let status = StatusCode::from_u32(r.status).unwrap_or(StatusCode::InvalidInput);
        if self.last_status != Some(status) {
            self.last_status = Some(status);
            self.report
                .status_transitions
                .push((t, status.name().to_string()));
        }
        if let Some((idx, _)) = self.scenario.segment_at(t) {
            let sr = &mut self.report.segments[idx];
            let name = status.name().to_string();
            if !sr.statuses.contains(&name) {
                sr.statuses.push(name);
            }
            if r.sigma_min >= 0.0 {
                let m = sr.sigma_min_min.get_or_insert(f64::INFINITY);
                *m = m.min(r.sigma_min);
            }
        }
    }

    fn finish(mut self, sim: Option<SimSummary>) -> DemoReport {
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        for ((sr, (lin, ang, count)), samples) in self
            .report
            .segments
            .iter_mut()
            .zip(self.vel_err.iter())
            .zip(self.vel_samples.iter())
        {
            if *count > 0 {
                sr.linear_velocity_error_rms = Some((lin / *count as f64).sqrt());
                sr.angular_velocity_error_rms = Some((ang / *count as f64).sqrt());
                sr.linear_velocity_error_median = Some(median(samples.iter().map(|s| s.0).collect()));
                sr.angular_velocity_error_median = Some(median(samples.iter().map(|s| s.1).collect()));
            }
        }
        if let Some(s) = &self.status {
            self.report.rejected_joint_state = s.rejected_joint_state;
            self.report.rejected_twist = s.rejected_twist;
            self.report.rejected_jog = s.rejected_jog;
            self.report.missed_periods = s.missed_periods;
            self.report.ticks = s.ticks;
            self.report.latency_ns = LATENCY_NAMES
                .iter()
                .zip(s.latency.iter())
                .map(|(n, l)| (n.to_string(), [l.p50_ns, l.p99_ns, l.p999_ns, l.max_ns]))
                .collect();
        }
        let r = &mut self.report;
        if r.max_rate_ratio > 1.0 + 1e-9 {
            r.failures.push(format!(
                "joint {} rate at {:.4} x its limit",
                r.max_rate_joint + 1,
                r.max_rate_ratio
            ));
        }
        if r.non_finite_rates > 0 {
            r.failures
                .push(format!("{} non-finite rates", r.non_finite_rates));
        }
        match &sim {
            Some(s) if s.violations.total() > 0 => r.failures.push(format!(
                "the simulator counted limit violations: {:?}",
                s.violations
            )),
            None => r.failures.push("no summary from the simulator".into()),
            _ => {}
        }
        r.sim = sim;
        self.report
    }
}

/// The report as text.
pub fn report_text(r: &DemoReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "scenario {} ({:.1} s)", r.scenario, r.duration_s);
    for g in &r.segments {
        let _ = write!(
            s,
            "  {:<22} {:>5.1}s  {:<32}",
            g.name,
            g.start_s,
            g.statuses.join(",")
        );
        if let Some(e) = g.path_error_max_m {
            let _ = write!(s, " path err max {:.2} mm", e * 1e3);
        }
        if let Some(e) = g.linear_velocity_error_rms {
            let _ = write!(s, ", vel err rms {:.2} mm/s", e * 1e3);
        }
        if let Some(e) = g.angular_velocity_error_rms {
            let _ = write!(s, " {:.3} rad/s", e);
        }
        if g.untracked_samples > 0 {
            let _ = write!(s, " ({} samples untracked)", g.untracked_samples);
        }
        let _ = writeln!(s);
    }
    let opt = |v: Option<f64>, scale: f64| v.map_or("-".to_string(), |v| format!("{:.4}", v * scale));
    let _ = writeln!(
        s,
        "closest approach: sigma_min {}, wrist {} mm, shoulder {} mm, elbow {} mm",
        opt(r.sigma_min_min, 1.0),
        opt(r.wrist_distance_min_m, 1e3),
        opt(r.shoulder_distance_min_m, 1e3),
        opt(r.elbow_distance_min_m, 1e3)
    );
    let _ = writeln!(
        s,
        "largest joint rate: {:.1}% of joint {}'s limit",
        r.max_rate_ratio * 100.0,
        r.max_rate_joint + 1
    );
    let trans: Vec<String> = r
        .status_transitions
        .iter()
        .map(|(t, n)| format!("{t:.2}s {n}"))
        .collect();
    let _ = writeln!(s, "status transitions: {}", trans.join(" -> "));
    let _ = writeln!(
        s,
        "rejected inputs: joint_state {}, twist {}, jog {}; missed periods {} of {} ticks",
        r.rejected_joint_state, r.rejected_twist, r.rejected_jog, r.missed_periods, r.ticks
    );
    for (name, [p50, p99, p999, max]) in &r.latency_ns {
        let us = |v: &u64| *v as f64 / 1e3;
        let _ = writeln!(
            s,
            "latency {name:<9} p50 {:>7.1} us  p99 {:>7.1} us  p99.9 {:>7.1} us  max {:>8.1} us",
            us(p50),
            us(p99),
            us(p999),
            us(max)
        );
    }
    if let Some(sim) = &r.sim {
        let _ = writeln!(
            s,
            "simulator: {} ticks, violations {}, round trip p50 {:.1} us p99 {:.1} us",
            sim.ticks,
            sim.violations.total(),
            sim.round_trip.p50_ns as f64 / 1e3,
            sim.round_trip.p99_ns as f64 / 1e3
        );
    }
    if r.failures.is_empty() {
        let _ = writeln!(s, "result: PASS (no limit broken, every rate finite)");
    } else {
        let _ = writeln!(s, "result: FAIL: {}", r.failures.join("; "));
    }
    s
}
