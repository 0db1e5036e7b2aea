"""The method interface: ``encode(positions, faces) -> Encoded`` and ``decode(bytes) -> frames``.

Every method stores what it needs to decode the positions without the original in hand
(frame and vertex counts included), so ``len(Encoded.data)`` is the all-inclusive size. The
faces are known to the decoder of every baseline (they are fixed and not part of the positions
stream) except where the method stores them itself (Draco per frame, stretchskin's archive).
"""
from __future__ import annotations

import importlib
import struct
from dataclasses import dataclass, field

import numpy as np

from .. import BENCH_EXTRA
from ..measures import Check

_HEADER = struct.Struct("<4sII")   # tag, frame_count, vertex_count


@dataclass(frozen=True)
class Encoded:
    data: bytes
    check: Check
    info: dict = field(default_factory=dict)   # method-specific facts for the record (e.g. k)


class Method:
    """One method at one setting. Subclasses set ``name`` and implement the two calls.

    ``requires``: the modules of the ``bench`` extra the method imports; a method without any
    runs with the plain install (numpy, zstandard, DracoPy, scipy and stretchskin itself).
    ``bound_rel``: for a run that promises every coordinate within a bound set as a fraction of
    the first frame's bbox diagonal, that fraction (the record keeps it, and the bounds table
    puts the runs of one fraction side by side); None otherwise.
    """

    name = "method"
    lossless = False
    requires: tuple[str, ...] = ()
    bound_rel: float | None = None

    def __init__(self, **params):
        self.params = params

    @property
    def curve(self) -> str:
        """The curve this run belongs to: plots draw one curve per value."""
        return self.name

    @property
    def setting(self) -> str:
        return ",".join(f"{k}={v}" for k, v in self.params.items()) or "-"

    def encode(self, positions: np.ndarray, faces: np.ndarray, **hints) -> Encoded:  # pragma: no cover
        """``hints``: what the dataset knows besides positions (``times``, ``metadata``); only
        methods that can store it use it."""
        raise NotImplementedError

    def decode(self, data: bytes) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{self.name}({self.setting})"


class BoundedMethod(Method):
    """A method that promises every coordinate within ``tolerance`` (scene units); ``bound_rel``
    is that bound as a fraction of the first frame's bbox diagonal, when it was set so. The
    setting is named ``param`` (``tol`` or ``bound``)."""

    param = "tol"

    def __init__(self, tolerance: float, label: str | None = None, bound_rel: float | None = None):
        if label is None:
            label = f"{bound_rel:g}*diag" if bound_rel is not None else f"{tolerance:.3g}"
        super().__init__(**{self.param: label})
        if not (np.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be a number > 0, got {tolerance!r}")
        self.tolerance, self.bound_rel = float(tolerance), bound_rel


class MethodUnavailable(RuntimeError):
    """The library a method needs is not installed; the runner skips it and says so."""


def needs_extra(module: str) -> str:
    """The reason a method is skipped when ``module`` cannot be imported."""
    return f"needs `{BENCH_EXTRA}` ({module})"


_IMPORTABLE: dict[str, bool] = {}


def missing_requirement(method: Method) -> str | None:
    """The reason ``method`` cannot run here (the first of its ``requires`` that does not
    import), or None; each module is tried once per process."""
    for module in method.requires:
        if module not in _IMPORTABLE:
            try:
                importlib.import_module(module)
                _IMPORTABLE[module] = True
            except ImportError:
                _IMPORTABLE[module] = False
        if not _IMPORTABLE[module]:
            return needs_extra(module)
    return None


def optional_import(module: str):
    """Import a benchmark extra's library, or raise :class:`MethodUnavailable` saying how to get it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MethodUnavailable(needs_extra(module)) from exc


def pack_header(tag: bytes, shape) -> bytes:
    return _HEADER.pack(tag, int(shape[0]), int(shape[1]))


def unpack_header(tag: bytes, data: bytes) -> tuple[int, int, memoryview]:
    if len(data) < _HEADER.size:
        raise ValueError(f"stream of {len(data)} bytes is shorter than its {_HEADER.size}-byte header")
    got, frames, vertices = _HEADER.unpack_from(data)
    if got != tag:
        raise ValueError(f"stream tag {got!r}, expected {tag!r}")
    return frames, vertices, memoryview(data)[_HEADER.size:]
