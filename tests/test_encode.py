"""The encoder end to end: API, CLI (encode, decode, verify), determinism, bad input, Ctrl-C."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import stretchskin
from stretchskin import metrics
from stretchskin.cli import main
from stretchskin.encoder import api
from stretchskin.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def slice12(example):
    return example["positions"][:12], example["faces"], example["times"][:12]


@pytest.fixture(scope="module")
def archive12(slice12):
    pos, faces, times = slice12
    return api.encode(pos, faces, times=times)


def _left_over(folder: Path):
    return sorted(p.name for p in folder.iterdir())


def test_api_round_trip(slice12, archive12):
    pos, faces, times = slice12
    assert isinstance(archive12, bytes)
    a = stretchskin.open(archive12)
    assert a.frame_count == 12 and a.rig.vertex_count == pos.shape[1]
    np.testing.assert_allclose(a.times, times, rtol=0, atol=1e-9)
    out = a.frames(0, 12)
    assert metrics.kg_error(pos, out) < 0.6
    assert metrics.rmse(pos, out) < 0.2                  # units; the body is ~10 wide
    meta = a.metadata
    assert meta["encoder"]["skeleton_used"] == "chain" and meta["encoder"]["bones_used"] == 30
    assert meta["stretch"]["model"] == "physical" and "psi" in meta["stretch"]
    assert a.rig.influences == 2


def test_encoder_is_deterministic(slice12, archive12):
    pos, faces, times = slice12
    assert api.encode(pos, faces, times=times) == archive12
    assert stretchskin.encode(pos, faces, times=times) == archive12     # the public name, too


def test_path_output(tmp_path, slice12, archive12):
    pos, faces, times = slice12
    p = stretchskin.encode(pos, faces, tmp_path / "w.ssk", times=times)
    assert p == tmp_path / "w.ssk" and p.read_bytes() == archive12
    assert _left_over(tmp_path) == ["w.ssk"]


@pytest.mark.parametrize("mode", ["none", "fitted"])
def test_stretch_modes(slice12, mode):
    pos, faces, times = slice12
    a = stretchskin.open(api.encode(pos[:6], faces, times=times[:6], stretch=mode, bones=12))
    m = a.motion(0, 6)
    assert (m.scales is None) == (mode == "none")
    assert metrics.kg_error(pos[:6], a.frames(0, 6)) < 1.0


def test_options_are_checked(slice12):
    pos, faces, _ = slice12
    with pytest.raises(InputError, match="unknown encode option"):
        api.encode(pos, faces, colour="red")
    with pytest.raises(InputError, match="stretch"):
        api.encode(pos, faces, stretch="elastic")
    with pytest.raises(InputError, match="give one"):
        api.encode(pos, faces, max_error=0.1, max_error_rel=0.01)


def test_times_must_strictly_increase(slice12):
    """META's times strictly increase (spec section 4); a repeated time, which a decoded motion
    may hold, is refused at encode with the frame named."""
    pos, faces, times = slice12
    repeated = times.copy()
    repeated[5] = repeated[4]
    with pytest.raises(InputError, match="frame 5 .*strictly increasing") as err:
        api.encode(pos, faces, times=repeated)
    assert err.value.frame == 5


def test_cli_encode_verify_decode(tmp_path, slice12, capsys):
    pos, faces, times = slice12
    src = tmp_path / "in.npz"
    np.savez(src, positions=pos, faces=faces, times=times)
    out = tmp_path / "out.ssk"
    assert main(["encode", str(src), str(out), "--quiet", "--bones", "20", "--max-error-rel", "0.001"]) == 0
    capsys.readouterr()
    assert main(["verify", str(out), str(src), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["raw_bytes"] == pos.size * 4 and r["archive_bytes"] == out.stat().st_size
    assert r["ratio"] == pytest.approx(r["raw_bytes"] / r["archive_bytes"])
    assert r["bits_per_frame_vertex"] == pytest.approx(8 * r["archive_bytes"] / (12 * pos.shape[1]))
    assert r["kg"] < 0.6 and r["max_error"] >= r["rmse"] > 0
    assert r["rmse_rel"] == pytest.approx(r["rmse"] / metrics.bbox_diagonal(pos[0]))
    a = stretchskin.open(out)
    assert a.metadata["encoder"]["bones_used"] == 20
    assert r["kg"] == pytest.approx(metrics.kg_error(pos, a.frames(0, 12)), rel=1e-6)
    assert main(["decode", str(out), str(tmp_path / "dec.npz"), "--frames", "2:5"]) == 0
    with np.load(tmp_path / "dec.npz") as d:
        np.testing.assert_array_equal(d["positions"], a.frames(2, 5))
        np.testing.assert_array_equal(d["faces"], a.rig.faces)
        np.testing.assert_allclose(d["times"], times[2:5])
    assert main(["verify", str(out), str(src)]) == 0
    text = capsys.readouterr().out
    assert "KG error" in text and "bits/frame/vtx" in text


def test_cli_sibernetic_folder_keeps_particle_ids(tmp_path, shared):
    out = tmp_path / "sib.ssk"
    assert main(["encode", str(shared / "sibernetic" / "raw-sample"), str(out), "--quiet", "--bones", "10"]) == 0
    meta = stretchskin.open(out).metadata
    runs = meta["source_id_runs"]
    ids = np.concatenate([np.arange(s, s + n) for s, n in zip(runs[::2], runs[1::2])])
    with np.load(shared / "sibernetic" / "worm-alone-halfres.npz") as d:
        np.testing.assert_array_equal(ids, d["particle_ids"])
    assert meta["unit_m"] == pytest.approx(7.4e-6) and meta["up"] == [0.0, 1.0, 0.0]
    assert meta["dt"] == pytest.approx(0.016) and meta["t0"] == pytest.approx(2e-5)


def _bad_npz(folder, pos, faces, case):
    pos = pos.copy()
    faces = faces.copy()
    if case == "nan_late":
        pos[-1, 100, 2] = np.nan
    elif case == "inf":
        pos[3, 0, 0] = -np.inf
    elif case == "faces":
        faces[5, 1] = pos.shape[1] + 3
    elif case == "one_frame":
        pos = pos[:1]
    path = folder / f"{case}.npz"
    np.savez(path, positions=pos, faces=faces)
    return path


@pytest.mark.parametrize("case,pattern", [
    ("nan_late", r"nan_late.npz: frame 11, vertex 100 is .*nan.*expected finite"),
    ("inf", r"inf.npz: frame 3, vertex 0 is \[-inf"),
    ("faces", r"faces.npz: face 5 is .*expected indices in \[0, 1421\)"),
    ("one_frame", r"one_frame.npz: expected at least 2 frames, found 1"),
])
def test_cli_bad_input_leaves_no_file(tmp_path, slice12, capsys, case, pattern):
    pos, faces, _ = slice12
    src_dir = tmp_path / "src"
    src_dir.mkdir()
    path = _bad_npz(src_dir, pos, faces, case)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["encode", str(path), str(out_dir / "x.ssk"), "--quiet"]) == 20      # BAD_INPUT
    err = capsys.readouterr().err
    assert "BAD_INPUT" in err
    import re
    assert re.search(pattern, err), err
    assert _left_over(out_dir) == []


def test_cli_differing_counts_leave_no_file(tmp_path, slice12, capsys):
    import trimesh
    pos, faces, _ = slice12
    seq = tmp_path / "seq"
    seq.mkdir()
    for i in range(3):
        trimesh.Trimesh(pos[i].astype(np.float64), faces, process=False).export(seq / f"frame{i}.ply")
    trimesh.Trimesh(pos[3][:1000].astype(np.float64), faces[faces.max(1) < 1000], process=False).export(
        seq / "frame3.ply")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["encode", str(seq), str(out_dir / "x.ssk"), "--quiet"]) == 20      # BAD_INPUT
    err = capsys.readouterr().err
    assert "frame3.ply: frame 3 has 1000 vertices; expected 1421" in err
    assert _left_over(out_dir) == []


def test_interrupted_encode_leaves_no_file(tmp_path, slice12, monkeypatch, capsys):
    pos, faces, times = slice12
    src = tmp_path / "in.npz"
    np.savez(src, positions=pos, faces=faces, times=times)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    calls = []

    def interrupted(*a, **k):                 # Ctrl-C while the frames are being fitted
        calls.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "fit_chunk", interrupted)
    rc = main(["encode", str(src), str(out_dir / "x.ssk"), "--quiet"])
    assert rc == 130 and calls == [1]
    assert "interrupted" in capsys.readouterr().err
    assert _left_over(out_dir) == []


def test_interrupted_write_leaves_no_file(tmp_path, slice12, monkeypatch):
    pos, faces, times = slice12
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    from stretchskin.encoder import writer

    def boom(self):
        raise KeyboardInterrupt
    monkeypatch.setattr(writer.ArchiveWriter, "finish", boom)
    with pytest.raises(KeyboardInterrupt):
        api.encode(pos[:4], faces, out_dir / "x.ssk", times=times[:4], bones=8)
    assert _left_over(out_dir) == []


def test_openworm_pair_stretch_beats_rigid(shared):
    """On the real pair (bind pose, frame 2616), RMSE(physical) <= 0.65 RMSE(none) and
    RMSE(fitted) <= 0.55 RMSE(none), default options."""
    with np.load(shared / "openworm-reference" / "worm_bindpose.npz") as a, \
            np.load(shared / "openworm-reference" / "worm_extra_frames.npz") as e:
        x = np.stack([a["vertices"], e["frame2616_31S_vertices"]])
        faces = a["faces"]
    rmse = {}
    for mode in ("none", "physical", "fitted"):
        arc = stretchskin.open(api.encode(x, faces, stretch=mode, residual=False))
        rmse[mode] = metrics.rmse(x, arc.frames(0, 2))
    assert rmse["physical"] <= 0.65 * rmse["none"]
    assert rmse["fitted"] <= 0.55 * rmse["none"]


def test_clusters_with_refined_weights_on_a_horse_slice(shared):
    """A body that is no chain: auto picks clusters, refines the weights (Dem Bones style)."""
    with np.load(shared / "mesh-animations" / "horse-gallop.npz") as d:
        x = d["positions"][:48:6]
        faces = d["faces"]
    result = api.encode_source(api.from_arrays(x, faces), None,
                               api.EncodeOptions(bones=12, refine_iterations=3, residual=False))
    rep = result.report
    assert rep["skeleton"] == "clusters" and rep["stretch"] == "none"      # physical needs a chain
    assert result.rig.influences == 4 and np.all(result.rig.parents == -1)
    arc = stretchskin.open(result.data)
    assert arc.metadata["encoder"]["refined_weights"] is True
    assert "chain" in arc.metadata["stretch"]["note"]
    kg = metrics.kg_error(x, arc.frames(0, len(x)))
    assert kg == pytest.approx(rep["kg"], rel=1e-5)
    assert kg < 3.0
    rigid = api.encode_source(api.from_arrays(x, faces), None,
                              api.EncodeOptions(bones=12, refine_weights=False, residual=False)).report["kg"]
    assert kg < rigid


def test_verify_rejects_a_different_original(tmp_path, slice12, archive12, capsys):
    pos, faces, times = slice12
    arc = tmp_path / "a.ssk"
    arc.write_bytes(archive12)
    other = tmp_path / "other.npz"
    np.savez(other, positions=pos[:5], faces=faces)
    assert main(["verify", str(arc), str(other)]) == 20      # BAD_INPUT
    assert "5 frames x 1421 vertices; the archive has 12 x 1421" in capsys.readouterr().err


def test_cli_truncated_sibernetic_leaves_no_file(tmp_path, shared, capsys):
    import shutil
    src = tmp_path / "sib"
    src.mkdir()
    shutil.copy(shared / "sibernetic" / "raw-sample" / "membranes_buffer.txt", src)
    lines = (shared / "sibernetic" / "raw-sample" / "position_buffer.txt").read_bytes().splitlines(keepends=True)
    (src / "position_buffer.txt").write_bytes(b"".join(lines[:11 + 34086 + 2678 + 7]))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["encode", str(src), str(out_dir / "x.ssk"), "--quiet"]) == 20      # BAD_INPUT
    assert "position_buffer.txt: frame 2 has 7 lines; expected 2678" in capsys.readouterr().err
    assert _left_over(out_dir) == []


def test_missing_output_folder_is_reported_before_work(tmp_path, slice12):
    pos, faces, times = slice12
    with pytest.raises(InputError, match="output directory .* does not exist"):
        api.encode(pos, faces, tmp_path / "nowhere" / "x.ssk")


def test_source_ids_are_stored_compactly():
    ids = np.r_[np.arange(0, 4), np.arange(9, 17), np.arange(20, 40)]
    assert api.source_id_metadata(ids) == {"source_id_runs": [0, 4, 9, 8, 20, 20]}
    scattered = np.array([5, 3, 9, 1])
    assert api.source_id_metadata(scattered) == {"source_ids": [5, 3, 9, 1]}


def test_frames_are_read_in_chunks(slice12):
    """Memory does not grow with the input: the encoder asks the source for bounded chunks."""
    from stretchskin.ingest import Source
    pos, faces, _ = slice12
    long = np.concatenate([pos, pos[::-1]] * 4)                    # 96 frames
    asked = []

    def reader(a, b):
        asked.append(b - a)
        return long[a:b]

    src = Source(name="<test>", faces=faces, vertex_count=long.shape[1], frame_count=len(long), reader=reader)
    opts = api.EncodeOptions(bones=10, chunk_frames=16, sample_frames=8)
    result = api.encode_source(src, None, opts)
    assert max(asked) <= 16
    assert sum(asked) <= 3 * len(long) + 16                         # curvature pass, fit pass, sample
    assert stretchskin.open(result.data).frame_count == 96


def test_the_skin_for_a_residual_is_chosen_by_its_size(shared):
    """With a residual layer, cluster skeletons try rigid and blended weights on the first frames
    and keep the smaller archive; given influences are kept as they are."""
    with np.load(shared / "mesh-animations" / "horse-gallop.npz") as d:
        x = d["positions"][:40:2]
        faces = d["faces"]
    chosen = api.encode_source(api.from_arrays(x, faces), None, api.EncodeOptions(bones=12, max_error_rel=1e-2))
    trial = chosen.report["influences_trial_bytes"]
    assert set(trial) == {"1", "4"}
    best = min(trial, key=trial.get)
    assert chosen.rig.influences == int(best)
    other = api.encode_source(api.from_arrays(x, faces), None,
                              api.EncodeOptions(bones=12, max_error_rel=1e-2, influences=5 - int(best) if best == "1" else 1))
    assert "influences_trial_bytes" not in other.report
    assert len(chosen.data) <= len(other.data)                 # the trial's choice is the smaller archive



def test_chain_with_empty_middle_bones_encodes(shared):
    """chickenCrossing folds back on itself, so a chain laid along it leaves bones with no
    vertices of their own, the middle one included; the encoder measures the body on the
    nearest bone that has vertices instead of failing, and the bound holds."""
    with np.load(shared / "mesh-animations" / "chickenCrossing.npz") as d:
        x = d["positions"][:12].astype(np.float32)
        faces = d["faces"]
    opts = api.EncodeOptions(skeleton="chain", bones=30)
    skel = api.prepare(api.from_arrays(x, faces), opts.check()).rb.skeleton
    counts = np.bincount(skel.labels, minlength=skel.bone_count)
    assert counts[skel.bone_count // 2] == 0                      # the case that raised IndexError
    j = api.middle_bone(skel)
    assert counts[j] >= 3 and j != skel.bone_count // 2
    result = api.encode_source(api.from_arrays(x, faces), None, opts)
    assert len(result.report["measured"]["width"]) == len(x)
    a = stretchskin.open(result.data)
    assert np.abs(a.frames().astype(np.float64) - x).max() <= a.max_error
