"""Skinning weights: inverse geodesic distance, and the least-squares refit."""
from __future__ import annotations


import numpy as np
import pytest

from stretchskin.encoder import skeleton as sk
from stretchskin.encoder import transforms as tf
from stretchskin.encoder import weights as wt



@pytest.fixture(scope="module")
def worm(example):
    x, f = example["positions"][::3].astype(np.float64), example["faces"]
    skel = sk.build_skeleton(x[0], f, bones=20, up=[0, 1, 0])
    return x, f, skel


def test_geodesic_weights_are_sparse_normalised_and_local(worm):
    x, f, skel = worm
    w = wt.geodesic_weights(x[0], f, skel, influences=4)
    assert w.indices.shape == (x.shape[1], 4) and w.values.shape == (x.shape[1], 4)
    assert w.values.min() >= 0
    np.testing.assert_allclose(w.values.sum(1), 1.0, atol=1e-12)
    assert np.all(np.diff(w.values, axis=1) <= 1e-12)           # strongest first
    # the strongest bone is the vertex's own segment or a neighbour
    assert np.mean(np.abs(w.indices[:, 0] - skel.labels) <= 1) > 0.98
    # at a segment's middle ring the own bone dominates
    seeds = wt.chain_seeds(skel)
    assert np.median(w.values[seeds[10], 0]) > 0.6


def test_bone_distances_are_geodesic(worm):
    x, f, skel = worm
    seeds = wt.chain_seeds(skel)
    d = wt.bone_distances(x[0], f, seeds)
    assert np.allclose(d[seeds[3], 3], 0.0, atol=1e-9)
    # along the body the distance grows with the number of segments in between
    mid = seeds[10][0]
    assert np.all(np.diff(d[mid, 10:]) > 0) and np.all(np.diff(d[mid, :11]) < 0)
    euclid = np.linalg.norm(x[0][seeds[0]][:, None] - x[0][seeds[19]][None], axis=2).min()
    assert d[seeds[19], 0].min() >= euclid - 1e-9


def test_simplex_lstsq_matches_brute_force():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(50, 12, 4))
    target = rng.normal(size=(50, 12))
    g = a.transpose(0, 2, 1) @ a
    h = (a.transpose(0, 2, 1) @ target[..., None])[..., 0]
    w = wt._simplex_lstsq(g, h, np.ones((50, 4), dtype=bool), iterations=4)
    assert w.min() >= 0 and np.allclose(w.sum(1), 1)
    from scipy.optimize import minimize
    for i in range(0, 50, 10):
        res = minimize(lambda v: np.sum((a[i] @ v - target[i]) ** 2), np.full(4, 0.25), method="SLSQP",
                       bounds=[(0, 1)] * 4, constraints=[{"type": "eq", "fun": lambda v: v.sum() - 1}],
                       options={"ftol": 1e-14, "maxiter": 500})
        ours = np.sum((a[i] @ w[i] - target[i]) ** 2)
        assert ours <= res.fun + 1e-7


def test_refine_weights_lowers_the_error_and_stays_sparse(worm):
    x, f, skel = worm
    w0 = wt.geodesic_weights(x[0], f, skel, influences=2)
    m = tf.rest_moments(x[0], w0.matrix())
    fit = tf.fit_transforms(m, x, skel.pivots, skel.orientations)
    before = tf.skin(x[0], w0.matrix(), fit.linear, fit.translations, skel.pivots)
    w1 = wt.refine_weights(x[0], x, fit.linear, fit.translations, skel.pivots, w0, influences=2)
    after = tf.skin(x[0], w1.matrix(), fit.linear, fit.translations, skel.pivots)
    e0, e1 = np.sum((before - x) ** 2), np.sum((after - x) ** 2)
    assert e1 < 0.97 * e0
    assert w1.indices.shape == (x.shape[1], 2) and w1.values.min() >= 0
    np.testing.assert_allclose(w1.values.sum(1), 1.0, atol=1e-12)
