//! The command line as types. Everything clap can check is checked here, at parse time,
//! so a bad value exits 2 with clap's message before any configuration is read or any
//! child process starts; what needs the configuration (a joint list's length, a rate
//! override) is checked by `config` when the overrides are applied.
//!
//! The types live in the library, not in `main.rs`, because `demo`, `bench` and the tests
//! spawn this binary with typed arguments: [`super::argv`] renders them, and a test parses
//! the rendering back with [`Cli::try_parse_from`].

use super::parse::{
    bridge_command_rate, command_rate, iceoryx_prefix, loop_rate, non_negative, number, pose7,
    positive_seconds, robot_name, seconds, vector6,
};
use crate::config::LoopMode;
use crate::contract::TwistFrame;
use crate::histograms::log::DEFAULT_LOG_MAX_BYTES;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

pub use super::adapters::{
    AdapterArgs, EgmArgs, EmulateArgs, EmulateEgmArgs, EmulateKind, EmulateRsiArgs, Interface, RsiArgs,
    SimLimits,
};
pub use super::demo::DemoArgs;
pub use super::recording::{PlotArgs, RecordArgs, ReplayArgs};
pub use super::ros2::{Ros2Args, Ros2MsgArgs};

/// `servoloop run`'s default `--summary-interval` (s).
pub const DEFAULT_SUMMARY_INTERVAL_S: f64 = 10.0;
/// `servoloop sim`'s default `--rate` (Hz).
pub const DEFAULT_SIM_RATE_HZ: f64 = 1000.0;

#[derive(Parser, Debug, Clone, PartialEq)]
#[command(
    name = "servoloop",
    version,
    about = "Real-time Cartesian servo for industrial arms"
)]
pub struct Cli {
    /// Robot and servo configuration (TOML). Default: the embedded ABB IRB 1400.
    #[arg(long, global = true, value_name = "FILE", conflicts_with = "urdf")]
    pub config: Option<PathBuf>,
    /// The robot from a URDF file, with default servo settings (config/urdf_defaults.toml).
    #[arg(long, global = true, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// With --urdf: the chain's first link (default: the URDF's root link).
    #[arg(long, global = true, value_name = "LINK", requires = "urdf")]
    pub base_link: Option<String>,
    /// With --urdf: the chain's last link (default: the unique leaf below the base).
    #[arg(long, global = true, value_name = "LINK", requires = "urdf")]
    pub tip_link: Option<String>,
    /// A folder holding the packages a URDF's `package://` meshes name (repeatable;
    /// searched before the URDF's own folder and its parents).
    #[arg(long, global = true, value_name = "DIR")]
    pub mesh_path: Vec<PathBuf>,
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// Where the configuration comes from.
    pub fn source(&self) -> crate::config::ConfigSource {
        crate::config::ConfigSource {
            config: self.config.clone(),
            urdf: self.urdf.clone(),
            base_link: self.base_link.clone(),
            tip_link: self.tip_link.clone(),
            mesh_path: self.mesh_path.clone(),
        }
    }
}

// Parsed once per process: the size of the largest variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug, Clone, PartialEq)]
pub enum Command {
    /// Run the servo daemon (iceoryx2 services servoloop/ROBOT/...).
    Run(RunArgs),
    /// Validate the configuration and print a robot summary.
    Check(CheckArgs),
    /// Loopback simulator: publishes joint states, integrates the daemon's rates.
    Sim(SimArgs),
    /// Daemon + simulator + a scenario, then a report (the quickest way to see it work).
    Demo(DemoArgs),
    /// Publish one twist, jog or pose command repeatedly (a command source from the shell).
    Send(SendArgs),
    /// Show a running daemon's live counters and latency percentiles, refreshing in place.
    Stats(StatsArgs),
    /// Measure the whole loop (daemon + simulator) against the machine's own floor.
    Bench(BenchArgs),
    /// The responder of the bench's ping-pong baselines (started by `bench`).
    #[command(hide = true)]
    BenchPong(BenchPongArgs),
    /// Carry robots' services over Zenoh: status, joint states and rates out, remote
    /// commands in with --accept-commands (built with the cargo feature `zenoh`).
    Bridge(BridgeArgs),
    /// Print the IPC contract's payload layouts (sizes, offsets, type names).
    Contract(ContractArgs),
    /// Kinematics and the damped solve at one configuration.
    Analyze(AnalyzeArgs),
    /// The body model: suggested `collision.allowed` pairs, or distances of given shapes.
    Collision(CollisionArgs),
    /// Run a recording's inputs through this version's step and compare every output bit
    /// for bit (exit 0: identical; 1: the first tick that differs is printed).
    Replay(ReplayArgs),
    /// Draw a recording's joint rates, sigma_min and status as an SVG.
    Plot(PlotArgs),
    /// The bridge's ROS 2 messages: CDR to JSON and back, and their type hashes.
    Ros2Msg(Ros2MsgArgs),
    /// The sensor side of ABB EGM: the controller's joints in, the daemon's rates back as
    /// EGM's speed and position references (built with the cargo feature `egm`).
    Egm(EgmArgs),
    /// The sensor side of KUKA RSI: the controller's axes in, the daemon's rates back as
    /// the axis correction per cycle (built with the cargo feature `rsi`).
    Rsi(RsiArgs),
    /// A robot controller's side of an interface, for tests and demos: `emulate egm|rsi`.
    Emulate(EmulateArgs),
}

/// `servoloop bridge`'s default `--max-command-rate` (Hz per robot and command kind).
pub const DEFAULT_BRIDGE_COMMAND_RATE_HZ: f64 = 1000.0;
/// `servoloop bridge`'s default `--max-command-age` (s).
pub const DEFAULT_BRIDGE_COMMAND_AGE_S: f64 = 0.1;

#[derive(Args, Debug, Clone, PartialEq)]
pub struct BridgeArgs {
    /// A robot to bridge (repeat for several). Default: every robot whose services exist
    /// under the prefix, looked for again once per --stats-interval.
    #[arg(long = "robot", value_name = "NAME", value_parser = robot_name)]
    pub robots: Vec<String>,
    /// iceoryx2 prefix of the robots' services.
    #[arg(long, value_name = "PREFIX", value_parser = iceoryx_prefix)]
    pub iceoryx_prefix: Option<String>,
    /// A Zenoh endpoint to connect to (repeatable), e.g. tcp/192.168.1.20:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh endpoint to listen on (repeatable), e.g. tls/0.0.0.0:7447. Without it the
    /// bridge listens nowhere: it only connects.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh configuration file (Zenoh's JSON5); default: peer mode, no multicast
    /// scouting. --connect and --listen are added to it.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Forward every N-th joint state and rates sample (status: every one).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub decimate: u64,
    /// Republish remote twist, jog and pose commands into the local services (off:
    /// they are counted and ignored).
    #[arg(long)]
    pub accept_commands: bool,
    /// Allow --accept-commands on a listener that any host can reach without TLS or
    /// Zenoh authentication (refused otherwise: anyone on that network could move the
    /// robot).
    #[arg(long)]
    pub insecure: bool,
    /// Drop a remote command whose Zenoh timestamp is older than this on arrival (s).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = DEFAULT_BRIDGE_COMMAND_AGE_S)]
    pub max_command_age: f64,
    /// The most remote commands per second forwarded, per robot and command kind.
    #[arg(long, value_name = "HZ", value_parser = bridge_command_rate, default_value_t = DEFAULT_BRIDGE_COMMAND_RATE_HZ)]
    pub max_command_rate: f64,
    /// Seconds between the counters' publications on servoloop/ROBOT/bridge.
    #[arg(long, value_name = "S", value_parser = positive_seconds, default_value_t = 1.0)]
    pub stats_interval: f64,
    /// Stop after this many seconds (as on SIGTERM).
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
    /// The bridge's nice value, 0..=19 (default 10: below the daemon, which runs at 0 or
    /// SCHED_FIFO, so remote traffic cannot take the loop's CPU time).
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
    pub nice: i32,
    /// Pin the bridge (every thread, Zenoh's too) to these CPUs: keep it, and the network
    /// work it causes, off the daemon's CPU.
    #[arg(long, value_name = "CPU,...", value_delimiter = ',')]
    pub cpu: Vec<usize>,
    #[command(flatten)]
    pub ros2: Ros2Args,
}

impl Default for BridgeArgs {
    /// What `servoloop bridge` means without options.
    fn default() -> Self {
        Self {
            robots: Vec::new(),
            iceoryx_prefix: None,
            connect: Vec::new(),
            listen: Vec::new(),
            zenoh_config: None,
            decimate: 1,
            accept_commands: false,
            insecure: false,
            max_command_age: DEFAULT_BRIDGE_COMMAND_AGE_S,
            max_command_rate: DEFAULT_BRIDGE_COMMAND_RATE_HZ,
            stats_interval: 1.0,
            duration: None,
            nice: 10,
            cpu: Vec::new(),
            ros2: Ros2Args::default(),
        }
    }
}

/// `check`'s options.
#[derive(Args, Debug, Clone, PartialEq, Default)]
pub struct CheckArgs {
    /// Print the robot and its body model as JSON instead (every body: its link, shape,
    /// points in the link's frame, radius; docs/collision.md, "Describing the body").
    #[arg(long)]
    pub json: bool,
}

/// Which robot's services, on which iceoryx2 prefix: every subcommand that talks IPC.
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct IpcArgs {
    /// Robot name (service names servoloop/ROBOT/...); overrides robot.name.
    #[arg(long, value_parser = robot_name)]
    pub robot: Option<String>,
    /// iceoryx2 prefix for every shared-memory file: isolates a daemon and its clients.
    #[arg(long, value_name = "PREFIX", value_parser = iceoryx_prefix)]
    pub iceoryx_prefix: Option<String>,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct RunArgs {
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Loop rate in Hz; overrides servo.rate_hz.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// How the loop is driven; overrides servo.mode.
    #[arg(long, value_enum)]
    pub mode: Option<LoopMode>,
    /// Clocked mode: lock the ticks' phase to the joint-state arrivals (servo.phase_lock).
    #[arg(long, conflicts_with = "no_phase_lock")]
    pub phase_lock: bool,
    /// Clocked mode without the phase lock (servo.phase_lock = false): a tick on every
    /// deadline of a fixed grid, whenever the samples come.
    #[arg(long)]
    pub no_phase_lock: bool,
    /// Predictive mode: the most busy-polling per tick (s); overrides
    /// servo.max_spin.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub max_spin: Option<f64>,
    /// Stop after this many seconds (as on SIGTERM).
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
    /// Seconds between periodic summaries in the log (0: only at exit).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = DEFAULT_SUMMARY_INTERVAL_S)]
    pub summary_interval: f64,
    /// SCHED_FIFO priority 1..=99 (0: off); overrides realtime.fifo_priority.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(0..=99))]
    pub fifo_priority: Option<i64>,
    /// Pin the loop thread to these CPUs; overrides realtime.cpus.
    #[arg(long, value_name = "CPU,...", value_delimiter = ',')]
    pub cpu: Vec<usize>,
    /// Do not lock memory (overrides realtime.lock_memory).
    #[arg(long)]
    pub no_mlock: bool,
    /// Any real-time setup step that fails is fatal (exit code 2).
    #[arg(long)]
    pub strict_rt: bool,
    /// Write each latency histogram as NAME.hgrm and all of them as an interval log
    /// (servoloop.hlog) here, at each summary interval and at exit.
    #[arg(long, value_name = "DIR")]
    pub histogram_dir: Option<PathBuf>,
    /// With --histogram-dir: rotate the interval log to servoloop.hlog.1 at this size
    /// (bytes), so at most twice this is on disk.
    #[arg(long, value_name = "BYTES", default_value_t = DEFAULT_LOG_MAX_BYTES,
          value_parser = clap::value_parser!(u64).range(4096..))]
    pub histogram_log_max_bytes: u64,
    #[command(flatten)]
    pub recording: RecordArgs,
}

impl Default for RunArgs {
    /// What `servoloop run` with no options means.
    fn default() -> Self {
        Self {
            ipc: IpcArgs::default(),
            rate: None,
            mode: None,
            phase_lock: false,
            no_phase_lock: false,
            max_spin: None,
            duration: None,
            summary_interval: DEFAULT_SUMMARY_INTERVAL_S,
            fifo_priority: None,
            cpu: Vec::new(),
            no_mlock: false,
            strict_rt: false,
            histogram_dir: None,
            histogram_log_max_bytes: DEFAULT_LOG_MAX_BYTES,
            recording: RecordArgs::default(),
        }
    }
}

/// How the simulated robot departs from ideal (shared by `sim` and `demo`).
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct SimRobotArgs {
    /// First-order actuator lag time constant (s).
    #[arg(long, value_name = "S", value_parser = non_negative, default_value_t = 0.0)]
    pub lag: f64,
    /// Transport delay of the commands (s).
    #[arg(long, value_name = "S", value_parser = non_negative, default_value_t = 0.0)]
    pub delay: f64,
    /// Standard deviation of position noise on the published joints (rad).
    #[arg(long, value_name = "RAD", value_parser = non_negative, default_value_t = 0.0)]
    pub noise: f64,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct SimArgs {
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Joint-state publication rate (Hz).
    #[arg(long, value_name = "HZ", value_parser = loop_rate, default_value_t = DEFAULT_SIM_RATE_HZ)]
    pub rate: f64,
    /// Publish one joint state per received JointRates (pairs with `run --mode triggered`).
    #[arg(long)]
    pub on_rates: bool,
    /// Wait for the answer to each joint state by busy-polling for up to this long (us)
    /// before blocking on the event (`ipc::AnswerWait`); 0: block at once.
    #[arg(long, value_name = "US", default_value_t = 0)]
    pub spin_us: u64,
    /// Publish on time to the microsecond, as a controller whose cycle a hardware clock
    /// drives: sleep until this long (us) before each deadline, then busy-wait to it
    /// (this much CPU per cycle). 0: sleep to the deadline (the OS timer's jitter).
    #[arg(long, value_name = "US", default_value_t = 0)]
    pub cycle_spin_us: u64,
    #[command(flatten)]
    pub robot_model: SimRobotArgs,
    /// Start configuration q1,...,qn (rad); default sim.initial_joints.
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true, value_delimiter = ',', value_parser = number)]
    pub initial: Option<Vec<f64>>,
    /// Stop after this many seconds.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
    /// Print the summary as one JSON line on stdout at exit (`tools::sim::SimSummary`).
    #[arg(long)]
    pub summary_json: bool,
    /// Apply a robot controller's own checks each cycle: `franka`, the Panda's FCI limits
    /// and its 20-missed-cycles abort (counted in the summary).
    #[arg(long, value_enum)]
    pub limits: Option<SimLimits>,
    /// Seed of the position noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the round-trip histogram as round_trip.hgrm here at exit.
    #[arg(long, value_name = "DIR")]
    pub histogram_dir: Option<PathBuf>,
    /// Pin the simulator to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Run the simulator at this SCHED_FIFO priority (a controller's co-process is a
    /// real-time task); none: normal scheduling.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(1..=99))]
    pub fifo_priority: Option<i64>,
}

impl Default for SimArgs {
    /// What `servoloop sim` with no options means.
    fn default() -> Self {
        Self {
            ipc: IpcArgs::default(),
            rate: DEFAULT_SIM_RATE_HZ,
            on_rates: false,
            spin_us: 0,
            cycle_spin_us: 0,
            robot_model: SimRobotArgs::default(),
            initial: None,
            duration: None,
            summary_json: false,
            limits: None,
            seed: 1,
            histogram_dir: None,
            cpu: None,
            fifo_priority: None,
        }
    }
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct SendArgs {
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Tool-point twist vx,vy,vz,wx,wy,wz (m/s, rad/s), in the frame given by --frame.
    #[arg(
        long,
        value_name = "VX,VY,VZ,WX,WY,WZ",
        allow_hyphen_values = true,
        value_parser = vector6,
        conflicts_with_all = ["jog", "pose"],
        required_unless_present_any = ["jog", "pose"]
    )]
    pub twist: Option<[f64; 6]>,
    /// Frame of the twist's axes.
    #[arg(long, value_enum, default_value_t = TwistFrame::Base)]
    pub frame: TwistFrame,
    /// Joint rates q1,...,qn (rad/s).
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true, value_delimiter = ',', value_parser = number,
          conflicts_with = "pose")]
    pub jog: Option<Vec<f64>>,
    /// Target pose x,y,z (m), qx,qy,qz,qw (unit quaternion), of the tool in the base frame.
    #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", allow_hyphen_values = true, value_parser = pose7)]
    pub pose: Option<[f64; 7]>,
    /// Publication rate (Hz).
    #[arg(long, value_name = "HZ", value_parser = command_rate, default_value_t = 100.0)]
    pub rate: f64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<f64>,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct StatsArgs {
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Print one status and exit (no screen refresh).
    #[arg(long)]
    pub once: bool,
    /// Refresh interval (s).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = 0.5)]
    pub interval: f64,
    /// With --once: print the status as JSON.
    #[arg(long)]
    pub json: bool,
    /// Instead of showing the status, serve it as Prometheus metrics (OpenMetrics text)
    /// at http://ADDR:PORT/metrics until stopped.
    #[arg(long, value_name = "ADDR:PORT", conflicts_with_all = ["once", "json"])]
    pub prometheus: Option<std::net::SocketAddr>,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct BenchArgs {
    /// Seconds per measurement (each baseline and the servo run).
    #[arg(long, value_name = "S", value_parser = seconds, default_value_t = 5.0)]
    pub duration: f64,
    #[arg(long, value_name = "HZ", value_parser = loop_rate, default_value_t = 1000.0)]
    pub rate: f64,
    /// The daemon's mode (the baselines wake the same way).
    #[arg(long, value_enum, default_value_t = LoopMode::Clocked)]
    pub mode: LoopMode,
    /// Clocked mode with the phase lock (servo.phase_lock; the shipped configurations'
    /// default).
    #[arg(long, conflicts_with = "no_phase_lock")]
    pub phase_lock: bool,
    /// Clocked mode without the phase lock.
    #[arg(long)]
    pub no_phase_lock: bool,
    /// The simulator's spin for each answer before it blocks on the event (us). Default:
    /// nine tenths of a period in polling and predictive runs (the client side waits as
    /// fast as the servo), 0 otherwise.
    #[arg(long, value_name = "US")]
    pub sim_spin_us: Option<u64>,
    /// The simulator publishes on time to the microsecond, as a controller whose cycle a
    /// hardware clock drives, by busy-waiting this long (us) before each deadline (`sim
    /// --cycle-spin-us`); 0: it sleeps to each deadline, with the OS timer's jitter.
    #[arg(long, value_name = "US", default_value_t = 200)]
    pub sim_cycle_spin_us: u64,
    /// Pin the daemon (and the baselines' loop) to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Pin the simulator to this CPU.
    #[arg(long)]
    pub sim_cpu: Option<usize>,
    /// SCHED_FIFO priority for the daemon.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(0..=99))]
    pub fifo_priority: Option<i64>,
    /// SCHED_FIFO priority of the simulator and of the ping side of the baselines (the
    /// controller's co-process); default: none when idle, 70 with `--load`.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(0..=99))]
    pub sim_fifo_priority: Option<i64>,
    /// For the whole run, baselines included: N busy threads at normal priority on every
    /// CPU (a controller PC doing other work).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub load: usize,
    /// With `--load`: each busy thread streams through a 32 MiB buffer of its own (a
    /// memory-bandwidth hog) instead of spinning in its cache.
    #[arg(long, requires = "load")]
    pub load_memory: bool,
    /// N arms on this host: N daemons (robot names `arm1`..`armN`) and N simulators at
    /// once, each arm's round trip and missed samples side by side.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub arms: u32,
    /// After the main run, every mode (the phase lock, triggered, predictive, polling) one
    /// after the other against the floors of the same run.
    #[arg(long)]
    pub all_modes: bool,
    /// Where the .hgrm files, the interval log and the SVG plot go.
    #[arg(long, default_value = "bench-out")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Instead: the remote command -> rates -> remote round trip through `servoloop
    /// bridge` over loopback Zenoh, beside UDP ping-pong (built with `--features zenoh`).
    #[arg(long)]
    pub bridge: bool,
    /// Instead: a robot interface's adapter, this process as the controller at its cycle,
    /// beside UDP's round trip and the daemon's (built with `--features egm`).
    #[arg(long, value_enum, conflicts_with = "bridge")]
    pub interface: Option<Interface>,
}

#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct BenchPongArgs {
    #[arg(long, value_name = "PREFIX", value_parser = iceoryx_prefix)]
    pub iceoryx_prefix: Option<String>,
    #[arg(long)]
    pub polling: bool,
    #[arg(long)]
    pub udp: Option<u16>,
    /// With --udp: relay twists from UDP into ROBOT's twist service and its rates back (a
    /// hand-written UDP bridge, the baseline of `bench --bridge`).
    #[arg(long, value_name = "ROBOT")]
    pub relay: Option<String>,
    /// Answer twists over Zenoh instead, connecting to ENDPOINT (the floor of `bench
    /// --bridge`; built with `--features zenoh`).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
    #[arg(long)]
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority (the daemon's, when the pong stands in for it).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(1..=99))]
    pub fifo_priority: Option<i64>,
}

#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct ContractArgs {
    /// Machine-readable form, for clients in other languages to check themselves.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct CollisionArgs {
    /// Sample configurations within the position limits and print the link pairs to put
    /// in `collision.allowed` (always in contact, or near at the simulator's start pose).
    #[arg(long)]
    pub suggest: bool,
    /// Print the capsules fitted to the URDF's collision meshes (each link whose
    /// `<collision>` is only meshes) as `[[collision.bodies]]` TOML to keep.
    #[arg(long, conflicts_with_all = ["suggest", "query"])]
    pub fit: bool,
    /// How many configurations `--suggest` samples.
    #[arg(long, value_name = "N", default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub samples: u64,
    /// The sampler's seed (the same seed gives the same list).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Read a JSON array of shape pairs on standard input and print their distances,
    /// normals and closest points (docs/collision.md, "Checking the geometry").
    #[arg(long, conflicts_with = "suggest")]
    pub query: bool,
    /// Run N seeded safety runs (the step and the simulated robot: twists at random
    /// obstacles, jogs into the arm's own body) and print the worst distance below the
    /// security distance and every limit broken, as JSON (scripts/collision-sweep.sh).
    #[arg(long, value_name = "N", conflicts_with_all = ["suggest", "query"], value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub sweep: Option<u64>,
    /// Run again the one sweep run that starts from this generator state (a report's
    /// `worst_state`; `--run` its index), tracing every tick to standard error.
    #[arg(long, value_name = "STATE", requires = "run")]
    pub replay: Option<u64>,
    /// The replayed run's index (a report's `worst_run`).
    #[arg(long, value_name = "K")]
    pub run: Option<u64>,
    /// Ticks per `--sweep` run.
    #[arg(long, value_name = "N", default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub ticks: u64,
}

#[derive(Args, Debug, Clone, PartialEq)]
pub struct AnalyzeArgs {
    /// Joint positions q1,...,qn (rad).
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true, value_delimiter = ',', value_parser = number)]
    pub joints: Vec<f64>,
    /// Tool-point twist vx,vy,vz,wx,wy,wz (m/s, rad/s, base frame).
    #[arg(long, value_name = "VX,VY,VZ,WX,WY,WZ", allow_hyphen_values = true, value_parser = vector6)]
    pub twist: Option<[f64; 6]>,
    /// Tool wrench fx,fy,fz,mx,my,mz (N, N m about the tool point, base frame).
    #[arg(long, value_name = "FX,FY,FZ,MX,MY,MZ", allow_hyphen_values = true, value_parser = vector6)]
    pub wrench: Option<[f64; 6]>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}
