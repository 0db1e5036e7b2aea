"""Writing an archive's particle groups back in Sibernetic's own layout (``-l_to`` output), and
under the keys of the Sibernetic npz (see ``stretchskin.ingest.npz``), so that a decoded run
reads back as its input did.

``position_buffer.txt``: 11 header lines (box x min, x max, y min, y max, z min, z max, the
numbers of elastic, liquid and boundary particles, dt, log step), then frame 0 with every
particle, each later frame with the elastic and liquid particles, one particle a line as
``x<TAB>y<TAB>z<TAB>type`` (9 significant digits: float32 exactly), particle ``id`` of every
group on line ``id`` of its frame. ``membranes_buffer.txt``: a count line, then one triangle of
elastic-particle indices per line (the surface's faces; Sibernetic's own order of the membranes
and of their corners is not kept, the triangles and their outward winding are).

Which particles are which: the surface and ``interior`` (Kind 1) groups are the elastic
particles, ``carried`` (Kind 2) groups the liquid, ``static`` (Kind 3) groups the boundary; their
ids together must be ``0 .. P-1`` in that order of classes.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..container import layout
from ..container.atomic import atomic_output
from ..errors import InputError

#: Sibernetic's type code of each class when a group carries none (its integer part: 1 liquid,
#: 2 elastic, 3 boundary).
DEFAULT_TYPE = {layout.KIND_SURFACE: 2.0, layout.KIND_INTERIOR: 2.0, layout.KIND_CARRIED: 1.0,
                layout.KIND_STATIC: 3.0}
BATCH = 32


def particle_layout(archive):
    """(order [P] of (group, row) per Sibernetic index, elastic, liquid, boundary counts,
    types float32 [P]); an :class:`InputError` if the groups' ids are not Sibernetic's."""
    classes = {layout.KIND_SURFACE: 0, layout.KIND_INTERIOR: 0, layout.KIND_CARRIED: 1, layout.KIND_STATIC: 2}
    counts = [0, 0, 0]
    for g in archive.groups:
        counts[classes[g.kind]] += g.count
    total = sum(counts)
    where = np.full((total, 2), -1, dtype=np.int64)
    types = np.zeros(total, dtype=np.float32)
    starts = np.cumsum([0] + counts)
    for gi, g in enumerate(archive.groups):
        c = classes[g.kind]
        ids = g.ids.astype(np.int64)
        if ids.min() < starts[c] or ids.max() >= starts[c + 1]:
            raise InputError(f"group {g.name!r} ({g.kind_name}): its particle ids {int(ids.min())}..{int(ids.max())} "
                             f"are not Sibernetic's {['elastic', 'liquid', 'boundary'][c]} indices "
                             f"{starts[c]}..{starts[c + 1] - 1}")
        where[ids] = np.stack([np.full(len(ids), gi), np.arange(len(ids))], axis=1)
        types[ids] = DEFAULT_TYPE[g.kind] if g.attribute is None else g.attribute
    if (where[:, 0] < 0).any():
        raise InputError(f"particle {int(np.argmax(where[:, 0] < 0))} of 0..{total - 1} is in no group")
    return where, counts, types


def write_sibernetic(archive, folder, *, start: int = 0, stop: int | None = None, overwrite: bool = False) -> Path:
    """Write ``position_buffer.txt`` and ``membranes_buffer.txt`` of frames ``start:stop`` into
    ``folder`` (created if missing); each file is written atomically."""
    folder = Path(os.fspath(folder))
    folder.mkdir(parents=True, exist_ok=True)
    stop = archive.frame_count if stop is None else stop
    where, (elastic, liquid, boundary), types = particle_layout(archive)
    sib = archive.metadata.get("sibernetic") if isinstance(archive.metadata.get("sibernetic"), dict) else {}
    moving = elastic + liquid
    box = sib.get("box")
    if not (isinstance(box, list) and len(box) == 6):
        everything = _frame(archive, where, start, start + 1)[0]
        lo, hi = everything.min(0), everything.max(0)
        box = [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]]
    times = archive.times
    dt = float(sib.get("dt", times[1] - times[0] if len(times) > 1 else 1.0))
    log_step = int(sib.get("log_step", 1))
    head = [f"{float(v):.9g}" for v in box] + [str(elastic), str(liquid), str(boundary), f"{dt:.9g}", str(log_step)]
    with atomic_output(folder / "position_buffer.txt", overwrite=overwrite) as fh:
        fh.write(("\n".join(head) + "\n").encode())
        for s in range(start, stop, BATCH):
            block = _frame(archive, where, s, min(s + BATCH, stop))
            for k, frame in enumerate(block):
                rows = frame if s + k == start else frame[:moving]      # the first frame lists every particle
                text = np.column_stack([rows.astype(np.float64), types[:len(rows)].astype(np.float64)])
                np.savetxt(fh, text, fmt="%.9g", delimiter="\t")
    surface = archive.groups[0]
    faces = surface.ids.astype(np.int64)[np.asarray(archive.rig.faces, dtype=np.int64)]
    with atomic_output(folder / "membranes_buffer.txt", overwrite=overwrite) as fh:
        fh.write(f"{len(faces)}\n".encode())
        np.savetxt(fh, faces, fmt="%d", delimiter="\t")
    return folder


def _frame(archive, where, start: int, stop: int, decoded: list | None = None) -> np.ndarray:
    """Every particle of frames ``start:stop`` in Sibernetic's order, float32 [n, P, 3], from
    each group's frames ``decoded`` (decoded here when not given)."""
    out = np.empty((stop - start, len(where), 3), dtype=np.float32)
    for gi in range(len(archive.groups)):
        rows = where[:, 0] == gi
        if not rows.any():
            continue
        frames = archive.frames(start, stop, group=gi) if decoded is None else decoded[gi]
        out[:, rows] = frames[:, where[rows, 1]]
    return out


def npz_arrays(archive, start: int, stop: int) -> dict:
    """The keys of the Sibernetic npz for frames ``start:stop`` of an archive with groups:
    ``positions``, ``particle_ids`` and ``particle_types`` (the surface), ``all_positions``,
    ``all_particle_ids``, ``all_particle_types`` (every elastic particle: surface and interior),
    ``liquid_positions`` (the carried groups); and for every group ``<name>_positions``,
    ``<name>_ids``, ``<name>_attribute`` (static groups: one frame). Each group is decoded once."""
    decoded = [archive.frames(start, stop, group=g) for g in range(len(archive.groups))]
    out = {"positions": decoded[0]}
    for g, frames in zip(archive.groups[1:], decoded[1:]):
        key = g.name.replace(" ", "_")
        out[f"{key}_positions"] = frames[:1] if g.kind == layout.KIND_STATIC else frames
        out[f"{key}_ids"] = g.ids
        if g.attribute is not None:
            out[f"{key}_attribute"] = g.attribute
    try:
        where, (elastic, liquid, _), types = particle_layout(archive)
    except InputError:
        return out
    surface = archive.groups[0]
    out["particle_ids"] = surface.ids.astype(np.int32)
    if surface.attribute is not None:
        out["particle_types"] = surface.attribute
    frames = _frame(archive, where[:elastic + liquid], start, stop, decoded)
    out["all_positions"] = frames[:, :elastic]
    out["all_particle_ids"] = np.arange(elastic, dtype=np.int32)
    out["all_particle_types"] = types[:elastic]
    if liquid:
        out["liquid_positions"] = frames[:, elastic:]
    return out
