//! `servoloop bench --bridge` (feature `zenoh`): the remote command -> rates -> remote round
//! trip over loopback Zenoh, beside the UDP loopback ping-pong of the same run
//! (docs/benchmarks.md, "The Zenoh bridge"). The remote side is this process: a Zenoh
//! session that listens on 127.0.0.1 and that a `servoloop bridge` child connects to. Two
//! local sides, one after the other:
//! - `bridge_echo`: an echo in this process answers each twist with a JointRates of the
//!   same `command_seq` at once (busy-polling the twist service): the bridge's own cost,
//!   both ways, with nothing waiting for a tick;
//! - `bridge_daemon`: a real daemon and simulator (the default robot, the bench's rate and
//!   mode): the echo's path plus the wait for the daemon's next tick (up to one period).

use super::session::encoding_of;
use crate::contract::{
    CONTRACT_VERSION, FRAME_BASE, JointRates, LatencySummary, TOPIC_JOINT_RATES, TOPIC_TWIST_COMMAND,
    TwistCommand, payload_bytes, payload_from_bytes,
};
use crate::daemon::latency::{new_histogram, summarize};
use crate::ipc::{self, ClientPorts, monotonic_ns};
use crate::tools::bench::{BenchError, BenchOptions, udp_pingpong};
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
            "{:<16} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "round trip", "count", "p50", "p99", "p99.9", "max", "p50/udp"
        )?;
        for (name, s) in &self.round_trips {
            let us = |ns: u64| ns as f64 / 1e3;
            writeln!(
                f,
                "{:<16} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.2}",
                name,
                s.count,
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
                self.p50_over_udp.get(name).copied().unwrap_or(1.0)
            )?;
        }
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

/// The remote side: a listening session and the rates that come back.
struct Remote {
    session: zenoh::Session,
    endpoint: String,
    answers: Receiver<(u64, u64)>,
    _sub: zenoh::pubsub::Subscriber<()>,
    robot: String,
}

impl Remote {
    fn new(robot: &str) -> Result<Self, BenchError> {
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
        let (tx, answers) = channel();
        let sub = session
            .declare_subscriber(super::key(robot, TOPIC_JOINT_RATES))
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
        let cmd = TwistCommand {
            seq,
            stamp_ns: 0,
            frame: FRAME_BASE,
            reserved: 0,
            linear: [0.0; 3],
            angular: [0.0; 3],
        };
        self.session
            .put(
                super::key(&self.robot, TOPIC_TWIST_COMMAND),
                payload_bytes(&cmd).to_vec(),
            )
            .encoding(encoding_of::<TwistCommand>())
            .attachment(CONTRACT_VERSION.to_le_bytes().to_vec())
            .timestamp(self.session.new_timestamp())
            .wait()
            .map_err(|e| failed("zenoh put", e))
    }

    /// Paced round trips for `duration`: send seq k, wait for rates with command_seq >= k.
    fn round_trips(
        &self,
        rate_hz: f64,
        duration: Duration,
        first_seq: u64,
    ) -> Result<(Histogram<u64>, u64), BenchError> {
        let mut h = new_histogram();
        let period = (1e9 / rate_hz) as u64;
        let start = monotonic_ns();
        let end = start + duration.as_nanos() as u64;
        let (mut seq, mut lost, mut next) = (first_seq, 0, start);
        while monotonic_ns() < end {
            let now = monotonic_ns();
            if now < next {
                std::thread::sleep(Duration::from_nanos(next - now));
            }
            next += period;
            seq += 1;
            let sent = monotonic_ns();
            self.send(seq)?;
            let deadline = sent + 100_000_000;
            loop {
                let left = deadline.saturating_sub(monotonic_ns());
                match self.answers.recv_timeout(Duration::from_nanos(left)) {
                    Ok((s, at)) if s >= seq => {
                        h.saturating_record(at.saturating_sub(sent).max(1));
                        break;
                    }
                    Ok(_) => {}
                    Err(_) => {
                        lost += 1;
                        break;
                    }
                }
            }
        }
        Ok((h, lost))
    }

    /// Sends until an answer comes (the bridge is connected and its subscriptions known).
    fn warm_up(&self) -> Result<(), BenchError> {
        for seq in 1..=200 {
            self.send(seq)?;
            if let Ok((s, _)) = self.answers.recv_timeout(Duration::from_millis(50))
                && s > 0
            {
                while self.answers.try_recv().is_ok() {}
                return Ok(());
            }
        }
        Err(BenchError::Failed("no answer over the bridge within 10 s".into()))
    }
}

fn bridge_child(prefix: &str, robot: &str, endpoint: &str) -> Result<Child, BenchError> {
    let args = [
        "bridge",
        "--iceoryx-prefix",
        prefix,
        "--robot",
        robot,
        "--connect",
        endpoint,
        "--accept-commands",
        "--max-command-rate",
        "1000000",
    ];
    Ok(Child::servoloop("bridge", &args.map(String::from))?)
}

/// The local echo: answers each twist at once with rates of the same `command_seq`.
fn echo(prefix: String, robot: String, stop: Arc<AtomicBool>) -> Result<(), BenchError> {
    let ports = ClientPorts::new("bench-bridge-echo", &robot, Some(&prefix))?;
    let sub = ipc::subscriber::<TwistCommand>(&ports.node, &robot, TOPIC_TWIST_COMMAND)?;
    let rates = ipc::publisher::<JointRates>(&ports.node, &robot, TOPIC_JOINT_RATES)?;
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

pub fn run(opts: &BenchOptions) -> Result<BridgeBenchReport, BenchError> {
    let mut report = BridgeBenchReport {
        rate_hz: opts.rate_hz,
        duration_s: opts.duration.as_secs_f64(),
        ..Default::default()
    };
    let (udp, _) = udp_pingpong(opts)?;
    report.round_trips.insert("udp".into(), summarize(&udp));

    // The bridge with the echo.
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
        let bridge = bridge_child(&prefix, robot, &remote.endpoint)?;
        remote.warm_up()?;
        let (h, lost) = remote.round_trips(opts.rate_hz, opts.duration, 1000)?;
        let _ = bridge.stop(Duration::from_secs(5));
        Ok::<_, BenchError>((h, lost))
    })();
    stop.store(true, Ordering::Relaxed);
    let echoed = echo_thread.join().map_err(|_| failed("echo", "panicked"))?;
    ipc::remove_prefix_files(&prefix);
    let (h, lost) = result?;
    echoed?;
    report.round_trips.insert("bridge_echo".into(), summarize(&h));
    report.lost.insert("bridge_echo".into(), lost);

    // The bridge with the real daemon.
    let prefix = format!("slbenchbd{}_", std::process::id());
    let robot = "irb1400";
    let rate = opts.rate_hz.to_string();
    let mode = format!("{:?}", opts.mode).to_lowercase();
    let result = (|| {
        let daemon = Child::servoloop(
            "daemon",
            &[
                "run",
                "--iceoryx-prefix",
                &prefix,
                "--rate",
                &rate,
                "--mode",
                &mode,
                "--summary-interval",
                "0",
            ]
            .map(String::from),
        )?;
        let sim = Child::servoloop(
            "sim",
            &["sim", "--iceoryx-prefix", &prefix, "--rate", &rate].map(String::from),
        )?;
        let remote = Remote::new(robot)?;
        std::thread::sleep(Duration::from_millis(300));
        let bridge = bridge_child(&prefix, robot, &remote.endpoint)?;
        remote.warm_up()?;
        let (h, lost) = remote.round_trips(opts.rate_hz, opts.duration, 1000)?;
        for c in [bridge, sim, daemon] {
            let _ = c.stop(Duration::from_secs(5));
        }
        Ok::<_, BenchError>((h, lost))
    })();
    ipc::remove_prefix_files(&prefix);
    let (h, lost) = result?;
    report.round_trips.insert("bridge_daemon".into(), summarize(&h));
    report.lost.insert("bridge_daemon".into(), lost);

    let udp_p50 = report.round_trips["udp"].p50_ns.max(1) as f64;
    report.p50_over_udp = report
        .round_trips
        .iter()
        .map(|(k, s)| (k.clone(), s.p50_ns as f64 / udp_p50))
        .collect();
    Ok(report)
}
