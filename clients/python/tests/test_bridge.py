"""The Zenoh bridge from Python: the remote examples (eclipse-zenoh from PyPI) against a
real daemon, simulator and `servoloop bridge` on 127.0.0.1 (peer mode, multicast scouting
off on both sides, so nothing leaves the machine). Needs a servoloop built with the
`zenoh` feature, as scripts/test.sh builds it."""

import json
import socket
import subprocess
import sys
import time

import servoloop_client as sc
from conftest import ROOT, start, stop

EXAMPLES = ROOT / "clients" / "python" / "examples"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def example(name, *args, **kw):
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                          env={"PYTHONPATH": str(ROOT / "clients" / "python")}, **kw)


def test_remote_dashboard_decodes_the_fleets_status(prefix):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    d = start(prefix, "run")
    s = start(prefix, "sim")
    b = start(prefix, "bridge", "--listen", endpoint, "--robot", "irb1400")
    try:
        out = example("remote_dashboard.py", "--connect", endpoint, "--json", "--count", "25", "--duration", "20",
                      timeout=60)
        assert out.returncode == 0, out.stderr
        rows = [json.loads(line) for line in out.stdout.splitlines()]
        assert len(rows) == 25, out.stdout
        # Every field decoded with the client's own ServoStatus: the robot's name from the
        # key, the contract version, a live loop at its configured rate.
        assert all(r["robot"] == "irb1400" and r["contract_version"] == sc.CONTRACT_VERSION for r in rows)
        assert all(r["rate_hz"] == 1000.0 for r in rows)
        seqs = [r["seq"] for r in rows]
        assert seqs == sorted(seqs) and len(set(seqs)) == 25
        assert rows[-1]["ticks"] > rows[0]["ticks"]
        # Status every 20 ms: 25 samples span about 0.5 s of ticks at 1 kHz.
        assert 300 < rows[-1]["ticks"] - rows[0]["ticks"] < 1500
        assert all(r["wall_clock"] for r in rows), "the bridge timestamps every sample"
    finally:
        stop(b, s, d)


def test_remote_teleop_moves_the_arm_until_it_stops(prefix):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    d = start(prefix, "run")
    s = start(prefix, "sim")
    b = start(prefix, "bridge", "--listen", endpoint, "--robot", "irb1400", "--accept-commands")
    client = sc.Client("irb1400", prefix, node_name="bridge-py-test")
    try:
        teleop = subprocess.Popen([sys.executable, str(EXAMPLES / "remote_teleop.py"), "--connect", endpoint,
                                   "--twist", "0.02,0,0,0,0,0.05"],
                                  env={"PYTHONPATH": str(ROOT / "clients" / "python")},
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        moving = None
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and moving is None:
            client.wait_for_rates(0.05)
            r = client.latest_rates()
            if r is not None and r.command_seq > 0 and any(abs(v) > 1e-4 for v in r.velocity):
                moving = r
        assert moving is not None, "the remote twist never moved the arm"
        teleop.kill()
        teleop.wait(timeout=10)
        # The sender is gone: COMMAND_TIMEOUT, and the rates come down to zero.
        deadline = time.monotonic() + 5
        stopped = None
        while time.monotonic() < deadline and stopped is None:
            client.wait_for_rates(0.05)
            r = client.latest_rates()
            if r is not None and sc.STATUS_NAMES.get(r.status) == "COMMAND_TIMEOUT" and not any(r.velocity):
                stopped = r
        assert stopped is not None, "no timeout stop after the sender was killed"
    finally:
        client = None
        stop(b, s, d)
