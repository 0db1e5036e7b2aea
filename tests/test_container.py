"""Writer and reader: round trip, error bound, determinism, atomicity, limits (spec 2-12)."""
from __future__ import annotations

import os

import numpy as np
import pytest

import stretchskin
from stretchskin.container import layout
from stretchskin.encoder.quantize import Steps, error_bound, quantize_weights
from stretchskin.encoder.writer import encode_archive, quantize_motion
from stretchskin.decode.skinning import positions_exact
from stretchskin.model import bone_matrices
from openworm_rig import load_motion, load_rig


@pytest.fixture(scope="module")
def worm(shared):
    return load_rig(shared / "openworm-reference")


def rig_with_quantized_weights(rig):
    idx, q = quantize_weights(rig.weight_indices, rig.weight_values, 1)
    return stretchskin.Rig(rig.vertices, rig.faces, rig.parents, rig.pivots, rig.orientations, idx, q / 255.0)


@pytest.mark.parametrize("scales", [False, True])
def test_write_open_returns_exactly_the_dequantized_motion(tmp_path, shared, worm, scales):
    motion = load_motion(slice(0, 600, 20), shared / "openworm-reference", scales=scales)
    path = stretchskin.write(tmp_path / "w.ssk", worm, motion, {"unit": "sim"}, max_error=0.05, block_frames=7)
    a = stretchskin.open(path)
    expect = quantize_motion(worm, motion, max_error=0.05)
    got = a.motion()
    np.testing.assert_array_equal(got.rotations, expect.rotations)
    np.testing.assert_array_equal(got.translations, expect.translations)
    if scales:
        np.testing.assert_array_equal(got.scales, expect.scales)
    else:
        assert got.scales is None
    np.testing.assert_allclose(got.times, motion.times, rtol=0, atol=1e-12)
    assert a.metadata["unit"] == "sim" and a.header.block_count == 5


@pytest.mark.parametrize("max_error", [0.2, 0.02])
def test_positions_within_the_stated_bound(shared, worm, max_error):
    """Decoded positions vs the unquantized motion on the decoded rest pose: within E_q (spec 11)."""
    rig = rig_with_quantized_weights(worm)
    motion = load_motion(slice(0, 4000, 100), shared / "openworm-reference", scales=True)
    a = stretchskin.open(encode_archive(rig, motion, max_error=max_error))
    decoded_rig = a.rig
    ref = positions_exact(decoded_rig.vertices, decoded_rig.weight_indices, decoded_rig.weight_values,
                          bone_matrices(decoded_rig.pivots, decoded_rig.orientations, motion))
    err = np.linalg.norm(a.frames() - ref, axis=-1).max()
    h = a.header
    bound = error_bound(decoded_rig, Steps(h.rotation_step, h.translation_step, h.scale_step),
                        float(a.motion().scales.max()))
    assert err <= bound <= 0.75 * max_error * 1.05
    assert err > 0.05 * bound           # the bound is not vacuous
    # the rest pose's own error (Draco) stays within its 25% share
    rest_err = np.linalg.norm(decoded_rig.vertices.astype(np.float64) - rig.vertices, axis=1).max()
    assert rest_err <= 0.25 * max_error


def test_same_input_same_bytes(shared, worm):
    motion = load_motion(slice(0, 200, 4), shared / "openworm-reference", scales=True)
    one = encode_archive(worm, motion, max_error=0.05)
    two = encode_archive(load_rig(shared / "openworm-reference"), load_motion(slice(0, 200, 4),
                         shared / "openworm-reference", scales=True), max_error=0.05)
    assert one == two


def test_golden_vector_is_reproduced():
    """make_vectors writes the same bytes as the committed vectors (encoder determinism)."""
    import make_vectors
    from conftest import VECTORS
    for name, fn in (("minimal", make_vectors.minimal), ("worm-100", make_vectors.worm_100),
                     ("sibernetic-split", make_vectors.sibernetic_split)):
        assert fn() == (VECTORS / "valid" / f"{name}.ssk").read_bytes(), name


def test_weights_quantize_to_exact_sums():
    rng = np.random.default_rng(7)
    w = rng.random((1000, 4)) ** 3
    idx = rng.integers(0, 30, (1000, 4))
    for size, wmax in ((1, 255), (2, 65535)):
        i2, q = quantize_weights(idx, w, size)
        assert (q.sum(1) == wmax).all()
        assert (np.diff(q, axis=1) <= 0).all()                      # sorted, largest first
        assert (np.abs(np.sort(q, 1)[:, ::-1] / wmax - np.sort(w / w.sum(1, keepdims=True), 1)[:, ::-1]).max()
                <= 1.0 / wmax)


def test_atomic_write_leaves_nothing_on_failure(tmp_path, worm, shared):
    motion = load_motion(slice(0, 10), shared / "openworm-reference")
    target = tmp_path / "out.ssk"
    target.write_bytes(b"old contents")
    with pytest.raises(stretchskin.InputError):
        stretchskin.write(target, worm, motion, max_error=-1.0)
    assert target.read_bytes() == b"old contents"
    assert sorted(os.listdir(tmp_path)) == ["out.ssk"]


def test_caller_limits_are_enforced():
    from conftest import VECTORS
    data = (VECTORS / "valid" / "worm-100.ssk").read_bytes()
    with pytest.raises(stretchskin.LimitError) as info:
        stretchskin.open(data, limits=layout.Limits(max_vertices=1000))
    assert "vertex_count" in str(info.value) and info.value.offset is not None
    with pytest.raises(stretchskin.LimitError):
        stretchskin.open(data, limits=layout.Limits(max_chunk_length=1000))
    with pytest.raises(ValueError):
        layout.Limits(max_vertices=1 << 30)                           # never above the hard limit


def test_random_access_reads_only_the_blocks_it_needs():
    from conftest import VECTORS
    path = VECTORS / "valid" / "worm-100.ssk"
    a = stretchskin.open(path)
    opened = a.bytes_read
    payloads = [r.length for r in a._table.blocks]
    assert opened <= os.path.getsize(path) - sum(payloads)            # opening reads no block payload
    a.frame(70)                                                       # frame 70 lies in block 2
    assert a.bytes_read - opened == payloads[2] + 4                   # its payload and CRC only


def test_error_messages_say_where(tmp_path):
    from conftest import VECTORS
    with pytest.raises(stretchskin.ChecksumError) as info:
        stretchskin.open(VECTORS / "invalid" / "crc-BONE.ssk")
    assert info.value.offset and "BONE" in str(info.value) and "byte offset" in str(info.value)


def test_bad_steps_are_bad_input(worm, shared):
    motion = load_motion(slice(0, 3), shared / "openworm-reference")
    for kwargs in ({"rotation_step": 0.0, "translation_step": 0.1}, {"rotation_step": float("nan"), "translation_step": 0.1},
                   {"rotation_step": 0.01}):
        with pytest.raises(stretchskin.InputError):
            encode_archive(worm, motion, **kwargs)
    with pytest.raises(stretchskin.InputError):       # a step so small the values exceed 2^28
        encode_archive(worm, motion, rotation_step=1e-12, translation_step=1e-12)


def test_the_decoder_never_imports_the_encoder():
    import subprocess
    import sys
    from conftest import VECTORS
    code = ("import sys, stretchskin; a = stretchskin.open(sys.argv[1]); a.frames(); a.motion(); "
            "bad = [m for m in sys.modules if m.startswith(('stretchskin.encoder', 'stretchskin.ingest', "
            "'stretchskin.bench', 'stretchskin.gltf', 'scipy', 'trimesh'))]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code, str(VECTORS / "valid" / "worm-scaled.ssk")],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", out
