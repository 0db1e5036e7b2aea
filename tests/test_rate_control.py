"""Rate control is monotonic: a looser bound never gives a bigger file. Eight bounds from 1e-5 to
3e-2 of the diagonal on a short slice of the worm, three loose ones on the horse; every residual archive also keeps its bound on
every coordinate (benchmarks/encoder_targets.py --only monotonic runs the whole shared data sets).
The horse case, skin only, is the one that failed: its weights were refit against the bind pose
Draco gives back, whose rounding at few bits made them noisy, so SKIN grew faster than BIND shrank
as the bound loosened."""
from __future__ import annotations

import numpy as np
import pytest

import stretchskin

BOUNDS = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
# (data, frames, bounds): the horse (8,431 vertices) over the loose bounds where it failed
CASES = {"worm": (("sibernetic", "worm-alone-halfres.npz"), 8, BOUNDS),
         "horse": (("mesh-animations", "horse-gallop.npz"), 6, (3e-3, 1e-2, 3e-2))}


@pytest.mark.parametrize("name,residual", [("worm", True), ("worm", False), ("horse", False)],
                         ids=["worm-residual", "worm-skin-only", "horse-skin-only"])
def test_a_looser_bound_never_gives_a_bigger_file(shared, name, residual):
    parts, frames, bounds = CASES[name]
    with np.load(shared.joinpath(*parts)) as d:
        x, faces = d["positions"][:frames].astype(np.float32), d["faces"]
    diag = float(np.linalg.norm(x[0].max(0) - x[0].min(0)))
    sizes = []
    for rel in bounds:
        data = stretchskin.encode(x, faces, max_error_rel=rel, residual=residual)
        sizes.append(len(data))
        if residual:
            got = stretchskin.open(data).frames().astype(np.float64)
            assert np.abs(got - x).max() <= rel * diag * (1 + 1e-9), (name, rel)
    assert all(b <= a for a, b in zip(sizes, sizes[1:])), dict(zip(bounds, sizes))
    assert sizes[0] > 1.1 * sizes[-1]          # the bounds span real rates, not one fallback
