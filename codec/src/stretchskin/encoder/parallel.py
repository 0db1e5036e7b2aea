"""Encoding past one process, on dask.distributed (the ``scale`` extra): many inputs, or one
long input split into ranges of blocks.

* :func:`encode_many` - one task per input (``OUT_DIR/STEM.ssk``), on a ``Client`` you give,
  a ``LocalCluster`` of ``workers`` processes (1 thread each) it starts, or in this process
  when given neither. A failed input is a result naming its input and error; the other outputs
  still land; no partial file is left (each output is written by
  :func:`stretchskin.container.atomic.atomic_output` on its worker).
* :func:`map_ranges` - the block-parallel encode of one input, for
  :func:`stretchskin.encoder.api.encode_source` ``(client=...)``: the rig (stages 1-3) is built
  once, sent to every worker once, and each range of whole blocks
  (:meth:`~stretchskin.encoder.api.Prepared.ranges`) is fitted and coded by
  :func:`~stretchskin.encoder.api.encode_range`, the function the one-process encode runs over
  all frames; the blocks are assembled in order, so the bytes are the one-process encode's.

Without dask installed, the paths that need it raise ``ModuleNotFoundError`` naming the extra
(the command line prints it as one line, exit 69); everything else works without it.
"""
from __future__ import annotations

import errno
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import (EXIT_EXISTS, EXIT_IO, EXIT_MISSING_DEPENDENCY, EXIT_SOFTWARE, InputError, StretchSkinError,
                      os_error_message)

INSTALL = "pip install 'stretchskin[scale]'"
#: Ranges per worker of a block-parallel encode: a few, so that a slow range does not hold the
#: others up, and few enough that the rig's set-up on each range stays small.
RANGES_PER_WORKER = 3


#: dask settings of the workers that :func:`cluster_client` starts. The nanny's default
#: ``MALLOC_TRIM_THRESHOLD_=65536`` turns off glibc's adaptive mmap threshold, so every large
#: temporary array of the fit is mapped and unmapped anew: the encode of a range measured 1.4-2x
#: slower with it (``benchmarks/distributed_speed.py``). Unset, the workers allocate as this
#: process does. (Workers of a cluster you start yourself take your settings: see docs/scale.md.)
LOCAL_WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def require_distributed():
    """``dask.distributed``, or a ``ModuleNotFoundError`` that says which extra installs it."""
    try:
        import distributed
    except ImportError as exc:
        err = ModuleNotFoundError(f"encoding on several workers needs dask.distributed ({exc}); install it: {INSTALL}",
                                  name="distributed")
        err.install = INSTALL
        raise err from None
    return distributed


@contextmanager
def cluster_client(*, client=None, workers: int | None = None, scheduler: str | None = None):
    """A ``Client``: ``client`` itself, one joined to ``scheduler`` (an address such as
    ``tcp://10.0.0.5:8786``), or a ``LocalCluster`` of ``workers`` processes with one thread each
    on 127.0.0.1 (closed on exit); None when none of them is given (work in this process)."""
    if sum(x is not None for x in (client, workers, scheduler)) > 1:
        raise InputError("give one of client, workers and scheduler")
    if client is not None:
        yield client
        return
    if workers is None and scheduler is None:
        yield None
        return
    distributed = require_distributed()
    if scheduler is not None:
        with distributed.Client(scheduler) as c:
            yield c
        return
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: expected an integer >= 1, got {workers!r}")
    import dask
    with dask.config.set(LOCAL_WORKER_CONFIG), \
            distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                     dashboard_address=None) as cluster, distributed.Client(cluster) as c:
        yield c


def worker_count(client) -> int:
    return max(1, len(client.scheduler_info().get("workers", {})))


def map_ranges(client, prep, *, measure: bool = True, progress=None) -> list:
    """Encode the ranges of ``prep`` (:class:`~stretchskin.encoder.api.Prepared`) on ``client``'s
    workers; returns the :class:`~stretchskin.encoder.api.EncodedRange` of each, in frame order.
    The first failed range's error is raised (the others are cancelled)."""
    distributed = require_distributed()
    from .api import encode_range
    ranges = prep.ranges(RANGES_PER_WORKER * worker_count(client))
    shared = client.scatter(prep, broadcast=True)
    futures = [client.submit(encode_range, shared, a, b, measure=measure, pure=False) for a, b in ranges]
    try:
        for future in distributed.as_completed(futures):
            part = future.result()
            if progress is not None:
                progress.update(part.stop - part.start)
        return [f.result() for f in futures]
    except BaseException:
        client.cancel(futures)
        raise


# --------------------------------------------------------------------------------------------- many
@dataclass
class EncodeOutcome:
    """What :func:`encode_many` did with one input: ``ok`` and the ``report`` of
    :func:`~stretchskin.encoder.api.encode_source`, or ``error`` (one line) and ``code``
    (the exit status the command line gives it)."""
    input: str
    output: str
    ok: bool
    report: dict = field(default_factory=dict)
    error: str | None = None
    code: int = 0


def output_name(path) -> str:
    """``STEM.ssk`` for an input: the file's stem, a folder's name; for a glob or a Sibernetic
    ``position_buffer.txt``, the name of its folder."""
    p = Path(str(path).rstrip("/\\"))
    stem = p.stem
    if any(c in p.name for c in "*?[") or p.name == "position_buffer.txt":
        stem = p.parent.name or "frames"
    return f"{stem}.ssk"


def _failure(inp: str, out: str, exc: BaseException) -> EncodeOutcome:
    if isinstance(exc, StretchSkinError):
        return EncodeOutcome(inp, out, False, error=str(exc), code=exc.code)
    if isinstance(exc, FileExistsError):
        return EncodeOutcome(inp, out, False, error=f"{exc.filename}: already exists; not overwritten", code=EXIT_EXISTS)
    if isinstance(exc, OSError):
        return EncodeOutcome(inp, out, False, error=os_error_message(exc), code=EXIT_IO)
    if isinstance(exc, ModuleNotFoundError):
        return EncodeOutcome(inp, out, False, error=str(exc), code=EXIT_MISSING_DEPENDENCY)
    return EncodeOutcome(inp, out, False, error=f"{type(exc).__name__}: {exc}", code=EXIT_SOFTWARE)


def encode_file(inp: str, out: str, options: dict, conventions: dict, overwrite: bool) -> EncodeOutcome:
    """One task of :func:`encode_many`: open ``inp`` as the command line does, encode it to
    ``out`` atomically; never raises (the outcome names the error)."""
    from ..container.atomic import atomic_output
    from ..ingest import open_input, with_conventions
    from .api import EncodeOptions, encode_source
    try:
        opts = EncodeOptions(**options).check()
        if not any(c in inp for c in "*?[") and not Path(inp).exists():
            raise FileNotFoundError(errno.ENOENT, "cannot read: no such file or folder", inp)
        source = with_conventions(open_input(inp), **conventions)
        with atomic_output(out, overwrite=overwrite) as fh:
            result = encode_source(source, None, opts, progress=False)
            fh.write(result.data)
        report = {k: v for k, v in result.report.items() if k not in ("measured", "predicted")}
        return EncodeOutcome(inp, out, True, report)
    except Exception as exc:                      # the outcome carries it; the other inputs go on
        return _failure(inp, out, exc)


def encode_many(inputs, out_dir, *, client=None, workers: int | None = None, scheduler: str | None = None,
                overwrite: bool = True, progress: bool = False, conventions: dict | None = None,
                **options) -> list[EncodeOutcome]:
    """Encode every input to ``out_dir/STEM.ssk``, one task per input; returns an
    :class:`EncodeOutcome` per input, in input order.

    Parameters
    ----------
    inputs : paths
        What ``stretchskin encode`` reads (.npz, a Sibernetic folder, an OBJ/PLY folder or glob).
        Two inputs with the same output name are an :class:`~stretchskin.errors.InputError`.
    out_dir : path
        An existing folder.
    client : dask.distributed.Client, optional
        Run the tasks on its cluster (the workers must reach the inputs and ``out_dir``).
    workers : int, optional
        Start a ``LocalCluster`` of this many processes (one thread each) for the call.
    scheduler : str, optional
        Join the cluster at this address for the call.
    overwrite : bool
        Replace existing outputs (else such an input fails with code 73).
    progress : bool
        A tqdm bar over the inputs.
    conventions : dict, optional
        ``up``, ``fps``, ``dt`` of :func:`stretchskin.ingest.with_conventions` (the command
        line's ``--up``, ``--fps``, ``--dt``).
    **options
        Fields of :class:`~stretchskin.encoder.api.EncodeOptions`, the same for every input.

    With none of ``client``, ``workers``, ``scheduler`` the inputs are encoded one after another
    in this process (no dask needed).

    Examples
    --------
    >>> import stretchskin
    >>> done = stretchskin.encode_many(["a.npz", "b.npz"], "out", workers=2)    # doctest: +SKIP
    >>> [(o.output, o.ok, o.error) for o in done]                               # doctest: +SKIP
    [('out/a.ssk', True, None), ('out/b.ssk', True, None)]
    """
    from .api import EncodeOptions
    EncodeOptions(**options).check()                    # bad options before any task
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: output directory does not exist")
    inputs = [str(p) for p in inputs]
    outputs = [str(out_dir / output_name(p)) for p in inputs]
    seen = {}
    for inp, out in zip(inputs, outputs):
        if out in seen:
            raise InputError(f"inputs {seen[out]} and {inp} would both be written to {out}")
        seen[out] = inp
    conventions = dict(conventions or {})
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(inputs), unit="input", desc="encode", leave=False)
    try:
        with cluster_client(client=client, workers=workers, scheduler=scheduler) as c:
            if c is None:
                results = []
                for inp, out in zip(inputs, outputs):
                    results.append(encode_file(inp, out, options, conventions, overwrite))
                    if bar is not None:
                        bar.update(1)
                return results
            distributed = require_distributed()
            futures = [c.submit(encode_file, inp, out, options, conventions, overwrite, pure=False)
                       for inp, out in zip(inputs, outputs)]
            index = {f.key: i for i, f in enumerate(futures)}
            results = [None] * len(futures)
            for future in distributed.as_completed(futures):
                i = index[future.key]
                try:
                    results[i] = future.result()
                except Exception as exc:                # the worker died, or the task could not run
                    results[i] = _failure(inputs[i], outputs[i], exc)
                if bar is not None:
                    bar.update(1)
            return results
    finally:
        if bar is not None:
            bar.close()
