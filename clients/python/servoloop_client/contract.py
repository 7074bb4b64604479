"""The IPC contract of docs/ipc-contract.md: its names, codes and payload types, field for
field as ctypes structures. `tests/test_client.py` compares every entry with what the Rust
side prints (`servoloop contract --json`). Units: SI, angles in rad, stamps
CLOCK_MONOTONIC ns (`time.monotonic_ns()`)."""

from __future__ import annotations

import ctypes
from enum import IntEnum
from typing import Dict, List, Tuple, Type

# The contract's names and codes, mirrored from the Rust side's one table
# (`servoloop contract --json`); tests/test_client.py compares every entry against it.
CONTRACT_VERSION = 10
MAX_JOINTS = 8


class Frame(IntEnum):
    """`TwistCommand.frame`: the axes a twist is expressed in."""

    BASE = 0
    TOOL = 1


FRAME_BASE = Frame.BASE
FRAME_TOOL = Frame.TOOL
FLAG_FINAL = 1 << 31
# The event services carry only the default event id 0: whoever creates one gives it one
# counter, so each wait drains one instead of iceoryx2's default 256.
EVENT_ID_MAX_VALUE = 0
# PoseCommand.frame (version 4): base frame only.
POSE_FRAME_BASE = 0
# ServoStatus.min_distance (version 6) when no pair came within the broad phase's reach.
MIN_DISTANCE_NONE = 1.0e9
# The obstacles service (version 7): entries per table, and ObstacleEntry.kind.
MAX_OBSTACLE_ENTRIES = 16


class ObstacleKind(IntEnum):
    """`ObstacleEntry.kind` (version 7), and what its `params` hold."""

    NONE = 0
    SPHERE = 1     # params: cx, cy, cz, radius
    CAPSULE = 2    # params: ax, ay, az, bx, by, bz, radius
    BOX = 3        # params: cx, cy, cz, sx, sy, sz (full extents), qx, qy, qz, qw
    HALFSPACE = 4  # params: px, py, pz, nx, ny, nz (normal into the free side)


OBSTACLE_NONE = ObstacleKind.NONE
OBSTACLE_SPHERE = ObstacleKind.SPHERE
OBSTACLE_CAPSULE = ObstacleKind.CAPSULE
OBSTACLE_BOX = ObstacleKind.BOX
OBSTACLE_HALFSPACE = ObstacleKind.HALFSPACE
OBSTACLE_KINDS: Dict[int, str] = {k.value: k.name.lower() for k in ObstacleKind}


class PairKind(IntEnum):
    """`ServoStatus.min_pair_kind` (version 6): what `min_pair_body` meets."""

    NONE = 0
    SELF = 1
    OBSTACLE = 2
    WORKSPACE = 3
    # version 7: `min_pair_other` is the entry's slot in the newest obstacle table
    DYNAMIC_OBSTACLE = 4


class Status(IntEnum):
    """`JointRates.status` and `ServoStatus.status` (docs/ipc-contract.md, "Status codes")."""

    OK = 0
    DAMPED = 1
    SCALED = 2
    JOINT_LIMIT = 3
    COMMAND_TIMEOUT = 4
    STALE_JOINT_STATE = 5
    INVALID_INPUT = 6
    NO_COMMAND = 7
    SOURCE_CONFLICT = 8
    ARRIVED = 9
    RAMPING = 10
    COLLISION_LIMITED = 11


# code -> name, as `servoloop contract --json` lists them.
STATUS_NAMES: Dict[int, str] = {s.value: s.name for s in Status}
TOPIC_JOINT_STATE = "joint_state"
TOPIC_TWIST_COMMAND = "twist_command"
TOPIC_JOG_COMMAND = "jog_command"
TOPIC_POSE_COMMAND = "pose_command"
TOPIC_JOINT_RATES = "joint_rates"
TOPIC_STATUS = "status"
TOPIC_OBSTACLES = "obstacles"


class RejectReason(IntEnum):
    """`ServoStatus.last_reject_reason` (0 = none yet; docs/ipc-contract.md, "Rejected messages")."""

    NON_FINITE = 1
    WRONG_DOF = 2
    OUT_OF_RANGE = 3
    FUTURE_STAMP = 4
    BAD_FRAME = 5
    BAD_QUATERNION = 6
    UNREACHABLE = 7
    NON_FINITE_JACOBIAN = 8
    BAD_SHAPE = 9
    OBSTACLES_REFUSED = 10


REJECT_REASONS: Dict[int, str] = {r.value: r.name for r in RejectReason}
# ServoStatus.last_reject_channel -> the topic the message came on.
CHANNELS = {1: TOPIC_JOINT_STATE, 2: TOPIC_TWIST_COMMAND, 3: TOPIC_JOG_COMMAND, 4: TOPIC_POSE_COMMAND,
            5: TOPIC_OBSTACLES}
# ServoStatus.mode.
MODES = {0: "clocked", 1: "triggered", 2: "polling", 3: "predictive"}
# ServoStatus.wake_state (contract version 8): 1 = predictive mode waiting on the event
# alone, as triggered mode, because the machine's wake-ups made the prediction not pay.
WAKE_STATE_AS_CONFIGURED = 0
WAKE_STATE_AS_TRIGGERED = 1
WAKE_STATES = {WAKE_STATE_AS_CONFIGURED: "as_configured", WAKE_STATE_AS_TRIGGERED: "as_triggered"}
# ServoStatus.recorder (contract version 9): what the flight recorder does.
RECORDER_OFF = 0
RECORDER_BLACK_BOX = 1
RECORDER_FILES = 2
RECORDER_STATES = {RECORDER_OFF: "off", RECORDER_BLACK_BOX: "black_box", RECORDER_FILES: "files"}
# ServoStatus.latency, in index order (version 3: six entries).
LATENCY_NAMES: List[str] = ["wake", "compute", "tick", "input_age", "prediction_error", "spin"]

_u32, _u64, _f64 = ctypes.c_uint32, ctypes.c_uint64, ctypes.c_double


class Payload(ctypes.Structure):
    """A contract type: a `#[repr(C)]` struct of the Rust side, named by `type_name`."""

    @staticmethod
    def type_name() -> str:
        raise NotImplementedError("each payload type names itself")
_joints = _f64 * MAX_JOINTS


class JointState(Payload):
    """Measured joint positions (rad) and velocities (rad/s), from the controller."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("dof", _u32), ("reserved", _u32),
                ("position", _joints), ("velocity", _joints)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::JointState"


class TwistCommand(Payload):
    """Tool-point twist: linear (m/s) and angular (rad/s), axes of `frame` (0 base, 1 tool)."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("frame", _u32), ("reserved", _u32),
                ("linear", _f64 * 3), ("angular", _f64 * 3)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::TwistCommand"


class JointJogCommand(Payload):
    """Joint rates (rad/s)."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("dof", _u32), ("reserved", _u32),
                ("velocity", _joints)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::JointJogCommand"


class PoseCommand(Payload):
    """Target tool pose (version 4): position (m) and orientation, a unit quaternion x, y, z, w,
    both in the base frame (`frame` 0). Keep publishing it: it times out like a twist."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("frame", _u32), ("reserved", _u32),
                ("position", _f64 * 3), ("orientation", _f64 * 4)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::PoseCommand"


class JointRates(Payload):
    """The daemon's joint-rate commands (rad/s) and what it knows about them."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("joint_state_seq", _u64),
                ("joint_state_stamp_ns", _u64), ("command_seq", _u64), ("dof", _u32),
                ("status", _u32), ("flags", _u32), ("reserved", _u32), ("velocity", _joints),
                ("sigma_min", _f64), ("damping", _f64), ("scale", _f64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::JointRates"


class LatencySummary(Payload):
    _fields_ = [("count", _u64), ("p50_ns", _u64), ("p99_ns", _u64), ("p999_ns", _u64),
                ("max_ns", _u64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::LatencySummary"


class ServoStatus(Payload):
    """Telemetry, every 20 ms: counters and latency percentiles."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("contract_version", _u32), ("status", _u32),
                ("flags", _u32), ("dof", _u32), ("mode", _u32), ("last_reject_reason", _u32),
                ("last_reject_channel", _u32), ("reserved", _u32), ("rate_hz", _f64),
                ("ticks", _u64), ("missed_periods", _u64), ("rejected_joint_state", _u64),
                ("rejected_twist", _u64), ("rejected_jog", _u64), ("status_changes", _u64),
                ("publisher_restarts", _u64), ("last_joint_state_seq", _u64),
                ("last_command_seq", _u64), ("sigma_min", _f64), ("damping", _f64),
                ("scale", _f64), ("latency", LatencySummary * 6),
                # contract version 2
                ("rejected_foreign_source", _u64), ("source_takeovers", _u64),
                ("send_failures", _u64), ("notify_failures", _u64), ("receive_failures", _u64),
                # contract version 3
                ("joint_state_period", _f64), ("clock_drift_ppm", _f64),
                ("arrivals_on_time", _u64), ("arrivals_early", _u64), ("arrivals_late", _u64),
                ("phase_lock", _u32), ("reserved2", _u32),
                # contract version 4
                ("rejected_pose", _u64), ("hard_stops", _u64),
                ("pose_error_linear", _f64), ("pose_error_angular", _f64),
                # contract version 5
                ("histogram_write_failures", _u64), ("coalesced_ticks", _u64),
                ("solve_failures", _u64),
                # contract version 6
                ("min_distance", _f64), ("min_pair_kind", _u32), ("min_pair_body", _u32),
                ("min_pair_other", _u32), ("reserved3", _u32),
                ("collision_limited_ticks", _u64), ("tool_speed_limited_ticks", _u64),
                # contract version 7
                ("obstacle_tables", _u64), ("rejected_obstacles", _u64),
                ("obstacle_table_seq", _u64), ("dynamic_obstacles", _u32), ("reserved4", _u32),
                # contract version 8
                ("samples_answered", _u64), ("samples_answered_late", _u64),
                ("samples_skipped", _u64), ("wake_fallbacks", _u64),
                ("wake_state", _u32), ("reserved5", _u32),
                # contract version 9
                ("records_dropped", _u64), ("record_write_failures", _u64),
                ("recorder", _u32), ("reserved6", _u32),
                # contract version 10: the command-to-motion lag estimate (s; -1: none)
                ("lag", _f64), ("lag_dead_time", _f64), ("lag_time_constant", _f64),
                ("lag_confidence", _f64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::ServoStatus"


class ObstacleEntry(Payload):
    """One obstacle of a table (version 7), base frame, m: `kind` an OBSTACLE_* code, `params`
    as its comment says, `enabled` 1 (0: kept but not checked), `id` the publisher's own
    code; `influence_distance` and `security_distance` both 0 for the configured ones."""

    _fields_ = [("kind", _u32), ("enabled", _u32), ("id", _u32), ("reserved", _u32),
                ("params", _f64 * 10), ("influence_distance", _f64), ("security_distance", _f64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::ObstacleEntry"


class ObstacleTable(Payload):
    """The cell's dynamic obstacles (version 7): `count` entries; the newest table replaces
    the previous one. A table does not time out; an empty one clears the obstacles."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("count", _u32), ("reserved", _u32),
                ("entries", ObstacleEntry * MAX_OBSTACLE_ENTRIES)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::ObstacleTable"


# topic -> (payload type, has an event service of the same name).
SERVICES: Dict[str, Tuple[Type[Payload], bool]] = {
    TOPIC_JOINT_STATE: (JointState, True),
    TOPIC_TWIST_COMMAND: (TwistCommand, False),
    TOPIC_JOG_COMMAND: (JointJogCommand, False),
    TOPIC_POSE_COMMAND: (PoseCommand, False),
    TOPIC_OBSTACLES: (ObstacleTable, False),
    TOPIC_JOINT_RATES: (JointRates, True),
    TOPIC_STATUS: (ServoStatus, False),
}


def service_name(robot: str, topic: str) -> str:
    return f"servoloop/{robot}/{topic}"
