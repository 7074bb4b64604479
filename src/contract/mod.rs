//! The IPC contract (version [`CONTRACT_VERSION`]): payload types, service names, QoS and
//! status codes.
//! This is public API; `docs/ipc-contract.md` documents it byte by byte and
//! `tests/integration/contract_layout.rs` pins every size, alignment and offset.
//!
//! All payloads are `#[repr(C)]`, fixed size, little-endian (the host order on every
//! supported platform). Angles in rad, rates in rad/s, lengths in m, time stamps in
//! CLOCK_MONOTONIC nanoseconds. Arrays hold up to [`MAX_JOINTS`] entries; entries past
//! `dof` are zero.

use iceoryx2::prelude::ZeroCopySend;

mod codes;
mod layout;
mod obstacles;
pub mod table;

pub use codes::{MIN_DISTANCE_NONE, PairKind, RejectReason, SEVERITY_ORDER, StatusCode};
pub use layout::{FieldLayout, TypeLayout, layouts};
pub use obstacles::{
    MAX_OBSTACLE_ENTRIES, OBSTACLE_BOX, OBSTACLE_CAPSULE, OBSTACLE_HALFSPACE, OBSTACLE_NONE, OBSTACLE_SPHERE,
    ObstacleEntry, ObstacleTable,
};

/// Version of this contract; carried in [`ServoStatus::contract_version`].
pub const CONTRACT_VERSION: u32 = 10;
/// Joint arrays are this long on the wire, whatever the robot's `dof`.
pub const MAX_JOINTS: usize = 8;
// The servo writes a chain's joints straight into the wire arrays: they must be as long
// as the longest chain the kinematics accepts.
const _: () = assert!(MAX_JOINTS == crate::kinematics::MAX_DOF);

/// Measured joint positions, published by the controller (or the simulator).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::JointState")]
#[repr(C)]
pub struct JointState {
    /// Increases by one per sample; a decrease means the publisher restarted.
    pub seq: u64,
    /// When the positions were measured (CLOCK_MONOTONIC ns).
    pub stamp_ns: u64,
    /// Number of valid joints; must equal the robot's.
    pub dof: u32,
    pub reserved: u32,
    /// Joint positions (rad).
    pub position: [f64; MAX_JOINTS],
    /// Joint velocities (rad/s), informational.
    pub velocity: [f64; MAX_JOINTS],
}

/// Frame in which a [`TwistCommand`]'s vectors are expressed: the wire values.
pub const FRAME_BASE: u32 = 0;
pub const FRAME_TOOL: u32 = 1;

impl TwistCommand {
    /// A command for the twist `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s) in `frame`.
    pub fn new(seq: u64, stamp_ns: u64, frame: TwistFrame, twist: [f64; 6]) -> Self {
        let [vx, vy, vz, wx, wy, wz] = twist;
        Self {
            seq,
            stamp_ns,
            frame: frame.wire(),
            reserved: 0,
            linear: [vx, vy, vz],
            angular: [wx, wy, wz],
        }
    }
}

/// [`TwistCommand::frame`] as a type (`send --frame`, scenarios, the servo step).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum TwistFrame {
    /// The robot's base frame.
    #[default]
    Base,
    /// The tool frame at the current configuration (rotated into the base frame by the
    /// servo, with the forward kinematics of the joint state it answers).
    Tool,
}

impl TwistFrame {
    pub const fn wire(self) -> u32 {
        match self {
            Self::Base => FRAME_BASE,
            Self::Tool => FRAME_TOOL,
        }
    }
    pub const fn from_wire(v: u32) -> Option<Self> {
        match v {
            FRAME_BASE => Some(Self::Base),
            FRAME_TOOL => Some(Self::Tool),
            _ => None,
        }
    }
}

/// A Cartesian velocity setpoint of the tool point.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::TwistCommand")]
#[repr(C)]
pub struct TwistCommand {
    pub seq: u64,
    /// When the command was issued (CLOCK_MONOTONIC ns); its age drives the timeout.
    pub stamp_ns: u64,
    /// [`FRAME_BASE`] or [`FRAME_TOOL`]: the axes `linear` and `angular` are expressed in.
    pub frame: u32,
    pub reserved: u32,
    /// Tool-point linear velocity (m/s).
    pub linear: [f64; 3],
    /// Angular velocity (rad/s).
    pub angular: [f64; 3],
}

/// A joint-space velocity setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::JointJogCommand")]
#[repr(C)]
pub struct JointJogCommand {
    pub seq: u64,
    pub stamp_ns: u64,
    /// Must equal the robot's.
    pub dof: u32,
    pub reserved: u32,
    /// Joint rates (rad/s).
    pub velocity: [f64; MAX_JOINTS],
}

/// [`PoseCommand::frame`]: the only frame a pose target may be given in (contract
/// version 4; other values are rejected with `BAD_FRAME`).
pub const POSE_FRAME_BASE: u32 = 0;

/// A target pose of the tool (contract version 4): the servo turns the error between the
/// tool's current pose and this one into a twist every tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::PoseCommand")]
#[repr(C)]
pub struct PoseCommand {
    pub seq: u64,
    /// When the target was issued (CLOCK_MONOTONIC ns); its age drives the timeout: the
    /// sender must keep publishing it, as with twists.
    pub stamp_ns: u64,
    /// [`POSE_FRAME_BASE`]: `position` and `orientation` are in the robot's base frame.
    pub frame: u32,
    pub reserved: u32,
    /// Target tool-point position (m), base frame.
    pub position: [f64; 3],
    /// Target tool orientation, a unit quaternion `[x, y, z, w]` (the tool frame's axes in
    /// the base frame); a norm off by more than 1e-3 is rejected.
    pub orientation: [f64; 4],
}

/// The daemon's answer: joint-rate commands for the controller.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::JointRates")]
#[repr(C)]
pub struct JointRates {
    pub seq: u64,
    /// When these rates were computed (CLOCK_MONOTONIC ns).
    pub stamp_ns: u64,
    /// The joint sample these rates were computed from (0/0: none yet).
    pub joint_state_seq: u64,
    pub joint_state_stamp_ns: u64,
    /// The command in force (0: none).
    pub command_seq: u64,
    pub dof: u32,
    /// Most severe active condition, a [`StatusCode`].
    pub status: u32,
    /// One bit per active condition: bit `c` for status code `c`, plus [`FLAG_FINAL`].
    pub flags: u32,
    pub reserved: u32,
    /// Joint-rate commands (rad/s).
    pub velocity: [f64; MAX_JOINTS],
    /// Smallest singular value of J (mixed m/rad units); -1 when no valid joint state.
    pub sigma_min: f64,
    /// Damping lambda applied (0 = none).
    pub damping: f64,
    /// Common velocity scale applied by the velocity limit (1 = none).
    pub scale: f64,
}

/// Set on the daemon's last message before it exits (the rates are zero).
pub const FLAG_FINAL: u32 = 1 << 31;

/// One latency histogram's summary in [`ServoStatus`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("servoloop::LatencySummary")]
#[repr(C)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl LatencySummary {
    /// (p50, p99, p99.9, max) in microseconds, the unit every rendering shows.
    pub fn percentiles_us(&self) -> [f64; 4] {
        [self.p50_ns, self.p99_ns, self.p999_ns, self.max_ns].map(|ns| ns as f64 / 1000.0)
    }
}

/// `p50 1.2 us, p99 3.4 us, p99.9 5.6 us, max 7.8 us (n samples)`: the one-line form the
/// logs and reports use.
impl std::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [p50, p99, p999, max] = self.percentiles_us();
        write!(
            f,
            "p50 {p50:.1} us, p99 {p99:.1} us, p99.9 {p999:.1} us, max {max:.1} us ({} samples)",
            self.count
        )
    }
}

/// Index of each histogram in [`ServoStatus::latency`].
pub const LATENCY_WAKE: usize = 0;
pub const LATENCY_COMPUTE: usize = 1;
pub const LATENCY_TICK: usize = 2;
pub const LATENCY_INPUT_AGE: usize = 3;
/// Predictive mode and the phase lock: |stamp - predicted stamp| of each joint state
/// (contract version 3).
pub const LATENCY_PREDICTION_ERROR: usize = 4;
/// Predictive mode: busy-polling time per tick (contract version 3).
pub const LATENCY_SPIN: usize = 5;
pub const LATENCY_COUNT: usize = 6;
/// The histograms' names, in `LATENCY_*` index order (the interval log's tags, the
/// metrics' stage labels, `contract --json`'s `latency`).
pub const LATENCY_NAMES: [&str; LATENCY_COUNT] =
    ["wake", "compute", "tick", "input_age", "prediction_error", "spin"];

/// Input channels, for [`ServoStatus::last_reject_channel`]: the wire values.
pub const CHANNEL_JOINT_STATE: u32 = Channel::JointState as u32;
pub const CHANNEL_TWIST: u32 = Channel::Twist as u32;
pub const CHANNEL_JOG: u32 = Channel::Jog as u32;
/// Contract version 4.
pub const CHANNEL_POSE: u32 = Channel::Pose as u32;
/// Contract version 7.
pub const CHANNEL_OBSTACLES: u32 = Channel::Obstacles as u32;

/// The servo's input channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Channel {
    JointState = 1,
    Twist = 2,
    Jog = 3,
    Pose = 4,
    Obstacles = 5,
}

impl Channel {
    pub const ALL: [Channel; 5] = [
        Self::JointState,
        Self::Twist,
        Self::Jog,
        Self::Pose,
        Self::Obstacles,
    ];
    pub const COUNT: usize = Self::ALL.len();
    /// 0-based, for per-channel arrays.
    pub const fn index(self) -> usize {
        self as usize - 1
    }
    /// The topic the channel is read from.
    pub const fn topic(self) -> &'static str {
        match self {
            Self::JointState => TOPIC_JOINT_STATE,
            Self::Twist => TOPIC_TWIST_COMMAND,
            Self::Jog => TOPIC_JOG_COMMAND,
            Self::Pose => TOPIC_POSE_COMMAND,
            Self::Obstacles => TOPIC_OBSTACLES,
        }
    }
}

/// Telemetry, published by the daemon at [`STATUS_PERIOD_NS`] intervals.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::ServoStatus")]
#[repr(C)]
pub struct ServoStatus {
    pub seq: u64,
    pub stamp_ns: u64,
    /// [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// As in [`JointRates`], for the latest tick.
    pub status: u32,
    pub flags: u32,
    pub dof: u32,
    /// 0 clocked, 1 triggered, 2 polling, 3 predictive (version 3).
    pub mode: u32,
    /// Why the last rejected message was rejected (a [`RejectReason`], 0 = none yet) and on
    /// which channel (`CHANNEL_*`).
    pub last_reject_reason: u32,
    pub last_reject_channel: u32,
    pub reserved: u32,
    /// Configured loop rate (Hz).
    pub rate_hz: f64,
    pub ticks: u64,
    /// Periods the clocked loop woke too late to serve (each counted once).
    pub missed_periods: u64,
    pub rejected_joint_state: u64,
    pub rejected_twist: u64,
    pub rejected_jog: u64,
    /// Times `status` changed value.
    pub status_changes: u64,
    /// Times an input's `seq` went backwards (a publisher restarted).
    pub publisher_restarts: u64,
    pub last_joint_state_seq: u64,
    pub last_command_seq: u64,
    pub sigma_min: f64,
    pub damping: f64,
    pub scale: f64,
    /// Since start: wake latency, compute time, tick time, input age, and (version 3)
    /// prediction error and spin time (see `LATENCY_*`).
    pub latency: [LatencySummary; LATENCY_COUNT],
    // Contract version 2 (appended: version-1 readers that check the size fail loudly).
    /// Command samples from a publisher other than the one in control of that command
    /// kind (rejected, see docs/ipc-contract.md "Command sources").
    pub rejected_foreign_source: u64,
    /// Times control of a command kind passed to another publisher.
    pub source_takeovers: u64,
    /// Samples the daemon could not publish (loan or send failed), rates and status.
    pub send_failures: u64,
    /// Event notifications that failed (the `joint_rates` event).
    pub notify_failures: u64,
    /// Receive calls that failed on an input channel.
    pub receive_failures: u64,
    // Contract version 3 (appended, and `latency` grew from four entries to six).
    /// The joint-state period the daemon learned from the arrivals (s); 0 until learned,
    /// and in the modes that do not learn it (predictive mode and the phase lock do).
    pub joint_state_period: f64,
    /// The controller's clock against the loop's (ppm), `(joint_state_period * rate_hz - 1)
    /// * 1e6`: meaningful when the controller runs at the loop's rate; 0 until learned.
    pub clock_drift_ppm: f64,
    /// Joint states the spin caught as they arrived, that were there before the spin
    /// began, and that came after its window ended (predictive mode and the phase lock).
    pub arrivals_on_time: u64,
    pub arrivals_early: u64,
    pub arrivals_late: u64,
    /// 1 when the clocked loop's phase is locked to the arrivals (`servo.phase_lock`).
    pub phase_lock: u32,
    pub reserved2: u32,
    // Contract version 4 (appended).
    /// Pose commands rejected (see `last_reject_reason`).
    pub rejected_pose: u64,
    /// Ticks where the rates dropped to zero at once from a nonzero value, outside the
    /// acceleration and jerk limits: a stale joint state (docs/output-stage.md).
    pub hard_stops: u64,
    /// While a pose command is in force: the distance from the tool point to the target
    /// (m) and the rotation angle between the tool orientation and the target's (rad),
    /// as of the latest tick; -1 and -1 otherwise.
    pub pose_error_linear: f64,
    pub pose_error_angular: f64,
    // Contract version 5 (appended).
    /// Failed attempts to write the histogram files (`--histogram-dir`); the daemon goes
    /// on driving the robot and retries every second.
    pub histogram_write_failures: u64,
    /// Ticks that came less than [`COALESCE_PERIOD_FRACTION`] of a period after the
    /// previous output step (a controller sending faster than `rate_hz`): answered with
    /// the previous rates, so the output stage's limits hold in wall-clock time.
    pub coalesced_ticks: u64,
    /// Ticks whose Jacobian or solve was not finite (reason NON_FINITE_JACOBIAN): the rates
    /// were zero.
    pub solve_failures: u64,
    // Contract version 6 (appended).
    /// The smallest distance between the robot's bodies and anything checked (each other,
    /// the obstacles, the tool point and the workspace faces) at the latest tick (m;
    /// negative: overlapping). [`MIN_DISTANCE_NONE`] when no pair came within the broad
    /// phase's reach, -1 when collision checking is off.
    pub min_distance: f64,
    /// The pair at `min_distance`: [`PairKind`] code, then the robot body's index and the
    /// other's (a body index, an obstacle index, or the workspace face: `2 * axis + 1` for
    /// the upper face of that axis, `2 * axis` for the lower). `servoloop check` lists
    /// the indices.
    pub min_pair_kind: u32,
    pub min_pair_body: u32,
    pub min_pair_other: u32,
    pub reserved3: u32,
    /// Ticks where the velocity damper changed the rates (COLLISION_LIMITED).
    pub collision_limited_ticks: u64,
    /// Ticks where `servo.tool_speed_limit` scaled the rates down.
    pub tool_speed_limited_ticks: u64,
    // Contract version 7 (appended).
    /// Obstacle tables accepted and rejected (see `last_reject_reason`; a rejected table
    /// changes nothing).
    pub obstacle_tables: u64,
    pub rejected_obstacles: u64,
    /// The `seq` of the table in force (0: none yet).
    pub obstacle_table_seq: u64,
    /// Its enabled entries: the dynamic obstacles being checked.
    pub dynamic_obstacles: u32,
    pub reserved4: u32,
    // Contract version 8 (appended).
    /// Joint states answered: distinct `seq`s some tick's rates named (a sample answered
    /// again counts once).
    pub samples_answered: u64,
    /// Of those, the ones whose first answer left more than one controller sample interval
    /// (measured from the stamps) after the sample's stamp: after the next sample was due.
    pub samples_answered_late: u64,
    /// Joint states never answered: gaps between the answered `seq`s (the latest-value
    /// buffer kept only a newer sample, or the sample was rejected).
    pub samples_skipped: u64,
    /// Times predictive mode found the machine's wake-ups too slow for its prediction to
    /// pay and went over to waiting on the event alone (`wake_state` 1).
    pub wake_fallbacks: u64,
    /// How the loop waits now: 0 as configured; 1 predictive mode behaving as triggered
    /// ([`WAKE_STATE_AS_TRIGGERED`]; docs/commands.md, "Choosing a loop mode").
    pub wake_state: u32,
    pub reserved5: u32,
    // Contract version 9 (appended).
    /// Tick records the flight recorder lost because its ring was full (the loop never
    /// waits for the recorder; the files carry the same count).
    pub records_dropped: u64,
    /// Recording or black-box files that could not be written (disk full, permissions):
    /// each is logged at most once per 10 s and retried.
    pub record_write_failures: u64,
    /// What the recorder does: [`RECORDER_OFF`], [`RECORDER_BLACK_BOX`] or
    /// [`RECORDER_FILES`].
    pub recorder: u32,
    pub reserved6: u32,
    // Contract version 10 (appended).
    /// The command-to-motion lag (s) estimated from the rates the daemon published and
    /// the joint states that followed: the mean delay of a first-order-plus-dead-time fit,
    /// `lag_dead_time + lag_time_constant`, refitted once a second over the last 2048
    /// joint states off the loop thread (docs/interfaces.md, "The lag, measured"). -1 (all
    /// three) until the first fit, while the motion carries no information (standing
    /// still, a constant rate), and with the flight recorder off.
    pub lag: f64,
    pub lag_dead_time: f64,
    pub lag_time_constant: f64,
    /// The fit's R² against the joints' mean velocities, 0..=1 (0 with no estimate):
    /// above 0.9 the lag is the robot's; lower, the arm did something the commands did
    /// not say (a limit, a stop, an external motion).
    pub lag_confidence: f64,
}

/// `ServoStatus.recorder`: no flight recorder (`--black-box-seconds 0`, no `--record`).
pub const RECORDER_OFF: u32 = 0;
/// `ServoStatus.recorder`: the last seconds in memory, written on a fault (the default).
pub const RECORDER_BLACK_BOX: u32 = 1;
/// `ServoStatus.recorder`: every tick to rotated MCAP files (`--record DIR`).
pub const RECORDER_FILES: u32 = 2;

/// `ServoStatus.wake_state`: the loop waits as its mode says.
pub const WAKE_STATE_AS_CONFIGURED: u32 = 0;
/// `ServoStatus.wake_state`: predictive mode waiting on the event alone, as triggered mode.
pub const WAKE_STATE_AS_TRIGGERED: u32 = 1;

/// The output stage steps its time law at most once per this fraction of the nominal
/// period (a budget of steps earned at one per period, at most 1.25 banked): a controller
/// that sends joint states faster than `rate_hz` gets each one answered, with the previous
/// rates until a step is due (contract version 5; docs/output-stage.md).
pub const COALESCE_PERIOD_FRACTION: f64 = 0.75;

/// How often the status is published.
pub const STATUS_PERIOD_NS: u64 = 20_000_000;

/// The largest event id of the contract's event services: they carry only the default id
/// 0. Whoever creates an event service sets it; a listener's every wait then drains one
/// counter instead of iceoryx2's default 256 (256 atomic swaps per wait, about 30% of a
/// triggered tick's CPU time here). A service created by an older client with the default
/// 255 still opens (iceoryx2 checks "at least").
pub const EVENT_ID_MAX_VALUE: usize = 0;

/// Service names for robot `robot` (validated `[a-z0-9_-]{1,32}`).
pub fn service_name(robot: &str, topic: &str) -> String {
    format!("servoloop/{robot}/{topic}")
}

/// Every service of robot `robot`: (name, payload type name, has an event of the same
/// name), from [`table::SERVICES`].
pub fn service_topics(robot: &str) -> Vec<(String, &'static str, bool)> {
    table::SERVICES
        .iter()
        .map(|s| (service_name(robot, s.topic), s.type_name, s.has_event))
        .collect()
}

pub const TOPIC_JOINT_STATE: &str = "joint_state";
pub const TOPIC_TWIST_COMMAND: &str = "twist_command";
pub const TOPIC_JOG_COMMAND: &str = "jog_command";
pub const TOPIC_POSE_COMMAND: &str = "pose_command";
pub const TOPIC_JOINT_RATES: &str = "joint_rates";
pub const TOPIC_STATUS: &str = "status";
/// Contract version 7.
pub const TOPIC_OBSTACLES: &str = "obstacles";

/// A payload type of the contract whose bytes are its wire form off the host (the Zenoh
/// bridge): `#[repr(C)]`, little-endian, and without padding (every byte is a field's,
/// tested in `contract_layout::layout_dump_is_complete_and_gapless`) and without a field
/// that forbids a bit pattern (integers and floats only), so a value can be read from and
/// written as plain bytes.
///
/// # Safety
/// Only for the contract's own payload types, which keep the properties above.
pub unsafe trait WirePayload: Copy + 'static {
    /// The payload's iceoryx2 type name (also its Zenoh encoding schema).
    const TYPE_NAME: &'static str;
}

// SAFETY: each is one of the contract's gapless `#[repr(C)]` types of integers and floats.
unsafe impl WirePayload for JointState {
    const TYPE_NAME: &'static str = "servoloop::JointState";
}
unsafe impl WirePayload for TwistCommand {
    const TYPE_NAME: &'static str = "servoloop::TwistCommand";
}
unsafe impl WirePayload for JointJogCommand {
    const TYPE_NAME: &'static str = "servoloop::JointJogCommand";
}
unsafe impl WirePayload for PoseCommand {
    const TYPE_NAME: &'static str = "servoloop::PoseCommand";
}
unsafe impl WirePayload for JointRates {
    const TYPE_NAME: &'static str = "servoloop::JointRates";
}
unsafe impl WirePayload for ObstacleTable {
    const TYPE_NAME: &'static str = "servoloop::ObstacleTable";
}
unsafe impl WirePayload for ServoStatus {
    const TYPE_NAME: &'static str = "servoloop::ServoStatus";
}

/// A payload's bytes, as they are in shared memory (the wire form; little-endian hosts
/// only: the bridge refuses to build elsewhere).
pub fn payload_bytes<T: WirePayload>(value: &T) -> &[u8] {
    // SAFETY: `T` has no padding (every byte initialised) and lives as long as the slice.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A payload from its wire bytes; `None` unless there are exactly `size_of::<T>()` of them.
pub fn payload_from_bytes<T: WirePayload>(bytes: &[u8]) -> Option<T> {
    (bytes.len() == std::mem::size_of::<T>()).then(|| {
        // SAFETY: the length is right, every bit pattern is a valid `T`, and the read is
        // unaligned-safe.
        unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
    })
}
