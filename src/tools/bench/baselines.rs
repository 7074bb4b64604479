//! The machine's own floor, with the loop's wake-up mechanism and payload size (152 bytes,
//! a JointState): a bare timer loop, an iceoryx2 ping-pong between two processes (event
//! wake-ups or busy polling, like the daemon's modes), and a UDP loopback ping-pong.

use super::{BenchError, BenchOptions};
use crate::cli::args::BenchPongArgs;
use crate::cli::argv::argv;
use crate::contract::JointState;
use crate::histograms::latency::new_histogram;
use crate::ipc::{self, receive_newest};
use crate::sys::clock::{Ticker, monotonic_ns};
use crate::tools::child::Child;
use hdrhistogram::Histogram;
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// 152 bytes, the size of a JointState.
const PAYLOAD: usize = std::mem::size_of::<JointState>();

/// How long a stopped pong may take to exit.
const STOP_TIMEOUT: Duration = Duration::from_secs(5);

/// Baseline 1: a bare absolute-deadline timer loop, no work. Returns the wake latencies
/// and the periods it missed (woke a whole period late or more).
pub fn timer_floor(rate_hz: f64, duration: Duration) -> (Histogram<u64>, u64) {
    let mut h = new_histogram();
    let mut missed = 0;
    let start = monotonic_ns();
    let mut t = Ticker::new((1e9 / rate_hz) as u64, start);
    let end = start + duration.as_nanos() as u64;
    while monotonic_ns() < end {
        let tick = t.wait();
        missed += tick.missed;
        h.saturating_record(tick.wake_ns.saturating_sub(tick.scheduled_ns).max(1));
    }
    (h, missed)
}

/// The pong side of the ping-pong baselines (`servoloop bench-pong`): answers every ping
/// with the same payload, waking the same way the servo does.
pub fn pong_iceoryx(prefix: &str, polling: bool, shutdown: &AtomicBool) -> Result<(), BenchError> {
    let cfg = ipc::iceoryx_config(Some(prefix))?;
    let node = ipc::create_node("servoloop-bench-pong", &cfg)?;
    let ping = ipc::subscriber::<JointState>(&node, "bench", "ping")?;
    let ping_ev = ipc::listener(&node, "bench", "ping")?;
    let pong = ipc::publisher::<JointState, _>(&node, "bench", "pong")?;
    let pong_ev = ipc::notifier(&node, "bench", "pong")?;
    while !shutdown.load(Ordering::Relaxed) {
        if polling {
            if !ping.has_samples().unwrap_or(false) {
                std::hint::spin_loop();
                continue;
            }
        } else {
            ipc::wait_event(&ping_ev, 100_000_000);
        }
        if let (Some(s), _) = receive_newest(&ping) {
            ipc::send(&pong, s)?;
            let _ = pong_ev.notify();
        }
    }
    Ok(())
}

pub fn pong_udp(port: u16, shutdown: &AtomicBool) -> Result<(), BenchError> {
    let sock = UdpSocket::bind(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let mut buf = [0u8; 2048];
    while !shutdown.load(Ordering::Relaxed) {
        if let Ok((n, from)) = sock.recv_from(&mut buf) {
            sock.send_to(&buf[..n], from)?;
        }
    }
    Ok(())
}

/// `bench-pong --udp PORT --relay ROBOT`: what a hand-written UDP bridge does, the
/// baseline of `bench --bridge`'s `udp_daemon`. Each datagram on 127.0.0.1:PORT is a
/// TwistCommand's contract bytes: re-stamped on arrival and published on the robot's twist
/// service (this thread); every JointRates the daemon publishes goes back, as its contract
/// bytes, to whoever sent the last twist (a second thread, woken by the rates event; each
/// thread has its own node, as iceoryx2 ports stay on the thread that made them). Until
/// `shutdown`.
pub fn relay_udp(
    port: u16,
    prefix: Option<&str>,
    robot: &str,
    shutdown: &AtomicBool,
) -> Result<(), BenchError> {
    use crate::contract::{JointRates, TOPIC_JOINT_RATES, TOPIC_TWIST_COMMAND, TwistCommand};
    use crate::contract::{payload_bytes, payload_from_bytes};
    use std::sync::Mutex;
    let sock = UdpSocket::bind(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let back = sock.try_clone()?;
    // Borrowed by both scoped threads: who sent the last twist, where the rates go.
    let peer: Mutex<Option<std::net::SocketAddr>> = Mutex::new(None);
    let cfg = ipc::iceoryx_config(prefix)?;
    std::thread::scope(|scope| {
        let answers = scope.spawn(|| -> Result<(), BenchError> {
            let node = ipc::create_node("servoloop-bench-relay-out", &cfg)?;
            let rates = ipc::subscriber::<JointRates>(&node, robot, TOPIC_JOINT_RATES)?;
            let event = ipc::listener(&node, robot, TOPIC_JOINT_RATES)?;
            while !shutdown.load(Ordering::Relaxed) {
                ipc::wait_event(&event, 100_000_000);
                let to = *peer
                    .lock()
                    .map_err(|_| BenchError::Failed("relay peer lock".into()))?;
                let _ = ipc::receive_each(&rates, |_, r| {
                    if let Some(to) = to {
                        let _ = back.send_to(payload_bytes(r), to);
                    }
                });
            }
            Ok(())
        });
        let node = ipc::create_node("servoloop-bench-relay-in", &cfg)?;
        let twist = ipc::publisher::<TwistCommand, _>(&node, robot, TOPIC_TWIST_COMMAND)?;
        let mut buf = [0u8; 2048];
        while !shutdown.load(Ordering::Relaxed) {
            if let Ok((n, from)) = sock.recv_from(&mut buf)
                && let Some(mut t) = payload_from_bytes::<TwistCommand>(&buf[..n])
            {
                t.stamp_ns = monotonic_ns();
                if let Ok(mut p) = peer.lock() {
                    *p = Some(from);
                }
                ipc::send(&twist, t)?;
            }
        }
        answers
            .join()
            .map_err(|_| BenchError::Failed("relay answers thread panicked".into()))?
    })
}

/// The calling thread as the ping side, the controller: the simulator's scheduling.
fn peer_thread(opts: &BenchOptions) {
    let _ = crate::sys::rt::normal_thread();
    let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions::tool_fifo(opts.sim_cpu, opts.sim_fifo));
}

fn spawn_pong(args: &BenchPongArgs) -> Result<Child, BenchError> {
    Ok(Child::servoloop(
        "bench-pong",
        &argv(&crate::config::ConfigSource::default(), args),
    )?)
}

fn stop_pong(child: Child) -> Result<(), BenchError> {
    let out = child.stop(STOP_TIMEOUT);
    if out.success() {
        Ok(())
    } else {
        Err(BenchError::Failed(format!(
            "bench-pong exited with {:?}: {}",
            out.code, out.stderr
        )))
    }
}

/// CPU time of the calling thread (ns).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Measures the CPU use (fraction of one core) of the calling thread and of `child` from
/// now to [`CpuMeter::done`].
struct CpuMeter {
    wall: Instant,
    own: u64,
    child: Option<u64>,
}

impl CpuMeter {
    fn start(child: &Child) -> Self {
        Self {
            wall: Instant::now(),
            own: thread_cpu_ns(),
            child: super::cpu_ns(child.id()),
        }
    }
    /// (this thread, the child).
    fn done(&self, child: &Child) -> (f64, f64) {
        let wall = self.wall.elapsed().as_nanos().max(1) as f64;
        let own = thread_cpu_ns().saturating_sub(self.own) as f64 / wall;
        let pong = match (self.child, super::cpu_ns(child.id())) {
            (Some(a), Some(b)) => b.saturating_sub(a) as f64 / wall,
            _ => f64::NAN,
        };
        (own, pong)
    }
}

/// Baseline 2: iceoryx2 ping-pong round trip, one ping per period; and the CPU use of the
/// ping and the pong sides.
pub(super) fn iceoryx_pingpong(
    opts: &BenchOptions,
    prefix: &str,
    polling: bool,
) -> Result<(Histogram<u64>, (f64, f64)), BenchError> {
    peer_thread(opts);
    let cfg = ipc::iceoryx_config(Some(prefix))?;
    let node = ipc::create_node("servoloop-bench-ping", &cfg)?;
    let ping = ipc::publisher::<JointState, _>(&node, "bench", "ping")?;
    let ping_ev = ipc::notifier(&node, "bench", "ping")?;
    let pong = ipc::subscriber::<JointState>(&node, "bench", "pong")?;
    let pong_ev = ipc::listener(&node, "bench", "pong")?;
    let child = spawn_pong(&BenchPongArgs {
        relay: None,
        zenoh: None,
        iceoryx_prefix: Some(prefix.into()),
        polling,
        udp: None,
        cpu: opts.daemon_cpu,
        // The event pong at the daemon's priority; the busy-polling one at normal
        // priority: at SCHED_FIFO a loop that never sleeps is stopped by the kernel's
        // real-time throttling for the rest of each second once it ran 0.95 s, which is
        // the kernel's floor, not the transport's (docs/realtime.md).
        fifo_priority: if polling { None } else { opts.daemon_fifo },
    })?;
    let mut h = new_histogram();
    let meter = CpuMeter::start(&child);
    let start = monotonic_ns();
    let mut t = Ticker::new((1e9 / opts.rate_hz) as u64, start);
    let end = start + opts.duration.as_nanos() as u64;
    let mut seq = 0u64;
    let ready_by = Instant::now() + Duration::from_secs(5);
    while monotonic_ns() < end {
        t.wait();
        seq += 1;
        let sent = monotonic_ns();
        let ping_msg = JointState {
            seq,
            stamp_ns: sent,
            ..Default::default()
        };
        ipc::send(&ping, ping_msg)?;
        let _ = ping_ev.notify();
        let deadline = sent + 100_000_000;
        loop {
            if let (Some(s), _) = receive_newest(&pong)
                && s.seq == seq
            {
                h.saturating_record(monotonic_ns().saturating_sub(sent).max(1));
                break;
            }
            if monotonic_ns() > deadline {
                break; // lost (the pong not up yet): not a latency sample
            }
            if polling {
                std::hint::spin_loop();
            } else {
                ipc::wait_event(&pong_ev, 10_000_000);
            }
        }
        if h.is_empty() && Instant::now() > ready_by {
            return Err(BenchError::Failed("the iceoryx2 pong never answered".into()));
        }
    }
    let cpu = meter.done(&child);
    stop_pong(child)?;
    Ok((h, cpu))
}

/// Baseline 3: UDP loopback ping-pong round trip, and the CPU use of both sides.
pub fn udp_pingpong(opts: &BenchOptions) -> Result<(Histogram<u64>, (f64, f64)), BenchError> {
    peer_thread(opts);
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    let probe = UdpSocket::bind("127.0.0.1:0")?;
    let port = probe.local_addr()?.port();
    drop(probe);
    let child = spawn_pong(&BenchPongArgs {
        relay: None,
        zenoh: None,
        iceoryx_prefix: None,
        polling: false,
        udp: Some(port),
        cpu: opts.daemon_cpu,
        fifo_priority: opts.daemon_fifo,
    })?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let mut h = new_histogram();
    let buf = [0u8; PAYLOAD];
    let mut rx = [0u8; 2048];
    let meter = CpuMeter::start(&child);
    let start = monotonic_ns();
    let mut t = Ticker::new((1e9 / opts.rate_hz) as u64, start);
    let end = start + opts.duration.as_nanos() as u64;
    while monotonic_ns() < end {
        t.wait();
        let sent = monotonic_ns();
        if sock.send(&buf).is_ok() && sock.recv(&mut rx).is_ok() {
            h.saturating_record(monotonic_ns().saturating_sub(sent).max(1));
        }
    }
    let cpu = meter.done(&child);
    stop_pong(child)?;
    Ok((h, cpu))
}
