"""Particle groups (spec section 16): the whole Sibernetic run in one archive, every particle of
every group within its bound, in Sibernetic's order, with its type code; the Sibernetic text
layout written back and read again; the npz written back under the input's keys."""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

import stretchskin
from conftest import written_minor
from stretchskin.cli import main
from stretchskin.encoder.api import EncodeOptions, encode_source
from stretchskin.ingest import open_input

FRAMES = 12


@pytest.fixture(scope="module")
def run(shared):
    """The shared Sibernetic npz cut to its first frames, and its arrays."""
    path = shared / "sibernetic" / "worm-alone-halfres.npz"
    src = open_input(path)
    src = dataclasses.replace(src, frame_count=FRAMES, times=src.times[:FRAMES])
    with np.load(path) as z:
        arrays = {k: z[k] for k in ("positions", "all_positions", "liquid_positions", "particle_ids",
                                    "all_particle_types", "particle_types")}
    return src, {k: (v[:FRAMES] if v.ndim == 3 else v) for k, v in arrays.items()}


@pytest.mark.parametrize("rel", [1e-3, 1e-4])
def test_every_particle_of_every_group_within_the_bound(run, rel):
    src, z = run
    res = encode_source(src, None, EncodeOptions(max_error_rel=rel), measure=False)
    a = stretchskin.open(res.data, verify=True)
    assert a.version == (1, written_minor(res.data)) and a.version[1] in (3, 4)
    assert [(g.name, g.kind_name, g.count) for g in a.groups] == [
        ("cuticle", "surface", 1421), ("interior", "interior", 869), ("liquid", "carried", 388)]
    bound = a.max_error
    assert bound == pytest.approx(rel * stretchskin.metrics.bbox_diagonal(z["positions"][0]))
    # every elastic particle back at its Sibernetic index, every liquid particle after them
    elastic = np.empty_like(z["all_positions"])
    liquid = None
    for g in a.groups:
        assert g.max_error == bound
        got = a.frames(group=g.name)
        assert got.shape == (FRAMES, g.count, 3) and got.dtype == np.float32
        if g.kind_name == "carried":
            liquid = got[:, g.ids - 2290]
            np.testing.assert_array_equal(g.ids, 2290 + np.arange(388))
        else:
            elastic[:, g.ids] = got
            np.testing.assert_array_equal(g.attribute, z["all_particle_types"][g.ids])     # the type codes
    np.testing.assert_array_equal(a.groups[0].ids, z["particle_ids"])
    assert np.abs(elastic.astype(np.float64) - z["all_positions"]).max() <= bound
    assert np.abs(liquid.astype(np.float64) - z["liquid_positions"]).max() <= bound
    # the surface is what it was: frames() without a group, the same as group 0
    np.testing.assert_array_equal(a.frames(), a.frames(group=0))
    assert [r["name"] for r in res.report["groups"]] == ["cuticle", "interior", "liquid"]
    assert sum(r["bytes"] for r in res.report["groups"]) == len(res.data)


def test_a_group_has_its_own_bound_and_the_encoder_is_deterministic(run):
    src, z = run
    opts = EncodeOptions(max_error_rel=1e-3, group_max_error={"liquid": 1.0})
    data = encode_source(src, None, opts, measure=False).data
    assert encode_source(src, None, opts, measure=False).data == data
    a = stretchskin.open(data)
    liquid = a.group("liquid")
    assert liquid.max_error == 1.0 and a.group("interior").max_error == a.max_error < 1.0
    err = np.abs(a.frames(group="liquid").astype(np.float64) - z["liquid_positions"]).max()
    assert a.max_error < err <= 1.0                      # the looser bound is used, and kept
    with pytest.raises(stretchskin.errors.InputError, match="no group named vapour"):
        encode_source(src, None, EncodeOptions(group_max_error={"vapour": 1.0}), measure=False)
    surface_only = encode_source(src, None, EncodeOptions(max_error_rel=1e-3, groups=False), measure=False).data
    b = stretchskin.open(surface_only)
    assert b.version == (1, written_minor(surface_only)) and b.version[1] in (2, 4) and len(b.groups) == 1


def test_the_sibernetic_text_layout_round_trip(shared, tmp_path, capsys):
    """raw-sample/ as a folder -> encode -> decode --sibernetic -> ingest again: every particle
    within the bound, the layout of Sibernetic's own file (header, line counts, columns)."""
    raw = shared / "sibernetic" / "raw-sample"
    ssk, out = tmp_path / "run.ssk", tmp_path / "decoded"
    assert main(["encode", str(raw), str(ssk), "--max-error-rel", "1e-3", "--quiet"]) == 0
    assert main(["decode", str(ssk), "--sibernetic", str(out)]) == 0
    assert "34086 particles in 4 groups" in capsys.readouterr().out
    assert main(["verify", str(ssk), str(raw), "--json"]) == 0         # every group within its bound
    report = json.loads(capsys.readouterr().out)
    assert [(g["name"], g["bound_kept"]) for g in report["groups"]] == [
        ("interior", True), ("liquid", True), ("boundary", True)]
    assert all(0 < g["max_abs_error"] <= g["bound"] for g in report["groups"])
    a = stretchskin.open(ssk)
    before, after = open_input(raw), open_input(out)
    assert after.frame_count == before.frame_count == 6
    np.testing.assert_array_equal(after.source_ids, before.source_ids)
    np.testing.assert_array_equal(after.attribute, before.attribute)
    assert np.abs(after.frames(0, 6).astype(np.float64) - before.frames(0, 6)).max() <= a.max_error
    for x, y in zip(after.groups, before.groups):
        assert (x.name, x.kind) == (y.name, y.kind)
        np.testing.assert_array_equal(x.ids, y.ids)
        np.testing.assert_array_equal(x.attribute, y.attribute)
        n = 1 if x.kind == "static" else 6
        assert np.abs(x.frames(0, n).astype(np.float64) - y.frames(0, n)).max() <= a.max_error
    ours = (out / "position_buffer.txt").read_text().splitlines()
    theirs = (raw / "position_buffer.txt").read_text().splitlines()
    assert len(ours) == len(theirs) and ours[:11] == theirs[:11]            # header: box, counts, dt, log step
    assert [len(line.split("\t")) for line in ours[11:]] == [len(line.split("\t")) for line in theirs[11:]]
    assert [line.split("\t")[3] for line in ours[11:]] == [line.split("\t")[3] for line in theirs[11:]]  # types
    membranes = (out / "membranes_buffer.txt").read_text().splitlines()
    assert membranes[0] == (raw / "membranes_buffer.txt").read_text().splitlines()[0]
    # the triangles are Sibernetic's (as sets of particles), whatever their order and first corner
    mine = {frozenset(map(int, line.split())) for line in membranes[1:]}
    orig = {frozenset(map(int, line.split())) for line in (raw / "membranes_buffer.txt").read_text().splitlines()[1:]}
    assert mine == orig


def test_the_npz_is_written_under_the_inputs_keys(run, tmp_path):
    src, z = run
    ssk, npz = tmp_path / "run.ssk", tmp_path / "run.npz"
    ssk.write_bytes(encode_source(src, None, EncodeOptions(max_error_rel=1e-3), measure=False).data)
    assert main(["decode", str(ssk), str(npz)]) == 0
    bound = stretchskin.open(ssk).max_error
    with np.load(npz) as d:
        for key in ("positions", "all_positions", "liquid_positions"):
            assert np.abs(d[key].astype(np.float64) - z[key]).max() <= bound, key
        np.testing.assert_array_equal(d["particle_ids"], z["particle_ids"])
        np.testing.assert_array_equal(d["all_particle_types"], z["all_particle_types"])
        np.testing.assert_array_equal(d["liquid_ids"], 2290 + np.arange(388))
    again = open_input(npz)                       # and it reads back with its groups
    assert [g.name for g in again.groups] == ["interior", "liquid"]
    assert main(["decode", str(ssk), str(tmp_path / "liquid.f32"), "--group", "liquid"]) == 0
    raw = np.fromfile(tmp_path / "liquid.f32", dtype="<f4").reshape(FRAMES, 388, 3)
    assert np.abs(raw.astype(np.float64) - z["liquid_positions"]).max() <= bound


def test_a_url_reads_every_group_like_the_file(run, tmp_path):
    src, _ = run
    ssk = tmp_path / "run.ssk"
    ssk.write_bytes(encode_source(src, None, EncodeOptions(max_error_rel=1e-3, block_frames=4), measure=False).data)
    local, remote = stretchskin.open(ssk), stretchskin.open("file://" + os.fspath(ssk))
    for g in range(len(local.groups)):
        np.testing.assert_array_equal(remote.frames(5, 9, group=g), local.frames(5, 9, group=g))


@pytest.mark.parametrize("method", ["surface", "bone", "harmonic"])
def test_group_weights_are_convex_and_follow_the_nearest_surface(run, method):
    """Every weighting gives each particle weights >= 0 summing to 1 on real bones; an interior
    particle mostly follows the bones of the surface around it (its nearest vertex's main bone
    among its own), and a particle at a surface vertex takes that vertex's weights."""
    from scipy.spatial import cKDTree
    from stretchskin.encoder.api import prepare
    from stretchskin.encoder.groups import group_weights
    src, z = run
    rig = prepare(src, EncodeOptions(max_error_rel=1e-3, groups=False)).rb.rig
    interior = z["all_positions"][0][np.setdiff1d(np.arange(2290), z["particle_ids"])].astype(np.float64)
    idx, w = group_weights(interior, rig, method)
    assert (w >= 0).all() and np.allclose(w.sum(1), 1.0) and (idx < rig.bone_count).all()
    near = cKDTree(rig.vertices).query(interior)[1]
    main = rig.weight_indices[near, np.argmax(rig.weight_values[near], axis=1)]
    assert (idx == main[:, None]).any(1).mean() > 0.9
    at_vertex = np.asarray(rig.vertices[:50], dtype=np.float64)
    idx, w = group_weights(at_vertex, rig, method)
    top = rig.weight_indices[np.arange(50), np.argmax(rig.weight_values[:50], axis=1)]
    assert (idx[:, 0] == top).mean() > 0.9


def test_a_callers_vertex_limit_bounds_every_group():
    """Spec 16.1: Count above the caller's limit on N is LIMIT, before anything is allocated."""
    from conftest import VECTORS
    from stretchskin.container import layout
    from stretchskin.decode.groups import parse_groups
    a = stretchskin.open(VECTORS / "valid" / "groups-implied-surface.ssk")       # one group of 30 particles
    args = (a._table.groups, a.rig.vertex_count, a.rig.bone_count, a.groups[0].ids, a.max_error)
    assert [g.count for g in parse_groups(*args, layout.Limits(max_vertices=30), 3)] == [1422, 30]
    with pytest.raises(stretchskin.errors.LimitError, match="PGRP 0: Count 30 is above the limit 29"):
        parse_groups(*args, layout.Limits(max_vertices=29), 3)


def test_verify_finds_a_group_beyond_its_bound(run, tmp_path, capsys):
    src, z = run
    ssk = tmp_path / "run.ssk"
    ssk.write_bytes(encode_source(src, None, EncodeOptions(max_error_rel=1e-3), measure=False).data)
    arrays = dict(positions=z["positions"], all_positions=z["all_positions"], particle_ids=z["particle_ids"],
                  all_particle_types=z["all_particle_types"], liquid_positions=z["liquid_positions"].copy(),
                  faces=np.load(src.name)["faces"])
    np.savez(tmp_path / "same.npz", **arrays)
    assert main(["verify", str(ssk), str(tmp_path / "same.npz")]) == 0
    arrays["liquid_positions"][5, 17, 1] += 1.0                     # one liquid particle moved in one frame
    np.savez(tmp_path / "moved.npz", **arrays)
    capsys.readouterr()
    assert main(["verify", str(ssk), str(tmp_path / "moved.npz")]) == 1
    out = capsys.readouterr()
    assert "group liquid   carried, 388 particles" in out.out and "BROKEN" in out.out
    assert "beyond group liquid's bound" in out.err


def test_groups_from_arrays_and_what_the_encoder_refuses(run):
    """stretchskin.encode(..., groups=[...]): in-memory groups with default ids (after the
    surface's), a static group given once; duplicate ids, a wrong shape and an unknown kind are
    InputErrors before anything is written."""
    src, z = run
    interior = np.setdiff1d(np.arange(2290), z["particle_ids"])
    box = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 50.0, 0.0]], dtype=np.float32)
    groups = [{"name": "liquid", "kind": "carried", "positions": z["liquid_positions"]},
              {"name": "box", "kind": "static", "positions": box, "attribute": [3.0, 3.0, 3.0]}]
    data = stretchskin.encode(z["positions"], src.faces, max_error_rel=1e-3, groups=groups,
                              attribute=z["particle_types"], surface_name="cuticle")
    a = stretchskin.open(data)
    assert [(g.name, g.kind_name, g.count) for g in a.groups] == [("cuticle", "surface", 1421), ("liquid", "carried", 388),
                                                                  ("box", "static", 3)]
    np.testing.assert_array_equal(a.group("liquid").ids, 1421 + np.arange(388))     # after the surface's 0..N-1
    np.testing.assert_array_equal(a.groups[0].attribute, z["particle_types"])
    assert np.abs(a.frames(group="liquid").astype(np.float64) - z["liquid_positions"]).max() <= a.max_error
    assert np.abs(a.frames(3, 5, group="box") - box).max() <= a.max_error
    bad = [({"name": "in", "kind": "interior", "positions": z["all_positions"][:, interior], "ids": interior},
            "belongs to two particles"),                      # Sibernetic indices against the default 0..N-1
           ({"name": "in", "kind": "interior", "positions": z["all_positions"][:5]}, "expected positions"),
           ({"name": "in", "kind": "vapour", "positions": z["liquid_positions"]}, "kind 'vapour'")]
    for group, message in bad:
        with pytest.raises(stretchskin.InputError, match=message):
            stretchskin.encode(z["positions"], src.faces, groups=[group])


def test_export_gltf_says_the_groups_are_left_out(tmp_path, capsys):
    from conftest import VECTORS
    assert main(["export-gltf", str(VECTORS / "valid" / "groups.ssk"), str(tmp_path / "g.glb")]) == 0
    out = capsys.readouterr().out
    assert "3 other particle group(s) (interior: 40, liquid: 30, boundary: 50 particles) are left out" in out
