"""Every measure the benchmark reports, and the round-trip check.

Takes the original frames ``a`` and the decoded frames ``b`` (float [F, N, 3]) and the faces;
gives a dict of measures. RMSE, max error, KG error and the bounding-box diagonal are
:mod:`stretchskin.metrics` (one implementation for ``verify``, the tests and the benchmark);
this module adds STED and the rate measures.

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

__all__ = ["rmse", "max_error", "kg_error", "bbox_diagonal", "largest_distance", "edges_of",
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
    """
    gt = groups.T.tocsr()
    wsum = np.asarray(weights @ gt)                      # [F, G]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.asarray((weights * values) @ gt) / wsum
    # mean of each member's group, one column per (group, member) incidence
    coo = groups.tocoo()
    g, k = coo.row, coo.col
    dev2 = weights[:, k] * (values[:, k] - mean[:, g]) ** 2
    inc = sp.csr_matrix((np.ones(len(g)), (np.arange(len(g)), g)), shape=(len(g), groups.shape[0]))
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.asarray(dev2 @ inc) / wsum
    return np.sqrt(np.maximum(var, 0.0))


def sted_spatial(a, b, faces) -> float:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    e = edges_of(faces)
    n = a.shape[1]
    la = np.linalg.norm(a[:, e[:, 0]] - a[:, e[:, 1]], axis=-1)     # [F, E]
    lb = np.linalg.norm(b[:, e[:, 0]] - b[:, e[:, 1]], axis=-1)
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

def rate_measures(nbytes: int, frames: int, vertices: int) -> dict:
    raw = frames * vertices * 3 * 4
    return {"bytes": int(nbytes), "raw_bytes": raw, "ratio": raw / nbytes if nbytes else float("inf"),
            "bpfv": 8.0 * nbytes / (frames * vertices)}


def error_measures(a, b, faces, diag: float | None = None, scale: float | None = None) -> dict:
    """All distortion measures of decoded ``b`` against original ``a``."""
    if diag is None:
        diag = bbox_diagonal(a[0])
    r, m = rmse(a, b), max_error(a, b)
    out = {"diag": diag, "rmse": r, "max_err": m, "rmse_rel": r / diag, "max_rel": m / diag,
           "kg": kg_error(a, b)}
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
