//! The robot model from the file: a DH table (`[[joints]]`) or a URDF chain with its
//! `[joint_limits]` overrides, the tool, and the joint limits with where each came from.

use super::ranges::{acceleration_limit, bounds, finite, jerk_limit, length, position_bound, velocity_limit};
use super::raw::{RawJoint, RawJointLimits, RawRobot, RawTool};
use super::urdf::{UrdfChain, UrdfJoint};
use super::validate::{Invalid, ValidateError, validate_name};
use super::{
    ACCELERATION_RAMP_S, ClosedForm, JointLimitSources, LimitSource, ModelSource, RobotModel, UrdfInfo,
};
use crate::kinematics::irb1400::Irb1400Params;
use crate::kinematics::limits::JointLimits;
use crate::kinematics::{Chain, DhJoint, MAX_DOF};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;

/// The chain, its tool and its limits (the position margin is set by `validate::servo`).
pub(super) fn robot(r: &RawRobot, joints: &[RawJoint], t: &RawTool) -> Result<RobotModel, Invalid> {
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
pub(super) fn urdf_robot(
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
        let (l, src) = urdf_joint_limits(file, j, overrides.get(&j.name).unwrap_or(&empty))?;
        limits.lower[i] = l.lower;
        limits.upper[i] = l.upper;
        limits.velocity[i] = l.velocity;
        limits.acceleration[i] = l.acceleration;
        if let Some(jerk) = l.jerk {
            limits.jerk[i] = jerk;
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

/// One URDF joint's limits: the URDF's, or the TOML's `joint_limits.<name>` `o` where it
/// gives one, or the default acceleration rule; and where each came from.
fn urdf_joint_limits(
    file: &str,
    j: &UrdfJoint,
    o: &RawJointLimits,
) -> Result<(OneJoint, JointLimitSources), ValidateError> {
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
            reason: format!("the position range [{lower}, {upper}] is empty: the servo needs lower < upper"),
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
    let mut l = OneJoint {
        lower,
        upper,
        velocity,
        acceleration,
        jerk: None,
    };
    if let Some(jerk) = o.jerk_limit {
        l.jerk = Some(jerk_limit(&k("jerk_limit"), jerk)?);
        src.jerk = LimitSource::Override;
    }
    Ok((l, src))
}

/// One joint's limits, as [`urdf_joint_limits`] finds them (rad, rad/s, rad/s^2, rad/s^3).
struct OneJoint {
    lower: f64,
    upper: f64,
    velocity: f64,
    acceleration: f64,
    jerk: Option<f64>,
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
