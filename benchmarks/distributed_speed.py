"""Past one machine: encoding on dask.distributed, and reading an archive by HTTP ranges.

    python benchmarks/distributed_speed.py [--workers 2] [--frames 20000] [--mb 300] [--parts abc]

(a) **Many inputs.** The shared Sibernetic worm and the three animations of
    ``../shared/data/mesh-animations``, each cut into 4 runs of consecutive frames after its
    frame 0 (each input: frame 0, then its run): 16 inputs,
    encoded by :func:`stretchskin.encode_many` in this process one after another, then on a
    ``LocalCluster`` of ``--workers`` processes (started and warmed up before the clock starts;
    its start is reported apart). Every output is asserted byte-identical to the one-process one.
(b) **One long input.** The real worm ping-ponged to ``--frames`` frames (an uncompressed .npz,
    ``benchmarks/long_archive.py``'s), encoded by ``encode_source`` in a fresh process, then in
    another fresh process block-parallel on a fresh ``LocalCluster`` (``client=``): same bytes
    (asserted), speed-up, peak RSS of the one process, of the client and of each worker.
(c) **Remote random access.** A ``--mb`` MB archive of the worm (``tools/make_remote_archive.py``,
    with the residual layer) served by ``tools/range_server.py`` on 127.0.0.1: the bytes that
    ``stretchskin.open(url)`` and one frame in its middle transfer, against the sizes of the
    parts they need (asserted equal), and the decoded frame against the local decode (asserted).

Measured on this 2-core machine (2026-12-20), ``--workers 2``, with nothing else running (load
average 0.1-1.3); the one-process encode itself already overlaps each block's zstd with the next
block's fit (two threads), and stages 1-3 (rest pose, rig, stretching model) run once, on the
client, before the blocks are shared out, which bounds (b) at (58.9 / (12.6 + 46.3 / 2)) = 1.64x:

(a) 16 inputs, 821 frames: one process 58.4 s, 2 workers 29.4 s: **1.99x** (cluster start 2.7 s
    apart); 16 / 16 outputs byte-identical.
(b) 20,000 frames x 1,421 vertices, 1,256,771-byte archive: one process 58.9 s (stages 1-3
    12.6 s of it), 2 workers (6 ranges) 41.7 s (stages 1-3 12.6 s): **1.41x**; same bytes; peak
    RSS: one process 189 MB; client 189 MB, workers 169 and 165 MB. (On the same machine crowded
    by other jobs, load 2.6-4.1: 1.18x for (a) and 0.83-0.94x for (b).)
(c) 300,003,690 bytes, 38,723 blocks: open + the middle frame transferred 634,400 bytes =
    626,675 before block 0 (header 12, META 1,798, BIND 1,698, BONE 976, SKIN 2,547, STRM with
    the index 619,616, RSDL 28) + 12 (SEND) + 7,713 (the block), in 9 range requests and a HEAD:
    0.21% of the file; open 1.04 s (the first request starts fsspec's HTTP session), the frame
    0.01 s; it equals the local decode.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "benchmarks"))

SLICES = 4
DATASETS = [SHARED / "sibernetic" / "worm-alone-halfres.npz"] + [
    SHARED / "mesh-animations" / f"{n}.npz" for n in ("horse-gallop", "chickenCrossing", "pcow")]


def slice_inputs(folder: Path) -> list[Path]:
    """Each data set cut into :data:`SLICES` runs of consecutive frames, as .npz inputs, each run
    after the data set's frame 0 (the rest pose the benchmark encodes from: a later frame of
    chickenCrossing has faces that Draco merges)."""
    out = []
    for path in DATASETS:
        with np.load(path) as z:
            p, faces = z["positions"], z["faces"]
            extras = {k: z[k] for k in ("dt", "simulation_scale_m", "particle_ids") if k in z.files}
        for k, run in enumerate(np.array_split(np.arange(1, len(p)), SLICES)):
            idx = np.r_[0, run]
            name = folder / f"{path.stem}-{k}.npz"
            np.savez(name, positions=p[idx], faces=faces, **extras)
            out.append(name)
    return out


def part_a(workdir: Path, workers: int) -> list[tuple]:
    from stretchskin import encode_many
    from stretchskin.encoder.parallel import cluster_client
    inputs = slice_inputs(workdir)
    frames = sum(int(np.load(p)["positions"].shape[0]) for p in inputs)
    one, par = workdir / "one", workdir / "par"
    one.mkdir()
    par.mkdir()
    t = time.perf_counter()
    done_one = encode_many(inputs, one)
    t_one = time.perf_counter() - t
    t = time.perf_counter()
    with cluster_client(workers=workers) as client:                           # as --workers starts it
        client.run(lambda: __import__("stretchskin.encoder.api"))          # imports, as this process has them
        t_start = time.perf_counter() - t
        t = time.perf_counter()
        done_par = encode_many(inputs, par, client=client)
        t_par = time.perf_counter() - t
    assert all(o.ok for o in done_one + done_par), [o.error for o in done_one + done_par if not o.ok]
    same = sum((one / Path(o.output).name).read_bytes() == Path(o.output).read_bytes() for o in done_par)
    assert same == len(inputs), f"only {same} of {len(inputs)} outputs byte-identical"
    return [("(a) inputs / frames", f"{len(inputs)} / {frames}"),
            ("(a) one process", f"{t_one:.1f} s"),
            (f"(a) {workers} workers", f"{t_par:.1f} s (cluster start {t_start:.1f} s apart)"),
            ("(a) speed-up", f"{t_one / t_par:.2f}x"),
            ("(a) byte-identical outputs", f"{same} / {len(inputs)}")]


CHILD = textwrap.dedent("""
    import json, resource, sys, time
    from stretchskin.encoder.api import EncodeOptions, encode_source
    from stretchskin.ingest import open_input


    def rss():
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


    def one_process(npz, out):
        t = time.perf_counter()
        r = encode_source(open_input(npz), out, EncodeOptions(), measure=False)
        return {"seconds": time.perf_counter() - t, "rss": rss(), "setup": r.report["prepare_seconds"]}


    def cluster(npz, out, workers):
        from stretchskin.encoder.parallel import cluster_client
        with cluster_client(workers=workers) as client:
            client.run(lambda: __import__("stretchskin.encoder.api"))
            t = time.perf_counter()
            r = encode_source(open_input(npz), out, EncodeOptions(), measure=False, client=client)
            seconds = time.perf_counter() - t
            per_worker = sorted(client.run(rss).values(), reverse=True)
        return {"seconds": seconds, "rss": rss(), "workers_rss": per_worker, "setup": r.report["prepare_seconds"],
                "ranges": r.report["ranges"]}


    if __name__ == "__main__":              # the cluster's processes are spawned: they import this file
        npz, out, workers = sys.argv[1], sys.argv[2], int(sys.argv[3])
        print(json.dumps(one_process(npz, out) if workers == 0 else cluster(npz, out, workers)))
""")



def _child(npz: Path, out: Path, workers: int) -> dict:
    """Run :data:`CHILD` in a fresh process (its own peak RSS), from a file (spawned workers
    import the main module)."""
    script = out.parent / "child.py"
    script.write_text(CHILD)
    run = subprocess.run([sys.executable, str(script), str(npz), str(out), str(workers)], capture_output=True,
                         text=True)
    if run.returncode != 0:
        raise RuntimeError(f"the child encode failed:\n{run.stderr}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def part_b(workdir: Path, frames: int, workers: int) -> list[tuple]:
    from long_archive import write_long_npz
    npz = workdir / f"worm-{frames}.npz"
    write_long_npz(npz, frames)
    one, par = workdir / "long-one.ssk", workdir / "long-par.ssk"
    r1 = _child(npz, one, 0)
    r2 = _child(npz, par, workers)
    assert one.read_bytes() == par.read_bytes(), "block-parallel bytes differ from the one-process encode"
    rss = ", ".join(f"{x:.0f}" for x in r2["workers_rss"])
    return [("(b) frames / archive", f"{frames} x 1421 / {one.stat().st_size:,} bytes"),
            ("(b) one process", f"{r1['seconds']:.1f} s (stages 1-3 {r1['setup']:.1f} s), peak RSS {r1['rss']:.0f} MB"),
            (f"(b) {workers} workers, {r2['ranges']} ranges",
             f"{r2['seconds']:.1f} s (stages 1-3, serial on the client, {r2['setup']:.1f} s), client RSS {r2['rss']:.0f} MB, "
             f"workers {rss} MB"),
            ("(b) speed-up", f"{r1['seconds'] / r2['seconds']:.2f}x"),
            ("(b) same bytes", "yes")]


def part_c(workdir: Path, mb: float) -> list[tuple]:
    import make_remote_archive
    import stretchskin
    from range_server import RangeServer
    s = make_remote_archive.make(workdir / "big.ssk", mb, residual=True)
    local = stretchskin.open(workdir / "big.ssk")
    sizes = local.section_sizes()
    lo, hi = s["middle_block_range"]
    with RangeServer(workdir) as server:
        t = time.perf_counter()
        a = stretchskin.open(server.url("big.ssk"))
        t_open = time.perf_counter() - t
        opened = server.body_bytes
        t = time.perf_counter()
        frame = a.frame(s["middle_frame"])
        t_frame = time.perf_counter() - t
        sent, requests = server.body_bytes, len(server.log)
    assert np.array_equal(frame, local.frame(s["middle_frame"]))
    prefix = s["prefix_bytes"]
    assert sent == prefix + 12 + (hi - lo), (sent, prefix, hi - lo)
    known = sizes.header + sizes.meta + sizes.bind + sizes.bones + sizes.skin + sizes.stream_index
    parts = (f"header {sizes.header} + META {sizes.meta} + BIND {sizes.bind} + BONE {sizes.bones} + "
             f"SKIN {sizes.skin} + STRM {sizes.stream_index:,} + RSDL {prefix - known} = {prefix:,}")
    return [("(c) archive", f"{s['bytes']:,} bytes, {s['blocks']:,} blocks, middle frame {s['middle_frame']:,}"),
            ("(c) open", f"{opened:,} bytes = before block 0 ({parts}) + SEND 12; {t_open:.2f} s"),
            ("(c) + middle frame", f"{sent - opened:,} bytes = its block; {t_frame:.2f} s"),
            ("(c) total", f"{sent:,} bytes in {requests} requests ({requests - 1} ranges + HEAD), "
                          f"{100 * sent / s['bytes']:.2f}% of the file; frame equals the local decode")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--mb", type=float, default=300)
    ap.add_argument("--parts", default="abc", help="which parts to run (a, b, c)")
    ap.add_argument("--workdir", default=None, help="scratch folder (default: a temporary one)")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        tmp = Path(tmp)
        for part in args.parts:
            folder = tmp / part
            folder.mkdir()
            if part == "a":
                rows += part_a(folder, args.workers)
            elif part == "b":
                rows += part_b(folder, args.frames, args.workers)
            elif part == "c":
                rows += part_c(folder, args.mb)
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
