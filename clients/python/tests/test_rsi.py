"""`servoloop rsi` against an independent reader and writer of its XML: Python's own
xml.etree.ElementTree, with KUKA's element names (the ETHERNET object's `<Rob>` with
AIPos and IPOC; the sensor's `<Sen Type="ImFree">` with AK and IPOC). This file plays the
KUKA controller: it sends what a controller sends and parses every reply; a real daemon
answers through the adapter."""

import math
import socket
import time
import xml.etree.ElementTree as ET

import servoloop_client as sc
from conftest import ROOT, adapter_report, free_udp_port, start, start_adapter, stop
from test_client import HOME

AXES = ["A1", "A2", "A3", "A4", "A5", "A6"]


def rob(ipoc, axes_deg, position="AIPos"):
    """A `<Rob>` as KUKA's RSI sends it: Cartesian actual and setpoint, the axes, the
    late-packet count, the IPOC."""
    r = ET.Element("Rob", Type="KUKA")
    ET.SubElement(r, "RIst", X="0.0", Y="0.0", Z="0.0", A="0.0", B="0.0", C="0.0")
    ET.SubElement(r, "RSol", X="0.0", Y="0.0", Z="0.0", A="0.0", B="0.0", C="0.0")
    ET.SubElement(r, position, {a: repr(v) for a, v in zip(AXES, axes_deg)})
    ET.SubElement(r, "ASPos", {a: repr(v) for a, v in zip(AXES, axes_deg)})
    ET.SubElement(r, "Delay", D="0")
    ET.SubElement(r, "IPOC").text = str(ipoc)
    return ET.tostring(r)


def exchange(sock, payload, timeout=0.05):
    """Sends `payload`, returns the parsed replies that came within `timeout`."""
    sock.send(payload)
    sock.settimeout(timeout)
    out = []
    try:
        while True:
            out.append(ET.fromstring(sock.recv(65536)))
    except socket.timeout:
        return out


def jog_session(prefix, cycle, ipoc_step, seconds=1.5, config=None, position="AIPos"):
    """A daemon, the adapter at `cycle`, a jog, and this test as the controller: returns
    the replies by IPOC and the adapter's report."""
    port = free_udp_port()
    d = start(prefix, "run", "--mode", "triggered", config=config)
    a = start_adapter("rsi", prefix, port, "--cycle", str(cycle), config=config)
    client = sc.Client(iceoryx_prefix=prefix)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    home_deg = [math.degrees(q) for q in HOME]
    replies, ipoc = {}, 5000
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            ipoc += ipoc_step
            client.send_jog([0.1, 0.0, -0.2, 0.0, 0.0, 0.0])
            # Matched by IPOC: a late reply read after the next message is still its own.
            for r in exchange(sock, rob(ipoc, home_deg, position), timeout=cycle):
                replies[int(r.find("IPOC").text)] = r
            time.sleep(cycle)
    finally:
        sock.close()
        report = adapter_report(a)
        stop(d)
    return replies, ipoc, report


def test_the_correction_is_rate_times_cycle_in_degrees_and_echoes_the_ipoc(prefix):
    for cycle, step in [(0.004, 4), (0.012, 12)]:
        replies, last_ipoc, report = jog_session(f"{prefix}{step}_", cycle, step)
        sent = (last_ipoc - 5000) // step
        assert len(replies) > 0.9 * sent, (len(replies), sent)
        assert all(5000 < i <= last_ipoc and (i - 5000) % step == 0 for i in replies)
        last = replies[max(replies)]
        assert last.tag == "Sen" and last.get("Type") == "ImFree"
        ak = last.find("AK")
        corr = [float(ak.get(a)) for a in AXES]
        # After the jerk-limited ramp: 0.1 rad/s for one cycle, in degrees (to 1e-9: the
        # reply carries 1e-10 deg).
        assert abs(corr[0] - math.degrees(0.1) * cycle) < 1e-9, corr
        assert abs(corr[2] - math.degrees(-0.2) * cycle) < 1e-9, corr
        assert all(abs(c) < 1e-9 for c in (corr[1], corr[3], corr[4], corr[5])), corr
        assert report["malformed"] == 0 and report["sequence_gaps"] == 0, report


def test_the_element_names_and_sensor_type_follow_the_configuration(prefix, tmp_path):
    cfg = tmp_path / "robot.toml"
    cfg.write_text((ROOT / "config" / "irb1400.toml").read_text() + '\n[rsi]\nsensor_type = "MySensor"\n'
                   'position_element = "AxisAct"\ncorrection_element = "RKorr"\n')
    replies, _, report = jog_session(prefix, 0.004, 4, seconds=0.8, config=cfg, position="AxisAct")
    assert replies, report
    r = replies[max(replies)]
    assert r.get("Type") == "MySensor" and r.find("AK") is None
    assert abs(float(r.find("RKorr").get("A1")) - math.degrees(0.1) * 0.004) < 1e-9


def test_malformed_truncated_oversized_and_out_of_order_packets_are_counted_and_never_move(prefix):
    port = free_udp_port()
    d = start(prefix, "run")
    a = start_adapter("rsi", prefix, port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    home = [math.degrees(q) for q in HOME]
    good = rob(100, home)
    nan = rob(101, [float("nan")] + home[1:])
    five = ET.tostring(ET.fromstring(good))  # then drop A6
    five = five.replace(b' A6="' + repr(home[5]).encode() + b'"', b"", 1)
    bad = {
        "malformed": [b"\xff\xfe\x00garbage", b"<Sen><IPOC>1</IPOC></Sen>", good[:-4], good[: len(good) // 2],
                      b"<Rob>" + b"x" * 60000 + b"</Rob>", good + b"<Rob/>"],
        "missing_fields": [good.replace(b"<IPOC>100</IPOC>", b""), good.replace(b"100</IPOC>", b"-3</IPOC>")],
        "bad_joints": [nan, five],
    }
    try:
        # Paced at 1 ms: ten 60 kB datagrams at once overflow a socket's receive buffer
        # on a loaded machine, and a packet the kernel drops is not one the adapter saw.
        for _ in range(10):
            for packets in bad.values():
                for p in packets:
                    sock.send(p)
                    time.sleep(0.001)
        time.sleep(0.2)
        assert exchange(sock, b"", timeout=0.05) == [], "a bad packet was answered"
        # Alive, and good packets, in order or not, come back with a zero correction (no
        # command: nothing moves).
        for ipoc in (200, 196, 204):
            (r,) = exchange(sock, rob(ipoc, home), timeout=0.2)
            assert int(r.find("IPOC").text) == ipoc
            assert all(float(r.find("AK").get(x)) == 0.0 for x in AXES)
    finally:
        sock.close()
        report = adapter_report(a)
        stop(d)
    # The empty datagram sent above to drain is malformed too.
    assert report["malformed"] == 10 * len(bad["malformed"]) + 1, report
    assert report["missing_fields"] == 10 * len(bad["missing_fields"]), report
    assert report["bad_joints"] == 10 * len(bad["bad_joints"]), report
    assert report["sequence_gaps"] >= 2, report
