"""`bridge --ros2` against independent implementations: rosbags (ROS 2 CDR, message types
and RIHS01 type hashes in pure Python) for every byte the bridge reads and writes, and a
Python Zenoh peer (eclipse-zenoh) that behaves as an rmw_zenoh node does (its data keys,
its attachment, its liveliness tokens), driving a real daemon and simulator through the
bridge. No ROS installation is needed; scripts/ros2-interop.sh is the check against a
real ROS 2 Jazzy with rmw_zenoh."""

import bisect
import json
import math
import os
import random
import socket
import struct
import subprocess
import threading
import time
import tomllib

import numpy as np
import pytest
import xxhash
import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from conftest import ROOT, servoloop_bin, start, stop
from test_client import HOME, dh_jacobian

JOINT_JOG = """std_msgs/Header header
string[] joint_names
float64[] displacements
float64[] velocities
float64 duration
"""

TYPES = [
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/PoseStamped",
    "control_msgs/msg/JointJog",
    "sensor_msgs/msg/JointState",
    "std_msgs/msg/Int8",
    "std_msgs/msg/Float64MultiArray",
]
# What the bridge decodes: a robot's joints (the contract's MAX_JOINTS), layout dimensions.
MAX_ITEMS, MAX_DIMS = 8, 4
# The default robot's joints, as config/irb1400.toml names them.
JOINTS = [j["name"] for j in tomllib.loads((ROOT / "config" / "irb1400.toml").read_text())["joints"]]


@pytest.fixture(scope="module")
def store():
    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(JOINT_JOG, "control_msgs/msg/JointJog"))
    return ts


def ros2_msg(*args, stdin=""):
    return subprocess.run([servoloop_bin(), "ros2-msg", *args], input=stdin, capture_output=True, text=True,
                          timeout=300)


def dds_name(full):
    package, name = full.rsplit("/", 1)
    return f"{package.replace('/', '::')}::dds_::{name}_"


# ---------------------------------------------------------------------------------------
# CDR and type hashes, against rosbags.


def test_type_hashes_equal_rosbags(store):
    out = ros2_msg("--types")
    assert out.returncode == 0, out.stderr
    types = {t["type"]: t for t in json.loads(out.stdout)}
    assert sorted(types) == sorted(TYPES)
    for name in TYPES:
        assert types[name]["hash"] == store.hash_rihs01(name), name
        assert types[name]["dds_name"] == dds_name(name)


def rand_float(rng):
    # Finite doubles across the range, signed zeros and subnormals included (NaN has no
    # JSON form; the bridge's NaN handling is tested on the wire below).
    return rng.choice([
        lambda: rng.uniform(-10, 10),
        lambda: rng.uniform(-1, 1) * 10.0 ** rng.randint(-300, 300),
        lambda: rng.choice([0.0, -0.0, 5e-324, -1.7976931348623157e308, 1.0]),
    ])()


def rand_str(rng):
    alphabet = "abcxyz_019/ -é°→"
    return "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 12)))


def random_message(store, name, rng):
    t = store.types
    floats = lambda n: np.array([rand_float(rng) for _ in range(n)], dtype=np.float64)
    n_items = lambda: rng.randint(0, MAX_ITEMS)
    header = lambda: t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=rng.randint(-2**31, 2**31 - 1), nanosec=rng.randint(0, 2**32 - 1)),
        frame_id=rand_str(rng))
    v3 = lambda: t["geometry_msgs/msg/Vector3"](x=rand_float(rng), y=rand_float(rng), z=rand_float(rng))
    if name == "geometry_msgs/msg/TwistStamped":
        return t[name](header=header(), twist=t["geometry_msgs/msg/Twist"](linear=v3(), angular=v3()))
    if name == "geometry_msgs/msg/PoseStamped":
        p = t["geometry_msgs/msg/Point"](x=rand_float(rng), y=rand_float(rng), z=rand_float(rng))
        q = t["geometry_msgs/msg/Quaternion"](x=rand_float(rng), y=rand_float(rng), z=rand_float(rng),
                                              w=rand_float(rng))
        return t[name](header=header(), pose=t["geometry_msgs/msg/Pose"](position=p, orientation=q))
    if name == "control_msgs/msg/JointJog":
        return t[name](header=header(), joint_names=[rand_str(rng) for _ in range(n_items())],
                       displacements=floats(n_items()), velocities=floats(n_items()), duration=rand_float(rng))
    if name == "sensor_msgs/msg/JointState":
        return t[name](header=header(), name=[rand_str(rng) for _ in range(n_items())], position=floats(n_items()),
                       velocity=floats(n_items()), effort=floats(n_items()))
    if name == "std_msgs/msg/Int8":
        return t[name](data=rng.randint(-128, 127))
    if name == "std_msgs/msg/Float64MultiArray":
        dims = [t["std_msgs/msg/MultiArrayDimension"](label=rand_str(rng), size=rng.randint(0, 2**32 - 1),
                                                      stride=rng.randint(0, 2**32 - 1))
                for _ in range(rng.randint(0, MAX_DIMS))]
        layout = t["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=rng.randint(0, 2**32 - 1))
        return t[name](layout=layout, data=floats(n_items()))
    raise AssertionError(name)


def as_json(msg):
    """A rosbags message as plain JSON values, field names and nesting kept."""
    if isinstance(msg, np.ndarray):
        return [float(x) for x in msg]
    if isinstance(msg, list):
        return [as_json(x) for x in msg]
    if hasattr(msg, "__dataclass_fields__"):
        return {k: as_json(getattr(msg, k)) for k in msg.__dataclass_fields__ if not k.startswith("__")}
    return msg


@pytest.mark.parametrize("name", TYPES)
def test_cdr_equals_rosbags_both_ways_for_10000_random_messages(store, name):
    rng = random.Random(f"ros2-cdr {name}")
    msgs = [random_message(store, name, rng) for _ in range(10_000)]
    cdr = [bytes(store.serialize_cdr(m, name)) for m in msgs]
    values = [as_json(m) for m in msgs]
    # rosbags' bytes -> the bridge's decoder: every field, exactly.
    out = ros2_msg("--type", name, "--decode", stdin="".join(c.hex() + "\n" for c in cdr))
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr
    decoded = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(decoded) == len(values)
    for i, (got, want) in enumerate(zip(decoded, values)):
        assert got == want, (i, got, want)
    # The values -> the bridge's encoder: rosbags' bytes, byte for byte.
    out = ros2_msg("--type", name, "--encode", stdin="".join(json.dumps(v) + "\n" for v in values))
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr
    encoded = out.stdout.split()
    assert len(encoded) == len(cdr)
    for i, (got, want) in enumerate(zip(encoded, cdr)):
        assert got == want.hex(), (i, values[i])
    # And rosbags reads the bridge's bytes back as the same message.
    for h, v in zip(encoded[:1000], values):
        assert as_json(store.deserialize_cdr(bytes.fromhex(h), name)) == v


@pytest.mark.parametrize("name", TYPES)
def test_every_truncated_or_overlong_message_is_refused(store, name):
    rng = random.Random(f"ros2-truncated {name}")
    lines, expected = [], 0
    for _ in range(300):
        c = bytes(store.serialize_cdr(random_message(store, name, rng), name))
        cut = rng.randint(0, len(c) - 1)
        lines.append(c[:cut].hex())
        lines.append((c + bytes(4)).hex())
        expected += 2
    out = ros2_msg("--type", name, "--decode", stdin="\n".join(lines) + "\n")
    assert out.returncode == 1
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(rows) == expected and all("error" in r for r in rows), out.stdout[:2000]


def test_sequences_longer_than_a_robot_and_strings_without_their_nul_are_refused(store):
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    long = t["sensor_msgs/msg/JointState"](header=header, name=["j"] * (MAX_ITEMS + 1), position=np.zeros(0),
                                          velocity=np.zeros(0), effort=np.zeros(0))
    c = bytes(store.serialize_cdr(long, "sensor_msgs/msg/JointState"))
    # A frame_id "ab" whose NUL is replaced: the length counts 3 bytes, the last is 'c'.
    tw = bytes(store.serialize_cdr(t["geometry_msgs/msg/TwistStamped"](
        header=t["std_msgs/msg/Header"](stamp=header.stamp, frame_id="ab"),
        twist=t["geometry_msgs/msg/Twist"](linear=t["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
                                           angular=t["geometry_msgs/msg/Vector3"](x=0, y=0, z=0))),
        "geometry_msgs/msg/TwistStamped"))
    no_nul = tw.replace(b"ab\x00", b"abc", 1)
    huge = tw[:12] + struct.pack("<I", 0xFFFFFFF0) + tw[16:]
    for name, data in [("sensor_msgs/msg/JointState", c), ("geometry_msgs/msg/TwistStamped", no_nul),
                       ("geometry_msgs/msg/TwistStamped", huge)]:
        out = ros2_msg("--type", name, "--decode", stdin=data.hex() + "\n")
        assert out.returncode == 1 and "error" in json.loads(out.stdout), out.stdout


# ---------------------------------------------------------------------------------------
# On the wire: a Python peer that behaves like an rmw_zenoh node.


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RosPeer:
    """A Zenoh peer doing what rmw_zenoh does for a node `teleop` in domain 0: data keys
    `0/<topic>/<dds type>/<RIHS01>`, the 33-byte attachment on every sample, liveliness
    tokens for itself and its publishers."""

    def __init__(self, endpoint, store):
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        self.z = zenoh.open(conf)
        self.store = store
        self.zid = str(self.z.zid())
        self.tokens = [self.z.liveliness().declare_token(f"@ros2_lv/0/{self.zid}/0/0/NN/%/%/teleop")]
        self.received = {}
        self.lock = threading.Lock()
        self.subs = []
        self.pubs = {}
        self.seq = 0

    def key(self, topic, name):
        return f"0/{topic.strip('/')}/{dds_name(name)}/{self.store.hash_rihs01(name)}"

    def subscribe(self, topic, name):
        self.received[topic] = []

        def on(sample):
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            with self.lock:
                self.received[topic].append((time.monotonic(), sample.payload.to_bytes(), att))

        self.subs.append(self.z.declare_subscriber(self.key(topic, name), on))

    def samples(self, topic):
        with self.lock:
            return list(self.received[topic])

    def publisher(self, topic, name):
        if topic not in self.pubs:
            eid = len(self.pubs) + 1
            token = (f"@ros2_lv/0/{self.zid}/0/{eid}/MP/%/%/teleop/{topic.replace('/', '%')}/{dds_name(name)}/"
                     f"{self.store.hash_rihs01(name)}/::,10:,:,:,,")
            self.tokens.append(self.z.liveliness().declare_token(token))
            gid = xxhash.xxh3_128(token.encode()).digest()
            # rmw_zenoh copies XXH3's low 64 bits first, each half in host (little-endian) order.
            gid = gid[8:][::-1] + gid[:8][::-1]
            self.pubs[topic] = (self.z.declare_publisher(self.key(topic, name)), gid)
        return self.pubs[topic]

    def put(self, topic, name, payload, attachment="good"):
        pub, gid = self.publisher(topic, name)
        self.seq += 1
        if attachment == "good":
            attachment = struct.pack("<qqB16s", self.seq, time.time_ns(), 16, gid)
        pub.put(payload, attachment=attachment)

    def close(self):
        for s in self.subs:
            s.undeclare()
        for t in self.tokens:
            t.undeclare()
        self.z.close()


def twist_msg(store, v, frame="base_link"):
    t = store.types
    now = time.time_ns()
    return bytes(store.serialize_cdr(t["geometry_msgs/msg/TwistStamped"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=now // 10**9, nanosec=now % 10**9),
                                        frame_id=frame),
        twist=t["geometry_msgs/msg/Twist"](linear=t["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2]),
                                           angular=t["geometry_msgs/msg/Vector3"](x=v[3], y=v[4], z=v[5]))),
        "geometry_msgs/msg/TwistStamped"))


def start_bridge(prefix, endpoint, *extra):
    proc = subprocess.Popen([servoloop_bin(), "bridge", "--ros2", "--iceoryx-prefix", prefix, "--listen", endpoint,
                             "--stats-interval", "0.2", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RUST_LOG": "warn"})
    time.sleep(0.5)
    assert proc.poll() is None, proc.stderr.read()
    return proc


def bridge_counters(proc):
    proc.terminate()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


RATES = "/servoloop/joint_rates"
TWIST = "/servoloop/delta_twist_cmds"


def start_rig(prefix, store, *bridge_args, sim=True):
    """A daemon, the simulator at HOME (unless `sim` is off), `bridge --ros2` and a peer."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = [start(prefix, "run")]
    if sim:
        procs.append(start(prefix, "sim", "--initial", ",".join(map(str, HOME))))
    b = start_bridge(prefix, endpoint, *bridge_args)
    return procs, b, RosPeer(endpoint, store)


def stop_rig(procs, b, peer):
    peer.close()
    counters = bridge_counters(b)
    stop(*reversed(procs))
    return counters


def test_a_ros_2_twist_moves_the_simulated_arm_through_the_bridge_and_stops_with_it(prefix, store):
    procs, b, peer = start_rig(prefix, store, "--accept-commands")
    try:
        peer.subscribe(RATES, "std_msgs/msg/Float64MultiArray")
        peer.subscribe("/joint_states", "sensor_msgs/msg/JointState")
        peer.subscribe("/servoloop/status", "std_msgs/msg/Int8")
        v = [0.02, -0.01, 0.015, 0.0, 0.03, -0.02]
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:  # a teleop node at 100 Hz
            peer.put(TWIST, "geometry_msgs/msg/TwistStamped", twist_msg(store, v))
            time.sleep(0.01)
        t_stop = time.monotonic()
        time.sleep(1.0)
        rates = peer.samples(RATES)
        states = peer.samples("/joint_states")
        assert len(rates) > 500 and len(states) > 500, (len(rates), len(states))

        # Every sample carries rmw_zenoh's attachment: the sequence numbers count up by one
        # per sample published, the GID is XXH3-128 of the publisher's liveliness token.
        # The rates are best effort (rmw_zenoh's default for this QoS): a sample this
        # subscriber's transport dropped under load leaves a gap, never a repeat or a step
        # back; at most 10% of the steps may skip (this Python subscriber lost 3.2%, 76 of
        # 2,391, beside two busy threads on two CPUs; a bridge that published every other
        # sample would skip 50%).
        seqs = [struct.unpack_from("<q", a)[0] for _, _, a in rates]
        assert all(len(a) == 33 and a[16] == 16 for _, _, a in rates)
        steps = [b - a for a, b in zip(seqs, seqs[1:])]
        assert all(s >= 1 for s in steps), "a sequence number repeated or went back"
        assert sum(s != 1 for s in steps) <= len(steps) // 10, steps
        tokens = [str(r.ok.key_expr) for r in peer.z.liveliness().get("@ros2_lv/0/**")]
        rates_token = [t for t in tokens if "/MP/" in t and "%servoloop%joint_rates" in t]
        assert len(rates_token) == 1, tokens
        g = xxhash.xxh3_128(rates_token[0].encode()).digest()
        assert rates[-1][2][17:] == g[8:][::-1] + g[:8][::-1]

        # J qdot = V on the answered samples: each rates sample against the joint states the
        # bridge forwarded in the 50 ms before it (the best of them), once the jerk-limited
        # ramp is over. The solve is exact (1e-9); what is left is the pairing: this
        # subscriber sees both topics at its own pace, so the state answered is one of the
        # last few (under two busy threads, up to ~25 ticks back: the newest state alone
        # gave 1.3e-3), and at these joint speeds (~0.05 rad/s) a tick moves J by ~5e-5
        # relative (6e-5 measured), so 1e-3 against the right one is a wide bound, while a
        # wrong solve (a joint's sign or order, a frame) is off by O(1) against every one.
        F = "std_msgs/msg/Float64MultiArray"
        JS = "sensor_msgs/msg/JointState"
        # Each state decoded once, its Jacobian once: every rates sample is paired with the
        # states of the 50 ms before it by time alone.
        decoded = []
        for t_s, p, _ in states:
            js = store.deserialize_cdr(p, JS)
            assert list(js.name) == JOINTS
            decoded.append((t_s, dh_jacobian(np.array(js.position))))
        decoded.sort(key=lambda d: d[0])
        times = [t_s for t_s, _ in decoded]
        checked = 0
        for t_r, payload, _ in rates:
            if not (t0 + 1.0 < t_r < t_stop - 0.05):
                continue
            lo, hi = bisect.bisect_left(times, t_r - 0.05), bisect.bisect_right(times, t_r)
            before = [jac for _, jac in decoded[lo:hi]]
            if not before:
                continue
            qdot = np.array(store.deserialize_cdr(payload, F).data)
            residual = min(np.linalg.norm(jac @ qdot - np.array(v)) / np.linalg.norm(v) for jac in before)
            assert residual < 1e-3, residual
            checked += 1
        assert checked > 300, checked

        # The sender stopped: the command times out and the rates come down to zero.
        last = store.deserialize_cdr(rates[-1][1], F).data
        assert np.allclose(last, 0.0, atol=1e-9), last
        assert rates[-1][0] > t_stop + 0.5, "the rates go on (zero) after the commands stop"
        # ~/status carries the contract's status code: 0 while tracking.
        status = [store.deserialize_cdr(p, "std_msgs/msg/Int8").data for t_s, p, _ in peer.samples("/servoloop/status")
                  if t0 + 1.0 < t_s < t_stop - 0.05]
        assert status and all(x == 0 for x in status), status

        # servoloop's node and endpoints are in the ROS graph.
        node = [t for t in tokens if t.endswith("/NN/%/%/servoloop")]
        assert len(node) == 1, tokens
        for kind, topic, name in [("MS", "%servoloop%delta_twist_cmds", "geometry_msgs::msg::dds_::TwistStamped_"),
                                  ("MS", "%servoloop%delta_joint_cmds", "control_msgs::msg::dds_::JointJog_"),
                                  ("MS", "%servoloop%pose_target_cmds", "geometry_msgs::msg::dds_::PoseStamped_"),
                                  ("MP", "%servoloop%status", "std_msgs::msg::dds_::Int8_"),
                                  ("MP", "%joint_states", "sensor_msgs::msg::dds_::JointState_")]:
            assert any(f"/{kind}/%/%/servoloop/{topic}/{name}/RIHS01_" in t for t in tokens), (kind, topic, tokens)
    finally:
        counters = stop_rig(procs, b, peer)
    assert counters["commands_forwarded"] > 150 and counters["commands_malformed"] == 0, counters


def test_two_ros_2_publishers_on_one_topic_the_first_keeps_control_until_it_stops(prefix, store):
    """The daemon sees one source, the bridge; the bridge arbitrates by publisher GID as the
    daemon does by publisher. Two nodes (two GIDs) publish +x and -x on delta_twist_cmds: the
    first keeps control while it sends, the rates never reverse, the second's samples are
    counted as foreign and ~/status says SOURCE_CONFLICT (8); when the first stops, the
    second takes over after the command timeout (0.1 s) and the rates reverse."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = [start(prefix, "run"), start(prefix, "sim", "--initial", ",".join(map(str, HOME)))]
    b = start_bridge(prefix, endpoint, "--accept-commands")
    first, second = RosPeer(endpoint, store), RosPeer(endpoint, store)
    ts = "geometry_msgs/msg/TwistStamped"
    plus, minus = [0.02, 0.0, 0.0, 0.0, 0.0, 0.0], [-0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
    try:
        first.subscribe(RATES, "std_msgs/msg/Float64MultiArray")
        first.subscribe("/servoloop/status", "std_msgs/msg/Int8")
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.0:  # 100 Hz: the first alone, both, the second alone
            t = time.monotonic() - t0
            if t < 3.0:
                first.put(TWIST, ts, twist_msg(store, plus))
            if t > 1.0:
                second.put(TWIST, ts, twist_msg(store, minus))
            time.sleep(0.01)
        time.sleep(0.2)
        F = "std_msgs/msg/Float64MultiArray"
        rates = [(t - t0, np.array(store.deserialize_cdr(p, F).data)) for t, p, _ in first.samples(RATES)]
        ref = np.mean([r for t, r in rates if 0.7 < t < 1.0], axis=0)
        assert np.linalg.norm(ref) > 1e-3, ref
        both = [r @ ref / (ref @ ref) for t, r in rates if 1.0 < t < 2.95]
        assert len(both) > 1000 and min(both) > 0.5, (len(both), min(both))
        status = [store.deserialize_cdr(p, "std_msgs/msg/Int8").data for t, p, _ in first.samples("/servoloop/status")
                  if 1.3 < t - t0 < 2.9]
        assert status and all(x == 8 for x in status), status
        after = [r @ ref / (ref @ ref) for t, r in rates if 3.6 < t < 4.0]
        assert after and max(after) < -0.5, after
    finally:
        second.close()
        counters = stop_rig(procs, b, first)
    # 100 Hz from the second for the two seconds of overlap, less the first ones' jitter.
    assert counters["commands_foreign"] > 150, counters


def test_hostile_ros_2_messages_are_dropped_and_counted_and_never_move_the_arm(prefix, store):
    procs, b, peer = start_rig(prefix, store, "--accept-commands")
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="base_link")
    try:
        peer.subscribe(RATES, "std_msgs/msg/Float64MultiArray")
        good = twist_msg(store, [0.05, 0, 0, 0, 0, 0])
        jog = lambda names, vel: bytes(store.serialize_cdr(t["control_msgs/msg/JointJog"](
            header=header, joint_names=names, displacements=np.zeros(0), velocities=np.array(vel, dtype=float),
            duration=0.0), "control_msgs/msg/JointJog"))
        malformed = [  # bytes or attachment the bridge cannot read
            (TWIST, good[:20], "good"),
            (TWIST, good[:-1], "good"),
            (TWIST, good + bytes(8), "good"),
            (TWIST, good, None),
            (TWIST, good, b"\x01" * 32),
            (TWIST, b"", "good"),
            (TWIST, good.replace(b"base_link\x00", b"base_linkX", 1), "good"),
            ("/servoloop/delta_joint_cmds", jog(["j"] * 9, [0.1] * 9), "good"),
        ]
        rejected = [  # well formed, but nothing the bridge can vouch for
            (TWIST, twist_msg(store, [0.05, 0, 0, 0, 0, 0], frame="world"), "good"),
            (TWIST, twist_msg(store, [math.nan, 0, 0, 0, 0, 0]), "good"),
            (TWIST, twist_msg(store, [0, 0, 0, 0, math.inf, 0]), "good"),
            ("/servoloop/delta_joint_cmds", jog([JOINTS[0], "elbow"], [0.1, 0.1]), "good"),
            ("/servoloop/delta_joint_cmds", jog([JOINTS[0]], [0.1, 0.2]), "good"),
        ]
        names = {TWIST: "geometry_msgs/msg/TwistStamped", "/servoloop/delta_joint_cmds": "control_msgs/msg/JointJog"}
        rounds = 20
        for _ in range(rounds):
            for topic, payload, att in malformed + rejected:
                peer.put(topic, names[topic], payload, attachment=att)
            time.sleep(0.02)
        time.sleep(0.5)
        F = "std_msgs/msg/Float64MultiArray"
        moved = [p for _, p, _ in peer.samples(RATES) if np.any(np.abs(store.deserialize_cdr(p, F).data) > 0)]
        assert peer.samples(RATES) and not moved, "a hostile message moved the arm"
    finally:
        counters = stop_rig(procs, b, peer)
    assert counters["commands_malformed"] == rounds * len(malformed), counters
    assert counters["commands_rejected"] == rounds * len(rejected), counters
    assert counters["commands_forwarded"] == 0, counters


def test_a_ros2_control_robot_feeds_the_joint_states_by_name(prefix, store):
    """--ros-joint-states: a JointState naming the joints in another order is the daemon's
    joint state; the rates go out in the controller's order (--ros-rates-joints)."""
    order = list(reversed(JOINTS))
    procs, b, peer = start_rig(prefix, store, "--accept-commands", "--ros-joint-states", "--ros-rates-topic",
                               "/forward_velocity_controller/commands", "--ros-rates-joints", ",".join(order),
                               sim=False)
    t = store.types
    F = "std_msgs/msg/Float64MultiArray"
    try:
        peer.subscribe("/forward_velocity_controller/commands", F)
        v = [0.03, 0.0, -0.02, 0.0, 0.0, 0.04]
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:
            now = time.time_ns()
            stamp = t["builtin_interfaces/msg/Time"](sec=now // 10**9, nanosec=now % 10**9)
            js = t["sensor_msgs/msg/JointState"](
                header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=""), name=order,
                position=np.array(list(reversed(HOME))), velocity=np.zeros(6), effort=np.zeros(0))
            peer.put("/joint_states", "sensor_msgs/msg/JointState",
                     bytes(store.serialize_cdr(js, "sensor_msgs/msg/JointState")))
            peer.put(TWIST, "geometry_msgs/msg/TwistStamped", twist_msg(store, v))
            time.sleep(0.002)
        rates = [store.deserialize_cdr(p, F).data for t_r, p, _ in peer.samples("/forward_velocity_controller/commands")
                 if t_r > t0 + 1.0]
        assert rates
        # The robot does not move (nothing integrates the rates): J(HOME) in chain order.
        qdot = np.array(list(reversed(rates[-1])))
        residual = np.linalg.norm(dh_jacobian(HOME) @ qdot - np.array(v)) / np.linalg.norm(v)
        assert residual < 1e-6, residual
    finally:
        counters = stop_rig(procs, b, peer)
    assert counters["commands_rejected"] == 0 and counters["commands_malformed"] == 0, counters
