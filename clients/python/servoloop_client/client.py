"""The client: one robot's services as a command source, a controller stand-in or a
monitor, on the official iceoryx2 binding."""

from __future__ import annotations

import time
from typing import Any, Callable, Dict, Optional, Sequence, Type, TypeVar

import iceoryx2 as iox2  # type: ignore[import-untyped]  # the binding ships no type hints

from .contract import (
    EVENT_ID_MAX_VALUE, FRAME_BASE, MAX_OBSTACLE_ENTRIES, OBSTACLE_BOX, OBSTACLE_CAPSULE,
    OBSTACLE_HALFSPACE, OBSTACLE_SPHERE, POSE_FRAME_BASE, TOPIC_JOG_COMMAND, TOPIC_JOINT_RATES,
    TOPIC_JOINT_STATE, TOPIC_OBSTACLES, TOPIC_POSE_COMMAND, TOPIC_STATUS, TOPIC_TWIST_COMMAND,
    JointJogCommand, JointRates, JointState, ObstacleEntry, ObstacleTable, Payload, PoseCommand,
    ServoStatus, TwistCommand, service_name,
)

T = TypeVar("T", bound=Payload)

def _copy(sample: Any, cls: Type[T]) -> T:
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
        self._seq: Dict[str, int] = {"twist": 0, "jog": 0, "pose": 0, "state": 0, "obstacles": 0}
        self._ports: Dict[Any, Any] = {}

    def close(self) -> None:
        """Drops every port and the node (its iceoryx2 resources go with it)."""
        self._ports.clear()
        self.node = None

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _service(self, topic: str, cls: Any) -> Any:
        return (self.node.service_builder(iox2.ServiceName.new(service_name(self.robot, topic)))
                .publish_subscribe(cls).history_size(1).subscriber_max_buffer_size(1)
                .enable_safe_overflow(True).open_or_create())

    def _event(self, topic: str) -> Any:
        return (self.node.service_builder(iox2.ServiceName.new(service_name(self.robot, topic)))
                .event().event_id_max_value(EVENT_ID_MAX_VALUE).open_or_create())

    def _port(self, key: Any, make: Callable[[], Any]) -> Any:
        if key not in self._ports:
            self._ports[key] = make()
        return self._ports[key]

    def _publish(self, topic: str, cls: Any, value: Any) -> None:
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
        return int(msg.seq)

    def send_jog(self, velocity: Sequence[float]) -> int:
        """Publishes joint rates (rad/s), one per joint; returns its seq."""
        self._seq["jog"] += 1
        msg = JointJogCommand(seq=self._seq["jog"], stamp_ns=time.monotonic_ns(), dof=len(velocity))
        msg.velocity[: len(velocity)] = [float(v) for v in velocity]
        self._publish(TOPIC_JOG_COMMAND, JointJogCommand, msg)
        return int(msg.seq)

    def send_pose(self, position: Sequence[float], orientation: Sequence[float]) -> int:
        """Publishes a target tool pose: position (m) and a unit quaternion (x, y, z, w), base
        frame; returns its seq. Publish it repeatedly (e.g. at the camera's rate): a target
        older than the daemon's command timeout stops the motion."""
        self._seq["pose"] += 1
        msg = PoseCommand(seq=self._seq["pose"], stamp_ns=time.monotonic_ns(), frame=POSE_FRAME_BASE)
        msg.position[:] = [float(v) for v in position]
        msg.orientation[:] = [float(v) for v in orientation]
        self._publish(TOPIC_POSE_COMMAND, PoseCommand, msg)
        return int(msg.seq)

    def send_obstacles(self, entries: Sequence[ObstacleEntry]) -> int:
        """Publishes the cell's dynamic obstacles (at most MAX_OBSTACLE_ENTRIES, base frame,
        m), replacing the previous table; an empty list clears them. Build the entries with
        `sphere`, `capsule`, `box` and `halfspace` below. Returns the table's seq."""
        if len(entries) > MAX_OBSTACLE_ENTRIES:
            raise ValueError(f"at most {MAX_OBSTACLE_ENTRIES} obstacles, got {len(entries)}")
        self._seq["obstacles"] += 1
        msg = ObstacleTable(seq=self._seq["obstacles"], stamp_ns=time.monotonic_ns(), count=len(entries))
        for i, e in enumerate(entries):
            msg.entries[i] = e
        self._publish(TOPIC_OBSTACLES, ObstacleTable, msg)
        return int(msg.seq)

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
        return int(msg.seq)

    # -- monitor ----------------------------------------------------------------------
    def _newest(self, topic: str, cls: Type[T]) -> Optional[T]:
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


def _entry(kind: int, params: Sequence[float], id: int, influence: float, security: float) -> ObstacleEntry:
    e = ObstacleEntry(kind=kind, enabled=1, id=id, influence_distance=influence,
                      security_distance=security)
    e.params[: len(params)] = [float(v) for v in params]
    return e


def sphere(center: Sequence[float], radius: float, id: int = 0,
           influence: float = 0.0, security: float = 0.0) -> ObstacleEntry:
    """A sphere obstacle (m); `influence` and `security` 0: the daemon's configured ones."""
    return _entry(OBSTACLE_SPHERE, [*center, radius], id, influence, security)


def capsule(a: Sequence[float], b: Sequence[float], radius: float, id: int = 0,
            influence: float = 0.0, security: float = 0.0) -> ObstacleEntry:
    """The segment a-b swept by `radius` (m)."""
    return _entry(OBSTACLE_CAPSULE, [*a, *b, radius], id, influence, security)


def box(center: Sequence[float], size: Sequence[float], orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
        id: int = 0, influence: float = 0.0, security: float = 0.0) -> ObstacleEntry:
    """A box: centre, full extents along its own axes (m), orientation quaternion x, y, z, w."""
    return _entry(OBSTACLE_BOX, [*center, *size, *orientation], id, influence, security)


def halfspace(point: Sequence[float], normal: Sequence[float], id: int = 0,
              influence: float = 0.0, security: float = 0.0) -> ObstacleEntry:
    """Everything behind the plane through `point`; `normal` points into the free side."""
    return _entry(OBSTACLE_HALFSPACE, [*point, *normal], id, influence, security)
