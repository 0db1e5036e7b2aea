"""META chunk: the metadata map (spec section 4)."""
from __future__ import annotations

import math

import msgpack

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


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _is_float(v):
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def parse_meta(payload, offset: int, limits: layout.Limits) -> dict:
    """Decode and validate the metadata map; return it with the defaults applied."""
    n = len(payload)
    try:
        meta = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False, use_list=True,
                               max_str_len=n, max_bin_len=n, max_array_len=n, max_map_len=n, max_ext_len=n)
    except Exception as exc:  # msgpack raises ExtraData, FormatError, StackError, ValueError, ...
        raise CorruptError(f"META: expected one msgpack map, the payload does not decode ({type(exc).__name__}: {exc})",
                           offset=offset) from None
    if not isinstance(meta, dict):
        raise CorruptError(f"META: expected a msgpack map, found {type(meta).__name__}", offset=offset)
    if _depth(meta, layout.HARD_LIMITS.max_depth) > layout.HARD_LIMITS.max_depth:
        raise CorruptError(f"META: nesting deeper than {layout.HARD_LIMITS.max_depth}", offset=offset)
    for k in meta:
        if not isinstance(k, str):
            raise CorruptError(f"META: expected string keys, found key {k!r}", offset=offset)

    def bad(key, want):
        raise CorruptError(f"META: key {key!r} expected {want}, found {meta.get(key)!r}", offset=offset)

    for key, lo, hi, lim in (("vertex_count", 1, 1 << 24, limits.max_vertices),
                             ("face_count", 1, 1 << 25, limits.max_faces),
                             ("bone_count", 1, 4096, limits.max_bones),
                             ("frame_count", 1, 1 << 28, limits.max_frames)):
        if key not in meta:
            raise CorruptError(f"META: required key {key!r} is missing", offset=offset)
        v = meta[key]
        if not _is_int(v) or v < lo:
            bad(key, f"an integer >= {lo}")
        if v > min(hi, lim):
            raise LimitError(f"META: {key} = {v} exceeds the limit {min(hi, lim)}", offset=offset)
    frames = meta["frame_count"]
    has_dt, has_times = "dt" in meta, "times" in meta
    if has_dt == has_times:
        raise CorruptError("META: expected exactly one of 'dt' and 'times'", offset=offset)
    if has_dt:
        if not _is_float(meta["dt"]) or meta["dt"] <= 0:
            bad("dt", "a finite number > 0")
        meta.setdefault("t0", 0.0)
        if not _is_float(meta["t0"]):
            bad("t0", "a finite number")
        t0, dt = float(meta["t0"]), float(meta["dt"])
        end = t0 + dt * (frames - 1)
        if not math.isfinite(end) or dt < 2.0 ** -40 * max(abs(t0), abs(end)):
            raise CorruptError(f"META: dt = {dt!r} is too small against t0 = {t0!r} for {frames} distinct frame "
                               "times (spec: dt >= 2^-40 max(|t0|, |t0 + dt (F-1)|))", offset=offset)
    else:
        if "t0" in meta:
            raise CorruptError("META: 't0' is only allowed with 'dt'", offset=offset)
        t = meta["times"]
        if not isinstance(t, list) or len(t) != frames or not all(_is_float(x) for x in t):
            bad("times", f"an array of {frames} finite numbers")
        if any(b <= a for a, b in zip(t, t[1:])):
            bad("times", "strictly increasing times")
    meta.setdefault("unit", "unit")
    for key, kind in (("unit", str), ("producer", str), ("encoder", dict), ("stretch", dict)):
        if key in meta and not isinstance(meta[key], kind):
            bad(key, kind.__name__)
    if "unit_m" in meta and (not _is_float(meta["unit_m"]) or meta["unit_m"] <= 0):
        bad("unit_m", "a finite number > 0")
    for key in ("gravity", "up"):
        if key in meta:
            v = meta[key]
            if not isinstance(v, list) or len(v) != 3 or not all(_is_float(x) for x in v):
                bad(key, "an array of 3 finite numbers")
    if "source_ids" in meta:
        v = meta["source_ids"]
        if not isinstance(v, list) or len(v) != meta["vertex_count"] or not all(_is_int(x) for x in v):
            bad("source_ids", f"an array of {meta['vertex_count']} integers")
    if "source_id_runs" in meta:
        v = meta["source_id_runs"]
        if "source_ids" in meta:
            raise CorruptError("META: 'source_ids' and 'source_id_runs' exclude each other", offset=offset)
        if (not isinstance(v, list) or len(v) % 2 or not all(_is_int(x) for x in v)
                or any(c < 1 for c in v[1::2]) or sum(v[1::2]) != meta["vertex_count"]):
            bad("source_id_runs", f"[start, count, ...] pairs with counts >= 1 summing to {meta['vertex_count']}")
    if "bone_names" in meta:
        v = meta["bone_names"]
        if not isinstance(v, list) or len(v) != meta["bone_count"] or not all(isinstance(x, str) for x in v):
            bad("bone_names", f"an array of {meta['bone_count']} strings")
    return meta


def source_ids(meta: dict):
    """Per-vertex source indices (int64 [N]) from ``source_ids`` or ``source_id_runs``, or None."""
    import numpy as np
    if "source_ids" in meta:
        return np.asarray(meta["source_ids"], dtype=np.int64)
    if "source_id_runs" in meta:
        runs = meta["source_id_runs"]
        return np.concatenate([np.arange(s, s + c, dtype=np.int64) for s, c in zip(runs[::2], runs[1::2])])
    return None


def frame_times(meta: dict):
    """Times of all frames as float64 [F]."""
    import numpy as np
    f = meta["frame_count"]
    if "times" in meta:
        return np.asarray(meta["times"], dtype=np.float64)
    return meta["t0"] + meta["dt"] * np.arange(f, dtype=np.float64)
