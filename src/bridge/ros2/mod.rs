//! `servoloop bridge --ros2`: one robot as a ROS 2 node on rmw_zenoh, with MoveIt Servo's
//! topics (docs/ros2.md). This module is the part without Zenoh: the options, and the
//! translation between ROS 2 messages and the contract, both pure; the session is
//! `session.rs`.
//!
//! In: `~/delta_twist_cmds` (TwistStamped; `header.frame_id` the base or the tool link),
//! `~/delta_joint_cmds` (JointJog, joints by name, velocities), `~/pose_target_cmds`
//! (PoseStamped in the base link), and with `--ros-joint-states` the robot's
//! `/joint_states`. Out: `/joint_states` (the daemon's joint state, when ROS does not
//! feed it), `~/status` (Int8, the status code) and the rates (Float64MultiArray in the
//! controller's joint order). A message that decodes but names an unknown frame or
//! joint, or holds a non-finite number, is rejected and counted, never forwarded.

#[cfg(feature = "zenoh")]
pub mod session;

use super::BridgeOptions;
use crate::config::{Config, ModelSource};
use crate::contract::{
    JointJogCommand, JointRates, JointState, MAX_JOINTS, POSE_FRAME_BASE, PoseCommand, TwistCommand,
    TwistFrame,
};
use crate::ros2::msgs::{
    Float64MultiArray, Floats, Header, JointJog, JointStateMsg, Names, PoseStamped, Time, TwistStamped,
};
use crate::ros2::rmw_zenoh;

/// The frame names a TwistStamped may carry when the URDF does not give them (a DH
/// model): ROS-Industrial's conventions.
pub const DH_BASE_FRAME: &str = "base_link";
pub const DH_TOOL_FRAME: &str = "tool0";

/// The topics, each a fully qualified name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topics {
    pub twist: String,
    pub jog: String,
    pub pose: String,
    pub joint_states: String,
    pub status: String,
    pub rates: String,
}

/// `bridge --ros2`'s settings, validated against the robot's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Options {
    pub bridge: BridgeOptions,
    /// The one robot this node stands for.
    pub robot: String,
    pub domain: u32,
    pub namespace: String,
    pub node: String,
    pub topics: Topics,
    /// The robot's joints, in the chain's order.
    pub joint_names: Vec<String>,
    /// For each entry of the rates message, the chain index of its joint.
    pub rates_order: Vec<usize>,
    pub base_frame: String,
    pub tool_frame: String,
    /// `/joint_states` is read into the daemon's joint state (and not published).
    pub joint_states_in: bool,
    /// How long the ROS 2 publisher in control of a command kind keeps it without sending
    /// (ns): the daemon's `servo.command_timeout`.
    pub source_timeout_ns: u64,
}

impl Ros2Options {
    /// The options from the arguments and the robot's configuration; the error names the
    /// option.
    pub fn new(a: &crate::cli::args::BridgeArgs, config: &Config) -> Result<Self, String> {
        let r = &a.ros2;
        let robot = match a.robots.as_slice() {
            [] => config.robot().name.clone(),
            [one] => one.clone(),
            _ => return Err("--ros2: one robot per ROS 2 node; run one bridge per robot".into()),
        };
        let namespace =
            rmw_zenoh::namespace(&r.ros_namespace).map_err(|e| format!("--ros-namespace: {e}"))?;
        let node = rmw_zenoh::node_name(&r.ros_node_name).map_err(|e| format!("--ros-node-name: {e}"))?;
        let topic = |flag: &str, t: &str| {
            rmw_zenoh::resolve(t, &namespace, &node).map_err(|e| format!("{flag}: {e}"))
        };
        let topics = Topics {
            twist: topic("--ros-twist-topic", &r.ros_twist_topic)?,
            jog: topic("--ros-jog-topic", &r.ros_jog_topic)?,
            pose: topic("--ros-pose-topic", &r.ros_pose_topic)?,
            joint_states: topic("--ros-joint-states-topic", &r.ros_joint_states_topic)?,
            status: topic("--ros-status-topic", &r.ros_status_topic)?,
            rates: topic("--ros-rates-topic", &r.ros_rates_topic)?,
        };
        let joint_names = config.robot().joint_names.clone();
        let rates_order = if r.ros_rates_joints.is_empty() {
            (0..joint_names.len()).collect()
        } else {
            let mut order = Vec::new();
            for n in &r.ros_rates_joints {
                let i = joint_names.iter().position(|j| j == n).ok_or_else(|| {
                    format!(
                        "--ros-rates-joints: {n:?} is not a joint of the robot ({})",
                        joint_names.join(", ")
                    )
                })?;
                if order.contains(&i) {
                    return Err(format!("--ros-rates-joints: {n:?} is named twice"));
                }
                order.push(i);
            }
            if order.len() != joint_names.len() {
                return Err(format!(
                    "--ros-rates-joints: name all {} joints ({})",
                    joint_names.len(),
                    joint_names.join(", ")
                ));
            }
            order
        };
        let (urdf_base, urdf_tool) = match &config.robot().model {
            ModelSource::Urdf(u) => (u.base_link.clone(), u.tip_link.clone()),
            ModelSource::Dh(_) => (DH_BASE_FRAME.into(), DH_TOOL_FRAME.into()),
        };
        Ok(Self {
            bridge: BridgeOptions::new(a),
            robot,
            domain: r.ros_domain,
            namespace,
            node,
            topics,
            joint_names,
            rates_order,
            base_frame: r.ros_base_frame.clone().unwrap_or(urdf_base),
            tool_frame: r.ros_tool_frame.clone().unwrap_or(urdf_tool),
            joint_states_in: r.ros_joint_states,
            source_timeout_ns: (config.servo().command_timeout * 1e9) as u64,
        })
    }
}

/// Why a decoded message was not forwarded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ros2Reject {
    /// `header.frame_id` is neither the base nor the tool link (pose: not the base link).
    Frame,
    /// A NaN or infinite number.
    NotFinite,
    /// A joint name the robot does not have, named twice, or not every joint (joint states).
    Joints,
    /// Sequences whose lengths disagree, or a jog without velocities.
    Lengths,
}

fn finite(v: &[f64]) -> Result<(), Ros2Reject> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Ros2Reject::NotFinite)
    }
}

/// A TwistStamped as the contract's twist command (stamped by the caller).
pub fn twist_command(m: &TwistStamped<'_>, o: &Ros2Options) -> Result<TwistCommand, Ros2Reject> {
    let frame = if m.header.frame_id == o.base_frame {
        TwistFrame::Base
    } else if m.header.frame_id == o.tool_frame {
        TwistFrame::Tool
    } else {
        return Err(Ros2Reject::Frame);
    };
    finite(&m.linear)?;
    finite(&m.angular)?;
    let [vx, vy, vz] = m.linear;
    let [wx, wy, wz] = m.angular;
    Ok(TwistCommand::new(0, 0, frame, [vx, vy, vz, wx, wy, wz]))
}

/// The chain index of each named joint; every name known and named once.
fn indices(names: &Names<'_>, joints: &[String]) -> Result<[usize; MAX_JOINTS], Ros2Reject> {
    let mut idx = [0usize; MAX_JOINTS];
    for (k, n) in names.as_slice().iter().enumerate() {
        let i = joints.iter().position(|j| j == n).ok_or(Ros2Reject::Joints)?;
        if idx[..k].contains(&i) {
            return Err(Ros2Reject::Joints);
        }
        idx[k] = i;
    }
    Ok(idx)
}

/// A JointJog as the contract's jog command: the named joints at their velocities, the
/// others at zero. Displacements are not servoed (MoveIt Servo ignores them too): a jog
/// must carry one velocity per name.
pub fn jog_command(m: &JointJog<'_>, o: &Ros2Options) -> Result<JointJogCommand, Ros2Reject> {
    let n = m.joint_names.len;
    if m.velocities.len != n || n == 0 {
        return Err(Ros2Reject::Lengths);
    }
    finite(m.velocities.as_slice())?;
    let idx = indices(&m.joint_names, &o.joint_names)?;
    let mut c = JointJogCommand {
        dof: o.joint_names.len() as u32,
        ..Default::default()
    };
    for (k, &v) in m.velocities.as_slice().iter().enumerate() {
        c.velocity[idx[k]] = v;
    }
    Ok(c)
}

/// A PoseStamped in the base link as the contract's pose command.
pub fn pose_command(m: &PoseStamped<'_>, o: &Ros2Options) -> Result<PoseCommand, Ros2Reject> {
    if m.header.frame_id != o.base_frame {
        return Err(Ros2Reject::Frame);
    }
    finite(&m.position)?;
    finite(&m.orientation)?;
    Ok(PoseCommand {
        frame: POSE_FRAME_BASE,
        position: m.position,
        orientation: m.orientation,
        ..Default::default()
    })
}

/// A JointState naming every joint of the robot (in any order) as the contract's joint
/// state; velocities optional (zero without).
pub fn joint_state(m: &JointStateMsg<'_>, o: &Ros2Options) -> Result<JointState, Ros2Reject> {
    let n = m.name.len;
    if m.position.len != n || (m.velocity.len != 0 && m.velocity.len != n) {
        return Err(Ros2Reject::Lengths);
    }
    if n != o.joint_names.len() {
        return Err(Ros2Reject::Joints);
    }
    finite(m.position.as_slice())?;
    finite(m.velocity.as_slice())?;
    let idx = indices(&m.name, &o.joint_names)?;
    let mut js = JointState {
        dof: n as u32,
        ..Default::default()
    };
    for k in 0..n {
        js.position[idx[k]] = m.position.items[k];
        js.velocity[idx[k]] = m.velocity.as_slice().get(k).copied().unwrap_or(0.0);
    }
    Ok(js)
}

/// The rates in the controller's order (`rates_order`), as a Float64MultiArray without
/// a layout (what ros2_control's forward command controllers take).
pub fn rates_message(r: &JointRates, o: &Ros2Options) -> Float64MultiArray<'static> {
    let mut data = Floats::default();
    for (k, &i) in o.rates_order.iter().enumerate().take(MAX_JOINTS) {
        data.items[k] = r.velocity[i];
        data.len = k + 1;
    }
    Float64MultiArray {
        data,
        ..Default::default()
    }
}

/// The daemon's joint state as `/joint_states`, stamped `wall_ns` (ROS time is the
/// Unix epoch's; the contract's CLOCK_MONOTONIC means nothing to a ROS node).
pub fn joint_state_message<'a>(js: &JointState, names: &'a [String], wall_ns: u64) -> JointStateMsg<'a> {
    let dof = (js.dof as usize).min(names.len()).min(MAX_JOINTS);
    let mut m = JointStateMsg {
        header: Header {
            stamp: Time::from_ns(wall_ns),
            frame_id: "",
        },
        ..Default::default()
    };
    for (k, name) in names.iter().enumerate().take(dof) {
        m.name.items[k] = name;
    }
    m.name.len = dof;
    m.position = Floats::from_slice(&js.position[..dof]);
    m.velocity = Floats::from_slice(&js.velocity[..dof]);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::args::BridgeArgs;

    fn config() -> Config {
        Config::default_irb1400()
    }

    fn options() -> Ros2Options {
        let config = config();
        Ros2Options::new(&BridgeArgs::default(), &config).unwrap()
    }

    #[test]
    fn the_default_names_are_moveit_servos_under_the_servoloop_node() {
        let o = options();
        assert_eq!(o.topics.twist, "/servoloop/delta_twist_cmds");
        assert_eq!(o.topics.jog, "/servoloop/delta_joint_cmds");
        assert_eq!(o.topics.pose, "/servoloop/pose_target_cmds");
        assert_eq!(o.topics.status, "/servoloop/status");
        assert_eq!(o.topics.rates, "/servoloop/joint_rates");
        assert_eq!(o.topics.joint_states, "/joint_states");
        assert_eq!(
            (o.base_frame.as_str(), o.tool_frame.as_str()),
            ("base_link", "tool0")
        );
        assert_eq!(o.rates_order, (0..6).collect::<Vec<_>>());
    }

    #[test]
    fn a_twist_names_its_frame_and_anything_else_is_rejected() {
        let o = options();
        let mut m = TwistStamped {
            linear: [0.1, 0.0, 0.0],
            ..Default::default()
        };
        m.header.frame_id = "tool0";
        assert_eq!(twist_command(&m, &o).unwrap().frame, TwistFrame::Tool.wire());
        m.header.frame_id = "base_link";
        assert_eq!(twist_command(&m, &o).unwrap().linear, [0.1, 0.0, 0.0]);
        m.header.frame_id = "world";
        assert_eq!(twist_command(&m, &o), Err(Ros2Reject::Frame));
        m.header.frame_id = "base_link";
        m.angular[2] = f64::NAN;
        assert_eq!(twist_command(&m, &o), Err(Ros2Reject::NotFinite));
    }

    #[test]
    fn jogs_and_joint_states_are_matched_by_name() {
        let o = options();
        let names = &o.joint_names;
        let mut jog = JointJog {
            joint_names: Names::from_slice(&[names[2].as_str(), names[0].as_str()]),
            velocities: Floats::from_slice(&[0.3, -0.1]),
            ..Default::default()
        };
        let c = jog_command(&jog, &o).unwrap();
        assert_eq!(&c.velocity[..6], &[-0.1, 0.0, 0.3, 0.0, 0.0, 0.0]);
        assert_eq!(c.dof, 6);
        jog.velocities = Floats::from_slice(&[0.3]);
        assert_eq!(jog_command(&jog, &o), Err(Ros2Reject::Lengths));
        jog.joint_names = Names::from_slice(&["elbow"]);
        assert_eq!(jog_command(&jog, &o), Err(Ros2Reject::Joints));

        let reversed: Vec<&str> = names.iter().rev().map(String::as_str).collect();
        let mut js = JointStateMsg {
            name: Names::from_slice(&reversed),
            position: Floats::from_slice(&[6.0, 5.0, 4.0, 3.0, 2.0, 1.0]),
            ..Default::default()
        };
        let s = joint_state(&js, &o).unwrap();
        assert_eq!(&s.position[..6], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        js.name = Names::from_slice(&reversed[..5]);
        js.position = Floats::from_slice(&[1.0; 5]);
        assert_eq!(joint_state(&js, &o), Err(Ros2Reject::Joints));
    }

    #[test]
    fn rates_go_out_in_the_controllers_order() {
        let config = config();
        let mut a = BridgeArgs::default();
        let names = config.robot().joint_names.clone();
        a.ros2.ros_rates_joints = names.iter().rev().cloned().collect();
        let o = Ros2Options::new(&a, &config).unwrap();
        let mut r = JointRates::default();
        r.velocity[..6].copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(
            rates_message(&r, &o).data.as_slice(),
            &[6.0, 5.0, 4.0, 3.0, 2.0, 1.0]
        );
        a.ros2.ros_rates_joints.pop();
        assert!(
            Ros2Options::new(&a, &config)
                .unwrap_err()
                .contains("name all 6 joints")
        );
    }
}
