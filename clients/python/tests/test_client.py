"""The Python client against a real `servoloop run` daemon on its own iceoryx2 prefix."""

import ctypes
import functools
import importlib.metadata
import json
import math
import os
import pathlib
import re
import subprocess
import sys
import time
import tomllib

import numpy as np

import servoloop_client as sc
from conftest import ROOT, servoloop_bin, start, stop

HOME = [0.3, 0.2, -0.3, 0.4, 0.9, 0.2]


@functools.cache
def irb1400_dh():
    """The DH rows of config/irb1400.toml, read once."""
    return tomllib.loads((ROOT / "config" / "irb1400.toml").read_text())["joints"]


def dh_jacobian(q):
    """Geometric Jacobian of the tool point from the DH table in config/irb1400.toml, written
    independently of the Rust code: T_i = Rz(q + offset) Tz(d) Tx(a) Rx(alpha)."""
    T = np.eye(4)
    origins, axes = [T[:3, 3].copy()], [T[:3, 2].copy()]
    for qi, j in zip(q, irb1400_dh()):
        th, a, al, d = qi + j["theta_offset"], j["a"], j["alpha"], j["d"]
        A = np.array([
            [math.cos(th), -math.sin(th) * math.cos(al), math.sin(th) * math.sin(al), a * math.cos(th)],
            [math.sin(th), math.cos(th) * math.cos(al), -math.cos(th) * math.sin(al), a * math.sin(th)],
            [0.0, math.sin(al), math.cos(al), d],
            [0.0, 0.0, 0.0, 1.0],
        ])
        T = T @ A
        origins.append(T[:3, 3].copy())
        axes.append(T[:3, 2].copy())
    p = T[:3, 3]
    J = np.zeros((6, len(q)))
    for i in range(len(q)):
        J[:3, i] = np.cross(axes[i], p - origins[i])
        J[3:, i] = axes[i]
    return J


def pump(client, until, timeout=10.0, each=None):
    """Publishes the joint state every ms (as a controller would) until `until(rates,
    status)` holds for the newest messages."""
    rates = status = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        client.publish_joint_state(HOME)
        if each:
            each()
        r, s = client.latest_rates(), client.latest_status()
        rates, status = r or rates, s or status
        if rates is not None and until(rates, status):
            return rates, status
        time.sleep(0.001)
    raise AssertionError(f"timed out; last rates status {getattr(rates, 'status', None)}")


def contract_dump():
    return json.loads(subprocess.check_output([servoloop_bin(), "contract", "--json"]))


def test_iceoryx2_versions_match():
    """The daemon reports the iceoryx2 it was compiled with (the version iceoryx2 stamps
    into every service); the binding installed here must be the same, or opening any
    service fails with VersionMismatch."""
    assert contract_dump()["iceoryx2_version"] == importlib.metadata.version("iceoryx2")


def test_names_and_codes_match_the_rust_table():
    dump = contract_dump()
    assert dump["contract_version"] == sc.CONTRACT_VERSION
    assert dump["max_joints"] == sc.MAX_JOINTS
    assert dump["flag_final"] == sc.FLAG_FINAL
    assert dump["event_id_max_value"] == sc.EVENT_ID_MAX_VALUE
    assert {f["name"]: f["code"] for f in dump["frames"]} == {"base": sc.FRAME_BASE, "tool": sc.FRAME_TOOL}
    assert {f["code"]: f["name"] for f in dump["frames"]} == {k.value: k.name.lower() for k in sc.Frame}
    assert {f["name"]: f["code"] for f in dump["pose_frames"]} == {"base": sc.POSE_FRAME_BASE}
    assert {s["code"]: s["name"] for s in dump["statuses"]} == sc.STATUS_NAMES
    for s in dump["statuses"]:
        assert s["flag"] == (0 if s["code"] == 0 else 1 << s["code"]), s
    assert {r["code"]: r["name"] for r in dump["reject_reasons"]} == sc.REJECT_REASONS
    # The IntEnums are the same table: a status code from the wire is a `Status`.
    assert {s["code"]: sc.Status(s["code"]).name for s in dump["statuses"]} == sc.STATUS_NAMES
    assert {r["code"]: sc.RejectReason(r["code"]).name for r in dump["reject_reasons"]} == sc.REJECT_REASONS
    assert {c["code"]: c["topic"] for c in dump["channels"]} == sc.CHANNELS
    assert {m["code"]: m["name"] for m in dump["modes"]} == sc.MODES
    assert dump["latency"] == sc.LATENCY_NAMES
    assert {k["code"]: k["name"] for k in dump["pair_kinds"]} == {k.value: k.name.lower() for k in sc.PairKind}
    assert dump["min_distance_none"] == sc.MIN_DISTANCE_NONE
    assert dump["max_obstacle_entries"] == sc.MAX_OBSTACLE_ENTRIES
    assert {k["code"]: k["name"] for k in dump["obstacle_kinds"]} == sc.OBSTACLE_KINDS
    assert {k["code"]: sc.ObstacleKind(k["code"]).name.lower() for k in dump["obstacle_kinds"]} == sc.OBSTACLE_KINDS
    assert {k["code"]: k["name"] for k in dump["wake_states"]} == sc.WAKE_STATES
    assert {k["code"]: k["name"] for k in dump["recorder_states"]} == sc.RECORDER_STATES
    services = {s["topic"]: (s["type_name"], s["has_event"]) for s in dump["services"]}
    assert services == {t: (cls.type_name(), ev) for t, (cls, ev) in sc.SERVICES.items()}
    for s in dump["services"]:
        assert s["name"] == sc.service_name("irb1400", s["topic"])


def test_python_floor_matches_what_the_code_needs():
    """pyproject's requires-python is the larger of what the client's code needs (vermin's
    static analysis) and what its one dependency, the iceoryx2 wheel, declares."""
    pyproject = tomllib.loads((ROOT / "clients" / "python" / "pyproject.toml").read_text())
    floor = pyproject["project"]["requires-python"]
    out = subprocess.run(
        [str(pathlib.Path(sys.executable).with_name("vermin")), "--no-tips", str(ROOT / "clients" / "python" / "servoloop_client")],
        capture_output=True, text=True, check=True)
    code_needs = re.search(r"Minimum required versions: ([0-9.]+)", out.stdout)
    assert code_needs, out.stdout
    dep = importlib.metadata.metadata("iceoryx2")["Requires-Python"]
    dep_floor = re.search(r">=\s*([0-9.]+)", dep).group(1)
    version = lambda v: tuple(int(x) for x in v.split("."))
    needed = max(version(code_needs.group(1)), version(dep_floor))
    assert floor == ">=" + ".".join(map(str, needed)), (floor, code_needs.group(1), dep)


def test_layout_matches_the_rust_side():
    dump = contract_dump()
    classes = {c.type_name(): c for c in
               (sc.JointState, sc.TwistCommand, sc.JointJogCommand, sc.PoseCommand, sc.JointRates,
                sc.LatencySummary, sc.ServoStatus, sc.ObstacleEntry, sc.ObstacleTable)}
    assert set(classes) == {t["type_name"] for t in dump["types"]}
    for t in dump["types"]:
        cls = classes[t["type_name"]]
        assert ctypes.sizeof(cls) == t["size"], t["type_name"]
        assert ctypes.alignment(cls) == t["align"], t["type_name"]
        assert [f[0] for f in cls._fields_] == [f["name"] for f in t["fields"]], t["type_name"]
        for f in t["fields"]:
            assert getattr(cls, f["name"]).offset == f["offset"], (t["type_name"], f["name"])
            assert getattr(cls, f["name"]).size == f["size"], (t["type_name"], f["name"])


def test_event_services_the_client_creates_carry_one_event_id(prefix):
    """A controller that starts before the daemon creates the event services: with one
    event counter (EVENT_ID_MAX_VALUE), as the daemon would, so every wait drains one."""
    client = sc.Client(iceoryx_prefix=prefix)
    for topic in (sc.TOPIC_JOINT_STATE, sc.TOPIC_JOINT_RATES):
        assert client._event(topic).static_config.event_id_max_value == sc.EVENT_ID_MAX_VALUE == 0


def test_twist_gives_rates_that_reproduce_it(daemon, prefix):
    client = sc.Client(iceoryx_prefix=prefix)
    v = [0.05, 0.02, -0.03, 0.1, 0.0, 0.05]
    seq = [0]

    def send():
        seq[0] = client.send_twist(v[:3], v[3:])

    rates, _ = pump(client, lambda r, s: r.command_seq >= 1 and r.status == 0 and r.flags == 0, each=send)
    qdot = np.array(rates.velocity[:6])
    residual = np.linalg.norm(dh_jacobian(HOME) @ qdot - np.array(v))
    # Away from singularities the damped solve is exact (undamped, 1e-9 in the Rust tests);
    # the independent numpy Jacobian agrees with the Rust one to ~1e-15.
    assert residual < 1e-9, residual
    assert rates.dof == 6 and rates.damping == 0.0 and rates.sigma_min > 0.05


def test_nan_twist_is_rejected_and_counted(daemon, prefix):
    client = sc.Client(iceoryx_prefix=prefix)
    last_good = [0]

    def good():
        last_good[0] = client.send_twist([0.02, 0, 0], [0, 0, 0])

    before, _ = pump(client, lambda r, s: r.status == 0 and r.command_seq >= 1, each=good)
    bad = lambda: client.send_twist([float("nan"), 0, 0], [0, 0, 0])
    rates, status = pump(client, lambda r, s: s is not None and s.rejected_twist >= 3
                         and sc.STATUS_NAMES[r.status] == "INVALID_INPUT", each=bad)
    # The last good twist the daemon took stays in force, at the same rates: the one
    # `before` answered, or the one sent after it (the pump sends before it reads) unless
    # the first bad one overwrote it in the latest-value buffer before a tick took it.
    assert rates.command_seq in (before.command_seq, last_good[0]), "the last good command stays in force"
    assert np.allclose(rates.velocity[:6], before.velocity[:6], atol=1e-12)
    assert status.last_reject_channel == 2 and status.last_reject_reason == 1


def test_an_obstacle_table_from_python_is_taken_rejected_and_cleared(daemon, prefix):
    """The obstacles service (version 7) from the Python client: a slab under the default
    robot's tool makes a downward twist COLLISION_LIMITED, a table with a NaN is rejected
    and counted (the slab stays), and an empty table clears it."""
    client = sc.Client(iceoryx_prefix=prefix)
    down = lambda: client.send_twist([0.0, 0.0, -0.2], [0.0, 0.0, 0.0])
    # The tool point at HOME from the independent DH forward kinematics.
    (x, y, z), _ = dh_pose(HOME)
    slab = sc.box([x, y, z - 0.1], [0.2, 0.2, 0.1], id=7)
    vz = lambda r: (dh_jacobian(HOME) @ np.array(r.velocity[:6]))[2]
    limited = 1 << sc.Status.COLLISION_LIMITED

    def with_slab():
        down()
        client.send_obstacles([slab])

    _, status = pump(client, lambda r, s: r.flags & limited and vz(r) > -0.02 and s is not None
                     and s.dynamic_obstacles == 1 and s.min_pair_kind == sc.PairKind.DYNAMIC_OBSTACLE
                     and s.min_pair_other == 0, each=with_slab)
    assert status.obstacle_tables >= 1 and status.contract_version == sc.CONTRACT_VERSION == 10
    bad = sc.sphere([x, y, z], float("nan"))
    client.send_obstacles([slab, bad])
    _, status = pump(client, lambda r, s: s is not None and s.rejected_obstacles == 1, each=down)
    assert status.last_reject_channel == 5 and status.last_reject_reason == sc.RejectReason.NON_FINITE
    assert status.dynamic_obstacles == 1, "the rejected table changed nothing"
    client.send_obstacles([])
    pump(client, lambda r, s: vz(r) < -0.19 and s is not None and s.dynamic_obstacles == 0, each=down)


def test_jog_and_waiting_for_the_rates_event(daemon, prefix):
    client = sc.Client(iceoryx_prefix=prefix)
    jog = [0.1, 0.0, 0.0, 0.0, 0.0, -0.2]
    pump(client, lambda r, s: abs(r.velocity[0] - 0.1) < 1e-12 and r.flags == 0, each=lambda: client.send_jog(jog))
    client.publish_joint_state(HOME)
    assert client.wait_for_rates(1.0), "the daemon notifies joint_rates every tick"


def test_a_predictive_daemon_answers_each_joint_state_and_the_answer_wait_gets_it(prefix):
    """Contract version 3: a daemon in predictive mode reports mode 3 and answers every
    joint state of a 500 Hz controller stand-in; `wait_for_answer` (spin, then event)
    returns the rates naming that sample. No timing is asserted: the answer must come
    within the 0.5 s timeout, far beyond any latency."""
    proc = subprocess.Popen(
        [servoloop_bin(), "run", "--iceoryx-prefix", prefix, "--summary-interval", "0",
         "--mode", "predictive"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "RUST_LOG": "warn"},
    )
    try:
        time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read().decode()
        client = sc.Client(iceoryx_prefix=prefix)
        answered = 0
        for _ in range(200):
            seq = client.publish_joint_state(HOME)
            rates = client.wait_for_answer(seq, timeout_s=0.5, spin_s=0.0002)
            assert rates is not None, f"no answer to joint state {seq}"
            assert rates.joint_state_seq == seq
            answered += 1
            time.sleep(0.002)
        status = None
        deadline = time.time() + 2
        while status is None and time.time() < deadline:
            status = client.latest_status()
            time.sleep(0.02)
        assert status is not None and status.contract_version == sc.CONTRACT_VERSION
        assert sc.MODES[status.mode] == "predictive"
        assert answered == 200
        # The period was learned from the samples (2 ms sleep plus the round trip).
        assert 0.0015 < status.joint_state_period < 0.01, status.joint_state_period
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def dh_pose(q):
    """Tool pose (position, rotation matrix) from the DH table, numpy, independent of Rust."""
    cfg = tomllib.loads((ROOT / "config" / "irb1400.toml").read_text())
    T = np.eye(4)
    for qi, j in zip(q, cfg["joints"]):
        th, a, al, d = qi + j["theta_offset"], j["a"], j["alpha"], j["d"]
        T = T @ np.array([
            [math.cos(th), -math.sin(th) * math.cos(al), math.sin(th) * math.sin(al), a * math.cos(th)],
            [math.sin(th), math.cos(th) * math.cos(al), -math.cos(th) * math.sin(al), a * math.sin(th)],
            [0.0, math.sin(al), math.cos(al), d],
            [0.0, 0.0, 0.0, 1.0],
        ])
    return T[:3, 3].copy(), T[:3, :3].copy()


def quat_from_matrix(R):
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, w branch)."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = (R[2, 1] - R[1, 2]) / (4 * w)
    y = (R[0, 2] - R[2, 0]) / (4 * w)
    z = (R[1, 0] - R[0, 1]) / (4 * w)
    return [x, y, z, w]


def rot_z(a):
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def test_a_pose_step_converges_through_real_processes(prefix):
    """Contract version 4, end to end: a daemon and a simulator with its lag model on (20 ms
    actuator time constant), and this process as the pose source (`send_pose` at 50 Hz).
    A target 5 cm and 0.2 rad from the start pose: the tool (forward kinematics of the
    simulator's joint states, numpy) converges within 1 mm and 0.01 rad, passes the target
    by under 1 mm along the initial error, and the status reports ARRIVED and a pose error
    that agrees with ours to 0.5 mm (the status is up to 20 ms older than our sample)."""
    daemon = start(prefix, "run")
    sim = start(prefix, "sim", "--lag", "0.02")
    try:
        client = sc.Client(iceoryx_prefix=prefix)
        deadline = time.monotonic() + 10
        js = None
        while js is None and time.monotonic() < deadline:
            js = client.latest_joint_state()
            time.sleep(0.01)
        assert js is not None, "the simulator publishes"
        p0, R0 = dh_pose(list(js.position[:6]))
        direction = np.array([0.6, -0.48, 0.64])
        target_p = p0 + 0.05 * direction
        target_q = quat_from_matrix(rot_z(0.2) @ R0)
        overshoot = 0.0
        status = None
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            client.send_pose(target_p, target_q)
            status = client.latest_status() or status
            js = client.latest_joint_state() or js
            p, _ = dh_pose(list(js.position[:6]))
            overshoot = max(overshoot, float((p - target_p) @ direction))
            time.sleep(0.02)
        client.send_pose(target_p, target_q)
        time.sleep(0.05)
        status = client.latest_status() or status
        js = client.latest_joint_state() or js
        p, R = dh_pose(list(js.position[:6]))
        e_lin = float(np.linalg.norm(target_p - p))
        e_ang = float(np.arccos(np.clip((np.trace(rot_z(0.2) @ R0 @ R.T) - 1) / 2, -1, 1)))
        assert e_lin < 1e-3 and e_ang < 0.01, (e_lin, e_ang)
        assert overshoot < 1e-3, overshoot
        assert status.contract_version == sc.CONTRACT_VERSION
        assert status.flags & (1 << 9), f"ARRIVED expected, status {sc.STATUS_NAMES[status.status]}"
        assert abs(status.pose_error_linear - e_lin) < 5e-4, (status.pose_error_linear, e_lin)
        assert 0 <= status.pose_error_angular < 0.01
        assert status.rejected_pose == 0 and status.hard_stops == 0
    finally:
        stop(daemon, sim)


def test_a_client_as_a_context_manager_closes_its_node(prefix):
    """Leaving the `with` block drops the node and its ports; the prefix's files can then go
    while the process lives on."""
    with sc.Client("irb1400", iceoryx_prefix=prefix, node_name="ctx-test") as c:
        c.send_twist([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert c.node is not None
    assert c.node is None and not c._ports
