"""Prediction of quantized integers in time (spec sections 9 and 15) and across vertices (15),
and zigzag coding.

The encoder turns quantized values ``q`` into residuals ``x`` (:func:`residuals`, then for the
residual layer :func:`spatial_residuals`), the decoder turns them back (:func:`unpredict` for
FBLK; :func:`unspatial_frames`, then :func:`unpredict_frames` for RBLK, on the frame-major layout
its decoder adds to the prediction). In the encoder's arrays time is the last axis, vertices the
one before it; all of it is exact integer arithmetic. Adding a predictor means: a value in
:data:`stretchskin.container.layout.PREDICTORS`, a branch in each of these two functions, the
same in ``bindings/ts/src/stream.ts`` and ``bindings/c/src/stream.c``, spec section 9, and a
vector from ``tools/make_vectors.py``.

>>> import numpy as np
>>> q = np.array([[5, 7, 9, 12]])
>>> x = residuals(q, PREDICTOR_LINEAR)
>>> x.tolist()
[[5, 2, 0, 1]]
>>> unpredict(x, PREDICTOR_LINEAR).tolist()
[[5, 7, 9, 12]]
>>> unzigzag(zigzag(np.array([0, -1, 1, -2, 2]))).tolist()
[0, -1, 1, -2, 2]
"""
from __future__ import annotations

import numpy as np

from ..container.layout import (PREDICTOR_LINEAR, PREDICTOR_NONE, PREDICTOR_PREVIOUS, QMAX, RESIDUAL_SUM_MAX,
                                SPATIAL_PREVIOUS)
from ..errors import CorruptError

__all__ = ["PREDICTOR_NONE", "PREDICTOR_PREVIOUS", "PREDICTOR_LINEAR", "residuals", "unpredict",
           "unpredict_frames", "spatial_residuals", "unspatial_frames", "zigzag", "unzigzag"]


def zigzag(x: np.ndarray) -> np.ndarray:
    """Signed int64 to unsigned: 0, -1, 1, -2, 2 -> 0, 1, 2, 3, 4."""
    x = np.asarray(x, dtype=np.int64)
    return ((x << 1) ^ (x >> 63)).astype(np.uint64)


def unzigzag(u: np.ndarray, dtype=np.int64) -> np.ndarray:
    """Spec 9: "x = (u >> 1) XOR -(u AND 1)" (``dtype`` int32 only for values below 2^31)."""
    u = u.astype(dtype)
    return (u >> 1) ^ -(u & 1)


def residuals(q: np.ndarray, predictor: int) -> np.ndarray:
    """Prediction residuals ``x`` of the values ``q`` along the last axis."""
    x = q.copy()
    if predictor >= PREDICTOR_PREVIOUS and q.shape[-1] > 1:
        x[..., 1:] = q[..., 1:] - q[..., :-1]
    if predictor == PREDICTOR_LINEAR and q.shape[-1] > 2:
        x[..., 2:] = q[..., 2:] - 2 * q[..., 1:-1] + q[..., :-2]
    return x


def unpredict(x: np.ndarray, predictor: int, offset: int = 0, first: int = 0, where: str = "FBLK", *,
              plane: int = 0, element: int = 0) -> np.ndarray:
    """Values ``q`` from residuals ``x`` [planes, elements, n], checked: "Every q MUST satisfy
    |q| <= 2^28" (``CORRUPT``, reported at byte ``offset`` of chunk ``where``; ``first`` is the
    block's first frame; an element is a bone of FBLK, a vertex in storage order of RBLK; ``x``
    starts at plane ``plane`` and element ``element`` of the block, for the error's indices)."""
    if predictor == PREDICTOR_NONE:
        q = x
    elif predictor == PREDICTOR_PREVIOUS:
        q = np.cumsum(x, axis=-1)             # |x| < 2^32 and n <= 65536: no overflow
    else:
        # "for Predictor 2, d[f] = q[f] - q[f-1] is a running sum of x[1..f] and |d| <= 2^29
        # holds whenever the constraint holds, so a decoder can check d before summing it"
        q = x.copy()
        if q.shape[-1] > 1:
            d = np.cumsum(x[..., 1:], axis=-1)
            if np.abs(d).max(initial=0) > 2 * QMAX:
                raise CorruptError(f"{where}: a decoded value exceeds 2^28 in magnitude", offset=offset, frame=first)
            q[..., 1:] = x[..., :1] + np.cumsum(d, axis=-1)
    if np.abs(q).max(initial=0) > QMAX:
        c, j, f = np.unravel_index(int(np.argmax(np.abs(q) > QMAX)), q.shape)
        at = {"bone": element + int(j)} if where == "FBLK" else {"vertex": element + int(j)}
        raise CorruptError(f"{where}: plane {plane + c} value {int(q[c, j, f])} exceeds 2^28 in magnitude",
                           offset=offset, frame=first + int(f), **at)
    return q


def spatial_residuals(t: np.ndarray, spatial: int) -> np.ndarray:
    """Across vertices (axis -2, storage order): with Spatial 1 each vertex minus the previous.

    >>> spatial_residuals(np.array([[3], [5], [4]]), SPATIAL_PREVIOUS).ravel().tolist()
    [3, 2, -1]
    """
    if spatial != SPATIAL_PREVIOUS or t.shape[-2] < 2:
        return t
    y = t.copy()
    y[..., 1:, :] -= t[..., :-1, :]
    return y


# -- the residual layer's decoder, frame-major: y [n, 3, N] (frame, plane, vertex in storage order) --
#
# The inverse of :func:`spatial_residuals` and the rules of :func:`unpredict`, on the layout the
# decoder adds to its prediction. Running sums over frames are a loop of whole-frame vector additions (frames
# are the outer axis), over vertices one ``cumsum`` along the contiguous axis. With int32 values
# a sum may wrap past 2^31 only after it has left the checked range by less than 2^31, and the
# check looks at every value, so the wrapped ones never hide an error (spec 15.2 lets a decoder
# stop at the first sum beyond the bound).

def _first_beyond(y: np.ndarray, bound: int) -> tuple[int, ...]:
    return tuple(int(i) for i in np.unravel_index(int(np.argmax((y > bound) | (y < -bound))), y.shape))


def unspatial_frames(y: np.ndarray, spatial: int, offset: int = 0, first: int = 0, predictor: int = -1) -> np.ndarray:
    """Spec 15.2 step 2 in place on ``y`` [n, 3, N] (CORRUPT beyond 2^30). With ``predictor``
    0 the values are the final ``q``, whose own check (2^28) covers this one."""
    if spatial == SPATIAL_PREVIOUS:
        np.cumsum(y, axis=-1, dtype=y.dtype, out=y)
    if predictor != PREDICTOR_NONE and y.size and (y.max() > RESIDUAL_SUM_MAX or y.min() < -RESIDUAL_SUM_MAX):
        f, c, e = _first_beyond(y, RESIDUAL_SUM_MAX)
        raise CorruptError(f"RBLK: plane {c}: a running sum over the vertices reaches {int(y[f, c, e])}, beyond 2^30",
                           offset=offset, frame=first + f)
    return y


def _running_sum_frames(x: np.ndarray, start: int) -> None:
    for f in range(start + 1, x.shape[0]):
        x[f] += x[f - 1]


def unpredict_frames(x: np.ndarray, predictor: int, offset: int = 0, first: int = 0) -> np.ndarray:
    """Spec 15.2 step 3 in place on ``x`` [n, 3, N] (the rules of :func:`unpredict`; CORRUPT
    where a value exceeds 2^28, or for Predictor 2 a difference exceeds 2^29)."""
    if predictor == PREDICTOR_PREVIOUS:
        _running_sum_frames(x, 0)
    elif predictor == PREDICTOR_LINEAR and x.shape[0] > 1:
        _running_sum_frames(x, 1)             # x[1:] now holds d[f] = q[f] - q[f-1]
        d = x[1:]
        if d.max() > 2 * QMAX or d.min() < -2 * QMAX:
            raise CorruptError("RBLK: a decoded value exceeds 2^28 in magnitude", offset=offset, frame=first)
        _running_sum_frames(x, 0)
    if x.size and (x.max() > QMAX or x.min() < -QMAX):
        f, c, e = _first_beyond(x, QMAX)
        raise CorruptError(f"RBLK: plane {c} value {int(x[f, c, e])} exceeds 2^28 in magnitude",
                           offset=offset, frame=first + f, vertex=e)
    return x
