"""Ingest: read particle frames from files into a :class:`Source` (the encoder's first stage).

Takes a path (an ``.npz``, a Sibernetic output folder, an OBJ/PLY sequence as a folder or a
glob) or in-memory arrays; gives a :class:`Source`: faces, vertex and frame counts, frame
times, metadata for the archive, and frames read in chunks (:meth:`Source.chunks`), so that
memory does not grow with the length of the input.

Validation (every failure is an :class:`~stretchskin.errors.InputError` naming the file and,
where it applies, the frame and vertex): frames with differing vertex counts, NaN or infinite
coordinates, coordinates beyond 2^48 in magnitude (the bound of spec section 10), faces out of
range, fewer than 2 frames, and a rest pose (frame 0) that is no mesh the bind-pose encoding
(spec section 5) can hold: zero extent (every vertex at one point), an extent below 2^-40, or
below 2^-16 of its largest coordinate (float32 then keeps fewer than 128 steps across it), or
no triangle of non-zero area. Frame values are checked as they are read, so a bad frame late in
a long file is reported when the encoder reaches it.

:func:`with_conventions` settles what a file may leave out, for the command line: the up
direction (the input's, else +Y, the OBJ and glTF convention) and the frame rate (the input's
times, else 30 frames a second).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ..errors import InputError

MIN_FRAMES = 2
MAX_COORDINATE = 2.0 ** 48          # spec section 10: rest positions and bone matrices
MIN_EXTENT = 2.0 ** -40             # smallest bounding-box diagonal of the rest pose, scene units
MIN_RELATIVE_EXTENT = 2.0 ** -16    # ... and relative to its largest coordinate
DEFAULT_UP = (0.0, 1.0, 0.0)        # +Y: the OBJ and glTF convention, for inputs that say nothing
DEFAULT_FPS = 30.0                  # frame rate of inputs without frame times
UP_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


GROUP_KINDS = ("interior", "carried", "static")     # the kinds a source's particle groups may have


@dataclass(frozen=True)
class GroupSource:
    """A particle group of an input besides the surface (spec section 16): ``count`` particles
    with their ``ids`` in the producer's numbering (Sibernetic particle indices), an optional
    per-particle ``attribute`` (Sibernetic's type code) and frames read on demand: ``reader(a, b)``
    gives float32 [b - a, count, 3]; a ``static`` group is read only at frame 0 (Sibernetic logs
    its boundary once). ``kind``: interior (the body's own particles inside the surface),
    carried (particles the body carries along, e.g. liquid) or static."""

    name: str
    kind: str
    ids: np.ndarray = field(repr=False)
    reader: Callable[[int, int], np.ndarray] = field(repr=False)
    attribute: np.ndarray | None = field(default=None, repr=False)

    @property
    def count(self) -> int:
        return len(self.ids)

    def frames(self, start: int, stop: int) -> np.ndarray:
        block = np.asarray(self.reader(start, stop), dtype=np.float32)
        if block.shape != (stop - start, self.count, 3):
            raise InputError(f"group {self.name!r}: expected frames [{stop - start}, {self.count}, 3], found "
                             f"{list(block.shape)}", frame=start)
        bad = ~np.isfinite(block) | (np.abs(block) > MAX_COORDINATE)
        if bad.any():
            f, i, _ = np.argwhere(bad)[0]
            raise InputError(f"group {self.name!r}: particle {int(self.ids[i])} has a coordinate that is not finite "
                             f"or beyond 2^48", frame=start + int(f))
        return block


def check_group(group: GroupSource, name: str) -> GroupSource:
    """A group's own fields checked (kind, name, ids, attribute)."""
    if group.kind not in GROUP_KINDS:
        raise InputError(f"{name}: group {group.name!r} has kind {group.kind!r}; expected one of {', '.join(GROUP_KINDS)}")
    raw = group.name.encode("utf-8")
    if not 1 <= len(raw) <= 64 or min(raw) < 0x20:
        raise InputError(f"{name}: group name {group.name!r}: expected 1..64 bytes of UTF-8 without control characters")
    ids = np.asarray(group.ids).reshape(-1)
    if not len(ids) or ids.min() < 0 or ids.max() >= 1 << 32:
        raise InputError(f"{name}: group {group.name!r}: expected at least one particle id, each in 0..2^32-1")
    if group.attribute is not None and (np.shape(group.attribute) != (len(ids),)
                                        or not np.isfinite(group.attribute).all()):
        raise InputError(f"{name}: group {group.name!r}: expected {len(ids)} finite attribute values")
    return replace(group, ids=ids.astype(np.uint32),
                   attribute=None if group.attribute is None else np.asarray(group.attribute, dtype=np.float32))


@dataclass(frozen=True)
class Source:
    """Frames of one input, read on demand.

    Attributes
    ----------
    name : str
        The file (or ``"<array>"``) named in error messages.
    faces : int32 [M, 3]
        Triangles, 0-based, validated against ``vertex_count``.
    vertex_count, frame_count : int
    times : float64 [F] or None
        Frame times in seconds, strictly increasing, when the input has them.
    metadata : dict
        Archive metadata the input provides ("unit", "unit_m", "dt", "gravity", "up", ...).
    source_ids : int [N] or None
        Index of each vertex in the producer's own numbering (Sibernetic particle indices).
    attribute : float32 [N] or None
        A per-vertex value the producer gives (Sibernetic's particle type code).
    groups : tuple of :class:`GroupSource`
        The input's other particles (interior, liquid, boundary), each kept as a particle group.
    surface_name : str
        The surface group's name.
    """

    name: str
    faces: np.ndarray
    vertex_count: int
    frame_count: int
    reader: Callable[[int, int], np.ndarray] = field(repr=False)
    times: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    source_ids: np.ndarray | None = None
    iterator: Callable[[int, int, int], Iterator[tuple[int, np.ndarray]]] | None = field(default=None, repr=False)
    attribute: np.ndarray | None = None
    groups: tuple = ()
    surface_name: str = "surface"

    def frames(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Frames ``start:stop`` as float32 [n, N, 3], validated."""
        stop = self.frame_count if stop is None else min(stop, self.frame_count)
        if not 0 <= start < stop:
            raise InputError(f"{self.name}: frame range {start}:{stop} is empty or outside 0:{self.frame_count}")
        block = check_frames(np.asarray(self.reader(start, stop)), self.name, start, self.vertex_count)
        if start == 0:
            check_rest_pose(block[0], self.faces, self.name)
        return block

    def frame(self, i: int) -> np.ndarray:
        return self.frames(i, i + 1)[0]

    def chunks(self, size: int = 64, start: int = 0, stop: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(first_frame, float32 [n, N, 3])`` chunks of at most ``size`` frames, in order."""
        stop = self.frame_count if stop is None else min(stop, self.frame_count)
        size = max(1, int(size))
        if self.iterator is not None:
            for s, block in self.iterator(start, stop, size):
                block = check_frames(np.asarray(block), self.name, s, self.vertex_count)
                if s == 0:
                    check_rest_pose(block[0], self.faces, self.name)
                yield s, block
            return
        for s in range(start, stop, size):
            yield s, self.frames(s, min(s + size, stop))

    def sample(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """``count`` frames spread evenly over the input (always including the first and last):
        returns (frame indices, float32 [count, N, 3])."""
        count = max(1, min(int(count), self.frame_count))
        idx = np.unique(np.round(np.linspace(0, self.frame_count - 1, count)).astype(np.int64))
        if len(idx) == self.frame_count:
            return idx, self.frames(0, self.frame_count)
        out = np.empty((len(idx), self.vertex_count, 3), np.float32)
        want = {int(f): k for k, f in enumerate(idx)}
        if self.iterator is not None:            # sequential readers: one pass
            for s, block in self.chunks(64):
                for f in range(s, s + len(block)):
                    if f in want:
                        out[want[f]] = block[f - s]
        else:
            for k, f in enumerate(idx):
                out[k] = self.frame(int(f))
        return idx, out


def check_faces(faces, vertex_count: int, name: str) -> np.ndarray:
    """Validate faces [M, 3] against ``vertex_count``; return them as int32."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"{name}: expected faces as a non-empty integer array [M, 3], found shape {list(f.shape)}")
    if f.dtype.kind not in "iu":
        if f.dtype.kind == "f" and np.all(np.isfinite(f)) and np.all(f == np.round(f)):
            f = f.astype(np.int64)
        else:
            raise InputError(f"{name}: expected integer face indices, found dtype {f.dtype}")
    bad = (f < 0).any(1) | (f >= vertex_count).any(1)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{name}: face {i} is {f[i].tolist()}: expected indices in [0, {vertex_count}) "
                         f"({int(bad.sum())} faces out of range)")
    return np.ascontiguousarray(f, dtype=np.int32)


def check_frames(block: np.ndarray, name: str, first: int, vertex_count: int) -> np.ndarray:
    """Validate a chunk of frames [n, N, 3] (finite, right vertex count); return float32."""
    if block.ndim != 3 or block.shape[2] != 3:
        raise InputError(f"{name}: expected frames of shape [n, {vertex_count}, 3] from frame {first}, "
                         f"found {list(block.shape)}")
    if block.shape[1] != vertex_count:
        raise InputError(f"{name}: frame {first} has {block.shape[1]} vertices; expected {vertex_count} "
                         "(the vertex count of frame 0)", frame=first)
    block = np.asarray(block, dtype=np.float32)
    finite = np.isfinite(block).all(axis=(1, 2))
    if not finite.all():
        k = int(np.argmin(finite))
        v = int(np.argmax(~np.isfinite(block[k]).all(1)))
        raise InputError(f"{name}: frame {first + k}, vertex {v} is {block[k, v].tolist()}: "
                         "expected finite coordinates", frame=first + k)
    big = np.abs(block).max(axis=(1, 2), initial=0) > MAX_COORDINATE
    if big.any():
        k = int(np.argmax(big))
        v = int(np.argmax(np.abs(block[k]).max(1)))
        raise InputError(f"{name}: frame {first + k}, vertex {v} is {block[k, v].tolist()}: expected coordinates "
                         f"of magnitude at most 2^48 ({MAX_COORDINATE:.4g}); scale the input down "
                         "(--scene-unit records the metres per scene unit)", frame=first + k)
    return block


def check_rest_pose(frame, faces, name: str) -> None:
    """Frame 0, the rest pose, must be a mesh with an extent: not every vertex at one point, a
    bounding-box diagonal of at least 2^-40 and of 2^-16 of its largest coordinate, and at least
    one triangle of non-zero area."""
    x = np.asarray(frame, dtype=np.float64)
    lo, hi = x.min(0), x.max(0)
    diag = float(np.linalg.norm(hi - lo))
    if diag == 0.0:
        raise InputError(f"{name}: frame 0 has zero extent: all {len(x)} vertices are at {lo.tolist()}; "
                         "expected a mesh with a non-zero bounding box (frame 0 is the rest pose)", frame=0)
    if diag < MIN_EXTENT:
        raise InputError(f"{name}: frame 0 spans a bounding-box diagonal of {diag:.4g} scene units; expected at "
                         f"least 2^-40 ({MIN_EXTENT:.4g}); scale the input up (--scene-unit records the "
                         "metres per scene unit)", frame=0)
    mag = float(np.abs(x).max())
    if diag < MIN_RELATIVE_EXTENT * mag:
        raise InputError(f"{name}: frame 0 spans a bounding-box diagonal of {diag:.4g} at coordinates up to "
                         f"{mag:.4g}: float32 keeps fewer than 128 steps across the mesh; expected a diagonal of "
                         "at least 2^-16 of the largest coordinate (move the mesh near the origin, e.g. subtract "
                         "its centre)", frame=0)
    f = np.asarray(faces)
    for s in range(0, len(f), 1 << 16):        # usually the first triangles settle it
        g = f[s:s + (1 << 16)]
        if np.any(np.cross(x[g[:, 1]] - x[g[:, 0]], x[g[:, 2]] - x[g[:, 0]]) != 0):
            return
    raise InputError(f"{name}: every one of the {len(f)} triangles of frame 0 has zero area (the vertices "
                     "are collinear or the faces repeat vertices); expected a surface mesh", frame=0)


def check_times(times, frame_count: int, name: str) -> np.ndarray | None:
    if times is None:
        return None
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if len(t) != frame_count:
        raise InputError(f"{name}: expected {frame_count} frame times, found {len(t)}")
    if not np.isfinite(t).all():
        raise InputError(f"{name}: frame time {int(np.argmin(np.isfinite(t)))} is not finite")
    d = np.diff(t)
    if np.any(d <= 0):
        f = int(np.argmax(d <= 0)) + 1
        raise InputError(f"{name}: frame {f} has time {t[f]} after {t[f - 1]}: expected strictly increasing times",
                         frame=f)
    return t


def check_frame_count(frame_count: int, name: str) -> None:
    if frame_count < MIN_FRAMES:
        raise InputError(f"{name}: expected at least {MIN_FRAMES} frames, found {frame_count}")


def groups_from_arrays(groups, frame_count: int, first_id: int, name: str) -> tuple:
    """:class:`GroupSource` objects from dicts ``{"name", "kind", "positions", "ids", "attribute"}``
    (``positions`` [F, G, 3], or [G, 3] for a static group; ``ids`` by default the next ``G``
    integers from ``first_id``, group after group)."""
    out = []
    for spec in groups or ():
        if isinstance(spec, GroupSource):
            out.append(check_group(spec, name))
            continue
        if not isinstance(spec, dict) or not {"name", "kind", "positions"} <= set(spec):
            raise InputError(f"{name}: a group is a GroupSource or a dict with name, kind and positions "
                             "(and optionally ids, attribute)")
        pos = np.asarray(spec["positions"])
        static = spec["kind"] == "static"
        if static and pos.ndim == 2:
            pos = pos[None]
        want = "[G, 3]" if static else f"[{frame_count}, G, 3]"
        if pos.ndim != 3 or pos.shape[2] != 3 or (not static and pos.shape[0] != frame_count) or not pos.shape[1]:
            raise InputError(f"{name}: group {spec['name']!r}: expected positions {want}, found {list(pos.shape)}")
        count = pos.shape[1]
        ids = spec.get("ids")
        ids = np.arange(first_id, first_id + count) if ids is None else np.asarray(ids).reshape(-1)
        if len(ids) != count:
            raise InputError(f"{name}: group {spec['name']!r}: expected {count} ids, found {len(ids)}")
        first_id = max(first_id, int(ids.max()) + 1)
        reader = (lambda a, b, p=pos: np.repeat(p[:1], b - a, axis=0)) if static else (lambda a, b, p=pos: p[a:b])
        out.append(check_group(GroupSource(str(spec["name"]), str(spec["kind"]), ids, reader, spec.get("attribute")),
                               name))
    return tuple(out)


def from_arrays(positions, faces, *, times=None, metadata=None, source_ids=None, name: str = "<array>",
                groups=None, attribute=None, surface_name: str = "surface") -> Source:
    """A :class:`Source` over in-memory (or memory-mapped) positions [F, N, 3] and faces [M, 3];
    ``groups`` the other particles (:func:`groups_from_arrays`), ``attribute`` [N] a per-vertex
    value of the surface (e.g. a type code)."""
    pos = np.asarray(positions)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise InputError(f"{name}: expected positions of shape [F, N, 3], found {list(pos.shape)}")
    if pos.dtype.kind not in "fiu":
        raise InputError(f"{name}: expected numeric positions, found dtype {pos.dtype}")
    frame_count, n = int(pos.shape[0]), int(pos.shape[1])
    check_frame_count(frame_count, name)
    if n < 1:
        raise InputError(f"{name}: expected at least 1 vertex per frame, found 0")
    f = check_faces(faces, n, name)
    t = check_times(times, frame_count, name)
    ids = None if source_ids is None else np.asarray(source_ids).reshape(-1)
    if ids is not None and len(ids) != n:
        raise InputError(f"{name}: expected {n} source ids, found {len(ids)}")
    if attribute is not None and (np.shape(attribute) != (n,) or not np.isfinite(attribute).all()):
        raise InputError(f"{name}: expected {n} finite attribute values for the surface")
    first_id = n if ids is None else int(np.max(ids)) + 1
    return Source(name=name, faces=f, vertex_count=n, frame_count=frame_count,
                  reader=lambda a, b: pos[a:b], times=t, metadata=dict(metadata or {}), source_ids=ids,
                  groups=groups_from_arrays(groups, frame_count, first_id, name),
                  attribute=None if attribute is None else np.asarray(attribute, dtype=np.float32),
                  surface_name=surface_name)


def open_input(path, **options) -> Source:
    """Open ``path`` as a :class:`Source`, choosing the reader from what it is.

    * ``*.npz``: :func:`stretchskin.ingest.npz.open_npz`;
    * a folder holding ``position_buffer.txt`` (or that file itself): Sibernetic output,
      :func:`stretchskin.ingest.sibernetic.open_sibernetic`;
    * a folder of ``*.obj``/``*.ply`` files, or a glob pattern: :func:`stretchskin.ingest.meshseq.open_meshseq`.
    """
    p = Path(os.fspath(path))
    text = str(p)
    if any(c in text for c in "*?[") and not p.exists():
        from .meshseq import open_meshseq
        return open_meshseq(text, **options)
    if not p.exists():
        raise InputError(f"{text}: no such file or folder")
    if p.is_dir():
        if (p / "position_buffer.txt").exists():
            from .sibernetic import open_sibernetic
            return open_sibernetic(p, **options)
        from .meshseq import open_meshseq
        return open_meshseq(p, **options)
    if p.name == "position_buffer.txt":
        from .sibernetic import open_sibernetic
        return open_sibernetic(p.parent, **options)
    if p.suffix.lower() == ".npz":
        from .npz import open_npz
        return open_npz(p, **options)
    raise InputError(f"{text}: unknown input kind; expected an .npz file, a Sibernetic output folder "
                     "(with position_buffer.txt) or a folder/glob of .obj/.ply frames")


def parse_up(text: str):
    """An up direction as the command line takes it: ``x``, ``y``, ``z`` with an optional sign
    (``-z``), three numbers (``0,0,1`` or ``"0 0 1"``), or ``auto``; returns a unit 3-tuple or
    ``"auto"``. Raises ValueError with the reason."""
    t = text.strip().lower()
    if t == "auto":
        return "auto"
    sign = -1.0 if t.startswith("-") else 1.0
    axis = t.lstrip("+-")
    if axis in UP_AXES and len(t) - len(axis) <= 1:
        return tuple(sign * c for c in UP_AXES[axis])
    try:
        v = np.array([float(p) for p in t.replace(",", " ").split()], dtype=np.float64)
    except ValueError:
        raise ValueError(f"expected x, y, z, -x, -y, -z, auto or three numbers, got {text!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.linalg.norm(v) > 0:
        raise ValueError(f"expected three finite numbers, not all zero, got {text!r}")
    return tuple(float(c) for c in v / np.linalg.norm(v))


def with_conventions(source: Source, *, up=None, fps: float | None = None, dt: float | None = None) -> Source:
    """``source`` with its up direction and frame times settled, as the command line encodes it.

    up : None, "auto" or 3 numbers
        None: the input's (its ``up``, else the opposite of its ``gravity``), else
        :data:`DEFAULT_UP` (+Y, the OBJ and glTF convention, what gltfpack assumes too);
        "auto": the input's, else the encoder estimates it from the motion;
        3 numbers: this direction, whatever the input says.
    fps, dt : float, optional (at most one)
        Frames ``1 / fps`` (or ``dt``) seconds apart, from the input's first time (default 0),
        instead of the input's times. Without either, an input without frame times (OBJ/PLY
        sequences, an .npz without ``times``) plays at :data:`DEFAULT_FPS`.
    """
    meta = dict(source.metadata)
    times = source.times
    if up is not None and not (isinstance(up, str) and up == "auto"):
        v = np.asarray(up, dtype=np.float64)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.linalg.norm(v) > 0:
            raise InputError(f"up: expected three finite numbers, not all zero, got {up!r}")
        meta["up"] = [float(c) for c in v / np.linalg.norm(v)]
    elif up is None and "up" not in meta and "gravity" not in meta:
        meta["up"] = list(DEFAULT_UP)
    if fps is not None and dt is not None:
        raise InputError("give the frame rate (fps) or the frame interval (dt), not both")
    if fps is not None:
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"fps: expected a positive number, got {fps}")
        dt = 1.0 / float(fps)
    if dt is not None:
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"dt: expected a positive number of seconds, got {dt}")
        t0 = float(times[0]) if times is not None else float(meta.get("t0", 0.0))
        times = None
        meta["dt"] = float(dt)
        meta.pop("t0", None)
        if t0 != 0.0:
            meta["t0"] = t0
    elif times is None and "dt" not in meta:
        meta["dt"] = 1.0 / DEFAULT_FPS
    return replace(source, metadata=meta, times=times)


__all__ = ["Source", "open_input", "from_arrays", "with_conventions", "parse_up", "check_faces", "check_frames",
           "check_rest_pose", "check_times", "DEFAULT_UP", "DEFAULT_FPS"]
