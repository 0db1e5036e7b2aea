"""The residual layer (spec sections 11 and 15): the bound is a promise on every coordinate of
every particle in every frame, checked here independently of the decoder's own bookkeeping
(numpy on the decoded frames against the input), on slices of the shared data."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import stretchskin
from conftest import written_minor
from stretchskin import metrics
from stretchskin.container import layout
from stretchskin.encoder.api import EncodeOptions, encode_source
from stretchskin.errors import InputError, UnknownCriticalChunkError
from stretchskin.ingest import from_arrays

DATASETS = {
    "worm": ("sibernetic/worm-alone-halfres.npz", slice(40, 56)),
    "horse-gallop": ("mesh-animations/horse-gallop.npz", slice(0, 8)),
    "chickenCrossing": ("mesh-animations/chickenCrossing.npz", slice(100, 112)),
    "pcow": ("mesh-animations/pcow.npz", slice(50, 62)),
}


def load(shared, name):
    path, frames = DATASETS[name]
    with np.load(shared / path) as d:
        return d["positions"][frames].astype(np.float32), d["faces"]


def encode(x, faces, **options):
    return encode_source(from_arrays(x, faces), None, EncodeOptions(**options))


@pytest.mark.parametrize("rel", [1e-2, 1e-5])
@pytest.mark.parametrize("name", list(DATASETS))
def test_every_coordinate_within_the_bound(shared, name, rel):
    x, faces = load(shared, name)
    result = encode(x, faces, max_error_rel=rel, block_frames=5)
    a = stretchskin.open(result.data)
    bound = rel * metrics.bbox_diagonal(x[0])
    assert a.version == (1, written_minor(result.data)) and a.max_error == pytest.approx(bound, rel=1e-12)
    err = np.abs(a.frames().astype(np.float64) - x.astype(np.float64))
    assert err.max() <= a.max_error                         # every coordinate, every particle, every frame
    assert err.max() >= 0.5 * a.max_error                    # and the grid is not needlessly fine
    assert result.report["max_abs_error"] == pytest.approx(err.max(), rel=1e-12)
    for f in (0, 4, 5, len(x) - 1):                          # random access decodes the same frames
        np.testing.assert_array_equal(a.frame(f), a.frames()[f])


def test_verify_reports_the_bound_and_fails_when_it_is_broken(tmp_path, shared):
    x, faces = load(shared, "worm")
    np.savez(tmp_path / "in.npz", positions=x, faces=faces)
    subprocess.run([sys.executable, "-m", "stretchskin.cli", "encode", str(tmp_path / "in.npz"),
                    str(tmp_path / "a.ssk"), "--max-error-rel", "1e-3", "--quiet"], check=True)
    ok = subprocess.run([sys.executable, "-m", "stretchskin.cli", "verify", str(tmp_path / "a.ssk"),
                         str(tmp_path / "in.npz")], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "max coordinate" in ok.stdout and "kept" in ok.stdout and "RMSE" in ok.stdout and "KG" in ok.stdout
    moved = x.copy()
    moved[3, 10, 1] += 1.0                                   # the original differs from what was encoded
    np.savez(tmp_path / "moved.npz", positions=moved, faces=faces)
    bad = subprocess.run([sys.executable, "-m", "stretchskin.cli", "verify", str(tmp_path / "a.ssk"),
                          str(tmp_path / "moved.npz")], capture_output=True, text=True)
    assert bad.returncode == 1 and "BROKEN" in bad.stdout and "beyond the archive's bound" in bad.stderr


def test_one_particle_thrown_far_away(example):
    """One particle moved by 1e4 units in 6 frames: every particle still within the bound, the
    report names it, and the skin of the other particles is as good as without it."""
    x = example["positions"][:24].astype(np.float32)
    faces, times = example["faces"], example["times"][:24]
    y = x.copy()
    y[8:14, 700] += 1e4
    bound = 1e-3 * metrics.bbox_diagonal(x[0])
    others = np.arange(x.shape[1]) != 700
    skin_error = {}
    for name, positions in (("clean", x), ("outlier", y)):
        result = encode_source(from_arrays(positions, faces, times=times), None, EncodeOptions(max_error=bound))
        a = stretchskin.open(result.data)
        assert np.abs(a.frames().astype(np.float64) - positions).max() <= bound
        skin = a.frames(residual=False).astype(np.float64)
        skin_error[name] = metrics.rmse(x[:, others], skin[:, others])
        assert result.report["outlier_vertices"] == ([700] if name == "outlier" else [])
    # the outlier is replaced by its neighbours' median for the fit, not by its true position:
    # the others' skin differs in the sixth digit at most
    assert skin_error["outlier"] <= skin_error["clean"] * (1 + 1e-5)


def test_skin_only_archive_has_no_residual_chunks_and_states_no_bound(example):
    x = example["positions"][:8]
    a = stretchskin.open(encode(x, example["faces"], residual=False).data)
    assert a.version == (1, 2) and a.max_error is None and not a.has_residual
    assert all(ref.type not in (layout.RSDL, layout.RBLK) for ref in a.chunks)
    np.testing.assert_array_equal(a.frames(), a.frames(residual=False))
    assert not a.residuals().any()


def test_a_1_0_decoder_refuses_a_residual_archive(example, monkeypatch):
    """A decoder that knows only format 1.0's chunks meets RSDL, a critical chunk, and refuses."""
    data = encode(example["positions"][:8], example["faces"], max_error_rel=1e-3).data
    monkeypatch.setattr(layout, "CRITICAL_TYPES", layout.FIXED_ORDER + (layout.FBLK, layout.SEND))
    with pytest.raises(UnknownCriticalChunkError, match="RSDL"):
        stretchskin.open(data)


def test_residuals_and_skin_add_up(example):
    a = stretchskin.open(encode(example["positions"][:8], example["faces"], max_error_rel=1e-4).data)
    total = a.frames().astype(np.float64)
    parts = a.frames(residual=False).astype(np.float64) + a.residuals().astype(np.float64)
    assert np.abs(total - parts).max() <= 4 * np.spacing(np.float32(np.abs(total).max()))


def test_a_bound_below_float32_resolution_is_refused(example):
    x = example["positions"][:4].astype(np.float32) + 1e6          # coordinates near 1e6: ulp 0.06
    with pytest.raises(InputError, match="float32"):
        encode(x, example["faces"], max_error=1e-3)


@pytest.mark.parametrize("bits", [1, 2, 4])
@pytest.mark.parametrize("count", [1, 7, 8, 9, 1000])
def test_packed_fields_round_trip(bits, count):
    from stretchskin.common.packing import field_bytes, pack_fields, padding_bits, unpack_fields
    rng = np.random.default_rng(bits * 1000 + count)
    s = rng.integers(0, 1 << bits, count).astype(np.uint8)
    packed = np.frombuffer(pack_fields(s, bits), np.uint8)
    assert len(packed) == field_bytes(bits, count) == -(-bits * count // 8)
    np.testing.assert_array_equal(unpack_fields(packed, bits, count), s)
    assert padding_bits(packed, bits, count) == 0
    # the element with the lower index is in the lower bits (spec 15.2), bit by bit
    bit_stream = np.unpackbits(packed, bitorder="little")
    fields = (bit_stream[:bits * count].reshape(count, bits) << np.arange(bits)).sum(axis=1)
    np.testing.assert_array_equal(fields, s)


@pytest.mark.parametrize("name", ["pcow", "chickenCrossing"])
def test_packed_planes_make_a_smaller_archive_within_the_bound(shared, name, monkeypatch):
    """At 1e-3 of the diagonal most residual integers are a few steps: packed planes (1.4) make
    the residual (and the archive) smaller than byte planes alone (1.2), and every coordinate
    stays within the bound."""
    x, faces = load(shared, name)
    packed = encode(x, faces, max_error_rel=1e-3)
    monkeypatch.setattr(layout, "PACKINGS", (0,))          # the encoder may only write byte planes
    plain = encode(x, faces, max_error_rel=1e-3)
    monkeypatch.undo()
    assert written_minor(plain.data) == 2 and written_minor(packed.data) == 4
    assert packed.report["residual_bytes"] < 0.95 * plain.report["residual_bytes"]
    assert len(packed.data) < len(plain.data)
    assert packed.report["residual_packings"].keys() - {"0"}
    for result in (packed, plain):
        a = stretchskin.open(result.data)
        assert np.abs(a.frames().astype(np.float64) - x.astype(np.float64)).max() <= a.max_error
