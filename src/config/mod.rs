//! Configuration: TOML text -> raw serde structs -> a validated, typed [`Config`] that the
//! rest of the program trusts.
//!
//! Error policy: every problem is one [`ConfigError`] naming the file, the key path (as in
//! `joints[2].velocity_limit`) and the reason. Unknown keys are errors (a typo must not
//! silently fall back to a default). `main` turns a `ConfigError` into exit code 2.
//!
//! Units are SI throughout: m, rad, s, rad/s, rad/s^2.

use crate::kinematics::irb1400::Irb1400Params;
use crate::kinematics::limits::JointLimits;
use crate::kinematics::{Chain, DhJoint, JointVec, MAX_DOF};
use crate::solver::{Damping, DampingVariant};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use std::path::Path;

/// The default robot, embedded so every command works without a config path.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../../config/irb1400.toml");
/// How the embedded default is named in messages.
pub const DEFAULT_CONFIG_NAME: &str = "<embedded config/irb1400.toml>";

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

// ---------------------------------------------------------------------------------------
// Raw file schema. Field comments here are the configuration reference (README mirrors it).

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    robot: RawRobot,
    #[serde(default)]
    tool: RawTool,
    joints: Vec<RawJoint>,
    servo: RawServo,
    #[serde(default)]
    sim: Option<RawSim>,
    #[serde(default)]
    realtime: Option<RawRealtime>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRealtime {
    #[serde(default)]
    lock_memory: bool,
    /// 0 = off, 1..=99 = SCHED_FIFO priority.
    #[serde(default)]
    fifo_priority: i64,
    #[serde(default)]
    cpus: Vec<i64>,
    #[serde(default)]
    prefault_stack_kib: i64,
    /// 0 = leave the kernel's default (50 us).
    #[serde(default)]
    timer_slack_ns: i64,
    #[serde(default)]
    strict: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSim {
    /// Where `servoloop sim` starts (rad), one per joint.
    initial_joints: Vec<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: String,
    /// "irb1400": the DH table has the IRB 1400's structure (checked) and its closed-form
    /// Jacobian and singularity conditions apply. "none": generic chain.
    #[serde(default = "default_closed_form")]
    closed_form: String,
}

fn default_closed_form() -> String {
    "none".into()
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTool {
    /// Tool point in the flange frame (m).
    #[serde(default)]
    translation: [f64; 3],
    /// Tool frame orientation in the flange frame: roll, pitch, yaw about fixed x, y, z (rad).
    #[serde(default)]
    rotation_rpy: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    name: String,
    a: f64,
    alpha: f64,
    d: f64,
    theta_offset: f64,
    position_min: f64,
    position_max: f64,
    velocity_limit: f64,
    acceleration_limit: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServo {
    rate_hz: f64,
    #[serde(default = "default_mode")]
    mode: String,
    #[serde(default = "default_solver")]
    solver: String,
    command_timeout: f64,
    state_timeout: f64,
    position_margin: f64,
    damping: RawDamping,
    input: RawInput,
}

fn default_mode() -> String {
    "clocked".into()
}

fn default_solver() -> String {
    "fast".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDamping {
    variant: String,
    eps: f64,
    lambda_max: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    max_linear_speed: f64,
    max_angular_speed: f64,
    position_tolerance: f64,
    max_jog_factor: f64,
    max_future_stamp: f64,
}

// ---------------------------------------------------------------------------------------
// Validated configuration.

/// How the daemon's loop is driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopMode {
    /// Fixed rate on absolute deadlines.
    Clocked,
    /// Wakes on each joint-state event and answers that sample.
    Triggered,
    /// Busy-polls the joint-state buffer and answers each sample at once (burns a core).
    Polling,
}

impl LoopMode {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "clocked" => Some(Self::Clocked),
            "triggered" => Some(Self::Triggered),
            "polling" => Some(Self::Polling),
            _ => None,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Clocked => "clocked",
            Self::Triggered => "triggered",
            Self::Polling => "polling",
        }
    }
}

/// Which implementation of the damped solve the servo step uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolverKind {
    /// Closed-form Jacobian where the robot has one, LDL^T of J^T J, sigma_min by
    /// warm-started inverse iteration with a trust check, SVD fallback (`fast`).
    Fast,
    /// DH Jacobian and a full SVD every tick (`solver::solve_svd`).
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
}

/// The whole validated configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Where it came from, for messages.
    pub source: String,
    pub robot: RobotModel,
    pub servo: ServoSettings,
    /// Where the simulator starts (rad): `sim.initial_joints`, or the middle of each range.
    pub sim_initial: JointVec,
    /// Real-time setup of the daemon (`[realtime]`; none of it without the section).
    pub realtime: crate::sys::rt::RtOptions,
}

/// Overrides from the command line, applied before validation so they are checked too.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub robot_name: Option<String>,
    pub rate_hz: Option<f64>,
    pub mode: Option<String>,
}

impl Config {
    /// Loads a file, or the embedded default when `path` is `None`.
    pub fn load(path: Option<&Path>, overrides: &Overrides) -> Result<Self, ConfigError> {
        match path {
            None => Self::from_toml(DEFAULT_CONFIG_TOML, DEFAULT_CONFIG_NAME, overrides),
            Some(p) => {
                let name = p.display().to_string();
                let text = std::fs::read_to_string(p).map_err(|e| ConfigError {
                    file: name.clone(),
                    key: "(file)".into(),
                    reason: format!("cannot read: {e}"),
                })?;
                Self::from_toml(&text, &name, overrides)
            }
        }
    }

    /// The embedded default, which is known to be valid (a test checks it).
    pub fn default_irb1400() -> Self {
        Self::from_toml(DEFAULT_CONFIG_TOML, DEFAULT_CONFIG_NAME, &Overrides::default())
            .expect("embedded default config is valid")
    }

    pub fn from_toml(text: &str, file: &str, overrides: &Overrides) -> Result<Self, ConfigError> {
        let err = |key: &str, reason: String| ConfigError {
            file: file.to_string(),
            key: key.to_string(),
            reason,
        };
        let de = toml::Deserializer::parse(text).map_err(|e| err("(syntax)", describe(text, &e)))?;
        let mut raw: RawConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let key = if path == "." || path.is_empty() {
                "(top level)".to_string()
            } else {
                path
            };
            err(&key, describe(text, e.inner()))
        })?;
        if let Some(name) = &overrides.robot_name {
            raw.robot.name = name.clone();
        }
        if let Some(rate) = overrides.rate_hz {
            raw.servo.rate_hz = rate;
        }
        if let Some(mode) = &overrides.mode {
            raw.servo.mode = mode.clone();
        }
        let mut config = validate(raw).map_err(|(key, reason)| err(&key, reason))?;
        config.source = file.to_string();
        Ok(config)
    }
}

/// One-line form of a toml/serde error: its message and the line it points at.
fn describe(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("{message} (line {line})")
        }
        None => message,
    }
}

type Invalid = (String, String);

fn finite(key: &str, v: f64) -> Result<f64, Invalid> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err((key.into(), format!("must be a finite number, got {v}")))
    }
}

fn positive(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err((key.into(), format!("must be > 0, got {v}")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err((key.into(), format!("must be >= 0, got {v}")))
    }
}

/// Names that become part of iceoryx2 service names: `[a-z0-9_-]{1,32}`.
pub fn validate_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 32 {
        return Err(format!("must be 1 to 32 characters, got {}", name.len()));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !matches!(c, 'a'..='z' | '0'..='9' | '_' | '-'))
    {
        return Err(format!(
            "may only contain a-z, 0-9, '_' and '-', found {c:?} in {name:?}"
        ));
    }
    Ok(())
}

fn validate(raw: RawConfig) -> Result<Config, Invalid> {
    validate_name(&raw.robot.name).map_err(|r| ("robot.name".to_string(), r))?;

    let n = raw.joints.len();
    if n == 0 || n > MAX_DOF {
        return Err((
            "joints".into(),
            format!("a chain needs 1 to {MAX_DOF} joints, got {n}"),
        ));
    }
    let mut dh = Vec::with_capacity(n);
    let mut lower = JointVec::zeros();
    let mut upper = JointVec::zeros();
    let mut velocity = JointVec::zeros();
    let mut acceleration = JointVec::zeros();
    let mut joint_names = Vec::with_capacity(n);
    for (i, j) in raw.joints.iter().enumerate() {
        let k = |field: &str| format!("joints[{i}].{field}");
        if j.name.is_empty() {
            return Err((k("name"), "must not be empty".into()));
        }
        if joint_names.contains(&j.name) {
            return Err((k("name"), format!("duplicate joint name {:?}", j.name)));
        }
        joint_names.push(j.name.clone());
        dh.push(DhJoint {
            a: finite(&k("a"), j.a)?,
            alpha: finite(&k("alpha"), j.alpha)?,
            d: finite(&k("d"), j.d)?,
            theta_offset: finite(&k("theta_offset"), j.theta_offset)?,
        });
        lower[i] = finite(&k("position_min"), j.position_min)?;
        upper[i] = finite(&k("position_max"), j.position_max)?;
        if lower[i] >= upper[i] {
            return Err((
                k("position_min"),
                format!("must be < position_max ({}), got {}", upper[i], lower[i]),
            ));
        }
        velocity[i] = positive(&k("velocity_limit"), j.velocity_limit)?;
        acceleration[i] = positive(&k("acceleration_limit"), j.acceleration_limit)?;
    }

    let t = &raw.tool;
    for (axis, v) in ["x", "y", "z"].iter().zip(t.translation) {
        finite(&format!("tool.translation.{axis}"), v)?;
    }
    for (axis, v) in ["roll", "pitch", "yaw"].iter().zip(t.rotation_rpy) {
        finite(&format!("tool.rotation_rpy.{axis}"), v)?;
    }
    let tool = Isometry3::from_parts(
        Translation3::from(Vector3::from(t.translation)),
        UnitQuaternion::from_euler_angles(t.rotation_rpy[0], t.rotation_rpy[1], t.rotation_rpy[2]),
    );
    let chain = Chain::new(&dh, tool).map_err(|e| ("joints".to_string(), e.to_string()))?;

    let closed_form = match raw.robot.closed_form.as_str() {
        "none" => None,
        "irb1400" => Some(Irb1400Params::from_dh(&dh, 1e-9).ok_or_else(|| {
            (
                "robot.closed_form".to_string(),
                "\"irb1400\" needs six joints with the IRB 1400's DH structure (alpha \
                 +90/0/+90/-90/+90/0 deg, theta_offset 0/+90/0/0/0/0 deg, d2 = d3 = d5 = 0, \
                 a4 = a5 = a6 = 0)"
                    .to_string(),
            )
        })?),
        other => {
            return Err((
                "robot.closed_form".into(),
                format!("must be \"irb1400\" or \"none\", got {other:?}"),
            ));
        }
    };

    let s = &raw.servo;
    let rate_hz = finite("servo.rate_hz", s.rate_hz)?;
    if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz) {
        return Err((
            "servo.rate_hz".into(),
            format!("must be within {MIN_RATE_HZ}..={MAX_RATE_HZ} Hz, got {rate_hz}"),
        ));
    }
    let mode = LoopMode::parse(&s.mode).ok_or_else(|| {
        (
            "servo.mode".to_string(),
            format!(
                "must be \"clocked\", \"triggered\" or \"polling\", got {:?}",
                s.mode
            ),
        )
    })?;
    let solver = match s.solver.as_str() {
        "fast" => SolverKind::Fast,
        "reference" => SolverKind::Reference,
        other => {
            return Err((
                "servo.solver".into(),
                format!("must be \"fast\" or \"reference\", got {other:?}"),
            ));
        }
    };
    let command_timeout = positive("servo.command_timeout", s.command_timeout)?;
    let state_timeout = positive("servo.state_timeout", s.state_timeout)?;
    let position_margin = non_negative("servo.position_margin", s.position_margin)?;
    for i in 0..n {
        if 2.0 * position_margin >= upper[i] - lower[i] {
            return Err((
                "servo.position_margin".into(),
                format!(
                    "must be less than half of joints[{i}]'s range ({} rad), got {position_margin}",
                    upper[i] - lower[i]
                ),
            ));
        }
    }
    let variant = match s.damping.variant.as_str() {
        "uniform" => DampingVariant::Uniform,
        "selective" => DampingVariant::Selective,
        other => {
            return Err((
                "servo.damping.variant".into(),
                format!("must be \"uniform\" or \"selective\", got {other:?}"),
            ));
        }
    };
    let damping = Damping {
        eps: positive("servo.damping.eps", s.damping.eps)?,
        lambda_max: positive("servo.damping.lambda_max", s.damping.lambda_max)?,
        variant,
    };
    let i = &s.input;
    let input = InputLimits {
        max_linear_speed: positive("servo.input.max_linear_speed", i.max_linear_speed)?,
        max_angular_speed: positive("servo.input.max_angular_speed", i.max_angular_speed)?,
        position_tolerance: non_negative("servo.input.position_tolerance", i.position_tolerance)?,
        max_jog_factor: positive("servo.input.max_jog_factor", i.max_jog_factor)?,
        max_future_stamp: non_negative("servo.input.max_future_stamp", i.max_future_stamp)?,
    };
    if input.max_jog_factor < 1.0 {
        return Err((
            "servo.input.max_jog_factor".into(),
            format!(
                "must be >= 1 (a jog at the velocity limit is valid), got {}",
                input.max_jog_factor
            ),
        ));
    }

    let sim_initial = match &raw.sim {
        None => (lower + upper) * 0.5,
        Some(sim) => {
            if sim.initial_joints.len() != n {
                return Err((
                    "sim.initial_joints".into(),
                    format!(
                        "needs one value per joint ({n}), got {}",
                        sim.initial_joints.len()
                    ),
                ));
            }
            let mut q = JointVec::zeros();
            for (i, v) in sim.initial_joints.iter().enumerate() {
                let key = format!("sim.initial_joints[{i}]");
                q[i] = finite(&key, *v)?;
                if q[i] < lower[i] || q[i] > upper[i] {
                    return Err((
                        key,
                        format!(
                            "must lie in joint {i}'s range [{}, {}], got {}",
                            lower[i], upper[i], q[i]
                        ),
                    ));
                }
            }
            q
        }
    };

    let realtime = match &raw.realtime {
        None => crate::sys::rt::RtOptions::default(),
        Some(r) => {
            if !(0..=99).contains(&r.fifo_priority) {
                return Err((
                    "realtime.fifo_priority".into(),
                    format!(
                        "must be 0 (off) or a SCHED_FIFO priority 1..=99, got {}",
                        r.fifo_priority
                    ),
                ));
            }
            let mut cpus = Vec::new();
            for (i, c) in r.cpus.iter().enumerate() {
                if !(0..1024).contains(c) {
                    return Err((
                        format!("realtime.cpus[{i}]"),
                        format!("must be a CPU number 0..1024, got {c}"),
                    ));
                }
                cpus.push(*c as usize);
            }
            if !(0..=65536).contains(&r.prefault_stack_kib) {
                return Err((
                    "realtime.prefault_stack_kib".into(),
                    format!("must be within 0..=65536, got {}", r.prefault_stack_kib),
                ));
            }
            if !(0..=1_000_000_000).contains(&r.timer_slack_ns) {
                return Err((
                    "realtime.timer_slack_ns".into(),
                    format!(
                        "must be within 0..=1000000000 (0 leaves the default), got {}",
                        r.timer_slack_ns
                    ),
                ));
            }
            crate::sys::rt::RtOptions {
                lock_memory: r.lock_memory,
                fifo_priority: (r.fifo_priority > 0).then_some(r.fifo_priority as i32),
                cpus,
                prefault_stack_kib: r.prefault_stack_kib as usize,
                timer_slack_ns: (r.timer_slack_ns > 0).then_some(r.timer_slack_ns as u64),
                strict: r.strict,
            }
        }
    };

    Ok(Config {
        source: String::new(),
        sim_initial,
        realtime,
        robot: RobotModel {
            name: raw.robot.name,
            joint_names,
            chain,
            closed_form,
            limits: JointLimits {
                dof: n,
                lower,
                upper,
                velocity,
                acceleration,
                position_margin,
            },
        },
        servo: ServoSettings {
            rate_hz,
            mode,
            solver,
            command_timeout,
            state_timeout,
            damping,
            input,
        },
    })
}
