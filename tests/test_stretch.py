"""Stretching: Eq. 6 and its units, Psi, the physical model on the real OpenWorm pair."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stretchskin.encoder import skeleton as sk
from stretchskin.encoder import stretch as st
from stretchskin.encoder import transforms as tf
from stretchskin.encoder import weights as wt


def test_eq6_with_table1_in_si_units_is_9_29e_9_m():
    dw = st.eq6_dw(st.TABLE1["mass_kg"], 9.81, st.TABLE1["E_pa"], st.TABLE1["length_m"])
    assert dw == pytest.approx(9.29e-9, rel=1e-3)
    # the paper's 1.022e-2 "mm" comes out of the bare numbers with m = 2 and l = 0.8
    assert st.eq6_dw(2.0, 9.81, 3770.0, 0.8) == pytest.approx(1.022e-2, rel=1e-3)
    # c = dw / w with the mass of a cylinder of Table 1's density: the length cancels
    w = st.TABLE1["width_m"]
    m = st.DENSITY * math.pi * (w / 2) ** 2 * 0.3e-3
    assert st.compression(w, st.DENSITY, 9.81, 3770.0) == pytest.approx(
        st.eq6_dw(m, 9.81, 3770.0, 0.3e-3) / w, rel=1e-12)
    assert st.DENSITY * math.pi * (w / 2) ** 2 * st.TABLE1["length_m"] == pytest.approx(st.TABLE1["mass_kg"])


def test_psi_line_and_r2():
    k = np.linspace(0, 3, 20)
    a, b, r2 = st.fit_psi(k, -10.191 * k + 306.03)
    assert (a, b, r2) == pytest.approx((-10.191, 306.03, 1.0))
    noisy = -10 * k + 300 + np.where(np.arange(20) % 2, 2.0, -2.0)
    assert 0.8 < st.fit_psi(k, noisy)[2] < 1.0


@pytest.fixture(scope="module")
def pair(shared):
    with np.load(shared / "openworm-reference" / "worm_bindpose.npz") as a, \
            np.load(shared / "openworm-reference" / "worm_extra_frames.npz") as e:
        x = np.stack([a["vertices"], e["frame2616_31S_vertices"]]).astype(np.float64)
        f = a["faces"]
    skel = sk.build_skeleton(x[0], f, bones=30, up=[0, 0, -1])
    return x, f, skel


def test_physical_model_follows_the_real_flattening(pair):
    x, f, skel = pair
    w = wt.geodesic_weights(x[0], f, skel, influences=2)
    m = tf.rest_moments(x[0], w.matrix())
    joints = sk.track_joints(skel, x)
    length, kappa = sk.chain_measures(joints)
    assert length[1] / length[0] == pytest.approx(265.19 / 310.36, abs=0.03)   # README: x0.854
    cal = tf.fit_transforms(m, x[1:], skel.pivots, skel.orientations, scale_mode="fitted")
    model = st.physical_model(skel, kappa, length, scene_unit_m=7.4e-6, measured_up=cal.scales[..., 2],
                              calibration_frames=1)
    assert model.calibrated and 0 < model.E_pa < 1000       # far softer than Table 1's 3770 Pa
    s = st.physical_scales(model, kappa, np.arange(2))
    mid = skel.bone_count // 2
    np.testing.assert_allclose(s[0, :, 1:], 1.0)            # the bind pose is unloaded
    assert s[1, mid, 0] == pytest.approx(length[1] / model.rest_length, rel=1e-6)   # Psi through both frames
    assert 0.85 < s[1, mid, 2] < 0.97 and 1.03 < s[1, mid, 1] < 1.18            # flattened, widened
    np.testing.assert_allclose(s[1, :, 1] * s[1, :, 2], 1.0)                     # cross-section kept
    # thicker segments flatten more (Eq. 6 per segment)
    width = st.segment_geometry(skel)[0]
    assert np.corrcoef(width, model.compression)[0, 1] > 0.99
    meta = model.metadata()
    assert meta["E_table"] == 3770.0 and meta["dw_table1_si_m"] == pytest.approx(9.29e-9, rel=1e-3)


def test_uncalibrated_model_is_table1(pair):
    x, f, skel = pair
    length, kappa = sk.chain_measures(sk.track_joints(skel, x))
    model = st.physical_model(skel, kappa, length, scene_unit_m=7.4e-6, calibrate=False)
    assert model.E_pa == 3770.0 and not model.calibrated
    assert model.compression.max() < 1e-3                    # SI Table 1: negligible flattening


def test_stored_scales_are_reproduced_from_the_metadata():
    """The archive's physical scales are the model's output: rebuilt from metadata["stretch"]
    (parameters + per-frame curvature), they match the decoded scales to within quantization."""
    from pathlib import Path

    import stretchskin
    from stretchskin.encoder import api
    with np.load(Path(__file__).resolve().parents[1] / "examples" / "worm-slice.npz") as d:
        pos, faces, times = d["positions"][:16], d["faces"], d["times"][:16]
    arc = stretchskin.open(api.encode(pos, faces, times=times, stretch="physical"))
    meta = arc.metadata["stretch"]
    model = st.PhysicalModel.from_metadata(meta)
    kappa = np.frombuffer(meta["kappa_f16le"], dtype="<f2").astype(np.float64)
    assert len(kappa) == 16
    expect = st.physical_scales(model, kappa, np.arange(16))
    got = arc.motion(0, 16).scales
    assert np.max(np.abs(np.log(got / expect))) < 0.02
    assert meta["psi_r2"] > 0.5 and meta["dw_table1_si_m"] == pytest.approx(9.29e-9, rel=1e-3)
