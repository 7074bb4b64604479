"""Python client for servoloop, on the official iceoryx2 binding (iceoryx2==0.10.0).

`contract`: the IPC contract's names, codes (`Status`, `RejectReason`, `Frame`,
`ObstacleKind`, `PairKind`) and payload types;
`wire`: their bytes over the Zenoh bridge; `client`: `Client`, one robot's services.
Everything is re-exported here: `import servoloop_client as sc`.
"""

from .client import Client, box, capsule, halfspace, sphere
from .contract import (
    CHANNELS, CONTRACT_VERSION, EVENT_ID_MAX_VALUE, FLAG_FINAL, FRAME_BASE, FRAME_TOOL,
    LATENCY_NAMES, MAX_JOINTS, MIN_DISTANCE_NONE, MODES, POSE_FRAME_BASE, REJECT_REASONS, SERVICES, STATUS_NAMES,
    TOPIC_JOG_COMMAND, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_POSE_COMMAND, TOPIC_STATUS,
    TOPIC_TWIST_COMMAND, JointJogCommand, JointRates, JointState, LatencySummary, PoseCommand,
    Frame, ObstacleKind, PairKind, RejectReason, ServoStatus, Status, TwistCommand, service_name,
    MAX_OBSTACLE_ENTRIES, OBSTACLE_BOX, OBSTACLE_CAPSULE, OBSTACLE_HALFSPACE, OBSTACLE_KINDS,
    OBSTACLE_NONE, OBSTACLE_SPHERE, TOPIC_OBSTACLES, ObstacleEntry, ObstacleTable,
    WAKE_STATE_AS_CONFIGURED, WAKE_STATE_AS_TRIGGERED, WAKE_STATES,
    RECORDER_OFF, RECORDER_BLACK_BOX, RECORDER_FILES, RECORDER_STATES,
)
from .wire import PAYLOAD_TYPES, WIRE_ENCODING, from_wire, to_wire, version_attachment, wire_encoding

__all__ = [
    "CONTRACT_VERSION", "MAX_JOINTS", "FRAME_BASE", "FRAME_TOOL", "FLAG_FINAL", "STATUS_NAMES",
    "REJECT_REASONS", "CHANNELS", "MODES", "SERVICES", "TOPIC_JOINT_STATE", "TOPIC_TWIST_COMMAND",
    "TOPIC_JOG_COMMAND", "TOPIC_POSE_COMMAND", "TOPIC_JOINT_RATES", "TOPIC_STATUS", "POSE_FRAME_BASE",
    "JointState", "TwistCommand", "JointJogCommand", "PoseCommand", "JointRates", "LatencySummary",
    "ServoStatus", "Client", "service_name", "LATENCY_NAMES", "WIRE_ENCODING", "wire_encoding",
    "to_wire", "from_wire", "version_attachment", "PAYLOAD_TYPES", "EVENT_ID_MAX_VALUE", "Status",
    "RejectReason", "PairKind", "Frame", "ObstacleKind", "MIN_DISTANCE_NONE", "WAKE_STATE_AS_CONFIGURED",
    "WAKE_STATE_AS_TRIGGERED", "WAKE_STATES", "MAX_OBSTACLE_ENTRIES", "OBSTACLE_NONE",
    "OBSTACLE_SPHERE", "OBSTACLE_CAPSULE", "OBSTACLE_BOX", "OBSTACLE_HALFSPACE", "OBSTACLE_KINDS",
    "TOPIC_OBSTACLES", "ObstacleEntry", "ObstacleTable", "sphere", "capsule", "box", "halfspace",
    "RECORDER_OFF", "RECORDER_BLACK_BOX", "RECORDER_FILES", "RECORDER_STATES",
]
