"""Shared fixtures: the conformance vectors, ../shared/data (read-only) and the bundled example."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors"
SHARED = ROOT.parent / "shared" / "data"
EXAMPLE = ROOT / "examples" / "worm-slice.npz"     # 48 real Sibernetic frames of the cuticle
sys.path.insert(0, str(ROOT / "tools"))


def read_manifest():
    """Rows of tests/vectors/manifest.tsv as dicts; a missing manifest fails, never regenerates."""
    path = VECTORS / "manifest.tsv"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run tools/make_vectors.py --update")
    lines = path.read_text().splitlines()
    keys = lines[0].split("\t")
    return [dict(zip(keys, line.split("\t"))) for line in lines[1:]]


@pytest.fixture(scope="session")
def shared():
    if not SHARED.is_dir():
        pytest.fail(f"the shared data folder {SHARED} is missing (it lies beside the repository)")
    return SHARED


@pytest.fixture(scope="session")
def example():
    """Every array of the bundled example (``positions`` [48, 1421, 3], ``faces``, ``times``, ...)."""
    with np.load(EXAMPLE) as d:
        return {k: d[k] for k in d.files}


def written_minor(data: bytes) -> int:
    """The Version_Minor a writer writes for ``data`` (spec section 2), found from its chunks
    independently of the writer: 4 when an RBLK, PBLK or PGRP Positions has a nonzero Packing,
    else 3 with PGRP chunks, else 2."""
    import struct

    from stretchskin.container import layout
    at, packed, groups = layout.HEADER_SIZE, False, False
    while at < len(data):
        ctype, n = layout.CHUNK_HEAD.unpack_from(data, at)
        p = data[at + 8:at + 8 + n]
        if ctype == layout.RBLK:
            packed |= any(p[21:24])
        elif ctype == layout.PBLK:
            packed |= any(p[4 + 21:4 + 24])
        elif ctype == layout.PGRP:
            groups = True
            f = 16 + p[1]
            for _ in range(2):                       # Ids, Attribute
                f += 4 + struct.unpack_from("<I", p, f)[0]
            if struct.unpack_from("<I", p, f)[0]:    # Positions: an RBLK payload
                packed |= any(p[f + 4 + 21:f + 4 + 24])
        at += layout.CHUNK_OVERHEAD + n
    return 4 if packed else 3 if groups else 2
