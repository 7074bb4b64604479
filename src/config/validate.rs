//! Raw file schema -> [`Config`]: every check the rest of the program relies on, each
//! failure a `(key path, reason)` pair that `Config::from_toml` turns into a [`ConfigError`].

use super::raw::{RawConfig, RawJoint, RawJointLimits, RawRealtime, RawRobot, RawServo, RawSim, RawTool};
use super::urdf::UrdfChain;
use super::{ACCELERATION_RAMP_S, ClosedForm, Config, InputLimits, RobotModel, RtOptions, ServoSettings};
use super::{JointLimitSources, LimitSource, ModelSource, Nullspace, PoseSettings, UrdfInfo};
use super::{LoopMode, MAX_RATE_HZ, MIN_RATE_HZ};
use crate::kinematics::irb1400::Irb1400Params;
use crate::kinematics::limits::JointLimits;
use crate::kinematics::{Chain, DhJoint, JointVec, MAX_DOF};
use crate::solver::Damping;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;

pub(super) type Invalid = (String, String);

/// A failed check: the key and reason, and the file when it is not the TOML itself (a
/// URDF joint without a velocity limit is the URDF's problem).
#[derive(Debug)]
pub(super) struct ValidateError {
    pub file: Option<String>,
    pub key: String,
    pub reason: String,
}

impl From<Invalid> for ValidateError {
    fn from((key, reason): Invalid) -> Self {
        Self {
            file: None,
            key,
            reason,
        }
    }
}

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

/// The physically meaningful ranges. A value past one is a unit error (mm for m, deg for
/// rad) or a way to switch a safety rule off (a dead-man timeout of 1e308 s), never a
/// robot: each is refused at load, naming the key. docs/configuration.md lists them.
pub mod bounds {
    /// Link offsets, joint origins, the tool offset (m): the largest serial arms and
    /// gantries measure tens of metres.
    pub const LENGTH_M: f64 = 100.0;
    /// Joint position limits (rad or m): a multi-turn joint of 150 turns, a 1 km axis.
    pub const POSITION: f64 = 1000.0;
    /// Joint velocity limits (rad/s or m/s): the fastest arms' joints turn at 10-30 rad/s.
    pub const VELOCITY: f64 = 100.0;
    /// Joint acceleration limits (rad/s^2 or m/s^2).
    pub const ACCELERATION: f64 = 1.0e4;
    /// Joint jerk limits (rad/s^3 or m/s^3): the Panda's, the stiffest shipped, are 7,500.
    pub const JERK: f64 = 1.0e7;
    /// `servo.command_timeout` and `servo.state_timeout` (s): the dead-man stops. A second
    /// is already a long way at full speed; past it the rule is switched off in effect.
    pub const TIMEOUT_S: f64 = 1.0;
    /// Gains of the null-space and pose tasks (1/s): the error's time constant is 1/gain,
    /// and 10 ms is faster than any arm follows.
    pub const GAIN_PER_S: f64 = 100.0;
    /// Tool speeds (m/s) of the input checks and the pose tracker.
    pub const LINEAR_SPEED: f64 = 10.0;
    /// Tool angular speeds (rad/s).
    pub const ANGULAR_SPEED: f64 = 100.0;
    /// `servo.damping.eps` and `lambda_max` (the Jacobian's singular values are metres
    /// and dimensionless, of order 1).
    pub const DAMPING: f64 = 10.0;
    /// `servo.input.max_future_stamp` (s).
    pub const FUTURE_STAMP_S: f64 = 1.0;
    /// `servo.input.max_jog_factor`.
    pub const JOG_FACTOR: f64 = 100.0;
    /// `realtime.prefault_stack_kib`: the loop needs tens of KiB; a quarter of the default
    /// 8 MiB main-thread stack leaves the rest of the program room (the run also checks
    /// RLIMIT_STACK).
    pub const PREFAULT_STACK_KIB: i64 = 2048;
}

/// `v` within `(0, max]` (`positive`) or `[0, max]`, else why not.
fn at_most(key: &str, v: f64, max: f64, what: &str) -> Result<f64, Invalid> {
    if v <= max {
        Ok(v)
    } else {
        Err((key.into(), format!("must be at most {max} ({what}), got {v}")))
    }
}

fn positive_at_most(key: &str, v: f64, max: f64, what: &str) -> Result<f64, Invalid> {
    at_most(key, positive(key, v)?, max, what)
}

fn non_negative_at_most(key: &str, v: f64, max: f64, what: &str) -> Result<f64, Invalid> {
    at_most(key, non_negative(key, v)?, max, what)
}

/// A length (m) within `[-LENGTH_M, LENGTH_M]`.
fn length(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    at_most(
        key,
        v.abs(),
        bounds::LENGTH_M,
        "in metres; a longer link is a unit error",
    )
    .map(|_| v)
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

/// The whole check, one section at a time.
pub(super) fn validate(raw: RawConfig, urdf: Option<&(String, UrdfChain)>) -> Result<Config, ValidateError> {
    let mut robot = match urdf {
        None => robot(&raw.robot, &raw.joints, &raw.tool)?,
        Some((file, chain)) => urdf_robot(&raw.robot, file, chain, &raw.joint_limits, &raw.tool)?,
    };
    let servo = servo(&raw.servo, &mut robot)?;
    let sim_initial = sim_initial(raw.sim.as_ref(), &robot.limits)?;
    let realtime = realtime(raw.realtime.as_ref())?;
    Ok(Config {
        source: String::new(),
        robot,
        servo,
        sim_initial,
        realtime,
        demo_scenario: None,
    })
}

/// The chain, its tool and its limits (the position margin is set by [`servo`]).
fn robot(r: &RawRobot, joints: &[RawJoint], t: &RawTool) -> Result<RobotModel, Invalid> {
    validate_name(&r.name).map_err(|reason| ("robot.name".to_string(), reason))?;
    let n = joints.len();
    if n == 0 || n > MAX_DOF {
        return Err((
            "joints".into(),
            format!("a chain needs 1 to {MAX_DOF} joints, got {n}"),
        ));
    }
    let mut dh = Vec::with_capacity(n);
    let mut limits = JointLimits::unset(n);
    let mut joint_names = Vec::with_capacity(n);
    for (i, j) in joints.iter().enumerate() {
        if joint_names.contains(&j.name) {
            return Err((
                format!("joints[{i}].name"),
                format!("duplicate joint name {:?}", j.name),
            ));
        }
        joint_names.push(j.name.clone());
        dh.push(joint(i, j, &mut limits)?);
    }
    let tool = tool(t)?;
    let chain = Chain::from_dh(&dh, tool).map_err(|e| ("joints".to_string(), e.to_string()))?;
    let closed_form = match r.closed_form {
        ClosedForm::None => None,
        ClosedForm::Irb1400 => Some(Irb1400Params::from_dh(&dh, 1e-9).ok_or_else(|| {
            (
                "robot.closed_form".to_string(),
                "\"irb1400\" needs six joints with the IRB 1400's DH structure (alpha \
                 +90/0/+90/-90/+90/0 deg, theta_offset 0/+90/0/0/0/0 deg, d2 = d3 = d5 = 0, \
                 a4 = a5 = a6 = 0)"
                    .to_string(),
            )
        })?),
    };
    all_or_no_jerk(&limits, |i| format!("joints[{i}].jerk_limit"))?;
    let jerk_source = if limits.jerk_limited() {
        LimitSource::Toml
    } else {
        LimitSource::Absent
    };
    let sources = JointLimitSources {
        position: LimitSource::Toml,
        velocity: LimitSource::Toml,
        acceleration: LimitSource::Toml,
        jerk: jerk_source,
    };
    Ok(RobotModel {
        name: r.name.clone(),
        joint_names,
        chain,
        closed_form,
        limits,
        model: ModelSource::Dh(dh),
        limit_sources: vec![sources; n],
    })
}

/// A URDF chain, its limits completed by `[joint_limits]` and the default rule.
fn urdf_robot(
    r: &RawRobot,
    file: &str,
    u: &UrdfChain,
    overrides: &BTreeMap<String, RawJointLimits>,
    t: &RawTool,
) -> Result<RobotModel, ValidateError> {
    validate_name(&r.name).map_err(|reason| ("robot.name".to_string(), reason))?;
    if r.closed_form != ClosedForm::None {
        return Err((
            "robot.closed_form".to_string(),
            "closed forms apply to DH tables ([[joints]]), not to URDF models".to_string(),
        )
            .into());
    }
    for name in overrides.keys() {
        if !u.joints.iter().any(|j| &j.name == name) {
            let movable: Vec<&str> = u.joints.iter().map(|j| j.name.as_str()).collect();
            return Err((
                format!("joint_limits.{name}"),
                format!(
                    "no movable joint of that name on the chain {:?} -> {:?} (its joints: {movable:?})",
                    u.base_link, u.tip_link
                ),
            )
                .into());
        }
    }
    let n = u.joints.len();
    let mut limits = JointLimits::unset(n);
    let mut sources = Vec::with_capacity(n);
    for (i, j) in u.joints.iter().enumerate() {
        let empty = RawJointLimits::default();
        let o = overrides.get(&j.name).unwrap_or(&empty);
        let k = |field: &str| format!("joint_limits.{}.{field}", j.name);
        let mut src = JointLimitSources {
            position: if j.continuous {
                LimitSource::Unbounded
            } else {
                LimitSource::Urdf
            },
            velocity: LimitSource::Urdf,
            acceleration: LimitSource::Urdf,
            jerk: LimitSource::Absent,
        };
        let (mut lower, mut upper) = (j.lower, j.upper);
        if let Some(v) = o.position_min {
            lower = position_bound(&k("position_min"), v)?;
            src.position = LimitSource::Override;
        }
        if let Some(v) = o.position_max {
            upper = position_bound(&k("position_max"), v)?;
            src.position = LimitSource::Override;
        }
        if lower >= upper {
            let key = if src.position == LimitSource::Override {
                k("position_min")
            } else {
                format!("joint {:?}", j.name)
            };
            let err = ValidateError {
                file: (src.position != LimitSource::Override).then(|| file.to_string()),
                key,
                reason: format!(
                    "the position range [{lower}, {upper}] is empty: the servo needs lower < upper"
                ),
            };
            return Err(err);
        }
        let velocity = match (o.velocity_limit, j.velocity) {
            (Some(v), _) => {
                src.velocity = LimitSource::Override;
                velocity_limit(&k("velocity_limit"), v)?
            }
            (None, Some(v)) => urdf_limit(
                file,
                &j.name,
                "velocity",
                v,
                bounds::VELOCITY,
                &k("velocity_limit"),
            )?,
            (None, None) => {
                return Err(ValidateError {
                    file: Some(file.to_string()),
                    key: format!("joint {:?}", j.name),
                    reason: format!(
                        "<limit velocity> must be positive (absent or 0 here); or set joint_limits.{}.velocity_limit in the TOML",
                        j.name
                    ),
                });
            }
        };
        let acceleration = match (o.acceleration_limit, j.acceleration) {
            (Some(a), _) => {
                src.acceleration = LimitSource::Override;
                acceleration_limit(&k("acceleration_limit"), a)?
            }
            (None, Some(a)) => urdf_limit(
                file,
                &j.name,
                "acceleration",
                a,
                bounds::ACCELERATION,
                &k("acceleration_limit"),
            )?,
            (None, None) => {
                src.acceleration = LimitSource::DefaultRule;
                velocity / ACCELERATION_RAMP_S
            }
        };
        limits.lower[i] = lower;
        limits.upper[i] = upper;
        limits.velocity[i] = velocity;
        limits.acceleration[i] = acceleration;
        if let Some(jerk) = o.jerk_limit {
            limits.jerk[i] = jerk_limit(&k("jerk_limit"), jerk)?;
            src.jerk = LimitSource::Override;
        }
        sources.push(src);
    }
    let names: Vec<&str> = u.joints.iter().map(|j| j.name.as_str()).collect();
    all_or_no_jerk(&limits, |i| format!("joint_limits.{}.jerk_limit", names[i]))?;
    let specs: Vec<_> = u.joints.iter().map(|j| j.spec).collect();
    let chain = Chain::new(&specs, u.tip, tool(t)?).map_err(|e| ValidateError {
        file: Some(file.to_string()),
        key: "(chain)".into(),
        reason: e.to_string(),
    })?;
    Ok(RobotModel {
        name: r.name.clone(),
        joint_names: u.joints.iter().map(|j| j.name.clone()).collect(),
        chain,
        closed_form: None,
        limits,
        model: ModelSource::Urdf(UrdfInfo {
            file: file.to_string(),
            base_link: u.base_link.clone(),
            tip_link: u.tip_link.clone(),
            folded: u.folded.clone(),
            ignored: u.ignored.clone(),
        }),
        limit_sources: sources,
    })
}

/// A limit the URDF gives, within `max`, or an error naming the URDF's joint and the
/// TOML key that would override it.
fn urdf_limit(
    file: &str,
    joint: &str,
    what: &str,
    v: f64,
    max: f64,
    key: &str,
) -> Result<f64, ValidateError> {
    if v <= max {
        return Ok(v);
    }
    Err(ValidateError {
        file: Some(file.to_string()),
        key: format!("joint {joint:?}"),
        reason: format!(
            "<limit {what}> must be at most {max} (SI units; a larger one is a unit error), got {v}; \
             or set {key} in the TOML"
        ),
    })
}

/// Jerk limits shape the whole rate vector on one time law: every joint has one or none.
fn all_or_no_jerk(limits: &JointLimits, key: impl Fn(usize) -> String) -> Result<(), Invalid> {
    let n = limits.dof;
    let set = (0..n).filter(|&i| limits.jerk[i] > 0.0).count();
    if set == 0 || set == n {
        return Ok(());
    }
    let missing = (0..n).find(|&i| limits.jerk[i] == 0.0).unwrap_or(0);
    let given = (0..n).find(|&i| limits.jerk[i] > 0.0).unwrap_or(0);
    Err((
        key(missing),
        format!(
            "missing: jerk limits shape the whole rate vector on one time law, so they must be \
             set on every joint or on none ({} has one)",
            key(given)
        ),
    ))
}

/// Joint `i`: its DH row, and its limits written into `limits`.
fn joint(i: usize, j: &RawJoint, limits: &mut JointLimits) -> Result<DhJoint, Invalid> {
    let k = |field: &str| format!("joints[{i}].{field}");
    if j.name.is_empty() {
        return Err((k("name"), "must not be empty".into()));
    }
    let lower = position_bound(&k("position_min"), j.position_min)?;
    let upper = position_bound(&k("position_max"), j.position_max)?;
    if lower >= upper {
        return Err((
            k("position_min"),
            format!("must be < position_max ({upper}), got {lower}"),
        ));
    }
    limits.lower[i] = lower;
    limits.upper[i] = upper;
    limits.velocity[i] = velocity_limit(&k("velocity_limit"), j.velocity_limit)?;
    limits.acceleration[i] = acceleration_limit(&k("acceleration_limit"), j.acceleration_limit)?;
    if let Some(jerk) = j.jerk_limit {
        limits.jerk[i] = jerk_limit(&k("jerk_limit"), jerk)?;
    }
    Ok(DhJoint {
        a: length(&k("a"), j.a)?,
        alpha: finite(&k("alpha"), j.alpha)?,
        d: length(&k("d"), j.d)?,
        theta_offset: finite(&k("theta_offset"), j.theta_offset)?,
    })
}

fn position_bound(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    at_most(key, v.abs(), bounds::POSITION, "in rad or m").map(|_| v)
}

fn velocity_limit(key: &str, v: f64) -> Result<f64, Invalid> {
    positive_at_most(key, v, bounds::VELOCITY, "rad/s or m/s; no arm's joint is faster")
}

fn acceleration_limit(key: &str, v: f64) -> Result<f64, Invalid> {
    positive_at_most(key, v, bounds::ACCELERATION, "rad/s^2 or m/s^2")
}

fn jerk_limit(key: &str, v: f64) -> Result<f64, Invalid> {
    positive_at_most(key, v, bounds::JERK, "rad/s^3 or m/s^3")
}

fn tool(t: &RawTool) -> Result<Isometry3<f64>, Invalid> {
    for (axis, v) in ["x", "y", "z"].iter().zip(t.translation) {
        length(&format!("tool.translation.{axis}"), v)?;
    }
    for (axis, v) in ["roll", "pitch", "yaw"].iter().zip(t.rotation_rpy) {
        finite(&format!("tool.rotation_rpy.{axis}"), v)?;
    }
    let [roll, pitch, yaw] = t.rotation_rpy;
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(t.translation)),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    ))
}

/// `servo.pose`, each key or its default.
fn pose(s: &RawServo, robot: &RobotModel) -> Result<PoseSettings, Invalid> {
    let p = &s.pose;
    let get = |key: &str, v: Option<f64>, default: f64, max: f64, what: &str| {
        positive_at_most(&format!("servo.pose.{key}"), v.unwrap_or(default), max, what)
    };
    let margin = non_negative_at_most(
        "servo.pose.reach_margin",
        p.reach_margin.unwrap_or(0.1),
        bounds::LENGTH_M,
        "m",
    )?;
    use bounds::{ANGULAR_SPEED, GAIN_PER_S, LINEAR_SPEED};
    Ok(PoseSettings {
        gain_linear: get("gain_linear", p.gain_linear, 5.0, GAIN_PER_S, "1/s")?,
        gain_angular: get("gain_angular", p.gain_angular, 5.0, GAIN_PER_S, "1/s")?,
        max_linear_speed: get("max_linear_speed", p.max_linear_speed, 0.5, LINEAR_SPEED, "m/s")?,
        max_angular_speed: get(
            "max_angular_speed",
            p.max_angular_speed,
            1.5,
            ANGULAR_SPEED,
            "rad/s",
        )?,
        tolerance_linear: get("tolerance_linear", p.tolerance_linear, 1e-3, 1.0, "m")?,
        tolerance_angular: get(
            "tolerance_angular",
            p.tolerance_angular,
            0.01,
            std::f64::consts::PI,
            "rad",
        )?,
        max_distance: robot.chain.reach(&robot.limits.lower, &robot.limits.upper) + margin,
        feedforward: p.feedforward.unwrap_or(true),
    })
}

/// The servo section; the position margin goes into `limits` (it shapes the braking).
fn servo(s: &RawServo, robot: &mut RobotModel) -> Result<ServoSettings, Invalid> {
    let nullspace = nullspace(s, &robot.limits)?;
    let pose = pose(s, robot)?;
    let limits = &mut robot.limits;
    let rate_hz = finite("servo.rate_hz", s.rate_hz)?;
    if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz) {
        return Err((
            "servo.rate_hz".into(),
            format!("must be within {MIN_RATE_HZ}..={MAX_RATE_HZ} Hz, got {rate_hz}"),
        ));
    }
    let position_margin = non_negative("servo.position_margin", s.position_margin)?;
    for i in 0..limits.dof {
        let range = limits.upper[i] - limits.lower[i];
        if range.is_finite() && 2.0 * position_margin >= range {
            return Err((
                "servo.position_margin".into(),
                format!("must be less than half of joints[{i}]'s range ({range} rad), got {position_margin}"),
            ));
        }
    }
    limits.position_margin = position_margin;
    let damping = Damping {
        eps: positive_at_most(
            "servo.damping.eps",
            s.damping.eps,
            bounds::DAMPING,
            "a singular value",
        )?,
        lambda_max: positive_at_most(
            "servo.damping.lambda_max",
            s.damping.lambda_max,
            bounds::DAMPING,
            "a singular value",
        )?,
        variant: s.damping.variant,
    };
    let i = &s.input;
    let input = InputLimits {
        max_linear_speed: positive_at_most(
            "servo.input.max_linear_speed",
            i.max_linear_speed,
            bounds::LINEAR_SPEED,
            "m/s",
        )?,
        max_angular_speed: positive_at_most(
            "servo.input.max_angular_speed",
            i.max_angular_speed,
            bounds::ANGULAR_SPEED,
            "rad/s",
        )?,
        position_tolerance: non_negative_at_most(
            "servo.input.position_tolerance",
            i.position_tolerance,
            bounds::POSITION,
            "rad or m",
        )?,
        max_jog_factor: positive_at_most(
            "servo.input.max_jog_factor",
            i.max_jog_factor,
            bounds::JOG_FACTOR,
            "",
        )?,
        max_future_stamp: non_negative_at_most(
            "servo.input.max_future_stamp",
            i.max_future_stamp,
            bounds::FUTURE_STAMP_S,
            "s",
        )?,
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
    let task_mask = s.task_mask.unwrap_or([true; 6]);
    if !task_mask.iter().any(|t| *t) {
        return Err((
            "servo.task_mask".into(),
            "must track at least one of vx vy vz wx wy wz".into(),
        ));
    }
    if s.phase_lock && s.mode != LoopMode::Clocked {
        return Err((
            "servo.phase_lock".into(),
            format!("applies to the clocked mode only, not to mode {}", s.mode),
        ));
    }
    let period = 1.0 / rate_hz;
    let max_spin = match s.max_spin {
        Some(v) => {
            let v = positive("servo.max_spin", v)?;
            if v > period {
                return Err((
                    "servo.max_spin".into(),
                    format!("must be at most one period (1 / rate_hz = {period} s), got {v}"),
                ));
            }
            v
        }
        None => 0.1 * period,
    };
    Ok(ServoSettings {
        pose,
        phase_lock: s.phase_lock,
        max_spin,
        task_mask,
        nullspace,
        rate_hz,
        mode: s.mode,
        solver: s.solver,
        command_timeout: positive_at_most(
            "servo.command_timeout",
            s.command_timeout,
            bounds::TIMEOUT_S,
            "s: the dead-man stop of a silent command source",
        )?,
        state_timeout: positive_at_most(
            "servo.state_timeout",
            s.state_timeout,
            bounds::TIMEOUT_S,
            "s: the stop of a silent joint-state source",
        )?,
        damping,
        input,
    })
}

/// `servo.nullspace`: off when absent; a posture (one value per joint, inside the ranges)
/// or the middle of each bounded range.
fn nullspace(s: &RawServo, limits: &JointLimits) -> Result<Nullspace, Invalid> {
    let n = limits.dof;
    let mut ns = Nullspace {
        gain: 0.0,
        target: JointVec::zeros(),
        weight: JointVec::zeros(),
    };
    let Some(raw) = &s.nullspace else {
        return Ok(ns);
    };
    ns.gain = non_negative_at_most("servo.nullspace.gain", raw.gain, bounds::GAIN_PER_S, "1/s")?;
    match &raw.posture {
        Some(p) => {
            if p.len() != n {
                return Err((
                    "servo.nullspace.posture".into(),
                    format!("needs one value per joint ({n}), got {}", p.len()),
                ));
            }
            for (i, v) in p.iter().enumerate() {
                let key = format!("servo.nullspace.posture[{i}]");
                let v = finite(&key, *v)?;
                if v < limits.lower[i] || v > limits.upper[i] {
                    return Err((
                        key,
                        format!(
                            "must lie in joint {i}'s range [{}, {}], got {v}",
                            limits.lower[i], limits.upper[i]
                        ),
                    ));
                }
                ns.target[i] = v;
                ns.weight[i] = 1.0;
            }
        }
        None => {
            for i in 0..n {
                if limits.lower[i].is_finite() && limits.upper[i].is_finite() {
                    ns.target[i] = 0.5 * (limits.lower[i] + limits.upper[i]);
                    ns.weight[i] = 1.0;
                }
            }
        }
    }
    Ok(ns)
}

/// `sim.initial_joints`, or the middle of each range.
fn sim_initial(sim: Option<&RawSim>, limits: &JointLimits) -> Result<JointVec, Invalid> {
    let (lower, upper, n) = (&limits.lower, &limits.upper, limits.dof);
    let Some(sim) = sim else {
        // The middle of each range; 0 for an unbounded (continuous) joint.
        return Ok(JointVec::from_fn(|i, _| {
            let mid = 0.5 * (lower[i] + upper[i]);
            if mid.is_finite() { mid } else { 0.0 }
        }));
    };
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
    Ok(q)
}

fn realtime(r: Option<&RawRealtime>) -> Result<RtOptions, Invalid> {
    let Some(r) = r else {
        return Ok(RtOptions::default());
    };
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
        if !(0..MAX_CPU).contains(c) {
            return Err((
                format!("realtime.cpus[{i}]"),
                format!("must be a CPU number 0..{MAX_CPU}, got {c}"),
            ));
        }
        cpus.push(*c as usize);
    }
    let max_stack = bounds::PREFAULT_STACK_KIB;
    if !(0..=max_stack).contains(&r.prefault_stack_kib) {
        return Err((
            "realtime.prefault_stack_kib".into(),
            format!(
                "must be at most {max_stack} KiB (a quarter of the default 8 MiB stack), got {}",
                r.prefault_stack_kib
            ),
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
    if !(-1..=1_000_000).contains(&r.cpu_dma_latency_us) {
        return Err((
            "realtime.cpu_dma_latency_us".into(),
            format!(
                "must be within 0..=1000000 us, or -1 to leave the idle states alone, got {}",
                r.cpu_dma_latency_us
            ),
        ));
    }
    Ok(RtOptions {
        lock_memory: r.lock_memory,
        fifo_priority: (r.fifo_priority > 0).then_some(r.fifo_priority as i32),
        cpus,
        prefault_stack_kib: r.prefault_stack_kib as usize,
        timer_slack_ns: (r.timer_slack_ns > 0).then_some(r.timer_slack_ns as u64),
        cpu_dma_latency_us: (r.cpu_dma_latency_us >= 0).then_some(r.cpu_dma_latency_us as u32),
        strict: r.strict,
    })
}

/// CPU numbers a `cpu_set_t` can hold (glibc's `CPU_SETSIZE`): a larger one could never
/// be pinned to. Whether the CPU exists on this machine is checked when pinning.
const MAX_CPU: i64 = 1024;
