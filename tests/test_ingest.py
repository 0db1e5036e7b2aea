"""Ingest: .npz, Sibernetic output folders, OBJ/PLY sequences, and the errors for bad input."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import EXAMPLE

from stretchskin.errors import InputError
from stretchskin.ingest import from_arrays, open_input
from stretchskin.ingest.meshseq import natural_key
from stretchskin.ingest.npz import NpyMember
from stretchskin.ingest.winding import orient_faces

ROOT = Path(__file__).resolve().parents[1]


def same_winding(a, b) -> np.ndarray:
    """Per triangle: the same vertices in the same cyclic order."""
    a, b = np.asarray(a), np.asarray(b)
    return np.any([np.all(np.roll(a, k, axis=1) == b, axis=1) for k in range(3)], axis=0)


@pytest.fixture(scope="module")
def halfres(shared):
    with np.load(shared / "sibernetic" / "worm-alone-halfres.npz") as d:
        return {k: d[k] for k in ("positions", "faces", "faces_config_winding", "particle_ids", "time_s")}


def test_npz_reads_deflated_member_in_chunks(example):
    src = open_input(EXAMPLE)
    assert (src.frame_count, src.vertex_count) == example["positions"].shape[:2]
    np.testing.assert_array_equal(src.faces, example["faces"])
    np.testing.assert_array_equal(src.times, example["times"])
    assert src.metadata["unit_m"] == pytest.approx(7.4e-6)
    assert src.metadata["up"] == [0.0, 1.0, 0.0]
    got = list(src.chunks(10))
    assert [s for s, _ in got] == [0, 10, 20, 30, 40]
    np.testing.assert_array_equal(np.concatenate([b for _, b in got]), example["positions"])
    np.testing.assert_array_equal(src.frames(17, 19), example["positions"][17:19])
    idx, sample = src.sample(5)
    assert idx[0] == 0 and idx[-1] == src.frame_count - 1
    np.testing.assert_array_equal(sample, example["positions"][idx])


def test_npz_stored_member_is_memory_mapped(tmp_path, example):
    path = tmp_path / "stored.npz"
    np.savez(path, positions=example["positions"][:6], faces=example["faces"])
    member = NpyMember(path, "positions.npy")
    assert member.stored
    np.testing.assert_array_equal(member.read(2, 5), example["positions"][2:5])
    src = open_input(path)
    assert src.times is None and src.frame_count == 6


def test_sibernetic_folder_matches_the_converted_frames(shared, halfres):
    src = open_input(shared / "sibernetic" / "raw-sample")
    assert src.frame_count == 6 and src.vertex_count == 1421
    np.testing.assert_array_equal(src.source_ids, halfres["particle_ids"])
    np.testing.assert_array_equal(src.frames(0, 6), halfres["positions"][:6])
    np.testing.assert_allclose(src.times, halfres["time_s"][:6], rtol=1e-12)
    assert src.metadata["sibernetic"]["log_step"] == 800 and src.metadata["dt"] == pytest.approx(0.016)
    # the membranes are wound inconsistently; the reader orients them outward (all but the open tip)
    same = np.all(np.sort(src.faces, 1) == np.sort(halfres["faces"], 1), axis=1)
    assert same.all()
    assert same_winding(src.faces, halfres["faces"]).sum() >= len(src.faces) - 6   # only the open tip differs


def test_orient_faces_makes_winding_consistent(halfres):
    v = halfres["positions"][0]
    o = orient_faces(v, halfres["faces_config_winding"])
    t = v[o].astype(np.float64)
    volume = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6
    assert volume > 7000          # outward normals: positive enclosed volume (~7.8e3 units^3)
    assert same_winding(o, halfres["faces"]).sum() >= 2832
    assert same_winding(halfres["faces_config_winding"], halfres["faces"]).sum() < 1500


def _copy_sibernetic(shared, tmp_path, frames_kept_lines=None):
    dst = tmp_path / "sib"
    dst.mkdir()
    shutil.copy(shared / "sibernetic" / "raw-sample" / "membranes_buffer.txt", dst)
    lines = (shared / "sibernetic" / "raw-sample" / "position_buffer.txt").read_bytes().splitlines(keepends=True)
    if frames_kept_lines is not None:
        lines = lines[:frames_kept_lines]
    (dst / "position_buffer.txt").write_bytes(b"".join(lines))
    return dst, lines


def test_sibernetic_truncated_frame_is_named(shared, tmp_path):
    head = 11 + 2290 + 388 + 31408
    dst, _ = _copy_sibernetic(shared, tmp_path, head + 2 * 2678 + 100)
    with pytest.raises(InputError, match=r"position_buffer.txt.*frame 3 has 100 lines; expected 2678"):
        open_input(dst)


def test_sibernetic_nan_is_named_with_its_frame(shared, tmp_path):
    dst, lines = _copy_sibernetic(shared, tmp_path)
    head = 11 + 2290 + 388 + 31408
    k = head + 2 * 2678 + 9            # frame 3, particle 9 (a cuticle particle, vertex 4)
    lines[k] = b"nan\t1\t2\t2.1\n"
    (dst / "position_buffer.txt").write_bytes(b"".join(lines))
    src = open_input(dst)
    with pytest.raises(InputError, match=r"frame 3, vertex 4 is \[nan.*expected finite"):
        for _ in src.chunks(2):
            pass


def _write_mesh_frames(folder: Path, frames, faces, names, ext="obj"):
    import trimesh
    folder.mkdir(exist_ok=True)
    for name, v in zip(names, frames):
        trimesh.Trimesh(v, faces, process=False).export(folder / f"{name}.{ext}")


def test_mesh_sequence_in_natural_order(tmp_path, example):
    frames = example["positions"][:3].astype(np.float64)
    _write_mesh_frames(tmp_path / "seq", frames[[0, 2, 1]], example["faces"], ["f1", "f10", "f2"])
    src = open_input(tmp_path / "seq")
    assert src.frame_count == 3
    np.testing.assert_allclose(src.frames(0, 3), frames, atol=1e-5)
    src2 = open_input(str(tmp_path / "seq" / "f*.obj"))
    np.testing.assert_array_equal(src2.frames(0, 3), src.frames(0, 3))
    assert sorted(["a10", "a2", "a1"], key=natural_key) == ["a1", "a2", "a10"]


def test_ply_sequence(tmp_path, example):
    frames = example["positions"][:2].astype(np.float64)
    _write_mesh_frames(tmp_path / "ply", frames, example["faces"], ["a0", "a1"], ext="ply")
    src = open_input(tmp_path / "ply")
    np.testing.assert_allclose(src.frames(0, 2), frames, atol=1e-5)
    np.testing.assert_array_equal(src.faces, example["faces"])


def test_mesh_sequence_with_differing_counts(tmp_path, example):
    import trimesh
    frames = example["positions"][:3].astype(np.float64)
    _write_mesh_frames(tmp_path / "bad", frames[:2], example["faces"], ["f0", "f1"])
    trimesh.Trimesh(frames[2][:-5], example["faces"][:100], process=False).export(tmp_path / "bad" / "f2.obj")
    src = open_input(tmp_path / "bad")
    with pytest.raises(InputError, match=r"f2.obj: frame 2 has 58 vertices; expected 1421"):
        src.frames(0, 3)


@pytest.mark.parametrize("case,pattern", [
    ("nan", r"frame 4, vertex 7 is \[83.4\d*, nan"),
    ("inf", r"frame 1, vertex 0 is \[inf"),
    ("faces", r"face 3 is \[0, 1, 1421\]: expected indices in \[0, 1421\)"),
    ("one_frame", r"expected at least 2 frames, found 1"),
    ("no_faces_key", r"expected a member 'faces'"),
    ("shape", r"expected positions of shape \[F, N, 3\]"),
])
def test_npz_bad_inputs(tmp_path, example, case, pattern):
    pos = example["positions"][:6].copy()
    faces = example["faces"].copy()
    extra = {}
    if case == "nan":
        pos[4, 7, 1] = np.nan
    elif case == "inf":
        pos[1, 0, 0] = np.inf
    elif case == "faces":
        faces[3] = [0, 1, 1421]
    elif case == "one_frame":
        pos = pos[:1]
    elif case == "shape":
        pos = pos[..., :2]
    path = tmp_path / f"{case}.npz"
    if case == "no_faces_key":
        np.savez(path, positions=pos)
    else:
        np.savez(path, positions=pos, faces=faces, **extra)
    with pytest.raises(InputError, match=pattern) as info:
        src = open_input(path)
        for _ in src.chunks(3):
            pass
    assert str(path) in str(info.value)


def test_from_arrays_checks_times(example):
    with pytest.raises(InputError, match=r"frame 2 has time 0.0 after"):
        from_arrays(example["positions"][:4], example["faces"], times=[0.0, 1.0, 0.0, 3.0])


def test_unknown_input_kind(tmp_path):
    p = tmp_path / "frames.txt"
    p.write_text("1 2 3\n")
    with pytest.raises(InputError, match="unknown input kind"):
        open_input(p)
    with pytest.raises(InputError, match="no such file"):
        open_input(tmp_path / "missing.npz")
