//! Raw file schema -> [`Config`]: every check the rest of the program relies on, each
//! failure a `(key path, reason)` pair that `Config::from_toml` turns into a [`ConfigError`].

use super::ranges::{bounds, finite, non_negative, non_negative_at_most, positive, positive_at_most};
use super::raw::{RawConfig, RawInput, RawRealtime, RawServo, RawSim};
use super::robot::{robot, urdf_robot};
use super::urdf::UrdfChain;
use super::{Config, InputLimits, RobotModel, RtOptions, ServoSettings};
use super::{LoopMode, MAX_RATE_HZ, MIN_RATE_HZ, Nullspace, PoseSettings};
use crate::kinematics::JointVec;
use crate::kinematics::limits::JointLimits;
use crate::solver::Damping;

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
    let collision = super::collision::collision(raw.collision.as_ref(), &robot.chain, urdf.map(|(_, c)| c))?;
    let sim_initial = sim_initial(raw.sim.as_ref(), &robot.limits)?;
    let realtime = realtime(raw.realtime.as_ref())?;
    let egm = super::adapters::egm_map(raw.egm.as_ref(), robot.dof())?;
    let rsi = super::adapters::rsi_settings(raw.rsi.as_ref(), robot.dof())?;
    Ok(Config {
        source: String::new(),
        robot,
        servo,
        sim_initial,
        realtime,
        demo_scenario: None,
        collision,
        egm,
        rsi,
        recorded: Default::default(),
    })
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
    let damping = damping(s)?;
    let input = input_limits(&s.input)?;
    let task_mask = s.task_mask.unwrap_or([true; 6]);
    if !task_mask.iter().any(|t| *t) {
        return Err((
            "servo.task_mask".into(),
            "must track at least one of vx vy vz wx wy wz".into(),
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
        // The clocked mode's option: the other modes wait for the samples themselves.
        phase_lock: s.phase_lock && s.mode == LoopMode::Clocked,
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
        tool_speed_limit: s
            .tool_speed_limit
            .map(|v| positive_at_most("servo.tool_speed_limit", v, bounds::LINEAR_SPEED, "m/s"))
            .transpose()?,
    })
}

/// `servo.damping`: both thresholds singular values.
fn damping(s: &RawServo) -> Result<Damping, Invalid> {
    Ok(Damping {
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
    })
}

/// `servo.input`: what a command may ask for.
fn input_limits(i: &RawInput) -> Result<InputLimits, Invalid> {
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
    Ok(input)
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
