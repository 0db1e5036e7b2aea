"""Encoding on dask.distributed: a LocalCluster of 2 worker processes on 127.0.0.1.

The block-parallel encode of one input (the real Sibernetic worm ping-ponged to 320 frames,
several blocks and ranges) gives the bytes of the one-process encode, with and without the
residual layer, from a file and from arrays; an error in a range on a worker reaches the
caller with its frame and leaves no file; ``encode_many`` and ``encode IN... --out-dir``
encode every good input (the bytes of a single encode), report each bad one by its input and
error, and leave no partial file; without dask the paths that need it say so in one line.
"""
from __future__ import annotations

import sys

import distributed
import numpy as np
import pytest

import stretchskin
from stretchskin.cli import main
from stretchskin.encoder.api import EncodeOptions, encode_source, prepare
from stretchskin.encoder.parallel import encode_many, output_name
from stretchskin.errors import InputError
from stretchskin.ingest import from_arrays, open_input, with_conventions

FRAMES = 320


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def worm(shared):
    """The worm's 157 frames ping-ponged to FRAMES: positions, faces and the npz's extras."""
    with np.load(shared / "sibernetic" / "worm-alone-halfres.npz") as z:
        p, faces = z["positions"], z["faces"]
        extras = {"dt": z["dt"], "simulation_scale_m": z["simulation_scale_m"], "particle_ids": z["particle_ids"]}
    period = 2 * len(p) - 2
    idx = np.arange(FRAMES) % period
    idx = np.where(idx < len(p), idx, period - idx)
    return p[idx], faces, extras


@pytest.fixture(scope="module")
def worm_npz(worm, tmp_path_factory):
    positions, faces, extras = worm
    path = tmp_path_factory.mktemp("worm") / "worm320.npz"
    np.savez(path, positions=positions, faces=faces, **extras)
    return path


def test_block_parallel_encode_from_a_file_is_the_one_process_encode(client, worm_npz, tmp_path):
    source = with_conventions(open_input(worm_npz))
    options = EncodeOptions()                                  # the residual layer, blocks of 128
    one = encode_source(source, None, options)
    many = encode_source(source, tmp_path / "par.ssk", options, client=client)
    assert (tmp_path / "par.ssk").read_bytes() == one.data
    assert many.report["ranges"] == 3                          # 128 + 128 + 64 frames on 2 workers
    a = stretchskin.open(one.data)
    assert a.header.block_count == 3 and a.has_residual
    # the report merges the ranges' measures: the bound holds, the same outliers are named
    assert many.report["max_abs_error"] <= many.report["bound"]
    assert many.report["outlier_vertices"] == one.report["outlier_vertices"]
    assert many.report["residual_bytes"] == one.report["residual_bytes"]
    assert np.isclose(many.report["rmse"], one.report["rmse"], rtol=1e-9)


def test_block_parallel_encode_of_arrays_without_residual(client, worm):
    positions, faces, _ = worm
    # blocks of 48 frames with fitting chunks of 64: ranges start at multiples of 192
    one = stretchskin.encode(positions, faces, residual=False, block_frames=48)
    par = stretchskin.encode(positions, faces, residual=False, block_frames=48, client=client)
    assert par == one
    prep = prepare(from_arrays(positions[:40], faces), EncodeOptions(residual=False, block_frames=48, stretch="none"))
    assert prep.range_unit == 192
    big = prep.ranges(4)
    assert big == [(0, 40)]


def test_an_error_in_a_range_on_a_worker_names_its_frame_and_leaves_no_file(client, worm, tmp_path):
    positions, faces, _ = worm
    bad = positions.copy()
    bad[300, 7] = np.nan                       # in the last range; the rig is built without it
    source = from_arrays(bad, faces)
    out = tmp_path / "bad.ssk"
    with pytest.raises(InputError) as err:
        encode_source(source, out, EncodeOptions(stretch="none"), client=client)
    assert err.value.frame == 300 and "expected finite coordinates" in str(err.value)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def inputs(worm, tmp_path_factory):
    """Two good inputs (real worm slices), one with a NaN frame, one missing."""
    positions, faces, extras = worm
    d = tmp_path_factory.mktemp("inputs")
    np.savez(d / "first.npz", positions=positions[:24], faces=faces, **extras)
    np.savez(d / "second.npz", positions=positions[40:64], faces=faces, **extras)
    broken = positions[:8].copy()
    broken[3, 0] = np.nan
    np.savez(d / "broken.npz", positions=broken, faces=faces)
    return [d / "first.npz", d / "broken.npz", d / "second.npz", d / "missing.npz"]


def test_encode_many_on_the_cluster_lands_the_good_outputs_and_names_the_failures(client, inputs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    done = encode_many(inputs, out, client=client, max_error_rel=1e-3)
    assert [o.ok for o in done] == [True, False, True, False]
    assert [o.output for o in done] == [str(out / n) for n in ("first.ssk", "broken.ssk", "second.ssk", "missing.ssk")]
    assert done[1].code == 20 and "broken.npz" in done[1].error and "frame 3" in done[1].error
    assert done[3].code == 74 and "missing.npz" in done[3].error
    assert sorted(p.name for p in out.iterdir()) == ["first.ssk", "second.ssk"]       # no partial file
    # each output is the single encode of its input
    single = tmp_path / "single.ssk"
    assert main(["encode", str(inputs[0]), str(single), "--max-error-rel", "1e-3", "--quiet"]) == 0
    assert (out / "first.ssk").read_bytes() == single.read_bytes()
    assert done[0].report["frames"] == 24 and done[0].report["archive_bytes"] == single.stat().st_size


def test_the_command_line_many_form_joins_a_scheduler_and_prints_a_line_per_failure(client, inputs, tmp_path,
                                                                                    capsys):
    out = tmp_path / "cli"
    out.mkdir()
    address = client.scheduler.address
    status = main(["encode", *map(str, inputs), "--out-dir", str(out), "--scheduler", address, "--quiet",
                   "--max-error-rel", "1e-3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 20                                        # the first failure's (BAD_INPUT)
    assert len(err) == 2 and "broken.npz" in err[0] and "missing.npz" in err[1]
    assert sorted(p.name for p in out.iterdir()) == ["first.ssk", "second.ssk"]
    again = main(["encode", str(inputs[0]), "--out-dir", str(out), "--quiet"])      # exists, no -f
    assert again == 73 and "already exists" in capsys.readouterr().err


def test_encode_many_in_one_process_and_its_checks(inputs, tmp_path):
    done = encode_many(inputs[:2], tmp_path, max_error_rel=1e-3)          # no cluster: no dask needed
    assert [o.ok for o in done] == [True, False]
    assert output_name("runs/a.npz") == "a.ssk" and output_name("frames/*.obj") == "frames.ssk"
    assert output_name("sim/run7/") == "run7.ssk" and output_name("sim/run7/position_buffer.txt") == "run7.ssk"
    with pytest.raises(InputError, match="both be written"):
        encode_many([inputs[0], inputs[0]], tmp_path)
    with pytest.raises(InputError, match="option bones"):
        encode_many(inputs[:1], tmp_path, bones=0)


def test_without_dask_the_cluster_paths_say_so_in_one_line(inputs, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)          # as if the scale extra were not installed
    status = main(["encode", str(inputs[0]), str(tmp_path / "x.ssk"), "--workers", "2", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 69 and len(err) == 1 and "stretchskin[scale]" in err[0]
    assert not (tmp_path / "x.ssk").exists()
    with pytest.raises(ModuleNotFoundError, match="scale"):
        encode_many(inputs[:1], tmp_path, workers=2)
    # everything else still works
    assert main(["encode", str(inputs[0]), str(tmp_path / "y.ssk"), "--quiet"]) == 0


def test_block_parallel_encode_of_every_particle_group_is_the_one_process_encode(client, shared, tmp_path):
    """Particle groups (spec 16) on the cluster: the interior and liquid groups' PBLK chunks are
    coded by the workers' ranges, to the bytes of the one-process encode."""
    with np.load(shared / "sibernetic" / "worm-alone-halfres.npz") as z:
        keys = ("positions", "all_positions", "liquid_positions")
        arrays = {k: np.concatenate([z[k], z[k][-2:-37:-1]]) for k in keys}                # 192 frames
        arrays.update(faces=z["faces"], particle_ids=z["particle_ids"], all_particle_types=z["all_particle_types"])
    path = tmp_path / "groups.npz"
    np.savez(path, **arrays)
    source = with_conventions(open_input(path))
    options = EncodeOptions(max_error_rel=1e-3, block_frames=64)          # 3 ranges of 64 frames
    one = encode_source(source, None, options)
    many = encode_source(source, None, options, client=client)
    assert many.data == one.data and many.report["ranges"] == 3
    assert many.report["groups"] == one.report["groups"]
    a = stretchskin.open(many.data)
    assert [g.name for g in a.groups] == ["cuticle", "interior", "liquid"]
    ids = a.group("interior").ids
    assert np.abs(a.frames(group="interior").astype(np.float64) - arrays["all_positions"][:, ids]).max() <= a.max_error
