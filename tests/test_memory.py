"""Bounded decoding memory (spec 1.2, decision 5): large blocks decoded in slices.

With the threshold lowered every block of the conformance vectors goes through the streamed path
(stream.py ``stream_block``, residual.py ``stream_rblk``) in slices of a few values, and must give
the whole-block path's values bit for bit and its error codes; small crafted files
(tools/make_memory_cases.py) check what the vectors do not: a value beyond 2^28 late in a block,
the memory a one-frame decode of a wide block takes, and CRCs of ancillary chunks read in slices.
"""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import make_memory_cases                                # tools/, on sys.path from conftest
import stretchskin
from conftest import VECTORS, read_manifest
from stretchskin.container import layout, reader
from stretchskin.decode import archive, stream, zstd_stream

ROWS = read_manifest()


def _still_valid(path) -> bool:
    """An archived vector that decodes today: not a pre-1.2 file that claims a minor version
    from 1.2 on without zstd checksums (tests/test_vectors.py checks that those are CORRUPT)."""
    return not path.read_bytes()[9] >= layout.VERSION_MINOR_CHECKSUM > int(path.parent.name.split(".")[1])


def _valid():
    """The valid vectors, then the archived ones whose bytes are not among them (frames without
    checksums); of those, the small ones: the large ones differ from a valid vector only there."""
    paths = [VECTORS / r["path"] for r in ROWS if r["expect"] == "ok"]
    seen = {p.read_bytes() for p in paths}
    for p in sorted((VECTORS / "archive").glob("*/*.ssk")):
        if _still_valid(p) and p.read_bytes() not in seen and p.stat().st_size <= 20_000:
            seen.add(p.read_bytes())
            paths.append(p)
    return [str(p.relative_to(VECTORS)) for p in paths]


VALID = _valid()
INVALID = [r for r in ROWS if r["expect"] == "error"]


def streamed(monkeypatch):
    """Every block streamed, a few values and compressed bytes at a time (several slices per plane)."""
    monkeypatch.setattr(archive, "STREAM_BYTES", 0)
    monkeypatch.setattr(stream, "SLICE_VALUES", 64)
    monkeypatch.setattr(zstd_stream, "READ_BYTES", 7)


@pytest.fixture(name="streamed")
def streamed_fixture(monkeypatch):
    streamed(monkeypatch)


def ranges(a) -> list[tuple[int, int]]:
    """Every frame of the first block, the first of each block, the last frame, the whole archive,
    and two frames across each block boundary."""
    h, f = a.header, a.frame_count
    edges = [int(x) for x in h.first_frames[1:]]
    singles = sorted(set(range(int(h.block_frames[0]))) | set(edges) | {f - 1})
    return [(i, i + 1) for i in singles] + [(0, f)] + [(e - 1, e + 1) for e in edges]


def decode(a, start, stop):
    m = a.motion(start, stop)
    out = [a.frames(start, stop), a.bone_matrices(start, stop), m.rotations, m.translations]
    if a.has_residual:
        out += [a.frames(start, stop, residual=False), a.residuals(start, stop)]
    out += [a.frames(start, stop, group=g) for g in range(1, len(a.groups))]       # particle groups (spec 16)
    return out + ([] if m.scales is None else [m.scales])


@pytest.mark.parametrize("path", VALID)
def test_streamed_blocks_decode_the_same_bits(path, monkeypatch):
    data = (VECTORS / path).read_bytes()
    whole = stretchskin.open(data)
    expected = {r: decode(whole, *r) for r in ranges(whole)}
    streamed(monkeypatch)
    a = stretchskin.open(data, verify=True)
    for r, want in expected.items():
        for got, w in zip(decode(a, *r), want):
            np.testing.assert_array_equal(got, w, err_msg=f"{path} frames {r}")


@pytest.mark.parametrize("row", INVALID, ids=[r["path"] for r in INVALID])
def test_streamed_blocks_give_the_same_codes(row, streamed):
    data = (VECTORS / row["path"]).read_bytes()
    with pytest.raises(stretchskin.StretchSkinError) as info:
        a = stretchskin.open(data)
        for g in range(len(a.groups)):              # every particle group (spec 16): PBLKs streamed too
            a.frames(group=g)
    assert info.value.code == int(row["code"]), f"{row['path']}: {info.value}"


def test_the_crafted_cases_decode_to_their_known_frames(tmp_path, streamed):
    """Small versions of tools/make_memory_cases.py's cases, streamed, against the positions
    the tool computes from their content (not from a decoder)."""
    for case in (make_memory_cases.fblk_case(40, 700), make_memory_cases.rblk_case(9, 500),
                 make_memory_cases.many_frames_case(3 * 4096 + 5, 4096), make_memory_cases.ancillary_case(3 << 20)):
        path = tmp_path / f"{case.name}.ssk"
        make_memory_cases.write(case, path)
        got = stretchskin.open(path).frame(case.frame)
        err = np.abs(got.astype(np.float64) - case.expected).max()
        assert err <= make_memory_cases.frame_tau(case), case.name
        assert (np.abs(case.expected - case.rest).max() > 0) == case.name.startswith(("fblk", "rblk")), case.name


def _with_late_value(bones: int, frames: int, value: int) -> bytes:
    """An FBLK block (Predictor 0, translation-x width 4) whose last bone holds ``value`` at its last frame."""
    rig, bind = make_memory_cases.triangle((0, 1, bones - 1))
    data = make_memory_cases.zstd_frame(4 * bones * frames, make_memory_cases.sparse_rows(
        bones, 4 * frames, "<u4", {(bones - 1, frames - 1): make_memory_cases.zigzag(value)}))
    return make_memory_cases.assemble(
        make_memory_cases.before_strm(rig, bind, frames, 0.1), make_memory_cases.strm_head(frames, 1),
        [(0, frames, make_memory_cases.fblk(0, frames, 0, [0, 0, 0, 4, 0, 0], data))])


@pytest.mark.parametrize("stream_bytes", [0, 16 << 20])
def test_a_value_beyond_2_28_late_in_a_block_is_corrupt_when_frame_0_is_asked(stream_bytes, monkeypatch):
    monkeypatch.setattr(archive, "STREAM_BYTES", stream_bytes)
    monkeypatch.setattr(stream, "SLICE_VALUES", 64)
    assert stretchskin.open(_with_late_value(30, 200, 1 << 28)).frame(0).shape == (3, 3)     # the bound itself
    with pytest.raises(stretchskin.CorruptError) as info:
        stretchskin.open(_with_late_value(30, 200, (1 << 28) + 1)).frame(0)
    assert info.value.frame == 199 and info.value.bone == 29


def test_a_damaged_frame_in_a_streamed_block_is_corrupt(streamed):
    """The checksum of the streamed zstd frame is verified at its end (a literal changed, CRC fixed)."""
    rows = make_memory_cases.sparse_rows(6, 4 * 50, "<u4", {(2, 7): 123456})
    frame = bytearray(make_memory_cases.zstd_frame(4 * 6 * 50, rows))
    at = bytes(frame).find((123456).to_bytes(3, "little"))               # a literal of the value
    assert at > 0
    frame[at] ^= 0x01
    rig, bind = make_memory_cases.triangle((0, 2, 5))
    data = make_memory_cases.assemble(make_memory_cases.before_strm(rig, bind, 50, 0.1),
                                      make_memory_cases.strm_head(50, 1),
                                      [(0, 50, make_memory_cases.fblk(0, 50, 0, [0, 0, 0, 4, 0, 0], bytes(frame)))])
    with pytest.raises(stretchskin.CorruptError, match="checksum"):
        stretchskin.open(data).frame(0)


def test_one_frame_of_a_wide_block_takes_little_memory():
    """4096 bones x 1024 frames, every width 0 (the block is streamed by default): the whole-block
    path peaked at 870 MB of numpy arrays for this; one frame now takes about 14 MB, most of it
    the skinning's batch of bone matrices (skinning.FRAME_BATCH frames of B matrices, twice)."""
    rig, bind = make_memory_cases.triangle((0, 2048, 4095))
    empty = make_memory_cases.zstd_compressor().compress(b"")
    data = make_memory_cases.assemble(make_memory_cases.before_strm(rig, bind, 1024, 0.1),
                                      make_memory_cases.strm_head(1024, 1),
                                      [(0, 1024, make_memory_cases.fblk(0, 1024, 0, [0] * 6, empty))])
    a = stretchskin.open(data)
    tracemalloc.start()
    try:
        a.frame(700)
        a.bone_matrices(700, 701)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20, peak
    np.testing.assert_array_equal(a.frame(700), a.rig.vertices)


def test_an_ancillary_crc_is_read_in_slices(tmp_path, monkeypatch):
    """scan reads an ancillary payload CRC_SLICE bytes at a time and keeps none of it; a wrong CRC is CHECKSUM."""
    case = make_memory_cases.ancillary_case(5 << 20)
    path = tmp_path / "a.ssk"
    make_memory_cases.write(case, path)
    reads = []
    original = reader.Source.read

    def spy(self, offset, length):
        reads.append(length)
        return original(self, offset, length)

    monkeypatch.setattr(reader.Source, "read", spy)
    a = stretchskin.open(path)
    assert max(reads) == reader.CRC_SLICE and sum(r == reader.CRC_SLICE for r in reads) == 5
    assert all(p is None or len(p) < 1 << 20 for p in a._table.payloads.values())
    data = bytearray(path.read_bytes())
    data[case.tail[0] + 8 + 12345] ^= 1
    with pytest.raises(stretchskin.ChecksumError):
        stretchskin.open(bytes(data))
