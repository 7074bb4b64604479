//! The EGM adapter's loop: one UDP socket, the robot's messages in, the replies back to
//! the address each came from. Each message is published as a joint state and answered
//! with the daemon's rates for it, or with zero speed when they do not come within
//! `answer_timeout` (the robot's cycle must be kept: a late answer is worth less than a
//! safe one on time). A message that does not read is dropped, counted and not answered:
//! the robot's own communication timeout then stops it, as it should when its sensor
//! talks nonsense.

use super::{JointMap, Reject, joint_state, read_robot, reply};
use crate::ipc::{self, ClientPorts, IpcError, monotonic_ns};
use hdrhistogram::Histogram;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The adapter's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterOptions {
    pub robot: String,
    pub prefix: Option<String>,
    /// Where the robot's messages come (the UdpUc device's remote port on the controller).
    pub listen: SocketAddr,
    pub map: JointMap,
    /// The EGM cycle (s): how far ahead the position reference is put.
    pub cycle_s: f64,
    /// The longest wait for the daemon's answer before a zero-speed reply.
    pub answer_timeout: Duration,
    pub duration: Option<Duration>,
}

#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    #[error("UDP {what}: {source}")]
    Udp { what: String, source: std::io::Error },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// What the adapter did, printed as JSON when it stops.
#[derive(Debug)]
pub struct AdapterReport {
    pub messages: u64,
    pub answered: u64,
    /// Zero-speed replies: no answer from the daemon within `answer_timeout`.
    pub unanswered: u64,
    pub malformed: u64,
    pub missing_fields: u64,
    pub bad_joints: u64,
    /// Header sequence numbers that went backwards or skipped (lost or reordered).
    pub sequence_gaps: u64,
    pub send_failures: u64,
    /// Robot message in -> reply out (ns).
    pub in_to_out: Histogram<u64>,
}

impl AdapterReport {
    pub fn json(&self) -> serde_json::Value {
        let h = &self.in_to_out;
        serde_json::json!({
            "messages": self.messages,
            "answered": self.answered,
            "unanswered": self.unanswered,
            "malformed": self.malformed,
            "missing_fields": self.missing_fields,
            "bad_joints": self.bad_joints,
            "sequence_gaps": self.sequence_gaps,
            "send_failures": self.send_failures,
            "in_to_out_p50_ns": h.value_at_quantile(0.5),
            "in_to_out_p99_ns": h.value_at_quantile(0.99),
            "in_to_out_p999_ns": h.value_at_quantile(0.999),
            "in_to_out_max_ns": h.max(),
        })
    }
}

/// Runs until `shutdown` or the duration.
pub fn run(o: &AdapterOptions, shutdown: &AtomicBool) -> Result<AdapterReport, AdapterError> {
    let udp = |what: &str| {
        let what = what.to_string();
        move |source| AdapterError::Udp { what, source }
    };
    let sock = UdpSocket::bind(o.listen).map_err(udp(&format!("binding {}", o.listen)))?;
    // Wakes to look at the shutdown flag when the robot is silent.
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(udp("setting the read timeout"))?;
    let ports = ClientPorts::new("servoloop-egm", &o.robot, o.prefix.as_deref())?;
    let js = ports.joint_state_publisher()?;
    let notify = ports.joint_state_notifier()?;
    let mut answers = ports.answer_wait(Duration::ZERO)?;
    let mut report = AdapterReport {
        messages: 0,
        answered: 0,
        unanswered: 0,
        malformed: 0,
        missing_fields: 0,
        bad_joints: 0,
        sequence_gaps: 0,
        send_failures: 0,
        in_to_out: crate::daemon::latency::new_histogram(),
    };
    let end = o.duration.map(|d| monotonic_ns() + d.as_nanos() as u64);
    let mut buf = vec![0u8; 65536];
    let mut out = Vec::with_capacity(512);
    let (mut seq, mut last_seqno) = (0u64, None::<u32>);
    while !shutdown.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        let (n, from) = match sock.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(udp("receiving")(e)),
        };
        let t_in = monotonic_ns();
        report.messages += 1;
        let sample = match read_robot(&buf[..n], &o.map) {
            Ok(s) => s,
            Err(r) => {
                *match r {
                    Reject::Decode => &mut report.malformed,
                    Reject::Missing => &mut report.missing_fields,
                    Reject::Joints => &mut report.bad_joints,
                } += 1;
                continue;
            }
        };
        if last_seqno.is_some_and(|l| sample.seqno != l.wrapping_add(1)) {
            report.sequence_gaps += 1;
        }
        last_seqno = Some(sample.seqno);
        seq += 1;
        let answer = match ipc::send(&js, joint_state(&sample, &o.map, seq, t_in)) {
            Ok(()) => {
                let _ = notify.notify();
                answers.wait_for(seq, o.answer_timeout)
            }
            Err(_) => None,
        };
        match answer {
            Some(_) => report.answered += 1,
            None => report.unanswered += 1,
        }
        let r = reply(&sample, answer.as_ref(), &o.map, o.cycle_s);
        out.clear();
        prost::Message::encode(&r, &mut out).expect("a Vec grows");
        if sock.send_to(&out, from).is_err() {
            report.send_failures += 1;
        }
        report
            .in_to_out
            .saturating_record(monotonic_ns().saturating_sub(t_in).max(1));
    }
    Ok(report)
}
