"""Read a sequence of OBJ or PLY meshes (one frame per file) through trimesh.

Takes a folder (every ``*.obj`` / ``*.ply`` in it) or a glob pattern; files are taken in natural
order (``frame2`` before ``frame10``). The faces come from the first file; every file must have
the same number of vertices and faces. Files are loaded with ``process=False`` so that trimesh
neither merges nor reorders vertices. No frame times: the archive numbers frames 0, 1, 2, ...
"""
from __future__ import annotations

import glob
import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import Source, check_faces, check_frame_count

EXTENSIONS = (".obj", ".ply")


def natural_key(path) -> list:
    """Sort key splitting digits out of the name: ``f2.obj`` < ``f10.obj``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(path))]


def _load(path: str):
    import trimesh
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:                      # trimesh raises many kinds
        raise InputError(f"{path}: cannot read as a mesh: {exc}") from None
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    return v, f


def open_meshseq(pattern, **_options) -> Source:
    """Open a folder or glob of OBJ/PLY frames as a :class:`~stretchskin.ingest.Source`."""
    text = os.fspath(pattern)
    if Path(text).is_dir():
        files = [str(p) for p in Path(text).iterdir() if p.suffix.lower() in EXTENSIONS]
        where = f"{text}: folder"
    else:
        files = [p for p in glob.glob(text) if Path(p).suffix.lower() in EXTENSIONS]
        where = f"{text}: pattern"
    files.sort(key=natural_key)
    if not files:
        raise InputError(f"{where} matches no .obj or .ply files")
    check_frame_count(len(files), f"{where} ({len(files)} mesh file)")
    v0, f0 = _load(files[0])
    if len(v0) == 0:
        raise InputError(f"{files[0]}: frame 0 has no vertices", frame=0)
    faces = check_faces(f0, len(v0), files[0])
    n, m = len(v0), len(faces)

    def load_checked(i):
        v, f = (v0, f0) if i == 0 else _load(files[i])
        if len(v) != n:
            raise InputError(f"{files[i]}: frame {i} has {len(v)} vertices; expected {n} (as {files[0]})", frame=i)
        if len(f) != m:
            raise InputError(f"{files[i]}: frame {i} has {len(f)} faces; expected {m} (as {files[0]})", frame=i)
        block = v[None]
        if not np.isfinite(block).all():
            k = int(np.argmax(~np.isfinite(v).all(1)))
            raise InputError(f"{files[i]}: frame {i}, vertex {k} is {v[k].tolist()}: expected finite coordinates",
                             frame=i)
        return v

    def reader(start, stop):
        return np.stack([load_checked(i) for i in range(start, stop)]).astype(np.float32)

    return Source(name=str(text), faces=faces, vertex_count=n, frame_count=len(files), reader=reader)
