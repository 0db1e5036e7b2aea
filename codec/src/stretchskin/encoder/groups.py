"""Particle groups' encoder (spec section 16): the PGRP payload of each group, and the
weights with which an interior or carried group is skinned.

A moving group's rest positions are its first frame, stored at the group's bound (an RBLK
payload of one frame with a prediction of 0); its weights come from the surface's weights
(:func:`group_weights`); every block then codes its residual against that skinned prediction
with the surface's own residual coder (:class:`stretchskin.encoder.residual.ResidualCoder`).
A static group's positions are stored once, the same way.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..container import layout
from ..container.chunks import is_packed, zstd_compressor
from ..decode.groups import parse_pgrp, read_positions
from ..decode.skinning import ResidualPrediction
from ..errors import InputError
from ..ingest import GroupSource
from ..model import Rig
from .payloads import weights_payload
from .residual import ResidualCoder

KIND_CODES = {"interior": layout.KIND_INTERIOR, "carried": layout.KIND_CARRIED, "static": layout.KIND_STATIC}
#: How interior and carried groups are weighted (measured by tools/measure_group_weights.py,
#: docs/groups.md): ``surface`` blends the weights of the NEIGHBOURS nearest surface vertices by
#: inverse squared distance; ``bone`` binds each particle rigidly to the main bone of its nearest
#: surface vertex; ``harmonic`` solves for weights harmonic through the volume: the Laplace
#: equation on the graph of every point's HARMONIC_NEIGHBOURS nearest points (edges weighted
#: 1 / length), the surface's weights fixed.
WEIGHTINGS = ("surface", "bone", "harmonic")
NEIGHBOURS = 8
HARMONIC_NEIGHBOURS = 16
SLICE = 1 << 14                        # particles weighted at a time ([SLICE, B] float64 per bone)


def group_weights(points: np.ndarray, rig: Rig, method: str = "surface", influences: int | None = None):
    """Bone indices int [G, K] and weights float64 [G, K] (rows sum to 1, decreasing) for
    particles at ``points`` [G, 3] from the surface's rest positions and weights; in slices of
    :data:`SLICE` particles, so memory stays bounded whatever G."""
    if method not in WEIGHTINGS:
        raise InputError(f"group weighting {method!r}: expected one of {', '.join(WEIGHTINGS)}")
    k = min(int(influences or rig.influences), rig.bone_count)
    if method == "harmonic":
        return _strongest(harmonic_weights(points, rig), k)
    tree = cKDTree(np.asarray(rig.vertices, dtype=np.float64))
    nb = 1 if method == "bone" else min(NEIGHBOURS, rig.vertex_count)
    out_idx = np.zeros((len(points), 1 if method == "bone" else k), dtype=np.int32)
    out_w = np.zeros(out_idx.shape)
    for a in range(0, len(points), SLICE):
        p = points[a:a + SLICE]
        d, near = tree.query(p, k=nb)
        d, near = d.reshape(len(p), nb), near.reshape(len(p), nb)
        if method == "bone":
            out_idx[a:a + SLICE, 0] = rig.weight_indices[near[:, 0], np.argmax(rig.weight_values[near[:, 0]], axis=1)]
            out_w[a:a + SLICE, 0] = 1.0
            continue
        w = 1.0 / np.maximum(d, 1e-12) ** 2
        w /= w.sum(1, keepdims=True)
        per_bone = np.zeros((len(p), rig.bone_count))
        rows = np.repeat(np.arange(len(p))[:, None], nb, 1)
        for j in range(rig.influences):
            np.add.at(per_bone, (rows, rig.weight_indices[near, j]), w * rig.weight_values[near, j])
        out_idx[a:a + SLICE], out_w[a:a + SLICE] = _strongest(per_bone, k)
    return out_idx, out_w


def _strongest(per_bone: np.ndarray, k: int):
    """The ``k`` largest weights of each row of ``per_bone`` [G, B] and their bones, renormalized."""
    order = np.argsort(-per_bone, axis=1, kind="stable")[:, :k]
    values = np.take_along_axis(per_bone, order, axis=1)
    return order.astype(np.int32), values / values.sum(1, keepdims=True)


def harmonic_weights(points: np.ndarray, rig: Rig) -> np.ndarray:
    """Per-bone weights float64 [G, B] harmonic on the nearest-neighbour graph of the surface's
    rest vertices and ``points``, equal to the surface's weights on the surface (the discrete
    Laplace equation, one sparse LU for every bone; by the maximum principle each row is in
    [0, 1] and sums to 1)."""
    import scipy.sparse as sparse
    from scipy.sparse.linalg import splu
    rest = np.asarray(rig.vertices, dtype=np.float64)
    nodes = np.concatenate([rest, np.asarray(points, dtype=np.float64)])
    n, k = len(rest), min(HARMONIC_NEIGHBOURS, len(nodes) - 1)
    d, near = cKDTree(nodes).query(nodes, k=k + 1)
    w = sparse.coo_matrix((1.0 / np.maximum(d[:, 1:].ravel(), 1e-12), (np.repeat(np.arange(len(nodes)), k),
                                                                       near[:, 1:].ravel())),
                          shape=(len(nodes),) * 2).tocsr()
    w = w.maximum(w.T)
    lap = (sparse.diags(np.asarray(w.sum(1)).ravel()) - w).tocsr()
    fixed = np.zeros((n, rig.bone_count))
    for j in range(rig.influences):
        np.add.at(fixed, (np.arange(n), rig.weight_indices[:, j]), rig.weight_values[:, j])
    try:
        lu = splu(lap[n:, n:].tocsc())
    except RuntimeError:                        # a cluster of particles with no path to the surface
        raise InputError("harmonic group weights: some particles of the group are not linked to the surface "
                         f"through their {k} nearest neighbours; use group_weighting='surface'") from None
    return np.clip(lu.solve(-(lap[n:, :n] @ fixed)), 0.0, None)


def id_differences(ids) -> bytes:
    """The Ids field's content (spec 16.1): each id minus the one before, modulo 2^32, as u32."""
    ids = np.asarray(ids, dtype=np.uint32)
    return np.diff(ids, prepend=np.uint32(0)).astype("<u4").tobytes()     # uint32 differences wrap


def _sized(data: bytes) -> bytes:
    return layout.FIELD_SIZE.pack(len(data)) + data


def _points_payload(points: np.ndarray, max_error: float) -> bytes:
    """An RBLK payload of one frame holding ``points`` [G, 3] at ``max_error`` with a prediction
    of 0 (spec 16.1, field 3); the bound is checked on what decodes."""
    g = len(points)
    zero = ResidualPrediction(points, np.zeros((g, 1), np.int32), np.ones((g, 1)), 1, np.arange(g))
    coder = ResidualCoder(max_error, zero, 0.0)
    try:
        payload, _ = coder.block(points[None], np.zeros((1, 3, g)), 0, 0.0)
        return payload.result()
    finally:
        coder.close()


@dataclass(frozen=True)
class EncodedGroup:
    """One group as the writer stores it: its PGRP payload and, for a moving group, the decoded
    rest positions and weights that its prediction uses (parsed back from the payload, as a
    decoder sees them)."""

    name: str
    kind: int
    index: int                         # its PGRP's group index
    count: int
    max_error: float
    payload: bytes
    rest: np.ndarray | None            # float32 [G, 3] (moving groups)
    weights: tuple | None              # (indices [G, K], weights float64 [G, K])
    packed: bool = False               # its Positions have a packed plane (spec 15.2, version 1.4)

    @property
    def moving(self) -> bool:
        return self.kind in layout.MOVING_KINDS

    def prediction(self, bone_count: int) -> ResidualPrediction:
        return ResidualPrediction(self.rest, self.weights[0], self.weights[1], bone_count, np.arange(self.count))


def _pgrp(kind: int, name: str, count: int, max_error: float, ids=b"", attribute=None, positions=b"",
          weights=b"") -> bytes:
    """A PGRP payload (spec 16.1): the fixed fields, the Name, then the four sized fields."""
    raw = name.encode("utf-8")
    attr = b"" if attribute is None else zstd_compressor().compress(np.asarray(attribute, "<f4").tobytes())
    return (layout.PGRP_HEAD.pack(kind, len(raw), b"\0\0", count, float(max_error)) + raw
            + b"".join(_sized(f) for f in (ids, attr, positions, weights)))


def surface_payload(name: str, vertex_count: int, max_error: float, attribute) -> bytes:
    """The Kind 0 PGRP (spec 16.1) that names the surface and carries its attribute."""
    return _pgrp(layout.KIND_SURFACE, name, vertex_count, max_error, attribute=attribute)


def encode_group(group: GroupSource, index: int, rig: Rig, max_error: float, *, weighting: str = "surface",
                 weight_size: int = 1) -> EncodedGroup:
    """The PGRP payload of ``group`` (group index ``index``), its first frame as the rest pose,
    and what a decoder makes of it (parsed back)."""
    kind = KIND_CODES[group.kind]
    positions = _points_payload(group.frames(0, 1)[0].astype(np.float64), max_error)
    weights = b""
    if kind in layout.MOVING_KINDS:       # weighted at the rest positions a decoder has
        rest = read_positions((0, memoryview(positions)), group.count, max_error, "Positions", layout.HARD_LIMITS,
                              layout.VERSION_MINOR_GROUPS)
        idx, w = group_weights(rest.astype(np.float64), rig, weighting)
        weights = weights_payload(idx, w, rig.bone_count, weight_size)
    payload = _pgrp(kind, group.name, group.count, max_error, zstd_compressor().compress(id_differences(group.ids)),
                    group.attribute, positions, weights)
    g = parse_pgrp(memoryview(payload), 0, index, rig.vertex_count, rig.bone_count, max_error, layout.HARD_LIMITS,
                   layout.VERSION_MINOR_GROUPS)
    return EncodedGroup(group.name, kind, index, group.count, float(max_error), payload,
                        g.positions if g.moving else None, g.weights, is_packed(positions))


def pblk_coder(group: EncodedGroup, bone_count: int) -> ResidualCoder:
    """The residual coder of a moving group's PBLK chunks (spec 16.2)."""
    rest = float(np.abs(group.rest.astype(np.float64)).max())
    return ResidualCoder(group.max_error, group.prediction(bone_count), rest,
                         prefix=layout.PBLK_HEAD.pack(group.index))
