//! The file schema: what serde reads from the TOML, before any check. Unknown keys are
//! errors (a typo must not silently fall back to a default). The field comments here are
//! the configuration reference; docs/configuration.md's table mirrors them.

use super::{ClosedForm, LoopMode, SolverKind};
use crate::solver::DampingVariant;
use serde::{Deserialize, Serialize};

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawConfig {
    pub robot: RawRobot,
    #[serde(default)]
    pub tool: RawTool,
    /// One table per joint, base to tip: 1 to `MAX_DOF` joints, a standard DH table.
    /// Absent when `robot.urdf` gives the kinematics.
    #[serde(default)]
    pub joints: Vec<RawJoint>,
    /// Per-joint limits keyed by joint name, over what the URDF gives (URDF models only):
    /// `[joint_limits.panda_joint1] acceleration_limit = 15.0`.
    #[serde(default)]
    pub joint_limits: std::collections::BTreeMap<String, RawJointLimits>,
    pub servo: RawServo,
    #[serde(default)]
    pub sim: Option<RawSim>,
    /// Absent: no real-time setup at all (the daemon runs as an ordinary process).
    #[serde(default)]
    pub realtime: Option<RawRealtime>,
    #[serde(default)]
    pub demo: Option<RawDemo>,
    /// The body model, the cell and the velocity damper (docs/collision.md). Absent: the
    /// URDF's `<collision>` bodies and self-collision with the default parameters.
    #[serde(default)]
    pub collision: Option<RawCollision>,
    /// The EGM adapter's joint map (`servoloop egm`, docs/interfaces.md). Absent: EGM
    /// axis i is joint i, same direction, same zero.
    #[serde(default)]
    pub egm: Option<RawEgm>,
    /// The RSI adapter's joint map, element names and correction bound (`servoloop rsi`,
    /// docs/interfaces.md). Absent: A1..A6 are joints 1..6, KUKA's example names.
    #[serde(default)]
    pub rsi: Option<RawRsi>,
}

#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCollision {
    /// `d_i` (m): pairs closer than this are constrained (default 0.10).
    pub influence_distance: Option<f64>,
    /// `d_s` (m): the distance the damper keeps (default 0.02).
    pub security_distance: Option<f64>,
    /// `xi` (m/s): the approach speed allowed at `d_i` (default 0.5).
    pub gain: Option<f64>,
    /// `a` (m/s^2): the braking a faster approach starts early enough for (default 2).
    pub deceleration: Option<f64>,
    /// Check the robot's bodies against each other (default true).
    pub self_collision: Option<bool>,
    /// Link pairs never checked against each other (SRDF `disable_collisions`).
    #[serde(default)]
    pub allowed: Vec<[String; 2]>,
    /// The tool point's keep-in box, base frame (m).
    pub workspace: Option<RawWorkspace>,
    /// Bodies per link; those of a link replace its URDF `<collision>` bodies.
    #[serde(default)]
    pub bodies: Vec<RawBody>,
    /// Obstacles and virtual walls, base frame.
    #[serde(default)]
    pub obstacles: Vec<RawObstacle>,
    /// Links with their own influence and security distances.
    #[serde(default)]
    pub links: Vec<RawLinkDistances>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLinkDistances {
    /// A link on the chain, as in `[[collision.bodies]]`.
    pub link: String,
    /// `d_i` and `d_s` (m) for the pairs of this link's bodies (default: the section's).
    pub influence_distance: Option<f64>,
    pub security_distance: Option<f64>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWorkspace {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBody {
    /// A link on the chain (URDF link name; `base`, `link1`.. for a DH table).
    pub link: String,
    /// Exactly one of `capsule` and `sphere`, in the link's frame (m).
    pub capsule: Option<RawCapsule>,
    pub sphere: Option<RawSphere>,
    /// Set by the mesh fit (`collision --fit` prints it): the meshes this body encloses
    /// and how tightly, for `check` to report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fitted: Option<String>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCapsule {
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub radius: f64,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSphere {
    pub center: [f64; 3],
    pub radius: f64,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawObstacle {
    pub name: String,
    /// Exactly one shape, base frame (m).
    pub sphere: Option<RawSphere>,
    pub capsule: Option<RawCapsule>,
    pub halfspace: Option<RawHalfSpace>,
    #[serde(rename = "box")]
    pub cuboid: Option<RawBox>,
    /// The damper's parameters for this obstacle (default: the section's).
    pub influence_distance: Option<f64>,
    pub security_distance: Option<f64>,
    pub gain: Option<f64>,
    pub deceleration: Option<f64>,
    /// Replaced by the first table on the obstacles service (a placeholder for what
    /// perception will publish); static otherwise.
    #[serde(default)]
    pub dynamic: bool,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawHalfSpace {
    /// A point on the boundary plane.
    pub point: [f64; 3],
    /// Points into the free side (any length > 0; normalised).
    pub normal: [f64; 3],
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBox {
    pub center: [f64; 3],
    /// Full extents along the box's own axes (m).
    pub size: [f64; 3],
    /// The box's orientation, URDF roll-pitch-yaw (rad).
    #[serde(default)]
    pub rpy: [f64; 3],
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDemo {
    /// `servoloop demo`'s scenario when `--scenario` is not given: a built-in name, or a
    /// path (containing `/` or ending in `.toml`) relative to this file.
    pub scenario: String,
}

#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRealtime {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` before any port exists.
    #[serde(default)]
    pub lock_memory: bool,
    /// 0 = off, 1..=99 = SCHED_FIFO priority of the loop thread.
    #[serde(default)]
    pub fifo_priority: i64,
    /// CPUs the loop thread is pinned to; empty = no pinning.
    #[serde(default)]
    pub cpus: Vec<i64>,
    /// Stack touched at start (KiB) so the loop never faults a stack page in.
    #[serde(default)]
    pub prefault_stack_kib: i64,
    /// Timer slack of the loop thread (ns); 0 = leave the kernel's default (50 us).
    #[serde(default)]
    pub timer_slack_ns: i64,
    /// The idle-state exit latency (us) requested while the daemon runs
    /// (`/dev/cpu_dma_latency`); -1 (the default without the key) = leave it.
    #[serde(default = "leave")]
    pub cpu_dma_latency_us: i64,
    /// Any real-time step that fails is fatal (exit 2) instead of a warning.
    #[serde(default)]
    pub strict: bool,
}

/// `[egm]`: `q = sign * rad(egm axis) + offset` per joint. Each list, when given, has one
/// entry per joint, in joint order.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawEgm {
    /// The EGM axis (1..=8) each joint reads; default 1, 2, 3, ...
    pub axes: Option<Vec<usize>>,
    /// +1 or -1 per joint: whether the robot counts the joint the model's way; default +1.
    pub signs: Option<Vec<f64>>,
    /// The model's position (rad) where the robot's axis reads 0; default 0.
    pub offsets: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRsi {
    /// The RSI axis (1..=6: A1..A6) each joint reads; default 1, 2, 3, ...
    pub axes: Option<Vec<usize>>,
    /// +1 or -1 per joint; default +1.
    pub signs: Option<Vec<f64>>,
    /// The model's position (rad) where the robot's axis reads 0; default 0.
    pub offsets: Option<Vec<f64>>,
    /// The reply's `<Sen Type="...">`: the ETHERNET object's SENTYPE; default "ImFree".
    pub sensor_type: Option<String>,
    /// The element of the robot's message with the actual axis positions; default "AIPos".
    pub position_element: Option<String>,
    /// The reply's element with the axis correction (the AXISCORR object's input, the
    /// RECEIVE tag's prefix); default "AK".
    pub correction_element: Option<String>,
    /// The largest correction of one axis in one cycle (deg); default the joint's
    /// velocity limit times the cycle.
    pub max_correction: Option<f64>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSim {
    /// Where `servoloop sim` starts (rad), one per joint, inside the ranges.
    pub initial_joints: Vec<f64>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRobot {
    /// Service-name component: `[a-z0-9_-]{1,32}`.
    pub name: String,
    /// `irb1400`: the DH table has the IRB 1400's structure (checked) and its closed-form
    /// Jacobian and singularity conditions apply. `none` (default): generic chain.
    #[serde(default)]
    pub closed_form: ClosedForm,
    /// The kinematics and limits from a URDF file instead of `[[joints]]` (a path relative
    /// to this TOML file).
    #[serde(default)]
    pub urdf: Option<String>,
    /// The chain's first link; default: the URDF's root link.
    #[serde(default)]
    pub base_link: Option<String>,
    /// The chain's last link (the flange the tool is mounted on); default: the unique leaf
    /// below the base.
    #[serde(default)]
    pub tip_link: Option<String>,
    /// Folders that hold the packages a `package://` mesh names (relative to this TOML
    /// file), searched before the URDF's own folder and its parents.
    #[serde(default)]
    pub mesh_path: Vec<String>,
}

/// Limits of one URDF joint that replace or complete the URDF's `<limit>`; every key is
/// optional. Units: rad (m for prismatic joints), /s, /s^2.
#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawJointLimits {
    pub position_min: Option<f64>,
    pub position_max: Option<f64>,
    pub velocity_limit: Option<f64>,
    /// Not in URDF 1.0: without it the default rule applies (full speed in
    /// `ACCELERATION_RAMP_S`), or URDF 1.2's `<limit acceleration>` when present.
    pub acceleration_limit: Option<f64>,
    /// rad/s^3 (m/s^3), > 0: on every joint or on none (see `joints[].jerk_limit`).
    pub jerk_limit: Option<f64>,
}

#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTool {
    /// Tool point in the flange frame (m).
    #[serde(default)]
    pub translation: [f64; 3],
    /// Tool frame orientation in the flange frame: roll, pitch, yaw about fixed x, y, z (rad).
    #[serde(default)]
    pub rotation_rpy: [f64; 3],
}

/// Standard DH: `A_i = Rz(q_i + theta_offset) Tz(d) Tx(a) Rx(alpha)` (m, rad).
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawJoint {
    /// Unique, non-empty.
    pub name: String,
    pub a: f64,
    pub alpha: f64,
    pub d: f64,
    pub theta_offset: f64,
    /// Joint range (rad): finite, min < max.
    pub position_min: f64,
    pub position_max: f64,
    /// rad/s, > 0.
    pub velocity_limit: f64,
    /// rad/s^2, > 0.
    pub acceleration_limit: f64,
    /// rad/s^3, > 0. Optional, but on every joint or on none: the output stage shapes the
    /// whole rate vector on one time law (docs/output-stage.md).
    #[serde(default)]
    pub jerk_limit: Option<f64>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawServo {
    /// Loop rate (Hz), `MIN_RATE_HZ..=MAX_RATE_HZ`.
    pub rate_hz: f64,
    /// How the loop is driven (see [`LoopMode`]).
    #[serde(default)]
    pub mode: LoopMode,
    /// Which implementation of the damped solve (see [`SolverKind`]).
    #[serde(default)]
    pub solver: SolverKind,
    /// A command older than this (s) decelerates to zero.
    pub command_timeout: f64,
    /// A joint state older than this (s) gives zero rates.
    pub state_timeout: f64,
    /// The tool point's speed cap (m/s; absent: none): the whole rate vector is scaled
    /// down when the tool point would move faster (ISO 10218-1's 0.25 m/s reduced speed).
    pub tool_speed_limit: Option<f64>,
    /// No motion toward a bound closer than this (rad); less than half of every range.
    pub position_margin: f64,
    pub damping: RawDamping,
    pub input: RawInput,
    /// Secondary motion in the null space of the task (redundant arms, or a masked task).
    #[serde(default)]
    pub nullspace: Option<RawNullspace>,
    /// Which of `[vx vy vz wx wy wz]` the servo must track; the others are left free.
    /// Default: all six.
    #[serde(default)]
    pub task_mask: Option<[bool; 6]>,
    /// Clocked mode only: lock the ticks' phase to the predicted joint-state arrivals, so
    /// each tick runs just after a fresh sample (the rate stays `rate_hz`). Default false.
    #[serde(default)]
    pub phase_lock: bool,
    /// Predictive mode: at most this much busy-polling per tick (s),
    /// > 0 and at most one period. Default: a tenth of the period.
    #[serde(default)]
    pub max_spin: Option<f64>,
    /// Pose tracking (`pose_command`); absent: the defaults of each key.
    #[serde(default)]
    pub pose: RawPose,
}

/// How a pose target becomes a twist: `v = gain_linear * (p* - p)` capped at
/// `max_linear_speed`, `w = gain_angular * axis-angle(R* R^T)` capped at
/// `max_angular_speed` (base frame). Every key optional.
#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPose {
    /// 1/s, > 0. Default 5 (the error falls by e in 0.2 s). Higher tracks a moving target
    /// closer but overshoots a step on a sluggish drive: with a 20 ms actuator lag, 5 does
    /// not overshoot and 10 overshoots a 5 cm step by 4 mm
    /// (`pose::a_higher_gain_overshoots_and_no_feedforward_lags`).
    pub gain_linear: Option<f64>,
    /// 1/s, > 0. Default 5.
    pub gain_angular: Option<f64>,
    /// m/s, > 0. Default 0.5.
    pub max_linear_speed: Option<f64>,
    /// rad/s, > 0. Default 1.5.
    pub max_angular_speed: Option<f64>,
    /// ARRIVED within this distance (m), > 0. Default 0.001.
    pub tolerance_linear: Option<f64>,
    /// ARRIVED within this rotation angle (rad), > 0. Default 0.01.
    pub tolerance_angular: Option<f64>,
    /// Targets further from the base origin than the chain's reach (the sum of its link
    /// lengths) plus this (m, >= 0) are rejected. Default 0.1.
    pub reach_margin: Option<f64>,
    /// Add the target's own velocity, estimated from consecutive targets (low-passed), to
    /// the twist, and extrapolate the target by it to the tick's time: a moving target is
    /// tracked without the lag `speed / gain`. A fixed target has none. Default true.
    pub feedforward: Option<bool>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawNullspace {
    /// 1/s: the secondary joint rate is `gain * (target - q)`, projected into the null
    /// space. 0 switches it off.
    pub gain: f64,
    /// Target configuration (rad), one per joint; absent: the middle of each bounded range
    /// (unbounded joints are left alone).
    #[serde(default)]
    pub posture: Option<Vec<f64>>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDamping {
    /// `uniform` (one lambda, the text's eq. 2.75) or `selective` (each small singular
    /// value its own lambda).
    pub variant: DampingVariant,
    /// Damping switches on below this sigma_min (> 0).
    pub eps: f64,
    /// Lambda at the singularity (> 0).
    pub lambda_max: f64,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawInput {
    /// Twists faster than this (m/s) are rejected.
    pub max_linear_speed: f64,
    /// Twists turning faster than this (rad/s) are rejected.
    pub max_angular_speed: f64,
    /// Measured joints further than this outside their range are rejected (rad).
    pub position_tolerance: f64,
    /// Jog rates above this multiple of the velocity limit are rejected (>= 1).
    pub max_jog_factor: f64,
    /// Stamps further ahead than this (s) are rejected as coming from another clock.
    pub max_future_stamp: f64,
}

/// `realtime.cpu_dma_latency_us` without the key: leave the machine's idle states alone.
fn leave() -> i64 {
    -1
}
