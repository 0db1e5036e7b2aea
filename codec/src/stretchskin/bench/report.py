"""Everything the benchmark writes, drawn from the records alone.

* :func:`format_line` / :func:`header_line` - one fixed-width line per run;
* :func:`environment` - the environment record (git commit, library versions, CPU) that opens
  every JSON Lines file; :class:`JsonlWriter` appends records as runs finish;
* :func:`read_jsonl` - records back from a file;
* :func:`plot` - rate-distortion PNGs (error vs bits per frame per vertex, log axes, one curve
  per method), one file per dataset;
* :func:`pareto`, :func:`markdown` - the Pareto fronts of every dataset (against RMSE, the
  largest coordinate error, KG and STED) and the "who is ahead at which error" tables, as
  Markdown;
* :func:`bounds_rows`, :func:`bounds_table`, :func:`bounds_overview` - the methods that bound
  every coordinate, side by side at each bound (records with ``bound_rel``).
"""
from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

from . import BENCH_EXTRA

HERE = Path(__file__).resolve().parent
LIBRARIES = ("stretchskin", "numpy", "scipy", "zstandard", "DracoPy", "fpzip", "zfpy", "pysz",
             "msgpack", "trimesh", "matplotlib", "tqdm")

# --- the fixed-width line ---------------------------------------------------------------------

_COLS = [("dataset", 18, "s"), ("method", 22, "s"), ("setting", 32, "s"), ("bytes", 10, "d"),
         ("ratio", 8, ".2f"), ("bpfv", 8, ".3f"), ("rmse/diag", 9, ".2e"), ("max/diag", 9, ".2e"),
         ("maxc/diag", 9, ".2e"), ("KG", 8, ".3g"), ("STED", 9, ".2e"), ("enc s", 7, ".2f"),
         ("dec fps", 9, ".0f")]


def header_line() -> str:
    return " ".join(f"{name:>{w}}" if fmt != "s" else f"{name:<{w}}" for name, w, fmt in _COLS)


def _cut(text: str, width: int) -> str:
    return text if len(text) <= width else text[:width - 1] + "~"


def format_line(rec: dict) -> str:
    head = [_cut(rec["dataset"], 18), _cut(rec["curve"], 22), _cut(rec["setting"], 32)]
    out = " ".join(f"{v:<{w}}" for v, (_, w, _) in zip(head, _COLS))
    if rec.get("status") != "ok":
        return f"{out} {rec.get('status', '?').upper()}: {rec.get('error', '')}"
    vals = [rec["bytes"], rec["ratio"], rec["bpfv"], rec["rmse_rel"], rec["max_rel"],
            rec.get("max_abs_rel", float("nan")), rec["kg"], rec["sted"], rec["encode_s"], rec["decode_fps"]]
    return out + " " + " ".join(f"{v:>{w}{fmt}}" for v, (_, w, fmt) in zip(vals, _COLS[3:]))


# --- environment and JSON Lines ---------------------------------------------------------------

def _git(*args) -> str:
    """``git args`` in this package's folder, or "" where that fails."""
    try:
        return subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _source_commit() -> tuple[str | None, bool | None]:
    """(commit, uncommitted changes) of the checkout this code runs from, or (None, None) when
    it is an installed copy: a wheel inside some other git work tree (a venv in a checkout)
    must not report that tree's commit, so the commit counts only if git tracks this file."""
    if not _git("ls-files", "--error-unmatch", Path(__file__).name):
        return None, None
    return _git("rev-parse", "HEAD") or None, bool(_git("status", "--porcelain"))


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment(argv=None, quick: bool = False) -> dict:
    versions = {}
    for lib in LIBRARIES:
        try:
            versions[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            versions[lib] = None
    commit, dirty = _source_commit()
    return {"type": "env", "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "git_commit": commit, "git_dirty": dirty,
            "python": sys.version.split()[0], "platform": platform.platform(), "cpu": _cpu(),
            "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "libraries": versions, "argv": list(argv or sys.argv),
            "quick": quick}


def _clean(value):
    """JSON cannot hold inf/NaN: write them as strings so the file stays standard JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item"):          # numpy scalars
        return _clean(value.item())
    return value


class JsonlWriter:
    """Append records to ``path`` as they come, flushed, so a cut-short run keeps its results."""

    def __init__(self, path: Path, env: dict):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", encoding="utf-8")
        self.write(env)

    def write(self, rec: dict) -> None:
        self._fh.write(json.dumps(_clean(rec), sort_keys=True) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def read_jsonl(path) -> tuple[list[dict], list[dict]]:
    """(environment records, run records) of a JSON Lines file."""
    envs, runs = [], []
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not JSON ({exc})") from None
            if rec.get("type") == "env":
                envs.append(rec)
            elif rec.get("type", "run") == "run":
                runs.append(rec)
            elif rec.get("type") == "done" and envs:
                envs[-1] = {**envs[-1], "done": rec}
    return envs, runs


# --- Pareto fronts and tables -------------------------------------------------------------------

ERRORS = {"rmse_rel": "RMSE / bbox diagonal", "max_abs_rel": "max coordinate error / bbox diagonal",
          "max_rel": "max vertex error (Euclidean) / bbox diagonal", "kg": "KG error (%)", "sted": "STED"}


def ok_runs(runs, dataset=None):
    return [r for r in runs if r.get("status") == "ok" and (dataset is None or r["dataset"] == dataset)]


def pareto(runs, error: str = "rmse_rel") -> list[dict]:
    """Runs no other run beats on both bits per frame per vertex and ``error``, by bpfv."""
    pts = sorted(runs, key=lambda r: (r["bpfv"], r[error]))
    front, best = [], float("inf")
    for r in pts:
        if r[error] < best:
            front.append(r)
            best = r[error]
    return front


def datasets_of(runs) -> list[str]:
    seen = []
    for r in runs:
        if r["dataset"] not in seen:
            seen.append(r["dataset"])
    return seen


def _fmt(v, spec):
    return format(v, spec) if isinstance(v, (int, float)) else str(v)


def _measured(runs, error: str):
    """The runs that have ``error`` (records written before a measure was added lack it)."""
    return [r for r in runs if isinstance(r.get(error), (int, float))]


def pareto_table(runs, dataset: str, error: str = "rmse_rel") -> str:
    rows = ["| method | setting | bytes | ratio | bpfv | RMSE/diag | max coord/diag | max vertex/diag | KG | STED "
            "| enc s | dec fps |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in pareto(_measured(ok_runs(runs, dataset), error), error):
        rows.append(f"| {r['curve']} | {r['setting']} | {r['bytes']} | {r['ratio']:.1f} | {r['bpfv']:.3f} | "
                    f"{r['rmse_rel']:.2e} | {_fmt(r.get('max_abs_rel', '-'), '.2e')} | {r['max_rel']:.2e} | "
                    f"{r['kg']:.3g} | {r['sted']:.2e} | {r['encode_s']:.2f} | {_fmt(r['decode_fps'], '.0f')} |")
    return "\n".join(rows)


LEVELS = {"rmse_rel": (3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 0.0),
          "max_rel": (1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4, 0.0),
          "max_abs_rel": (1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 0.0),
          "kg": (10.0, 3.0, 1.0, 0.5, 0.3, 0.1, 0.03, 0.0)}


def leader_table(runs, dataset: str, error: str = "rmse_rel", levels=None) -> str:
    """For each error level: the smallest stream of any method, and of stretchskin, at or below it."""
    rs = _measured(ok_runs(runs, dataset), error)
    levels = LEVELS[error] if levels is None else levels
    rows = [f"| {ERRORS[error]} at most | best method (bpfv) | best other than stretchskin (bpfv) | "
            "best stretchskin (bpfv) | stretchskin ahead? |", "|---:|---|---|---|---|"]

    def best(pred):
        cand = [r for r in rs if pred(r)]
        return min(cand, key=lambda r: r["bpfv"]) if cand else None

    for lev in levels:
        fits = (lambda r, lev=lev: r[error] <= lev)
        b = best(fits)
        o = best(lambda r: fits(r) and r["method"] != "stretchskin")
        s = best(lambda r: fits(r) and r["method"] == "stretchskin")
        cell = (lambda r: f"{r['curve']} {r['setting']} ({r['bpfv']:.3g})" if r else "none")
        ahead = "no: no setting gets this low" if s is None else ("yes" if o is None or s["bpfv"] < o["bpfv"] else
                                        f"no ({s['bpfv'] / o['bpfv']:.2f}x the bits)")
        rows.append(f"| {lev:g} | {cell(b)} | {cell(o)} | {cell(s)} | {ahead} |")
    return "\n".join(rows)


# --- the bounded methods side by side -----------------------------------------------------------

BOUND_CURVES = ("stretchskin-bound", "sz3", "zfp", "quant-delta-bound")
"""The curves that promise every coordinate within ``bound_rel x diagonal``: stretchskin with its
residual layer first, then the baselines."""


def bounds_rows(runs, dataset: str) -> list[dict]:
    """One row per bound (largest first) at which ``dataset`` has a ``stretchskin-bound`` record
    (of any status: a failed one leaves its cell empty), or, without any, at which one of
    :data:`BOUND_CURVES` ran (a baseline's extra tolerances get no row of their own).

    Each row: ``bound`` (x diagonal), ``bpfv`` {curve: bits per frame per vertex} of the curves
    that ran, ``best_baseline`` (the smallest baseline's curve, or None), ``ratio`` (stretchskin's
    bpfv / that baseline's, or None when either is missing) and ``worst`` (the largest
    achieved per-coordinate error / bound over the row's runs: at most 1 when every run kept it).
    """
    rs = [r for r in ok_runs(runs, dataset) if r.get("bound_rel") and r["curve"] in BOUND_CURVES]
    own = {r["bound_rel"] for r in runs if r.get("dataset") == dataset and r.get("curve") == BOUND_CURVES[0]
           and r.get("bound_rel")}
    rows = []
    for b in sorted(own or {r["bound_rel"] for r in rs}, reverse=True):
        at = {r["curve"]: r for r in rs if r["bound_rel"] == b}
        bpfv = {c: at[c]["bpfv"] for c in BOUND_CURVES if c in at}
        base = [c for c in BOUND_CURVES[1:] if c in bpfv]
        best = min(base, key=lambda c: bpfv[c]) if base else None
        ss = bpfv.get(BOUND_CURVES[0])
        ratio = ss / bpfv[best] if ss is not None and best is not None and bpfv[best] > 0 else None
        worst = max((r["max_abs_rel"] / b for r in at.values() if "max_abs_rel" in r), default=None)
        rows.append({"bound": b, "bpfv": bpfv, "best_baseline": best, "ratio": ratio, "worst": worst})
    return rows


def bounds_table(runs, dataset: str) -> str:
    """Markdown: bpfv of every bounded method at each bound, and stretchskin / the best baseline."""
    rows = bounds_rows(runs, dataset)
    if not rows:
        return "No bounded runs."
    out = ["| bound / diag | " + " | ".join(BOUND_CURVES) + " | best baseline | stretchskin / best | "
           "max coord error / bound |", "|---:|" + "---:|" * len(BOUND_CURVES) + "---|---:|---:|"]
    for row in rows:
        cells = [f"{row['bpfv'][c]:.3g}" if c in row["bpfv"] else "-" for c in BOUND_CURVES]
        ratio = f"{row['ratio']:.2f}" if row["ratio"] is not None else "-"
        worst = "-" if row["worst"] is None else (f"{math.floor(row['worst'] * 1e4 + 1e-6) / 1e4:.4f}" if row["worst"] <= 1
                                                  else f"{row['worst']:.6f} (broken)")
        out.append(f"| {row['bound']:g} | " + " | ".join(cells) + f" | {row['best_baseline'] or '-'} | {ratio} | "
                   f"{worst} |")
    return "\n".join(out)


def bounds_overview(runs) -> str:
    """Markdown: stretchskin-bound / the best baseline, one row per dataset, one column per bound."""
    table = {ds: {row["bound"]: row for row in bounds_rows(runs, ds)} for ds in datasets_of(runs)}
    table = {ds: rows for ds, rows in table.items() if rows}
    if not table:
        return "No bounded runs."
    bounds = sorted({b for rows in table.values() for b in rows}, reverse=True)
    out = ["| dataset | " + " | ".join(f"{b:g}" for b in bounds) + " |", "|---|" + "---:|" * len(bounds)]
    for ds, rows in table.items():
        cells = []
        for b in bounds:
            row = rows.get(b)
            if row is None or row["ratio"] is None:
                cells.append("-")
            else:
                cells.append(f"{row['ratio']:.2f} ({row['bpfv'][BOUND_CURVES[0]]:.3g} / "
                             f"{row['bpfv'][row['best_baseline']]:.3g})")
        out.append(f"| {ds} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def failures_table(runs) -> str:
    bad = [r for r in runs if r.get("status") != "ok"]
    if not bad:
        return "Every run decoded and passed its round-trip check."
    rows = ["| dataset | method | setting | status | reason |", "|---|---|---|---|---|"]
    for r in bad:
        rows.append(f"| {r['dataset']} | {r['curve']} | {r['setting']} | {r['status']} | "
                    f"{str(r.get('error', '')).splitlines()[0][:160]} |")
    return "\n".join(rows)


def markdown(runs, envs=(), plots: dict | None = None) -> str:
    out = ["# stretchskin rate-distortion results", ""]
    if envs:
        e = envs[-1]
        libs = ", ".join(f"{k} {v}" for k, v in e.get("libraries", {}).items() if v)
        load = e.get("load_average")
        load = f", load average {load[0]:.1f} at the start" if load else ""
        out += [f"Run {e.get('time_utc')} on {e.get('cpu')} ({e.get('cpu_count')} CPUs{load}), commit "
                f"`{(e.get('git_commit') or '?')[:12]}`{' (+ uncommitted changes)' if e.get('git_dirty') else ''}"
                f"{', quick mode' if e.get('quick') else ''}"
                f"{'; the whole run took %.0f s' % e['done']['wall_s'] if e.get('done') else ''}; {libs}.", ""]
    if any(r.get("bound_rel") for r in ok_runs(runs)):
        out += ["Every coordinate within the bound (x the first frame's bbox diagonal, columns): bits of "
                "stretchskin with its residual / bits of the best of SZ3, zfp and quantization + delta at "
                "the same bound (bpfv in brackets):", "", bounds_overview(runs), ""]
    for ds in datasets_of(runs):
        rs = ok_runs(runs, ds)
        if not rs:
            continue
        r0 = rs[0]
        out += [f"## {ds}", "", f"{r0['frames']} frames x {r0['vertices']} vertices, {r0['faces']} triangles; "
                f"raw float32 {r0['raw_bytes']} bytes; bbox diagonal {r0['diag']:.4g}.", ""]
        if plots and ds in plots:
            out += [f"![rate-distortion, {ds}]({plots[ds]})", ""]
        out += ["Every coordinate within the bound x the diagonal: bits per frame per vertex of each method "
                "that promises it, and stretchskin (with its residual) / the best baseline:", "",
                bounds_table(runs, ds), ""]
        for err in PARETO_ERRORS:
            out += [f"Pareto front (bits per frame per vertex vs {ERRORS[err]}):", "",
                    pareto_table(runs, ds, err), ""]
        for err in ("rmse_rel", "max_abs_rel", "kg"):
            out += [f"Smallest stream at each level of {ERRORS[err]}:", "", leader_table(runs, ds, err), ""]
    out += ["## Runs that did not complete", "", failures_table(runs), ""]
    return "\n".join(out)


# --- plots ------------------------------------------------------------------------------------

_SS_COLOURS = ("#ff7f0e", "#e377c2", "#a50026", "#f4a582", "#8c2d04", "#fdae61")
_BASE_COLOURS = ("#1f77b4", "#2ca02c", "#9467bd", "#17becf", "#7f7f7f", "#bcbd22", "#08306b", "#006d2c")


def _style(curve: str, index: int):
    """stretchskin curves in warm colours and thick lines (the bounded archive in red, with stars),
    every baseline in cool colours."""
    if curve == BOUND_CURVES[0]:
        return {"color": "#d62728", "marker": "*", "linewidth": 2.8, "markersize": 10, "zorder": 5}
    if curve.startswith("stretchskin"):
        return {"color": _SS_COLOURS[index % len(_SS_COLOURS)], "marker": "o", "linewidth": 2.2, "markersize": 5}
    return {"color": _BASE_COLOURS[index % len(_BASE_COLOURS)], "marker": "s^vD<>ph*"[index % 9], "linewidth": 1.2,
            "markersize": 4, "alpha": 0.9}


class PlottingUnavailable(RuntimeError):
    """matplotlib, of the ``bench`` extra, is not installed."""


def require_plotting():
    """matplotlib set to draw files (Agg), or :class:`PlottingUnavailable` naming the extra."""
    try:
        import matplotlib
    except ImportError as exc:
        raise PlottingUnavailable(f"plots need matplotlib: `{BENCH_EXTRA}`") from exc
    matplotlib.use("Agg")
    return matplotlib


PARETO_ERRORS = ("rmse_rel", "max_abs_rel", "kg", "sted")


def plot(runs, out_dir, errors=("rmse_rel", "max_abs_rel", "max_rel", "kg", "sted")) -> dict:
    """One PNG per dataset (a panel per error measure, and one for the legend); gives
    {dataset: file name}."""
    require_plotting()
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {}
    for ds in datasets_of(runs):
        rs = ok_runs(runs, ds)
        if not rs:
            continue
        curves = []
        for r in rs:
            if r["curve"] not in curves:
                curves.append(r["curve"])
        lossy = [c for c in curves if not all(r["lossless"] for r in rs if r["curve"] == c)]
        other = [c for c in curves if c not in lossy]
        ss_index = {c: i for i, c in enumerate(c for c in lossy if c.startswith("stretchskin") and c != BOUND_CURVES[0])}
        ss_index[BOUND_CURVES[0]] = 0
        base_index = {c: i for i, c in enumerate(c for c in lossy if not c.startswith("stretchskin"))}
        ncols = (len(errors) + 2) // 2
        fig, axes = plt.subplots(2, ncols, figsize=(6.2 * ncols, 10))
        for ax, err in zip(axes.flat, errors):
            for c in lossy:
                pts = [r for r in _measured(rs, err) if r["curve"] == c and r[err] > 0]
                if not pts:
                    continue
                st = _style(c, ss_index[c] if c in ss_index else base_index[c])
                front = pareto(pts, err)
                ax.plot([r["bpfv"] for r in front], [r[err] for r in front], label=c, **st)
                rest = [r for r in pts if r not in front]
                if rest:
                    ax.scatter([r["bpfv"] for r in rest], [r[err] for r in rest], s=12, color=st["color"],
                               alpha=0.45, marker=st["marker"])
            for i, c in enumerate(other):
                b = min(r["bpfv"] for r in rs if r["curve"] == c)
                ax.axvline(b, linestyle=":", color="0.4" if i % 2 else "0.6", linewidth=1)
                ax.annotate(f"{c} (lossless)", (b, 0.02), xycoords=("data", "axes fraction"), rotation=90,
                            fontsize=7, color="0.3", ha="right", va="bottom")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("bits per frame per vertex (all-inclusive)")
            ax.set_ylabel(ERRORS[err])
            ax.grid(True, which="both", alpha=0.25)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        for ax in list(axes.flat)[len(errors):]:
            ax.axis("off")
        legend_ax = axes.flat[len(errors)] if len(errors) < axes.size else axes.flat[0]
        legend_ax.legend(handles, labels, fontsize=8, loc="center" if legend_ax is not axes.flat[0] else "best",
                         ncol=2, title="curves (warm: stretchskin)")
        r0 = rs[0]
        fig.suptitle(f"{ds}: {r0['frames']} frames x {r0['vertices']} vertices "
                     "(lines: each method's Pareto front; dots: its other settings)")
        fig.tight_layout()
        name = f"rd-{ds}.png"
        fig.savefig(out_dir / name, dpi=80)
        plt.close(fig)
        files[ds] = name
    return files


def write_reports(jsonl: Path, out_dir: Path, readme: Path | None = None) -> dict:
    """Plots + ``summary.md`` in ``out_dir`` from ``jsonl`` alone; optionally into ``readme``."""
    envs, runs = read_jsonl(jsonl)
    files = plot(runs, out_dir)
    text = markdown(runs, envs, files)
    (Path(out_dir) / "summary.md").write_text(text, encoding="utf-8")
    if readme is not None:
        update_readme(Path(readme), text, Path(out_dir))
    return files


BEGIN, END = "<!-- results:begin (generated by `stretchskin bench`; edits here are overwritten) -->", \
    "<!-- results:end -->"


def update_readme(readme: Path, summary: str, out_dir: Path) -> None:
    """Replace the text between the result markers of ``readme`` with ``summary``."""
    rel = os.path.relpath(out_dir, readme.parent)
    body = summary.replace("](rd-", f"]({rel}/rd-").split("\n", 2)[2]   # drop the title line
    body = "\n".join("#" + line if line.startswith("## ") else line for line in body.split("\n"))
    text = readme.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        raise ValueError(f"{readme}: no result markers ({BEGIN} ... {END})")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(head + BEGIN + "\n" + body.strip() + "\n" + END + tail, encoding="utf-8")
