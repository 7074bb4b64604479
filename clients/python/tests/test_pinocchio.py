"""An independent oracle for the kinematics: Pinocchio (PyPI `pin`, a test dependency only)
loads the very same URDF files and must give the same forward kinematics and geometric
Jacobian as `servoloop analyze --json` to 1e-10, at a few hundred random configurations
per robot: the shipped robots (config/robots/*.toml) and URDFs the project did not write
(example-robot-data's UR5, Panda and Kinova, as their authors publish them, with meshes,
gazebo and transmission tags).

Frames: servoloop's Jacobian is the geometric one of the tip link's origin in the base
link's frame, rows [vx vy vz wx wy wz]: Pinocchio's frame Jacobian in LOCAL_WORLD_ALIGNED
(the base link is the URDF's root, Pinocchio's world). 1e-10: both evaluate the same
products of O(1) numbers in double precision (a few ulp of ~1 m), so 1e-10 leaves four
orders of margin while any modelling difference (a wrong sign, an rpy convention, a folded
fixed joint) shows as O(0.01) or more.
"""

import json
import pathlib
import subprocess
import sysconfig
import tomllib

import numpy as np
import pinocchio as pin
import pytest

from conftest import ROOT, servoloop_bin

TOL = 1e-10
CONFIGS = 200

ERD = pathlib.Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"


def analyze(source_args, q):
    out = subprocess.run(
        [str(servoloop_bin()), *source_args, "analyze", "--joints", ",".join(repr(float(x)) for x in q), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout)


def compare(source_args, urdf, tip, joint_names, lower, upper, seed):
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    frame = model.getFrameId(tip)
    assert frame < len(model.frames), f"{tip} not in {urdf}"
    ids = [model.getJointId(n) for n in joint_names]
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(CONFIGS):
        q = [rng.uniform(max(lo, -np.pi), min(hi, np.pi)) for lo, hi in zip(lower, upper)]
        qp = pin.neutral(model)
        for jid, x in zip(ids, q):
            j = model.joints[jid]
            if j.nq == 2:  # a continuous joint: Pinocchio stores (cos, sin)
                qp[j.idx_q], qp[j.idx_q + 1] = np.cos(x), np.sin(x)
            else:
                qp[j.idx_q] = x
        pin.framesForwardKinematics(model, data, qp)
        placement = data.oMf[frame]
        J = pin.computeFrameJacobian(model, data, qp, frame, pin.LOCAL_WORLD_ALIGNED)
        J = J[:, [model.joints[j].idx_v for j in ids]]
        got = analyze(source_args, q)
        dp = np.abs(np.array(got["position"]) - placement.translation).max()
        dr = np.abs(np.array(got["rotation"]) - placement.rotation).max()
        dj = np.abs(np.array(got["jacobian"]) - J).max()
        worst = max(worst, dp, dr, dj)
        assert dp < TOL and dr < TOL and dj < TOL, f"{urdf.name} q={q}: |dp| {dp:e} |dR| {dr:e} |dJ| {dj:e}"
    return worst


@pytest.mark.parametrize("robot", ["ur5e", "panda", "iiwa14", "irb1400"])
def test_shipped_robots_match_pinocchio(robot):
    toml_path = ROOT / "config" / "robots" / f"{robot}.toml"
    cfg = tomllib.loads(toml_path.read_text())
    urdf = toml_path.parent / cfg["robot"]["urdf"]
    check = subprocess.run(
        [str(servoloop_bin()), "--config", str(toml_path), "contract", "--json"], capture_output=True, text=True, check=True
    )
    assert check.returncode == 0
    # The joint names and ranges as servoloop reads them, from `analyze` at the centre.
    model = pin.buildModelFromUrdf(str(urdf))
    names = [n for n in model.names[1:] if model.joints[model.getJointId(n)].nq == 1]
    chain_names = [n for n in names if "finger" not in n]
    lower = [model.lowerPositionLimit[model.joints[model.getJointId(n)].idx_q] for n in chain_names]
    upper = [model.upperPositionLimit[model.joints[model.getJointId(n)].idx_q] for n in chain_names]
    worst = compare(["--config", str(toml_path)], urdf, cfg["robot"]["tip_link"], chain_names, lower, upper, 7)
    print(f"{robot}: worst |difference| {worst:.1e} over {CONFIGS} configurations")


# (file, tip link, elements servoloop must read past: what makes them "as published")
THIRD_PARTY = [
    ("ur_description/urdf/ur5_robot.urdf", "tool0", ["<mesh", "<gazebo", "<transmission"]),
    ("panda_description/urdf/panda.urdf", "panda_hand_tcp", ["<mesh", "<mimic", "<dynamics"]),
    ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", ["<mesh", "<transmission"]),
]


def kept_fit(urdf, tip, tmp_path):
    """A configuration as a user keeps one: config/urdf_defaults.toml naming the URDF, and
    the bodies `collision --fit` printed for its mesh links. Loading it reads no mesh
    (each link has its [[collision.bodies]]), so the 200 `analyze` runs below do not fit
    the meshes 200 times; and the printed TOML is shown to load."""
    fit = subprocess.run([str(servoloop_bin()), "--urdf", str(urdf), "--tip-link", tip, "collision", "--fit"],
                         capture_output=True, text=True, check=True).stdout
    assert "[[collision.bodies]]" in fit, fit
    defaults = (ROOT / "config" / "urdf_defaults.toml").read_text()
    robot = f'[robot]\nurdf = "{urdf}"\ntip_link = "{tip}"\n'
    config = tmp_path / "robot.toml"
    config.write_text(defaults.replace("[robot]\n", robot, 1) + fit)
    return config


@pytest.mark.parametrize("rel,tip,tags", THIRD_PARTY)
def test_third_party_urdfs_match_pinocchio(rel, tip, tags, tmp_path):
    urdf = ERD / rel
    assert urdf.is_file(), f"example-robot-data is installed (the `test` extra of pyproject.toml): {urdf}"
    text = urdf.read_text()
    for tag in tags:
        assert tag in text, f"{rel} has {tag}"
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    # The movable joints on the path root -> tip, in order, as Pinocchio sees them.
    frame = model.getFrameId(tip)
    jid = model.frames[frame].parentJoint
    path = []
    while jid > 0:
        path.append(jid)
        jid = model.parents[jid]
    path.reverse()
    names = [model.names[j] for j in path]
    # Continuous joints (nq = 2 in Pinocchio) are unbounded: sample a whole turn.
    lower = [model.lowerPositionLimit[model.joints[j].idx_q] if model.joints[j].nq == 1 else -np.pi for j in path]
    upper = [model.upperPositionLimit[model.joints[j].idx_q] if model.joints[j].nq == 1 else np.pi for j in path]
    worst = compare(["--config", str(kept_fit(urdf, tip, tmp_path))], urdf, tip, names, lower, upper, 11)
    print(f"{rel}: {len(names)} joints, worst |difference| {worst:.1e}")
    del data
