"""The encoder's one geometry back-end (stretchskin.encode.raycast): exact on shapes whose answer
is known, equal to a brute-force cast on a real mesh, and the only one: the encoder gives the same
bytes when trimesh, embreex, rtree and libigl cannot be imported, and never tries to import them.
Time and memory are measured by tools/measure_geometry.py, not asserted here."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from stretchskin.encode import raycast as rc
from stretchskin.encode import skeleton as sk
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
    t = rc.first_hits(rc.build_bvh(v, f), np.zeros((6, 3)), d)
    assert np.allclose(t, [1, 1, 2, 2, 3, 3], rtol=0, atol=1e-12)
    # from outside: the near face, not the far one; pointing away: a miss
    t = rc.first_hits(rc.build_bvh(v, f), np.array([[-5.0, 0.1, 0.2], [5.0, 0, 0]]),
                      np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    assert abs(t[0] - 4.0) < 1e-12 and t[1] == np.inf
    # t_min skips the first face
    t = rc.first_hits(rc.build_bvh(v, f), np.array([[-5.0, 0.1, 0.2]]), np.array([[1.0, 0, 0]]), t_min=4.5)
    assert abs(t[0] - 6.0) < 1e-12


def test_first_hits_equal_a_brute_force_cast_on_a_real_mesh(example, monkeypatch):
    v = example["positions"][0].astype(np.float64)
    f = example["faces"]
    rng = np.random.default_rng(7)
    lo, hi = v.min(0), v.max(0)
    o = lo + rng.random((600, 3)) * (hi - lo)
    o[:300] = v[rng.integers(0, len(v), 300)] + 1e-3 * rng.standard_normal((300, 3))
    d = rng.standard_normal((600, 3))
    d[300:] = v[rng.integers(0, len(v), 300)] - o[300:]          # aimed at the body: they hit
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # small blocks, so that the traversal's stack of pending blocks is exercised
    monkeypatch.setattr(rc, "PAIR_BLOCK", 257)
    monkeypatch.setattr(rc, "TEST_BLOCK", 300)
    bvh = rc.build_bvh(v, f)
    got = rc.first_hits(bvh, o, d)
    ray = np.repeat(np.arange(len(o)), len(f))
    tri = np.tile(np.arange(len(f)), len(o))
    want = rc._triangle_hits(bvh, tri, o[ray], d[ray], 0.0).reshape(len(o), len(f)).min(1)
    assert np.isfinite(want).sum() > 400                       # hits and misses both
    assert np.isfinite(want).sum() < 600
    assert np.array_equal(got, want)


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


def test_bad_rays_and_empty_meshes_are_input_errors():
    v, f = _box(1.0, 1.0, 1.0)
    with pytest.raises(InputError, match="at least one triangle"):
        rc.build_bvh(v, f[:0])
    with pytest.raises(InputError, match=r"\[R, 3\]"):
        rc.first_hits(rc.build_bvh(v, f), np.zeros((4, 3)), np.zeros((3, 3)))


BLOCKED = ("trimesh", "embreex", "pyembree", "rtree", "igl")
_CHILD = r"""
import hashlib, json, sys
blocked = %r
tried = []
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            tried.append(name)
            raise ImportError(f"{name} is blocked by the test")
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, %r)
import make_golden
outs = make_golden.outputs()
print(json.dumps({"tried": tried, "sha": {k: hashlib.sha256(b).hexdigest() for k, b in outs.items()}}))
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
    assert child["sha"] == here
