"""Read Sibernetic output (``-l_to``): ``position_buffer.txt`` and ``membranes_buffer.txt``.

``position_buffer.txt`` starts with 11 header lines: the box (x min, x max, y min, y max, z min,
z max), the number of elastic, liquid and boundary particles, dt (s) and the log step (steps
between logged frames). Frame 0 then lists every particle (elastic, liquid, boundary), one per
line as ``x<TAB>y<TAB>z<TAB>type``; every later frame lists only the elastic and liquid particles.
``membranes_buffer.txt`` is a count line, then one triangle of elastic-particle indices per line.

The cuticle is the set of particles the membranes reference; their Sibernetic indices are kept
as ``source_ids``, the faces are renumbered into them and wound consistently, normals outward
(:func:`stretchskin.ingest.winding.orient_faces`). Frame ``k`` is the state after
``k * log_step + 1`` steps (Sibernetic logs after the step), so its time is
``(k * log_step + 1) * dt``. Frames are parsed one chunk at a time; a first pass over the file
finds the byte offset of every frame (newline counting, no parsing).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import GroupSource, Source, check_faces, check_frame_count
from .winding import orient_faces

HEADER_LINES = 11
SIBERNETIC_UNIT_M = 7.4e-6     # metres per simulation unit (Sibernetic's simulation_scale for the worm)
_BLOCK = 1 << 24


def _read_header(path: Path):
    with open(path, "rb") as fh:
        lines = [fh.readline() for _ in range(HEADER_LINES)]
    if len(lines) < HEADER_LINES or not lines[-1].endswith(b"\n"):
        raise InputError(f"{path}: expected {HEADER_LINES} header lines (box, particle counts, dt, log step)")
    try:
        box = [float(x) for x in lines[:6]]
        elastic, liquid, boundary = (int(x) for x in lines[6:9])
        dt = float(lines[9])
        log_step = int(float(lines[10]))
    except ValueError as exc:
        raise InputError(f"{path}: header is not numeric: {exc}") from None
    if min(elastic, liquid, boundary) < 0 or elastic == 0 or dt <= 0 or log_step <= 0:
        raise InputError(f"{path}: header has elastic={elastic}, liquid={liquid}, boundary={boundary}, "
                         f"dt={dt}, log_step={log_step}: expected positive counts, dt and log step")
    return box, elastic, liquid, boundary, dt, log_step


def _frame_offsets(path: Path, frame0_lines: int, frame_lines: int):
    """Byte offset of the start of every complete frame and of the end of the last one."""
    lines_seen = 0
    offsets = []
    next_start = HEADER_LINES
    size = path.stat().st_size
    with open(path, "rb") as fh:
        pos = 0
        if next_start == 0:
            offsets.append(0)
        while pos < size:
            block = fh.read(_BLOCK)
            if not block:
                break
            nl = np.flatnonzero(np.frombuffer(block, dtype=np.uint8) == 10)
            # line number l starts right after newline number l-1
            while True:
                k = next_start - 1 - lines_seen      # index of the newline ending line next_start-1
                if k >= len(nl):
                    break
                offsets.append(pos + int(nl[k]) + 1)
                count = len(offsets)
                next_start += frame0_lines if count == 1 else frame_lines
            lines_seen += len(nl)
            pos += len(block)
    # offsets[i] is where frame i starts; the last entry is where an unfinished frame would start
    return offsets, lines_seen, size


def _parse(text: bytes, lines: int, name: str, frame: int, columns: int = 3) -> np.ndarray:
    """The first ``columns`` of a frame's lines of ``x, y, z, type``."""
    values = np.fromstring(text.decode("ascii", "replace"), dtype=np.float64, sep=" ")
    if values.size != lines * 4:
        raise InputError(f"{name}: frame {frame} has {values.size} numbers; expected {lines} lines of "
                         "x, y, z, type", frame=frame)
    return values.reshape(lines, 4)[:, :columns]


def open_sibernetic(folder, **_options) -> Source:
    """Open a Sibernetic output folder as a :class:`~stretchskin.ingest.Source`."""
    folder = Path(os.fspath(folder))
    pos_path = folder / "position_buffer.txt"
    mem_path = folder / "membranes_buffer.txt"
    for p in (pos_path, mem_path):
        if not p.exists():
            raise InputError(f"{p}: missing; a Sibernetic output folder holds position_buffer.txt and membranes_buffer.txt")
    box, elastic, liquid, boundary, dt, log_step = _read_header(pos_path)
    try:
        mem = np.loadtxt(mem_path, dtype=np.int64, skiprows=1, ndmin=2)
        with open(mem_path) as fh:
            declared = int(fh.readline())
    except ValueError as exc:
        raise InputError(f"{mem_path}: expected a count line then 3 particle indices per line: {exc}") from None
    if mem.shape[1] != 3 or len(mem) != declared:
        raise InputError(f"{mem_path}: declares {declared} membranes, found {len(mem)} rows of {mem.shape[1]} indices")
    if mem.min() < 0 or mem.max() >= elastic:
        bad = int(np.argmax((mem < 0).any(1) | (mem >= elastic).any(1)))
        raise InputError(f"{mem_path}: membrane {bad} is {mem[bad].tolist()}: expected elastic particle "
                         f"indices in [0, {elastic})")
    ids = np.unique(mem)
    faces = check_faces(np.searchsorted(ids, mem), len(ids), str(mem_path))

    frame0_lines = elastic + liquid + boundary
    frame_lines = elastic + liquid
    offsets, total_lines, size = _frame_offsets(pos_path, frame0_lines, frame_lines)
    # a frame is complete when the next one's start offset (or the end of the file) follows it
    starts = offsets
    complete = []
    for i, s in enumerate(starts):
        end = starts[i + 1] if i + 1 < len(starts) else None
        if end is None:
            needed = frame0_lines if i == 0 else frame_lines
            lines_in = total_lines - (HEADER_LINES + (frame0_lines if i > 0 else 0) + max(i - 1, 0) * frame_lines)
            if lines_in == needed:
                end = size
            elif lines_in > 0 or s < size:
                raise InputError(f"{pos_path}: frame {i} has {lines_in} lines; expected {needed} "
                                 "(file truncated?)", frame=i)
            else:
                break
        complete.append((s, end))
    frame_count = len(complete)
    check_frame_count(frame_count, str(pos_path))
    name = str(pos_path)

    cache = {}

    def parsed(start, stop):
        """float64 [stop - start, lines, 4] of frames start:stop (frame 0 cut to the elastic and
        liquid lines), parsed once for the surface and the groups that ask for the same range."""
        if (start, stop) not in cache:
            cache.clear()
            with open(pos_path, "rb") as fh:
                rows = []
                for i in range(start, stop):
                    s, e = complete[i]
                    fh.seek(s)
                    rows.append(_parse(fh.read(e - s), frame0_lines if i == 0 else frame_lines, name, i)[:frame_lines])
            cache[(start, stop)] = np.stack(rows)
        return cache[(start, stop)]

    def reader(start, stop):
        return parsed(start, stop)[:, ids, :3].astype(np.float32)

    def iterator(start, stop, size_):
        for s in range(start, stop, size_):
            yield s, reader(s, min(s + size_, stop))

    with open(pos_path, "rb") as fh:
        s0, e0 = complete[0]
        fh.seek(s0)
        frame0 = _parse(fh.read(e0 - s0), frame0_lines, name, 0, columns=4)
    types = frame0[:, 3].astype(np.float32)
    interior = np.setdiff1d(np.arange(elastic), ids)

    def rows_of(index):
        return lambda a, b: parsed(a, b)[:, index, :3].astype(np.float32)

    groups = []
    if len(interior):
        groups.append(GroupSource("interior", "interior", interior, rows_of(interior), types[interior]))
    if liquid:
        lq = np.arange(elastic, elastic + liquid)
        groups.append(GroupSource("liquid", "carried", lq, rows_of(lq), types[lq]))
    if boundary:
        bd = np.arange(elastic + liquid, frame0_lines)
        box_xyz = frame0[bd, :3].astype(np.float32)
        groups.append(GroupSource("boundary", "static", bd, lambda a, b: box_xyz[None].repeat(b - a, 0),
                                  types[bd]))
    faces = orient_faces(reader(0, 1)[0], faces)      # the membranes are wound inconsistently
    times = (np.arange(frame_count, dtype=np.float64) * log_step + 1) * dt
    meta = {"unit": "sibernetic", "unit_m": SIBERNETIC_UNIT_M, "dt": float(dt * log_step),
            "t0": float(dt), "gravity": [0.0, -9.81, 0.0], "up": [0.0, 1.0, 0.0],
            "producer": "Sibernetic", "sibernetic": {"box": box, "elastic": elastic, "liquid": liquid,
                                                     "boundary": boundary, "dt": dt, "log_step": log_step}}
    return Source(name=name, faces=faces, vertex_count=len(ids), frame_count=frame_count, reader=reader,
                  iterator=iterator, times=times, metadata=meta, source_ids=ids, attribute=types[ids],
                  groups=tuple(groups), surface_name="cuticle")
