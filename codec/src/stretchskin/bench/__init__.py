"""stretchskin's rate-distortion benchmark, shipped with the package (``stretchskin bench``).

Modules, one job each:

* :mod:`stretchskin.bench.datasets` - benchmark inputs as (positions, faces) sequences, read
  through :mod:`stretchskin.ingest.npz`;
* :mod:`stretchskin.bench.methods` - one module per compression method, each an ``encode`` to
  bytes and a real ``decode`` back to float32 frames, plus the sweeps that turn each method into
  a curve;
* :mod:`stretchskin.bench.measures` - every error measure (RMSE, max, KG from
  :mod:`stretchskin.metrics`; STED here) and the round-trip check;
* :mod:`stretchskin.bench.runner` - run a plan of (dataset, method) pairs, time, check and
  measure each;
* :mod:`stretchskin.bench.report` - fixed-width lines, the JSON Lines file, plots and the Pareto
  tables, all drawn from the records alone.

What runs with the plain install: stretchskin itself, raw float32, zstd, quantize + delta + zstd,
Draco per frame and PCA. fpzip, zfp and SZ3 (``fpzip``, ``zfpy``, ``pysz``) and the plots
(``matplotlib``) need the ``bench`` extra, ``pip install 'stretchskin[bench]'``; a method whose
library is missing is skipped and named once.

The maintainer's scripts (the paper's Figure 6, decode speed, encoder targets, a long archive)
are in the repository's ``benchmarks/`` folder and import this package.

Entry point: ``stretchskin bench INPUT... [--out DIR] [--quick] [--plot]``.
"""

BENCH_EXTRA = "pip install stretchskin[bench]"
"""How to get the optional libraries (fpzip, zfpy, pysz, matplotlib); said wherever one is missing."""
