//! `servoloop emulate egm`: the robot controller's side of EGM, to test the adapter and
//! the whole chain without a robot. Every cycle it sends an `EgmRobot` with the joints it
//! has, takes the reply that names that message's sequence number, and moves the joints
//! by the commanded speed through a lag model: a dead time, then a first-order filter
//! (what users measure on a real controller: 40-80 ms from command to motion). It applies
//! EGM's stop rules:
//!
//! - **communication timeout**: no valid reply for `comm_timeout` -> the motion stops
//!   (speed zero at once, as the controller's EGM stops with its error);
//! - **speed limit**: a speed reference beyond a joint's limit -> stop;
//! - **position deviation**: a position reference further than `max_position_deviation`
//!   from where the joint is -> stop.
//!
//! After a stop the emulator resumes on the next valid reply (a RAPID program restarting
//! EGMRunJoint). Late replies (for an older message), missing ones, violations and stops
//! are counted and printed as JSON at exit.

use crate::adapters::egm::wire::{
    EgmFeedBack, EgmHeader, EgmJoints, EgmMciState, EgmMotorState, EgmPlanned, EgmRapidCtrlExecState,
    EgmRobot, EgmSensor, MciStateType, MessageType, MotorStateType, RapidCtrlExecStateType,
};
use crate::ipc::monotonic_ns;
pub use crate::tools::emulate::motion::Lag;
use crate::tools::emulate::motion::{Motion, recv_until, start_and_limits};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// EGM's defaults: ABB's EGM filter on the speed reference and the controller's
/// pipeline, set so the whole command-to-motion lag is about 48 ms (the middle of the
/// 40-80 ms users report): 12 ms dead time (three 4 ms cycles) and a 36 ms time constant.
pub const EGM_LAG: Lag = Lag {
    dead_s: 0.012,
    tau_s: 0.036,
};

#[derive(Clone, Debug, PartialEq)]
pub struct EmulatorOptions {
    /// The adapter's address.
    pub target: SocketAddr,
    pub cycle: Duration,
    /// Start joints (deg), one per axis.
    pub initial_deg: Vec<f64>,
    pub lag: Lag,
    pub comm_timeout: Duration,
    /// Per-axis speed limit (deg/s).
    pub max_speed_deg_s: Vec<f64>,
    pub max_position_deviation_deg: f64,
    pub duration: Option<Duration>,
}

impl EmulatorOptions {
    /// From the command line: the start joints as given (rad, one per joint) or
    /// `sim.initial_joints`, through `[egm]`'s map; the speed limits the model's.
    pub fn from_args(
        e: &crate::cli::args::EmulateEgmArgs,
        config: &crate::config::Config,
    ) -> Result<Self, crate::cli::UsageError> {
        let map = config.egm();
        let (q, limits) = start_and_limits(e.initial.as_deref(), config)?;
        Ok(Self {
            target: e.target,
            cycle: Duration::from_secs_f64(e.cycle),
            initial_deg: map.to_axis_degrees(&q, map.axes()),
            lag: Lag {
                dead_s: e.dead_time,
                tau_s: e.time_constant,
            },
            comm_timeout: Duration::from_secs_f64(e.comm_timeout),
            max_speed_deg_s: map
                .to_axis_speeds(&limits, map.axes())
                .iter()
                .map(|v| v.abs())
                .collect(),
            max_position_deviation_deg: e.max_position_deviation,
            duration: e.duration.map(Duration::from_secs_f64),
        })
    }
}

/// What the emulated robot saw.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct EmulatorReport {
    pub cycles: u64,
    pub replies_on_time: u64,
    /// Replies for an older message than the last one sent.
    pub late_replies: u64,
    /// Cycles that ended without the reply to their message.
    pub missing_replies: u64,
    pub malformed_replies: u64,
    pub speed_limit_violations: u64,
    pub position_deviation_violations: u64,
    pub comm_timeouts: u64,
    /// Motion stops (each by one of the rules above).
    pub stops: u64,
    /// The joints (deg) at the end.
    pub final_deg: Vec<f64>,
}

/// A controller's message: header, feedback and planned joints `q` (deg), motors on, EGM
/// running.
pub fn robot_message(seqno: u32, tm: u32, q: &[f64]) -> EgmRobot {
    let joints = || EgmJoints { joints: q.to_vec() };
    EgmRobot {
        header: Some(EgmHeader {
            seqno: Some(seqno),
            tm: Some(tm),
            mtype: Some(MessageType::Data as i32),
        }),
        feed_back: Some(EgmFeedBack {
            joints: Some(joints()),
            ..Default::default()
        }),
        planned: Some(EgmPlanned {
            joints: Some(joints()),
            ..Default::default()
        }),
        motor_state: Some(EgmMotorState {
            state: MotorStateType::MotorsOn as i32,
        }),
        mci_state: Some(EgmMciState {
            state: MciStateType::MciRunning as i32,
        }),
        mci_convergence_met: Some(true),
        rapid_exec_state: Some(EgmRapidCtrlExecState {
            state: RapidCtrlExecStateType::RapidRunning as i32,
        }),
        ..Default::default()
    }
}

/// The speed and position references of a reply, `axes` long each, if it has them.
fn references(r: &EgmSensor, axes: usize) -> Option<(Vec<f64>, Vec<f64>)> {
    let speed = r.speed_ref.as_ref()?.joints.as_ref()?.joints.clone();
    let pos = r.planned.as_ref()?.joints.as_ref()?.joints.clone();
    (speed.len() >= axes && pos.len() >= axes && speed.iter().chain(&pos).all(|x| x.is_finite()))
        .then_some((speed, pos))
}

/// Runs the robot side until `shutdown` or the duration.
pub fn run(o: &EmulatorOptions, shutdown: &AtomicBool) -> std::io::Result<EmulatorReport> {
    let sock = UdpSocket::bind(("127.0.0.1", 0))?;
    sock.connect(o.target)?;
    sock.set_nonblocking(true)?;
    let cycle_s = o.cycle.as_secs_f64();
    let axes = o.initial_deg.len();
    let mut motion = Motion::new(o.initial_deg.clone(), o.lag, cycle_s);
    let mut report = EmulatorReport::default();
    let start = monotonic_ns();
    let end = o.duration.map(|d| start + d.as_nanos() as u64);
    let period = o.cycle.as_nanos() as u64;
    let timeout_cycles = (o.comm_timeout.as_nanos() as u64 / period.max(1)).max(1);
    let (mut seqno, mut since_reply, mut stopped) = (0u32, 0u64, false);
    let mut buf = vec![0u8; 65536];
    let mut next = start;
    while !shutdown.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        // A controller's cycle is a hardware clock's: after a stall, the next message goes
        // at the next slot, not in a burst that catches up.
        let now = monotonic_ns();
        if now > next + period {
            next = now;
        }
        seqno = seqno.wrapping_add(1);
        let tm = ((monotonic_ns() - start) / 1_000_000) as u32;
        let msg = prost::Message::encode_to_vec(&robot_message(seqno, tm, &motion.q));
        let _ = sock.send(&msg);
        report.cycles += 1;
        next += period;
        // Replies until the next cycle: the one for this message is the command.
        let mut command = None;
        while let Some(n) = recv_until(&sock, &mut buf, next) {
            let Ok(r) = <EgmSensor as prost::Message>::decode(&buf[..n]) else {
                report.malformed_replies += 1;
                continue;
            };
            match r.header.as_ref().and_then(|h| h.seqno) {
                Some(s) if s == seqno => match references(&r, axes) {
                    Some(refs) => command = Some(refs),
                    None => report.malformed_replies += 1,
                },
                _ => report.late_replies += 1,
            }
        }
        let Some((speed, pos)) = command else {
            report.missing_replies += 1;
            since_reply += 1;
            if since_reply == timeout_cycles && !stopped {
                report.comm_timeouts += 1;
                report.stops += 1;
                stopped = true;
                motion.stop();
            }
            motion.step(vec![0.0; axes], cycle_s);
            continue;
        };
        report.replies_on_time += 1;
        since_reply = 0;
        let over_speed = speed.iter().zip(&o.max_speed_deg_s).any(|(v, m)| v.abs() > *m);
        let deviation = pos
            .iter()
            .zip(&motion.q)
            .any(|(p, q)| (p - q).abs() > o.max_position_deviation_deg);
        report.speed_limit_violations += u64::from(over_speed);
        report.position_deviation_violations += u64::from(deviation);
        if over_speed || deviation {
            if !stopped {
                report.stops += 1;
                stopped = true;
            }
            motion.stop();
            motion.step(vec![0.0; axes], cycle_s);
            continue;
        }
        stopped = false;
        motion.step(speed[..axes].to_vec(), cycle_s);
    }
    report.final_deg = motion.q.clone();
    Ok(report)
}
