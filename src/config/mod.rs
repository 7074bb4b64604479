//! Configuration: TOML text -> raw serde structs ([`raw`]) -> command-line [`Overrides`]
//! applied to the raw values -> checks ([`validate`]) -> a typed [`Config`] that the rest of
//! the program trusts. A `Config` has no public constructor and no public mutable field:
//! one that exists has passed every check, overrides included.
//!
//! Error policy: every problem is one [`ConfigError`] naming the file, the key path (as in
//! `joints[2].velocity_limit`, or the command-line flag that set it) and the reason.
//! Unknown keys are errors. The binary turns a `ConfigError` into exit code 2.
//!
//! Units are SI throughout: m, rad, s, rad/s, rad/s^2.

mod adapters;
mod collision;
mod load;
pub mod mesh;
mod mesh_dae;
pub mod mesh_fit;
pub mod ranges;
mod raw;
mod robot;
pub mod urdf;
mod validate;

use crate::collision::CollisionModel;
use crate::kinematics::irb1400::Irb1400Params;
use crate::kinematics::limits::JointLimits;
use crate::kinematics::{Chain, DhJoint, JointVec};
use crate::solver::Damping;
use serde::Deserialize;
use std::path::PathBuf;

pub use adapters::{AxisMap, JointMap, RSI_AXES, RsiSettings};
pub use load::{MAX_CONFIG_BYTES, MAX_URDF_BYTES, open_bounded, read_bounded, read_bytes_bounded};
pub use validate::validate_name;

/// The default robot, embedded so every command works without a config path.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../../config/irb1400.toml");
/// How the embedded default is named in messages.
pub const DEFAULT_CONFIG_NAME: &str = "<embedded config/irb1400.toml>";
/// The servo, simulator and real-time settings of a robot given by `--urdf` alone.
pub const URDF_DEFAULTS_TOML: &str = include_str!("../../config/urdf_defaults.toml");
/// The robot name in `URDF_DEFAULTS_TOML`, replaced by the URDF's own `<robot name>`.
const URDF_NAME_PLACEHOLDER: &str = "from-urdf";

/// The acceleration limit's default rule for a URDF joint without one (URDF 1.0 has no
/// acceleration): full speed in this time (s), `a = v / ACCELERATION_RAMP_S`. 0.25 s is
/// what the IRB 1400's configuration uses (about 0.24 s): gentle for teleoperation, well
/// inside what industrial and collaborative drives do.
pub const ACCELERATION_RAMP_S: f64 = 0.25;

/// Where the configuration comes from: the command line's `--config`, or `--urdf` with
/// its links, or neither (the embedded IRB 1400).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ConfigSource {
    /// `--config FILE`: a TOML file (which may name a URDF in `[robot] urdf`).
    pub config: Option<PathBuf>,
    /// `--urdf FILE`: a URDF with default servo settings (`URDF_DEFAULTS_TOML`).
    pub urdf: Option<PathBuf>,
    /// `--base-link`, `--tip-link` (with `--urdf`).
    pub base_link: Option<String>,
    pub tip_link: Option<String>,
    /// `--mesh-path`: folders holding the packages a URDF's `package://` meshes name.
    pub mesh_path: Vec<PathBuf>,
}

impl ConfigSource {
    /// A TOML file.
    pub fn toml(path: impl Into<PathBuf>) -> Self {
        Self {
            config: Some(path.into()),
            ..Self::default()
        }
    }
    /// A URDF file with default servo settings.
    pub fn urdf(path: impl Into<PathBuf>, base_link: Option<&str>, tip_link: Option<&str>) -> Self {
        Self {
            urdf: Some(path.into()),
            base_link: base_link.map(str::to_string),
            tip_link: tip_link.map(str::to_string),
            ..Self::default()
        }
    }
}

/// Lowest and highest loop rates accepted (Hz).
pub const MIN_RATE_HZ: f64 = 1.0;
pub const MAX_RATE_HZ: f64 = 20_000.0;

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {key}: {reason}")]
pub struct ConfigError {
    pub file: String,
    pub key: String,
    pub reason: String,
}

/// How the daemon's loop is driven (`servo.mode`, `--mode`). The status message carries
/// [`LoopMode::wire_code`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LoopMode {
    /// Fixed rate on absolute deadlines.
    #[default]
    Clocked,
    /// Wakes on each joint-state event and answers that sample.
    Triggered,
    /// Busy-polls the joint-state buffer and answers each sample at once (burns a core).
    Polling,
    /// Learns when joint states arrive, sleeps until just before the next one, busy-polls
    /// briefly around it, then blocks on the event (contract version 3).
    Predictive,
}

impl LoopMode {
    pub const ALL: [LoopMode; 4] = [Self::Clocked, Self::Triggered, Self::Polling, Self::Predictive];

    /// The name in the config file and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Clocked => "clocked",
            Self::Triggered => "triggered",
            Self::Polling => "polling",
            Self::Predictive => "predictive",
        }
    }
    /// `ServoStatus::mode`.
    pub fn wire_code(self) -> u32 {
        match self {
            Self::Clocked => 0,
            Self::Triggered => 1,
            Self::Polling => 2,
            Self::Predictive => 3,
        }
    }
    pub fn from_wire_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.wire_code() == code)
    }
}

impl std::fmt::Display for LoopMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which implementation of the damped solve the servo step uses (`servo.solver`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    /// Closed-form Jacobian where the robot has one, LDL^T of J^T J, sigma_min by
    /// warm-started inverse iteration with a trust check, SVD fallback.
    #[default]
    Fast,
    /// The chain's Jacobian and a full SVD every tick (`solver::solve_svd`).
    Reference,
}

impl SolverKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Fast => "fast",
            Self::Reference => "reference",
        }
    }
}

/// `robot.closed_form`: which closed-form kinematics apply, if any.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ClosedForm {
    #[default]
    None,
    Irb1400,
}

/// The robot: kinematics and limits.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    /// Service-name component: `[a-z0-9_-]{1,32}`.
    pub name: String,
    pub joint_names: Vec<String>,
    pub chain: Chain,
    /// Present when the chain has the IRB 1400's structure and the file asks for it.
    pub closed_form: Option<Irb1400Params>,
    pub limits: JointLimits,
    /// Where the kinematics came from (what `check` reports).
    pub model: ModelSource,
    /// Which rule gave each joint's limits, in joint order.
    pub limit_sources: Vec<JointLimitSources>,
}

/// The kinematic model's origin.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelSource {
    /// `[[joints]]`: a standard DH table.
    Dh(Vec<DhJoint>),
    Urdf(UrdfInfo),
}

/// What `check` says of a URDF model.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfInfo {
    pub file: String,
    pub base_link: String,
    pub tip_link: String,
    /// Fixed joints on the chain, folded into the link transforms.
    pub folded: Vec<String>,
    /// Joints off the chain (fingers, sensors): not servoed.
    pub ignored: Vec<String>,
}

/// Where one limit value came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitSource {
    /// The TOML's `[[joints]]` table (DH models).
    Toml,
    /// The URDF's `<limit>`.
    Urdf,
    /// `[joint_limits.NAME]` in the TOML.
    Override,
    /// No value anywhere: the stated default rule (`ACCELERATION_RAMP_S`).
    DefaultRule,
    /// A continuous joint: no position bound.
    Unbounded,
    /// No value, and none needed (a jerk limit is optional).
    Absent,
}

impl LimitSource {
    pub fn describe(self) -> String {
        match self {
            Self::Toml => "config [[joints]]".into(),
            Self::Urdf => "URDF <limit>".into(),
            Self::Override => "config [joint_limits]".into(),
            Self::DefaultRule => format!("default: full speed in {ACCELERATION_RAMP_S} s"),
            Self::Unbounded => "continuous joint: unbounded".into(),
            Self::Absent => "none".into(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct JointLimitSources {
    pub position: LimitSource,
    pub velocity: LimitSource,
    pub acceleration: LimitSource,
    pub jerk: LimitSource,
}

impl RobotModel {
    pub fn dof(&self) -> usize {
        self.chain.dof()
    }
}

/// Sanity bounds on incoming messages: beyond these a value is garbage, not a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputLimits {
    /// Largest accepted linear tool speed in a twist command (m/s).
    pub max_linear_speed: f64,
    /// Largest accepted angular speed in a twist command (rad/s).
    pub max_angular_speed: f64,
    /// How far past a position bound a measured joint may be and still count as real (rad).
    pub position_tolerance: f64,
    /// A jog rate above this multiple of the joint's velocity limit is rejected (a smaller
    /// excess is scaled down by the velocity limit like any other motion).
    pub max_jog_factor: f64,
    /// How far in the future a message stamp may be (s) before it is rejected as coming
    /// from another clock.
    pub max_future_stamp: f64,
}

/// Servo settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoSettings {
    pub rate_hz: f64,
    pub mode: LoopMode,
    pub solver: SolverKind,
    /// A command older than this (s) is stale: decelerate to zero and hold.
    pub command_timeout: f64,
    /// A joint state older than this (s) is stale: publish zero.
    pub state_timeout: f64,
    pub damping: Damping,
    pub input: InputLimits,
    /// Which of `[vx vy vz wx wy wz]` (base or tool frame, as the command says) the servo
    /// tracks; the others are left free (`servo.task_mask`).
    pub task_mask: [bool; 6],
    pub nullspace: Nullspace,
    /// Clocked mode only: the ticks' phase follows the predicted joint-state arrivals
    /// (`servo.phase_lock`).
    pub phase_lock: bool,
    /// Predictive mode: the most the loop busy-polls per tick (s,
    /// `servo.max_spin`), the bound on its CPU use beyond the tick itself.
    pub max_spin: f64,
    pub pose: PoseSettings,
    /// `servo.tool_speed_limit` (m/s): the tool point's speed cap, when set.
    pub tool_speed_limit: Option<f64>,
}

/// Pose tracking (`servo.pose`): how a pose error becomes a twist, when the target counts
/// as reached, and which targets are out of reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSettings {
    /// 1/s: the linear velocity is `gain_linear * position error` (base frame).
    pub gain_linear: f64,
    /// 1/s: the angular velocity is `gain_angular * rotation error` (axis-angle, base frame).
    pub gain_angular: f64,
    /// Caps on the twist's linear (m/s) and angular (rad/s) speed.
    pub max_linear_speed: f64,
    pub max_angular_speed: f64,
    /// ARRIVED within these (m, rad).
    pub tolerance_linear: f64,
    pub tolerance_angular: f64,
    /// Targets further than this from the base origin (m) are rejected: the chain's reach
    /// (the sum of its link lengths, an upper bound) plus `servo.pose.reach_margin`.
    pub max_distance: f64,
    /// `servo.pose.feedforward`: the target's estimated velocity is added to the twist.
    pub feedforward: bool,
}

/// The secondary task in the null space of the primary one (`servo.nullspace`): joint
/// rates `gain * weight_i * (target_i - q_i)` (rad/s), projected so the tracked twist is
/// unchanged, applied only while a twist command is in force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nullspace {
    /// 1/s; 0 = off.
    pub gain: f64,
    /// rad (m for prismatic joints): a posture, or the middle of each bounded range.
    pub target: JointVec,
    /// 1 for the joints the task moves, 0 for the rest (unbounded joints under centring).
    pub weight: JointVec,
}

impl Nullspace {
    pub fn is_on(&self) -> bool {
        self.gain > 0.0
    }
}

/// Real-time setup of the loop thread (`[realtime]`, overridable on the command line;
/// applied by `sys::rt::apply`). Plain data here so the configuration layer does not
/// depend on the system layer.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct RtOptions {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults from swapped or lazily mapped
    /// memory in the loop (shared-memory segments mapped later are locked too).
    pub lock_memory: bool,
    /// SCHED_FIFO priority 1..=99; `None` leaves the default scheduler.
    pub fifo_priority: Option<i32>,
    /// CPUs to pin the calling thread to; empty = no pinning.
    pub cpus: Vec<usize>,
    /// Stack to touch at start (KiB) so the loop never faults a stack page in.
    pub prefault_stack_kib: usize,
    /// Timer slack (ns) for this thread: Linux defaults to 50 us, which delays every
    /// absolute-deadline wake-up by up to that much. `None` leaves it.
    pub timer_slack_ns: Option<u64>,
    /// A PM QoS request held for the process's lifetime (`/dev/cpu_dma_latency`, us): no
    /// CPU may enter an idle state that takes longer than this to leave. At 0 an idle CPU
    /// polls instead of halting, so a wake-up (a timer, an event, a sample) is answered in
    /// microseconds instead of after the idle state's exit (tens of microseconds on a VM
    /// whose idle vCPUs halt). Machine-wide while held; the kernel drops it when the
    /// process exits. `None` leaves the machine's idle states alone.
    pub cpu_dma_latency_us: Option<u32>,
    /// Any failure is fatal.
    pub strict: bool,
}

impl RtOptions {
    /// What servoloop's tool processes (the simulator, the bench's baselines and pong)
    /// apply to themselves: the minimal timer slack, and pinning when asked for.
    pub fn tool(cpu: Option<usize>) -> Self {
        Self {
            cpus: cpu.into_iter().collect(),
            timer_slack_ns: Some(1),
            ..Self::default()
        }
    }

    /// [`RtOptions::tool`] at a SCHED_FIFO priority (1..=99; 0 or none: normal scheduling).
    pub fn tool_fifo(cpu: Option<usize>, fifo_priority: Option<i64>) -> Self {
        Self {
            fifo_priority: fifo_priority.filter(|p| (1..=99).contains(p)).map(|p| p as i32),
            ..Self::tool(cpu)
        }
    }
}

/// The whole validated configuration. Read-only: built only by [`Config::load`] and
/// [`Config::from_toml`], which validate everything, command-line overrides included.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Where it came from, for messages.
    source: String,
    robot: RobotModel,
    servo: ServoSettings,
    /// Where the simulator starts (rad): `sim.initial_joints`, or the middle of each range.
    sim_initial: JointVec,
    /// Real-time setup of the daemon (`[realtime]`; none of it without the section).
    realtime: RtOptions,
    /// `demo.scenario`, a path already made relative to the working directory.
    demo_scenario: Option<String>,
    /// The body model, the cell and the damper's parameters (`[collision]`).
    collision: CollisionModel,
    /// The EGM adapter's joint map (`[egm]`, identity by default).
    egm: JointMap,
    /// The RSI adapter's map, element names and bound (`[rsi]`, KUKA's names by default);
    /// `None` for a chain of more than six joints without `[rsi]`.
    rsi: Option<RsiSettings>,
    /// What rebuilds this configuration from a recording (`replay`). Shared: a `Config`
    /// is cloned into every tool and thread, the URDF text need not be.
    recorded: std::sync::Arc<RecordedConfig>,
}

/// A configuration as a recording stores it: the file schema after the command line's
/// overrides (JSON, floats round-trip exactly) and the URDF's text when it has one.
/// [`Config::from_recorded`] turns it back into the same `Config`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordedConfig {
    pub raw_json: String,
    pub urdf: Option<String>,
}

/// Command-line values that replace configuration keys. They are applied to the raw file
/// before validation, so they pass the same checks; an error names the flag.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// `--robot`: `robot.name`.
    pub robot_name: Option<String>,
    /// `--rate`: `servo.rate_hz`.
    pub rate_hz: Option<f64>,
    /// `--mode`: `servo.mode`.
    pub mode: Option<LoopMode>,
    /// `--phase-lock`: `servo.phase_lock = true`.
    pub phase_lock: bool,
    /// `--no-phase-lock`: `servo.phase_lock = false` (the plain clocked mode).
    pub no_phase_lock: bool,
    /// `--max-spin`: `servo.max_spin`.
    pub max_spin: Option<f64>,
    /// `servo.solver` (benchmarks and tests compare the two).
    pub solver: Option<SolverKind>,
    /// `--fifo-priority`: `realtime.fifo_priority` (0 = off).
    pub fifo_priority: Option<i64>,
    /// `--cpu`: `realtime.cpus`.
    pub cpus: Option<Vec<i64>>,
    /// `--no-mlock`: `realtime.lock_memory = false`.
    pub no_mlock: bool,
    /// `--strict-rt`: `realtime.strict = true`.
    pub strict_rt: bool,
}

impl Overrides {
    /// Writes the overrides into the raw file; returns (key, flag) of each one applied.
    fn apply(&self, raw: &mut raw::RawConfig) -> Vec<(&'static str, &'static str)> {
        let mut applied = Vec::new();
        if let Some(name) = &self.robot_name {
            raw.robot.name = name.clone();
            applied.push(("robot.name", "--robot"));
        }
        if let Some(rate) = self.rate_hz {
            raw.servo.rate_hz = rate;
            applied.push(("servo.rate_hz", "--rate"));
        }
        if let Some(mode) = self.mode {
            raw.servo.mode = mode;
        }
        if self.phase_lock {
            raw.servo.phase_lock = true;
            applied.push(("servo.phase_lock", "--phase-lock"));
        }
        if self.no_phase_lock {
            raw.servo.phase_lock = false;
            applied.push(("servo.phase_lock", "--no-phase-lock"));
        }
        if let Some(s) = self.max_spin {
            raw.servo.max_spin = Some(s);
            applied.push(("servo.max_spin", "--max-spin"));
        }
        if let Some(solver) = self.solver {
            raw.servo.solver = solver;
        }
        let touches_rt = self.fifo_priority.is_some() || self.cpus.is_some() || self.strict_rt;
        if touches_rt && raw.realtime.is_none() {
            raw.realtime = Some(raw::RawRealtime::default());
        }
        if let Some(rt) = raw.realtime.as_mut() {
            if let Some(p) = self.fifo_priority {
                rt.fifo_priority = p;
                applied.push(("realtime.fifo_priority", "--fifo-priority"));
            }
            if let Some(cpus) = &self.cpus {
                rt.cpus = cpus.clone();
                applied.push(("realtime.cpus", "--cpu"));
            }
            rt.lock_memory &= !self.no_mlock;
            rt.strict |= self.strict_rt;
        }
        applied
    }
}

impl Config {
    /// Where the configuration came from (a path, or the embedded default's name).
    pub fn source(&self) -> &str {
        &self.source
    }
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }
    pub fn servo(&self) -> &ServoSettings {
        &self.servo
    }
    /// Where the simulator starts (rad).
    pub fn sim_initial(&self) -> &JointVec {
        &self.sim_initial
    }
    pub fn egm(&self) -> &JointMap {
        &self.egm
    }
    /// `[rsi]`, or `None` where it has no default (more than RSI's six axes).
    pub fn rsi(&self) -> Option<&RsiSettings> {
        self.rsi.as_ref()
    }
    pub fn realtime(&self) -> &RtOptions {
        &self.realtime
    }
    /// What a recording stores to rebuild this configuration.
    pub fn recorded(&self) -> &RecordedConfig {
        &self.recorded
    }
    pub fn collision(&self) -> &CollisionModel {
        &self.collision
    }
    /// `servoloop demo`'s default scenario (`demo.scenario`): a built-in name or a path.
    pub fn demo_scenario(&self) -> Option<&str> {
        self.demo_scenario.as_deref()
    }
}
