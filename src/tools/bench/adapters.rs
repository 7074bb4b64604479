//! `servoloop bench --interface egm|rsi` (features `egm`, `rsi`): an adapter's cost,
//! beside what its parts cost in the same run (docs/benchmarks.md, "A robot interface").
//! This process plays the robot controller at the interface's 4 ms cycle (EGM's fastest,
//! RSI's IPO_FAST) against a real adapter child and a real daemon (triggered mode, as an
//! interface setup runs it):
//!
//! - `udp`: the bare UDP ping-pong of this machine (the floor of any UDP interface);
//! - `daemon_triggered`: a joint state published and its rates taken, in this process
//!   (the daemon's own part of each cycle);
//! - `<if>_round_trip`: the controller's message sent to the adapter, its reply received
//!   (UDP both ways, the adapter's decode, publish, wait, encode, and the daemon's
//!   answer);
//! - `<if>_in_to_out`: the adapter's own figure, robot message in to reply out.
//!
//! The first three take turns, ten times each, so each is measured in the same state of
//! the machine as the others. `round_trip_over_parts` is `<if>_round_trip`'s p50 over
//! `udp`'s plus `daemon_triggered`'s; `in_to_out_p99_over_cycle` the adapter's p99 over
//! the cycle.

use super::{BenchError, BenchOptions, udp_pingpong};
use crate::cli::adapters::Interface;
use crate::cli::args::{AdapterArgs, IpcArgs, RunArgs};
use crate::cli::argv::argv;
use crate::config::{Config, ConfigSource, LoopMode};
use crate::contract::LatencySummary;
use crate::histograms::latency::{new_histogram, summarize};
use crate::ipc::{self, ClientPorts, monotonic_ns};
use crate::tools::child::Child;
use std::collections::BTreeMap;
use std::time::Duration;

/// The cycle measured: EGM's fastest, RSI's IPO_FAST.
const CYCLE: Duration = Duration::from_millis(4);
/// The turns the measurements take (each gets the duration in all).
const BLOCKS: u32 = 10;

/// The controller's side of one interface: its message for count `n`, and whether a
/// reply answers it.
struct Wire {
    iface: Interface,
    /// The start joints as the controller counts them (deg).
    deg: Vec<f64>,
    #[cfg(feature = "rsi")]
    rsi: Option<crate::config::RsiSettings>,
}

impl Wire {
    /// The wire of `iface` for `config`'s robot at its initial joints. `[rsi]` is read for
    /// RSI only: a 7-joint chain without it has no RSI map, and EGM needs none.
    fn of(config: &Config, iface: Interface) -> Result<Self, BenchError> {
        let q = *config.sim_initial();
        #[cfg(feature = "rsi")]
        let rsi = match iface {
            Interface::Rsi => Some(
                crate::adapters::rsi::settings(config)
                    .map_err(|e| BenchError::Failed(e.0))?
                    .clone(),
            ),
            Interface::Egm => None,
        };
        Ok(Wire {
            iface,
            deg: match iface {
                Interface::Egm => config.egm().to_axis_degrees(q.as_slice(), 0),
                #[cfg(feature = "rsi")]
                Interface::Rsi => rsi.as_ref().map_or_else(Vec::new, |r| {
                    r.map.to_axis_degrees(q.as_slice(), crate::config::RSI_AXES)
                }),
                #[cfg(not(feature = "rsi"))]
                Interface::Rsi => Vec::new(),
            },
            #[cfg(feature = "rsi")]
            rsi,
        })
    }

    fn message(&self, n: u32) -> Vec<u8> {
        match self.iface {
            #[cfg(feature = "egm")]
            Interface::Egm => {
                use crate::adapters::egm::wire::{EgmFeedBack, EgmHeader, EgmJoints, EgmRobot, MessageType};
                let msg = EgmRobot {
                    header: Some(EgmHeader {
                        seqno: Some(n),
                        tm: Some(n * 4),
                        mtype: Some(MessageType::Data as i32),
                    }),
                    feed_back: Some(EgmFeedBack {
                        joints: Some(EgmJoints {
                            joints: self.deg.clone(),
                        }),
                        ..Default::default()
                    }),
                    ..Default::default()
                };
                prost::Message::encode_to_vec(&msg)
            }
            #[cfg(feature = "rsi")]
            Interface::Rsi => {
                let mut q = [0.0; crate::config::RSI_AXES];
                q.iter_mut().zip(&self.deg).for_each(|(a, b)| *a = *b);
                let Some(rsi) = &self.rsi else {
                    return Vec::new();
                };
                crate::tools::emulate::rsi::rob(rsi, &q, 0, u64::from(n) * 4).into_bytes()
            }
            #[allow(unreachable_patterns)]
            _ => Vec::new(),
        }
    }

    fn answers(&self, bytes: &[u8], n: u32) -> bool {
        match self.iface {
            #[cfg(feature = "egm")]
            Interface::Egm => {
                let r: Result<crate::adapters::egm::wire::EgmSensor, _> = prost::Message::decode(bytes);
                r.ok().and_then(|r| r.header).and_then(|h| h.seqno) == Some(n)
            }
            #[cfg(feature = "rsi")]
            Interface::Rsi => {
                self.rsi
                    .as_ref()
                    .and_then(|r| crate::tools::emulate::rsi::read_sen(bytes, r))
                    .map(|(i, _)| i)
                    == Some(u64::from(n) * 4)
            }
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// The adapter child's argv.
    fn adapter_argv(&self, source: &ConfigSource, adapter: AdapterArgs) -> Result<Vec<String>, BenchError> {
        let cycle = CYCLE.as_secs_f64();
        match self.iface {
            #[cfg(feature = "egm")]
            Interface::Egm => Ok(argv(source, &crate::cli::args::EgmArgs { adapter, cycle })),
            #[cfg(feature = "rsi")]
            Interface::Rsi => Ok(argv(source, &crate::cli::args::RsiArgs { adapter, cycle })),
            #[allow(unreachable_patterns)]
            other => Err(BenchError::Failed(format!(
                "bench --interface {other}: this servoloop was built without it: cargo build --release --features {other}"
            ))),
        }
    }
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct InterfaceBenchReport {
    pub interface: String,
    pub cycle_ms: f64,
    pub duration_s: f64,
    pub round_trips: BTreeMap<String, LatencySummary>,
    /// Round trips without an answer within the cycle.
    pub lost: BTreeMap<String, u64>,
    pub round_trip_over_parts: f64,
    pub in_to_out_p99_over_cycle: f64,
    pub cpu_dma_latency_us: Option<u32>,
}

impl std::fmt::Display for InterfaceBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "servoloop bench --interface {}: {} ms cycle, {} s per measurement (us)",
            self.interface, self.cycle_ms, self.duration_s
        )?;
        writeln!(f, "{}", super::idle_state_line(self.cpu_dma_latency_us))?;
        super::round_trip_table(f, &self.round_trips, "lost", |name| {
            self.lost.get(name).copied().unwrap_or(0).to_string()
        })?;
        writeln!(
            f,
            "{i}_round_trip p50 / (udp + daemon_triggered) p50: {:.2}; {i}_in_to_out p99 / cycle: {:.3}",
            self.round_trip_over_parts,
            self.in_to_out_p99_over_cycle,
            i = self.interface
        )
    }
}

fn failed(what: &str, e: impl std::fmt::Display) -> BenchError {
    BenchError::Failed(format!("{what}: {e}"))
}

/// Sleeps to the next multiple of `period` after `next`, returning the new slot.
fn pace(next: &mut u64, period: u64) {
    *next += period;
    let now = monotonic_ns();
    if *next > now {
        std::thread::sleep(Duration::from_nanos(*next - now));
    } else {
        *next = now;
    }
}

pub fn run(
    opts: &BenchOptions,
    config: &Config,
    iface: Interface,
) -> Result<InterfaceBenchReport, BenchError> {
    let wire = Wire::of(config, iface)?;
    let mut report = InterfaceBenchReport {
        interface: iface.to_string(),
        cycle_ms: CYCLE.as_secs_f64() * 1e3,
        duration_s: opts.duration.as_secs_f64(),
        cpu_dma_latency_us: super::hold_machine_state(opts),
        ..Default::default()
    };
    let prefix = format!("slbench{iface}{}_", std::process::id());
    let result = measure(opts, config, &wire, &prefix);
    ipc::remove_prefix_files(&prefix);
    let (parts, adapter) = result?;
    parts.fill(&mut report, iface, &adapter);
    Ok(report)
}

/// The three rows measured in turns, `BLOCKS` times each, so that the machine's state
/// (its wake-up latency moves from one second to the next on a VM) is the same for the
/// parts as for the whole they are compared with; and the adapter's own report.
fn measure(
    opts: &BenchOptions,
    config: &Config,
    wire: &Wire,
    prefix: &str,
) -> Result<(Parts, serde_json::Value), BenchError> {
    let source = ConfigSource::default();
    let ipc_args = || IpcArgs {
        robot: None,
        iceoryx_prefix: Some(prefix.to_string()),
    };
    let daemon_args = RunArgs {
        ipc: ipc_args(),
        rate: Some(opts.rate_hz),
        mode: Some(LoopMode::Triggered),
        summary_interval: 0.0,
        ..RunArgs::default()
    };
    let daemon = Child::servoloop("daemon", &argv(&source, &daemon_args))?;
    std::thread::sleep(Duration::from_millis(300));
    // The daemon's part: this process publishes a joint state and takes its rates.
    let ports = ClientPorts::new("bench-interface-parts", &config.robot().name, Some(prefix))?;
    let mut daemon_part = DaemonPart {
        js: ports.joint_state_publisher()?,
        notify: ports.joint_state_notifier()?,
        answers: ports.answer_wait(Duration::ZERO)?,
        seq: 1_000_000,
    };
    // The adapter's path, this process as the controller.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port();
    let listen: std::net::SocketAddr = ([127, 0, 0, 1], port).into();
    let adapter_args = AdapterArgs::child(prefix, listen, opts.daemon_fifo);
    let adapter = Child::servoloop(
        &wire.iface.to_string(),
        &wire.adapter_argv(&source, adapter_args)?,
    )?;
    std::thread::sleep(Duration::from_millis(300));
    let sock = std::net::UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(listen)?;
    sock.set_read_timeout(Some(CYCLE))?;
    let mut parts = Parts::new();
    let block = opts.duration / BLOCKS;
    // The UDP floor at the interface's cycle, as the other two run: a ping-pong paced at
    // the daemon's 1 kHz finds the CPUs warmer than one every 4 ms.
    let block_opts = BenchOptions {
        duration: block,
        rate_hz: 1.0 / CYCLE.as_secs_f64(),
        ..opts.clone()
    };
    let mut buf = vec![0u8; 65536];
    for _ in 0..BLOCKS {
        let (u, _) = udp_pingpong(&block_opts)?;
        parts.udp.add(&u).map_err(|e| failed("the UDP histogram", e))?;
        daemon_part.block(config, block, &mut parts)?;
        parts.adapter_block(wire, &sock, &mut buf, block)?;
    }
    let out = adapter.stop(Duration::from_secs(5));
    let _ = daemon.stop(Duration::from_secs(5));
    let adapter_json: serde_json::Value = out
        .stdout
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok())
        .ok_or_else(|| failed("the adapter's report", &out.stderr))?;
    Ok((parts, adapter_json))
}

/// The daemon's part measured alone: a joint state published and its rates awaited.
struct DaemonPart {
    js: ipc::Pub<crate::contract::JointState>,
    notify: iceoryx2::port::notifier::Notifier<ipc::Ipc>,
    answers: ipc::AnswerWait,
    seq: u64,
}

impl DaemonPart {
    /// One block of `block` at the interface's cycle into `parts`.
    fn block(&mut self, config: &Config, block: Duration, parts: &mut Parts) -> Result<(), BenchError> {
        let q = config.sim_initial();
        let n = q.len().min(8);
        let (end, mut next) = (monotonic_ns() + block.as_nanos() as u64, monotonic_ns());
        while monotonic_ns() < end {
            pace(&mut next, CYCLE.as_nanos() as u64);
            self.seq += 1;
            let t0 = monotonic_ns();
            let mut state = crate::contract::JointState {
                seq: self.seq,
                stamp_ns: t0,
                dof: config.robot().dof() as u32,
                ..Default::default()
            };
            state.position[..n].copy_from_slice(&q.as_slice()[..n]);
            ipc::send(&self.js, state)?;
            let _ = self.notify.notify();
            match self.answers.wait_for(self.seq, CYCLE) {
                Some(_) => parts
                    .daemon
                    .saturating_record(monotonic_ns().saturating_sub(t0).max(1)),
                None => parts.daemon_lost += 1,
            }
        }
        Ok(())
    }
}

/// The rows' histograms and losses: the UDP floor, the daemon's part, the adapter's
/// whole round trip.
struct Parts {
    udp: hdrhistogram::Histogram<u64>,
    daemon: hdrhistogram::Histogram<u64>,
    daemon_lost: u64,
    adapter: hdrhistogram::Histogram<u64>,
    adapter_lost: u64,
    /// The interface's message count, its id.
    n: u32,
}

impl Parts {
    fn new() -> Self {
        Self {
            udp: new_histogram(),
            daemon: new_histogram(),
            daemon_lost: 0,
            adapter: new_histogram(),
            adapter_lost: 0,
            n: 0,
        }
    }

    /// One block of `block` through the adapter, this process as the controller.
    fn adapter_block(
        &mut self,
        wire: &Wire,
        sock: &std::net::UdpSocket,
        buf: &mut [u8],
        block: Duration,
    ) -> Result<(), BenchError> {
        let (end, mut next) = (monotonic_ns() + block.as_nanos() as u64, monotonic_ns());
        while monotonic_ns() < end {
            pace(&mut next, CYCLE.as_nanos() as u64);
            self.n += 1;
            let bytes = wire.message(self.n);
            let t0 = monotonic_ns();
            sock.send(&bytes)?;
            let answered = loop {
                match sock.recv(buf) {
                    Ok(k) if wire.answers(&buf[..k], self.n) => break true,
                    Ok(_) => {}
                    Err(_) => break false,
                }
            };
            if answered {
                self.adapter
                    .saturating_record(monotonic_ns().saturating_sub(t0).max(1));
            } else {
                self.adapter_lost += 1;
            }
        }
        Ok(())
    }

    /// The rows and ratios into `report`, the in-to-out row from the adapter's report `a`.
    fn fill(&self, report: &mut InterfaceBenchReport, iface: Interface, a: &serde_json::Value) {
        let rows = &mut report.round_trips;
        rows.insert("udp".into(), summarize(&self.udp));
        rows.insert("daemon_triggered".into(), summarize(&self.daemon));
        report.lost.insert("daemon_triggered".into(), self.daemon_lost);
        let (rt_row, io_row) = (format!("{iface}_round_trip"), format!("{iface}_in_to_out"));
        rows.insert(rt_row.clone(), summarize(&self.adapter));
        report.lost.insert(rt_row.clone(), self.adapter_lost);
        let ns = |k: &str| a[k].as_u64().unwrap_or(0);
        rows.insert(
            io_row,
            LatencySummary {
                count: ns("messages"),
                p50_ns: ns("in_to_out_p50_ns"),
                p99_ns: ns("in_to_out_p99_ns"),
                p999_ns: ns("in_to_out_p999_ns"),
                max_ns: ns("in_to_out_max_ns"),
            },
        );
        let parts = rows["udp"].p50_ns + rows["daemon_triggered"].p50_ns;
        report.round_trip_over_parts = rows[&rt_row].p50_ns as f64 / parts.max(1) as f64;
        report.in_to_out_p99_over_cycle = ns("in_to_out_p99_ns") as f64 / CYCLE.as_nanos() as f64;
    }
}
