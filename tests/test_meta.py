"""META validation (spec section 4): the key table, the frame-time rules and map keys at depth."""
from __future__ import annotations

import msgpack
import pytest

import stretchskin
from conftest import VECTORS
from stretchskin.container import layout
from stretchskin.decode.meta import KEYS, parse_meta
from stretchskin.errors import CorruptError, LimitError

BASE = dict(vertex_count=3, face_count=1, bone_count=1, frame_count=2, dt=0.5)


def parse(obj):
    return parse_meta(msgpack.packb(obj, use_bin_type=True), 100, layout.HARD_LIMITS)


def test_the_table_follows_the_spec_order():
    spec = (layout.__file__.rsplit("/codec/", 1)[0] + "/format-spec/spec.md")
    text = open(spec, encoding="utf-8").read()
    table = text[text.index("## 4 META"):text.index("## 5 BIND")]
    names = [line.split("`")[1] for line in table.splitlines() if line.startswith("| `")]
    assert [k.name for k in KEYS] == names


def test_defaults_and_a_valid_map():
    meta = parse(BASE)
    assert meta["t0"] == 0.0 and meta["unit"] == "unit"


@pytest.mark.parametrize("key", [1.5, True, b"bin", msgpack.ExtType(5, b"x"), msgpack.Timestamp(5, 0)])
def test_nested_keys_of_other_types_are_corrupt(key):
    packed = msgpack.packb(dict(BASE, encoder={"a": [0, {key: 1}]}), use_bin_type=True, strict_types=False)
    with pytest.raises(CorruptError, match=r"the map at \['encoder'\]\['a'\]\[1\] has key") as info:
        parse_meta(packed, 100, layout.HARD_LIMITS)
    kind = "Extension" if isinstance(key, msgpack.ExtType) else type(key).__name__
    assert info.value.offset == 100 and kind in str(info.value)


@pytest.mark.parametrize("code", [-66, -128, 5])
def test_extensions_of_any_type_code_are_values_not_errors(code):
    """Only type -1 (timestamp) has rules; a reserved negative code is a value like another (msgpack-
    python's ExtType refuses negative codes: the bytes are written by hand: ext 8, length 0)."""
    raw = bytes([0xC7, 0, code & 0xFF])
    meta = parse_meta(msgpack.packb(dict(BASE, x=None))[:-1] + raw, 100, layout.HARD_LIMITS)
    assert (meta["x"].code, meta["x"].data) == (code, b"")
    as_key = msgpack.packb(dict(BASE, x=None))[:-1] + b"\x81" + raw + b"\x01"      # {ext: 1} under 'x'
    with pytest.raises(CorruptError, match="has key"):
        parse_meta(as_key, 100, layout.HARD_LIMITS)


@pytest.mark.parametrize("key", [(1, 2), {"m": 1}])
def test_array_and_map_keys_are_corrupt(key):
    """msgpack-python cannot build such a map; the bytes are written by hand: fixmap of 1 under 'x'."""
    inner = b"\x81" + msgpack.packb(key) + b"\x01"
    packed = msgpack.packb(dict(BASE, x=None))[:-1] + inner           # 'x': nil is the last entry
    with pytest.raises(CorruptError, match="map key is an array or a map"):
        parse_meta(packed, 100, layout.HARD_LIMITS)


def _timestamp(length, seconds, nanoseconds=0):
    import make_vectors
    return make_vectors.timestamp(length, seconds, nanoseconds)


@pytest.mark.parametrize("raw", [_timestamp(8, 5, 10 ** 9), _timestamp(12, 5, 10 ** 9), _timestamp(5, 0),
                                 _timestamp(0, 0), _timestamp(16, 0)])
def test_malformed_timestamps_are_corrupt(raw):
    packed = msgpack.packb(dict(BASE, x=None))[:-1] + raw
    with pytest.raises(CorruptError, match="timestamp extension"):
        parse_meta(packed, 100, layout.HARD_LIMITS)


def test_well_formed_timestamps_are_accepted():
    raw = b"\x93" + _timestamp(4, 7) + _timestamp(8, (1 << 34) - 1, 999_999_999) + _timestamp(12, -1, 0)
    meta = parse_meta(msgpack.packb(dict(BASE, x=None))[:-1] + raw, 100, layout.HARD_LIMITS)
    assert meta["x"] == [msgpack.Timestamp(7, 0), msgpack.Timestamp((1 << 34) - 1, 999_999_999),
                         msgpack.Timestamp(-1, 0)]


@pytest.mark.parametrize("key", [7, -3, None, "name"])
def test_nested_integer_nil_and_string_keys_are_allowed(key):
    assert parse(dict(BASE, encoder={key: {"deeper": {key: 1}}}))["encoder"] == {key: {"deeper": {key: 1}}}


def test_unknown_keys_are_ignored():
    assert parse(dict(BASE, __proto__={"x": 1}, zzz=[1, 2]))["__proto__"] == {"x": 1}


@pytest.mark.parametrize("change, message", [
    (dict(dt="x"), "'dt' expected"),
    (dict(times=[0, 1]), "exactly one of 'dt' and 'times'"),
    (dict(t0=float("inf")), "'t0' expected"),
    (dict(dt=1e-300, t0=1.0), "too small"),
    (dict(unit=3), "'unit' expected"),
    (dict(up=[0, 1]), "'up' expected"),
    (dict(source_ids=[1, 2]), "'source_ids' expected"),
    (dict(source_ids=[0, 1, 2], source_id_runs=[0, 3]), "exclude each other"),
    (dict(bone_names=[1]), "'bone_names' expected"),
])
def test_bad_values_are_corrupt(change, message):
    with pytest.raises(CorruptError, match=message):
        parse(dict(BASE, **change))


def test_times_are_compared_exactly():
    meta = dict(BASE)
    meta.pop("dt")
    meta["frame_count"] = 2
    big = 2 ** 53
    meta["times"] = [big, float(big)]        # equal as numbers: not strictly increasing
    with pytest.raises(CorruptError, match="strictly increasing"):
        parse(meta)
    meta["times"] = [float(big), big + 1]    # equal after conversion to float64, but increasing
    assert parse(meta)["times"] == [float(big), big + 1]


def test_counts_beyond_a_limit():
    with pytest.raises(LimitError):
        parse(dict(BASE, bone_count=layout.HARD_LIMITS.max_bones + 1))
    low = layout.Limits(max_frames=1)
    with pytest.raises(LimitError):
        parse_meta(msgpack.packb(BASE), 0, low)


def huge_frame_count() -> bytes:
    """The minimal vector's rig with F = 2^28 frames in 4096 blocks of 65536, every plane of
    width 0 (every frame the rest pose): a legal file of about 250 KB."""
    import make_vectors
    from stretchskin.container.chunks import assemble
    base = make_vectors.minimal()
    frames, per_block = 1 << 28, 1 << 16
    meta = msgpack.unpackb(make_vectors.payload_of(base, layout.META))
    meta.update(frame_count=frames, dt=1 / 30, t0=0.0)
    fixed = [(layout.META, msgpack.packb(meta))] + [(t, make_vectors.payload_of(base, t))
                                                     for t in (layout.BIND, layout.BONE, layout.SKIN)]
    strm = layout.STRM_HEAD.pack(frames, frames // per_block, layout.SCALE_NONE, bytes(3), 1e-3, 1e-3, 0.0)
    planes = layout.PLANES[layout.SCALE_NONE]
    empty = make_vectors.zstd(b"")
    blocks = [(first, per_block, layout.FBLK_HEAD.pack(first, per_block, layout.PREDICTOR_NONE, planes)
               + bytes(planes) + empty) for first in range(0, frames, per_block)]
    return assemble(fixed, strm, blocks)


def test_frame_times_are_lazy():
    """Opening a file of 2^28 frames builds no per-frame array: fast, and little memory."""
    import time
    import tracemalloc

    import numpy as np

    import stretchskin
    data = huge_frame_count()
    began = time.perf_counter()
    stretchskin.open(data)
    seconds = time.perf_counter() - began
    tracemalloc.start()                              # traced apart: tracing slows the open down
    a = stretchskin.open(data)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert a.frame_count == len(a.times) == 1 << 28
    assert seconds < 0.5 and peak < 16 << 20, (seconds, peak)
    last = (1 << 28) - 1
    assert a.times[-1] == a.times[last] == 0.0 + (1 / 30) * last
    np.testing.assert_array_equal(a.times[last - 2:], (1 / 30) * np.arange(last - 2, last + 1, dtype=np.float64))
    assert a.motion(last - 2).times.tolist() == a.times[last - 2:].tolist()
    np.testing.assert_array_equal(a.frame(last), a.rig.vertices)


def test_source_ids_beyond_int64_are_kept_exactly():
    """msgpack integers reach 2^64 - 1 (and -2^63): such source ids are valid META (spec 4) and
    come back as Python integers, not an overflow."""
    import make_vectors as mv
    base = (VECTORS / "valid" / "minimal.ssk").read_bytes()
    for ids in ([0, (1 << 64) - 1, 5], [-(1 << 63), 1, 2]):
        a = stretchskin.open(mv.edit_meta(base, source_ids=ids))
        assert [int(x) for x in a.source_ids] == ids and a.groups[0].ids.tolist() == ids
    runs = stretchskin.open(mv.edit_meta(base, source_id_runs=[(1 << 64) - 3, 3]))
    assert [int(x) for x in runs.source_ids] == [(1 << 64) - 3, (1 << 64) - 2, (1 << 64) - 1]
