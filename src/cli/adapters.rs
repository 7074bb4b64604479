//! The robot interfaces' arguments: `servoloop egm` and `servoloop rsi` (the adapters)
//! and `servoloop emulate egm|rsi` (the robot side, for tests and demos), built with the
//! cargo features `egm` and `rsi` (the joint maps are the configuration's `[egm]` and
//! `[rsi]` tables); the interfaces `bench --interface` measures, and the controllers'
//! checks `sim --limits` applies.

use super::args::IpcArgs;
use super::parse::{non_negative, number, positive_seconds, seconds};
use clap::{Args, Subcommand};

/// A controller's checks the simulator applies (`sim --limits`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SimLimits {
    /// Franka Panda (FCI).
    Franka,
}

/// A robot controller's interface (`bench --interface`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Interface {
    /// ABB Externally Guided Motion.
    Egm,
    /// KUKA RobotSensorInterface.
    Rsi,
}

impl std::fmt::Display for Interface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Egm => "egm",
            Self::Rsi => "rsi",
        })
    }
}

/// The UDP port EGM's examples use for the sensor (the UdpUc device's remote port).
pub const DEFAULT_EGM_PORT: u16 = 6510;
/// The UDP port of KUKA's RSI examples (the ETHERNET object's configured port).
pub const DEFAULT_RSI_PORT: u16 = 59152;
/// RSI's two cycles (s): IPO_FAST and IPO.
pub const RSI_CYCLES: [f64; 2] = [0.004, 0.012];

/// A tool's CPU and scheduling, as a controller's co-process or the controller itself
/// would run.
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct ToolRtArgs {
    /// Pin to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Run at this SCHED_FIFO priority (a controller's co-process is a real-time task);
    /// none: normal scheduling.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(1..=99))]
    pub fifo_priority: Option<i64>,
}

/// The controller an adapter answers (`--controller`): its IP address, and its port when
/// given (any port otherwise: a controller may send from an ephemeral one).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerAddr {
    pub ip: std::net::IpAddr,
    pub port: Option<u16>,
}

impl ControllerAddr {
    /// Whether a datagram from `from` may be the controller's.
    pub fn admits(&self, from: std::net::SocketAddr) -> bool {
        from.ip() == self.ip && self.port.is_none_or(|p| p == from.port())
    }
}

impl std::fmt::Display for ControllerAddr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.port {
            Some(p) => std::net::SocketAddr::new(self.ip, p).fmt(f),
            None => self.ip.fmt(f),
        }
    }
}

/// `--controller`: an IP address or a socket address (`[v6]:port` for IPv6).
pub fn controller_addr(s: &str) -> Result<ControllerAddr, String> {
    if let Ok(a) = s.parse::<std::net::SocketAddr>() {
        return Ok(ControllerAddr {
            ip: a.ip(),
            port: Some(a.port()),
        });
    }
    s.parse::<std::net::IpAddr>()
        .map(|ip| ControllerAddr { ip, port: None })
        .map_err(|_| format!("expected an IP address or IP:PORT, got {s:?}"))
}

/// What every adapter takes beside its cycle.
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct AdapterArgs {
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Where the controller's messages come (this host's address and port); default
    /// 127.0.0.1 and the interface's port (EGM 6510, RSI 59152). On the controller's
    /// network, name this host's address on it (not 0.0.0.0) and `--controller`.
    #[arg(long, value_name = "ADDR:PORT")]
    pub listen: Option<std::net::SocketAddr>,
    /// The robot controller's address (IP, or IP:PORT): datagrams from anywhere else are
    /// dropped unread and counted (`strangers`). Required unless `--listen` is loopback.
    #[arg(long, value_name = "IP[:PORT]", value_parser = controller_addr)]
    pub controller: Option<ControllerAddr>,
    /// How long the session's controller may be silent before another sender (one that
    /// `--controller` admits) may open a new session (s); default 1.
    #[arg(long, value_name = "S", value_parser = positive_seconds)]
    pub session_timeout: Option<f64>,
    /// The longest wait for the daemon's answer before a reply without motion (s); half a
    /// cycle by default, which keeps every reply within the cycle.
    #[arg(long, value_name = "S", value_parser = positive_seconds)]
    pub answer_timeout: Option<f64>,
    /// How long to busy-poll for the daemon's answer before blocking on its event (s):
    /// the answer usually comes within it, and then the event wake-up (tens of
    /// microseconds on a VM) is skipped. At most this much of one core per cycle, and
    /// only until the answer; 0 blocks at once. Default 0.0005, capped at the timeout.
    #[arg(long, value_name = "S", value_parser = non_negative)]
    pub answer_spin: Option<f64>,
    /// Stop after this many seconds (as on SIGTERM).
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub rt: ToolRtArgs,
}

impl AdapterArgs {
    /// An adapter child of this process: on `listen` (loopback), the services under
    /// `prefix`, its loop at `fifo_priority` (none: normal priority), every other option
    /// its default.
    pub fn child(prefix: &str, listen: std::net::SocketAddr, fifo_priority: Option<i64>) -> Self {
        Self {
            ipc: IpcArgs {
                robot: None,
                iceoryx_prefix: Some(prefix.to_string()),
            },
            listen: Some(listen),
            rt: ToolRtArgs {
                cpu: None,
                fifo_priority,
            },
            ..Self::default()
        }
    }
}

/// `servoloop egm`.
#[derive(Args, Debug, Clone, PartialEq)]
pub struct EgmArgs {
    #[command(flatten)]
    pub adapter: AdapterArgs,
    /// The EGM cycle (s): 0.004 at EGM's fastest; the position reference is one cycle
    /// ahead along the speed reference.
    #[arg(long, value_name = "S", value_parser = positive_seconds, default_value_t = 0.004)]
    pub cycle: f64,
}

/// `servoloop rsi`.
#[derive(Args, Debug, Clone, PartialEq)]
pub struct RsiArgs {
    #[command(flatten)]
    pub adapter: AdapterArgs,
    /// The RSI cycle (s): 0.004 (IPO_FAST) or 0.012 (IPO); each reply's correction is the
    /// answered rate times the cycle.
    #[arg(long, value_name = "S", value_parser = rsi_cycle, default_value_t = 0.004)]
    pub cycle: f64,
}

/// An RSI cycle: 0.004 or 0.012.
fn rsi_cycle(s: &str) -> Result<f64, String> {
    let v = positive_seconds(s)?;
    RSI_CYCLES
        .iter()
        .any(|c| (c - v).abs() < 1e-12)
        .then_some(v)
        .ok_or_else(|| format!("RSI runs at 0.004 (IPO_FAST) or 0.012 (IPO), got {v}"))
}

/// `servoloop emulate <interface>`.
#[derive(Subcommand, Debug, Clone, PartialEq)]
pub enum EmulateKind {
    /// An ABB controller's side of EGM: its messages every cycle, its lag, its stop rules.
    Egm(EmulateEgmArgs),
    /// A KUKA controller's side of RSI: its messages every cycle, its lag, its late-packet
    /// stop.
    Rsi(EmulateRsiArgs),
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct EmulateArgs {
    #[command(subcommand)]
    pub kind: EmulateKind,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct EmulateEgmArgs {
    /// The adapter's address.
    #[arg(long, value_name = "ADDR:PORT", default_value_t = std::net::SocketAddr::from(([127, 0, 0, 1], DEFAULT_EGM_PORT)))]
    pub target: std::net::SocketAddr,
    /// The EGM cycle (s).
    #[arg(long, value_name = "S", value_parser = positive_seconds, default_value_t = 0.004)]
    pub cycle: f64,
    /// Start joints q1,...,qn (rad, the model's); default sim.initial_joints.
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true, value_delimiter = ',', value_parser = number)]
    pub initial: Option<Vec<f64>>,
    /// Command-to-motion dead time (s).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = 0.012)]
    pub dead_time: f64,
    /// Command-to-motion first-order time constant (s).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = 0.036)]
    pub time_constant: f64,
    /// No valid reply for this long stops the motion (EGMSetupUC's \CommTimeout).
    #[arg(long, value_name = "S", value_parser = positive_seconds, default_value_t = 1.0)]
    pub comm_timeout: f64,
    /// A position reference further than this from the joint stops the motion (deg).
    #[arg(long, value_name = "DEG", value_parser = positive_seconds, default_value_t = 5.0)]
    pub max_position_deviation: f64,
    /// Stop after this many seconds, print the counts as JSON.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub rt: ToolRtArgs,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct EmulateRsiArgs {
    /// The adapter's address.
    #[arg(long, value_name = "ADDR:PORT", default_value_t = std::net::SocketAddr::from(([127, 0, 0, 1], DEFAULT_RSI_PORT)))]
    pub target: std::net::SocketAddr,
    /// The RSI cycle (s): 0.004 or 0.012.
    #[arg(long, value_name = "S", value_parser = rsi_cycle, default_value_t = 0.004)]
    pub cycle: f64,
    /// Start joints q1,...,qn (rad, the model's); default sim.initial_joints.
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true, value_delimiter = ',', value_parser = number)]
    pub initial: Option<Vec<f64>>,
    /// Command-to-motion dead time (s).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = 0.048)]
    pub dead_time: f64,
    /// Command-to-motion first-order time constant (s).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = 0.072)]
    pub time_constant: f64,
    /// This many late packets in a row stop the motion (the ETHERNET object's Timeout).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), default_value_t = 100)]
    pub timeout: u64,
    /// Stop after this many seconds, print the counts as JSON.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub rt: ToolRtArgs,
}

impl EmulateEgmArgs {
    /// The command line's defaults, aimed at `target`.
    pub fn defaults(target: std::net::SocketAddr) -> Self {
        Self {
            target,
            cycle: 0.004,
            initial: None,
            dead_time: 0.012,
            time_constant: 0.036,
            comm_timeout: 1.0,
            max_position_deviation: 5.0,
            duration: None,
            rt: ToolRtArgs::default(),
        }
    }
}

impl EmulateRsiArgs {
    /// The command line's defaults, aimed at `target`.
    pub fn defaults(target: std::net::SocketAddr) -> Self {
        Self {
            target,
            cycle: 0.004,
            initial: None,
            dead_time: 0.048,
            time_constant: 0.072,
            timeout: 100,
            duration: None,
            rt: ToolRtArgs::default(),
        }
    }
}
