//! What a recording holds: its channels and their schemas, ROS 2 message definitions
//! (`ros2msg`) stored in the file, so Foxglove, PlotJuggler and rosbag2's tools decode
//! them. Standard messages where one fits (`sensor_msgs/msg/JointState`,
//! `geometry_msgs/msg/TwistStamped` and `PoseStamped`, `control_msgs/msg/JointJog`);
//! `servoloop_msgs/msg/*` for the rest, defined here.
//!
//! `/servoloop/tick` is the record itself, every contract field as it was on the wire: it
//! is what `replay` reads. The other channels are views of it for plots.

const SEP: &str = "================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

/// One channel: its topic, its schema's name and text.
#[derive(Clone, Copy, Debug)]
pub struct ChannelDef {
    pub topic: &'static str,
    pub schema: &'static str,
    pub definition: fn() -> String,
}

/// Each channel's index in [`CHANNELS`].
pub const JOINT_STATES: usize = 0;
pub const TWIST: usize = 1;
pub const JOG: usize = 2;
pub const POSE: usize = 3;
pub const RATES: usize = 4;
pub const STATUS: usize = 5;
pub const TIMINGS: usize = 6;
pub const TICK: usize = 7;
pub const OBSTACLES: usize = 8;

pub const CHANNELS: [ChannelDef; 9] = [
    ChannelDef {
        topic: "/joint_states",
        schema: "sensor_msgs/msg/JointState",
        definition: joint_state_definition,
    },
    ChannelDef {
        topic: "/servoloop/twist_cmd",
        schema: "geometry_msgs/msg/TwistStamped",
        definition: || {
            format!(
                "std_msgs/Header header\ngeometry_msgs/Twist twist\n{SEP}{HEADER}{SEP}{TIME}{SEP}\
                 MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n\
                 {SEP}{VECTOR3}"
            )
        },
    },
    ChannelDef {
        topic: "/servoloop/jog_cmd",
        schema: "control_msgs/msg/JointJog",
        definition: || {
            format!(
                "std_msgs/Header header\nstring[] joint_names\nfloat64[] displacements\n\
                 float64[] velocities\nfloat64 duration\n{SEP}{HEADER}{SEP}{TIME}"
            )
        },
    },
    ChannelDef {
        topic: "/servoloop/pose_cmd",
        schema: "geometry_msgs/msg/PoseStamped",
        definition: || {
            format!(
                "std_msgs/Header header\ngeometry_msgs/Pose pose\n{SEP}{HEADER}{SEP}{TIME}{SEP}\
                 MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n\
                 {SEP}MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
                 {SEP}MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
            )
        },
    },
    ChannelDef {
        topic: "/servoloop/rates",
        schema: "sensor_msgs/msg/JointState",
        definition: joint_state_definition,
    },
    ChannelDef {
        topic: "/servoloop/status",
        schema: "servoloop_msgs/msg/Status",
        definition: || STATUS_DEFINITION.to_string(),
    },
    ChannelDef {
        topic: "/servoloop/timings",
        schema: "servoloop_msgs/msg/Timings",
        definition: || TIMINGS_DEFINITION.to_string(),
    },
    ChannelDef {
        topic: "/servoloop/tick",
        schema: "servoloop_msgs/msg/Tick",
        definition: || TICK_DEFINITION.to_string(),
    },
    ChannelDef {
        topic: "/servoloop/obstacles",
        schema: "servoloop_msgs/msg/ObstacleTable",
        definition: || {
            format!("{OBSTACLES_DEFINITION}{SEP}MSG: servoloop_msgs/ObstacleEntry\n{ENTRY_DEFINITION}")
        },
    },
];

fn joint_state_definition() -> String {
    format!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
         {SEP}{HEADER}{SEP}{TIME}"
    )
}

const STATUS_DEFINITION: &str = "\
# One per tick: what the servo reported (docs/ipc-contract.md, JointRates and status codes).
uint64 tick
# The most severe condition (a status code) and one bit per active condition.
uint32 status
uint32 flags
# Smallest singular value of J; damping applied; the velocity limit's scale.
float64 sigma_min
float64 damping
float64 scale
uint64 joint_state_seq
uint64 command_seq
# Tick records the recorder lost before this one (its ring was full).
uint64 records_dropped
";

const TIMINGS_DEFINITION: &str = "\
# One per tick, CLOCK_MONOTONIC ns: the wake-up, the step's now, after the step, after the send.
uint64 tick
uint64 wake_ns
uint64 input_ns
uint64 output_ns
uint64 sent_ns
# The step alone and the whole tick (us).
float64 compute_us
float64 tick_us
";

const TICK_DEFINITION: &str = "\
# One per tick: every input the step took and the message it published, field for field as
# on the wire (docs/ipc-contract.md); what `servoloop replay` runs the step on.
uint64 tick
uint64 wake_ns
uint64 input_ns
uint64 output_ns
uint64 sent_ns
# Inputs that arrived this tick: 1 joint state, 2 twist, 4 jog, 8 pose, 16 obstacle table.
uint32 present
# Command samples from a publisher not in control.
uint32 foreign
uint64 dropped_before
uint64 js_seq
uint64 js_stamp_ns
uint32 js_dof
uint32 js_reserved
float64[8] js_position
float64[8] js_velocity
uint64 twist_seq
uint64 twist_stamp_ns
uint32 twist_frame
uint32 twist_reserved
float64[3] twist_linear
float64[3] twist_angular
uint64 jog_seq
uint64 jog_stamp_ns
uint32 jog_dof
uint32 jog_reserved
float64[8] jog_velocity
uint64 pose_seq
uint64 pose_stamp_ns
uint32 pose_frame
uint32 pose_reserved
float64[3] pose_position
float64[4] pose_orientation
uint64 rates_seq
uint64 rates_stamp_ns
uint64 rates_joint_state_seq
uint64 rates_joint_state_stamp_ns
uint64 rates_command_seq
uint32 rates_dof
uint32 rates_status
uint32 rates_flags
uint32 rates_reserved
float64[8] rates_velocity
float64 rates_sigma_min
float64 rates_damping
float64 rates_scale
";

const OBSTACLES_DEFINITION: &str = "\
# An obstacle table as the servo took it (docs/ipc-contract.md, the obstacles service).
uint64 tick
uint64 seq
uint64 stamp_ns
uint32 count
uint32 reserved
servoloop_msgs/ObstacleEntry[16] entries
";

const ENTRY_DEFINITION: &str = "\
uint32 kind
uint32 enabled
uint32 id
uint32 reserved
float64[10] params
float64 influence_distance
float64 security_distance
";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_names_the_definitions_it_uses() {
        for c in CHANNELS {
            let text = (c.definition)();
            for line in text
                .lines()
                .filter(|l| !l.starts_with('#') && !l.starts_with("MSG:"))
            {
                let Some(ty) = line.split_whitespace().next() else {
                    continue;
                };
                let base = ty.split('[').next().unwrap_or(ty);
                if base.contains('/') {
                    assert!(
                        text.contains(&format!("MSG: {base}\n")),
                        "{}: {base} used but not defined",
                        c.topic
                    );
                }
            }
        }
    }
}
