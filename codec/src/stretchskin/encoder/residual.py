"""The residual layer's encoder (spec sections 11 and 15): positions minus the skinned prediction,
quantized closed loop on a uniform grid, predicted in time and across vertices, zstd-coded.

Takes the input positions of one block and the float64 prediction that a decoder computes for
it; gives the RBLK payload, the decoded positions (exactly the reference decoder's) and what the
block's integers cost. The grid step comes from the bound with the margins of spec section 11,
so the bound holds for every conforming decoder, not only for this one.
"""
from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..common.packing import byte_planes, pack_fields
from ..common.predict import residuals, spatial_residuals, zigzag
from ..container import layout
from ..container.chunks import zstd_compressor
from ..decode.skinning import ResidualPrediction
from ..errors import InputError
from .payloads import plane_width

#: zstd level used to compare the predictor combinations (the chosen one is coded at the writer's level)
TRIAL_LEVEL = 3
#: blocks larger than this many values are tried on TRIAL_SLABS runs of vertices, a quarter of them
TRIAL_FULL_VALUES = 1 << 18
TRIAL_SLABS = 8
#: blocks whose compression may wait in the background thread
IN_FLIGHT = 2
#: The combinations the encoder tries per block: (Predictor, Spatial).
MODES = tuple((p, s) for p in layout.PREDICTORS for s in layout.SPATIALS)


def step_for(max_error: float, rest_magnitude: float, positions_magnitude: float, translation_magnitude: float) -> float:
    """``Step = 2 (E - 2^-39 (V + X_b + T_b) - 2^-23 (X + E))`` (spec section 11): the largest
    step whose half, plus every conforming decoder's tolerance and its rounding to float32,
    stays within ``E``."""
    margin = 2.0 ** -39 * (rest_magnitude + positions_magnitude + translation_magnitude) \
        + 2.0 ** -23 * (positions_magnitude + max_error)
    step = 2.0 * (max_error - margin)
    if not step > 0.25 * max_error:
        raise InputError(f"max_error {max_error:g} is too small for coordinates of magnitude {positions_magnitude:g}: "
                         f"float32 output resolves only about {2.0 ** -23 * positions_magnitude:g} there")
    return step


def plane_bytes(plane: np.ndarray, bits: int) -> tuple[int, int, bytes, bytes]:
    """(Width, escapes, main part, escape list) of one plane of zigzagged values under Packing
    ``bits`` (spec 15.2)."""
    values = plane.reshape(-1)
    if not bits:
        w = plane_width(int(values.max(initial=0)))
        return w, 0, byte_planes(values, w), b""
    cap = (1 << bits) - 1
    esc = values >= cap
    x = values[esc] - cap
    w = plane_width(int(x.max(initial=0)))
    return w, int(np.count_nonzero(esc)), pack_fields(np.minimum(values, cap), bits), byte_planes(x, w)


def zigzagged(q3: np.ndarray, predictor: int, spatial: int) -> np.ndarray:
    """The unsigned values u [3, N, n] of the integers under one mode (spec 15.2 steps 1-3, inverted)."""
    return zigzag(spatial_residuals(residuals(q3, predictor), spatial))


def planes_data(planes) -> tuple[list[int], list[int], bytes]:
    """Widths, escape counts and Data (the main parts, then the escape lists: spec 15.2) of the
    :func:`plane_bytes` of each plane."""
    return [p[0] for p in planes], [p[1] for p in planes], b"".join(p[2] for p in planes) + b"".join(p[3] for p in planes)


def _planes(q3: np.ndarray, predictor: int, spatial: int, packing=(0, 0, 0)) -> tuple[list[int], list[int], bytes]:
    """Widths, escape counts and Data of the integers [3, N, n] under one mode and ``packing``
    (spec 15.2; measured in tools/measure_residual.py)."""
    return planes_data([plane_bytes(plane, bits) for plane, bits in zip(zigzagged(q3, predictor, spatial), packing)])


@dataclass
class ResidualStats:
    """What the residual layer carried, over the blocks coded so far."""

    max_abs_residual: float = 0.0          # the largest |x - P| (the skin's error, per coordinate)
    bytes: int = 0
    modes: dict = field(default_factory=dict)
    packings: dict = field(default_factory=dict)     # Packing -> planes coded with it

    def merge(self, other: "ResidualStats") -> None:
        """Add the statistics of other blocks of the same archive."""
        self.bytes += other.bytes
        self.max_abs_residual = max(self.max_abs_residual, other.max_abs_residual)
        for p, n in other.packings.items():
            self.packings[p] = self.packings.get(p, 0) + n
        for mode, n in other.modes.items():
            self.modes[mode] = self.modes.get(mode, 0) + n


class ResidualCoder:
    """Codes blocks for one archive: ``block(x, p, first)`` with the input ``x`` [n, N, 3] (input
    vertex order) and the prediction ``p`` of ``prediction`` (float64 [n, 3, N], storage order:
    :class:`stretchskin.decode.skinning.ResidualPrediction`, the reference decoder's own)."""

    def __init__(self, max_error: float, prediction: ResidualPrediction, rest_magnitude: float, *,
                 prefix: bytes = b""):
        if not (math.isfinite(max_error) and 0 < max_error <= layout.MAX_MAGNITUDE):
            raise InputError(f"max_error must be a finite number > 0 and at most 2^48, got {max_error!r}")
        self.max_error = float(max_error)
        self.prediction = prediction
        self.sigma = prediction.storage_order
        self.rest_magnitude = float(rest_magnitude)
        self.prefix = prefix               # bytes before the RBLK layout (a PBLK's Group, spec 16.2)
        self.stats = ResidualStats()
        self.measure = None                # a metrics.ErrorAccumulator, to measure what decodes
        self._pool = None
        self._in_flight: list[Future] = []

    def block(self, x: np.ndarray, p: np.ndarray, first: int, translation_magnitude: float):
        """(RBLK payload, decoded float32 [n, N, 3]) for frames ``first ..`` of ``x``; the payload is
        a Future while it is compressed (:meth:`settle` gives the bytes)."""
        x_in = np.asarray(x, dtype=np.float64)
        x64 = x_in[:, self.sigma, :].transpose(0, 2, 1)                       # n, 3, N like p
        e = self.max_error
        step = step_for(e, self.rest_magnitude, float(max(np.abs(x64).max(), np.abs(p).max())), translation_magnitude)
        r = x64 - p
        q = np.rint(r / step)
        if np.abs(q).max(initial=0) > layout.QMAX:
            f, c, k = np.unravel_index(int(np.argmax(np.abs(q))), q.shape)
            raise InputError(f"a particle is {abs(r[f, c, k]):g} from the skin's prediction, more than 2^28 steps of "
                             f"{step:g}: loosen max_error", frame=first + int(f), vertex=int(self.sigma[k]))
        q = q.astype(np.int64)
        decoded = self.prediction.output(p + step * q)                       # what the decoder computes
        bad = np.abs(decoded.astype(np.float64) - x_in) > e
        if bad.any():                          # cannot happen with the margins of step_for; never ship it
            f, i, c = np.argwhere(bad)[0]
            raise AssertionError(f"residual layer: frame {first + f} vertex {i} decodes {abs(decoded[f, i, c] - x_in[f, i, c])!r} "
                                 f"from the input, beyond {e!r}")
        q3 = np.ascontiguousarray(q.transpose(1, 2, 0))                      # 3, N (storage order), n
        predictor, spatial, packing = self._choose(q3)
        widths, escapes, data = _planes(q3, predictor, spatial, packing)
        n = x.shape[0]
        head = self.prefix + layout.RBLK_HEAD.pack(first, n, step, predictor, spatial, bytes(widths), bytes(packing))
        if any(packing):
            head += layout.RBLK_ESCAPES.pack(*escapes)
        st = self.stats
        st.max_abs_residual = max(st.max_abs_residual, float(np.abs(r).max(initial=0)))
        if self.measure is not None:
            self.measure.add(x_in, decoded)
        st.modes[(predictor, spatial)] = st.modes.get((predictor, spatial), 0) + 1
        for bits in packing:
            st.packings[bits] = st.packings.get(bits, 0) + 1
        return self._compress(head, data), decoded

    def _compress(self, head: bytes, data: bytes) -> Future:
        """The payload, compressed in a background thread while the encoder goes on to the next
        block (zstd releases the GIL; the bytes are the same as in line). At most
        :data:`IN_FLIGHT` blocks wait, so memory stays bounded."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stretchskin-rblk")
        while len(self._in_flight) >= IN_FLIGHT:
            self._in_flight.pop(0).result()
        job = self._pool.submit(lambda: head + zstd_compressor().compress(data))
        self._in_flight.append(job)
        return job

    def settle(self, payloads: list) -> list[bytes]:
        """``payloads`` with every pending compression waited for (counted in ``stats.bytes``)."""
        out = []
        for p in payloads:
            if isinstance(p, Future):
                p = p.result()
                self.stats.bytes += len(p)
            out.append(p)
        self._in_flight = [j for j in self._in_flight if not j.done()]
        return out

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    @staticmethod
    def _choose(q3: np.ndarray) -> tuple[int, int, tuple[int, int, int]]:
        """(Predictor, Spatial, Packing per plane): for each of the six modes, each plane's
        Packing that compresses it smallest at :data:`TRIAL_LEVEL`; then the mode whose planes
        sum smallest. Tried on :data:`TRIAL_SLABS` runs of consecutive vertices (storage order)
        when the block is large: a quarter of the work for the same choice (measured in
        tools/measure_residual.py)."""
        import zstandard
        if not q3.any():
            return layout.PREDICTOR_NONE, layout.SPATIAL_NONE, (0, 0, 0)
        n_vertices = q3.shape[1]
        if q3.size > TRIAL_FULL_VALUES and n_vertices >= 4 * TRIAL_SLABS:
            width = n_vertices // (4 * TRIAL_SLABS)
            starts = np.linspace(0, n_vertices - width, TRIAL_SLABS).astype(int)
            q3 = np.concatenate([q3[:, a:a + width] for a in starts], axis=1)
        trial = zstandard.ZstdCompressor(level=TRIAL_LEVEL)
        best = None
        for mode in MODES:
            size, packing = 0, []
            for plane in zigzagged(q3, *mode):
                cost = {bits: len(trial.compress(b"".join(plane_bytes(plane, bits)[2:]))) for bits in layout.PACKINGS}
                bits = min(layout.PACKINGS, key=lambda b: (cost[b], b))
                size += cost[bits]
                packing.append(bits)
            if best is None or size < best[0]:
                best = (size, mode, tuple(packing))
        _, mode, packing = best
        return mode[0], mode[1], packing
