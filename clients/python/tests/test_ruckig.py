"""The jerk-limited output stage against an independent implementation: Ruckig (PyPI
`ruckig`, velocity control interface, phase synchronisation) computes the time-optimal
jerk-limited ramp between two joint-rate vectors; a real daemon (triggered mode: one tick
per joint state, so the ramp is counted in ticks exactly) ramps between the same vectors
through the public contract, driven by jog commands.

Tolerances, from the issue: servoloop's ramp time within 1.05 x Ruckig's + 2 ticks (a
discrete law at 1 kHz against a continuous one; the law is time-optimal on the tick grid,
so the excess is the rounding of each phase to whole ticks), and no limit Ruckig respects
is broken on any tick (relative 1e-9: rounding of the differences of O(1) rates).

When Ruckig cannot synchronise the phases (different joints limit the acceleration and the
jerk), it falls back to time synchronisation, whose joints leave the straight line: then
no straight-line ramp can match it, and the oracle for servoloop's straight-line law is
Ruckig's one-dimensional ramp along the line with the line's limits (the tightest joint's
`limit_i / |u_i|`), and servoloop is never faster than Ruckig's unconstrained optimum."""

import tomllib
import time

import numpy as np
import pytest
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

import servoloop_client as sc
from conftest import ROOT, start, stop

HOME = [0.3, 0.2, -0.3, 0.4, 0.9, 0.2]
DT = 1e-3


def limits():
    cfg = tomllib.loads((ROOT / "config" / "irb1400.toml").read_text())
    v = np.array([j["velocity_limit"] for j in cfg["joints"]])
    a = np.array([j["acceleration_limit"] for j in cfg["joints"]])
    jerk = np.array([j["jerk_limit"] for j in cfg["joints"]])
    return v, a, jerk


def ruckig_ramp(v0, v1, amax, jmax, sync=Synchronization.Phase):
    n = len(v0)
    inp = InputParameter(n)
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = sync
    inp.current_position = [0.0] * n
    inp.current_velocity = list(v0)
    inp.current_acceleration = [0.0] * n
    inp.target_velocity = list(v1)
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = [10.0] * n
    inp.max_acceleration = list(amax)
    inp.max_jerk = list(jmax)
    traj = Trajectory(n)
    assert Ruckig(n).calculate(inp, traj) == Result.Working
    return traj


def is_straight(traj, v0, v1):
    """Ruckig's profile stays on the line from v0 to v1 (phase synchronisation held)."""
    d = np.array(v1) - np.array(v0)
    u = d / np.linalg.norm(d)
    for k in range(1, 20):
        _, vel, _ = traj.at_time(traj.duration * k / 20)
        off = np.array(vel) - np.array(v0)
        if np.linalg.norm(off - u * off.dot(u)) > 1e-9 * max(1.0, np.linalg.norm(d)):
            return False
    return True


@pytest.fixture
def triggered(prefix):
    proc = start(prefix, "run", "--mode", "triggered")
    yield proc
    stop(proc)


# Every answer must be one step of DT. The output stage steps on a wall-clock budget
# (docs/output-stage.md): a sample that comes sooner than 0.75 of a period after the
# previous step is answered with the previous rates, so each sample goes out at least 1.1
# periods after the daemon's previous tick (its answer's stamp, CLOCK_MONOTONIC like
# time.monotonic); and a tick takes more than one step only when the daemon measures a
# controller slower than its rate: the median of a block of 16 intervals at 1.85 periods or
# more, in force until the next block. So a case during which any 16 intervals in a row
# (those of the ramp and the 32 before it) had a median of SLOW or more (a sender the
# machine held up for a while) may not be one step per answer, and is run again. One late
# interval alone changes nothing.
PAUSE = 1.1 * DT
SLOW = 1.7 * DT
RETRIES = 50
_next_send = [0.0]
_intervals = []
_last_stamp = [None]


def slow_lately():
    """Some 16 intervals in a row among the last 32 between answers had a median of SLOW
    or more: the daemon's steps per sample come from its last full block of 16, which lies
    within the last 32 intervals."""
    return any(
        float(np.median(_intervals[k : k + 16])) >= SLOW for k in range(0, len(_intervals) - 15)
    )


def tick(client, jog):
    """One joint state and its answer: (the rates, the answer's stamp in s)."""
    while time.monotonic() < _next_send[0]:
        pass
    client.send_jog(list(jog))
    seq = client.publish_joint_state(HOME)
    rates = client.wait_for_answer(seq, timeout_s=1.0, spin_s=0.0002)
    assert rates is not None, f"no answer to joint state {seq}"
    _next_send[0] = rates.stamp_ns * 1e-9 + PAUSE
    if _last_stamp[0] is not None:
        _intervals.append(rates.stamp_ns * 1e-9 - _last_stamp[0])
        del _intervals[:-32]
    _last_stamp[0] = rates.stamp_ns * 1e-9
    return np.array(rates.velocity[:6]), rates.stamp_ns * 1e-9


def ramp(client, v0, v1, case):
    """Steady at v0, then the answers until v1: (every answer's rates from two at v0, the
    answers the ramp took), or None when the sender was slow for a while (`slow_lately`)."""
    # Steady: two answers in a row at v0, so the daemon's own acceleration is zero too (an
    # answer that arrives at v0 may still carry the last step's acceleration).
    held = 0
    for _ in range(2000):
        r, _ = tick(client, v0)
        held = held + 1 if np.array_equal(r, v0) else 0
        if held >= 2:
            break
    assert held >= 2, f"case {case}: never steady at the start rate"
    slow = slow_lately()
    seen = [v0, v0]
    for k in range(1, 3000):
        r, _ = tick(client, v1)
        slow = slow or slow_lately()
        seen.append(r)
        if np.array_equal(r, v1):
            return None if slow else (seen, k)
    raise AssertionError(f"case {case}: never reached the target")


def test_ramp_times_match_ruckigs_phase_synchronised_minimum(triggered, prefix):
    vmax, amax, jmax = limits()
    client = sc.Client(iceoryx_prefix=prefix)
    rng = np.random.default_rng(1234)
    phase_synced = line_oracle = 0
    worst = 0.0
    for case in range(24):
        # Within 0.6 of the velocity limits: faster, the position stage would cap joint 5
        # held at HOME (1.1 rad from its bound), which is not the ramp under test.
        v0 = rng.uniform(-0.6, 0.6, 6) * vmax * (case % 3 != 0)  # every third from rest
        v1 = rng.uniform(-0.6, 0.6, 6) * vmax
        # Steady at v0 first (zero acceleration: Ruckig's start state).
        for _ in range(RETRIES):
            ran = ramp(client, v0, v1, case)
            if ran is not None:
                break
        assert ran is not None, f"case {case}: the sender was slow in each of {RETRIES} tries"
        seen, ticks = ran
        # Every tick inside the limits Ruckig was given.
        v = np.array(seen)
        acc = np.diff(v, axis=0) / DT
        jerk = np.diff(acc, axis=0) / DT
        assert np.all(np.abs(acc) <= amax * (1 + 1e-9)), f"case {case}: acceleration {np.abs(acc).max(axis=0)}"
        assert np.all(np.abs(jerk) <= jmax * (1 + 1e-9)), f"case {case}: jerk {np.abs(jerk).max(axis=0)}"
        # The ramp in seconds: `ticks` published steps of dt from v0 to v1.
        t_servo = ticks * DT
        traj = ruckig_ramp(v0, v1, amax, jmax)
        if is_straight(traj, v0, v1):
            phase_synced += 1
            bound = traj.duration
        else:
            line_oracle += 1
            d = v1 - v0
            u = np.abs(d) / np.linalg.norm(d)
            nz = u > 0
            a_line = np.min(amax[nz] / u[nz])
            j_line = np.min(jmax[nz] / u[nz])
            bound = ruckig_ramp([0.0], [np.linalg.norm(d)], [a_line], [j_line]).duration
            # Never faster than any jerk-limited ramp can be.
            assert t_servo >= traj.duration - DT, f"case {case}: {t_servo} s beats Ruckig's {traj.duration} s"
        assert t_servo <= 1.05 * bound + 2 * DT, f"case {case}: {t_servo} s against Ruckig's {bound} s"
        worst = max(worst, (t_servo - 2 * DT) / bound)
    print(f"phase-synchronised cases {phase_synced}, line-oracle cases {line_oracle}, "
          f"worst (t - 2 ticks) / ruckig {worst:.4f}")
    assert phase_synced >= 5, "the sample must include phase-synchronisable cases"
