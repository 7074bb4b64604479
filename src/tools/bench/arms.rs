//! The servo phase of `bench`: one or several arms, each a `servoloop run` and a
//! `servoloop sim` (children of this binary) under its own robot name on the bench's
//! prefix, all at once for the duration; what each arm's daemon said in its status and
//! its simulator in its summary.

use super::{BenchError, BenchOptions, DaemonAnswers, cpu_ns};
use crate::cli::args::{IpcArgs, RunArgs, SimArgs};
use crate::cli::argv::argv;
use crate::contract::{LatencySummary, ServoStatus, TOPIC_STATUS};
use crate::ipc::{self, receive_newest};
use crate::tools::child::Child;
use crate::tools::sim::{AnswerTally, SimSummary};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How long the daemons may take to publish their first status.
const START_TIMEOUT: Duration = Duration::from_secs(10);

/// One arm to run: its robot name (`None`: the configuration's) and its output folder
/// (`daemon/` and `sim/` go under it).
pub(super) struct Arm {
    pub robot: Option<String>,
    pub dir: PathBuf,
}

/// What one arm measured.
pub(super) struct ArmOutcome {
    pub sim: SimSummary,
    pub last_status: Option<ServoStatus>,
    /// CPU use (fraction of one core) over the steady part: the daemon, the simulator.
    pub daemon_cpu: Option<f64>,
    pub sim_cpu: Option<f64>,
    /// Daemon CPU time per tick over the steady part (ns).
    pub cpu_ns_per_tick: f64,
}

/// What one arm measured, against a reference round trip of the same run (the single
/// arm's for `--arms`, the mode's floor for `--all-modes`).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ArmFigures {
    pub round_trip: LatencySummary,
    /// The round trip's p50 and p99 over the reference's.
    pub p50_ratio: f64,
    pub p99_ratio: f64,
    pub answers: AnswerTally,
    pub daemon_answers: DaemonAnswers,
    pub missed_periods: u64,
    pub ticks: u64,
    /// The daemon's CPU use over the steady part (fraction of one core).
    pub daemon_cpu: f64,
}

/// One arm's row of `bench --arms N` (JSON `arms`): its figures against the single arm.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ArmReport {
    pub robot: String,
    #[serde(flatten)]
    pub figures: ArmFigures,
}

/// The children's arguments for one arm, typed (rendered to argv by `cli::argv`).
fn children_args(o: &BenchOptions, prefix: &str, arm: &Arm) -> (RunArgs, SimArgs) {
    let ipc = IpcArgs {
        robot: arm.robot.clone(),
        iceoryx_prefix: Some(prefix.into()),
    };
    let daemon = RunArgs {
        ipc: ipc.clone(),
        rate: Some(o.rate_hz),
        mode: Some(o.mode),
        phase_lock: o.phase_lock,
        no_phase_lock: !o.phase_lock,
        summary_interval: 0.0,
        fifo_priority: o.fifo_priority,
        cpu: o.daemon_cpu.into_iter().collect(),
        histogram_dir: Some(arm.dir.join("daemon")),
        ..RunArgs::default()
    };
    let sim = SimArgs {
        ipc,
        rate: o.rate_hz,
        summary_json: true,
        spin_us: super::modes::sim_spin_us(o.sim_spin_us, o.mode, o.rate_hz),
        cycle_spin_us: o.sim_cycle_spin_us,
        histogram_dir: Some(arm.dir.join("sim")),
        cpu: o.sim_cpu,
        fifo_priority: o.sim_fifo,
        ..SimArgs::default()
    };
    (daemon, sim)
}

/// Runs every arm at once for the duration.
pub(super) fn run(o: &BenchOptions, prefix: &str, arms: &[Arm]) -> Result<Vec<ArmOutcome>, BenchError> {
    let mut children = Vec::new();
    for arm in arms {
        let (dargs, sargs) = children_args(o, prefix, arm);
        let daemon = Child::servoloop("daemon", &argv(&o.source, &dargs))?;
        let sim = Child::servoloop("simulator", &argv(&o.source, &sargs))?;
        children.push((daemon, sim));
    }
    let cfg = ipc::iceoryx_config(Some(prefix))?;
    let node = ipc::create_node("servoloop-bench", &cfg)?;
    let mut status = Vec::new();
    for arm in arms {
        let robot = arm.robot.as_deref().unwrap_or(&o.robot);
        status.push(ipc::subscriber::<ServoStatus>(&node, robot, TOPIC_STATUS)?);
    }
    let n = arms.len();
    let mut last: Vec<Option<ServoStatus>> = vec![None; n];
    let children = wait_until_up(children, &status, &mut last)?;
    // CPU per tick over the steady part only (start-up work excluded): from the first
    // status after 0.5 s to the last one.
    let mut first: Vec<Option<(ServoStatus, u64, u64, Instant)>> = vec![None; n];
    let t_start = Instant::now();
    while t_start.elapsed() < o.duration {
        for (i, sub) in status.iter().enumerate() {
            if let (Some(s), _) = receive_newest(sub) {
                let (daemon, sim) = &children[i];
                if first[i].is_none()
                    && t_start.elapsed() > Duration::from_millis(500)
                    && let (Some(d), Some(c)) = (cpu_ns(daemon.id()), cpu_ns(sim.id()))
                {
                    first[i] = Some((s, d, c, Instant::now()));
                }
                last[i] = Some(s);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let ends: Vec<_> = children
        .iter()
        .map(|(d, s)| (cpu_ns(d.id()), cpu_ns(s.id()), Instant::now()))
        .collect();
    let mut outcomes = Vec::new();
    let mut failure = None;
    for (i, (daemon, sim)) in children.into_iter().enumerate() {
        let sim_out = stop_child(sim);
        let daemon_out = stop_child(daemon);
        let (sim_out, _) = match (sim_out, daemon_out) {
            (Ok(s), Ok(d)) => (s, d),
            (Err(e), _) | (_, Err(e)) => {
                failure.get_or_insert(e);
                continue;
            }
        };
        let sim: SimSummary = sim_out
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str(l).ok())
            .ok_or_else(|| BenchError::Failed("no summary from the simulator".into()))?;
        let mut outcome = ArmOutcome {
            sim,
            last_status: last[i],
            daemon_cpu: None,
            sim_cpu: None,
            cpu_ns_per_tick: 0.0,
        };
        if let (Some((s0, d0, c0, t0)), (Some(d1), Some(c1), t1)) = (first[i], ends[i]) {
            let wall = t1.duration_since(t0).as_nanos().max(1) as f64;
            outcome.daemon_cpu = Some(d1.saturating_sub(d0) as f64 / wall);
            outcome.sim_cpu = Some(c1.saturating_sub(c0) as f64 / wall);
            if let Some(s) = last[i]
                && s.ticks > s0.ticks
            {
                outcome.cpu_ns_per_tick = d1.saturating_sub(d0) as f64 / (s.ticks - s0.ticks) as f64;
            }
        }
        outcomes.push(outcome);
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(outcomes),
    }
}

/// Waits until every arm is up, `last` holding each one's newest status: the duration
/// counts from then. Up means its daemon has published a status that shows a joint state
/// from its simulator: a daemon or a simulator that starts slowly on a loaded machine (a
/// busy-polling daemon at real-time priority leaves the simulator's start-up one core
/// shared with everything else) must not eat the measurement. An arm not up within
/// `START_TIMEOUT` stops every child and is the error, with what the children said.
fn wait_until_up(
    children: Vec<(Child, Child)>,
    status: &[ipc::Sub<ServoStatus>],
    last: &mut [Option<ServoStatus>],
) -> Result<Vec<(Child, Child)>, BenchError> {
    let up = |s: &Option<ServoStatus>| s.is_some_and(|s| s.last_joint_state_seq > 0);
    let up_by = Instant::now() + START_TIMEOUT;
    while !last.iter().all(up) && Instant::now() < up_by {
        for (i, sub) in status.iter().enumerate() {
            if let (Some(s), _) = receive_newest(sub) {
                last[i] = Some(s);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if let Some(i) = last.iter().position(|s| !up(s)) {
        let what = if last[i].is_none() {
            "its daemon published no status"
        } else {
            "its daemon saw no joint state from its simulator"
        };
        let mut said = String::new();
        for (daemon, sim) in children {
            for out in [
                sim.stop(Duration::from_secs(2)),
                daemon.stop(Duration::from_secs(2)),
            ] {
                said.push_str(out.stderr.trim());
            }
        }
        return Err(BenchError::Failed(format!(
            "arm {} did not start within {START_TIMEOUT:?}: {what}. {said}",
            i + 1
        )));
    }
    Ok(children)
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

impl ArmFigures {
    pub(super) fn of(a: &ArmOutcome, reference: &LatencySummary) -> Self {
        let rt = a.sim.round_trip;
        Self {
            round_trip: rt,
            p50_ratio: rt.p50_ns as f64 / reference.p50_ns.max(1) as f64,
            p99_ratio: rt.p99_ns as f64 / reference.p99_ns.max(1) as f64,
            answers: a.sim.answers,
            daemon_answers: a.last_status.as_ref().map(DaemonAnswers::of).unwrap_or_default(),
            missed_periods: a.last_status.map_or(0, |s| s.missed_periods),
            ticks: a.last_status.map_or(0, |s| s.ticks),
            daemon_cpu: a.daemon_cpu.unwrap_or(f64::NAN),
        }
    }
}
