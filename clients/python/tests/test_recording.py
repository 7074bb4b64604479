"""The flight recorder's files read by independent tools: PyPI `mcap` (the format's
reference reader) lists the channels and schemas and reads every message; `rosbags`
(a pure-Python ROS 2 CDR implementation) decodes every message, the standard ones with
its own Jazzy definitions (so the CDR is checked against ROS 2's types, not against our
schema text), servoloop's own from the schema the file carries."""

import pathlib
import re
import signal
import subprocess
import time

import numpy as np
import pytest
from mcap.exceptions import RecordLengthLimitExceeded
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

import servoloop_client as sc
from conftest import servoloop_bin, start, stop

STANDARD = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/TwistStamped",
            "geometry_msgs/msg/PoseStamped", "control_msgs/msg/JointJog"}
TOPICS = {"/joint_states": "sensor_msgs/msg/JointState",
          "/servoloop/twist_cmd": "geometry_msgs/msg/TwistStamped",
          "/servoloop/jog_cmd": "control_msgs/msg/JointJog",
          "/servoloop/pose_cmd": "geometry_msgs/msg/PoseStamped",
          "/servoloop/rates": "sensor_msgs/msg/JointState",
          "/servoloop/status": "servoloop_msgs/msg/Status",
          "/servoloop/timings": "servoloop_msgs/msg/Timings",
          "/servoloop/tick": "servoloop_msgs/msg/Tick",
          "/servoloop/obstacles": "servoloop_msgs/msg/ObstacleTable"}
SEP = "=" * 80 + "\n"


# control_msgs is not among rosbags' Jazzy types: its definition as control_msgs ships it
# (control_msgs/msg/JointJog.msg, comments left out).
JOINT_JOG = """std_msgs/Header header
string[] joint_names
float64[] displacements
float64[] velocities
float64 duration
"""


def typestore_for(schemas):
    """Jazzy's types and control_msgs' JointJog, plus servoloop's own from the
    definitions the file carries."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(JOINT_JOG, "control_msgs/msg/JointJog"))
    for s in schemas:
        if s.name in STANDARD:
            continue
        text = s.data.decode()
        parts = text.split(SEP)
        types = dict(get_types_from_msg(parts[0], s.name))
        for part in parts[1:]:
            head, _, body = part.partition("\n")
            name = head.removeprefix("MSG: ")
            if "/msg/" not in name:
                name = name.replace("/", "/msg/")
            types.update(get_types_from_msg(body, name))
        ts.register(types)
    return ts


def drive(client, seconds):
    """Twist (both frames), jog, pose and one obstacle table, each for a share of `seconds`."""
    client.send_obstacles([sc.sphere([2.0, 0.0, 0.0], 0.1)])
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < seconds:
        if t < 0.3 * seconds:
            client.send_twist([0.03, 0.0, 0.0], [0.0, 0.0, 0.0])
        elif t < 0.5 * seconds:
            client.send_twist([0.0, 0.02, 0.0], [0.0, 0.0, 0.1], frame=sc.FRAME_TOOL)
        elif t < 0.75 * seconds:
            client.send_jog([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
        else:
            client.send_pose([0.85, 0.0, 0.9], [0.0, 0.7071067811865476, 0.0, 0.7071067811865476])
        time.sleep(0.01)


def run_recorded(prefix, directory, seconds, *extra):
    """A daemon recording into `directory`, the simulator, and the commands above; the
    daemon's stderr (at info: its final summary names its tick count)."""
    args = [servoloop_bin(), "run", "--iceoryx-prefix", prefix, "--summary-interval", "0",
            "--record", str(directory), *extra]
    daemon = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              env={"RUST_LOG": "info", "PATH": "/usr/bin:/bin"})
    time.sleep(0.3)
    sim = start(prefix, "sim")
    client = sc.Client(iceoryx_prefix=prefix)
    try:
        drive(client, seconds)
    finally:
        client.close()
    return daemon, sim


def test_every_message_reads_back_in_the_reference_reader_and_decodes_in_rosbags(prefix, tmp_path):
    daemon, sim = run_recorded(prefix, tmp_path, 3.0)
    stop(sim)
    daemon.send_signal(signal.SIGTERM)
    _, err = daemon.communicate(timeout=20)
    err = re.sub(r"\x1b\[[0-9;]*m", "", err.decode())
    assert daemon.returncode == 0, err
    ticks = int(re.search(r"final summary ticks=(\d+)", err).group(1))
    files = sorted(tmp_path.glob("servoloop-*.mcap"))
    assert len(files) == 1, files
    with open(files[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        channels = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert channels == TOPICS
        assert all(c.message_encoding == "cdr" for c in summary.channels.values())
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
        # One tick record per tick of the daemon, and one rates/status/timings message each.
        for topic in ["/servoloop/tick", "/servoloop/rates", "/servoloop/status", "/servoloop/timings"]:
            assert counts[topic] == ticks, (topic, counts, ticks)
        for topic in ["/joint_states", "/servoloop/twist_cmd", "/servoloop/jog_cmd", "/servoloop/pose_cmd"]:
            assert counts.get(topic, 0) > 10, (topic, counts)
        assert counts["/servoloop/obstacles"] == 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["servoloop"]["contract_version"] == str(sc.CONTRACT_VERSION)
        assert meta["servoloop.end"]["ticks"] == str(ticks)
        assert meta["servoloop.end"]["records_dropped"] == "0"
        ts = typestore_for(summary.schemas.values())
        decoded = {}
        ticks_by_seq = {}
        states = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            m = ts.deserialize_cdr(message.data, schema.name)
            # Every byte is a field: what rosbags writes back is what the daemon wrote.
            assert bytes(ts.serialize_cdr(m, schema.name)) == message.data, channel.topic
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
            if channel.topic == "/servoloop/tick" and m.present & 1:
                ticks_by_seq[m.js_seq] = np.array(m.js_position[:6])
            if channel.topic == "/joint_states":
                assert m.name == [f"axis{i}" for i in range(1, 7)]
                states[message.publish_time] = np.array(m.position)
            if channel.topic == "/servoloop/twist_cmd":
                assert m.header.frame_id in ("base", "tool")
        assert decoded == {t: n for t, n in counts.items() if n}
    # The JointState view carries the positions of the tick record, sample for sample.
    assert len(states) == len(ticks_by_seq) > 100


def records(path):
    """The file's top-level records (chunks whole, CRCs checked) up to where the stream
    reader stopped, that stop's byte offset, and its error."""
    out, err = [], None
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=True)
        try:
            for r in reader.records:
                out.append((r, f.tell()))
        except Exception as e:  # the reader's error for a record cut short
            err = e
    return out, err


def test_a_recording_cut_by_kill_9_holds_every_chunk_written_before_it(prefix, tmp_path):
    daemon, sim = run_recorded(prefix, tmp_path, 4.0)
    daemon.kill()
    daemon.wait(timeout=10)
    stop(sim)
    files = sorted(tmp_path.glob("servoloop-*.mcap"))
    assert len(files) == 1
    data = files[0].read_bytes()
    recs, err = records(files[0])
    chunks = [r for r, _ in recs if isinstance(r, Chunk)]
    # About 1 MiB of messages a chunk, under a second at 1 kHz: several before the kill,
    # each complete, its CRC right.
    assert len(chunks) >= 3, (len(chunks), err)
    # What follows the last complete record is the chunk being filled at the kill: its
    # opcode (0x06) and the placeholder length the writer patches when the chunk ends.
    end = recs[-1][1]
    tail = data[end:]
    assert tail[:1] == b"\x06" and tail[1:9] == b"\xff" * 8, tail[:16]
    assert err is not None
    # The reference reader's scan of a file without a summary gets every message of those
    # chunks, then meets the unfinished one.
    in_chunks = sum(sum(1 for r in breakup_chunk(c) if isinstance(r, Message)) for c in chunks)
    n = 0
    with open(files[0], "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except RecordLengthLimitExceeded:
            pass
    assert n == in_chunks > 2000
    # replay: the recording from the run's first tick, cut where a chunk ended, is still
    # the run up to that point: identical.
    out = subprocess.run([servoloop_bin(), "replay", str(files[0])], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.startswith("identical:"), out.stdout
    assert "ends early" in out.stderr, out.stderr


def test_the_black_box_holds_the_seconds_before_a_fault(prefix, tmp_path):
    daemon = start(prefix, "run", "--black-box-seconds", "1", "--black-box-dir", str(tmp_path))
    sim = start(prefix, "sim")
    time.sleep(2.0)
    stop(sim)  # the joint state goes stale: a fault
    deadline = time.monotonic() + 5
    while not list(tmp_path.glob("*.mcap")) and time.monotonic() < deadline:
        time.sleep(0.05)
    stop(daemon)
    files = list(tmp_path.glob("*.mcap"))
    assert len(files) == 1, files
    with open(files[0], "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["servoloop"]["kind"] == "black_box"
        assert "STALE_JOINT_STATE" in meta["servoloop"]["reason"]
        ts = typestore_for(reader.get_summary().schemas.values())
        statuses = [ts.deserialize_cdr(m.data, s.name).status
                    for s, _, m in reader.iter_messages(topics=["/servoloop/status"])]
    # A second at 1 kHz, and the fault in it after what came before.
    assert len(statuses) == 1000
    assert statuses[-1] == sc.Status.STALE_JOINT_STATE
    assert any(s != sc.Status.STALE_JOINT_STATE for s in statuses)
