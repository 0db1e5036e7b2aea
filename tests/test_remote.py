"""Remote random access (``stretchskin.open(url)`` through fsspec, spec section 3's random-access
reader): over a local HTTP server with byte ranges on 127.0.0.1 (tools/range_server.py), a
20 MB archive of the real worm from tools/make_remote_archive.py is opened and one frame in its
middle decoded, fetching exactly everything before block 0, the SEND chunk and that block;
frames equal the local decode; blocks are cached in a bounded LRU; every conformance vector,
and cut-off files, give the same error code remotely as locally. S3 and GCS are not tested
(they are fsspec back-ends the user installs; the reader asks them for the same byte ranges).
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stretchskin
from stretchskin.container import layout
from stretchskin.errors import StretchSkinError, TruncatedError

import make_remote_archive                     # noqa: E402  (tools/, on sys.path from conftest)
from range_server import RangeServer           # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors"
MB = 20


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """(server, folder, summary of the generated archive ``big.ssk``)."""
    folder = tmp_path_factory.mktemp("served")
    summary = make_remote_archive.make(folder / "big.ssk", MB, residual=True)
    with RangeServer(folder) as server:
        yield server, folder, summary


def _gets(server):
    return [(a, b) for method, _, a, b, _ in server.log if method == "GET"]


def test_generator_makes_a_valid_archive_of_many_blocks(served):
    _, folder, s = served
    path = folder / "big.ssk"
    assert abs(path.stat().st_size - MB * 1e6) < 0.01 * MB * 1e6
    assert s["bytes"] == path.stat().st_size and s["blocks"] > 1000 and s["residual"]
    a = stretchskin.open(path)
    assert a.frame_count == s["frames"] == s["blocks"] * make_remote_archive.BLOCK_FRAMES
    assert a.header.block_offsets[s["middle_block"]] == s["middle_block_range"][0]
    # frame f is seed frame f mod SEED_FRAMES: the middle frame decodes as an early one does
    m, seed = s["middle_frame"], make_remote_archive.SEED_FRAMES
    assert np.array_equal(a.frames(m, m + 3), a.frames(m % seed, m % seed + 3))


def test_opening_a_url_and_one_middle_frame_fetch_only_what_they_need(served):
    server, folder, s = served
    server.reset()
    a = stretchskin.open(server.url("big.ssk"))
    size = s["bytes"]
    prefix = s["prefix_bytes"]                      # header, META, BIND, BONE, SKIN, STRM with the index, RSDL
    assert a.bytes_read == server.body_bytes == prefix + layout.CHUNK_OVERHEAD
    lo, hi = s["middle_block_range"]
    frame = a.frame(s["middle_frame"])
    # bodies sent: the chunks before block 0, the 12 bytes of SEND, the middle block; nothing else
    assert server.body_bytes == prefix + layout.CHUNK_OVERHEAD + (hi - lo)
    gets = _gets(server)
    assert all(b <= prefix for a_, b in gets[:-2]) and gets[-2:] == [(size - 12, size), (lo, hi)]
    heads = [e for e in server.log if e[0] == "HEAD"]
    assert len(heads) == 1 and len(gets) <= 9       # HEAD for the size, a request per chunk up to STRM, ...
    assert a._src.requests == len(gets)
    local = stretchskin.open(folder / "big.ssk")
    assert np.array_equal(frame, local.frame(s["middle_frame"]))


def test_remote_frames_equal_the_local_decode_and_blocks_are_cached(served):
    server, folder, s = served
    a = stretchskin.open(server.url("big.ssk"))
    local = stretchskin.open(folder / "big.ssk")
    bf = make_remote_archive.BLOCK_FRAMES
    start = s["middle_frame"] - bf - 5                # three blocks
    assert np.array_equal(a.frames(start, start + 2 * bf + 10), local.frames(start, start + 2 * bf + 10))
    assert np.array_equal(a.frames(start, start + 2 * bf + 10, residual=False),
                          local.frames(start, start + 2 * bf + 10, residual=False))
    assert np.array_equal(a.residuals(start, start + 20), local.residuals(start, start + 20))
    m = a.motion(start, start + 20)
    assert np.array_equal(m.rotations, local.motion(start, start + 20).rotations)
    requests = a._src.requests
    a.frames(start, start + 2 * bf + 10)              # cached: no request
    assert a._src.requests == requests
    assert np.array_equal(a.frame(-1), local.frame(-1))
    assert np.array_equal(a.frame(0), local.frame(0))


def test_the_block_cache_is_bounded(served):
    server, _, s = served
    a = stretchskin.open(server.url("big.ssk"), cache_bytes=1)      # keeps only the block in use
    bf, m = make_remote_archive.BLOCK_FRAMES, s["middle_frame"]
    a.frame(m)
    before = a._src.requests
    a.frame(m + 1)                                   # same block: still there
    assert a._src.requests == before
    a.frame(m + bf)
    a.frame(m)                                       # evicted: fetched again
    assert a._src.requests == before + 2
    assert a._src._cached <= max(len(w) for w in a._src._windows.values())


def test_every_conformance_vector_gives_the_local_result_remotely():
    rows = [line.rstrip("\n").split("\t") for line in open(VECTORS / "manifest.tsv")][1:]

    def outcome(source):
        try:
            a = stretchskin.open(source)
            return 0, [a.frames(group=g) for g in range(len(a.groups))]     # every particle group
        except StretchSkinError as exc:
            return exc.code, None

    with RangeServer(VECTORS) as server:
        for path, _, code, *_ in rows:
            local_code, local_frames = outcome(VECTORS / path)
            remote_code, remote_frames = outcome(server.url(path))
            assert local_code == remote_code == int(code), path
            if local_code == 0:
                assert len(local_frames) == len(remote_frames), path
                assert all(np.array_equal(x, y) for x, y in zip(local_frames, remote_frames)), path
    assert len(rows) > 90


def test_every_cut_of_a_file_is_truncated_remotely(tmp_path):
    data = (VECTORS / "valid" / "residual-split.ssk").read_bytes()
    cuts = sorted(set(np.linspace(1, len(data) - 1, 40).astype(int)) | {12, 20, len(data) - 12, len(data) - 1})
    for n in cuts:
        (tmp_path / f"cut{n}.ssk").write_bytes(data[:n])
    with RangeServer(tmp_path) as server:
        for n in cuts:
            with pytest.raises(TruncatedError):
                stretchskin.open(server.url(f"cut{n}.ssk")).frames()


def test_a_missing_url_and_a_server_without_ranges(served):
    server, folder, _ = served
    with pytest.raises(FileNotFoundError):
        stretchskin.open(server.url("nothing-here.ssk"))
    with RangeServer(folder, ranges=False) as plain:
        with pytest.raises(OSError, match="range requests"):
            stretchskin.open(plain.url("big.ssk"))


def test_the_decoder_loads_fsspec_only_for_a_url_and_never_the_encoder(served):
    server, folder, _ = served
    code = (
        "import sys, stretchskin\n"
        f"a = stretchskin.open({str(folder / 'big.ssk')!r}); a.frame(5)\n"
        "assert 'fsspec' not in sys.modules\n"
        f"b = stretchskin.open({server.url('big.ssk')!r}); b.frame(5)\n"
        "assert 'fsspec' in sys.modules\n"
        "assert not [m for m in sys.modules if m.startswith('stretchskin.encoder')], 'encoder imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_the_command_line_reads_a_url(served, tmp_path, capsys):
    from stretchskin.cli import main
    server, folder, s = served
    m = s["middle_frame"]
    assert main(["decode", server.url("big.ssk"), str(tmp_path / "f.npz"), "--frames", f"{m}:{m + 4}"]) == 0
    with np.load(tmp_path / "f.npz") as got:
        assert np.array_equal(got["positions"], stretchskin.open(folder / "big.ssk").frames(m, m + 4))
    assert main(["decode", server.url("none.ssk"), str(tmp_path / "g.npz")]) == 74
    assert "no such file at this URL" in capsys.readouterr().err


def test_without_fsspec_a_url_says_which_extra_in_one_line(served, monkeypatch, capsys):
    from stretchskin.cli import main
    server, _, _ = served
    monkeypatch.setitem(sys.modules, "fsspec", None)               # as if the scale extra were not installed
    with pytest.raises(ModuleNotFoundError, match=r"stretchskin\[scale\]"):
        stretchskin.open(server.url("big.ssk"))
    assert main(["decode", server.url("big.ssk"), "/nonexistent/x.npz"]) == 69
    err = capsys.readouterr().err.strip().splitlines()
    assert "stretchskin[scale]" in err[-1]


def test_a_fault_before_block_0_is_reported_as_the_whole_file_reports_it(tmp_path):
    """Spec section 3, random-access rule 3: the interior group's Kind set to 3 with its Weights
    left in is CORRUPT at open (step 7 of PGRP), but the blocks then hold a PBLK too many, which
    steps 1-6 over the whole file find first (CHUNK_ORDER); a URL gives that code too."""
    import make_vectors as mv
    base = (VECTORS / "valid" / "groups.ssk").read_bytes()
    data = mv.pgrp_edit(base, 1, lambda p: p.__setitem__(0, 3))
    (tmp_path / "two-faults.ssk").write_bytes(data)
    with pytest.raises(StretchSkinError) as local:
        stretchskin.open(data)
    with RangeServer(tmp_path) as server, pytest.raises(StretchSkinError) as remote:
        stretchskin.open(server.url("two-faults.ssk"))
    assert local.value.code == remote.value.code == 9
