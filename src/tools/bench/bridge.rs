//! `servoloop bench --bridge` (feature `zenoh`): the remote command -> rates -> remote round
//! trip over loopback Zenoh, beside the UDP loopback ping-pong of the same run
//! (docs/benchmarks.md, "The Zenoh bridge"). The remote side is this process: a Zenoh
//! session that listens on 127.0.0.1 and that a child connects to. Three local sides, one
//! after the other:
//! - `zenoh_pingpong`: a `bench-pong --zenoh` child answers each twist from its Zenoh
//!   callback with a JointRates of the same `command_seq`: Zenoh's own round trip between
//!   two processes, the floor of anything built on it (no bridge, no iceoryx2);
//! - `bridge_echo`: a `servoloop bridge` child, and an echo in this process that answers
//!   each twist at once with a JointRates of the same `command_seq` (busy-polling the
//!   twist service): the floor plus the bridge's own cost, both ways;
//! - `bridge_daemon`: a real daemon and simulator (the default robot, the bench's rate and
//!   mode): the echo's path plus the wait for the daemon's next tick (up to one period;
//!   each command is sent after a random part of a period, so that wait is sampled over
//!   the whole period instead of locking onto one phase of the daemon's clock);
//! - `udp_daemon`: the same daemon through a hand-written UDP bridge instead (`bench-pong
//!   --udp PORT --relay ROBOT`: the contract's bytes in datagrams, re-stamped and published
//!   on arrival, rates sent back on the rates event), paced the same way: what the Zenoh
//!   bridge costs against the alternative users would write themselves;
//! - `ros2`: `bridge_echo`'s path through `bridge --ros2`, from a ROS 2 participant
//!   (`bridge_ros2.rs`): what speaking ROS 2 costs over the native keys.

use super::pacing::{answered_round_trips, paced_round_trips, warm_up};
use super::{BenchError, BenchOptions, udp_pingpong};
use crate::bridge::native::encoding_of;
use crate::cli::args::{BenchPongArgs, BridgeArgs, IpcArgs, RunArgs, SimArgs};
use crate::cli::argv::argv;
use crate::config::ConfigSource;
use crate::contract::{
    CONTRACT_VERSION, JointRates, LatencySummary, TOPIC_JOINT_RATES, TOPIC_TWIST_COMMAND, TwistCommand,
    TwistFrame, payload_bytes, payload_from_bytes,
};
use crate::histograms::latency::summarize;
use crate::ipc::{self, ClientPorts, monotonic_ns};
use crate::tools::child::Child;
use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;
use zenoh::Wait;

/// The bench's figures: round trips (ns) and each one's p50 over UDP's.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct BridgeBenchReport {
    pub rate_hz: f64,
    pub duration_s: f64,
    pub round_trips: BTreeMap<String, LatencySummary>,
    pub p50_over_udp: BTreeMap<String, f64>,
    /// Round trips without an answer within 100 ms.
    pub lost: BTreeMap<String, u64>,
    /// `bridge_daemon`'s p50 over `udp_daemon`'s: the Zenoh bridge against a hand-written
    /// UDP bridge to the same daemon.
    pub bridge_over_udp_relay: f64,
    /// `ros2`'s p50 over `bridge_echo`'s: `bridge --ros2` (CDR, rmw_zenoh's keys and
    /// attachments) against the native bridge, the same echo behind both.
    pub ros2_over_bridge_echo: f64,
    /// As `BenchReport::cpu_dma_latency_us`: the idle-state request held for the whole run.
    pub cpu_dma_latency_us: Option<u32>,
}

impl std::fmt::Display for BridgeBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "servoloop bench --bridge: {} Hz, {} s per measurement (us)",
            self.rate_hz, self.duration_s
        )?;
        writeln!(
            f,
            "{}",
            crate::tools::bench::idle_state_line(self.cpu_dma_latency_us)
        )?;
        super::round_trip_table(f, &self.round_trips, "p50/udp", |name| {
            format!("{:.2}", self.p50_over_udp.get(name).copied().unwrap_or(1.0))
        })?;
        writeln!(
            f,
            "bridge_daemon p50 / udp_daemon p50: {:.2} (the Zenoh bridge against a hand-written UDP bridge to the same daemon)",
            self.bridge_over_udp_relay
        )?;
        writeln!(
            f,
            "ros2 p50 / bridge_echo p50: {:.2} (bridge --ros2 against the native bridge, the same echo behind both)",
            self.ros2_over_bridge_echo
        )?;
        for (name, n) in &self.lost {
            if *n > 0 {
                writeln!(f, "{name}: {n} round trips lost")?;
            }
        }
        Ok(())
    }
}

fn failed(what: &str, e: impl std::fmt::Display) -> BenchError {
    BenchError::Failed(format!("{what}: {e}"))
}

/// The bench's command: a base-frame twist of zero (the arm holds still), numbered `seq`.
fn still_twist(seq: u64) -> TwistCommand {
    TwistCommand::new(seq, 0, TwistFrame::Base, [0.0; 6])
}

/// `udp_daemon`: the same round trips as [`Remote::round_trips`], through a hand-written
/// UDP bridge (`bench-pong --udp PORT --relay ROBOT`) instead of Zenoh: each twist's
/// contract bytes in one datagram, the rates' back.
fn udp_round_trips(
    port: u16,
    rate_hz: f64,
    duration: Duration,
    first_seq: u64,
) -> Result<(Histogram<u64>, u64), BenchError> {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(("127.0.0.1", port))?;
    let send = |seq: u64| -> Result<(), BenchError> {
        let cmd = still_twist(seq);
        sock.send(payload_bytes(&cmd))?;
        Ok(())
    };
    let mut buf = [0u8; 2048];
    // Rates come every tick: what queued while no answer was awaited is old.
    let drain = |buf: &mut [u8]| -> Result<(), BenchError> {
        sock.set_nonblocking(true)?;
        while sock.recv(buf).is_ok() {}
        sock.set_nonblocking(false)?;
        Ok(())
    };
    // Until the relay answers (it is up, and the daemon follows its twists: an earlier
    // source's commands, with lower seqs, keep control until they time out).
    let warm = first_seq / 2;
    let mut up = false;
    'warm: for seq in warm..warm + 200 {
        drain(&mut buf)?;
        send(seq)?;
        let until = monotonic_ns() + 50_000_000;
        while let Some(left) = until.checked_sub(monotonic_ns()).filter(|l| *l > 0) {
            sock.set_read_timeout(Some(Duration::from_nanos(left)))?;
            match sock.recv(&mut buf) {
                Ok(n)
                    if payload_from_bytes::<JointRates>(&buf[..n]).is_some_and(|r| r.command_seq >= warm) =>
                {
                    up = true;
                    break 'warm;
                }
                Ok(_) => {}
                // Timed out; or refused (an ICMP error from a send before the relay was
                // bound): wait out this attempt's slot, the relay may still be starting.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                Err(_) => break,
            }
        }
    }
    if !up {
        return Err(BenchError::Failed(
            "no answer over the UDP relay within 10 s".into(),
        ));
    }
    paced_round_trips(
        rate_hz,
        duration,
        first_seq,
        true,
        |seq| {
            drain(&mut [0u8; 2048])?;
            let sent = monotonic_ns();
            send(seq)?;
            Ok(sent)
        },
        |seq, deadline| loop {
            let left = deadline.saturating_sub(monotonic_ns());
            if left == 0 {
                return Ok(None);
            }
            sock.set_read_timeout(Some(Duration::from_nanos(left)))?;
            match sock.recv(&mut buf) {
                Ok(n)
                    if payload_from_bytes::<JointRates>(&buf[..n]).is_some_and(|r| r.command_seq >= seq) =>
                {
                    return Ok(Some(monotonic_ns()));
                }
                Ok(_) => {}
                Err(_) => return Ok(None),
            }
        },
    )
}

/// The remote side: a listening session and the rates that come back.
struct Remote {
    session: zenoh::Session,
    endpoint: String,
    answers: Receiver<(u64, u64)>,
    _sub: zenoh::pubsub::Subscriber<()>,
    robot: String,
}

/// A Zenoh session in peer mode, multicast scouting off, listening on a free loopback port
/// (timestamps on): the bench's remote side, and the endpoint a bridge child connects to.
pub(super) fn loopback_session() -> Result<(zenoh::Session, String), BenchError> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", format!("[\"{endpoint}\"]")),
        ("timestamping/enabled", "true".to_string()),
    ] {
        c.insert_json5(k, &v).map_err(|e| failed("zenoh config", e))?;
    }
    let session = zenoh::open(c).wait().map_err(|e| failed("zenoh session", e))?;
    Ok((session, endpoint))
}

impl Remote {
    fn new(robot: &str) -> Result<Self, BenchError> {
        let (session, endpoint) = loopback_session()?;
        let (tx, answers) = channel();
        let sub = session
            .declare_subscriber(crate::bridge::key(robot, TOPIC_JOINT_RATES))
            .callback(move |s| {
                let now = monotonic_ns();
                if let Some(r) = payload_from_bytes::<JointRates>(&s.payload().to_bytes()) {
                    let _ = tx.send((r.command_seq, now));
                }
            })
            .wait()
            .map_err(|e| failed("zenoh subscriber", e))?;
        Ok(Self {
            session,
            endpoint,
            answers,
            _sub: sub,
            robot: robot.to_string(),
        })
    }

    fn send(&self, seq: u64) -> Result<(), BenchError> {
        let cmd = still_twist(seq);
        self.session
            .put(
                crate::bridge::key(&self.robot, TOPIC_TWIST_COMMAND),
                payload_bytes(&cmd).to_vec(),
            )
            .encoding(encoding_of::<TwistCommand>())
            .attachment(CONTRACT_VERSION.to_le_bytes().to_vec())
            .timestamp(self.session.new_timestamp())
            .wait()
            .map_err(|e| failed("zenoh put", e))
    }

    fn round_trips(
        &self,
        rate_hz: f64,
        duration: Duration,
        first_seq: u64,
        random_phase: bool,
    ) -> Result<(Histogram<u64>, u64), BenchError> {
        answered_round_trips(
            rate_hz,
            duration,
            first_seq,
            random_phase,
            |seq| self.send(seq),
            &self.answers,
        )
    }

    fn warm_up(&self) -> Result<(), BenchError> {
        warm_up(|seq| self.send(seq), &self.answers)
    }
}

/// A bridge child for `robot` connected to `endpoint`; `ros2`: `bridge --ros2`.
pub(super) fn bridge_child(
    prefix: &str,
    robot: &str,
    endpoint: &str,
    ros2: bool,
) -> Result<Child, BenchError> {
    let mut args = BridgeArgs {
        robots: vec![robot.into()],
        iceoryx_prefix: Some(prefix.into()),
        connect: vec![endpoint.into()],
        accept_commands: true,
        // The endpoint is the bench's own session on 127.0.0.1, which listens nowhere
        // else: an open path the bridge cannot see, and one the bench vouches for.
        insecure: true,
        // Every command of the ping-pong is forwarded: the bench measures the path, not
        // the rate limit.
        max_command_rate: 1_000_000.0,
        ..BridgeArgs::default()
    };
    args.ros2.ros2 = ros2;
    Ok(Child::servoloop(
        "bridge",
        &argv(&ConfigSource::default(), &args),
    )?)
}

/// The local echo: answers each twist at once with rates of the same `command_seq`, and
/// the twist's `linear[0]` as the first joint's rate (a ROS 2 rates message has no
/// `command_seq`: the `ros2` row numbers its twists there).
pub(super) fn echo(prefix: String, robot: String, stop: Arc<AtomicBool>) -> Result<(), BenchError> {
    let ports = ClientPorts::new("bench-bridge-echo", &robot, Some(&prefix))?;
    let sub = ipc::subscriber::<TwistCommand>(&ports.node, &robot, TOPIC_TWIST_COMMAND)?;
    let rates = ipc::publisher::<JointRates, _>(&ports.node, &robot, TOPIC_JOINT_RATES)?;
    let event = ipc::notifier(&ports.node, &robot, TOPIC_JOINT_RATES)?;
    let mut n = 0;
    while !stop.load(Ordering::Relaxed) {
        if let (Some(t), _) = ipc::receive_newest(&sub) {
            n += 1;
            ipc::send(
                &rates,
                JointRates {
                    seq: n,
                    stamp_ns: monotonic_ns(),
                    command_seq: t.seq,
                    velocity: [t.linear[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    ..JointRates::default()
                },
            )?;
            let _ = event.notify();
        } else {
            std::hint::spin_loop();
        }
    }
    Ok(())
}

/// The robot name the Zenoh pong answers for.
const PONG_ROBOT: &str = "benchzpong";

/// `bench-pong --zenoh ENDPOINT`: answers each twist on `servoloop/benchzpong/twist_command`
/// from Zenoh's callback with a JointRates of the same `command_seq`, as the bridge's
/// publishers put it (same encoding, attachment and timestamp), until `shutdown`.
pub fn pong_zenoh(endpoint: &str, shutdown: &AtomicBool) -> Result<(), BenchError> {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        (
            "connect/endpoints",
            serde_json::to_string(&[endpoint]).expect("strings serialise"),
        ),
        ("timestamping/enabled", "true".to_string()),
    ] {
        c.insert_json5(k, &v).map_err(|e| failed("zenoh config", e))?;
    }
    let session = zenoh::open(c).wait().map_err(|e| failed("zenoh session", e))?;
    let rates = session
        .declare_publisher(crate::bridge::key(PONG_ROBOT, TOPIC_JOINT_RATES))
        .encoding(encoding_of::<JointRates>())
        .express(true)
        .wait()
        .map_err(|e| failed("zenoh publisher", e))?;
    let answering = session.clone();
    let _sub = session
        .declare_subscriber(crate::bridge::key(PONG_ROBOT, TOPIC_TWIST_COMMAND))
        .callback(move |s| {
            if let Some(t) = payload_from_bytes::<TwistCommand>(&s.payload().to_bytes()) {
                let r = JointRates {
                    seq: t.seq,
                    stamp_ns: monotonic_ns(),
                    command_seq: t.seq,
                    velocity: [t.linear[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    ..JointRates::default()
                };
                let _ = rates
                    .put(payload_bytes(&r).to_vec())
                    .attachment(crate::bridge::version_attachment().to_vec())
                    .timestamp(answering.new_timestamp())
                    .wait();
            }
        })
        .wait()
        .map_err(|e| failed("zenoh subscriber", e))?;
    while !shutdown.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

pub fn run(opts: &BenchOptions) -> Result<BridgeBenchReport, BenchError> {
    let mut report = BridgeBenchReport {
        rate_hz: opts.rate_hz,
        duration_s: opts.duration.as_secs_f64(),
        cpu_dma_latency_us: crate::tools::bench::hold_machine_state(opts),
        ..Default::default()
    };
    let (udp, _) = udp_pingpong(opts)?;
    report.round_trips.insert("udp".into(), summarize(&udp));

    zenoh_floors(opts, &mut report)?;
    through_the_echo(opts, &mut report)?;
    through_the_daemon(opts, &mut report)?;
    let udp_p50 = report.round_trips["udp"].p50_ns.max(1) as f64;
    report.p50_over_udp = report
        .round_trips
        .iter()
        .map(|(k, s)| (k.clone(), s.p50_ns as f64 / udp_p50))
        .collect();
    report.bridge_over_udp_relay = report.round_trips["bridge_daemon"].p50_ns as f64
        / report.round_trips["udp_daemon"].p50_ns.max(1) as f64;
    report.ros2_over_bridge_echo =
        report.round_trips["ros2"].p50_ns as f64 / report.round_trips["bridge_echo"].p50_ns.max(1) as f64;
    Ok(report)
}

/// Zenoh's own round trip, the floor: twice, with the CPUs otherwise idle and with a
/// thread of this process busy-polling throughout, as `bridge_echo`'s echo does (on a VM
/// a busy vCPU answers a wake-up far sooner than a halted one, so the echo's spin changes
/// the machine's state; `zenoh_pingpong_spin` is the echo's floor).
fn zenoh_floors(opts: &BenchOptions, report: &mut BridgeBenchReport) -> Result<(), BenchError> {
    for (name, spin) in [("zenoh_pingpong", false), ("zenoh_pingpong_spin", true)] {
        let stop = Arc::new(AtomicBool::new(false));
        let spinner = spin.then(|| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    std::hint::spin_loop();
                }
            })
        });
        let measured = (|| {
            let remote = Remote::new(PONG_ROBOT)?;
            std::thread::sleep(Duration::from_millis(200));
            let pong_args = BenchPongArgs {
                zenoh: Some(remote.endpoint.clone()),
                ..BenchPongArgs::default()
            };
            let pong = Child::servoloop("bench-pong", &argv(&ConfigSource::default(), &pong_args))?;
            let measured = remote
                .warm_up()
                .and_then(|()| remote.round_trips(opts.rate_hz, opts.duration, 1000, false));
            let _ = pong.stop(Duration::from_secs(5));
            measured
        })();
        stop.store(true, Ordering::Relaxed);
        if let Some(t) = spinner {
            let _ = t.join();
        }
        let (h, lost) = measured?;
        report.round_trips.insert(name.into(), summarize(&h));
        report.lost.insert(name.into(), lost);
    }
    Ok(())
}

/// The bridge with an echo in this process in place of the daemon, natively and through
/// `bridge --ros2` from a ROS 2 participant.
fn through_the_echo(opts: &BenchOptions, report: &mut BridgeBenchReport) -> Result<(), BenchError> {
    let prefix = format!("slbenchbr{}_", std::process::id());
    let robot = "benchecho";
    let stop = Arc::new(AtomicBool::new(false));
    let echo_thread = {
        let (p, r, s) = (prefix.clone(), robot.to_string(), stop.clone());
        std::thread::spawn(move || echo(p, r, s))
    };
    let result = (|| {
        let remote = Remote::new(robot)?;
        std::thread::sleep(Duration::from_millis(200));
        let bridge = bridge_child(&prefix, robot, &remote.endpoint, false)?;
        remote.warm_up()?;
        let native = remote.round_trips(opts.rate_hz, opts.duration, 1000, false)?;
        let _ = bridge.stop(Duration::from_secs(5));
        // The same echo through `bridge --ros2`, from a ROS 2 participant.
        let ros = super::bridge_ros2::RosRemote::new()?;
        std::thread::sleep(Duration::from_millis(200));
        let bridge = bridge_child(&prefix, robot, &ros.endpoint, true)?;
        ros.warm_up()?;
        let ros2 = ros.round_trips(opts.rate_hz, opts.duration)?;
        let _ = bridge.stop(Duration::from_secs(5));
        Ok::<_, BenchError>((native, ros2))
    })();
    stop.store(true, Ordering::Relaxed);
    let echoed = echo_thread.join().map_err(|_| failed("echo", "panicked"))?;
    ipc::remove_prefix_files(&prefix);
    let ((h, lost), (hr, lost_r)) = result?;
    echoed?;
    report.round_trips.insert("bridge_echo".into(), summarize(&h));
    report.lost.insert("bridge_echo".into(), lost);
    report.round_trips.insert("ros2".into(), summarize(&hr));
    report.lost.insert("ros2".into(), lost_r);
    Ok(())
}

/// The bridge with the real daemon and the simulator, beside the same daemon through a
/// hand-written UDP relay.
fn through_the_daemon(opts: &BenchOptions, report: &mut BridgeBenchReport) -> Result<(), BenchError> {
    let prefix = format!("slbenchbd{}_", std::process::id());
    let robot = "irb1400";
    let ipc = IpcArgs {
        robot: None,
        iceoryx_prefix: Some(prefix.clone()),
    };
    let daemon_args = RunArgs {
        ipc: ipc.clone(),
        rate: Some(opts.rate_hz),
        mode: Some(opts.mode),
        summary_interval: 0.0,
        ..RunArgs::default()
    };
    let sim_args = SimArgs {
        ipc,
        rate: opts.rate_hz,
        ..SimArgs::default()
    };
    let source = ConfigSource::default();
    let result = (|| {
        let daemon = Child::servoloop("daemon", &argv(&source, &daemon_args))?;
        let sim = Child::servoloop("sim", &argv(&source, &sim_args))?;
        let remote = Remote::new(robot)?;
        std::thread::sleep(Duration::from_millis(300));
        let bridge = bridge_child(&prefix, robot, &remote.endpoint, false)?;
        remote.warm_up()?;
        let bridged = remote.round_trips(opts.rate_hz, opts.duration, 1000, true)?;
        let _ = bridge.stop(Duration::from_secs(5));
        // The same daemon through a hand-written UDP bridge.
        let port = std::net::UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port();
        let relay_args = BenchPongArgs {
            iceoryx_prefix: Some(prefix.clone()),
            udp: Some(port),
            relay: Some(robot.into()),
            ..BenchPongArgs::default()
        };
        let relay = Child::servoloop("bench-pong", &argv(&source, &relay_args))?;
        let relayed = udp_round_trips(port, opts.rate_hz, opts.duration, 1_000_000);
        for c in [relay, sim, daemon] {
            let _ = c.stop(Duration::from_secs(5));
        }
        Ok::<_, BenchError>((bridged, relayed?))
    })();
    ipc::remove_prefix_files(&prefix);
    let ((h, lost), (hu, lost_u)) = result?;
    report.round_trips.insert("bridge_daemon".into(), summarize(&h));
    report.lost.insert("bridge_daemon".into(), lost);
    report.round_trips.insert("udp_daemon".into(), summarize(&hu));
    report.lost.insert("udp_daemon".into(), lost_u);
    Ok(())
}
