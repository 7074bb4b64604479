"""The capsules servoloop fits to a URDF's collision meshes, checked against coal (PyPI,
a test dependency only) on two robots as their makers publish them (example-robot-data's
Panda, franka_description's STL meshes, and UR5, ur_description's): coal reads the meshes
itself (assimp) and measures the distance from 10,000 random points per link to the mesh
(its BVH of the triangles), and servoloop's body (`check --json`, each capsule in its
link's frame) must be at least as near from every point, to 1e-9 m: the capsules hold the
mesh's surface, so from anywhere the nearest point of the surface is inside a capsule.
No mesh vertex lies outside the capsules (coal's vertex list, not servoloop's reading).

1e-9 m: the fit's radius is the farthest vertex's distance plus 0.1 nm, and both sides
compute distances of O(0.1 m) in double precision (1e-16 relative); what the bound
catches is a vertex or an edge left out (millimetres), a frame or scale wrong (centimetres).
The tightness per link, printed, is the excess of the capsules over the mesh: how much
nearer a point outside both is to the capsules than to the mesh, mean and worst.
"""

import json
import math
import pathlib
import subprocess
import xml.etree.ElementTree as ET

import coal
import numpy as np
import pytest

from conftest import servoloop_bin
from test_pinocchio import ERD

POINTS = 10_000
TOL = 1e-9


def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def link_meshes(urdf):
    """Per link: the (mesh path, rotation, translation, scale) of its <collision> meshes,
    read from the URDF with ElementTree (package:// resolved at example-robot-data)."""
    out = {}
    for link in ET.parse(urdf).getroot().iter("link"):
        for col in link.iter("collision"):
            mesh = col.find("geometry/mesh")
            if mesh is None:
                continue
            o = col.find("origin")
            xyz = [float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
            rpy = [float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            scale = [float(x) for x in mesh.get("scale", "1 1 1").split()]
            name = mesh.get("filename").removeprefix("package://example-robot-data/robots/")
            out.setdefault(link.get("name"), []).append((ERD / name, rpy_matrix(*rpy), np.array(xyz), np.array(scale)))
    return out


def capsule_distance(p, caps):
    """Signed distance from p to the union of capsules (a, b, radius)."""
    best = math.inf
    for a, b, r in caps:
        d = b - a
        t = 0.0 if not d.any() else min(1.0, max(0.0, float(np.dot(p - a, d) / np.dot(d, d))))
        best = min(best, float(np.linalg.norm(p - (a + t * d))) - r)
    return best


@pytest.mark.parametrize("rel,tip", [
    ("panda_description/urdf/panda.urdf", "panda_hand_tcp"),
    ("ur_description/urdf/ur5_robot.urdf", "tool0"),
])
def test_the_fitted_capsules_are_never_farther_than_the_mesh_from_any_point(rel, tip):
    urdf = ERD / rel
    out = subprocess.run([str(servoloop_bin()), "--urdf", str(urdf), "--tip-link", tip, "check", "--json"],
                         capture_output=True, text=True, check=True)
    bodies = json.loads(out.stdout)["collision"]["bodies"]
    meshes = link_meshes(urdf)
    fitted = {b["link"] for b in bodies if b["source"].startswith("fitted")}
    on_chain = {b["link"] for b in bodies}
    assert fitted == on_chain and fitted <= set(meshes), (fitted, on_chain)
    rng = np.random.default_rng(1)
    sphere = coal.Sphere(1e-300)
    for link in sorted(fitted):
        caps = [(np.array(b["a"]), np.array(b["b"]), b["radius"]) for b in bodies if b["link"] == link]
        models, verts = [], []
        for path, R, t, s in meshes[link]:
            m = coal.MeshLoader().load(str(path), s)
            models.append((m, coal.Transform3s(R, t)))
            verts.append(np.asarray(m.vertices()) @ R.T + t)
        verts = np.vstack(verts)
        outside = max(capsule_distance(v, caps) for v in verts)
        assert outside <= TOL, f"{link}: a vertex {outside:.3e} m outside the capsules"
        lo, hi = verts.min(axis=0) - 0.1, verts.max(axis=0) + 0.1
        excess, worst_gap = [], -math.inf
        for p in rng.uniform(lo, hi, size=(POINTS, 3)):
            d_mesh = min(coal.distance(m, T, sphere, coal.Transform3s(np.eye(3), p),
                                       coal.DistanceRequest(), coal.DistanceResult()) for m, T in models)
            d_caps = capsule_distance(p, caps)
            worst_gap = max(worst_gap, d_caps - d_mesh)
            if d_caps > 0:
                excess.append(d_mesh - d_caps)
        assert worst_gap <= TOL, f"{link}: a point {worst_gap:.3e} m nearer the mesh than the capsules"
        print(f"{rel} {link}: {len(caps)} capsule(s), {len(verts)} vertices inside; excess over the mesh "
              f"mean {1e3 * np.mean(excess):.1f} mm, worst {1e3 * max(excess):.1f} mm ({len(excess)} points outside)")
