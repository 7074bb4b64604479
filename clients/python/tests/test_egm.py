"""`servoloop egm` against an independent implementation of EGM's wire format: proto/egm.proto
compiled by protobuf's own compiler (grpcio-tools' protoc) and Google's Python protobuf
runtime. This file plays the robot controller: it sends what a controller sends and
decodes every reply; a real daemon answers through the adapter."""

import importlib
import math
import socket
import sys
import time

import pytest

import servoloop_client as sc
from conftest import ROOT, adapter_report, free_udp_port, start, start_adapter, stop
from test_client import HOME


@pytest.fixture(scope="module")
def egm(tmp_path_factory):
    from grpc_tools import protoc
    out = tmp_path_factory.mktemp("egm_pb2")
    rc = protoc.main(["protoc", f"-I{ROOT / 'proto'}", f"--python_out={out}", str(ROOT / "proto" / "egm.proto")])
    assert rc == 0
    sys.path.insert(0, str(out))
    try:
        return importlib.import_module("egm_pb2")
    finally:
        sys.path.remove(str(out))


def robot_message(egm, seqno, joints_deg):
    m = egm.EgmRobot()
    m.header.seqno = seqno
    m.header.tm = seqno * 4
    m.header.mtype = egm.EgmHeader.MSGTYPE_DATA
    m.feedBack.joints.joints.extend(joints_deg)
    m.planned.joints.joints.extend(joints_deg)
    m.motorState.state = egm.EgmMotorState.MOTORS_ON
    m.mciState.state = egm.EgmMCIState.MCI_RUNNING
    m.rapidExecState.state = egm.EgmRapidCtrlExecState.RAPID_RUNNING
    return m.SerializeToString()


def start_rig(prefix):
    """A daemon in triggered mode, the adapter, a command client, and this test's socket
    as the controller's (a 4 ms receive timeout: one cycle)."""
    port = free_udp_port()
    d = start(prefix, "run", "--mode", "triggered")
    a = start_adapter("egm", prefix, port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.settimeout(0.004)
    return d, a, sc.Client(iceoryx_prefix=prefix), sock


def test_a_jog_comes_back_as_degrees_per_second_and_a_position_one_cycle_ahead(prefix, egm):
    d, a, client, sock = start_rig(prefix)
    home_deg = [math.degrees(q) for q in HOME]
    # Replies as they come, late ones included (a reply that misses its 4 ms wait is read
    # after the next message): each is matched to its message by its header.
    replies, seqno = [], 0

    def receive():
        try:
            r = egm.EgmSensor()
            r.ParseFromString(sock.recv(65536))
            replies.append(r)
            return True
        except socket.timeout:
            return False

    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:  # a controller at 250 Hz
            seqno += 1
            client.send_jog([0.1, 0.0, -0.2, 0.0, 0.0, 0.0])
            sock.send(robot_message(egm, seqno, home_deg))
            receive()
            time.sleep(0.004)
        sock.settimeout(0.1)
        while receive():
            pass
    finally:
        sock.close()
        report = adapter_report(a)
        stop(d)
    # Every reply answers one message, once: its header echoes that message's sequence
    # number and time.
    answered = [r.header.seqno for r in replies]
    assert len(set(answered)) == len(answered), "a message answered twice"
    assert all(1 <= r.header.seqno <= seqno and r.header.tm == r.header.seqno * 4 for r in replies)
    assert len(replies) > 0.9 * seqno, (len(replies), seqno)
    assert all(r.header.mtype == egm.EgmHeader.MSGTYPE_CORRECTION for r in replies)
    # After the jerk-limited ramp: 0.1 rad/s is 5.729578 deg/s, -0.2 rad/s -11.459156.
    last = max(replies, key=lambda r: r.header.seqno)
    speed = list(last.speedRef.joints.joints)
    assert len(speed) == 6
    assert abs(speed[0] - math.degrees(0.1)) < 1e-9 and abs(speed[2] - math.degrees(-0.2)) < 1e-9, speed
    assert all(abs(v) < 1e-12 for v in (speed[1], speed[3], speed[4], speed[5])), speed
    # The position reference: the measured position plus one 4 ms cycle of the speed.
    pos = list(last.planned.joints.joints)
    for p, h, v in zip(pos, home_deg, speed):
        assert abs(p - (h + v * 0.004)) < 1e-9, (p, h, v)
    assert report["malformed"] == 0 and report["answered"] > 0.9 * report["messages"], report


def test_malformed_truncated_oversized_and_out_of_order_packets_are_counted_and_never_move(prefix, egm):
    port = free_udp_port()
    d = start(prefix, "run")
    a = start_adapter("egm", prefix, port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.settimeout(0.05)
    good = robot_message(egm, 100, [math.degrees(q) for q in HOME])
    nan = robot_message(egm, 101, [float("nan")] + [0.0] * 5)
    five = robot_message(egm, 102, [0.0] * 5)
    bad = [b"\xff\xff\xff\xff", good[:7], good[:-3], b"\x00" * 65000, nan, five]
    try:
        # Paced at 1 ms: ten 65 kB datagrams at once overflow a socket's receive buffer
        # on a loaded machine, and a packet the kernel drops is not one the adapter saw.
        for _ in range(10):
            for p in bad:
                sock.send(p)
                time.sleep(0.001)
        time.sleep(0.2)
        answered = 0
        try:
            while True:
                sock.recv(65536)
                answered += 1
        except socket.timeout:
            pass
        assert answered == 0, "a bad packet was answered"
        # The adapter is alive and answers good ones, out of order or not, with zero speed
        # (no command: nothing moves).
        for s in (200, 199, 201):
            sock.send(robot_message(egm, s, [math.degrees(q) for q in HOME]))
            r = egm.EgmSensor()
            r.ParseFromString(sock.recv(65536))
            assert r.header.seqno == s
            assert all(v == 0.0 for v in r.speedRef.joints.joints)
    finally:
        sock.close()
        report = adapter_report(a)
        stop(d)
    assert report["malformed"] + report["missing_fields"] == 40, report
    assert report["bad_joints"] == 20, report
    assert report["sequence_gaps"] >= 2, report


def test_killing_the_daemon_gives_zero_speed_at_once_and_a_restart_resumes(prefix, egm):
    """The daemon dies during a jog: the adapter's very next reply has zero speed at the
    measured position (its answer timeout is half a cycle); a new daemon resumes."""
    d, a, client, sock = start_rig(prefix)
    home_deg = [math.degrees(q) for q in HOME]
    seqno = [0]

    def cycle():
        seqno[0] += 1
        client.send_jog([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
        sock.send(robot_message(egm, seqno[0], home_deg))
        # This message's reply, skipping a late one to an earlier message. The wait is
        # generous (50 ms, not the 4 ms cycle): what is checked here is what the replies
        # say; their timing is the bench's (`bench --interface egm`) and the emulator's.
        deadline = time.monotonic() + 0.05
        try:
            while (left := deadline - time.monotonic()) > 0:
                sock.settimeout(left)
                r = egm.EgmSensor()
                r.ParseFromString(sock.recv(65536))
                if r.header.seqno == seqno[0]:
                    return r
            return None
        except socket.timeout:
            return None
        finally:
            time.sleep(0.004)

    def run_for(seconds):
        out, t0 = [], time.monotonic()
        while time.monotonic() - t0 < seconds:
            out.append((seqno[0] + 1, cycle()))
        return out

    try:
        moving = run_for(1.0)
        assert moving[-1][1] is not None and moving[-1][1].speedRef.joints.joints[0] > 5.0, moving[-1]
        stop(d)
        after = [r for _, r in run_for(0.3)]
        # Every reply after the daemon is gone: zero speed at the measured position.
        assert after and all(r is not None for r in after), "replies go on without the daemon"
        for r in after:
            assert all(v == 0.0 for v in r.speedRef.joints.joints), r
            assert all(abs(p - h) < 1e-9 for p, h in zip(r.planned.joints.joints, home_deg)), r
        d = start(prefix, "run", "--mode", "triggered")
        resumed = run_for(1.5)
        assert resumed[-1][1] is not None and resumed[-1][1].speedRef.joints.joints[0] > 5.0, resumed[-1]
    finally:
        sock.close()
        adapter_report(a)
        stop(d)
