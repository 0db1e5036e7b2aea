"""Linear blend skinning (spec section 10, step 6), vectorised over a block of frames.

``v'_i = sum_j w_ij M_j [v_i; 1]``. Vertices are grouped by the set of bones that move them
(a chain rig has about one group per bone); for a group with bones ``S`` the positions of all
frames are one float32 product ``M[(f, r), (S, c)] @ Z[(S, c), i]`` with the fixed
``Z[(j, c), i] = w_ij [v_i; 1]_c``. That costs ``12 K`` multiply-adds per vertex and frame.
Rigs with many distinct bone sets group vertices by their main bone (each group with the union
of its members' bones), or, when that costs more than half of it, use one dense product over
all bones, or, when even that would not fit, a gather over the K influences. The residual's
prediction (:class:`ResidualPrediction`) groups runs of consecutive vertices in storage order,
so that its products write the vertices where the residual adds to them.

The products are float32 (what spec section 10 allows for step 6) unless the skinner is made
with ``dtype=np.float64``: the prediction of an archive with a residual layer, which the spec
requires in float64 and which the encoder computes with this same code.
"""
from __future__ import annotations

import numpy as np

MAX_GROUPS = 256
FRAME_BATCH = 16
DENSE_MAX_ELEMENTS = 1 << 25
RUN_LENGTH = 128           # vertices per product of the residual's prediction (measured: 64-1024 on the shared worm and horse)


class Skinner:
    """Precomputed weights of a rig; ``positions(M)`` skins bone matrices [n, B, 3, 4]."""

    def __init__(self, rest: np.ndarray, indices: np.ndarray, weights: np.ndarray, bone_count: int,
                 dtype=np.float32, runs: int | None = None):
        self.dtype = np.dtype(dtype)
        self.rest = np.asarray(rest, dtype=np.float32)
        n = len(self.rest)
        self.bone_count = bone_count
        self.indices = np.asarray(indices, dtype=np.int64)
        self.weights = np.asarray(weights, dtype=np.float64)
        vh = np.concatenate([self.rest.astype(np.float64), np.ones((n, 1))], axis=1)
        self.groups = None
        self.z_t = None
        self.position_of = None
        grouping = _grouping(self.indices, self.weights, bone_count) if runs is None \
            else _runs(self.indices, self.weights, bone_count, runs)
        if grouping is not None:
            inverse, bone_lists = grouping
            order = np.argsort(inverse, kind="stable")
            position_of = np.empty(n, dtype=np.int64)                  # vertex -> column in group order
            position_of[order] = np.arange(n)
            # out[f, 3 i + r] = res[f, r N + position_of[i]]: one gather for all frames
            self.gather = (np.arange(3)[None, :] * n + position_of[:, None]).reshape(-1)
            self.position_of = None if runs is not None else position_of       # runs keep the vertex order
            self.groups = []
            start = 0
            counts = np.bincount(inverse, minlength=len(bone_lists))
            for g, bones in enumerate(bone_lists):
                members = order[start:start + counts[g]]
                rows = np.zeros((len(members), len(bones)))             # w_ij of the group's bones
                k_idx = self.indices[members]
                live = self.weights[members] > 0
                np.add.at(rows, (np.nonzero(live)[0], np.searchsorted(bones, k_idx[live])), self.weights[members][live])
                z = (rows[:, :, None] * vh[members][:, None, :]).reshape(len(members), -1)
                cols = (bones[:, None] * 4 + np.arange(4)[None, :]).reshape(-1)
                self.groups.append((start, start + counts[g], cols, np.ascontiguousarray(z.T.astype(self.dtype))))
                start += counts[g]
        elif n * bone_count * 4 <= DENSE_MAX_ELEMENTS:
            dense_rows = np.zeros((n, bone_count))
            np.add.at(dense_rows, (np.arange(n)[:, None], self.indices), self.weights)
            z = (dense_rows[:, :, None] * vh[:, None, :]).reshape(n, bone_count * 4)
            self.z_t = np.ascontiguousarray(z.T.astype(self.dtype))      # [4B, N]

    def positions(self, m: np.ndarray, out: np.ndarray | None = None, first: int = 0) -> np.ndarray:
        """[n, N, 3] in the skinner's dtype from bone matrices float64 [n, B, 3, 4] of frames
        ``first ..`` (written into ``out``, which may be float32 for a float64 skinner: the sums
        are rounded once).

        Frames go through in batches of ``FRAME_BATCH`` so that the intermediate products stay in
        cache (measured: 2.3x faster than one batch of 100 frames on the 5,695-vertex worm)."""
        nf = m.shape[0]
        if out is None:
            out = np.empty((nf, len(self.rest), 3), dtype=self.dtype)
        for at, mb, lo, hi in _batches(m, first):
            if hi - lo == FRAME_BATCH:
                self._positions(mb, out[at:at + FRAME_BATCH])
            else:
                part = np.empty((FRAME_BATCH,) + out.shape[1:], dtype=out.dtype)
                self._positions(mb, part)
                out[at:at + hi - lo] = part[lo:hi]
        return out

    def planar(self, m: np.ndarray, out: np.ndarray | None = None, first: int = 0) -> np.ndarray:
        """The same sums as :meth:`positions`, laid out [n, 3, N] (frame, coordinate, vertex)."""
        nf, n = m.shape[0], len(self.rest)
        if out is None:
            out = np.empty((nf, 3, n), dtype=self.dtype)
        for at, mb, lo, hi in _batches(m, first):
            whole = hi - lo == FRAME_BATCH
            part = out[at:at + FRAME_BATCH] if whole else np.empty((FRAME_BATCH, 3, n), dtype=self.dtype)
            if self.groups is not None and self.position_of is None:      # runs: already in vertex order
                self._group_sums(mb, out=part.reshape(-1, n))
            elif self.groups is not None:
                np.take(self._group_sums(mb).reshape(FRAME_BATCH, 3, n), self.position_of, axis=2, out=part)
            elif self.z_t is not None:
                np.matmul(self._bone_rows(mb), self.z_t, out=part.reshape(-1, n))
            else:
                part[...] = self._gathered(mb).transpose(0, 2, 1)
            if not whole:
                out[at:at + hi - lo] = part[lo:hi]
        return out

    def _bone_rows(self, m: np.ndarray) -> np.ndarray:
        """M[(f, r), (j, c)]: the bone matrices as rows of the products."""
        return np.ascontiguousarray(m.astype(self.dtype).transpose(0, 2, 1, 3)).reshape(m.shape[0] * 3,
                                                                                          self.bone_count * 4)

    def _group_sums(self, m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """[(f, r), vertex in group order] by one product per group of vertices."""
        mm = self._bone_rows(m)
        res = np.empty((len(mm), len(self.rest)), dtype=self.dtype) if out is None else out
        for lo, hi, cols, z_t in self.groups:
            np.matmul(mm[:, cols], z_t, out=res[:, lo:hi])
        return res

    def _gathered(self, m: np.ndarray) -> np.ndarray:
        """[n, N, 3] by a gather over the K influences (rigs too large for the products)."""
        mt = m.astype(self.dtype)
        acc = np.zeros((m.shape[0], len(self.rest), 3), dtype=self.dtype)
        w = self.weights.astype(self.dtype)
        rest = self.rest.astype(self.dtype)
        for k in range(self.indices.shape[1]):
            mk = mt[:, self.indices[:, k]]                              # n, N, 3, 4
            acc += w[None, :, k, None] * (np.einsum("fnij,nj->fni", mk[..., :3], rest) + mk[..., 3])
        return acc

    def _positions(self, m: np.ndarray, out: np.ndarray) -> None:
        nf = m.shape[0]
        n = len(self.rest)
        if self.groups is not None:
            np.take(self._group_sums(m).reshape(nf, 3 * n), self.gather, axis=1, out=out.reshape(nf, 3 * n))
        elif self.z_t is not None:
            out[...] = (self._bone_rows(m) @ self.z_t).reshape(nf, 3, n).transpose(0, 2, 1)
        else:
            out[...] = self._gathered(m)


def _grouping(indices: np.ndarray, weights: np.ndarray, bone_count: int):
    """(group of each vertex, sorted bones of each group) for the products, or None for one dense
    product. Vertices moved by the same set of bones form a group when there are at most
    ``MAX_GROUPS`` such sets (a chain rig); otherwise vertices are grouped by their main bone,
    each group taking the union of its members' bones (a cluster rig with 4 influences: the
    bones near the main one), as long as that costs at most half the dense product. A group's
    zero weights add exact zeros, so every grouping gives the same sums up to rounding order."""
    n = len(indices)
    sets = np.where(weights > 0, indices, bone_count)
    sets = np.sort(sets, axis=1)
    sets[:, 1:][sets[:, 1:] == sets[:, :-1]] = bone_count               # drop repeats
    sets = np.sort(sets, axis=1)
    if sets.shape[1] <= 5:        # one int64 key per row: bones < 4097, 5 digits of base 4097
        code = (sets * (4097 ** np.arange(sets.shape[1], dtype=np.int64))[None, :]).sum(1)
        _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
        keys = sets[first]
    else:
        keys, inverse = np.unique(sets, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    if len(keys) <= MAX_GROUPS:
        return inverse, [key[key < bone_count] for key in keys]
    return _main_bone_groups(indices, weights, bone_count, sets)


def _main_bone_groups(indices: np.ndarray, weights: np.ndarray, bone_count: int, sets: np.ndarray | None = None):
    """Vertices grouped by their strongest bone, each group with the union of its members' bones;
    None when there are more than ``MAX_GROUPS`` or the unions cost more than half the dense product."""
    n = len(indices)
    if sets is None:
        sets = np.where(weights > 0, indices, bone_count)
    main = indices[np.arange(n), np.argmax(weights, axis=1)]
    bones_used, inverse = np.unique(main, return_inverse=True)
    inverse = inverse.reshape(-1)
    if len(bones_used) > MAX_GROUPS:
        return None
    bone_lists = _bone_unions(inverse, len(bones_used), sets, bone_count)
    cost = int(np.bincount(inverse, minlength=len(bone_lists)) @ np.array([len(b) for b in bone_lists]))
    return (inverse, bone_lists) if 2 * cost <= n * bone_count else None


def _runs(indices: np.ndarray, weights: np.ndarray, bone_count: int, length: int):
    """Groups of ``length`` consecutive vertices, each with the union of its members' bones: in
    an order that walks the surface (the bind pose's storage order) neighbours share bones, and
    the products then write the vertices in their own order, with no gather."""
    inverse = np.arange(len(indices)) // length
    groups = -(-len(indices) // length)
    return inverse, _bone_unions(inverse, groups, np.where(weights > 0, indices, bone_count), bone_count)


def _bone_unions(inverse: np.ndarray, groups: int, sets: np.ndarray, bone_count: int) -> list[np.ndarray]:
    """The sorted bones of each group: the union of its members' ``sets`` (``bone_count`` pads)."""
    member = np.zeros((groups, bone_count + 1), dtype=bool)
    member[inverse[:, None], sets] = True
    return [np.nonzero(row[:bone_count])[0] for row in member]


def _batches(m: np.ndarray, first: int):
    """(where in the output, bone matrices of exactly ``FRAME_BATCH`` frames, which of them are
    wanted): frame ``f`` always sits at row ``f mod FRAME_BATCH`` of a product of one shape, the
    rest padded with copies of a neighbour. BLAS libraries round a row differently by its position
    in the product, so this makes a frame decode to the same bits whichever frames are asked for
    together. Calls that start at a multiple of ``FRAME_BATCH`` (whole blocks) pad only their end."""
    nf = m.shape[0]
    lead = first % FRAME_BATCH
    at = 0
    while at < nf:
        lo = lead if at == 0 else 0
        count = min(FRAME_BATCH - lo, nf - at)
        mb = m[at:at + count]
        if count < FRAME_BATCH:
            mb = np.concatenate([np.repeat(mb[:1], lo, axis=0), mb,
                                 np.repeat(mb[-1:], FRAME_BATCH - lo - count, axis=0)])
        yield at, mb, lo, lo + count
        at += count


class ResidualPrediction:
    """The float64 prediction of an archive with a residual layer (spec 15.2), laid out as the
    residual's integers: [n, 3, N] with vertices in the storage order ``sigma`` of the bind pose.
    The encoder and the reference decoder both compute ``predict(m) + Step q`` with it and
    :meth:`output` that sum, so they decode the same float32 values."""

    def __init__(self, rest, indices, weights, bone_count: int, storage_order):
        sigma = np.asarray(storage_order, dtype=np.int64)
        self.storage_order = sigma
        self._skin = Skinner(np.asarray(rest)[sigma], np.asarray(indices)[sigma], np.asarray(weights)[sigma],
                             bone_count, dtype=np.float64, runs=RUN_LENGTH)
        n = len(sigma)
        element = np.empty(n, dtype=np.int64)               # vertex i is storage element element[i]
        element[sigma] = np.arange(n)
        # out[f, 3 i + c] = p[f, c N + element[i]]
        self._gather = (np.arange(3)[None, :] * n + element[:, None]).reshape(-1)

    def predict(self, m: np.ndarray, first: int) -> np.ndarray:
        """float64 [n, 3, N] (storage order) from bone matrices [n, B, 3, 4] of frames ``first ..``."""
        return self._skin.planar(m, first=first)

    def output(self, p: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``p`` [n, 3, N] (storage order) rounded once to float32 [n, N, 3] in input order."""
        nf, n = p.shape[0], len(self.storage_order)
        if out is None:
            out = np.empty((nf, n, 3), dtype=np.float32)
        np.take(p.astype(np.float32).reshape(nf, 3 * n), self._gather, axis=1, out=out.reshape(nf, 3 * n))
        return out


def positions_exact(rest, indices, weights, m) -> np.ndarray:
    """float64 reference skinning (used to make test vectors): [n, N, 3]."""
    rest = np.asarray(rest, dtype=np.float64)
    out = np.zeros((m.shape[0], len(rest), 3))
    for k in range(indices.shape[1]):
        mk = m[:, indices[:, k]]                              # n, N, 3, 4
        out += weights[None, :, k, None] * (np.einsum("fnij,nj->fni", mk[..., :3], rest) + mk[..., 3])
    return out
