//! `demo --interface egm|rsi`: the scenario through a robot interface instead of the
//! simulator. The daemon runs triggered (each controller message answered as it comes),
//! the adapter (`servoloop egm` or `rsi`) on a free loopback port, and the emulated
//! controller (`servoloop emulate egm|rsi`) with the interface's cycle, lag and stop
//! rules, starting where the simulator would. Both print their counts at exit; the
//! report carries them, and the run fails on a stop, a limit the controller would
//! refuse, an unreadable message, or more than 1% of cycles without their reply.

use super::{DemoError, DemoOptions, spawn};
use crate::cli::adapters::{Interface, ToolRtArgs};
use crate::cli::args::{AdapterArgs, EgmArgs, EmulateEgmArgs, EmulateRsiArgs, RsiArgs};
use crate::cli::argv::argv;
use crate::config::Config;
use crate::tools::child::Child;

/// The adapter and the emulator below the daemon's SCHED_FIFO priority, as a
/// controller's co-process and the controller itself run beside it.
const ADAPTER_FIFO: i64 = 70;
const EMULATOR_FIFO: i64 = 60;

/// What the interface's two children said at exit.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct InterfaceReport {
    pub interface: String,
    /// The adapter's JSON line (`servoloop egm|rsi`).
    pub adapter: serde_json::Value,
    /// The emulated controller's JSON line (`servoloop emulate egm|rsi`).
    pub emulator: serde_json::Value,
}

/// Starts the adapter, then the emulator aimed at it: (adapter, emulator).
pub(super) fn spawn_children(
    config: &Config,
    opts: &DemoOptions,
    iface: Interface,
    prefix: &str,
    initial: Vec<f64>,
) -> Result<(Child, Child), DemoError> {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map_err(|source| DemoError::Spawn {
            what: "the adapter",
            source,
        })?
        .port();
    let listen: std::net::SocketAddr = ([127, 0, 0, 1], port).into();
    let fifo = |p: i64| config.realtime().fifo_priority.map(|_| p);
    let adapter = AdapterArgs::child(prefix, listen, fifo(ADAPTER_FIFO));
    let rt = ToolRtArgs {
        cpu: None,
        fifo_priority: fifo(EMULATOR_FIFO),
    };
    let src = &opts.source;
    let (a, e) = match iface {
        Interface::Egm => (
            argv(
                src,
                &EgmArgs {
                    adapter,
                    cycle: 0.004,
                },
            ),
            argv(
                src,
                &EmulateEgmArgs {
                    initial: Some(initial),
                    rt,
                    ..EmulateEgmArgs::defaults(listen)
                },
            ),
        ),
        Interface::Rsi => (
            argv(
                src,
                &RsiArgs {
                    adapter,
                    cycle: 0.004,
                },
            ),
            argv(
                src,
                &EmulateRsiArgs {
                    initial: Some(initial),
                    rt,
                    ..EmulateRsiArgs::defaults(listen)
                },
            ),
        ),
    };
    let adapter = spawn("the adapter", a)?;
    // The adapter's socket is bound before the emulator's first message.
    std::thread::sleep(std::time::Duration::from_millis(200));
    Ok((adapter, spawn("the emulated controller", e)?))
}

/// The report's interface part from the children's last lines, and what fails the run.
pub(super) fn report(
    iface: Interface,
    adapter_out: &str,
    emulator_out: &str,
) -> (InterfaceReport, Vec<String>) {
    let last = |out: &str| {
        out.lines()
            .rev()
            .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .unwrap_or(serde_json::Value::Null)
    };
    let (adapter, emulator) = (last(adapter_out), last(emulator_out));
    let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap_or(0);
    let mut failures = Vec::new();
    if emulator.is_null() {
        failures.push("no counts from the emulated controller".into());
    }
    if adapter.is_null() {
        failures.push("no counts from the adapter".into());
    }
    let cycles = n(&emulator, "cycles");
    let (missing, limits) = match iface {
        Interface::Egm => (
            n(&emulator, "missing_replies"),
            n(&emulator, "speed_limit_violations") + n(&emulator, "position_deviation_violations"),
        ),
        Interface::Rsi => (
            n(&emulator, "late_packets"),
            n(&emulator, "speed_limit_violations"),
        ),
    };
    if n(&emulator, "stops") > 0 {
        failures.push(format!(
            "the emulated controller stopped {} times",
            n(&emulator, "stops")
        ));
    }
    if limits > 0 {
        failures.push(format!("{limits} commands beyond the controller's limits"));
    }
    // A session's first message can go unanswered (the daemon connects to the adapter's
    // new publisher when it next wakes): 1% and 3 more.
    if missing > cycles / 100 + 3 {
        failures.push(format!(
            "{missing} of {cycles} cycles without their reply in time"
        ));
    }
    let unreadable = n(&emulator, "malformed_replies") + n(&adapter, "malformed") + n(&adapter, "bad_joints");
    if unreadable > 0 {
        failures.push(format!("{unreadable} messages that did not read"));
    }
    let r = InterfaceReport {
        interface: iface.to_string(),
        adapter,
        emulator,
    };
    (r, failures)
}
