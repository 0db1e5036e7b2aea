"""stretchskin's rate-distortion benchmark (issue 4).

Modules, one job each:

* :mod:`benchmarks.datasets` - load the shared simulation archives as (positions, faces) sequences;
* :mod:`benchmarks.methods` - one module per compression method, each an ``encode`` to bytes and a
  real ``decode`` back to float32 frames, plus the sweeps that turn each method into a curve;
* :mod:`benchmarks.measures` - every error measure (RMSE, max, KG from :mod:`stretchskin.metrics`;
  STED here) and the round-trip check;
* :mod:`benchmarks.runner` - run a plan of (dataset, method) pairs, time, check and measure each;
* :mod:`benchmarks.report` - fixed-width lines, the JSON Lines file, plots and the Pareto tables,
  all drawn from the records alone;
* :mod:`benchmarks.figure6` - the paper's Figure 6 (ground truth vs rigid vs stretched skinning);
* :mod:`benchmarks.decode_speed` - stretchskin decode speed against zstd on raw frames.

Entry point: ``stretchskin bench INPUT... [--out DIR] [--quick] [--plot]``.
"""
