"""Load benchmark inputs as animated meshes with fixed connectivity.

Takes paths (``.npz`` sequence files, folders holding them, or the ``openworm-reference`` folder);
gives :class:`Dataset` objects with ``positions`` float32 [F, N, 3] and ``faces`` int32 [M, 3].

A sequence file holds ``positions`` and ``faces`` (see ``shared/data/README.md``). The
OpenWorm reference folder holds a rig, not a sequence: from it we take the only two real frames
of the same particles, the bind pose and simulation frame 2616 (a 2-frame sequence).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Dataset:
    name: str
    positions: np.ndarray          # float32 [F, N, 3]
    faces: np.ndarray              # int32 [M, 3]
    source: str
    extra: dict = field(default_factory=dict)  # what the file says besides positions: times
    # [F] (seconds), metadata {"unit_m", "gravity", "up"}, as ``stretchskin encode`` reads them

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


def _check(name: str, positions: np.ndarray, faces: np.ndarray) -> None:
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ValueError(f"{name}: positions must be [F, N, 3], found {positions.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"{name}: faces must be [M, 3], found {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= positions.shape[1]):
        raise ValueError(f"{name}: face index out of range 0..{positions.shape[1] - 1}")
    if not np.isfinite(positions).all():
        raise ValueError(f"{name}: positions hold NaN or infinity")


def load_npz(path: Path) -> Dataset:
    with np.load(path) as z:
        if "positions" not in z.files or "faces" not in z.files:
            raise ValueError(f"{path}: expected members 'positions' and 'faces', found {z.files}")
        positions = np.ascontiguousarray(z["positions"], dtype=np.float32)
        faces = np.ascontiguousarray(z["faces"], dtype=np.int32)
        extra = {}
        for key in ("time_s", "times"):
            if key in z.files:
                extra["times"] = np.asarray(z[key], dtype=np.float64)
                break
        meta = {}
        for key, name in (("simulation_scale_m", "unit_m"), ("unit_m", "unit_m")):
            if key in z.files and np.ndim(z[key]) == 0:
                meta[name] = float(z[key])
        for key in ("gravity", "up"):
            if key in z.files:
                meta[key] = [float(v) for v in np.asarray(z[key]).ravel()]
        if meta:
            extra["metadata"] = meta
    name = path.stem
    _check(name, positions, faces)
    return Dataset(name, positions, faces, str(path), extra)


def load_openworm_reference(folder: Path) -> Dataset:
    with np.load(folder / "worm_bindpose.npz") as bind, np.load(folder / "worm_extra_frames.npz") as extra:
        frames = np.stack([bind["vertices"], extra["frame2616_31S_vertices"]]).astype(np.float32)
        faces = np.ascontiguousarray(bind["faces"], dtype=np.int32)
    _check("openworm-reference", frames, faces)
    return Dataset("openworm-ref-2616", frames, faces, str(folder), {})


def _is_reference(folder: Path) -> bool:
    return (folder / "worm_bindpose.npz").is_file() and (folder / "worm_extra_frames.npz").is_file()


def _has_sequence(path: Path) -> bool:
    try:
        with np.load(path) as z:
            return "positions" in z.files and "faces" in z.files
    except Exception:  # noqa: BLE001 - not an npz we can read: not a sequence
        return False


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
                elif sub.suffix == ".npz" and sub.parent.name != "openworm-reference" and _has_sequence(sub):
                    found.append(sub)
        elif p.is_file():
            found.append(p)
        else:
            raise FileNotFoundError(f"no such input: {p}")
    return found


def load(path) -> Dataset:
    path = Path(path)
    if path.is_dir():
        if _is_reference(path):
            return load_openworm_reference(path)
        raise ValueError(f"{path}: a folder that is not the openworm-reference set; pass its files")
    return load_npz(path)
