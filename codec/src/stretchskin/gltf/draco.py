"""KHR_draco_mesh_compression for the skinned primitive (docs/gltf.md, "Draco").

Takes the primitive's vertex attributes (positions, normals, joint and weight sets) and faces;
gives one Draco bitstream and, per glTF attribute, the Draco attribute's unique id and the
decoded values that a glTF loader will see (their count and the POSITION min/max go into the
accessors, which have no bufferView under the extension).

Joints and weights are Draco GENERIC attributes of integer type, which Draco stores losslessly:
the weight sums stay exact. Positions are quantized by Draco; :func:`draco_position_bits`
finds the bit depth at which the archive's own bind pose (itself a Draco quantization, spec
section 5) is re-quantized without change, so that ``--draco`` adds no position error there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.draco import DRACO_NORMAL, DRACO_POSITION, extent as position_extent, grid_step
_JOINT_ID = 10          # unique ids we give the generic attributes: 10 + set, 20 + set
_WEIGHT_ID = 20
_PROBE_ID = 30


@dataclass(frozen=True)
class DracoPrimitive:
    data: bytes
    attribute_ids: dict          # glTF semantic -> Draco unique id
    decoded: dict                # glTF semantic -> decoded values [P, C]; "indices" -> [T, 3]
    position_bits: int


def _dracopy():
    import DracoPy
    return DracoPy


def draco_position_bits(vertices: np.ndarray, faces: np.ndarray, *, lo: int = 8, hi: int = 20,
                        fallback: int = 16) -> int:
    """The smallest bit depth in ``lo..hi`` at which Draco reproduces ``vertices`` to within
    1/64 of a quantization step (float32 rounding of the grid); else ``fallback``."""
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    probe = np.arange(len(v), dtype=np.uint32)[:, None]
    extent = position_extent(v)
    if not extent > 0:
        return fallback
    draco = _dracopy()
    for bits in range(lo, hi + 1):
        m = draco.decode(draco.encode(v, f, quantization_bits=bits, compression_level=0,
                                      generic_attributes={_PROBE_ID: probe}))
        src = m.get_attribute_by_unique_id(_PROBE_ID)["data"][:, 0].astype(np.int64)
        err = float(np.abs(np.asarray(m.points, dtype=np.float64) - v[src]).max())
        if err <= grid_step(extent, bits) / 64:
            return bits
    return fallback


def encode_primitive(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None,
                     joints: list, weights: list, *, position_bits: int | None = None,
                     normal_bits: int = 10, compression_level: int = 10) -> DracoPrimitive:
    """Encode the primitive with Draco's edgebreaker coder and decode it back.

    Draco reorders (and may split) vertices, and drops vertices that no face uses; the glTF
    primitive is the decoded one, so the archive's vertex order is not kept (a viewer does not
    need it).
    """
    draco = _dracopy()
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    bits = position_bits if position_bits is not None else draco_position_bits(v, f)
    generic = {}
    for s, (j, w) in enumerate(zip(joints, weights)):
        generic[_JOINT_ID + s] = np.ascontiguousarray(j)
        generic[_WEIGHT_ID + s] = np.ascontiguousarray(w)
    kwargs = {}
    if normals is not None:
        kwargs = dict(normals=np.ascontiguousarray(normals, dtype=np.float64),   # DracoPy wants float64
                      normal_quantization_bits=normal_bits)
    data = draco.encode(v, f, quantization_bits=bits, compression_level=compression_level,
                        generic_attributes=generic, **kwargs)
    m = draco.decode(data)
    ids, decoded = {}, {}
    by_type = {}
    for att in m.attributes:
        by_type.setdefault(att["attribute_type"], []).append(att)
    pos = by_type[DRACO_POSITION][0]
    ids["POSITION"], decoded["POSITION"] = int(pos["unique_id"]), np.asarray(pos["data"], dtype=np.float32)
    if normals is not None:
        nrm = by_type[DRACO_NORMAL][0]
        ids["NORMAL"], decoded["NORMAL"] = int(nrm["unique_id"]), np.asarray(nrm["data"], dtype=np.float32)
    for s in range(len(joints)):
        for name, uid, dtype in ((f"JOINTS_{s}", _JOINT_ID + s, joints[s].dtype),
                                 (f"WEIGHTS_{s}", _WEIGHT_ID + s, weights[s].dtype)):
            att = m.get_attribute_by_unique_id(uid)
            ids[name], decoded[name] = uid, np.asarray(att["data"]).astype(dtype)
    decoded["indices"] = np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)
    return DracoPrimitive(data, ids, decoded, bits)
