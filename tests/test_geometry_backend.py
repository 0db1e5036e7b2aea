"""The encoder's one geometry back-end, libigl's AABB tree (stretchskin.encoder.skeleton.first_hits):
exact on shapes whose answer is known, equal to a brute-force cast on a real mesh, and the only
one: the encoder gives the same bytes when trimesh's ray module, embreex, pyembree and rtree
cannot be imported, and never tries to import them; without libigl it says so.
Time and memory are measured by tools/measure_geometry.py, not asserted here."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from stretchskin.encoder import skeleton as sk
from stretchskin.errors import InputError

from conftest import ROOT


def _box(ex, ey, ez):
    """A closed box centred on the origin, 12 triangles (each face split along a diagonal)."""
    import trimesh
    m = trimesh.creation.box(extents=(ex, ey, ez))
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces)


def test_rays_from_the_centre_of_a_box_hit_its_faces_at_the_half_extents():
    v, f = _box(2.0, 4.0, 6.0)
    d = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    # each ray meets its face at the face's centre, on the diagonal that two triangles share
    t = sk.first_hits(v, f, np.zeros((6, 3)), d)
    assert np.allclose(t, [1, 1, 2, 2, 3, 3], rtol=0, atol=1e-12)
    # from outside: the near face, not the far one; pointing away: a miss (inf)
    t = sk.first_hits(v, f, np.array([[-5.0, 0.1, 0.2], [5.0, 0, 0]]), np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    assert abs(t[0] - 4.0) < 1e-12 and t[1] == np.inf
    # directions of any length: the distance, not the ray parameter
    t = sk.first_hits(v, f, np.zeros((2, 3)), np.array([[0, 0, 10.0], [0, -0.5, 0]]))
    assert np.allclose(t, [3, 2], rtol=0, atol=1e-12)


def _brute_force(v, f, o, d):
    """First hit of every ray with every triangle (Moller-Trumbore, both sides), inf for a miss."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2 = (b - a)[None], (c - a)[None]
    dd = d[:, None]
    p = np.cross(dd, e2)
    det = np.sum(e1 * p, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o[:, None] - a[None]
        u = np.sum(s * p, axis=2) * inv
        q = np.cross(s, e1)
        w = np.sum(dd * q, axis=2) * inv
        t = np.sum(e2 * q, axis=2) * inv
    ok = (np.abs(det) > 1e-300) & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
    return np.where(ok, t, np.inf).min(axis=1)


def test_first_hits_equal_a_brute_force_cast_on_a_real_mesh(example):
    v = example["positions"][0].astype(np.float64)
    f = example["faces"]
    rng = np.random.default_rng(7)
    lo, hi = v.min(0), v.max(0)
    o = lo + rng.random((400, 3)) * (hi - lo)
    o[:200] = v[rng.integers(0, len(v), 200)] + 1e-3 * rng.standard_normal((200, 3))
    d = rng.standard_normal((400, 3))
    # half aimed at a point well inside a triangle (not at an edge, where either neighbour or
    # neither may be taken): they hit
    w = rng.uniform(0.2, 0.6, (200, 3))
    w /= w.sum(1, keepdims=True)
    target = np.einsum("rk,rkc->rc", w, v[f[rng.integers(0, len(f), 200)]])
    d[200:] = target - o[200:]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    got = sk.first_hits(v, f, o, d)
    want = _brute_force(v, f, o, d)
    assert 250 < np.isfinite(want).sum() < 400                      # hits and misses both
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    hit = np.isfinite(want)
    # libigl 2.6.3 returns the ray parameter in single precision (relative error below 6e-8)
    assert np.allclose(got[hit], want[hit], rtol=1e-6, atol=0)


def test_sdf_of_a_sphere_is_its_chord_along_the_cone():
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    sdf = sk.shape_diameter(m.vertices, m.faces, rays=7, cone_degrees=25.0)
    # a ray at angle a to the inward normal crosses a sphere of radius r in 2 r cos(a); the median
    # of the normal ray and the six cone rays is the cone's chord
    want = 2 * 2.0 * np.cos(np.radians(25.0))
    assert np.all(np.abs(sdf - want) < 0.01 * want), (sdf.min(), sdf.max(), want)


def test_sdf_of_a_long_box_is_its_thickness():
    v, f = _box(10.0, 1.0, 1.0)
    import trimesh
    m = trimesh.Trimesh(v, f, process=False).subdivide().subdivide().subdivide()
    sdf = sk.shape_diameter(m.vertices, m.faces)
    mid = (np.abs(m.vertices[:, 0]) < 3.0)                     # far from the ends
    face = mid & (np.sum(np.abs(np.abs(m.vertices[:, 1:]) - 0.5) < 1e-9, axis=1) == 1)   # not on an edge
    assert face.sum() > 50
    assert np.allclose(np.median(sdf[face]), 1.0 / np.cos(np.radians(25.0)), rtol=0.05)


def test_bad_rays_and_faces_are_input_errors():
    v, f = _box(1.0, 1.0, 1.0)
    with pytest.raises(InputError, match=r"\[R, 3\]"):
        sk.first_hits(v, f, np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"face 5 is \[.*\], expected vertex indices in 0\.\.7"):
        bad = f.copy()
        bad[5, 1] = 8                                          # libigl would read past the vertices
        sk.first_hits(v, bad, np.zeros((1, 3)), np.ones((1, 3)))
    with pytest.raises(InputError, match="non-zero directions"):
        sk.first_hits(v, f, np.zeros((1, 3)), np.zeros((1, 3)))
    assert sk.first_hits(v, f[:0], np.zeros((2, 3)), np.ones((2, 3))).tolist() == [np.inf, np.inf]


def test_without_libigl_the_shape_diameter_says_which_package_to_install(monkeypatch):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=1)
    monkeypatch.setitem(sys.modules, "igl", None)               # import igl raises ImportError
    with pytest.raises(ModuleNotFoundError, match=r"libigl \(import name igl\).*pip install libigl==2\.6\.3") as e:
        sk.shape_diameter(m.vertices, m.faces)
    assert e.value.name == "igl"


BLOCKED = ("trimesh.ray", "embreex", "pyembree", "rtree")
_CHILD = r"""
import hashlib, json, sys
blocked = %r
tried = []
class Block:
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + ".") for b in blocked):
            tried.append(name)
            raise ImportError(f"{name} is blocked by the test")
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, %r)
import make_golden
outs = make_golden.outputs()
print(json.dumps({"tried": tried, "igl": "igl" in sys.modules,
                  "sha": {k: hashlib.sha256(b).hexdigest() for k, b in outs.items()}}))
"""


def test_encoder_gives_the_same_bytes_without_any_optional_geometry_package():
    import hashlib

    import make_golden
    here = {k: hashlib.sha256(b).hexdigest() for k, b in make_golden.outputs().items()}
    run = subprocess.run([sys.executable, "-c", _CHILD % (BLOCKED, str(ROOT / "tools"))],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    child = json.loads(run.stdout.strip().splitlines()[-1])
    assert child["tried"] == []          # no fallback path even asks for another back-end
    assert child["igl"]                  # the rays were cast by libigl
    assert child["sha"] == here
