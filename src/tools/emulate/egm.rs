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
use crate::tools::emulate::cycle::{self, Controller, CycleCounts, Reply};
pub use crate::tools::emulate::motion::Lag;
use crate::tools::emulate::motion::{ArmMotion, start_and_limits};
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;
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
    #[serde(flatten)]
    pub counts: CycleCounts,
    /// Cycles that ended without the reply to their message.
    pub missing_replies: u64,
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
    let cycle_s = o.cycle.as_secs_f64();
    let mut motion = ArmMotion::new(o.initial_deg.clone(), o.lag, cycle_s);
    let period = o.cycle.as_nanos() as u64;
    let mut c = Egm {
        o,
        report: EmulatorReport::default(),
        start: monotonic_ns(),
        seqno: 0,
        since_reply: 0,
        stopped: false,
        timeout_cycles: (o.comm_timeout.as_nanos() as u64 / period.max(1)).max(1),
    };
    cycle::run(&mut c, &mut motion, (o.target, o.cycle, o.duration), shutdown)?;
    c.report.final_deg = motion.q.clone();
    Ok(c.report)
}

/// EGM's side of the cycle loop: the header's sequence number matches a reply to its
/// message, and the stop rules of the module's header.
struct Egm<'a> {
    o: &'a EmulatorOptions,
    report: EmulatorReport,
    /// The controller's clock's origin: the header's `tm` is ms since.
    start: u64,
    seqno: u32,
    /// Cycles since the last answer, against the communication timeout in cycles.
    since_reply: u64,
    stopped: bool,
    timeout_cycles: u64,
}

impl Controller for Egm<'_> {
    /// The speed and position references (deg/s, deg).
    type Command = (Vec<f64>, Vec<f64>);

    fn message(&mut self, q: &[f64]) -> Vec<u8> {
        self.seqno = self.seqno.wrapping_add(1);
        let tm = ((monotonic_ns() - self.start) / 1_000_000) as u32;
        prost::Message::encode_to_vec(&robot_message(self.seqno, tm, q))
    }

    fn read(&self, bytes: &[u8]) -> Reply<Self::Command> {
        let Ok(r) = <EgmSensor as prost::Message>::decode(bytes) else {
            return Reply::Malformed;
        };
        match r.header.as_ref().and_then(|h| h.seqno) {
            Some(s) if s == self.seqno => match references(&r, self.o.initial_deg.len()) {
                Some(refs) => Reply::Answer(refs),
                None => Reply::Malformed,
            },
            _ => Reply::Late,
        }
    }

    fn counts(&mut self) -> &mut CycleCounts {
        &mut self.report.counts
    }

    fn unanswered(&mut self, motion: &mut ArmMotion, cycle_s: f64) -> ControlFlow<()> {
        self.report.missing_replies += 1;
        self.since_reply += 1;
        if self.since_reply == self.timeout_cycles && !self.stopped {
            self.report.comm_timeouts += 1;
            self.report.stops += 1;
            self.stopped = true;
            motion.stop();
        }
        motion.step(vec![0.0; motion.q.len()], cycle_s);
        ControlFlow::Continue(())
    }

    fn answered(&mut self, (speed, pos): Self::Command, motion: &mut ArmMotion, cycle_s: f64) {
        self.since_reply = 0;
        let o = self.o;
        let over_speed = speed.iter().zip(&o.max_speed_deg_s).any(|(v, m)| v.abs() > *m);
        let deviation = pos
            .iter()
            .zip(&motion.q)
            .any(|(p, q)| (p - q).abs() > o.max_position_deviation_deg);
        self.report.speed_limit_violations += u64::from(over_speed);
        self.report.position_deviation_violations += u64::from(deviation);
        let axes = motion.q.len();
        if over_speed || deviation {
            if !self.stopped {
                self.report.stops += 1;
                self.stopped = true;
            }
            motion.stop();
            motion.step(vec![0.0; axes], cycle_s);
            return;
        }
        self.stopped = false;
        motion.step(speed[..axes].to_vec(), cycle_s);
    }
}
