"""Python client for servoloop, on the official iceoryx2 binding (iceoryx2==0.10.0).

The ctypes structures below are the IPC contract of docs/ipc-contract.md, field for field;
`tests/test_client.py` checks them against the layout the Rust side prints
(`servoloop contract --json`). Units: SI, angles in rad, stamps CLOCK_MONOTONIC ns
(`time.monotonic_ns()`).
"""

from __future__ import annotations

import ctypes
import time
from typing import Optional, Sequence

import iceoryx2 as iox2

__all__ = [
    "CONTRACT_VERSION", "MAX_JOINTS", "FRAME_BASE", "FRAME_TOOL", "FLAG_FINAL", "STATUS_NAMES",
    "REJECT_REASONS", "CHANNELS", "MODES", "SERVICES", "TOPIC_JOINT_STATE", "TOPIC_TWIST_COMMAND",
    "TOPIC_JOG_COMMAND", "TOPIC_POSE_COMMAND", "TOPIC_JOINT_RATES", "TOPIC_STATUS", "POSE_FRAME_BASE",
    "JointState", "TwistCommand", "JointJogCommand", "PoseCommand", "JointRates", "LatencySummary",
    "ServoStatus", "Client", "service_name", "LATENCY_NAMES", "WIRE_ENCODING", "wire_encoding",
    "to_wire", "from_wire", "version_attachment", "PAYLOAD_TYPES", "EVENT_ID_MAX_VALUE",
]

# The contract's names and codes, mirrored from the Rust side's one table
# (`servoloop contract --json`); tests/test_client.py compares every entry against it.
CONTRACT_VERSION = 5
MAX_JOINTS = 8
FRAME_BASE = 0
FRAME_TOOL = 1
FLAG_FINAL = 1 << 31
# The event services carry only the default event id 0: whoever creates one gives it one
# counter, so each wait drains one instead of iceoryx2's default 256.
EVENT_ID_MAX_VALUE = 0
# PoseCommand.frame (version 4): base frame only.
POSE_FRAME_BASE = 0
STATUS_NAMES = {
    0: "OK", 1: "DAMPED", 2: "SCALED", 3: "JOINT_LIMIT", 4: "COMMAND_TIMEOUT",
    5: "STALE_JOINT_STATE", 6: "INVALID_INPUT", 7: "NO_COMMAND", 8: "SOURCE_CONFLICT",
    9: "ARRIVED", 10: "RAMPING",
}
TOPIC_JOINT_STATE = "joint_state"
TOPIC_TWIST_COMMAND = "twist_command"
TOPIC_JOG_COMMAND = "jog_command"
TOPIC_POSE_COMMAND = "pose_command"
TOPIC_JOINT_RATES = "joint_rates"
TOPIC_STATUS = "status"
# ServoStatus.last_reject_reason (0 = none yet).
REJECT_REASONS = {
    1: "NON_FINITE", 2: "WRONG_DOF", 3: "OUT_OF_RANGE", 4: "FUTURE_STAMP", 5: "BAD_FRAME",
    6: "BAD_QUATERNION", 7: "UNREACHABLE", 8: "NON_FINITE_JACOBIAN",
}
# ServoStatus.last_reject_channel -> the topic the message came on.
CHANNELS = {1: TOPIC_JOINT_STATE, 2: TOPIC_TWIST_COMMAND, 3: TOPIC_JOG_COMMAND, 4: TOPIC_POSE_COMMAND}
# ServoStatus.mode.
MODES = {0: "clocked", 1: "triggered", 2: "polling", 3: "predictive"}
# ServoStatus.latency, in index order (version 3: six entries).
LATENCY_NAMES = ["wake", "compute", "tick", "input_age", "prediction_error", "spin"]

_u32, _u64, _f64 = ctypes.c_uint32, ctypes.c_uint64, ctypes.c_double
_joints = _f64 * MAX_JOINTS


class JointState(ctypes.Structure):
    """Measured joint positions (rad) and velocities (rad/s), from the controller."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("dof", _u32), ("reserved", _u32),
                ("position", _joints), ("velocity", _joints)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::JointState"


class TwistCommand(ctypes.Structure):
    """Tool-point twist: linear (m/s) and angular (rad/s), axes of `frame` (0 base, 1 tool)."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("frame", _u32), ("reserved", _u32),
                ("linear", _f64 * 3), ("angular", _f64 * 3)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::TwistCommand"


class JointJogCommand(ctypes.Structure):
    """Joint rates (rad/s)."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("dof", _u32), ("reserved", _u32),
                ("velocity", _joints)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::JointJogCommand"


class PoseCommand(ctypes.Structure):
    """Target tool pose (version 4): position (m) and orientation, a unit quaternion x, y, z, w,
    both in the base frame (`frame` 0). Keep publishing it: it times out like a twist."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("frame", _u32), ("reserved", _u32),
                ("position", _f64 * 3), ("orientation", _f64 * 4)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::PoseCommand"


class JointRates(ctypes.Structure):
    """The daemon's joint-rate commands (rad/s) and what it knows about them."""

    _fields_ = [("seq", _u64), ("stamp_ns", _u64), ("joint_state_seq", _u64),
                ("joint_state_stamp_ns", _u64), ("command_seq", _u64), ("dof", _u32),
                ("status", _u32), ("flags", _u32), ("reserved", _u32), ("velocity", _joints),
                ("sigma_min", _f64), ("damping", _f64), ("scale", _f64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::JointRates"


class LatencySummary(ctypes.Structure):
    _fields_ = [("count", _u64), ("p50_ns", _u64), ("p99_ns", _u64), ("p999_ns", _u64),
                ("max_ns", _u64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::LatencySummary"


class ServoStatus(ctypes.Structure):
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
                ("solve_failures", _u64)]

    @staticmethod
    def type_name() -> str:
        return "servoloop::ServoStatus"


# topic -> (payload type, has an event service of the same name).
SERVICES = {
    TOPIC_JOINT_STATE: (JointState, True),
    TOPIC_TWIST_COMMAND: (TwistCommand, False),
    TOPIC_JOG_COMMAND: (JointJogCommand, False),
    TOPIC_POSE_COMMAND: (PoseCommand, False),
    TOPIC_JOINT_RATES: (JointRates, True),
    TOPIC_STATUS: (ServoStatus, False),
}


def service_name(robot: str, topic: str) -> str:
    return f"servoloop/{robot}/{topic}"


# Off the host (the Zenoh bridge, docs/ipc-contract.md): a payload is its shared-memory
# bytes, encoded "application/octet-stream;<type name>", with the contract version as the
# attachment (4 bytes, u32 little-endian). No Zenoh import here: these are plain bytes.
WIRE_ENCODING = "application/octet-stream"
PAYLOAD_TYPES = {cls.type_name(): cls for cls, _ in SERVICES.values()}


def wire_encoding(cls) -> str:
    """The Zenoh encoding of payload type `cls`."""
    return f"{WIRE_ENCODING};{cls.type_name()}"


def version_attachment() -> bytes:
    return CONTRACT_VERSION.to_bytes(4, "little")


def to_wire(value) -> bytes:
    return bytes(value)


def from_wire(cls, data: bytes, encoding: Optional[str] = None, attachment: Optional[bytes] = None):
    """A payload of type `cls` from its wire bytes; ValueError when the size, the encoding
    (if given) or the contract version (if given) is not `cls`'s."""
    if len(data) != ctypes.sizeof(cls):
        raise ValueError(f"{cls.type_name()}: {len(data)} bytes, expected {ctypes.sizeof(cls)}")
    if encoding is not None and encoding != wire_encoding(cls):
        raise ValueError(f"encoding {encoding!r}, expected {wire_encoding(cls)!r}")
    if attachment is not None and attachment != version_attachment():
        raise ValueError(f"contract version {int.from_bytes(attachment[:4], 'little')}, expected {CONTRACT_VERSION}")
    return cls.from_buffer_copy(data)


def _copy(sample, cls):
    """Copies a received payload out of shared memory (the sample is released after)."""
    return cls.from_buffer_copy(bytes(sample.payload().contents))


class Client:
    """One robot's services, as a command source, a controller stand-in or a monitor.

    Services are opened or created with the contract's latest-value QoS
    (history 1, buffer 1, safe overflow), exactly as the daemon does.
    """

    def __init__(self, robot: str = "irb1400", iceoryx_prefix: Optional[str] = None,
                 node_name: str = "servoloop-python"):
        cfg = iox2.config.default()
        if iceoryx_prefix is not None:
            cfg.global_cfg.prefix = iox2.FileName.new(iceoryx_prefix)
        self.robot = robot
        self.node = (iox2.NodeBuilder.new().name(iox2.NodeName.new(node_name)).config(cfg)
                     .create(iox2.ServiceType.Ipc))
        self._seq = {"twist": 0, "jog": 0, "pose": 0, "state": 0}
        self._ports = {}

    def _service(self, topic: str, cls):
        return (self.node.service_builder(iox2.ServiceName.new(service_name(self.robot, topic)))
                .publish_subscribe(cls).history_size(1).subscriber_max_buffer_size(1)
                .enable_safe_overflow(True).open_or_create())

    def _event(self, topic: str):
        return (self.node.service_builder(iox2.ServiceName.new(service_name(self.robot, topic)))
                .event().event_id_max_value(EVENT_ID_MAX_VALUE).open_or_create())

    def _port(self, key, make):
        if key not in self._ports:
            self._ports[key] = make()
        return self._ports[key]

    def _publish(self, topic: str, cls, value) -> None:
        pub = self._port(("pub", topic), lambda: self._service(topic, cls).publisher_builder().create())
        sample = pub.loan_uninit()
        sample = sample.write_payload(value)
        sample.send()

    # -- command source ---------------------------------------------------------------
    def send_twist(self, linear: Sequence[float], angular: Sequence[float], frame: int = FRAME_BASE) -> int:
        """Publishes a tool-point twist (m/s, rad/s); returns its seq."""
        self._seq["twist"] += 1
        msg = TwistCommand(seq=self._seq["twist"], stamp_ns=time.monotonic_ns(), frame=frame)
        msg.linear[:] = [float(v) for v in linear]
        msg.angular[:] = [float(v) for v in angular]
        self._publish(TOPIC_TWIST_COMMAND, TwistCommand, msg)
        return msg.seq

    def send_jog(self, velocity: Sequence[float]) -> int:
        """Publishes joint rates (rad/s), one per joint; returns its seq."""
        self._seq["jog"] += 1
        msg = JointJogCommand(seq=self._seq["jog"], stamp_ns=time.monotonic_ns(), dof=len(velocity))
        msg.velocity[: len(velocity)] = [float(v) for v in velocity]
        self._publish(TOPIC_JOG_COMMAND, JointJogCommand, msg)
        return msg.seq

    def send_pose(self, position: Sequence[float], orientation: Sequence[float]) -> int:
        """Publishes a target tool pose: position (m) and a unit quaternion (x, y, z, w), base
        frame; returns its seq. Publish it repeatedly (e.g. at the camera's rate): a target
        older than the daemon's command timeout stops the motion."""
        self._seq["pose"] += 1
        msg = PoseCommand(seq=self._seq["pose"], stamp_ns=time.monotonic_ns(), frame=POSE_FRAME_BASE)
        msg.position[:] = [float(v) for v in position]
        msg.orientation[:] = [float(v) for v in orientation]
        self._publish(TOPIC_POSE_COMMAND, PoseCommand, msg)
        return msg.seq

    # -- controller stand-in ----------------------------------------------------------
    def publish_joint_state(self, position: Sequence[float], velocity: Optional[Sequence[float]] = None,
                            notify: bool = True) -> int:
        """Publishes measured joints (rad, rad/s) and notifies the joint_state event."""
        self._seq["state"] += 1
        msg = JointState(seq=self._seq["state"], stamp_ns=time.monotonic_ns(), dof=len(position))
        msg.position[: len(position)] = [float(v) for v in position]
        if velocity is not None:
            msg.velocity[: len(velocity)] = [float(v) for v in velocity]
        self._publish(TOPIC_JOINT_STATE, JointState, msg)
        if notify:
            self._port(("notifier", TOPIC_JOINT_STATE), lambda: self._event(TOPIC_JOINT_STATE).notifier_builder().create()).notify()
        return msg.seq

    # -- monitor ----------------------------------------------------------------------
    def _newest(self, topic: str, cls):
        sub = self._port(("sub", topic), lambda: self._service(topic, cls).subscriber_builder().create())
        newest = None
        while True:
            sample = sub.receive()
            if sample is None:
                return newest
            newest = _copy(sample, cls)

    def latest_rates(self) -> Optional[JointRates]:
        """The newest JointRates received since the last call, or None."""
        return self._newest(TOPIC_JOINT_RATES, JointRates)

    def latest_joint_state(self) -> Optional[JointState]:
        """The newest joint state (a monitor's view of the controller or simulator)."""
        return self._newest(TOPIC_JOINT_STATE, JointState)

    def latest_status(self) -> Optional[ServoStatus]:
        return self._newest(TOPIC_STATUS, ServoStatus)

    def wait_for_answer(self, joint_state_seq: int, timeout_s: float,
                        spin_s: float = 0.0) -> Optional[JointRates]:
        """The newest JointRates once one answers joint state `joint_state_seq` (or a later
        one), or None after `timeout_s`. Busy-polls the rates buffer for up to `spin_s`
        first (a core busy meanwhile), then blocks on the joint_rates event: spinning skips
        the event wake-up of the return leg. Python's own overhead is several
        microseconds per poll, so a Python controller gains less than a Rust one
        (`ipc::AnswerWait`). The event wait after the spin is the binding's `timed_wait`,
        whose timeout is whole scheduler ticks (8 ms on a CONFIG_HZ=250 kernel): a
        notification ends it at once, but a `timeout_s` under that lasts that long."""
        sub = self._port(("sub", TOPIC_JOINT_RATES),
                         lambda: self._service(TOPIC_JOINT_RATES, JointRates).subscriber_builder().create())
        start = time.monotonic_ns()
        end = start + int(timeout_s * 1e9)
        spin_end = min(end, start + int(spin_s * 1e9))
        while True:
            now = time.monotonic_ns()
            if now < spin_end:
                if not sub.has_samples():
                    continue
            elif now < end:
                self.wait_for_rates((end - now) / 1e9)
            newest = self.latest_rates()
            if newest is not None and newest.joint_state_seq >= joint_state_seq:
                return newest
            if time.monotonic_ns() >= end:
                return None

    def wait_for_rates(self, timeout_s: float) -> bool:
        """Waits for the joint_rates event; True if one arrived within `timeout_s`. The
        timeout is whole scheduler ticks (the binding's `timed_wait`: 8 ms on a
        CONFIG_HZ=250 kernel); a notification ends the wait at once."""
        listener = self._port(("listener", TOPIC_JOINT_RATES),
                              lambda: self._event(TOPIC_JOINT_RATES).listener_builder().create())
        events = listener.timed_wait(iox2.Duration.from_micros(int(timeout_s * 1e6)))
        return bool(events)
