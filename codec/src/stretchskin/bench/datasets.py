"""Load benchmark inputs as animated meshes with fixed connectivity.

Takes paths (``.npz`` sequence files, folders holding them, or the ``openworm-reference`` folder);
gives :class:`Dataset` objects with ``positions`` float32 [F, N, 3] and ``faces`` int32 [M, 3].

A sequence file holds ``positions`` and ``faces`` (see ``shared/data/README.md``) and is read by
:func:`stretchskin.ingest.npz.open_npz`, the reader ``stretchskin encode`` uses, with its checks.
The OpenWorm reference folder holds a rig, not a sequence: from it we take the only two real
frames of the same particles, the bind pose and simulation frame 2616 (a 2-frame sequence).
Every bad input is an :class:`~stretchskin.errors.InputError` naming the file.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..ingest import check_faces, check_frames
from ..ingest.npz import is_npz_sequence, open_npz, read_members

# what the benchmark passes to stretchskin besides positions and faces: the scene's facts (unit,
# gravity, up) and the frame times. Not the solver's step or the particle ids: no baseline
# stores them either.
SCENE_METADATA = ("unit_m", "gravity", "up")


@dataclass(frozen=True)
class Dataset:
    name: str
    positions: np.ndarray          # float32 [F, N, 3]
    faces: np.ndarray              # int32 [M, 3]
    source: str
    extra: dict = field(default_factory=dict)  # what the file says besides positions: times
    # [F] (seconds), metadata with the keys of SCENE_METADATA, as ``stretchskin encode`` reads them

    @property
    def frame_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[1])

    def head(self, frames: int, name_suffix: str = "") -> "Dataset":
        """The first ``frames`` frames (for ``--quick`` runs and tests)."""
        f = min(frames, self.frame_count)
        extra = {k: (v[:f] if isinstance(v, np.ndarray) and v.shape[:1] == (self.frame_count,) else v)
                 for k, v in self.extra.items()}
        return Dataset(self.name + name_suffix, np.ascontiguousarray(self.positions[:f]), self.faces,
                       self.source, extra)


def load_npz(path, frames: int | None = None) -> Dataset:
    """An ``.npz`` sequence, its first ``frames`` frames only when given."""
    path = Path(path)
    src = open_npz(path)
    stop = src.frame_count if frames is None else max(1, min(int(frames), src.frame_count))
    positions = src.frames(0, stop)
    if not positions.flags.writeable:       # read from a deflated member: some baselines (fpzip) write
        positions = positions.copy()
    extra = {}
    if src.times is not None:
        extra["times"] = src.times[:stop]
    meta = {k: src.metadata[k] for k in SCENE_METADATA if k in src.metadata}
    if meta:
        extra["metadata"] = meta
    return Dataset(path.stem, positions, src.faces, str(path), extra)


REFERENCE_FILES = ("worm_bindpose.npz", "worm_extra_frames.npz")


def load_openworm_reference(folder: Path) -> Dataset:
    folder = Path(folder)
    bind = read_members(folder / REFERENCE_FILES[0], ("vertices", "faces"))
    snap = read_members(folder / REFERENCE_FILES[1], ("frame2616_31S_vertices",))
    name = str(folder)
    rest = np.asarray(bind["vertices"])
    other = np.asarray(snap["frame2616_31S_vertices"])
    if rest.shape != other.shape:
        raise InputError(f"{name}: frame 2616 holds {list(other.shape)} coordinates, the bind pose "
                         f"{list(rest.shape)}; expected the same particles")
    frames = check_frames(np.stack([rest, other]), name, 0, rest.shape[0] if rest.ndim else 0)
    faces = check_faces(bind["faces"], frames.shape[1], name)
    return Dataset("openworm-ref-2616", np.ascontiguousarray(frames), faces, name, {})


def _is_reference(folder: Path) -> bool:
    return all((folder / f).is_file() for f in REFERENCE_FILES)


def discover(paths) -> list[Path]:
    """Expand ``paths`` (files or folders, searched recursively) to loadable inputs, sorted."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            if _is_reference(p):
                found.append(p)
                continue
            for sub in sorted(p.rglob("*")):
                if sub.is_dir() and _is_reference(sub):
                    found.append(sub)
                elif sub.suffix == ".npz" and sub.parent.name != "openworm-reference" and is_npz_sequence(sub):
                    found.append(sub)
        elif p.is_file():
            found.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    return found


def load(path, frames: int | None = None) -> Dataset:
    """The dataset at ``path`` (a sequence file or the reference folder), its first ``frames``
    frames only when given."""
    path = Path(path)
    if path.is_dir():
        if _is_reference(path):
            ds = load_openworm_reference(path)
            return ds.head(frames) if frames else ds
        raise InputError(f"{path}: a folder that is not the openworm-reference set; pass its files")
    return load_npz(path, frames)
