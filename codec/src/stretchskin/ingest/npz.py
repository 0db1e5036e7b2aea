"""Read an ``.npz`` sequence: ``positions`` float [F, N, 3] and ``faces`` int [M, 3].

Optional members, used when present: ``times`` or ``time_s`` [F] (seconds), ``dt``,
``particle_ids`` or ``source_ids`` [N], ``simulation_scale_m`` or ``unit_m`` (metres per
scene unit), ``gravity`` [3], ``up`` [3].

``positions`` is never loaded whole: a stored (uncompressed) member is read frame range by
frame range at its offset in the file; a deflated one from the zip stream.
"""
from __future__ import annotations

import os
import struct
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import GroupSource, Source, check_faces, check_frame_count, check_times


class NpyMember:
    """One ``.npy`` member of a zip, read along its first axis without loading it whole."""

    def __init__(self, path: Path, member: str):
        self.path, self.member = path, member
        with zipfile.ZipFile(path) as z:
            info = z.getinfo(member)
            with z.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                self.header_size = fh.tell()
            self.stored = info.compress_type == zipfile.ZIP_STORED
            self.data_offset = None
            if self.stored:
                with open(path, "rb") as raw:
                    raw.seek(info.header_offset)
                    local = raw.read(30)
                    name_len, extra_len = struct.unpack("<HH", local[26:30])
                    self.data_offset = info.header_offset + 30 + name_len + extra_len + self.header_size
        if fortran:
            raise InputError(f"{path}: member {member} is stored in Fortran order; expected C order")
        if dtype.hasobject:
            raise InputError(f"{path}: member {member} holds Python objects; expected numbers")
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize

    def read(self, start: int, stop: int) -> np.ndarray:
        if self.stored:
            # positional reads, not a memory map: mapped pages stay resident in the process and
            # its peak memory would grow with the archive's length
            n = (stop - start) * self.row_bytes
            with open(self.path, "rb") as raw:
                raw.seek(self.data_offset + start * self.row_bytes)
                data = raw.read(n)
            if len(data) != n:
                raise InputError(f"{self.path}: member {self.member} ends before frame {stop - 1}", frame=stop - 1)
            return np.frombuffer(data, dtype=self.dtype).reshape((stop - start,) + self.shape[1:]).copy()
        with zipfile.ZipFile(self.path) as z, z.open(self.member) as fh:
            fh.seek(self.header_size + start * self.row_bytes)
            data = fh.read((stop - start) * self.row_bytes)
        if len(data) != (stop - start) * self.row_bytes:
            raise InputError(f"{self.path}: member {self.member} ends before frame {stop - 1}", frame=stop - 1)
        return np.frombuffer(data, dtype=self.dtype).reshape((stop - start,) + self.shape[1:])

    def iterate(self, start: int, stop: int, size: int):
        """Sequential chunks (one pass over a deflated stream)."""
        if self.stored:
            for s in range(start, stop, size):
                yield s, self.read(s, min(s + size, stop))
            return
        with zipfile.ZipFile(self.path) as z, z.open(self.member) as fh:
            fh.seek(self.header_size + start * self.row_bytes)
            for s in range(start, stop, size):
                e = min(s + size, stop)
                data = fh.read((e - s) * self.row_bytes)
                if len(data) != (e - s) * self.row_bytes:
                    raise InputError(f"{self.path}: member {self.member} ends before frame {e - 1}", frame=e - 1)
                yield s, np.frombuffer(data, dtype=self.dtype).reshape((e - s,) + self.shape[1:])


def is_npz_sequence(path) -> bool:
    """Whether ``path`` is a zip holding ``positions.npy`` and ``faces.npy``, what
    :func:`open_npz` reads (only the zip's directory is read)."""
    try:
        with zipfile.ZipFile(os.fspath(path)) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return {"positions.npy", "faces.npy"} <= names


def read_members(path, names) -> dict[str, np.ndarray]:
    """Whole members ``names`` of an ``.npz`` that is not a sequence (a rig, a snapshot), as
    arrays; an :class:`InputError` names the file and the member missing."""
    name = os.fspath(path)
    try:
        z = np.load(name, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"{name}: cannot read as .npz: {exc}") from None
    with z:
        missing = [n for n in names if n not in z.files]
        if missing:
            raise InputError(f"{name}: expected members {', '.join(missing)}, found {sorted(z.files)}")
        return {n: z[n] for n in names}


def _small(z: np.lib.npyio.NpzFile, *names):
    for n in names:
        if n in z.files:
            return z[n]
    return None


def open_npz(path, **_options) -> Source:
    """Open an ``.npz`` sequence as a :class:`~stretchskin.ingest.Source`."""
    path = Path(os.fspath(path))
    name = str(path)
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"{name}: cannot read as .npz: {exc}") from None
    with z:
        for key in ("positions", "faces"):
            if key not in z.files:
                raise InputError(f"{name}: expected a member '{key}', found {sorted(z.files)}")
        faces = z["faces"]
        times = _small(z, "times", "time_s")
        ids = _small(z, "source_ids", "particle_ids")
        meta = {}
        dt = _small(z, "dt")
        if dt is not None and np.ndim(dt) == 0:
            meta["simulation_dt"] = float(dt)     # the solver's step, not the frame interval
        unit_m = _small(z, "unit_m", "simulation_scale_m")
        if unit_m is not None and np.ndim(unit_m) == 0:
            meta["unit_m"] = float(unit_m)
        for key in ("gravity", "up"):
            v = _small(z, key)
            if v is not None and np.shape(v) == (3,):
                meta[key] = [float(x) for x in v]
        z_files = set(z.files)
        small = {"all_particle_types": _small(z, "all_particle_types")}
    try:
        member = NpyMember(path, "positions.npy")
    except (KeyError, ValueError) as exc:
        raise InputError(f"{name}: cannot read member positions: {exc}") from None
    if len(member.shape) != 3 or member.shape[2] != 3:
        raise InputError(f"{name}: expected positions of shape [F, N, 3], found {list(member.shape)}")
    if member.dtype.kind not in "fiu":
        raise InputError(f"{name}: expected numeric positions, found dtype {member.dtype}")
    frame_count, n = member.shape[:2]
    check_frame_count(frame_count, name)
    faces = check_faces(faces, n, name)
    times = check_times(times, frame_count, name)
    if ids is not None:
        ids = np.asarray(ids).reshape(-1)
        if len(ids) != n:
            raise InputError(f"{name}: expected {n} particle ids, found {len(ids)}")
    surface_attr, groups = _groups(path, z_files, ids, int(n), int(frame_count), small)
    return Source(name=name, faces=faces, vertex_count=int(n), frame_count=int(frame_count),
                  reader=member.read, iterator=member.iterate, times=times, metadata=meta, source_ids=ids,
                  attribute=surface_attr, groups=groups, surface_name="cuticle" if groups else "surface")


def _member(path: Path, key: str, frame_count: int) -> NpyMember:
    try:
        m = NpyMember(path, f"{key}.npy")
    except (KeyError, ValueError) as exc:
        raise InputError(f"{path}: cannot read member {key}: {exc}") from None
    if len(m.shape) != 3 or m.shape[0] != frame_count or m.shape[2] != 3:
        raise InputError(f"{path}: expected {key} of shape [{frame_count}, P, 3], found {list(m.shape)}")
    return m


def _groups(path: Path, files: set, ids, n: int, frame_count: int, small: dict):
    """The surface's attribute and the particle groups of a Sibernetic npz (see
    ../shared/data/sibernetic/README.md): ``all_positions`` [F, E, 3] holds every elastic
    particle, of which the surface (``positions``) has the ``particle_ids``: the others are the
    ``interior`` group; ``liquid_positions`` [F, L, 3] is the ``liquid`` group (ids E .. E+L-1,
    Sibernetic's order); ``all_particle_types`` [E] gives the elastic particles' type codes."""
    groups, attr = [], None
    types = small.get("all_particle_types")
    if "all_positions" in files and ids is not None:
        elastic = _member(path, "all_positions", frame_count)
        e = elastic.shape[1]
        if ids.min() < 0 or ids.max() >= e or len(np.unique(ids)) != n:
            raise InputError(f"{path}: particle_ids must be {n} distinct indices into all_positions' {e} particles")
        if types is not None and np.shape(types) != (e,):
            raise InputError(f"{path}: expected all_particle_types of shape [{e}], found {list(np.shape(types))}")
        interior = np.setdiff1d(np.arange(e), ids)
        attr = None if types is None else types[ids]
        if len(interior):
            groups.append(GroupSource("interior", "interior", interior,
                                      lambda a, b: elastic.read(a, b)[:, interior],
                                      None if types is None else types[interior]))
        if "liquid_positions" in files:
            liquid = _member(path, "liquid_positions", frame_count)
            groups.append(GroupSource("liquid", "carried", np.arange(e, e + liquid.shape[1]), liquid.read))
    return attr, tuple(groups)
