//! The adapters' loop: one UDP socket, the robot's messages in, the replies back to the
//! address each came from. Each message is published as a joint state and answered
//! with the daemon's rates for it, or with zero speed when they do not come within
//! `answer_timeout` (the robot's cycle must be kept: a late answer is worth less than a
//! safe one on time). A message that does not read is dropped, counted and not answered:
//! the robot's own communication timeout then stops it, as it should when its sensor
//! talks nonsense.

use super::{Protocol, Reject, joint_state};
use crate::ipc::{self, ClientPorts, IpcError, monotonic_ns};
use hdrhistogram::Histogram;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The default busy-poll for the daemon's answer (s): above its usual triggered answer
/// (100-300 us on the machines measured), an eighth of the fastest cycle. Measured with
/// `bench --interface egm`, side by side, it took the adapter's path from 1.20-1.32x its
/// parts to 0.98-1.09x at p50.
pub const DEFAULT_ANSWER_SPIN_S: f64 = 0.0005;

/// The adapter's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterOptions {
    pub robot: String,
    pub prefix: Option<String>,
    /// Where the robot's messages come (EGM's UdpUc device, RSI's ETHERNET object).
    pub listen: SocketAddr,
    /// The longest wait for the daemon's answer before a zero-speed reply.
    pub answer_timeout: Duration,
    /// The busy-poll for the answer before the blocking wait, at most `answer_timeout`.
    pub answer_spin: Duration,
    pub duration: Option<Duration>,
}

impl AdapterOptions {
    /// From the command line: the robot and prefix as given or the configuration's, the
    /// interface's port unless `--listen` says otherwise, half a cycle for the answer,
    /// [`DEFAULT_ANSWER_SPIN_S`] of it spent polling.
    pub fn from_args(
        a: &crate::cli::args::AdapterArgs,
        port: u16,
        cycle_s: f64,
        config: &crate::config::Config,
    ) -> Self {
        let answer_timeout = a.answer_timeout.unwrap_or(cycle_s / 2.0);
        Self {
            robot: a.ipc.robot.clone().unwrap_or_else(|| config.robot().name.clone()),
            prefix: a.ipc.iceoryx_prefix.clone(),
            listen: a.listen.unwrap_or_else(|| SocketAddr::from(([0, 0, 0, 0], port))),
            answer_timeout: Duration::from_secs_f64(answer_timeout),
            answer_spin: Duration::from_secs_f64(
                a.answer_spin.unwrap_or(DEFAULT_ANSWER_SPIN_S).min(answer_timeout),
            ),
            duration: a.duration.map(Duration::from_secs_f64),
        }
    }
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
    /// Message ids that went backwards or skipped (lost or reordered).
    pub sequence_gaps: u64,
    pub send_failures: u64,
    /// Robot message in -> reply out (ns).
    pub in_to_out: Histogram<u64>,
    /// The interface's own counts ([`Protocol::counts`]).
    pub protocol: Vec<(&'static str, u64)>,
}

impl AdapterReport {
    pub fn json(&self) -> serde_json::Value {
        let h = &self.in_to_out;
        let mut v = serde_json::json!({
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
        });
        for (k, n) in &self.protocol {
            v[*k] = (*n).into();
        }
        v
    }
}

/// Runs until `shutdown` or the duration; `name` is the node's (`servoloop-egm`).
pub fn run(
    name: &str,
    proto: &dyn Protocol,
    o: &AdapterOptions,
    shutdown: &AtomicBool,
) -> Result<AdapterReport, AdapterError> {
    let udp = |what: &str| {
        let what = what.to_string();
        move |source| AdapterError::Udp { what, source }
    };
    let sock = UdpSocket::bind(o.listen).map_err(udp(&format!("binding {}", o.listen)))?;
    // Wakes to look at the shutdown flag when the robot is silent.
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(udp("setting the read timeout"))?;
    let ports = ClientPorts::new(name, &o.robot, o.prefix.as_deref())?;
    let js = ports.joint_state_publisher()?;
    let notify = ports.joint_state_notifier()?;
    let mut answers = ports.answer_wait(o.answer_spin)?;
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
        protocol: Vec::new(),
    };
    let end = o.duration.map(|d| monotonic_ns() + d.as_nanos() as u64);
    let mut buf = vec![0u8; 65536];
    let mut out = Vec::with_capacity(512);
    let (mut seq, mut last_id) = (0u64, None::<u64>);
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
        let sample = match proto.read(&buf[..n]) {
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
        if last_id.is_some_and(|l| !proto.follows(l, sample.id)) {
            report.sequence_gaps += 1;
        }
        last_id = Some(sample.id);
        seq += 1;
        let answer = match ipc::send(&js, joint_state(&sample, proto.dof(), seq, t_in)) {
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
        proto.reply(&sample, answer.as_ref(), &mut out);
        if sock.send_to(&out, from).is_err() {
            report.send_failures += 1;
        }
        report
            .in_to_out
            .saturating_record(monotonic_ns().saturating_sub(t_in).max(1));
    }
    report.protocol = proto.counts();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::args::AdapterArgs;
    use crate::config::{Config, ConfigSource, Overrides};

    fn options(a: &AdapterArgs) -> AdapterOptions {
        let config = Config::load(&ConfigSource::default(), &Overrides::default()).unwrap();
        AdapterOptions::from_args(a, 6510, 0.004, &config)
    }

    #[test]
    fn by_default_the_adapter_polls_half_a_millisecond_within_half_a_cycle() {
        let o = options(&AdapterArgs::default());
        assert_eq!(o.answer_timeout, Duration::from_millis(2));
        assert_eq!(o.answer_spin, Duration::from_micros(500));
        assert_eq!(o.listen, SocketAddr::from(([0, 0, 0, 0], 6510)));
    }

    #[test]
    fn the_poll_never_outlasts_the_answer_timeout_and_zero_turns_it_off() {
        let short = options(&AdapterArgs {
            answer_timeout: Some(0.0002),
            ..AdapterArgs::default()
        });
        assert_eq!(short.answer_spin, Duration::from_micros(200));
        let off = options(&AdapterArgs {
            answer_spin: Some(0.0),
            ..AdapterArgs::default()
        });
        assert_eq!(off.answer_spin, Duration::ZERO);
    }
}
