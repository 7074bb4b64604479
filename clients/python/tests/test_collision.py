"""An independent oracle for the collision layer's distances: coal (the maintained
hpp-fcl, PyPI `coal`, a test dependency only).

1. Primitive pairs: a sphere or capsule against a sphere, capsule, half-space or oriented
   box, at a few thousand seeded random placements, through `servoloop collision --query`
   (the same functions the daemon calls every tick). Separated pairs must agree with coal's
   distance to 1e-9; overlapping ones in sign (coal's penetration depth for a box comes
   from EPA, an iterative estimate, and servoloop's from the box's face distances).
2. The whole robot: the Panda's bodies as servoloop reads them from panda.urdf's
   <collision> cylinders (each the capsule on its axis with its radius), placed by
   Pinocchio's forward kinematics, against every self pair `servoloop analyze --json`
   reports near at random configurations, to 1e-9.

1e-9: the closed forms evaluate O(10) products of O(1) numbers (a few ulp of a metre);
coal's GJK, run with a 1e-12 tolerance, converges to about 1e-11 on these shapes. A wrong
closest feature, a sign or a frame error shows as O(1 mm) or more.
"""

import json
import pathlib
import subprocess
import xml.etree.ElementTree as ET

import coal
import numpy as np
import pinocchio as pin

from conftest import ROOT, servoloop_bin

TOL = 1e-9
PAIRS = 3000


def z_to(d):
    """A rotation taking z onto the unit vector d."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    c = float(np.dot(z, d))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1 / (1 + c))


def transform(R, p):
    T = coal.Transform3s()
    T.setRotation(np.asarray(R, dtype=float))
    T.setTranslation(np.asarray(p, dtype=float))
    return T


def coal_swept(a, b, r):
    a, b = np.asarray(a), np.asarray(b)
    L = np.linalg.norm(b - a)
    if L == 0:
        return coal.Sphere(r), transform(np.eye(3), a)
    return coal.Capsule(r, L), transform(z_to((b - a) / L), (a + b) / 2)


def coal_distance(g1, T1, g2, T2):
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = 1e-12
    res = coal.DistanceResult()
    return coal.distance(g1, T1, g2, T2, req, res)


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_pair(rng, kind):
    """(servoloop JSON pair, coal body, coal other)."""
    r = float(rng.uniform(0.01, 0.3))
    a = rng.uniform(-1, 1, 3)
    b = a if rng.random() < 0.3 else a + rng.uniform(-0.6, 0.6, 3)
    body_json = {"capsule": {"a": a.tolist(), "b": b.tolist(), "radius": r}}
    body = coal_swept(a, b, r)
    if kind == "sphere":
        c, rr = rng.uniform(-1.5, 1.5, 3), float(rng.uniform(0.01, 0.4))
        return [body_json, {"sphere": {"center": c.tolist(), "radius": rr}}], body, coal_swept(c, c, rr)
    if kind == "capsule":
        c = rng.uniform(-1.5, 1.5, 3)
        d = c + rng.uniform(-0.8, 0.8, 3)
        rr = float(rng.uniform(0.01, 0.4))
        return [body_json, {"capsule": {"a": c.tolist(), "b": d.tolist(), "radius": rr}}], body, coal_swept(c, d, rr)
    if kind == "halfspace":
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        p = rng.uniform(-1.5, 1.5, 3)
        # coal's half-space is {x : n . x <= d}; servoloop's {x : n . (x - p) <= 0}.
        other = (coal.Halfspace(n, float(n @ p)), coal.Transform3s())
        return [body_json, {"halfspace": {"point": p.tolist(), "normal": n.tolist()}}], body, other
    R = random_rotation(rng)
    c = rng.uniform(-1.5, 1.5, 3)
    half = rng.uniform(0.05, 0.5, 3)
    other = (coal.Box(*(2 * half)), transform(R, c))
    box = {"box": {"center": c.tolist(), "rotation": R.reshape(-1).tolist(), "half": half.tolist()}}
    return [body_json, box], body, other


def query(pairs):
    out = subprocess.run(
        [str(servoloop_bin()), "collision", "--query"],
        input=json.dumps(pairs), capture_output=True, text=True, check=True,
    )
    return json.loads(out.stdout)


def test_primitive_distances_agree_with_coal():
    rng = np.random.default_rng(29)
    kinds = ["sphere", "capsule", "halfspace", "box"]
    cases = [random_pair(rng, kinds[k % 4]) for k in range(PAIRS)]
    got = query([c[0] for c in cases])
    separated = {k: 0 for k in kinds}
    for k, ((pair, (g1, T1), (g2, T2)), res) in enumerate(zip(cases, got)):
        expected = coal_distance(g1, T1, g2, T2)
        d = res["distance"]
        kind = kinds[k % 4]
        if expected > 1e-3:
            separated[kind] += 1
            assert abs(d - expected) <= TOL, (kind, pair, d, expected)
            # The points are where the distance is: body point minus radius along n.
            n = np.array(res["normal"])
            assert abs(np.linalg.norm(n) - 1) < 1e-12
        elif expected < -1e-3:
            assert d < 0, (kind, pair, d, expected)
            if kind in ("sphere", "capsule", "halfspace"):
                # Exact for these on both sides (no EPA).
                assert abs(d - expected) <= 1e-7, (kind, pair, d, expected)
    # Every kind was tested on enough separated placements to mean something.
    assert min(separated.values()) > 250, separated


def panda_bodies():
    """(link name, [(origin 4x4, radius, length)]) from panda.urdf's <collision> cylinders."""
    urdf = ROOT / "config" / "robots" / "panda.urdf"
    root = ET.parse(urdf).getroot()
    bodies = {}
    for link in root.findall("link"):
        for col in link.findall("collision"):
            o = col.find("origin")
            xyz = [float(v) for v in o.get("xyz").split()]
            rpy = [float(v) for v in o.get("rpy").split()]
            cyl = col.find("geometry/cylinder")
            M = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
            bodies.setdefault(link.get("name"), []).append((M, float(cyl.get("radius")), float(cyl.get("length"))))
    return urdf, bodies


def test_whole_robot_distances_agree_with_coal_on_pinocchio_kinematics():
    urdf, bodies = panda_bodies()
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    toml = ROOT / "config" / "robots" / "panda.toml"
    rng = np.random.default_rng(7)
    lo, hi = model.lowerPositionLimit[:7], model.upperPositionLimit[:7]
    compared = 0
    for _ in range(60):
        q = rng.uniform(lo, hi)
        qfull = pin.neutral(model)
        qfull[:7] = q
        pin.forwardKinematics(model, data, qfull)
        pin.updateFramePlacements(model, data)
        out = subprocess.run(
            [str(servoloop_bin()), "--config", str(toml), "analyze", "--joints",
             ",".join(repr(float(x)) for x in q), "--json"],
            capture_output=True, text=True, check=True,
        )
        pairs = json.loads(out.stdout)["collision"]["pairs"]

        def place(name):
            link, k = name.split("#")
            M, r, L = bodies[link][int(k)]
            W = data.oMf[model.getFrameId(link)] * M
            a = W.act(np.array([0, 0, -L / 2]))
            b = W.act(np.array([0, 0, L / 2]))
            return coal_swept(a, b, r)

        for p in pairs:
            if "#" not in p["other"]:
                continue
            (g1, T1), (g2, T2) = place(p["body"]), place(p["other"])
            expected = coal_distance(g1, T1, g2, T2)
            # A near capsule also reports its ends as contacts (docs/collision.md); those
            # are the ends' distances, at least the pair's.
            assert p["distance"] >= expected - TOL, (p, expected)
            compared += 1
        # The pair's own distance is among its contacts: the least of them.
        by_pair = {}
        for p in pairs:
            if "#" in p["other"]:
                key = (p["body"], p["other"]) if p["body"] < p["other"] else (p["other"], p["body"])
                by_pair[key] = min(by_pair.get(key, np.inf), p["distance"])
        for (x, y), d in by_pair.items():
            (g1, T1), (g2, T2) = place(x), place(y)
            assert abs(d - coal_distance(g1, T1, g2, T2)) <= TOL, (x, y, d)
    assert compared > 50, compared
