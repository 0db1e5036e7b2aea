"""Per-frame bone transforms: weighted Kabsch, scales along rest axes, the blended LS update."""
from __future__ import annotations


import numpy as np
import pytest

from stretchskin.encoder import skeleton as sk
from stretchskin.encoder import transforms as tf
from stretchskin.encoder import weights as wt
from stretchskin.geometry import quat_to_matrix, rotvec_to_quat
from stretchskin.model import Motion, bone_matrices



@pytest.fixture(scope="module")
def worm(example):
    x, f = example["positions"][::4].astype(np.float64), example["faces"]
    skel = sk.build_skeleton(x[0], f, bones=20, up=[0, 1, 0])
    w = wt.geodesic_weights(x[0], f, skel, influences=2)
    return x, f, skel, w


def _rigid(rest, rotvecs, shifts):
    r = quat_to_matrix(rotvec_to_quat(np.asarray(rotvecs)))
    return np.einsum("fij,nj->fni", r, rest) + np.asarray(shifts)[:, None, :], r


def test_kabsch_recovers_a_rigid_motion_exactly(worm):
    x, _, skel, w = worm
    frames, r = _rigid(x[0], [[0.1, -0.4, 0.3], [2.0, 0.5, -1.0], [0, 0, 0]], [[1, 2, 3], [-40, 0, 7], [0, 0, 0]])
    m = tf.rest_moments(x[0], w.matrix())
    fit = tf.fit_transforms(m, frames, skel.pivots, skel.orientations)
    np.testing.assert_allclose(quat_to_matrix(fit.rotations), np.broadcast_to(r[:, None], fit.linear.shape), atol=1e-9)
    # pivots move with the body
    expect = np.einsum("fij,bj->fbi", r, skel.pivots) + np.array([[1, 2, 3], [-40, 0, 7], [0, 0, 0]])[:, None]
    np.testing.assert_allclose(fit.translations, expect, atol=1e-8)
    out = tf.skin(x[0], w.matrix(), fit.linear, fit.translations, skel.pivots)
    np.testing.assert_allclose(out, frames, atol=1e-8)


def test_fitted_scales_recover_known_axis_scales(worm):
    x, _, skel, _ = worm
    n = x.shape[1]
    one = (np.zeros((n, 1), dtype=np.int64), np.ones((n, 1)))
    o = quat_to_matrix(skel.orientations[10:11])
    s_true = np.array([[[0.85, 1.15, 0.9]], [[1.05, 1.0, 0.95]]])           # F, 1, 3
    r = quat_to_matrix(rotvec_to_quat(np.array([[0.2, 0.1, -0.3], [0.0, 1.0, 0.0]])))
    smat = np.einsum("ij,fj,kj->fik", o[0], s_true[:, 0], o[0])
    p = skel.pivots[10]
    frames = np.einsum("fij,fjk,nk->fni", r, smat, x[0] - p) + np.array([[5, 0, 0], [0, 3, 1]])[:, None]
    m = tf.rest_moments(x[0], tf.as_sparse(one, 1))
    fit = tf.fit_transforms(m, frames, skel.pivots[10:11], skel.orientations[10:11], scale_mode="fitted",
                            iterations=30)
    np.testing.assert_allclose(fit.scales, s_true, atol=2e-3)
    np.testing.assert_allclose(quat_to_matrix(fit.rotations[:, 0]), r, atol=5e-3)


def test_skin_agrees_with_the_data_model(worm):
    x, _, skel, w = worm
    m = tf.rest_moments(x[0], w.matrix())
    fit = tf.fit_transforms(m, x, skel.pivots, skel.orientations, scale_mode="fitted")
    motion = Motion(fit.rotations, fit.translations, fit.scales)
    mats = bone_matrices(skel.pivots, skel.orientations, motion)            # F, B, 3, 4
    np.testing.assert_allclose(mats[..., :3], fit.linear, atol=1e-9)
    dense = w.matrix().toarray()
    ref = np.einsum("nb,fbij,nj->fni", dense, mats[..., :3], x[0]) + np.einsum("nb,fbi->fni", dense, mats[..., 3])
    np.testing.assert_allclose(tf.skin(x[0], w.matrix(), fit.linear, fit.translations, skel.pivots), ref, atol=1e-9)


@pytest.mark.parametrize("mode", ["none", "fitted"])
def test_blended_update_lowers_the_error(worm, mode):
    x, _, skel, w = worm
    m = tf.rest_moments(x[0], w.matrix())
    fit = tf.fit_transforms(m, x, skel.pivots, skel.orientations, scale_mode=mode)
    e = [np.sum((tf.skin(x[0], w.matrix(), fit.linear, fit.translations, skel.pivots) - x) ** 2)]
    for _ in range(2):
        fit = tf.update_bones(x[0], x, w.matrix(), fit, skel.pivots, skel.orientations, scale_mode=mode)
        e.append(np.sum((tf.skin(x[0], w.matrix(), fit.linear, fit.translations, skel.pivots) - x) ** 2))
    assert e[1] < e[0] and e[2] <= e[1] * (1 + 1e-9)
    # rotations stay proper rotations
    r = quat_to_matrix(fit.rotations)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)


def test_refit_translations_is_least_squares(worm):
    x, _, skel, w = worm
    m = tf.rest_moments(x[0], w.matrix())
    fit = tf.fit_transforms(m, x, skel.pivots, skel.orientations)
    t = tf.refit_translations(m, x, w.matrix(), fit.linear, skel.pivots)
    e0 = np.sum((tf.skin(x[0], w.matrix(), fit.linear, fit.translations, skel.pivots) - x) ** 2)
    e1 = np.sum((tf.skin(x[0], w.matrix(), fit.linear, t, skel.pivots) - x) ** 2)
    assert e1 <= e0
