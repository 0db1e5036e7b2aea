"""Every measure the benchmark reports, and the round-trip check.

Takes the original frames ``a`` and the decoded frames ``b`` (float [F, N, 3]) and the faces;
gives a dict of measures. RMSE, max error (per vertex, Euclidean), KG error and the
bounding-box diagonal are :mod:`stretchskin.metrics` (one implementation for ``verify``, the
tests and the benchmark); this module adds STED, the rate measures and the largest error of one
coordinate (:func:`max_abs`, the bound that SZ3, zfp and stretchskin's residual layer promise),
computed here from the two arrays alone so that the benchmark's check of that promise shares no
code with the codec.

STED (Vasa & Skala 2011, "A perception correlated comparison method for dynamic meshes"), as
the benchmark computes it:

* spatial part ``STED_s``: for every frame and edge, the relative edge-length difference
  ``ed = (|e'| - |e|) / |e|``; for every vertex, the standard deviation of ``ed`` over the edges
  of its 1-ring (the edges incident to it), each edge weighted by its original length; the mean
  of that deviation over all vertices and frames. Positions are first divided by the largest
  distance between two vertices of the first original frame (``L``); with a 1-ring
  neighbourhood the relative differences do not depend on that unit, the temporal part does.
* temporal part ``STED_t``: the temporal edge of a vertex between frames f and f+1 has the
  space-time length ``sqrt(dt^2 + |x_(f+1) - x_f|^2 / L^2)`` with frame distance ``dt = 0.0003``;
  its relative difference ``td = (|t'| - |t|) / |t|``; for every vertex and temporal edge, the
  length-weighted standard deviation of ``td`` over a window of 5 temporal edges centred on it
  (cut at the ends of the sequence); the mean over all vertices and temporal edges.
* ``STED = sqrt(STED_s^2 + (c * STED_t)^2)`` with ``c = 9.144e-5``.

Both parts are deviations, so a uniform change (every edge scaled alike, every speed scaled
alike) costs nothing: STED of a uniform scaling of a static mesh is 0.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull, QhullError

from stretchskin.metrics import bbox_diagonal, kg_error, max_error, rmse

STED_FRAME_DISTANCE = 0.0003
STED_SPEED_WINDOW = 5
STED_TEMPORAL_WEIGHT = 9.144e-5

__all__ = ["rmse", "max_error", "max_abs", "kg_error", "bbox_diagonal", "largest_distance", "edges_of",
           "sted", "sted_spatial", "sted_temporal", "rate_measures", "error_measures",
           "Check", "RoundTripError", "check_round_trip", "digest"]


# --- geometry helpers -----------------------------------------------------------------------

def edges_of(faces) -> np.ndarray:
    """Unique undirected edges [E, 2] (smaller index first) of triangles [M, 3]."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def largest_distance(frame) -> float:
    """Largest distance between two points of one frame [N, 3] (exact, over the convex hull)."""
    x = np.asarray(frame, dtype=np.float64).reshape(-1, 3)
    if len(x) < 2:
        return 0.0
    try:
        x = x[ConvexHull(x).vertices]
    except (QhullError, ValueError):
        pass  # flat or tiny point set: use every point
    best = 0.0
    for start in range(0, len(x), 512):  # bounded memory for large hulls
        d = np.linalg.norm(x[start:start + 512, None, :] - x[None, :, :], axis=-1)
        best = max(best, float(d.max()))
    return best


def _weighted_local_std(values, weights, groups: sp.csr_matrix) -> np.ndarray:
    """Per-group weighted std. ``values``/``weights`` [F, K]; ``groups`` [G, K] 0/1 incidence.

    Two passes (mean, then squared deviations) so that a large common offset does not cancel
    away the precision of a small spread. Returns [F, G]; groups with zero weight give NaN.
    Sparse-times-dense products only, over chunks of rows, so memory stays bounded.
    """
    groups = sp.csr_matrix(groups)
    coo = groups.tocoo()
    g, k = coo.row, coo.col
    # incidence i -> its group, to sum per-incidence terms by group
    inc = sp.csr_matrix((np.ones(len(g)), (g, np.arange(len(g)))), shape=(groups.shape[0], len(g)))
    out = np.empty((values.shape[0], groups.shape[0]))
    step = max(1, 2_000_000 // max(1, len(g)))
    for lo in range(0, values.shape[0], step):
        v, w = values[lo:lo + step], weights[lo:lo + step]
        wsum = (groups @ w.T)                                  # [G, f]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = (groups @ (w * v).T) / wsum
            dev2 = np.take(w, k, axis=1).T * (np.take(v, k, axis=1).T - np.take(mean, g, axis=0)) ** 2
            out[lo:lo + step] = np.sqrt(np.maximum((inc @ dev2) / wsum, 0.0)).T
    return out


def sted_spatial(a, b, faces) -> float:
    """STED_s: mean over vertices and frames of the length-weighted std of relative edge-length
    differences over each vertex's incident edges (vertices without edges are left out)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    e = edges_of(faces)
    n = a.shape[1]

    def lengths(x):   # np.take: much faster than x[:, idx] for this gather
        d = np.take(x, e[:, 0], axis=1) - np.take(x, e[:, 1], axis=1)
        return np.sqrt(np.einsum("fei,fei->fe", d, d))
    la, lb = lengths(a), lengths(b)                                  # [F, E]
    valid = la > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        ed = np.where(valid, (lb - la) / np.where(valid, la, 1.0), 0.0)
    w = np.where(valid, la, 0.0)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([np.arange(len(e)), np.arange(len(e))])
    star = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, len(e)))
    dev = _weighted_local_std(ed, w, star)
    return float(np.nanmean(dev)) if np.isfinite(dev).any() else 0.0


def sted_temporal(a, b, scale: float, dt: float = STED_FRAME_DISTANCE,
                  window: int = STED_SPEED_WINDOW) -> float:
    """STED_t: mean over vertices and temporal edges of the length-weighted std of relative
    temporal-edge-length differences within a window of ``window`` temporal edges."""
    a = np.asarray(a, dtype=np.float64) / scale
    b = np.asarray(b, dtype=np.float64) / scale
    if a.shape[0] < 2:
        return 0.0
    ta = np.sqrt(dt * dt + np.sum(np.diff(a, axis=0) ** 2, axis=-1))   # [F-1, N]
    tb = np.sqrt(dt * dt + np.sum(np.diff(b, axis=0) ** 2, axis=-1))
    td = (tb - ta) / ta
    t = ta.shape[0]
    half = window // 2
    rows, cols = [], []
    for centre in range(t):   # loop over frames only, vectorised over vertices
        lo, hi = max(0, centre - half), min(t, centre + half + 1)
        rows.extend([centre] * (hi - lo))
        cols.extend(range(lo, hi))
    win = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(t, t))
    # groups are temporal windows: transpose so that "frames" become vertices
    dev = _weighted_local_std(td.T, ta.T, win)            # [N, T]
    return float(np.mean(dev))


def sted(a, b, faces, scale: float | None = None, *, dt: float = STED_FRAME_DISTANCE,
         window: int = STED_SPEED_WINDOW, weight: float = STED_TEMPORAL_WEIGHT) -> dict:
    """STED and its parts: ``{"sted", "sted_s", "sted_t"}``. ``scale`` defaults to L of ``a[0]``."""
    if scale is None:
        scale = largest_distance(a[0])
    s = sted_spatial(a, b, faces)
    t = sted_temporal(a, b, scale, dt, window)
    return {"sted": float(np.hypot(s, weight * t)), "sted_s": s, "sted_t": t}


# --- the per-run measures -------------------------------------------------------------------

def max_abs(a, b) -> float:
    """Largest error of one coordinate, ``max |a - b|`` in float64 (0 for empty arrays)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    return float(np.max(np.abs(a - b), initial=0.0))


def rate_measures(nbytes: int, frames: int, vertices: int) -> dict:
    raw = frames * vertices * 3 * 4
    return {"bytes": int(nbytes), "raw_bytes": raw, "ratio": raw / nbytes if nbytes else float("inf"),
            "bpfv": 8.0 * nbytes / (frames * vertices)}


def error_measures(a, b, faces, diag: float | None = None, scale: float | None = None) -> dict:
    """All distortion measures of decoded ``b`` against original ``a``."""
    if diag is None:
        diag = bbox_diagonal(a[0])
    r, m, c = rmse(a, b), max_error(a, b), max_abs(a, b)
    out = {"diag": diag, "rmse": r, "max_err": m, "rmse_rel": r / diag, "max_rel": m / diag,
           "max_abs": c, "max_abs_rel": c / diag, "kg": kg_error(a, b)}
    out.update(sted(a, b, faces, scale))
    return out


# --- the round-trip check -------------------------------------------------------------------

def digest(frames: np.ndarray) -> str:
    """SHA-256 of frames as contiguous little-endian float32."""
    return hashlib.sha256(np.ascontiguousarray(frames, dtype="<f4").tobytes()).hexdigest()


@dataclass(frozen=True)
class Check:
    """What a method promises about its decode, checked on every run.

    ``kind``: ``"exact"`` (bit-identical float32), ``"max_abs"`` (every coordinate within
    ``tolerance`` of the original), ``"max_dist"`` (every vertex within ``tolerance`` Euclidean
    distance), ``"digest"`` (the decode equals, bit for bit, the reconstruction the encoder
    computed itself, given by its SHA-256 ``expected``) or ``"reference"`` (every coordinate
    within ``frame_tolerance[f]`` of ``reference``, a reconstruction computed independently of
    the method's decoder, e.g. from the archive's decoded rig and motion).
    """

    kind: str
    tolerance: float = 0.0
    expected: str = ""
    reference: np.ndarray | None = field(default=None, repr=False, compare=False)
    frame_tolerance: np.ndarray | None = field(default=None, repr=False, compare=False)

    def describe(self) -> str:
        if self.kind in ("max_abs", "max_dist"):
            return f"{self.kind}<={self.tolerance:.3g}"
        if self.kind == "reference" and self.frame_tolerance is not None:
            return f"reference<={float(np.max(self.frame_tolerance)):.3g}"
        return self.kind


class RoundTripError(AssertionError):
    """A decode did not give back what its method promised."""


def check_round_trip(original: np.ndarray, decoded, check: Check, where: str = "") -> np.ndarray:
    """Raise :class:`RoundTripError` unless ``decoded`` keeps ``check``'s promise; return it."""
    prefix = f"{where}: " if where else ""
    decoded = np.asarray(decoded)
    if decoded.shape != original.shape:
        raise RoundTripError(f"{prefix}decoded shape {decoded.shape}, expected {original.shape}")
    if decoded.dtype != np.float32:
        raise RoundTripError(f"{prefix}decoded dtype {decoded.dtype}, expected float32")
    if not np.isfinite(decoded).all():
        bad = np.argwhere(~np.isfinite(decoded))[0]
        raise RoundTripError(f"{prefix}decoded value not finite at frame {bad[0]}, vertex {bad[1]}")
    if check.kind == "exact":
        if not np.array_equal(decoded.view(np.uint32), np.ascontiguousarray(original, np.float32).view(np.uint32)):
            diff = np.argwhere(decoded != original)
            at = f" first at frame {diff[0][0]}, vertex {diff[0][1]}" if len(diff) else " (bit pattern)"
            raise RoundTripError(f"{prefix}lossless decode differs from the original:{at}")
    elif check.kind in ("max_abs", "max_dist"):
        d = np.abs(decoded.astype(np.float64) - original.astype(np.float64))
        if check.kind == "max_dist":
            d = np.sqrt(np.sum(d * d, axis=-1))
        worst = float(d.max()) if d.size else 0.0
        if worst > check.tolerance:
            at = np.unravel_index(int(np.argmax(d)), d.shape)
            raise RoundTripError(f"{prefix}error {worst:.6g} exceeds the promised bound "
                                 f"{check.tolerance:.6g} at frame {at[0]}, vertex {at[1]}")
    elif check.kind == "digest":
        got = digest(decoded)
        if got != check.expected:
            raise RoundTripError(f"{prefix}decode differs from the encoder's own reconstruction "
                                 f"(sha256 {got[:16]}..., expected {check.expected[:16]}...)")
    elif check.kind == "reference":
        ref = np.asarray(check.reference, dtype=np.float64)
        if ref.shape != original.shape:
            raise RoundTripError(f"{prefix}reference shape {ref.shape}, expected {original.shape}")
        d = np.abs(decoded.astype(np.float64) - ref).reshape(len(ref), -1).max(axis=1)
        tol = np.broadcast_to(np.asarray(check.frame_tolerance, dtype=np.float64), d.shape)
        if np.any(d > tol):
            f = int(np.argmax(d - tol))
            raise RoundTripError(f"{prefix}frame {f} is {d[f]:.6g} from the independent reconstruction, "
                                 f"allowed {tol[f]:.6g}")
    else:
        raise ValueError(f"unknown check kind {check.kind!r}")
    return decoded
