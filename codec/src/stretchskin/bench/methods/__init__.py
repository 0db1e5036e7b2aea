"""The methods under test, one module each, and the sweeps that make each one a curve.

:func:`sweep` gives, for one dataset, the list of :class:`~stretchskin.bench.methods.base.Method`
instances to run (``quick=True``: a few settings each, for CI). Tolerances of the error-bounded
methods are fractions of the first frame's bounding-box diagonal, so every dataset gets the
same relative sweep.

At each of :data:`BOUNDS` four methods promise every coordinate within ``bound x diagonal`` and
run side by side: stretchskin with its residual layer (``stretchskin-bound``), SZ3 (absolute
mode), zfp (fixed accuracy) and quantization with step 2E + delta (``quant-delta-bound``); their
records carry ``bound_rel``, from which :func:`stretchskin.bench.report.bounds_table` is drawn.
"""
from __future__ import annotations

from stretchskin.metrics import bbox_diagonal

from .base import Encoded, Method, MethodUnavailable
from .draco_frames import DracoFrames
from .fpzip_f32 import Fpzip
from .pca import PCA
from .quant_delta import QuantDeltaBound, QuantDeltaZstd
from .raw import RawFloat32
from .stretchskin_codec import StretchSkin, StretchSkinBound
from .sz3 import SZ3
from .zfp import Zfp
from .zstd_f32 import ZstdFloat32

BOUNDS = (1e-2, 3e-3, 1e-3, 1e-4, 1e-5)
"""Per-coordinate bounds, x the first frame's bbox diagonal, at which the bounded methods meet."""
QUICK_BOUNDS = (1e-2, 1e-4)
REL_TOLERANCES = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 1e-5)      # SZ3 and zfp: the bounds and 3e-4
QUICK_REL_TOLERANCES = QUICK_BOUNDS

# stretchskin: each (stretch model, refine_weights) pair is a curve; bone counts and quantization
# (max_error_rel, the encoder's default is 2e-3) move along it. Sized to keep the full run on all
# shared datasets under 20 minutes on a 2-core machine.
SS_BONES = (8, 16, 30, 60)
SS_RUNS = ([(s, False, b, q) for s in ("none", "fitted") for b in SS_BONES for q in (1e-2, 2e-3)]
           + [(s, False, 30, 2e-4) for s in ("none", "fitted")]
           + [("physical", False, b, 2e-3) for b in (16, 30, 60)]
           + [(s, True, b, 2e-3) for s in ("none", "fitted") for b in (16, 30)]
           + [("physical", True, 30, 2e-3)])
QUICK_SS = (("none", False, 30, 2e-3), ("physical", False, 30, 2e-3), ("fitted", False, 30, 2e-3),
            ("fitted", True, 16, 2e-3))


def _rel(x: float) -> str:
    return f"{x:g}*diag"


def sweep(positions, faces, quick: bool = False, only=None) -> list[Method]:
    """The runs for one dataset. ``only``: names or curves to keep (``None``: all)."""
    diag = bbox_diagonal(positions[0])
    frames = positions.shape[0]
    tols = QUICK_REL_TOLERANCES if quick else REL_TOLERANCES
    bounds = QUICK_BOUNDS if quick else BOUNDS
    runs: list[Method] = [RawFloat32(), ZstdFloat32(3), ZstdFloat32(19), Fpzip()]
    runs += [SZ3(diag * r, bound_rel=r) for r in tols]
    runs += [Zfp(diag * r, bound_rel=r) for r in tols]
    runs += [QuantDeltaBound(diag * r, bound_rel=r) for r in bounds]
    runs += [QuantDeltaZstd(b) for b in ((12, 16) if quick else (10, 12, 14, 16))]
    runs += [DracoFrames(b, "perm") for b in ((11, 14) if quick else (8, 11, 14, 16))]
    runs += [DracoFrames(b, "preserve") for b in ((14,) if quick else (10, 14))]
    ks = (2, 8) if quick else (1, 2, 4, 8, 16, 32, 64)
    runs += [PCA(k) for k in sorted({min(k, frames) for k in ks})]
    runs += [StretchSkinBound(diag * r, bound_rel=r) for r in bounds]
    runs += [StretchSkin(s, b, r, q, label=_rel(q)) for s, r, b, q in (QUICK_SS if quick else SS_RUNS)]
    if only:
        keep = set(only)
        runs = [m for m in runs if m.name in keep or m.curve in keep]
    return runs


__all__ = ["Method", "Encoded", "MethodUnavailable", "sweep", "RawFloat32", "ZstdFloat32", "Fpzip",
           "SZ3", "Zfp", "QuantDeltaZstd", "QuantDeltaBound", "DracoFrames", "PCA", "StretchSkin",
           "StretchSkinBound", "BOUNDS", "QUICK_BOUNDS"]
