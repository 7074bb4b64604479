//! The contract's names and codes as one table: the services, the status codes (with
//! flag and severity rank), the reject reasons, the channels, the loop modes and the
//! twist frames. `servoloop contract --json` prints it; the Python client's tests compare
//! their own constants against that output, so the two cannot drift apart silently.

use super::*;
use serde_json::{Value, json};

/// One service of a robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Service {
    pub topic: &'static str,
    /// The payload's iceoryx2 type name (checked against the types' own in a test).
    pub type_name: &'static str,
    /// An event service of the same name wakes the consumer.
    pub has_event: bool,
}

pub const SERVICES: [Service; 7] = [
    Service {
        topic: TOPIC_JOINT_STATE,
        type_name: "servoloop::JointState",
        has_event: true,
    },
    Service {
        topic: TOPIC_TWIST_COMMAND,
        type_name: "servoloop::TwistCommand",
        has_event: false,
    },
    Service {
        topic: TOPIC_JOG_COMMAND,
        type_name: "servoloop::JointJogCommand",
        has_event: false,
    },
    Service {
        topic: TOPIC_POSE_COMMAND,
        type_name: "servoloop::PoseCommand",
        has_event: false,
    },
    Service {
        topic: TOPIC_OBSTACLES,
        type_name: "servoloop::ObstacleTable",
        has_event: false,
    },
    Service {
        topic: TOPIC_JOINT_RATES,
        type_name: "servoloop::JointRates",
        has_event: true,
    },
    Service {
        topic: TOPIC_STATUS,
        type_name: "servoloop::ServoStatus",
        has_event: false,
    },
];

/// The iceoryx2 version compiled into this binary: the one iceoryx2 itself stamps into
/// every service's static config (a client of another version fails with VersionMismatch).
pub fn iceoryx2_version() -> String {
    iceoryx2_bb_elementary::package_version::PackageVersion::get().to_string()
}

/// The loop modes by wire code (`ServoStatus::mode`); the names are the config file's.
fn modes() -> Value {
    use crate::config::LoopMode;
    LoopMode::ALL
        .iter()
        .map(|m| json!({ "code": m.wire_code(), "name": m.as_str() }))
        .collect()
}

/// The whole contract, for `servoloop contract --json`.
pub fn contract_json(robot: &str) -> Value {
    let services: Vec<Value> = SERVICES
        .iter()
        .map(|s| {
            json!({
                "topic": s.topic,
                "name": service_name(robot, s.topic),
                "type_name": s.type_name,
                "has_event": s.has_event,
            })
        })
        .collect();
    let severity = |c: StatusCode| SEVERITY_ORDER.iter().position(|x| *x == c).unwrap_or(0);
    let statuses: Vec<Value> = SEVERITY_ORDER
        .iter()
        .map(|c| {
            json!({
                "code": *c as u32, "name": c.name(), "flag": c.flag(),
                "severity_rank": severity(*c),
            })
        })
        .collect();
    let reasons: Vec<Value> = RejectReason::ALL
        .iter()
        .map(|r| json!({ "code": *r as u32, "name": r.name(), "text": r.to_string() }))
        .collect();
    let channels: Vec<Value> = Channel::ALL
        .iter()
        .map(|c| json!({ "code": *c as u32, "topic": c.topic() }))
        .collect();
    json!({
        "contract_version": CONTRACT_VERSION,
        "iceoryx2_version": iceoryx2_version(),
        "max_joints": MAX_JOINTS,
        "status_period_ns": STATUS_PERIOD_NS,
        "event_id_max_value": EVENT_ID_MAX_VALUE,
        "flag_final": FLAG_FINAL,
        "pose_frames": [{ "code": POSE_FRAME_BASE, "name": "base" }],
        "frames": [{ "code": FRAME_BASE, "name": "base" }, { "code": FRAME_TOOL, "name": "tool" }],
        "modes": modes(),
        "latency": LATENCY_NAMES,
        "channels": channels,
        "statuses": statuses,
        "reject_reasons": reasons,
        "pair_kinds": [
            { "code": PairKind::None as u32, "name": "none" },
            { "code": PairKind::SelfCollision as u32, "name": "self" },
            { "code": PairKind::Obstacle as u32, "name": "obstacle" },
            { "code": PairKind::Workspace as u32, "name": "workspace" },
            { "code": PairKind::DynamicObstacle as u32, "name": "dynamic_obstacle" },
        ],
        "max_obstacle_entries": MAX_OBSTACLE_ENTRIES,
        "obstacle_kinds": [
            { "code": OBSTACLE_NONE, "name": "none" },
            { "code": OBSTACLE_SPHERE, "name": "sphere" },
            { "code": OBSTACLE_CAPSULE, "name": "capsule" },
            { "code": OBSTACLE_BOX, "name": "box" },
            { "code": OBSTACLE_HALFSPACE, "name": "halfspace" },
        ],
        "min_distance_none": MIN_DISTANCE_NONE,
        "wake_states": [
            { "code": WAKE_STATE_AS_CONFIGURED, "name": "as_configured" },
            { "code": WAKE_STATE_AS_TRIGGERED, "name": "as_triggered" },
        ],
        "recorder_states": [
            { "code": RECORDER_OFF, "name": "off" },
            { "code": RECORDER_BLACK_BOX, "name": "black_box" },
            { "code": RECORDER_FILES, "name": "files" },
        ],
        "services": services,
        "types": layouts(),
    })
}
