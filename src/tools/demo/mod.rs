//! `servoloop demo`: the daemon and the simulator as separate processes (children of
//! this binary, `tools::child`) on their own iceoryx2 prefix, a scenario played against
//! them, and a report.
//!
//! The demo process is a client of the public contract like any other: it publishes the
//! scenario's commands and watches joint_state, joint_rates and status ([`recorder`]).
//! Beside the contract it reads one thing: the simulator's `--summary-json` line
//! (`tools::sim::SimSummary`, documented in docs/benchmarks.md).

mod adapters;
mod cell;
mod lag_model;
mod recorder;
mod report;

pub use adapters::InterfaceReport;
pub use cell::{ObstacleReport, VIOLATION_TOL_M};
pub use report::{DemoReport, SegmentReport};

use crate::cli::args::{DemoArgs, IpcArgs, RunArgs, SimArgs, SimRobotArgs};
use crate::cli::argv::argv;
use crate::config::{Config, ConfigSource, LoopMode};
use crate::contract::{
    JointJogCommand, JointRates, ObstacleTable, POSE_FRAME_BASE, PoseCommand, StatusCode, TwistCommand,
};
use crate::ipc::{ClientPorts, IpcError, Pub, Sub, receive_newest, send};
use crate::sys::clock::{Ticker, monotonic_ns};
use crate::tools::child::{Child, Output};
use crate::tools::scenario::{Command, Scenario};
use crate::tools::sim::SimSummary;
use recorder::Recorder;
use std::io::Write as _;

use std::time::{Duration, Instant};

/// How long into a segment before velocity errors count (s): the acceleration ramp.
pub const SETTLE_S: f64 = 0.3;

#[derive(Clone, Debug)]
pub struct DemoOptions {
    pub scenario: Scenario,
    /// Passed to both children.
    pub source: ConfigSource,
    /// The daemon's overrides (already validated by the caller's `Config::load`).
    pub rate_hz: Option<f64>,
    pub mode: Option<LoopMode>,
    /// How ideal the simulated robot is.
    pub sim_robot: SimRobotArgs,
    /// Progress line on stderr.
    pub progress: bool,
    /// The daemon records here; the demo replays and plots the recording.
    pub record: Option<std::path::PathBuf>,
    /// Through a robot interface's adapter and emulator instead of the simulator.
    pub interface: Option<crate::cli::adapters::Interface>,
}

impl DemoOptions {
    pub fn new(a: &DemoArgs, scenario: Scenario, source: &ConfigSource) -> Self {
        Self {
            scenario,
            source: source.clone(),
            rate_hz: a.rate,
            mode: a.mode,
            sim_robot: a.robot_model.clone(),
            progress: !a.quiet,
            record: a.record.clone(),
            interface: a.interface,
        }
    }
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
    #[error("the daemon did not take the scenario's obstacle table: {0}")]
    ObstaclesRefused(String),
    #[error("{what} exited with {code:?}: {stderr}")]
    ChildFailed {
        what: String,
        code: Option<i32>,
        stderr: String,
    },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Runs the demo and returns its report (the caller prints it and picks the exit code).
/// `config` must be the configuration with the daemon's overrides applied.
pub fn run(config: &Config, opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    let prefix = format!("sldemo{}_", std::process::id());
    let result = run_on_prefix(config, opts, &prefix);
    crate::ipc::remove_prefix_files(&prefix);
    let mut report = result?;
    if let Some(dir) = &opts.record {
        let r = recorded(dir);
        if let Err(e) = &r.replay {
            report.failures.push(format!("replay of the recording: {e}"));
        }
        report.recording = Some(r);
    }
    Ok(report)
}

/// The demo's recording replayed through this binary's step and drawn.
fn recorded(dir: &std::path::Path) -> report::RecordingReport {
    use crate::recording;
    use crate::tools::{plot, replay};
    let mut out = report::RecordingReport {
        dir: dir.display().to_string(),
        ..report::RecordingReport::default()
    };
    let rec = match recording::read(&[dir.to_path_buf()]) {
        Ok(rec) => rec,
        Err(e) => {
            out.replay = Err(e.to_string());
            return out;
        }
    };
    out.files = rec.files.len();
    out.ticks = rec.ticks.len() as u64;
    out.records_dropped = rec.records_dropped;
    let recorded = crate::config::RecordedConfig {
        raw_json: rec.meta.get("config_json").cloned().unwrap_or_default(),
        urdf: rec.meta.get("urdf").cloned(),
    };
    out.replay = Config::from_recorded(&recorded, &out.dir)
        .map_err(|e| e.to_string())
        .and_then(|config| replay::replay(&rec, &config).map_err(|e| e.to_string()))
        .and_then(|r| {
            if r.identical() {
                Ok(r.ticks)
            } else {
                Err(r.to_string().trim().to_string())
            }
        });
    let svg = dir.join("demo.svg");
    let title = format!("{} demo", rec.meta.get("robot").map_or("?", String::as_str));
    if std::fs::write(&svg, plot::svg(&rec.ticks, &rec.joint_names(), &title)).is_ok() {
        out.plot = Some(svg.display().to_string());
    }
    out
}

/// The demo's own ports: a command source and an observer of everything else.
struct DemoPorts {
    twist: Pub<TwistCommand>,
    jog: Pub<JointJogCommand>,
    pose: Pub<PoseCommand>,
    obstacles: Pub<ObstacleTable>,
    joint_state: Sub<crate::contract::JointState>,
    rates: Sub<JointRates>,
    /// Wakes the demo for each rates sample between its ticks: the lag model needs the
    /// rates as the daemon published them, not one in ten.
    rates_event: iceoryx2::port::listener::Listener<crate::ipc::Ipc>,
    status: Sub<crate::contract::ServoStatus>,
    _ports: ClientPorts,
}

impl DemoPorts {
    fn new(robot: &str, prefix: &str) -> Result<Self, IpcError> {
        let ports = ClientPorts::new("servoloop-demo", robot, Some(prefix))?;
        Ok(Self {
            twist: ports.twist_publisher()?,
            jog: ports.jog_publisher()?,
            pose: ports.pose_publisher()?,
            obstacles: ports.obstacles_publisher()?,
            joint_state: ports.joint_state_subscriber()?,
            rates: ports.rates_subscriber()?,
            rates_event: ports.rates_listener()?,
            status: ports.status_subscriber()?,
            _ports: ports,
        })
    }
}

/// The two children's arguments, typed (rendered to argv by `cli::argv`).
fn children_args(config: &Config, opts: &DemoOptions, prefix: &str) -> (RunArgs, SimArgs) {
    let ipc = IpcArgs {
        robot: None,
        iceoryx_prefix: Some(prefix.to_string()),
    };
    let daemon = RunArgs {
        ipc: ipc.clone(),
        rate: opts.rate_hz,
        // Behind an interface each controller message is answered as it comes.
        mode: opts.mode.or(opts.interface.map(|_| LoopMode::Triggered)),
        summary_interval: 0.0,
        recording: crate::cli::args::RecordArgs {
            record: opts.record.clone(),
            ..Default::default()
        },
        ..RunArgs::default()
    };
    let sim = SimArgs {
        ipc,
        summary_json: true,
        initial: Some(initial_joints(config, opts)),
        robot_model: opts.sim_robot.clone(),
        ..SimArgs::default()
    };
    (daemon, sim)
}

/// Where the simulator starts (rad).
fn initial_joints(config: &Config, opts: &DemoOptions) -> Vec<f64> {
    let n = config.robot().dof();
    match &opts.scenario.initial_joints {
        Some(q) => q.clone(),
        None => config.sim_initial().iter().take(n).copied().collect(),
    }
}

/// Publishes the scenario's obstacles, placed at the tool point of the start pose, and
/// waits until the daemon's status shows it took them; returns them for the report.
fn publish_cell(
    config: &Config,
    opts: &DemoOptions,
    ports: &DemoPorts,
) -> Result<Vec<(String, crate::collision::Obstacle)>, DemoError> {
    let q0 = crate::kinematics::joint_vec(&initial_joints(config, opts));
    let p0 = config.robot().chain.moving_frames(&q0).tool_point;
    let origin = [p0.x, p0.y, p0.z];
    let sc = &opts.scenario;
    let entries: Vec<_> = sc.obstacles.iter().map(|o| o.placed(origin)).collect();
    let refused = |why: String| DemoError::ObstaclesRefused(why);
    let mut cell = Vec::new();
    for (o, e) in sc.obstacles.iter().zip(&entries) {
        match crate::servo::step::entry_obstacle(e, &config.collision().params) {
            Ok(Some(obstacle)) => cell.push((o.name.clone(), obstacle)),
            Ok(None) => {}
            Err(r) => return Err(refused(format!("obstacle {}: {r}", o.name))),
        }
    }
    send(&ports.obstacles, ObstacleTable::new(1, monotonic_ns(), &entries))?;
    let by = Instant::now() + Duration::from_secs(5);
    loop {
        if let (Some(s), _) = receive_newest(&ports.status) {
            if s.obstacle_table_seq == 1 {
                return Ok(cell);
            }
            if s.rejected_obstacles > 0 {
                let reason = crate::contract::RejectReason::ALL
                    .iter()
                    .find(|r| **r as u32 == s.last_reject_reason)
                    .map_or("unknown".to_string(), |r| r.to_string());
                return Err(refused(reason));
            }
        }
        if Instant::now() > by {
            return Err(refused("no status showed it within 5 s".into()));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn spawn(what: &'static str, args: Vec<String>) -> Result<Child, DemoError> {
    Child::servoloop(what, &args).map_err(|source| DemoError::Spawn { what, source })
}

fn failed(what: &str, out: Output) -> DemoError {
    DemoError::ChildFailed {
        what: what.to_string(),
        code: out.code,
        stderr: out.stderr,
    }
}

/// Waits until the daemon answers a joint state (both children are up).
fn wait_ready(ports: &DemoPorts, children: &mut [Option<Child>]) -> Result<(), DemoError> {
    let ready_by = Instant::now() + Duration::from_secs(10);
    loop {
        if let (Some(r), _) = receive_newest(&ports.rates)
            && r.joint_state_seq > 0
        {
            return Ok(());
        }
        for slot in children.iter_mut() {
            if let Some(child) = slot
                && child.exited().is_some()
            {
                let child = slot.take().expect("checked above");
                let name = child.name().to_string();
                return Err(failed(&name, child.wait(Duration::from_secs(1))));
            }
        }
        if Instant::now() > ready_by {
            return Err(DemoError::NotReady("the daemon and simulator"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn run_on_prefix(config: &Config, opts: &DemoOptions, prefix: &str) -> Result<DemoReport, DemoError> {
    let (dargs, sargs) = children_args(config, opts, prefix);
    let cfg_path = &opts.source;
    let ports = DemoPorts::new(&config.robot().name, prefix)?;
    let mut children = vec![Some(spawn("the daemon", argv(cfg_path, &dargs))?)];
    match opts.interface {
        None => children.push(Some(spawn("the simulator", argv(cfg_path, &sargs))?)),
        Some(iface) => {
            let (adapter, emulator) =
                adapters::spawn_children(config, opts, iface, prefix, initial_joints(config, opts))?;
            children.push(Some(adapter));
            children.push(Some(emulator));
        }
    }
    wait_ready(&ports, &mut children)?;
    let mut rec = Recorder::new(config, &opts.scenario);
    if !opts.scenario.obstacles.is_empty() || !config.collision().obstacles.is_empty() {
        let published = if opts.scenario.obstacles.is_empty() {
            Vec::new()
        } else {
            publish_cell(config, opts, &ports)?
        };
        rec.cell = Some(cell::CellWatch::new(config, published));
    }
    play(config, opts, &ports, &mut rec);
    let mut children = children.into_iter().map(|c| c.expect("alive after wait_ready"));
    let daemon = children.next().expect("the daemon");
    if let Some(iface) = opts.interface {
        return finish_interface(config, prefix, &ports, rec, daemon, children.collect(), iface);
    }
    let sim = children.next().expect("the simulator");
    // Stop both: the daemon publishes its final zero, the simulator reports.
    let dout = daemon.stop(Duration::from_secs(5));
    if let (Some(s), _) = receive_newest(&ports.status) {
        rec.take_status(s);
    }
    let sout = sim.stop(Duration::from_secs(5));
    if !dout.success() {
        return Err(failed("the daemon", dout));
    }
    if !sout.success() {
        return Err(failed("the simulator", sout));
    }
    let sim: Option<SimSummary> = sout
        .stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok());
    let mut report = rec.finish(sim);
    finish_report(config, prefix, &mut report);
    Ok(report)
}

/// The interface's run ended: the emulated controller stops first (its counts), then
/// the adapter, then the daemon.
fn finish_interface(
    config: &Config,
    prefix: &str,
    ports: &DemoPorts,
    mut rec: Recorder,
    daemon: Child,
    rest: Vec<Child>,
    iface: crate::cli::adapters::Interface,
) -> Result<DemoReport, DemoError> {
    let mut rest = rest.into_iter();
    let (adapter, emulator) = (
        rest.next().expect("the adapter"),
        rest.next().expect("the emulator"),
    );
    let eout = emulator.stop(Duration::from_secs(5));
    let aout = adapter.stop(Duration::from_secs(5));
    let dout = daemon.stop(Duration::from_secs(5));
    if let (Some(s), _) = receive_newest(&ports.status) {
        rec.take_status(s);
    }
    for (what, out) in [
        ("the emulated controller", &eout),
        ("the adapter", &aout),
        ("the daemon", &dout),
    ] {
        if !out.success() {
            return Err(failed(what, out.clone()));
        }
    }
    rec.sim_expected = false;
    let mut report = rec.finish(None);
    let (r, failures) = adapters::report(iface, &aout.stdout, &eout.stdout);
    report.failures.extend(failures);
    report.interface = Some(r);
    finish_report(config, prefix, &mut report);
    Ok(report)
}

/// The mode as run and the machine's floor, for either kind of run.
fn finish_report(config: &Config, prefix: &str, report: &mut DemoReport) {
    let s = config.servo();
    report.mode = format!("{}{}", s.mode, if s.phase_lock { ", phase-locked" } else { "" });
    // The round trip's floor on this machine, now: one second of the event ping-pong at
    // the loop's rate, its pong at the daemon's priority. A failure to measure it loses
    // the comparison, not the demo.
    let floor = crate::tools::bench::BenchOptions::floor_only(
        s.rate_hz,
        Duration::from_secs(1),
        config.realtime().fifo_priority.map(i64::from),
    );
    report.floor = crate::tools::bench::pingpong_floor(&floor, prefix, false).ok();
}

/// Plays the scenario: its commands at its rate, recording what comes back.
fn play(config: &Config, opts: &DemoOptions, ports: &DemoPorts, rec: &mut Recorder) {
    let sc = &opts.scenario;
    let period_ns = (1e9 / sc.command_rate_hz).round() as u64;
    let t0 = monotonic_ns();
    let mut ticker = Ticker::new(period_ns, t0);
    let mut seq = 0u64;
    // The pose publication last sent: (segment, slot).
    let mut last_pose: Option<(usize, u64)> = None;
    let total = sc.duration();
    let mut progress = Progress::new(opts.progress, total);
    // The newest rates taken between the ticks, judged at the next tick before its command.
    let mut newest: Option<JointRates> = None;
    loop {
        // Until the tick, every rates sample as it comes (the buffer keeps only the newest).
        loop {
            let left = ticker.next_deadline_ns().saturating_sub(monotonic_ns());
            if left == 0 {
                break;
            }
            if crate::ipc::wait_event(&ports.rates_event, left)
                && let (Some(r), _) = receive_newest(&ports.rates)
            {
                rec.rate_sample(t0, &r);
                newest = Some(r);
            }
        }
        let tick = ticker.wait();
        if let Some(r) = newest.take() {
            rec.rates(t0, &r);
        }
        let t = (tick.wake_ns - t0) as f64 * 1e-9;
        if t >= total {
            break;
        }
        seq += 1;
        let stamp_ns = monotonic_ns();
        match sc.command_at(t) {
            Some(Command::Twist { frame, twist }) => {
                let _ = send(&ports.twist, TwistCommand::new(seq, stamp_ns, frame, twist));
            }
            Some(Command::Jog { dof_offset, velocity }) => {
                let dof = config.robot().dof() as u32 + dof_offset;
                let cmd = JointJogCommand {
                    seq,
                    stamp_ns,
                    dof,
                    reserved: 0,
                    velocity,
                };
                let _ = send(&ports.jog, cmd);
            }
            Some(Command::Pose {
                segment,
                slot,
                offset,
                rotation,
                noise,
            }) => {
                // Relative to the tool pose at the segment's start, which the recorder
                // takes from the first joint state it sees in the segment.
                if let Some((p0, r0)) = rec.pose_anchor(segment)
                    && last_pose != Some((segment, slot))
                {
                    last_pose = Some((segment, slot));
                    let position: [f64; 3] =
                        std::array::from_fn(|i| p0[i] + offset[i] + noise * gaussian(segment, slot, i));
                    let q = nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::from(rotation))
                        * nalgebra::UnitQuaternion::from_rotation_matrix(
                            &nalgebra::Rotation3::from_matrix_unchecked(r0),
                        );
                    let cmd = PoseCommand {
                        seq,
                        stamp_ns,
                        frame: POSE_FRAME_BASE,
                        reserved: 0,
                        position,
                        orientation: [q.i, q.j, q.k, q.w],
                    };
                    let _ = send(&ports.pose, cmd);
                }
            }
            None => {}
        }
        while let Ok(Some(s)) = ports.joint_state.receive() {
            rec.joint_state(t0, s.payload());
        }
        if let (Some(r), _) = receive_newest(&ports.rates) {
            rec.rates(t0, &r);
        }
        if let (Some(s), _) = receive_newest(&ports.status) {
            rec.take_status(s);
        }
        let segment = sc.segment_at(t).map(|(_, s)| s.name.as_str()).unwrap_or("");
        progress.show(t, segment, rec.last_status);
    }
    progress.finish();
}

/// A standard normal sample, a pure function of (segment, slot, axis): the same noise on
/// every run (splitmix64 for two uniforms, then Box-Muller).
fn gaussian(segment: usize, slot: u64, axis: usize) -> f64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let key = mix((segment as u64) << 40 ^ slot << 2 ^ axis as u64);
    let u1 = ((mix(key) >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
    let u2 = (mix(key ^ 0xA5A5) >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The progress line: rewritten in place on a terminal, one line a second into a log.
struct Progress {
    on: bool,
    tty: bool,
    total: f64,
    next: f64,
}

impl Progress {
    fn new(on: bool, total: f64) -> Self {
        let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
        Self {
            on,
            tty,
            total,
            next: 0.0,
        }
    }
    fn show(&mut self, t: f64, segment: &str, status: Option<StatusCode>) {
        if !self.on || t < self.next {
            return;
        }
        self.next = t + if self.tty { 0.25 } else { 1.0 };
        let st = status.map(StatusCode::name).unwrap_or("-");
        let line = format!("[demo] {t:5.1}/{:.1} s  {segment:<24} {st:<18}", self.total);
        if self.tty {
            eprint!("\r{line}");
            let _ = std::io::stderr().flush();
        } else {
            eprintln!("{line}");
        }
    }
    fn finish(&self) {
        if self.on && self.tty {
            eprintln!();
        }
    }
}
