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
