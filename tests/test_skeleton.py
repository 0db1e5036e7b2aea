"""Skeleton: SDF, the chain along the worm, joints followed through frames, clusters for a horse."""
from __future__ import annotations


import numpy as np
import pytest

from stretchskin.encoder import skeleton as sk
from stretchskin.geometry import quat_to_matrix



@pytest.fixture(scope="module")
def worm(example):
    return example["positions"].astype(np.float64), example["faces"]


@pytest.fixture(scope="module")
def chain(worm):
    x, f = worm
    return sk.build_skeleton(x[0], f, bones=30, up=[0, 1, 0])


def test_sdf_is_the_body_diameter(worm):
    x, f = worm
    sdf = sk.shape_diameter(x[0], f)
    # the worm at rest is ~9.9 units wide and ~9.7 high (README); tips are thinner
    assert 8.0 < np.median(sdf) < 10.5
    assert sdf.min() > 0 and np.isfinite(sdf).all()


def test_auto_picks_a_chain_for_the_worm(chain, worm):
    x, _ = worm
    assert chain.kind == "chain" and chain.bone_count == 30
    assert chain.tube_ratio < sk.CHAIN_TUBE_RATIO
    assert len(chain.joints) == 31
    np.testing.assert_array_equal(chain.parents, np.arange(-1, 29))
    length = np.linalg.norm(np.diff(chain.joints, axis=0), axis=1).sum()
    assert 145 < length < 158                   # body length 157.3; end joints sit inside the tips
    # segments are ordered along the body (z at rest) and every segment holds vertices
    assert np.all(np.diff(chain.joints[:, 2]) * np.sign(chain.joints[-1, 2] - chain.joints[0, 2]) > 0)
    assert np.bincount(chain.labels, minlength=30).min() > 5


def test_orientations_are_along_across_up(chain):
    o = quat_to_matrix(chain.orientations)
    along = np.diff(chain.joints, axis=0)
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("bij,bik->bjk", o, o), np.broadcast_to(np.eye(3), o.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(o), 1.0, atol=1e-9)
    np.testing.assert_allclose(o[:, :, 0], along, atol=1e-9)
    assert np.all(o[:, 1, 2] > 0.95)            # the third axis is up (+y) for a worm lying on the floor
    assert np.all(np.abs(o[:, 1, 1]) < 0.3)      # the second lies in the floor plane


def test_joints_followed_through_frames(chain, worm):
    x, _ = worm
    joints = sk.track_joints(chain, x)
    np.testing.assert_allclose(joints[0], chain.joints, atol=1e-9)
    length, kappa = sk.chain_measures(joints)
    assert kappa[0] < 0.6                        # nearly straight at rest (0.42 rad in the README)
    assert kappa.max() > 2.0                     # thrashing in C and S shapes
    assert np.corrcoef(kappa, length)[0, 1] < -0.5   # the body shortens as it bends (Figure 5)


def test_up_is_estimated_from_motion_on_a_floor(worm):
    x, _ = worm
    up = sk.estimate_up(x[::4])
    assert abs(up[1]) > 0.98


def test_horse_gets_clusters(shared):
    with np.load(shared / "mesh-animations" / "horse-gallop.npz") as d:
        x = d["positions"][::8].astype(np.float64)
        f = d["faces"]
    skel = sk.build_skeleton(x[0], f, x, bones=8)
    assert skel.kind == "clusters"
    assert skel.bone_count == 8 and np.all(skel.parents == -1)
    counts = np.bincount(skel.labels, minlength=8)
    assert counts.min() >= 3 and counts.sum() == x.shape[1]
    # clusters are rigid pieces: their rigid fit explains the motion far better than one bone
    err8 = sk._rigid_errors(x[0], x, skel.labels, 8)[np.arange(x.shape[1]), skel.labels].sum()
    err1 = sk._rigid_errors(x[0], x, np.zeros(x.shape[1], dtype=np.int64), 1)[:, 0].sum()
    assert err8 < 0.2 * err1
