"""META validation (spec section 4): the key table, the frame-time rules and map keys at depth."""
from __future__ import annotations

import msgpack
import pytest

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


@pytest.mark.parametrize("key", [1.5, True, b"bin", msgpack.ExtType(5, b"x")])
def test_nested_keys_of_other_types_are_corrupt(key):
    packed = msgpack.packb(dict(BASE, encoder={key: 1}), use_bin_type=True, strict_types=False)
    with pytest.raises(CorruptError, match="nested map has key") as info:
        parse_meta(packed, 100, layout.HARD_LIMITS)
    assert info.value.offset == 100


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
