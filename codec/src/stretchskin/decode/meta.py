"""META chunk: the metadata map (spec section 4).

Validation is table-driven: :data:`KEYS` has one row per key of the spec's table, in its
order; :func:`parse_meta` checks the map against the rows, then the rules that tie keys
together (the paragraph after the table).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import msgpack
import numpy as np

from ..container import layout
from ..errors import CorruptError, LimitError


def _depth(obj, limit):
    """Nesting depth of a decoded msgpack object, iteratively (no recursion on hostile input)."""
    stack, deepest = [(obj, 1)], 1
    while stack:
        item, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > limit:
            return deepest
        if isinstance(item, dict):
            stack.extend((v, d + 1) for v in item.values())
            stack.extend((k, d + 1) for k in item.keys())
        elif isinstance(item, (list, tuple)):
            stack.extend((v, d + 1) for v in item)
    return deepest


def _bad_key(obj):
    """(path, key) of the first map key at any depth that is not a string, an integer or nil (a
    float, boolean, binary or extension; array and map keys fail in msgpack already), else None.
    The path lists the keys and array indices that lead to the map holding it."""
    stack = [(obj, ())]
    while stack:
        item, path = stack.pop()
        if isinstance(item, dict):
            for k, v in item.items():
                if not (isinstance(k, str) or _is_int(k) or k is None):
                    return path, k
                stack.append((v, path + (k,)))
        elif isinstance(item, list):
            stack.extend((v, path + (i,)) for i, v in enumerate(item))
    return None


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _is_float(v):
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _floats(n):
    return lambda v, meta: isinstance(v, list) and len(v) == n and all(_is_float(x) for x in v)


def _ints_n(count_key):
    return lambda v, meta: isinstance(v, list) and len(v) == meta[count_key] and all(_is_int(x) for x in v)


def _runs(v, meta):
    return (isinstance(v, list) and len(v) % 2 == 0 and all(_is_int(x) for x in v)
            and all(c >= 1 for c in v[1::2]) and sum(v[1::2]) == meta["vertex_count"])


@dataclass(frozen=True)
class Key:
    """One row of the key table of spec section 4."""

    name: str
    expected: str                                   # what the error message says was expected
    check: Callable[[object, dict], bool]           # (value, meta) -> valid
    required: bool = False
    limit: str | None = None                        # the Limits field of a count (section 12)


def _count(name, lo, limit):
    return Key(name, f"an integer >= {lo}", lambda v, meta: _is_int(v) and v >= lo, True, limit)


KEYS = (
    _count("vertex_count", 1, "max_vertices"),
    _count("face_count", 1, "max_faces"),
    _count("bone_count", 1, "max_bones"),
    _count("frame_count", 1, "max_frames"),
    Key("dt", "a finite number > 0", lambda v, meta: _is_float(v) and v > 0),
    Key("t0", "a finite number", lambda v, meta: _is_float(v)),
    Key("times", "an array of frame_count finite numbers, strictly increasing",
        lambda v, meta: (isinstance(v, list) and len(v) == meta["frame_count"] and all(_is_float(x) for x in v)
                         and all(b > a for a, b in zip(v, v[1:])))),
    Key("unit", "a string", lambda v, meta: isinstance(v, str)),
    Key("unit_m", "a finite number > 0", lambda v, meta: _is_float(v) and v > 0),
    Key("gravity", "an array of 3 finite numbers", _floats(3)),
    Key("up", "an array of 3 finite numbers", _floats(3)),
    Key("producer", "a string", lambda v, meta: isinstance(v, str)),
    Key("encoder", "a map", lambda v, meta: isinstance(v, dict)),
    Key("stretch", "a map", lambda v, meta: isinstance(v, dict)),
    Key("source_ids", "an array of vertex_count integers", _ints_n("vertex_count")),
    Key("source_id_runs", "[start, count, ...] pairs with counts >= 1 summing to vertex_count", _runs),
    Key("bone_names", "an array of bone_count strings",
        lambda v, meta: isinstance(v, list) and len(v) == meta["bone_count"] and all(isinstance(x, str) for x in v)),
)


@dataclass(frozen=True)
class Extension:
    """A msgpack extension value other than a timestamp, of any type code (msgpack-python's
    ExtType refuses the negative codes that msgpack reserves but the spec does not forbid)."""

    code: int
    data: bytes


def _unpack(payload, offset: int) -> dict:
    """"The payload is exactly one msgpack object ..., a map with string keys"."""
    n = len(payload)
    try:
        meta = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False, use_list=True,
                               max_str_len=n, max_bin_len=n, max_array_len=n, max_map_len=n, max_ext_len=n, ext_hook=Extension)
    except TypeError as exc:  # a list or dict as a map key is unhashable
        raise CorruptError(f"META: a map key is an array or a map, expected a string, an integer or nil ({exc})",
                           offset=offset) from None
    except ValueError as exc:  # msgpack checks the timestamp extension (type -1) as it decodes it
        if "timestamp" in str(exc) or "nanoseconds" in str(exc):
            raise CorruptError("META: a timestamp extension (type -1) must have 4, 8 or 12 data bytes and "
                               f"nanoseconds <= 999,999,999 ({exc})", offset=offset) from None
        raise CorruptError(f"META: expected one msgpack map, the payload does not decode ({type(exc).__name__}: {exc})",
                           offset=offset) from None
    except Exception as exc:  # msgpack raises ExtraData, FormatError, StackError, ...
        raise CorruptError(f"META: expected one msgpack map, the payload does not decode ({type(exc).__name__}: {exc})",
                           offset=offset) from None
    if not isinstance(meta, dict):
        raise CorruptError(f"META: expected a msgpack map, found {type(meta).__name__}", offset=offset)
    depth = layout.HARD_LIMITS.max_depth
    if _depth(meta, depth) > depth:
        raise CorruptError(f"META: nesting deeper than {depth}", offset=offset)
    for k in meta:
        if not isinstance(k, str):
            raise CorruptError(f"META: expected string keys in the top-level map, found key {k!r}", offset=offset)
    # keys of nested maps "may be strings, integers or nil"; any other type at any depth is CORRUPT
    bad = _bad_key(meta)
    if bad is not None:
        path, key = bad
        where = "".join(f"[{p!r}]" for p in path)
        raise CorruptError(f"META: the map at {where} has key {key!r} of type {type(key).__name__}, "
                           "expected a string, an integer or nil", offset=offset)
    return meta


def _check_times(meta: dict, offset: int) -> None:
    """"Having both dt and times, or neither, is CORRUPT" and the frame-time rules after the table."""
    if ("dt" in meta) == ("times" in meta):
        raise CorruptError("META: expected exactly one of 'dt' and 'times'", offset=offset)
    if "times" in meta and "t0" in meta:
        raise CorruptError("META: 't0' is only allowed with 'dt'", offset=offset)
    if "dt" in meta:
        t0, dt, frames = float(meta.get("t0", 0.0)), float(meta["dt"]), meta["frame_count"]
        end = t0 + dt * (frames - 1)
        # "t0 + dt (F - 1) (in float64) MUST be finite and dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|)"
        if not math.isfinite(end) or dt < 2.0 ** -40 * max(abs(t0), abs(end)):
            raise CorruptError(f"META: dt = {dt!r} is too small against t0 = {t0!r} for {frames} distinct frame "
                               "times (spec: dt >= 2^-40 max(|t0|, |t0 + dt (F-1)|))", offset=offset)


def parse_meta(payload, offset: int, limits: layout.Limits) -> dict:
    """Decode and validate the metadata map; return it with the defaults applied."""
    meta = _unpack(payload, offset)
    for key in KEYS:
        if key.name not in meta:
            if key.required:
                raise CorruptError(f"META: required key {key.name!r} is missing", offset=offset)
            continue
        v = meta[key.name]
        if not key.check(v, meta):
            raise CorruptError(f"META: key {key.name!r} expected {key.expected}, found {v!r}"[:300], offset=offset)
        if key.limit is not None:
            top = min(getattr(layout.HARD_LIMITS, key.limit), getattr(limits, key.limit))
            if v > top:
                raise LimitError(f"META: {key.name} = {v} exceeds the limit {top}", offset=offset)
        if key.name == "source_id_runs" and "source_ids" in meta:
            raise CorruptError("META: 'source_ids' and 'source_id_runs' exclude each other", offset=offset)
    _check_times(meta, offset)
    if "dt" in meta:
        meta.setdefault("t0", 0.0)
    meta.setdefault("unit", "unit")
    return meta


def source_ids(meta: dict):
    """Per-vertex source indices from ``source_ids`` or ``source_id_runs`` (int64 [N]; an object
    array of Python ints where one is beyond int64: msgpack integers reach 2^64 - 1), or None."""
    if "source_ids" in meta:
        ids = meta["source_ids"]
        fits = -(1 << 63) <= min(ids) and max(ids) < 1 << 63
        return np.asarray(ids, dtype=np.int64 if fits else object)
    if "source_id_runs" in meta:
        runs = list(zip(meta["source_id_runs"][::2], meta["source_id_runs"][1::2]))
        if -(1 << 63) <= min(s for s, _ in runs) and max(s + c for s, c in runs) <= 1 << 63:
            return np.concatenate([np.arange(s, s + c, dtype=np.int64) for s, c in runs])
        return np.array([x for s, c in runs for x in range(s, s + c)], dtype=object)
    return None


class FrameTimes:
    """The frame times (float64 seconds), computed when asked for: ``t0 + f dt`` for a file with
    ``dt`` (no F-element array is built when the archive is opened), else META's ``times``.

    ``len()``; an index gives a float, a slice or an array of indices a float64 array;
    ``np.asarray`` gives all F times."""

    def __init__(self, meta: dict):
        self._count = meta["frame_count"]
        self._listed = np.asarray(meta["times"], dtype=np.float64) if "times" in meta else None
        self._t0, self._dt = (None, None) if "times" in meta else (float(meta["t0"]), float(meta["dt"]))

    def __len__(self) -> int:
        return self._count

    def _at(self, frames):
        """Times of the frame indices ``frames`` (int64 array, each in 0..F-1)."""
        if self._listed is not None:
            return self._listed[frames]
        return self._t0 + self._dt * frames.astype(np.float64)

    def __getitem__(self, key):
        if isinstance(key, slice):
            return self._at(np.arange(*key.indices(self._count), dtype=np.int64))
        frames = np.asarray(key)
        if frames.dtype.kind not in "iu":
            raise TypeError(f"frame indices must be integers, got {key!r}")
        frames = frames.astype(np.int64)
        if ((frames < -self._count) | (frames >= self._count)).any():
            raise IndexError(f"frame index {key!r} is outside 0:{self._count}")
        result = self._at(np.where(frames < 0, frames + self._count, frames))
        return float(result) if result.ndim == 0 else result

    def __array__(self, dtype=None, copy=None):
        times = self[:]
        return times if dtype is None else times.astype(dtype)

    def __repr__(self) -> str:
        return f"FrameTimes({self._count} frames)"


def frame_times(meta: dict) -> FrameTimes:
    """Times of all frames, computed when indexed (see :class:`FrameTimes`)."""
    return FrameTimes(meta)
