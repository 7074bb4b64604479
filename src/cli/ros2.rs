//! The ROS 2 flags of `bridge` (`--ros2`, flattened into `BridgeArgs`) and the
//! `ros2-msg` subcommand's arguments. Names are checked against ROS 2's rules when the
//! bridge's options are built (`bridge::ros2::Ros2Options`), with the robot's
//! configuration at hand.

use clap::Args;

/// `bridge --ros2` and its names (docs/ros2.md).
#[derive(Args, Debug, Clone, PartialEq)]
pub struct Ros2Args {
    /// Be a ROS 2 node on rmw_zenoh (Jazzy and later) instead of servoloop's own keys:
    /// MoveIt Servo's topics, CDR, rmw_zenoh's keys, attachments and liveliness tokens.
    #[arg(long)]
    pub ros2: bool,
    /// ROS_DOMAIN_ID of the node.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=232))]
    pub ros_domain: u32,
    /// The node's namespace.
    #[arg(long, value_name = "NS", default_value = "/")]
    pub ros_namespace: String,
    /// The node's name (`~/` in the topic names below is /NAMESPACE/NAME).
    #[arg(long, value_name = "NAME", default_value = "servoloop")]
    pub ros_node_name: String,
    /// geometry_msgs/msg/TwistStamped in; header.frame_id the base or the tool link.
    #[arg(long, value_name = "TOPIC", default_value = "~/delta_twist_cmds")]
    pub ros_twist_topic: String,
    /// control_msgs/msg/JointJog in; joints by name, velocities in rad/s.
    #[arg(long, value_name = "TOPIC", default_value = "~/delta_joint_cmds")]
    pub ros_jog_topic: String,
    /// geometry_msgs/msg/PoseStamped in; header.frame_id the base link.
    #[arg(long, value_name = "TOPIC", default_value = "~/pose_target_cmds")]
    pub ros_pose_topic: String,
    /// std_msgs/msg/Int8 out: the status code (docs/ipc-contract.md, status codes).
    #[arg(long, value_name = "TOPIC", default_value = "~/status")]
    pub ros_status_topic: String,
    /// std_msgs/msg/Float64MultiArray out: the joint rates (rad/s), in --ros-rates-joints
    /// order; /forward_velocity_controller/commands drives a ros2_control robot.
    #[arg(long, value_name = "TOPIC", default_value = "~/joint_rates")]
    pub ros_rates_topic: String,
    /// The joints of the rates message, in the controller's order (default: the chain's).
    #[arg(long, value_name = "JOINT,...", value_delimiter = ',')]
    pub ros_rates_joints: Vec<String>,
    /// sensor_msgs/msg/JointState: published from the daemon's joint state, or read into
    /// it with --ros-joint-states.
    #[arg(long, value_name = "TOPIC", default_value = "/joint_states")]
    pub ros_joint_states_topic: String,
    /// Read the robot's joint states from ROS 2 (a ros2_control robot) into the daemon,
    /// joints matched by name; needs --accept-commands.
    #[arg(long, requires = "accept_commands")]
    pub ros_joint_states: bool,
    /// The frame_id of a base-frame twist or pose (default: the URDF's base link, or
    /// base_link for a DH model).
    #[arg(long, value_name = "FRAME")]
    pub ros_base_frame: Option<String>,
    /// The frame_id of a tool-frame twist (default: the URDF's tip link, or tool0).
    #[arg(long, value_name = "FRAME")]
    pub ros_tool_frame: Option<String>,
}

impl Default for Ros2Args {
    fn default() -> Self {
        Self {
            ros2: false,
            ros_domain: 0,
            ros_namespace: "/".into(),
            ros_node_name: "servoloop".into(),
            ros_twist_topic: "~/delta_twist_cmds".into(),
            ros_jog_topic: "~/delta_joint_cmds".into(),
            ros_pose_topic: "~/pose_target_cmds".into(),
            ros_status_topic: "~/status".into(),
            ros_rates_topic: "~/joint_rates".into(),
            ros_rates_joints: Vec::new(),
            ros_joint_states_topic: "/joint_states".into(),
            ros_joint_states: false,
            ros_base_frame: None,
            ros_tool_frame: None,
        }
    }
}

/// `servoloop ros2-msg`: the bridge's ROS 2 messages, converted line by line. Exactly one
/// of `--types`, `--decode` and `--encode`.
#[derive(Args, Debug, Clone, PartialEq)]
#[command(group(clap::ArgGroup::new("mode").args(["types", "decode", "encode"]).required(true)))]
pub struct Ros2MsgArgs {
    /// Print each message type with its DDS name and RIHS01 type hash (JSON).
    #[arg(long)]
    pub types: bool,
    /// The message type (geometry_msgs/msg/TwistStamped, ...).
    #[arg(long = "type", value_name = "TYPE", required_unless_present = "types")]
    pub msg_type: Option<String>,
    /// Read hex CDR lines on stdin, write JSON lines (an undecodable line: an error line
    /// `{"error": ...}`).
    #[arg(long)]
    pub decode: bool,
    /// Read JSON lines on stdin, write hex CDR lines.
    #[arg(long)]
    pub encode: bool,
}
