"""The Python client against a real `servoloop run` daemon on its own iceoryx2 prefix."""

import ctypes
import json
import math
import subprocess
import time
import tomllib

import numpy as np

import servoloop_client as sc
from conftest import ROOT, servoloop_bin

HOME = [0.3, 0.2, -0.3, 0.4, 0.9, 0.2]


def dh_jacobian(q):
    """Geometric Jacobian of the tool point from the DH table in config/irb1400.toml, written
    independently of the Rust code: T_i = Rz(q + offset) Tz(d) Tx(a) Rx(alpha)."""
    cfg = tomllib.loads((ROOT / "config" / "irb1400.toml").read_text())
    T = np.eye(4)
    origins, axes = [T[:3, 3].copy()], [T[:3, 2].copy()]
    for qi, j in zip(q, cfg["joints"]):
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


def test_layout_matches_the_rust_side():
    dump = json.loads(subprocess.check_output([servoloop_bin(), "contract", "--json"]))
    assert dump["iceoryx2_version"] == "0.10.0"
    classes = {c.type_name(): c for c in
               (sc.JointState, sc.TwistCommand, sc.JointJogCommand, sc.JointRates, sc.LatencySummary, sc.ServoStatus)}
    assert set(classes) == {t["type_name"] for t in dump["types"]}
    for t in dump["types"]:
        cls = classes[t["type_name"]]
        assert ctypes.sizeof(cls) == t["size"], t["type_name"]
        assert ctypes.alignment(cls) == t["align"], t["type_name"]
        assert [f[0] for f in cls._fields_] == [f["name"] for f in t["fields"]], t["type_name"]
        for f in t["fields"]:
            assert getattr(cls, f["name"]).offset == f["offset"], (t["type_name"], f["name"])
            assert getattr(cls, f["name"]).size == f["size"], (t["type_name"], f["name"])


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
    good = lambda: client.send_twist([0.02, 0, 0], [0, 0, 0])
    before, _ = pump(client, lambda r, s: r.status == 0 and r.command_seq >= 1, each=good)
    bad = lambda: client.send_twist([float("nan"), 0, 0], [0, 0, 0])
    rates, status = pump(client, lambda r, s: s is not None and s.rejected_twist >= 3
                         and sc.STATUS_NAMES[r.status] == "INVALID_INPUT", each=bad)
    assert rates.command_seq == before.command_seq, "the last good command stays in force"
    assert np.allclose(rates.velocity[:6], before.velocity[:6], atol=1e-12)
    assert status.last_reject_channel == 2 and status.last_reject_reason == 1


def test_jog_and_waiting_for_the_rates_event(daemon, prefix):
    client = sc.Client(iceoryx_prefix=prefix)
    jog = [0.1, 0.0, 0.0, 0.0, 0.0, -0.2]
    pump(client, lambda r, s: abs(r.velocity[0] - 0.1) < 1e-12 and r.flags == 0, each=lambda: client.send_jog(jog))
    client.publish_joint_state(HOME)
    assert client.wait_for_rates(1.0), "the daemon notifies joint_rates every tick"
