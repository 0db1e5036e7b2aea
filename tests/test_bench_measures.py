"""The benchmark's measures against hand-computed cases, its round-trip check, and a smoke run."""
from __future__ import annotations

import dataclasses
import sys
import json
import math
from pathlib import Path

import numpy as np
import pytest
import zstandard

from stretchskin.bench import datasets, measures, report, runner
from stretchskin.bench.measures import Check, RoundTripError, check_round_trip
from stretchskin.bench.methods import (PCA, SZ3, DracoFrames, Fpzip, QuantDeltaBound, QuantDeltaZstd,
                                       RawFloat32, StretchSkin, StretchSkinBound, ZstdFloat32, Zfp)

ROOT = Path(__file__).resolve().parents[1]

SIBERNETIC = ROOT.parent / "shared" / "data" / "sibernetic" / "worm-alone-halfres.npz"

# a unit right-angled tetrahedron's four triangles
TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
TET_F = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], dtype=np.int32)


def _frames(*frames):
    return np.stack([np.asarray(f, dtype=np.float32) for f in frames])


# --- RMSE, max, KG ------------------------------------------------------------------------------

def test_rmse_max_kg_of_a_known_offset():
    a = _frames(TET_V, TET_V + [0, 0, 2])           # 2 frames, 4 vertices
    off = np.array([3.0, 4.0, 0.0], dtype=np.float32)  # |offset| = 5
    b = a + off
    assert measures.rmse(a, b) == pytest.approx(5.0)
    assert measures.max_error(a, b) == pytest.approx(5.0)
    # KG = 100 * ||A - B||_F / ||A - per-frame centroid||_F. The tetrahedron's centroid is
    # (0.25, 0.25, 0.25); per axis the deviations are one 0.75 and three -0.25, so each frame
    # has 3 * (0.75^2 + 3 * 0.25^2) = 2.25 of centred squared norm; ||A - B||^2 = 8 * 25.
    centred_sq_per_frame = 3 * (0.75 ** 2 + 3 * 0.25 ** 2)
    expected_kg = 100 * math.sqrt(8 * 25.0) / math.sqrt(2 * centred_sq_per_frame)
    assert measures.kg_error(a, b) == pytest.approx(expected_kg)


def test_max_error_is_the_largest_single_vertex():
    a = _frames(TET_V, TET_V)
    b = a.copy()
    b[1, 2] += [0, 0, 0.5]
    assert measures.max_error(a, b) == pytest.approx(0.5)
    assert measures.rmse(a, b) == pytest.approx(math.sqrt(0.25 / 8))


def test_max_abs_is_the_largest_single_coordinate():
    a = _frames(TET_V, TET_V)
    b = a.copy()
    b[0, 1] += [0.3, -0.4, 0.0]                       # Euclidean 0.5, largest coordinate 0.4
    b[1, 3, 2] -= 0.45
    assert measures.max_abs(a, b) == pytest.approx(0.45)
    m = measures.error_measures(a, b, TET_F, diag=2.0)
    assert m["max_abs"] == pytest.approx(0.45) and m["max_abs_rel"] == pytest.approx(0.225)
    assert m["max_err"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="shapes differ"):
        measures.max_abs(a, b[:1])


def test_rate_measures():
    r = measures.rate_measures(1500, frames=10, vertices=100)
    assert r["raw_bytes"] == 12000
    assert r["ratio"] == pytest.approx(8.0)
    assert r["bpfv"] == pytest.approx(12.0)   # 1500 * 8 bits / 1000 vertex-frames


def test_largest_distance_and_diagonal():
    assert measures.largest_distance(TET_V) == pytest.approx(math.sqrt(2))
    assert measures.bbox_diagonal(TET_V) == pytest.approx(math.sqrt(3))


# --- STED -----------------------------------------------------------------------------------------

def test_sted_of_a_uniform_scaling_is_zero():
    a = _frames(TET_V, TET_V, TET_V)               # a static mesh
    b = a * 1.7                                    # every edge x1.7, no speed anywhere
    s = measures.sted(a, b, TET_F)
    assert s["sted_s"] == pytest.approx(0.0, abs=1e-12)
    assert s["sted_t"] == pytest.approx(0.0, abs=1e-12)
    assert s["sted"] == pytest.approx(0.0, abs=1e-12)


def test_sted_spatial_of_one_lengthened_edge():
    # equilateral triangle of side 1; the distorted one has the edge (0, 1) 10% longer, the others kept
    h = math.sqrt(3) / 2
    a = _frames([[0, 0, 0], [1, 0, 0], [0.5, h, 0]])
    c = math.sqrt(1 - 0.55 ** 2)
    b = _frames([[0, 0, 0], [1.1, 0, 0], [0.55, c, 0]])
    faces = np.array([[0, 1, 2]])
    # vertices 0 and 1 see relative differences {0.1, 0} with equal weights: std 0.05;
    # vertex 2 sees {0, 0}: std 0. Mean over the 3 vertices and 1 frame: 0.1 / 3.
    assert measures.sted_spatial(a, b, faces) == pytest.approx(0.1 / 3, rel=1e-5)


def test_sted_temporal_by_hand():
    # one vertex (a degenerate "mesh"), positions along x in units of L = 1 (second point fixes L)
    dt = measures.STED_FRAME_DISTANCE
    xs = np.array([0.0, 0.001, 0.002, 0.003])            # original: constant speed 0.001 per frame
    ys = np.array([0.0, 0.001, 0.003, 0.003])            # distorted: steps 0.001, 0.002, 0
    a = np.zeros((4, 1, 3)); a[:, 0, 0] = xs
    b = np.zeros((4, 1, 3)); b[:, 0, 0] = ys
    t = math.sqrt(dt ** 2 + 0.001 ** 2)                  # every original temporal edge
    td = np.array([0.0, math.sqrt(dt ** 2 + 0.002 ** 2) / t - 1, dt / t - 1])
    # window of 5 centred on each of the 3 temporal edges covers all 3; equal weights
    expected = float(np.std(td))
    got = measures.sted_temporal(a, b, scale=1.0)
    assert got == pytest.approx(expected, rel=1e-9)
    combined = measures.sted(a, b, np.zeros((0, 3), np.int32), scale=1.0)
    assert combined["sted"] == pytest.approx(measures.STED_TEMPORAL_WEIGHT * expected, rel=1e-9)


def test_sted_grows_with_noise():
    rng = np.random.default_rng(1)
    a = _frames(TET_V, TET_V + 0.1, TET_V + 0.2)
    small = measures.sted(a, a + rng.normal(0, 1e-3, a.shape), TET_F)["sted"]
    large = measures.sted(a, a + rng.normal(0, 1e-2, a.shape), TET_F)["sted"]
    assert 0 < small < large


# --- the round-trip check -----------------------------------------------------------------------

def test_check_exact_catches_one_flipped_bit():
    a = _frames(TET_V, TET_V)
    b = a.copy()
    check_round_trip(a, b, Check("exact"))
    b.view(np.uint32)[1, 3, 2] ^= 1                      # one ulp
    with pytest.raises(RoundTripError, match="frame 1, vertex 3"):
        check_round_trip(a, b, Check("exact"))


def test_check_bound_and_digest_and_shape():
    a = _frames(TET_V, TET_V)
    with pytest.raises(RoundTripError, match="exceeds"):
        check_round_trip(a, a + np.float32(0.02), Check("max_abs", 0.01))
    check_round_trip(a, a + np.float32(0.005), Check("max_abs", 0.01))
    with pytest.raises(RoundTripError, match="reconstruction"):
        check_round_trip(a, a + np.float32(1e-6), Check("digest", expected=measures.digest(a)))
    with pytest.raises(RoundTripError, match="shape"):
        check_round_trip(a, a[:1], Check("exact"))
    with pytest.raises(RoundTripError, match="not finite"):
        bad = a.copy(); bad[0, 0, 0] = np.nan
        check_round_trip(a, bad, Check("max_abs", 1.0))
    with pytest.raises(RoundTripError, match="independent"):
        check_round_trip(a, a + np.float32(0.1), Check("reference", reference=a.astype(np.float64),
                                                       frame_tolerance=np.array([1e-3, 1e-3])))


def _small_slice(frames=6):
    if not SIBERNETIC.is_file():
        pytest.skip(f"shared data not found: {SIBERNETIC}")
    return dataclasses.replace(datasets.load(SIBERNETIC, frames=frames), name="worm-slice")


def _methods():
    """One setting of every method: those of the bench extra too (the set-up installs it; a
    missing library fails here, with the message that names it)."""
    return [RawFloat32(), ZstdFloat32(3), QuantDeltaZstd(12), DracoFrames(12, "perm"), DracoFrames(10, "preserve"),
            PCA(2), Fpzip(), SZ3(0.05), Zfp(0.05), StretchSkin("fitted", 8),
            QuantDeltaBound(0.2), StretchSkinBound(0.2)]   # 0.2: about 1e-3 of the worm's diagonal


@pytest.mark.parametrize("method", _methods(), ids=repr)
def test_every_method_round_trips_and_a_corrupted_decode_is_caught(method, monkeypatch):
    ds = _small_slice()
    rec = runner.run_one(runner.DatasetContext(ds), method)
    assert rec["status"] == "ok", rec.get("error")
    assert rec["bytes"] > 0 and rec["rmse"] >= 0
    if method.lossless:
        assert rec["rmse"] == 0.0
    real_decode = method.decode

    def corrupted(data):
        out = real_decode(data).copy()
        out[len(out) // 2, 7, 1] += np.float32(0.25 * ds.positions.std())
        return out

    monkeypatch.setattr(method, "decode", corrupted)
    with pytest.raises(RoundTripError):
        runner.run_one(runner.DatasetContext(ds), method)
    rec = runner.run_one(runner.DatasetContext(ds), method, keep_going=True)
    assert rec["status"] == "failed" and rec["error"].startswith("round trip")


def test_corrupted_bytes_fail_cleanly_or_are_caught():
    ds = _small_slice()
    methods = [ZstdFloat32(3), QuantDeltaZstd(12), QuantDeltaBound(0.2), PCA(2), DracoFrames(12, "perm"),
               StretchSkin("none", 8)]                  # the archive's checksums must say so
    for method in methods:
        enc = method.encode(ds.positions, ds.faces)
        data = bytearray(enc.data)
        data[len(data) // 2] ^= 0xFF
        with pytest.raises(Exception):  # a decode error or a round-trip error, never silence
            check_round_trip(ds.positions, method.decode(bytes(data)), enc.check)


# --- the bounded methods ---------------------------------------------------------------------------

def _moved_beyond(method, ds, bound, monkeypatch):
    """Make ``method.decode`` give one coordinate 1.001 x ``bound`` from the original."""
    real_decode = method.decode

    def moved(data):
        out = real_decode(data).copy()
        f, v = len(out) // 2, 11
        out[f, v, 2] = ds.positions[f, v, 2] + np.float32(1.001 * bound)
        return out

    monkeypatch.setattr(method, "decode", moved)


def test_stretchskin_bound_keeps_the_bound_it_states(monkeypatch):
    ds = _small_slice()
    ctx = runner.DatasetContext(ds)
    bound = 1e-3 * ctx.diag
    method = StretchSkinBound(bound, bound_rel=1e-3)
    rec = runner.run_one(ctx, method)
    assert rec["status"] == "ok", rec.get("error")
    assert rec["curve"] == "stretchskin-bound" and rec["setting"] == "bound=0.001*diag" and rec["bound_rel"] == 1e-3
    assert rec["info"]["max_error"] == bound and rec["check"] == f"max_abs<={bound:.3g}"
    assert 0.5 * bound < rec["max_abs"] <= bound          # measured here, against the original frames
    _moved_beyond(method, ds, bound, monkeypatch)
    with pytest.raises(RoundTripError, match="exceeds the promised bound"):
        runner.run_one(ctx, method)


def test_stretchskin_bound_refuses_an_archive_stating_another_bound(monkeypatch):
    from stretchskin.bench.methods import stretchskin_codec

    ds = _small_slice(4)
    real = stretchskin_codec._encode_fn()

    def looser(*args, **kw):
        return real(*args, **{**kw, "max_error": 2 * kw["max_error"]})

    monkeypatch.setattr(stretchskin_codec, "_encode_fn", lambda: looser)
    bound = 1e-3 * measures.bbox_diagonal(ds.positions[0])
    with pytest.raises(RoundTripError, match="states Max_Error .* expected the requested bound"):
        StretchSkinBound(bound).encode(ds.positions, ds.faces)


def test_quant_delta_bound_decodes_within_the_bound_and_a_moved_coordinate_fails(monkeypatch):
    ds = _small_slice()
    ctx = runner.DatasetContext(ds)
    for rel in (1e-2, 1e-5):
        bound = rel * ctx.diag
        method = QuantDeltaBound(bound, bound_rel=rel)
        enc = method.encode(ds.positions, ds.faces)
        assert enc.check.kind == "max_abs" and enc.check.tolerance == bound     # no slack
        assert 0.98 * 2 * bound < enc.info["step"] < 2 * bound                  # the grid is 2E, barely less
        out = method.decode(enc.data)
        err = measures.max_abs(ds.positions, out)
        assert 0.9 * bound < err <= bound
    rec = runner.run_one(ctx, method)
    assert rec["status"] == "ok" and rec["bound_rel"] == 1e-5 and rec["max_abs"] <= bound
    _moved_beyond(method, ds, bound, monkeypatch)
    with pytest.raises(RoundTripError, match="exceeds the promised bound"):
        runner.run_one(ctx, method)


def test_quant_delta_bound_holds_after_float32_rounding_and_refuses_a_bound_below_it():
    rng = np.random.default_rng(7)
    x = (1000 + rng.random((4, 5000, 3))).astype(np.float32)   # float32 ulp 6.1e-5 here
    bound = 3e-4                                               # about 5 ulps
    method = QuantDeltaBound(bound)
    enc = method.encode(x, TET_F)
    check_round_trip(x, method.decode(enc.data), enc.check)
    # the plain grid of step 2E breaks the bound once its values are rounded to float32
    naive = (np.rint(x.astype(np.float64) / (2 * bound)) * (2 * bound)).astype(np.float32)
    assert measures.max_abs(x, naive) > bound
    with pytest.raises(ValueError, match="float32 ulps"):
        QuantDeltaBound(1e-4).encode(x, TET_F)
    data = bytearray(enc.data)
    data[12 + 8] = 7                                           # the layout byte
    with pytest.raises(ValueError, match="layout 7"):
        method.decode(bytes(data))
    with pytest.raises(ValueError, match="bytes, expected"):
        method.decode(enc.data[:21] + zstandard.ZstdCompressor().compress(b"too short"))


def test_zfp_and_sz3_are_held_to_the_bound():
    ds = _small_slice(4)
    bound = 1e-3 * measures.bbox_diagonal(ds.positions[0])
    zfp = Zfp(bound, bound_rel=1e-3)
    enc = zfp.encode(ds.positions, ds.faces)
    assert enc.check.kind == "max_abs" and enc.check.tolerance == bound        # exactly E
    assert measures.max_abs(ds.positions, zfp.decode(enc.data)) <= bound
    assert zfp.setting == "tol=0.001*diag" and zfp.bound_rel == 1e-3
    sz3 = SZ3(bound, bound_rel=1e-3)
    assert sz3.setting == "tol=0.001*diag" and sz3.bound_rel == 1e-3


def test_the_sweep_runs_the_bounded_methods_side_by_side():
    from stretchskin.bench.methods import BOUNDS, QUICK_BOUNDS, sweep

    pos = np.stack([TET_V, TET_V + 0.1]).astype(np.float32)
    diag = measures.bbox_diagonal(pos[0])
    for quick, bounds in ((False, BOUNDS), (True, QUICK_BOUNDS)):
        runs = sweep(pos, TET_F, quick=quick)
        for curve in report.BOUND_CURVES:
            at = {m.bound_rel: m for m in runs if m.curve == curve}
            assert set(bounds) <= set(at), (curve, quick, sorted(at))
            for rel in bounds:
                assert at[rel].tolerance == pytest.approx(rel * diag, rel=1e-12)
    assert BOUNDS == (1e-2, 3e-3, 1e-3, 1e-4, 1e-5)


def _rec(curve, bound, bpfv, worst=0.99, dataset="d", method=None):
    return {"type": "run", "status": "ok", "dataset": dataset, "curve": curve, "method": method or curve,
            "bound_rel": bound, "bpfv": bpfv, "max_abs_rel": None if worst is None else worst * (bound or 1)}


def test_bounds_table_from_hand_made_records():
    runs = [_rec("stretchskin-bound", 1e-2, 1.0, method="stretchskin"), _rec("sz3", 1e-2, 4.0),
            _rec("zfp", 1e-2, 16.0), _rec("quant-delta-bound", 1e-2, 2.5, worst=0.5),
            _rec("stretchskin-bound", 1e-4, 9.0, method="stretchskin"), _rec("sz3", 1e-4, 18.0, worst=1.0),
            _rec("quant-delta-bound", 1e-4, 15.0),
            {**_rec("zfp", 1e-4, 1.0), "status": "failed"},                 # not counted
            _rec("sz3", 3e-4, 14.0),                                        # a tolerance with no stretchskin run
            {**_rec("stretchskin-bound", 1e-5, 20.0, method="stretchskin"), "status": "failed"},
            _rec("sz3", 1e-5, 30.0),
            _rec("stretchskin-fitted", None, 0.5, method="stretchskin"),    # skin only: no bound
            _rec("sz3", 1e-2, 0.1, dataset="other")]
    for r in runs:
        if r["max_abs_rel"] is None:
            del r["max_abs_rel"]
    rows = report.bounds_rows(runs, "d")
    assert [r["bound"] for r in rows] == [1e-2, 1e-4, 1e-5]     # the bounds stretchskin ran at
    top, low, failed = rows
    assert top["bpfv"] == {"stretchskin-bound": 1.0, "sz3": 4.0, "zfp": 16.0, "quant-delta-bound": 2.5}
    assert top["best_baseline"] == "quant-delta-bound" and top["ratio"] == pytest.approx(0.4)
    assert top["worst"] == pytest.approx(0.99)
    assert failed["bpfv"] == {"sz3": 30.0} and failed["ratio"] is None and failed["best_baseline"] == "sz3"
    assert low["bpfv"] == {"stretchskin-bound": 9.0, "sz3": 18.0, "quant-delta-bound": 15.0}
    assert low["best_baseline"] == "quant-delta-bound" and low["ratio"] == pytest.approx(0.6)
    assert low["worst"] == pytest.approx(1.0)
    lines = report.bounds_table(runs, "d").splitlines()
    assert lines[0].startswith("| bound / diag | stretchskin-bound | sz3 | zfp | quant-delta-bound | best baseline")
    assert lines[2] == "| 0.01 | 1 | 4 | 16 | 2.5 | quant-delta-bound | 0.40 | 0.9900 |"
    assert lines[3] == "| 0.0001 | 9 | 18 | - | 15 | quant-delta-bound | 0.60 | 1.0000 |"
    assert lines[4] == "| 1e-05 | - | 30 | - | - | sz3 | - | 0.9900 |" and len(lines) == 5
    overview = report.bounds_overview(runs)
    assert "| d | 0.40 (1 / 2.5) | 0.60 (9 / 15) | - |" in overview and "| other | - | - | - |" in overview
    only_baselines = [r for r in runs if r["curve"] != "stretchskin-bound"]
    assert [r["bound"] for r in report.bounds_rows(only_baselines, "d")] == [1e-2, 3e-4, 1e-4, 1e-5]
    broken = runs + [_rec("zfp", 1e-4, 30.0, worst=1.5)]
    assert "1.500000 (broken)" in report.bounds_table(broken, "d")
    assert report.bounds_table(runs, "nothing") == "No bounded runs."


def test_smoke_runner_and_report(tmp_path):
    ds = _small_slice(5)
    pairs = [(ds, m) for m in (RawFloat32(), ZstdFloat32(3), QuantDeltaZstd(12), QuantDeltaZstd(16), PCA(1), PCA(3))]
    path = tmp_path / "results.jsonl"
    writer = report.JsonlWriter(path, report.environment(["test"]))
    lines = []
    recs = runner.run(pairs, lambda r: (writer.write(r), lines.append(report.format_line(r))), progress=False)
    writer.close()
    assert [r["status"] for r in recs] == ["ok"] * 6
    assert all(len(line.split()) >= 12 for line in lines)
    envs, runs = report.read_jsonl(path)
    assert envs[0]["libraries"]["numpy"] and len(runs) == 6
    json.dumps(runs)  # standard JSON throughout
    front = report.pareto(runs)
    assert front[0]["bpfv"] == min(r["bpfv"] for r in runs)
    files = report.write_reports(path, tmp_path)
    assert (tmp_path / files["worm-slice"]).stat().st_size > 1000
    summary = (tmp_path / "summary.md").read_text()
    assert "| method | setting |" in summary and "worm-slice" in summary


def test_cli_bench_runs_and_replots(tmp_path, capsys):
    if not SIBERNETIC.is_file():
        pytest.skip(f"shared data not found: {SIBERNETIC}")
    from stretchskin.cli import main

    out = tmp_path / "out"
    rc = main(["bench", str(SIBERNETIC), "--frames", "4", "--only", "raw-f32", "--only", "quant-delta-zstd",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "quant-delta-zstd" in text and "5 runs: 5 ok" in text
    assert main(["bench", "--plot", "--out", str(out)]) == 0
    assert (out / "rd-worm-alone-halfres.png").is_file() and (out / "summary.md").is_file()
    assert main(["bench", "--out", str(out)]) == 2      # neither inputs nor --plot


def test_draco_keeps_the_order_when_it_merges_coincident_vertices():
    ds = _small_slice(4)
    pos = ds.positions.copy()
    a, b = ds.faces[100][0], ds.faces[100][1]
    pos[2, a] = pos[2, b]     # an edge collapsed to a point in frame 2: Draco's order changes there
    method = DracoFrames(12, "perm")
    enc = method.encode(pos, ds.faces)
    out = method.decode(enc.data)
    check_round_trip(pos, out, enc.check)
    assert enc.info["own_permutation_frames"] + enc.info["preserve_order_frames"] >= 1


# --- the bench extra, filters and inputs --------------------------------------------------------

def _without(monkeypatch, *modules):
    """Make ``import m`` fail for each of ``modules``, as on a plain install without the extra."""
    from stretchskin.bench.methods import base
    monkeypatch.setattr(base, "_IMPORTABLE", {})
    for m in modules:
        monkeypatch.setitem(sys.modules, m, None)


def test_a_missing_extra_is_named_once_per_method_and_the_run_goes_on(tmp_path, capsys, monkeypatch):
    if not SIBERNETIC.is_file():
        pytest.skip(f"shared data not found: {SIBERNETIC}")
    from stretchskin.cli import main

    _without(monkeypatch, "pysz", "zfpy")
    out = tmp_path / "out"
    rc = main(["bench", str(SIBERNETIC), "--frames", "3", "--only", "sz3", "--only", "zfp", "--only", "raw-f32",
               "--out", str(out), "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert text.count("sz3: skipped, needs `pip install stretchskin[bench]` (pysz)") == 1, text
    assert text.count("zfp: skipped, needs `pip install stretchskin[bench]` (zfpy)") == 1, text
    assert "13 runs: 1 ok" in text and "12 skipped (sz3, zfp)" in text, text
    _, runs = report.read_jsonl(out / "results.jsonl")
    skipped = [r for r in runs if r["status"] == "skipped"]
    assert len(skipped) == 12 and {r["method"] for r in skipped} == {"sz3", "zfp"}
    assert [r["method"] for r in runs if r["status"] == "ok"] == ["raw-f32"]


def test_plot_without_matplotlib_fails_before_running_and_names_the_extra(tmp_path, capsys, monkeypatch):
    from stretchskin.cli import main

    _without(monkeypatch, "matplotlib")
    out = tmp_path / "out"
    assert main(["bench", str(SIBERNETIC), "--frames", "3", "--only", "raw-f32", "--plot", "--out", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "matplotlib" in err and "pip install stretchskin[bench]" in err, err
    assert not (out / "results.jsonl").exists()


def test_only_an_unknown_method_is_an_error(tmp_path, capsys):
    from stretchskin.cli import main

    assert main(["bench", str(SIBERNETIC), "--frames", "3", "--only", "sz4", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--only sz4: no such method" in err and "stretchskin-fitted" in err and "sz3" in err, err


def test_datasets_read_npz_through_ingest_with_its_checks(tmp_path):
    from stretchskin.errors import InputError
    from stretchskin.ingest.npz import open_npz

    ds = datasets.load(SIBERNETIC, frames=5)
    src = open_npz(SIBERNETIC)
    assert np.array_equal(ds.positions, src.frames(0, 5)) and np.array_equal(ds.faces, src.faces)
    assert np.array_equal(ds.extra["times"], src.times[:5])
    assert ds.extra["metadata"] == {"unit_m": src.metadata["unit_m"]}     # not the solver's dt
    with pytest.raises(InputError, match="no such file"):
        datasets.discover([tmp_path / "missing.npz"])
    bad = tmp_path / "bad.npz"
    pos = np.zeros((3, 4, 3), np.float32)
    pos[2, 1, 0] = np.nan
    np.savez(bad, positions=pos, faces=np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    with pytest.raises(InputError, match="frame 2, vertex 1"):
        datasets.load(bad)
    rig = SIBERNETIC.parents[1] / "openworm-reference" / "worm_quaternions.npz"
    with pytest.raises(InputError, match="expected a member 'positions'"):
        datasets.load(rig)
    assert rig not in datasets.discover([rig.parent.parent])
