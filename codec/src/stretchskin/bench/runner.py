"""Run a benchmark plan: for every (dataset, method) encode, decode for real, check, measure.

Takes datasets (:class:`stretchskin.bench.datasets.Dataset`) and a sweep function; gives one record
(a dict, see :func:`run_one`) per run, in order, to a callback as each finishes. A method whose
library (of the ``bench`` extra) is missing gives a ``skipped`` record saying which and how to
install it, without trying to run; one that raises gives a
``failed`` record with the error; a decode that breaks its method's promise raises
:class:`~stretchskin.bench.measures.RoundTripError` unless ``keep_going`` is set, in which case it too
is recorded as ``failed``.
"""
from __future__ import annotations

import time
import traceback
from typing import Callable, Iterable

import numpy as np

from . import measures
from .datasets import Dataset
from .methods import Method, MethodUnavailable, sweep
from .methods.base import missing_requirement

MIN_DECODE_SECONDS = 0.25
MAX_DECODE_REPEATS = 5


class DatasetContext:
    """What every run on one dataset shares: the units of the relative measures."""

    def __init__(self, ds: Dataset):
        self.ds = ds
        self.diag = measures.bbox_diagonal(ds.positions[0])
        self.scale = measures.largest_distance(ds.positions[0])


def _base_record(ctx: DatasetContext, method: Method) -> dict:
    ds = ctx.ds
    return {"type": "run", "dataset": ds.name, "frames": ds.frame_count, "vertices": ds.vertex_count,
            "faces": int(len(ds.faces)), "method": method.name, "curve": method.curve,
            "setting": method.setting, "params": {k: v for k, v in method.params.items()},
            "lossless": bool(method.lossless), "bound_rel": method.bound_rel}


def time_decode(method: Method, data: bytes) -> tuple[np.ndarray, float, int]:
    """Decode ``data`` at least once, repeating while it is fast; give (frames, best seconds, reps).

    Every repeat must give the same frames as the first (which the caller checks).
    """
    best, spent, reps, first = float("inf"), 0.0, 0, None
    while reps < MAX_DECODE_REPEATS and (reps == 0 or spent < MIN_DECODE_SECONDS):
        t0 = time.perf_counter()
        out = method.decode(data)
        dt = time.perf_counter() - t0
        best, spent, reps = min(best, dt), spent + dt, reps + 1
        if first is None:
            first = out
        elif not np.array_equal(np.asarray(out), np.asarray(first)):
            raise measures.RoundTripError(f"{method!r}: decode {reps} differs from decode 1")
    return first, best, reps


def run_one(ctx: DatasetContext, method: Method, keep_going: bool = False, decoded_sink: list | None = None) -> dict:
    """Encode, decode, check and measure one method on one dataset; return its record.

    ``decoded_sink``: a list to which ``(decoded frames, encoded bytes)`` are appended once
    checked (for figures).
    """
    rec = _base_record(ctx, method)
    ds = ctx.ds
    where = f"{ds.name} {method!r}"
    missing = missing_requirement(method)
    if missing is not None:
        rec.update(status="skipped", error=missing)
        return rec
    try:
        t0 = time.perf_counter()
        enc = method.encode(ds.positions, ds.faces, **ds.extra)
        rec["encode_s"] = time.perf_counter() - t0
        decoded, dec_s, reps = time_decode(method, enc.data)
        measures.check_round_trip(ds.positions, decoded, enc.check, where)
    except MethodUnavailable as exc:
        rec.update(status="skipped", error=str(exc))
        return rec
    except measures.RoundTripError as exc:
        if not keep_going:
            raise
        rec.update(status="failed", error=f"round trip: {exc}")
        return rec
    except Exception as exc:  # noqa: BLE001 - one failing method must not stop the benchmark
        rec.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                   trace=traceback.format_exc(limit=6))
        return rec
    if decoded_sink is not None:
        decoded_sink.append((decoded, enc.data))
    rec.update(status="ok", check=enc.check.describe(), info=enc.info)
    rec.update(measures.rate_measures(len(enc.data), ds.frame_count, ds.vertex_count))
    rec.update(measures.error_measures(ds.positions, decoded, ds.faces, ctx.diag, ctx.scale))
    rec.update(decode_s=dec_s, decode_reps=reps, decode_fps=ds.frame_count / dec_s if dec_s > 0 else float("inf"))
    return rec


def plan(datasets: Iterable[Dataset], quick: bool = False, only=None,
         sweep_fn: Callable = sweep) -> list[tuple[Dataset, Method]]:
    return [(ds, m) for ds in datasets for m in sweep_fn(ds.positions, ds.faces, quick=quick, only=only)]


def run(pairs, on_record: Callable[[dict], None] | None = None, progress: bool = True,
        keep_going: bool = False) -> list[dict]:
    """Run ``pairs`` of (dataset, method) with a progress bar; give the records."""
    from tqdm import tqdm

    records, contexts = [], {}
    bar = tqdm(pairs, desc="bench", unit="run", disable=not progress, dynamic_ncols=True, leave=False)
    for ds, method in bar:
        ctx = contexts.get(id(ds))
        if ctx is None:
            contexts.clear()   # one dataset at a time: plans are grouped by dataset
            ctx = contexts[id(ds)] = DatasetContext(ds)
        bar.set_postfix_str(f"{ds.name} {method.curve}", refresh=False)
        rec = run_one(ctx, method, keep_going=keep_going)
        records.append(rec)
        if on_record is not None:
            on_record(rec)
    bar.close()
    return records
