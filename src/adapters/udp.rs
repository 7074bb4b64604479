//! The adapters' loop: one UDP socket, the robot controller's messages in, the replies
//! back to it. Each message is published as a joint state and answered with the daemon's
//! rates for it, or with zero speed when they do not come within `answer_timeout` (the
//! robot's cycle must be kept: a late answer is worth less than a safe one on time).
//!
//! The loop answers one controller: the [`Session`]. Datagrams from any other sender are
//! dropped before they are read and counted (`strangers`); a message that does not read
//! is dropped, counted and not answered (the robot's own communication timeout then stops
//! it, as it should when its sensor talks nonsense); a joint state the daemon would
//! refuse (out of range, wrong length) is answered at once without motion and counted
//! (`refused`), never left to cost the answer timeout.

use super::{MessageReject, Protocol, joint_state};
use crate::cli::UsageError;
use crate::cli::adapters::ControllerAddr;
use crate::contract::JointState;
use crate::ipc::{self, AnswerWait, ClientPorts, Ipc, IpcError, Pub, monotonic_ns};
use crate::servo::step::Servo;
use hdrhistogram::Histogram;
use iceoryx2::port::notifier::Notifier;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The default busy-poll for the daemon's answer (s): above its usual triggered answer
/// (100-300 us on the machines measured), an eighth of the fastest cycle. Measured with
/// `bench --interface egm`, side by side, it took the adapter's path from 1.20-1.32x its
/// parts to 0.98-1.09x at p50.
pub const DEFAULT_ANSWER_SPIN_S: f64 = 0.0005;

/// The default silence after which the session's controller gives way to another sender
/// (s): far above any cycle (4-12 ms) and the controllers' own communication timeouts,
/// short enough that a restarted controller is answered again within a second.
pub const DEFAULT_SESSION_TIMEOUT_S: f64 = 1.0;

/// The adapter's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterOptions {
    pub robot: String,
    pub prefix: Option<String>,
    /// Where the robot's messages come (EGM's UdpUc device, RSI's ETHERNET object).
    pub listen: SocketAddr,
    /// The only address the controller's messages are read from; `None` only on a
    /// loopback `listen`, where every sender is this host.
    pub controller: Option<ControllerAddr>,
    /// The session's controller's longest silence before another sender may take over.
    pub session_timeout: Duration,
    /// The longest wait for the daemon's answer before a zero-speed reply.
    pub answer_timeout: Duration,
    /// The busy-poll for the answer before the blocking wait, at most `answer_timeout`.
    pub answer_spin: Duration,
    pub duration: Option<Duration>,
}

impl AdapterOptions {
    /// From the command line: the robot and prefix as given or the configuration's,
    /// loopback and the interface's port unless `--listen` says otherwise, half a cycle
    /// for the answer, [`DEFAULT_ANSWER_SPIN_S`] of it spent polling. A `--listen` off
    /// loopback without `--controller` is a usage error: any host on that network could
    /// drive the arm.
    pub fn from_args(
        a: &crate::cli::args::AdapterArgs,
        port: u16,
        cycle_s: f64,
        config: &crate::config::Config,
    ) -> Result<Self, UsageError> {
        let listen = a
            .listen
            .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], port)));
        if !listen.ip().is_loopback() && a.controller.is_none() {
            return Err(UsageError(format!(
                "--listen {listen} takes datagrams from other hosts: name the robot \
                 controller with --controller IP[:PORT] (only its messages are read)"
            )));
        }
        let answer_timeout = a.answer_timeout.unwrap_or(cycle_s / 2.0);
        Ok(Self {
            robot: a.ipc.robot.clone().unwrap_or_else(|| config.robot().name.clone()),
            prefix: a.ipc.iceoryx_prefix.clone(),
            listen,
            controller: a.controller,
            session_timeout: Duration::from_secs_f64(a.session_timeout.unwrap_or(DEFAULT_SESSION_TIMEOUT_S)),
            answer_timeout: Duration::from_secs_f64(answer_timeout),
            answer_spin: Duration::from_secs_f64(
                a.answer_spin.unwrap_or(DEFAULT_ANSWER_SPIN_S).min(answer_timeout),
            ),
            duration: a.duration.map(Duration::from_secs_f64),
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    #[error("UDP {what}: {source}")]
    Udp { what: String, source: std::io::Error },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// How a datagram's sender stands with the session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Standing {
    /// The session's controller.
    Peer,
    /// No session is open (none yet, or its controller has been silent past the
    /// timeout) and `--controller` admits the sender: its first message that reads
    /// opens one.
    Candidate,
    /// Anyone else: dropped unread.
    Stranger,
}

/// The one controller the adapter answers: the first sender (that `--controller`
/// admits) whose message reads holds the session, by address and port, for as long as
/// it is never silent for `timeout`. Pure: times are arguments (ns, CLOCK_MONOTONIC).
#[derive(Clone, Debug)]
pub struct Session {
    controller: Option<ControllerAddr>,
    timeout_ns: u64,
    /// The session's controller and when it was last heard.
    peer: Option<(SocketAddr, u64)>,
    /// Sessions opened so far.
    pub opened: u64,
}

impl Session {
    pub fn new(controller: Option<ControllerAddr>, timeout: Duration) -> Self {
        Self {
            controller,
            timeout_ns: timeout.as_nanos() as u64,
            peer: None,
            opened: 0,
        }
    }

    /// Where a datagram from `from` at `now_ns` stands.
    pub fn standing(&self, from: SocketAddr, now_ns: u64) -> Standing {
        if self.controller.is_some_and(|c| !c.admits(from)) {
            return Standing::Stranger;
        }
        match self.peer {
            Some((p, _)) if p == from => Standing::Peer,
            Some((_, last)) if now_ns.saturating_sub(last) < self.timeout_ns => Standing::Stranger,
            _ => Standing::Candidate,
        }
    }

    /// Records a datagram of a peer or candidate: a peer is heard; a candidate whose
    /// message read opens a new session (true).
    pub fn heard(&mut self, from: SocketAddr, now_ns: u64, standing: Standing, read: bool) -> bool {
        match standing {
            Standing::Peer => {
                self.peer = Some((from, now_ns));
                false
            }
            Standing::Candidate if read => {
                self.peer = Some((from, now_ns));
                self.opened += 1;
                true
            }
            _ => false,
        }
    }

    /// The session's controller, if one is open.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer.map(|(p, _)| p)
    }
}

/// What the adapter did, printed as JSON when it stops.
#[derive(Debug)]
pub struct AdapterReport {
    pub messages: u64,
    pub answered: u64,
    /// Zero-speed replies: no answer from the daemon within `answer_timeout`.
    pub unanswered: u64,
    /// Joint states the daemon would reject, answered at once without motion.
    pub refused: u64,
    pub malformed: u64,
    pub missing_fields: u64,
    pub bad_joints: u64,
    /// Datagrams from anyone but the session's controller, dropped unread.
    pub strangers: u64,
    /// Sessions opened (the first, and one after each silence past the timeout).
    pub sessions: u64,
    /// The last session's controller.
    pub controller: Option<SocketAddr>,
    /// Message ids that went backwards or skipped (lost or reordered).
    pub sequence_gaps: u64,
    pub send_failures: u64,
    /// Robot message in -> reply out (ns).
    pub in_to_out: Histogram<u64>,
    /// The interface's own counts ([`Protocol::counts`]).
    pub protocol: Vec<(&'static str, u64)>,
}

impl AdapterReport {
    fn new() -> Self {
        Self {
            messages: 0,
            answered: 0,
            unanswered: 0,
            refused: 0,
            malformed: 0,
            missing_fields: 0,
            bad_joints: 0,
            strangers: 0,
            sessions: 0,
            controller: None,
            sequence_gaps: 0,
            send_failures: 0,
            in_to_out: crate::histograms::latency::new_histogram(),
            protocol: Vec::new(),
        }
    }

    pub fn json(&self) -> serde_json::Value {
        let h = &self.in_to_out;
        let mut v = serde_json::json!({
            "messages": self.messages,
            "answered": self.answered,
            "unanswered": self.unanswered,
            "refused": self.refused,
            "malformed": self.malformed,
            "missing_fields": self.missing_fields,
            "bad_joints": self.bad_joints,
            "strangers": self.strangers,
            "sessions": self.sessions,
            "controller": self.controller.map(|a| a.to_string()),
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

/// The loop's state between datagrams.
struct Answering<'a> {
    proto: &'a dyn Protocol,
    servo: &'a Servo,
    answer_timeout: Duration,
    js: Pub<JointState>,
    notify: Notifier<Ipc>,
    answers: AnswerWait,
    session: Session,
    report: AdapterReport,
    seq: u64,
    last_id: Option<u64>,
    out: Vec<u8>,
}

impl Answering<'_> {
    /// One datagram from `from`, received at `t_in`: the reply to send, if any.
    fn datagram(&mut self, bytes: &[u8], from: SocketAddr, t_in: u64) -> Option<&[u8]> {
        let standing = self.session.standing(from, t_in);
        if standing == Standing::Stranger {
            self.report.strangers += 1;
            return None;
        }
        self.report.messages += 1;
        let read = self.proto.read(bytes);
        if self.session.heard(from, t_in, standing, read.is_ok()) {
            self.last_id = None;
        }
        let sample = match read {
            Ok(s) => s,
            Err(r) => {
                *match r {
                    MessageReject::Decode => &mut self.report.malformed,
                    MessageReject::Missing => &mut self.report.missing_fields,
                    MessageReject::Joints => &mut self.report.bad_joints,
                } += 1;
                return None;
            }
        };
        if self.last_id.is_some_and(|l| !self.proto.follows(l, sample.id)) {
            self.report.sequence_gaps += 1;
        }
        self.last_id = Some(sample.id);
        self.seq += 1;
        let state = joint_state(&sample, self.proto.dof(), self.seq, t_in);
        let answer = if self.refuses(&state, t_in) {
            self.report.refused += 1;
            None
        } else {
            let answer = match ipc::send(&self.js, state) {
                Ok(()) => {
                    let _ = self.notify.notify();
                    self.answers.wait_for(self.seq, self.answer_timeout)
                }
                Err(_) => None,
            };
            *match answer {
                Some(_) => &mut self.report.answered,
                None => &mut self.report.unanswered,
            } += 1;
            answer
        };
        self.proto.reply(&sample, answer.as_ref(), &mut self.out);
        Some(&self.out)
    }

    /// Whether the daemon would reject this joint state (its own rule, `Servo`'s).
    fn refuses(&self, state: &JointState, now_ns: u64) -> bool {
        self.servo.check_joint_state(state, now_ns).is_err()
    }
}

/// Runs until `shutdown` or the duration; `name` is the node's (`servoloop-egm`);
/// `servo` is the daemon's configuration, whose joint-state rule the adapter applies
/// before it waits for an answer.
pub fn run(
    name: &str,
    proto: &dyn Protocol,
    servo: &Servo,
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
    let mut a = Answering {
        proto,
        servo,
        answer_timeout: o.answer_timeout,
        js: ports.joint_state_publisher()?,
        notify: ports.joint_state_notifier()?,
        answers: ports.answer_wait(o.answer_spin)?,
        session: Session::new(o.controller, o.session_timeout),
        report: AdapterReport::new(),
        seq: 0,
        last_id: None,
        out: Vec::with_capacity(512),
    };
    let end = o.duration.map(|d| monotonic_ns() + d.as_nanos() as u64);
    let mut buf = vec![0u8; 65536];
    let mut send_failures = 0;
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
        if let Some(reply) = a.datagram(&buf[..n], from, t_in) {
            if sock.send_to(reply, from).is_err() {
                send_failures += 1;
            }
            a.report
                .in_to_out
                .saturating_record(monotonic_ns().saturating_sub(t_in).max(1));
        }
    }
    let mut report = a.report;
    report.send_failures = send_failures;
    report.sessions = a.session.opened;
    report.controller = a.session.peer();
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
        AdapterOptions::from_args(a, 6510, 0.004, &config).unwrap()
    }

    #[test]
    fn by_default_the_adapter_polls_half_a_millisecond_within_half_a_cycle() {
        let o = options(&AdapterArgs::default());
        assert_eq!(o.answer_timeout, Duration::from_millis(2));
        assert_eq!(o.answer_spin, Duration::from_micros(500));
        assert_eq!(o.listen, SocketAddr::from(([127, 0, 0, 1], 6510)));
        assert_eq!(o.controller, None);
        assert_eq!(o.session_timeout, Duration::from_secs(1));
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

    #[test]
    fn a_listen_address_off_loopback_needs_the_controllers_address() {
        let config = Config::load(&ConfigSource::default(), &Overrides::default()).unwrap();
        let open = AdapterArgs {
            listen: Some("0.0.0.0:6510".parse().unwrap()),
            ..AdapterArgs::default()
        };
        let e = AdapterOptions::from_args(&open, 6510, 0.004, &config).unwrap_err();
        assert!(e.0.contains("--controller"), "{}", e.0);
        let named = AdapterArgs {
            controller: Some(crate::cli::adapters::controller_addr("192.168.125.1").unwrap()),
            ..open
        };
        assert!(AdapterOptions::from_args(&named, 6510, 0.004, &config).is_ok());
    }

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn the_first_sender_whose_message_reads_holds_the_session_and_others_are_strangers() {
        let mut s = Session::new(None, Duration::from_secs(1));
        let (robot, other) = (addr("127.0.0.1:40000"), addr("127.0.0.1:40001"));
        // Junk from the other sender first: it does not open the session.
        assert_eq!(s.standing(other, 0), Standing::Candidate);
        assert!(!s.heard(other, 0, Standing::Candidate, false));
        assert_eq!(s.standing(robot, MS), Standing::Candidate);
        assert!(s.heard(robot, MS, Standing::Candidate, true));
        assert_eq!(s.peer(), Some(robot));
        assert_eq!(s.standing(other, 2 * MS), Standing::Stranger);
        // The same host from another port is a stranger too.
        assert_eq!(s.standing(addr("127.0.0.1:40002"), 2 * MS), Standing::Stranger);
        assert_eq!(s.standing(robot, 2 * MS), Standing::Peer);
        assert_eq!(s.opened, 1);
    }

    #[test]
    fn the_session_reopens_only_after_its_controller_is_silent_for_the_timeout() {
        let mut s = Session::new(None, Duration::from_secs(1));
        let (robot, other) = (addr("127.0.0.1:40000"), addr("127.0.0.1:40001"));
        s.heard(robot, 0, Standing::Candidate, true);
        // Heard again at 900 ms: the silence counts from there.
        s.heard(robot, 900 * MS, Standing::Peer, true);
        assert_eq!(s.standing(other, 1800 * MS), Standing::Stranger);
        assert_eq!(s.standing(other, 1900 * MS), Standing::Candidate);
        assert!(s.heard(other, 1900 * MS, Standing::Candidate, true));
        assert_eq!(s.peer(), Some(other));
        assert_eq!(s.standing(robot, 1901 * MS), Standing::Stranger);
        assert_eq!(s.opened, 2);
    }

    #[test]
    fn a_named_controller_admits_only_its_address_and_port_when_given() {
        let ip_only = crate::cli::adapters::controller_addr("192.168.125.1").unwrap();
        let s = Session::new(Some(ip_only), Duration::from_secs(1));
        assert_eq!(s.standing(addr("192.168.125.1:6511"), 0), Standing::Candidate);
        assert_eq!(s.standing(addr("192.168.125.2:6511"), 0), Standing::Stranger);
        let with_port = crate::cli::adapters::controller_addr("192.168.125.1:6511").unwrap();
        let s = Session::new(Some(with_port), Duration::from_secs(1));
        assert_eq!(s.standing(addr("192.168.125.1:6511"), 0), Standing::Candidate);
        assert_eq!(s.standing(addr("192.168.125.1:6512"), 0), Standing::Stranger);
        // Even a silent session never admits a sender the controller's address does not.
        assert_eq!(s.standing(addr("10.0.0.1:6511"), 10_000 * MS), Standing::Stranger);
    }
}
