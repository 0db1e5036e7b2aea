"""PGRP and PBLK chunks: particle groups (spec section 16).

``parse_groups`` checks every PGRP chunk of a file and gives the groups, the surface first;
``parse_pblk`` gives one moving group's residual integers for one block (the RBLK layout after
a Group field, :mod:`stretchskin.decode.residual`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..container import layout
from ..errors import CorruptError, LimitError, ReservedValueError
from .residual import parse_rblk, stream_rblk
from .skin import parse_skin
from .zstd import decompress_exact


@dataclass(frozen=True)
class Group:
    """One particle group (spec 16.1). ``ids`` uint32 [G] (the source's particle ids),
    ``attribute`` float32 [G] or None, ``max_error`` the bound of its every coordinate.
    ``positions`` float32 [G, 3]: the rest positions of a moving group (Kinds 1, 2), the positions
    of a static one (Kind 3), None for the surface; ``weights`` (indices int32 [G, K], weights
    float64 [G, K]) of a moving group."""

    name: str
    kind: int
    count: int
    max_error: float | None
    ids: np.ndarray
    attribute: np.ndarray | None
    positions: np.ndarray | None = None
    weights: tuple | None = None
    index: int | None = None           # its PGRP's group index (spec 16.1); None for an implied surface

    @property
    def kind_name(self) -> str:
        return layout.KINDS[self.kind]

    @property
    def moving(self) -> bool:
        return self.kind in layout.MOVING_KINDS

    def __repr__(self):
        return f"<Group {self.name!r} {self.kind_name}, {self.count} particles>"


def _fields(payload, at: int, offset: int, where: str):
    """The four sized fields of a PGRP payload from ``at``: [(file offset, bytes)]."""
    out = []
    for name in ("Ids", "Attribute", "Positions", "Weights"):
        if len(payload) - at < layout.FIELD_SIZE.size:
            raise CorruptError(f"{where}: the payload ends before the Size of {name}", offset=offset + at)
        (size,) = layout.FIELD_SIZE.unpack_from(payload, at)
        at += layout.FIELD_SIZE.size
        if size > len(payload) - at:
            raise CorruptError(f"{where}: {name} declares {size} bytes, {len(payload) - at} are left",
                               offset=offset + at - 4)
        out.append((offset + at, payload[at:at + size]))
        at += size
    if at != len(payload):
        raise CorruptError(f"{where}: {len(payload) - at} bytes after the Weights field", offset=offset + at)
    return out


def _u32_or_f32(field, count: int, dtype: str, where: str, limits, minor):
    offset, data = field
    return np.frombuffer(decompress_exact(data, 4 * count, offset, where, limits, minor), dtype=dtype).copy()


def read_positions(field, count: int, max_error: float, where: str, limits, minor) -> np.ndarray:
    """Spec 16.1 field 3, (file offset, bytes): an RBLK payload of one frame with a prediction of
    0; float32 [G, 3]."""
    offset, data = field
    step, q = parse_rblk(data, offset, 0, 1, count, max_error, limits, minor)
    p = step * q[0].astype(np.float64)                                       # 3, G
    if not (np.abs(p) <= layout.MAX_MAGNITUDE).all():
        e = int(np.argmax(~(np.abs(p) <= layout.MAX_MAGNITUDE).all(0)))
        raise CorruptError(f"{where}: point {e} has a coordinate beyond 2^48", offset=offset)
    return np.ascontiguousarray(p.T.astype(np.float32))


def parse_pgrp(payload, offset: int, index: int, vertex_count: int, bone_count: int, surface_error: float,
               limits: layout.Limits, minor: int) -> Group:
    """One PGRP chunk (spec 16.1), its fields checked in order; the rules across chunks are
    :func:`parse_groups`'."""
    where = f"PGRP {index}"
    h = layout.PGRP_HEAD
    if len(payload) < h.size:
        raise CorruptError(f"{where}: expected at least {h.size} bytes, found {len(payload)}", offset=offset)
    kind, name_size, reserved, count, max_error = h.unpack_from(payload)
    if kind not in layout.KINDS:
        raise ReservedValueError(f"{where}: Kind {kind} is not assigned", offset=offset)
    if not 1 <= name_size <= layout.MAX_GROUP_NAME:
        raise CorruptError(f"{where}: Name_Size must be 1..{layout.MAX_GROUP_NAME}, found {name_size}",
                           offset=offset + 1)
    if reserved != b"\0\0":
        raise ReservedValueError(f"{where}: Reserved bytes must be 0, found {reserved.hex()}", offset=offset + 2)
    if count == 0:
        raise CorruptError(f"{where}: Count must be at least 1", offset=offset + 4)
    if count > min(layout.MAX_GROUP_COUNT, limits.max_vertices):
        raise LimitError(f"{where}: Count {count} is above the limit {min(layout.MAX_GROUP_COUNT, limits.max_vertices)}",
                         offset=offset + 4)
    if kind == layout.KIND_SURFACE and count != vertex_count:
        raise CorruptError(f"{where}: the surface group has Count {count}, the archive {vertex_count} vertices",
                           offset=offset + 4)
    if not (math.isfinite(max_error) and 0 < max_error <= layout.MAX_MAGNITUDE):
        raise CorruptError(f"{where}: Max_Error must be finite, > 0 and at most 2^48, found {max_error!r}",
                           offset=offset + 8)
    if kind == layout.KIND_SURFACE and max_error != surface_error:
        raise CorruptError(f"{where}: the surface group's Max_Error {max_error!r} is not RSDL's {surface_error!r}",
                           offset=offset + 8)
    raw = bytes(payload[h.size:h.size + name_size])
    if len(raw) < name_size:
        raise CorruptError(f"{where}: the payload ends inside the Name", offset=offset + h.size)
    try:
        name = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise CorruptError(f"{where}: the Name is not UTF-8", offset=offset + h.size) from None
    if min(raw) < 0x20:
        raise CorruptError(f"{where}: the Name has a control byte", offset=offset + h.size)
    ids, attribute, positions, weights = _fields(payload, h.size + name_size, offset, where)
    need = {"Ids": kind != layout.KIND_SURFACE, "Positions": kind != layout.KIND_SURFACE,
            "Weights": kind in layout.MOVING_KINDS}
    for fname, (at, data) in zip(("Ids", "Positions", "Weights"), (ids, positions, weights)):
        if not need[fname] and len(data):
            raise CorruptError(f"{where}: a {layout.KINDS[kind]} group has no {fname}, found {len(data)} bytes",
                               offset=at - 4)
    group_ids = None
    if kind != layout.KIND_SURFACE:
        # "id[0] = d[0] and id[e] = (id[e-1] + d[e]) mod 2^32": uint32 sums wrap modulo 2^32
        group_ids = np.cumsum(_u32_or_f32(ids, count, "<u4", f"{where} Ids", limits, minor), dtype=np.uint32)
    attr = None
    if len(attribute[1]):
        attr = _u32_or_f32(attribute, count, "<f4", f"{where} Attribute", limits, minor)
        if not np.isfinite(attr).all():
            e = int(np.argmax(~np.isfinite(attr)))
            raise CorruptError(f"{where}: the Attribute of particle {e} is not finite", offset=attribute[0])
    pos = w = None
    if kind != layout.KIND_SURFACE:
        pos = read_positions(positions, count, max_error, f"{where} Positions", limits, minor)
    if kind in layout.MOVING_KINDS:
        at, data = weights
        idx, wq, wmax = parse_skin(data, at, count, bone_count, np.arange(count), limits, minor)
        w = (idx, wq.astype(np.float64) / wmax)
    return Group(name, kind, count, max_error, group_ids, attr, pos, w, index)


def parse_groups(pgrps: list, vertex_count: int, bone_count: int, surface_ids, surface_error: float,
                 limits: layout.Limits, minor: int) -> list[Group]:
    """Every group of a file, the surface first (spec 16.1), from its PGRP (ref, payload) list;
    ``surface_ids`` the surface's ids from META (int64 or, beyond int64, an object array)."""
    groups, names, surface = [], set(), None
    for i, (ref, payload) in enumerate(pgrps):
        g = parse_pgrp(payload, ref.payload_offset, i, vertex_count, bone_count, surface_error, limits, minor)
        if g.kind == layout.KIND_SURFACE:
            if i:
                raise CorruptError(f"PGRP {i}: a surface group must be the first PGRP chunk", offset=ref.payload_offset)
            surface = g
        elif g.name in names or (g.name == layout.SURFACE_NAME and surface is None):
            raise CorruptError(f"PGRP {i}: a second group named {g.name!r}", offset=ref.payload_offset + 16)
        else:
            groups.append(g)
        names.add(g.name)
    ids = surface_ids
    if pgrps:                                  # after the last PGRP: every id a distinct u32 (spec 16.1)
        at = pgrps[-1][0].payload_offset
        if ids.dtype == object or ids.min() < 0 or ids.max() >= 1 << 32:
            bad = next(int(x) for x in ids if not 0 <= int(x) < 1 << 32)
            raise CorruptError(f"META: the surface's source id {bad} is not in 0 .. 2^32 - 1, as a file with "
                               "particle groups needs", offset=at)
        ids = ids.astype(np.uint32)
        same = repeated_id([ids] + [g.ids for g in groups])
        if same is not None:
            raise CorruptError(f"particle id {same} belongs to more than one particle of the groups", offset=at)
    if surface is None:
        surface = Group(layout.SURFACE_NAME, layout.KIND_SURFACE, vertex_count, surface_error, ids, None)
    else:
        surface = Group(surface.name, surface.kind, surface.count, surface.max_error, ids, surface.attribute, index=0)
    return [surface] + groups


def repeated_id(ids: list) -> int | None:
    """The smallest id that occurs more than once in the arrays ``ids``, or None."""
    every = np.sort(np.concatenate([np.asarray(x, dtype=np.int64) for x in ids]))
    same = np.flatnonzero(every[1:] == every[:-1])
    return int(every[same[0]]) if len(same) else None


def _pblk_group(head, offset: int, expected: int, first: int) -> None:
    if len(head) < layout.PBLK_HEAD.size:
        raise CorruptError(f"PBLK: expected at least {layout.PBLK_HEAD.size} bytes, found {len(head)}",
                           offset=offset, frame=first)
    (group,) = layout.PBLK_HEAD.unpack_from(head)
    if group != expected:
        raise CorruptError(f"PBLK: Group {group}, expected {expected} (its place among the block's PBLK chunks)",
                           offset=offset, frame=first)


def parse_pblk(payload, offset: int, group: Group, first_frame: int, frame_count: int, limits: layout.Limits,
               minor: int) -> tuple[float, np.ndarray]:
    """(Step, q [n, 3, G]) of one PBLK payload (spec 16.2)."""
    _pblk_group(payload, offset, group.index, first_frame)
    at = layout.PBLK_HEAD.size
    return parse_rblk(payload[at:], offset + at, first_frame, frame_count, group.count, group.max_error, limits,
                      minor)


def stream_pblk(src, offset: int, length: int, group: Group, first_frame: int, frame_count: int,
                limits: layout.Limits, minor: int, lo: int, hi: int) -> tuple[float, np.ndarray]:
    """Frames ``lo:hi`` of :func:`parse_pblk`'s q, read in slices (:func:`stream_rblk`)."""
    _pblk_group(bytes(src.read(offset, min(length, layout.PBLK_HEAD.size))), offset, group.index, first_frame)
    at = layout.PBLK_HEAD.size
    return stream_rblk(src, offset + at, length - at, first_frame, frame_count, group.count, group.max_error, limits,
                       minor, lo, hi)
