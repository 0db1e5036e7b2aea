"""BIND chunk: the Draco bind pose and the storage order (spec section 5)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.draco import DRACO_GENERIC, DRACO_POSITION, DRACO_UINT32
from ..container import layout
from ..errors import BindPoseError, CorruptError


@dataclass(frozen=True)
class BindPose:
    """The decoded bind pose: rest positions in input order, faces, storage order."""

    vertices: np.ndarray      # float32 [N, 3]
    faces: np.ndarray         # int32 [M, 3]
    storage_order: np.ndarray  # int64 [N], sigma of spec section 5
    draco: bytes              # the Draco bitstream as stored
    loose: np.ndarray         # int64 [L] loose vertex indices


def split_payload(payload, offset: int):
    """(draco bytes, loose indices, loose positions) after checking the sizes."""
    n = len(payload)
    if n < 8:
        raise CorruptError(f"BIND: expected at least 8 bytes, the payload has {n}", offset=offset)
    d = int.from_bytes(payload[0:4], "little")
    if d > n - 8:
        raise CorruptError(f"BIND: Draco_Size {d} exceeds the {n - 8} bytes available", offset=offset)
    loose_count = int.from_bytes(payload[4 + d:8 + d], "little")
    if loose_count > (n - 8 - d) // 16 or n != 8 + d + 16 * loose_count:
        raise CorruptError(f"BIND: expected a payload of 8 + {d} + 16 x {loose_count} bytes, found {n}",
                           offset=offset + 4 + d)
    rec = np.frombuffer(payload, dtype=np.dtype([("i", "<u4"), ("p", "<f4", 3)]), count=loose_count, offset=8 + d)
    return bytes(payload[4:4 + d]), rec["i"].astype(np.int64), rec["p"].astype(np.float32)


def _draco_decode(draco: bytes, offset: int):
    import DracoPy
    try:
        mesh = DracoPy.decode(draco)
    except Exception as exc:
        raise BindPoseError(f"BIND: the Draco bitstream does not decode ({type(exc).__name__}: {exc})",
                            offset=offset) from None
    attrs = getattr(mesh, "attributes", None) or []
    pos = [a for a in attrs if a["attribute_type"] == DRACO_POSITION]
    gen = [a for a in attrs if a["attribute_type"] == DRACO_GENERIC]
    if len(pos) != 1 or len(gen) != 1:
        raise BindPoseError(f"BIND: expected one POSITION and one GENERIC attribute, found {len(pos)} and {len(gen)}",
                            offset=offset)
    if gen[0]["num_components"] != 1 or gen[0]["data_type"] != DRACO_UINT32:
        raise BindPoseError("BIND: the GENERIC attribute must be 1 component of UINT32", offset=offset)
    if pos[0]["num_components"] != 3:
        raise BindPoseError("BIND: the POSITION attribute must have 3 components", offset=offset)
    points = np.asarray(pos[0]["data"], dtype=np.float32).reshape(-1, 3)
    src = np.asarray(gen[0]["data"]).reshape(-1).astype(np.int64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    if len(src) != len(points):
        raise BindPoseError("BIND: attribute lengths differ", offset=offset)
    return points, src, faces


def decode_bind_pose(payload, offset: int, vertex_count: int, face_count: int) -> BindPose:
    """Apply the six rules of spec section 5."""
    draco, loose_idx, loose_pos = split_payload(payload, offset)
    points, src, tri = _draco_decode(draco, offset + 4)
    n = vertex_count
    if len(src) and src.max() >= n:
        d = int(np.argmax(src >= n))
        raise BindPoseError(f"BIND: Draco point {d} has source index {src[d]}, expected < {n}", offset=offset + 4)
    if len(tri) and (tri.min() < 0 or tri.max() >= len(points)):
        raise BindPoseError("BIND: a Draco triangle names a point that does not exist", offset=offset + 4)
    # 6. every Draco point is a corner of a triangle
    used = np.zeros(len(points), dtype=bool)
    used[tri.ravel()] = True
    if not used.all():
        raise BindPoseError(f"BIND: Draco point {int(np.argmin(used))} is a corner of no triangle", offset=offset + 4)
    uniq, first = np.unique(src, return_index=True)
    order = np.sort(first)                     # first occurrences in point order
    sigma_draco = src[order]
    vertices = np.zeros((n, 3), dtype=np.float32)
    seen = np.zeros(n, dtype=bool)
    vertices[sigma_draco] = points[order]
    seen[sigma_draco] = True
    if len(loose_idx):
        if loose_idx.max() >= n:
            raise BindPoseError(f"BIND: loose index {int(loose_idx.max())} is not < {n}", offset=offset + 8 + len(draco))
        if seen[loose_idx].any() or len(np.unique(loose_idx)) != len(loose_idx):
            raise BindPoseError("BIND: a loose index repeats a vertex that already has a position",
                                offset=offset + 8 + len(draco))
        vertices[loose_idx] = loose_pos
        seen[loose_idx] = True
    if not seen.all():
        missing = int(np.argmin(seen))
        raise BindPoseError(f"BIND: vertex {missing} (of {n}) receives no position; {int((~seen).sum())} are missing",
                            offset=offset)
    if not (np.abs(vertices) <= layout.MAX_MAGNITUDE).all():                 # False for NaN and inf too
        raise BindPoseError("BIND: a rest position is not finite or beyond 2^48 in magnitude", offset=offset)
    faces = src[tri]
    if len(faces) != face_count:
        raise BindPoseError(f"BIND: expected {face_count} faces (META), the Draco mesh has {len(faces)}", offset=offset + 4)
    sigma = np.concatenate([sigma_draco, loose_idx])
    vertices.setflags(write=False)
    return BindPose(vertices, faces.astype(np.int32), sigma, draco, loose_idx)
