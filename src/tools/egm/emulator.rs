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

use super::wire::{
    EgmFeedBack, EgmHeader, EgmJoints, EgmMciState, EgmMotorState, EgmPlanned, EgmRapidCtrlExecState,
    EgmRobot, EgmSensor, MciStateType, MessageType, MotorStateType, RapidCtrlExecStateType,
};
use crate::ipc::monotonic_ns;
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The controller's command-to-motion lag: `dead_s` of dead time, then a first-order
/// filter of time constant `tau_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lag {
    pub dead_s: f64,
    pub tau_s: f64,
}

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

/// The robot's motion state: the joints, their speed after the filter, the commands on
/// their way through the dead time.
struct Motion {
    q: Vec<f64>,
    v: Vec<f64>,
    pipeline: VecDeque<Vec<f64>>,
    alpha: f64,
}

impl Motion {
    fn new(q: Vec<f64>, lag: Lag, cycle_s: f64) -> Self {
        let n = q.len();
        let delay = (lag.dead_s / cycle_s).round() as usize;
        Self {
            v: vec![0.0; n],
            pipeline: std::iter::repeat_n(vec![0.0; n], delay).collect(),
            alpha: 1.0 - (-cycle_s / lag.tau_s.max(1e-9)).exp(),
            q,
        }
    }

    /// One cycle with commanded speed `cmd` (deg/s).
    fn step(&mut self, cmd: Vec<f64>, cycle_s: f64) {
        self.pipeline.push_back(cmd);
        let applied = self.pipeline.pop_front().unwrap_or_default();
        for (i, v) in self.v.iter_mut().enumerate() {
            *v += (applied.get(i).copied().unwrap_or(0.0) - *v) * self.alpha;
        }
        for (q, v) in self.q.iter_mut().zip(&self.v) {
            *q += v * cycle_s;
        }
    }

    /// A stop: speed zero at once, nothing left in the pipeline.
    fn stop(&mut self) {
        self.v.iter_mut().for_each(|v| *v = 0.0);
        self.pipeline
            .iter_mut()
            .for_each(|c| c.iter_mut().for_each(|x| *x = 0.0));
    }
}

fn robot_message(seqno: u32, tm: u32, q: &[f64]) -> EgmRobot {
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

/// The next datagram on a non-blocking socket, waiting for it until `deadline_ns`
/// (CLOCK_MONOTONIC). `ppoll`, not the socket's receive timeout: that one counts in
/// scheduler ticks (4 ms with CONFIG_HZ=250), as long as a whole EGM cycle.
fn recv_until(sock: &UdpSocket, buf: &mut [u8], deadline_ns: u64) -> Option<usize> {
    use std::os::fd::AsRawFd;
    loop {
        // Nothing yet, a signal, or the error of an earlier send (no one listens on the
        // adapter's port: ICMP's port unreachable): wait on until the deadline.
        if let Ok(n) = sock.recv(buf) {
            return Some(n);
        }
        let left = deadline_ns.saturating_sub(monotonic_ns());
        if left == 0 {
            return None;
        }
        let mut fd = libc::pollfd {
            fd: sock.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: (left / 1_000_000_000) as libc::time_t,
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: one pollfd and a timespec we own, no signal mask.
        unsafe { libc::ppoll(&mut fd, 1, &ts, std::ptr::null()) };
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The lag model's step response: nothing during the dead time, then 63% of the
    /// command after one time constant.
    #[test]
    fn the_lag_is_a_dead_time_then_a_first_order_filter() {
        let lag = Lag {
            dead_s: 0.012,
            tau_s: 0.036,
        };
        let mut m = Motion::new(vec![0.0], lag, 0.004);
        for _ in 0..3 {
            m.step(vec![10.0], 0.004);
            assert_eq!(m.v[0], 0.0);
        }
        for _ in 0..9 {
            m.step(vec![10.0], 0.004);
        }
        assert!(
            (m.v[0] - 10.0 * (1.0 - (-1.0f64).exp())).abs() < 0.05,
            "{}",
            m.v[0]
        );
        m.stop();
        m.step(vec![0.0], 0.004);
        assert_eq!(m.v[0], 0.0);
    }
}
