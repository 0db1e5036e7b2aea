"""Decode memory: the peak resident memory of decoding one frame of archives with huge blocks.

For each case of ``tools/make_memory_cases.py`` (a 1 GiB FBLK block, a 1 GiB RBLK block,
2^28 frames, a 512 MiB ancillary chunk) and for ``tests/vectors/valid/minimal.ssk`` as the
baseline, runs one subprocess per decoder that opens the file and decodes the case's frame:
Python (``stretchskin.open(path).frame(f)``), C (``bindings/c/build/ssk-decode IN OUT --frames
f:f+1``) and TypeScript (``node bindings/ts/dist/src/cli/ssk-decode.js``, the same arguments).
Each child's peak RSS comes from ``os.wait4`` (its own ``ru_maxrss``); a child whose RSS passes
``--cap-mb`` is killed (reported as such). Every decoded frame is checked against the positions
the case generator computed from the content (within tau_f, spec section 10). Prints and writes
(``--out``) a table: decoder x case, peak MB, peak minus the same decoder's peak on the
baseline, wall seconds, and the goal of specification 1.2 (64 MB above the baseline plus the
rest positions and the frame); and the Python ``open()`` time of the 2^28-frame file (goal 0.5 s).

Run: ``python tools/make_memory_cases.py DIR && python benchmarks/decode_memory.py DIR``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]          # the checkout: the bindings and the minimal vector
MINIMAL = ROOT / "tests" / "vectors" / "valid" / "minimal.ssk"
C_DECODER = ROOT / "bindings" / "c" / "build" / "ssk-decode"
TS_DECODER = ROOT / "bindings" / "ts" / "dist" / "src" / "cli" / "ssk-decode.js"
GOAL_BYTES = 64e6                                    # above the baseline, plus rest positions and the frame
OPEN_GOAL_S = 0.5
# the Python child: times open() and frame(), writes the frame, prints the times as JSON
PY_CHILD = """
import json, sys, time
import stretchskin
t0 = time.perf_counter()
a = stretchskin.open(sys.argv[1])
t1 = time.perf_counter()
a.frame(int(sys.argv[3])).astype("<f4").tofile(sys.argv[2])
print(json.dumps({"open_s": t1 - t0, "frame_s": time.perf_counter() - t1}))
"""


def commands(path: Path, out: Path, frame: int) -> dict[str, list[str]]:
    """Each available decoder's command line for frame ``frame`` of ``path`` into ``out``."""
    cmds = {"python": [sys.executable, "-c", PY_CHILD, str(path), str(out), str(frame)]}
    if C_DECODER.is_file():
        cmds["c"] = [str(C_DECODER), str(path), str(out), "--frames", f"{frame}:{frame + 1}"]
    if TS_DECODER.is_file() and shutil.which("node"):
        cmds["ts"] = ["node", str(TS_DECODER), str(path), str(out), "--frames", f"{frame}:{frame + 1}"]
    return cmds


def _rss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def run(cmd: list[str], cap_mb: float, timeout_s: float, tmp: Path) -> dict:
    """Run ``cmd``; its peak RSS (MB, from its own rusage by ``os.wait4``), wall time, exit
    status and output. It is killed when its RSS passes ``cap_mb`` or it runs past ``timeout_s``."""
    t0 = time.perf_counter()
    with open(tmp / "stdout", "w+") as out, open(tmp / "stderr", "w+") as err:
        p = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        killed = None
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if _rss_kb(p.pid) > cap_mb * 1024:
                killed = f"killed above {cap_mb:g} MB"
            elif time.perf_counter() - t0 > timeout_s:
                killed = f"killed after {timeout_s:g} s"
            if killed:
                p.send_signal(signal.SIGKILL)
                _, status, usage = os.wait4(p.pid, 0)
                break
            time.sleep(0.02)
        p.returncode = os.waitstatus_to_exitcode(status)       # reaped here, not by Popen
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read().strip()
    return {"peak_mb": usage.ru_maxrss / 1024, "wall_s": wall, "rc": p.returncode, "stdout": stdout,
            "stderr": stderr.splitlines()[-1:] if stderr else [], "killed": killed}


def check(out: Path, expected: np.ndarray, tau: float) -> str:
    if not out.is_file() or out.stat().st_size != 4 * expected.size:
        return "no output"
    err = float(np.abs(np.fromfile(out, dtype="<f4").astype(np.float64) - expected.reshape(-1)).max())
    return f"ok ({err:.2g})" if err <= tau else f"FAIL: error {err:.3g} > tau {tau:.3g}"


def cases(folder: Path) -> list[dict]:
    """The baseline, then the generator's cases, each with its expected frame and tau."""
    index = json.loads((folder / "cases.json").read_text())
    minimal = np.fromfile(MINIMAL.with_name("minimal.expected.f32"), dtype="<f4").astype(np.float64)
    lines = (MINIMAL.parents[1] / "manifest.tsv").read_text().splitlines()
    row = next(dict(zip(lines[0].split("\t"), r.split("\t"))) for r in lines[1:] if r.startswith("valid/minimal.ssk\t"))
    out = [{"name": "minimal (baseline)", "path": MINIMAL, "frame": 0, "expected": minimal, "tau": float(row["tau"])}]
    for name, c in index.items():
        expected = np.fromfile(folder / f"{name}.expected.f32", dtype="<f4").astype(np.float64)
        out.append({"name": name, "path": folder / c["file"], "frame": c["frame"], "expected": expected,
                    "tau": c["tau"]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", type=Path, help="the folder tools/make_memory_cases.py wrote")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "decode_memory.md")
    ap.add_argument("--cap-mb", type=float, default=6000, help="kill a decoder whose RSS passes this")
    ap.add_argument("--timeout", type=float, default=600, help="kill a decoder running longer (seconds)")
    ap.add_argument("--decoders", nargs="*", help="python, c, ts (default: those available)")
    args = ap.parse_args(argv)
    if not (args.cases / "cases.json").is_file():
        print(f"decode_memory: {args.cases}/cases.json not found; run tools/make_memory_cases.py {args.cases}",
              file=sys.stderr)
        return 2
    rows, baseline, open_s, failures = [], {}, None, 0
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases(args.cases):
            out = Path(tmp) / "frame.f32"
            goal_extra = case["expected"].nbytes          # float64 [N, 3]: rest positions + frame in float32
            for decoder, cmd in commands(case["path"], out, case["frame"]).items():
                if args.decoders and decoder not in args.decoders:
                    continue
                out.unlink(missing_ok=True)
                r = run(cmd, args.cap_mb, args.timeout, Path(tmp))
                verdict = r["killed"] or (check(out, case["expected"], case["tau"]) if r["rc"] == 0 else
                                          f"exit {r['rc']}: {' '.join(r['stderr'])[:120]}")
                if decoder == "python" and case["name"] == "frames-2e28" and r["rc"] == 0:
                    open_s = json.loads(r["stdout"])["open_s"]
                if case["path"] == MINIMAL:
                    baseline[decoder] = r["peak_mb"]
                above = r["peak_mb"] - baseline.get(decoder, float("nan"))
                goal_mb = (GOAL_BYTES + goal_extra) / 1e6
                met = "-" if case["path"] == MINIMAL else ("yes" if above <= goal_mb else "NO")
                failures += not verdict.startswith("ok") or met == "NO"
                rows.append((decoder, case["name"], r["peak_mb"], above, r["wall_s"], goal_mb, met, verdict))
                print(f"{decoder:7s} {case['name']:20s} peak {r['peak_mb']:9.1f} MB  above baseline {above:9.1f} MB  "
                      f"{r['wall_s']:7.2f} s  goal {met:3s}  {verdict}", flush=True)
    lines = ["# Decode memory", "",
             "Peak RSS of one process that opens the archive and decodes one frame "
             "(`python benchmarks/decode_memory.py`, cases from `tools/make_memory_cases.py`); "
             "'above' is the peak minus the same decoder's peak on `minimal.ssk`; the goal of "
             "specification 1.2 is at most 64 MB above it plus the rest positions and the frame.", "",
             "| decoder | case | peak MB | above baseline MB | wall s | goal MB | goal met | frame |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {d} | {c} | {p:.1f} | {a:.1f} | {w:.2f} | {g:.1f} | {m} | {v} |" for d, c, p, a, w, g, m, v in rows]
    if open_s is not None:
        lines += ["", f"Python `stretchskin.open` of the 2^28-frame file: {open_s:.3f} s "
                      f"(goal {OPEN_GOAL_S} s: {'met' if open_s <= OPEN_GOAL_S else 'NOT met'})."]
        failures += open_s > OPEN_GOAL_S
    env = f"{os.uname().machine}, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}"
    lines += ["", f"Machine: {env}. Written {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
