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
from stretchskin.errors import InputError
from stretchskin.model import Motion, bone_matrices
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


def test_level_19_windows_stay_within_the_bound():
    """A 300 MB frame at the writer's settings declares a window of at most 2^23 (spec section 1);
    the parameters come from the pledged size, so one flushed block shows them."""
    import zstandard
    from stretchskin.container.chunks import zstd_compressor
    for size in (300 << 20, (8 << 20) + 1, 1 << 20):
        cobj = zstd_compressor().compressobj(size=size)
        head = cobj.compress(bytes(range(256)) * 4096) + cobj.flush(zstandard.COMPRESSOBJ_FLUSH_BLOCK)
        params = zstandard.get_frame_parameters(head)
        assert params.window_size <= layout.MAX_ZSTD_WINDOW and params.has_checksum, size
        assert params.content_size == size and params.dict_id == 0


ZSTD_RAW = bytes(range(256)) * 40


@pytest.mark.parametrize("frame, minor, error, words", [
    (dict(window_log=24), 2, stretchskin.LimitError, "Window_Size 16777216"),
    (dict(window_log=24), 0, stretchskin.LimitError, "Window_Size 16777216"),
    (dict(window_log=23), 2, None, None),
    (dict(dict_id=1), 0, stretchskin.CorruptError, "dictionary 1"),
    (dict(reserved=True), 1, stretchskin.CorruptError, "reserved bit"),
    (dict(checksum=False), 2, stretchskin.CorruptError, "required from specification 1.2"),
    (dict(checksum=False), 1, None, None),
    (dict(checksum=False), 0, None, None),
])
def test_zstd_frame_header_rules(frame, minor, error, words):
    import make_vectors
    from stretchskin.decode.zstd import decompress_exact
    data = make_vectors.zstd_frame(ZSTD_RAW, **frame)
    if error is None:
        assert decompress_exact(data, len(ZSTD_RAW), 0, "test", layout.HARD_LIMITS, minor) == ZSTD_RAW
        return
    with pytest.raises(error) as info:
        decompress_exact(data, len(ZSTD_RAW), 100, "test", layout.HARD_LIMITS, minor)
    assert words in str(info.value) and info.value.offset >= 100


def test_zstd_checks_come_in_the_order_of_the_spec():
    """Expected size over the limit first, then the header, the declared size, the window and
    the checksum flag (spec section 1)."""
    import make_vectors
    from stretchskin.decode.zstd import decompress_exact
    n = len(ZSTD_RAW)
    small = layout.Limits(max_decompressed=n - 1)
    everything_wrong = make_vectors.zstd_frame(ZSTD_RAW, window_log=24, checksum=False)
    cases = [(everything_wrong, n, small, stretchskin.LimitError, "exceed the limit"),
             (b"\x28\xb5\x2f\xfd\x08" + everything_wrong[5:], n, layout.HARD_LIMITS, stretchskin.CorruptError,
              "reserved bit"),
             (everything_wrong, n + 1, layout.HARD_LIMITS, stretchskin.CorruptError, f"declares {n} bytes"),
             (everything_wrong, n, layout.HARD_LIMITS, stretchskin.LimitError, "Window_Size"),
             (make_vectors.zstd_frame(ZSTD_RAW, checksum=False) + b"\0", n, layout.HARD_LIMITS,
              stretchskin.CorruptError, "checksum")]
    for data, expected, limits, error, words in cases:
        with pytest.raises(error) as info:
            decompress_exact(data, expected, 0, "test", limits, 2)
        assert words in str(info.value)


def test_zstd_checksum_is_verified_in_every_version():
    """One bit of the 4 checksum bytes flipped is CORRUPT, whatever the file's minor version;
    damage to a literal that libzstd decodes without complaint is caught by the checksum alone."""
    import make_vectors
    from stretchskin.decode.zstd import decompress_exact
    good = make_vectors.zstd(ZSTD_RAW)
    flipped = good[:-1] + bytes([good[-1] ^ 0x10])
    damaged = make_vectors.damage_under_checksum(good)
    import zstandard
    assert len(zstandard.ZstdDecompressor().decompress(make_vectors.without_checksum(damaged))) == len(ZSTD_RAW)
    for data in (flipped, damaged):
        for minor in (0, 1, 2):
            with pytest.raises(stretchskin.CorruptError, match="checksum"):
                decompress_exact(data, len(ZSTD_RAW), 0, "test", layout.HARD_LIMITS, minor)


def test_writer_refuses_a_repeated_time(shared, worm):
    """A Motion may repeat a time (a decoded one can: spec 4 compares times exactly), but META's
    times must strictly increase, so the writer refuses it and names the frame."""
    m = load_motion(slice(0, 40, 10), shared / "openworm-reference", scales=True)
    times = m.times.copy()
    times[2] = times[1]
    repeated = Motion(m.rotations, m.translations, m.scales, times)
    with pytest.raises(InputError, match="strictly increase: frame 2") as err:
        encode_archive(worm, repeated, max_error=0.05)
    assert err.value.frame == 2
