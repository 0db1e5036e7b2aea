"""The skinner's products (spec section 10, step 6) on a real rig: every way it groups the
vertices gives the float64 reference sums, and a frame decodes to the same bits whichever frames
are asked for with it."""
from __future__ import annotations

import numpy as np
import pytest

import stretchskin
from conftest import VECTORS
from stretchskin.decode import skinning


@pytest.fixture(scope="module")
def rig_and_motion():
    a = stretchskin.open(VECTORS / "valid" / "worm-100.ssk")     # the OpenWorm rig, its real rotations
    return a.rig, a.bone_matrices(), a.bind_pose.storage_order


def _paths(monkeypatch, rig, name):
    """A float64 skinner of ``rig`` forced onto one of its code paths."""
    if name == "main-bone groups":                                # as for a rig with too many bone sets
        monkeypatch.setattr(skinning, "_grouping", skinning._main_bone_groups)
    elif name == "dense":
        monkeypatch.setattr(skinning, "_grouping", lambda *a: None)
    elif name == "gather":
        monkeypatch.setattr(skinning, "_grouping", lambda *a: None)
        monkeypatch.setattr(skinning, "DENSE_MAX_ELEMENTS", 0)
    runs = skinning.RUN_LENGTH if name == "runs" else None
    return skinning.Skinner(rig.vertices, rig.weight_indices, rig.weight_values, rig.bone_count, np.float64, runs=runs)


@pytest.mark.parametrize("name", ["bone-set groups", "main-bone groups", "dense", "gather", "runs"])
def test_every_grouping_gives_the_reference_sums(rig_and_motion, monkeypatch, name):
    rig, m, _ = rig_and_motion
    s = _paths(monkeypatch, rig, name)
    kind = "gather" if s.groups is None and s.z_t is None else "dense" if s.groups is None else "groups"
    assert kind == {"dense": "dense", "gather": "gather"}.get(name, "groups")
    exact = skinning.positions_exact(rig.vertices, rig.weight_indices, rig.weight_values, m[:40])
    scale = np.abs(exact).max()
    assert np.abs(s.positions(m[:40]) - exact).max() <= 1e-13 * scale
    assert np.abs(s.planar(m[:40]).transpose(0, 2, 1) - exact).max() <= 1e-13 * scale


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_frame_has_the_same_bits_alone_or_in_a_range(rig_and_motion, dtype):
    rig, m, _ = rig_and_motion
    s = skinning.Skinner(rig.vertices, rig.weight_indices, rig.weight_values, rig.bone_count, dtype)
    everything = s.positions(m)
    for a, b in [(31, 32), (17, 40), (0, 1), (99, 100), (5, 70)]:
        assert np.array_equal(s.positions(m[a:b], first=a), everything[a:b]), (a, b)
        assert np.array_equal(s.planar(m[a:b], first=a), s.planar(m)[a:b]), (a, b)


def test_the_residual_prediction_is_in_storage_order(rig_and_motion):
    rig, m, sigma = rig_and_motion
    pred = skinning.ResidualPrediction(rig.vertices, rig.weight_indices, rig.weight_values, rig.bone_count, sigma)
    p = pred.predict(m[:20], 0)                                   # [n, 3, N], element e is vertex sigma[e]
    exact = skinning.positions_exact(rig.vertices, rig.weight_indices, rig.weight_values, m[:20])
    assert np.abs(p.transpose(0, 2, 1) - exact[:, sigma]).max() <= 1e-13 * np.abs(exact).max()
    assert np.array_equal(pred.output(p), p.astype(np.float32).transpose(0, 2, 1)[:, np.argsort(sigma)])
