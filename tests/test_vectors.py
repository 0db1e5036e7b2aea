"""Conformance: every vector in tests/vectors/manifest.tsv (spec sections 2-13)."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

import stretchskin
from stretchskin.container import layout
from conftest import VECTORS, read_manifest, written_minor

ROWS = read_manifest()
VALID = [r for r in ROWS if r["expect"] == "ok"]
INVALID = [r for r in ROWS if r["expect"] == "error"]


def tolerance(a, frames: list[int], expected: np.ndarray) -> np.ndarray:
    """tau_f = 1e-5 D + 1e-6 (X_f + T_f) per frame (spec section 10), from the archive's float64
    bone matrices and the expected frames: for the archived manifests, which have no tau column."""
    rest = a.rig.vertices.astype(np.float64)
    d = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    t = np.array([np.abs(a.bone_matrices(f, f + 1)[..., 3]).max() for f in frames])
    return 1e-5 * d + 1e-6 * (np.abs(expected).reshape(len(expected), -1).max(1) + t)


def manifest_tau(row) -> np.ndarray:
    return np.array([float(x) for x in row["tau"].split(",")])


def test_manifest_is_complete():
    assert len(VALID) >= 4 and len(INVALID) >= 20
    for r in ROWS:
        data = (VECTORS / r["path"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == r["sha256"], r["path"]


@pytest.mark.parametrize("row", VALID, ids=[r["path"] for r in VALID])
def test_valid_vector_decodes(row):
    a = stretchskin.open(VECTORS / row["path"], verify=True)
    frames = [int(x) for x in row["frames"].split(",")]
    expected = np.fromfile(VECTORS / row["path"].replace(".ssk", ".expected.f32"), dtype="<f4")
    expected = expected.reshape(len(frames), a.rig.vertex_count, 3)
    everything = a.frames()
    assert everything.shape == (a.frame_count, a.rig.vertex_count, 3) and everything.dtype == np.float32
    got = everything[frames]
    err = np.abs(got.astype(np.float64) - expected).reshape(len(frames), -1).max(1)
    tau = manifest_tau(row)
    assert len(tau) == len(frames) and (err <= tau).all(), (err, tau)
    # the column is the formula of spec 10 (X_f from the exact frame, here its float32 rounding)
    np.testing.assert_allclose(tau, tolerance(a, frames, expected), rtol=1e-6)
    if a.has_residual:
        # float64 prediction (spec 10, tau_r) and one rounding: within one float32 step of the
        # expected, which is the reference result rounded to float32
        ulp = np.spacing(np.abs(expected).astype(np.float32)).astype(np.float64)
        assert (np.abs(got.astype(np.float64) - expected) <= ulp).all()
    for i, f in enumerate(frames):          # random access gives the same frames
        np.testing.assert_array_equal(a.frame(f), got[i])
    sidecar = VECTORS / row["path"].replace(".ssk", ".groups.json")
    assert sidecar.exists() == bool(a._table.groups)        # a file with particle groups (spec 16)
    if sidecar.exists():
        check_group_sidecars(a, sidecar, frames, tau)


def check_group_sidecars(a, sidecar, frames, tau):
    """The groups of spec section 16 as NAME.groups.json lists them, and their listed frames as
    NAME.groups.f32 holds them (within one float32 step: float64 prediction, one rounding)."""
    import json
    listed = json.loads(sidecar.read_text())["groups"]
    assert [(g.name, g.kind, g.count, g.max_error) for g in a.groups] == \
        [(g["name"], g["kind"], g["count"], g["max_error"]) for g in listed]
    for g, want in zip(a.groups, listed):
        assert g.ids.tolist() == want["ids"]
        assert (g.attribute is None) == (want["attribute"] is None)
        if g.attribute is not None:
            np.testing.assert_array_equal(g.attribute, np.float32(want["attribute"]))
    expected = np.fromfile(str(sidecar).replace(".json", ".f32"), dtype="<f4")
    at = 0
    for i, f in enumerate(frames):
        for g in a.groups[1:]:
            want = expected[at:at + 3 * g.count].reshape(g.count, 3).astype(np.float64)
            at += 3 * g.count
            got = a.frame(f, group=g.name).astype(np.float64)
            ulp = np.spacing(np.abs(want).astype(np.float32)).astype(np.float64)
            assert (np.abs(got - want) <= np.minimum(ulp, tau[i])).all(), (g.name, f)
    assert at == expected.size


@pytest.mark.parametrize("name", ["residual-split", "residual-scaled", "residual-outlier"])
def test_residual_vector_keeps_its_bound(name):
    """tools/make_vectors.py rebuilds the residual vectors' input positions; every decoded
    coordinate of every frame is within the archive's Max_Error of them (spec section 11)."""
    import make_vectors
    inputs = make_vectors.residual_inputs()
    _, _, x, bound, _ = inputs[name]
    a = stretchskin.open(VECTORS / "valid" / f"{name}.ssk")
    assert a.version == (1, written_minor((VECTORS / "valid" / f"{name}.ssk").read_bytes())) and a.max_error == bound
    err = np.abs(a.frames().astype(np.float64) - x.astype(np.float64))
    assert err.max() <= bound
    assert err.max() > 0.4 * bound             # the grid is as coarse as the bound allows
    assert make_vectors.residual_vector(name, inputs) == (VECTORS / "valid" / f"{name}.ssk").read_bytes()


def decode_all(a):
    """Every frame of every particle group (the surface first): a full decode (spec 13)."""
    return [a.frames(group=g) for g in range(len(a.groups))]


@pytest.mark.parametrize("row", INVALID, ids=[r["path"] for r in INVALID])
def test_invalid_vector_raises_its_code(row):
    data = (VECTORS / row["path"]).read_bytes()
    with pytest.raises(stretchskin.StretchSkinError) as info:
        decode_all(stretchskin.open(data))
    assert info.value.code == int(row["code"]), f"{row['path']}: {info.value}"
    assert type(info.value).name == row["error"]


@pytest.mark.parametrize("row", VALID, ids=[r["path"] for r in VALID])
def test_every_prefix_is_truncated(row):
    data = (VECTORS / row["path"]).read_bytes()
    for n in range(len(data)):
        try:
            decode_all(stretchskin.open(data[:n]))
        except stretchskin.TruncatedError:
            continue
        except stretchskin.StretchSkinError as exc:
            pytest.fail(f"prefix of {n} bytes raised {exc!r}, expected TRUNCATED")
        pytest.fail(f"prefix of {n} of {len(data)} bytes decoded without error")


def test_files_and_file_objects_decode_like_bytes(tmp_path):
    path = VECTORS / "valid" / "worm-scaled.ssk"
    from_bytes = stretchskin.open(path.read_bytes()).frames()
    with open(path, "rb") as f:
        np.testing.assert_array_equal(stretchskin.open(f).frames(), from_bytes)
    np.testing.assert_array_equal(stretchskin.open(str(path)).frames(), from_bytes)


ARCHIVED = sorted((VECTORS / "archive").glob("*/manifest.tsv"))


def test_archive_folder_exists():
    assert ARCHIVED, "tests/vectors/archive/<version>/ must hold the vectors of every released version"


@pytest.mark.parametrize("manifest", ARCHIVED, ids=[m.parent.name for m in ARCHIVED])
def test_archived_versions_still_decode(manifest):
    lines = manifest.read_text().splitlines()
    keys = lines[0].split("\t")
    rows = [dict(zip(keys, line.split("\t"))) for line in lines[1:]]
    assert rows
    archived_minor = int(manifest.parent.name.split(".")[1])
    for row in rows:
        path = manifest.parent / row["path"]
        data = path.read_bytes()
        assert hashlib.sha256(data).hexdigest() == row["sha256"], "archived vectors never change"
        if data[9] >= layout.VERSION_MINOR_CHECKSUM > archived_minor:
            # a pre-1.2 vector claiming a later minor version without zstd checksums (the
            # minor-version vector) is CORRUPT since 1.2 made the checksum required there
            with pytest.raises(stretchskin.CorruptError, match="required from specification 1.2"):
                stretchskin.open(data)
            continue
        a = stretchskin.open(path)
        frames = [int(x) for x in row["frames"].split(",")]
        expected = np.fromfile(str(path).replace(".ssk", ".expected.f32"), dtype="<f4")
        expected = expected.reshape(len(frames), a.rig.vertex_count, 3)
        got = a.frames()[frames]
        err = np.abs(got.astype(np.float64) - expected).reshape(len(frames), -1).max(1)
        tau = manifest_tau(row) if "tau" in row else tolerance(a, frames, expected)
        assert (err <= tau).all(), (row["path"], err)


def test_large_translations_need_the_translation_term():
    """valid/large-translation: T_f >> X_f. The decoder's float32 output meets the manifest's
    tau_f against a float64 recomputation; float32 blending of the matrices (what GPU skinning
    does) would not meet the tolerance without T_f, 1e-5 D + 1e-6 X_f."""
    from stretchskin.decode.skinning import positions_exact
    row = next(r for r in VALID if r["path"] == "valid/large-translation.ssk")
    a = stretchskin.open(VECTORS / row["path"])
    m = a.bone_matrices()
    exact = positions_exact(a.rig.vertices, a.rig.weight_indices, a.rig.weight_values, m)
    x = np.abs(exact).reshape(a.frame_count, -1).max(1)
    t = np.abs(m[..., 3]).reshape(a.frame_count, -1).max(1)
    assert (t > 20 * x).all()
    tau = manifest_tau(row)
    err = np.abs(a.frames().astype(np.float64) - exact).reshape(a.frame_count, -1).max(1)
    assert (err <= tau).all(), (err, tau)
    blend = np.einsum("nk,fnkij->fnij", a.rig.weight_values.astype(np.float32),
                      m.astype(np.float32)[:, a.rig.weight_indices])
    gpu = np.einsum("fnij,nj->fni", blend[..., :3], a.rig.vertices) + blend[..., 3]
    gpu_err = np.abs(gpu.astype(np.float64) - exact).reshape(a.frame_count, -1).max(1)
    rest = a.rig.vertices.astype(np.float64)
    without_t = 1e-5 * np.linalg.norm(rest.max(0) - rest.min(0)) + 1e-6 * x
    assert (gpu_err <= tau).all() and (gpu_err > without_t).any(), (gpu_err, without_t)


def test_integer_frame_times_compare_exactly():
    """valid/meta-times-2p53: times [2^53, 2^53 + 1] as integers are strictly increasing
    (spec section 4 compares them exactly), though equal as float64."""
    a = stretchskin.open(VECTORS / "valid" / "meta-times-2p53.ssk")
    assert a.metadata["times"] == [1 << 53, (1 << 53) + 1]
    assert np.asarray(a.times).tolist() == [2.0 ** 53, 2.0 ** 53]
    assert a.motion().times.tolist() == [2.0 ** 53, 2.0 ** 53]       # a decoded motion may repeat a time


UPGRADABLE = [p for m in ARCHIVED if m.parent.name in ("1.0", "1.1") for p in sorted(m.parent.glob("*.ssk"))
              if p.read_bytes()[9] < layout.VERSION_MINOR_CHECKSUM]


@pytest.mark.parametrize("path", UPGRADABLE, ids=[f"{p.parent.name}/{p.name}" for p in UPGRADABLE])
def test_upgrade_rewrites_old_files_as_1_2_with_the_same_frames(path):
    from stretchskin.commands.upgrade import upgrade
    data = path.read_bytes()
    out = upgrade(data)
    old, new = stretchskin.open(data), stretchskin.open(out, verify=True)        # minor 2: checksums required
    assert new.version == (1, 2) and old.version < (1, 2)
    np.testing.assert_array_equal(new.frames(), old.frames())
    assert [r.type for r in new.chunks] == [r.type for r in old.chunks]
    assert new.metadata == old.metadata and new.max_error == old.max_error
    assert upgrade(out) == out                                                 # a 1.2 file is a fixed point


def test_upgrade_command_writes_atomically(tmp_path):
    from stretchskin.cli import main
    source = VECTORS / "archive" / "1.0" / "worm-scaled.ssk"
    target = tmp_path / "up.ssk"
    assert main(["upgrade", str(source), str(target)]) == 0
    assert stretchskin.open(target).version == (1, 2)
    assert main(["upgrade", str(source), str(target)]) == stretchskin.errors.EXIT_EXISTS
    bad = tmp_path / "bad.ssk"
    bad.write_bytes((VECTORS / "invalid" / "fblk-zstd-checksum-damage.ssk").read_bytes())
    assert main(["upgrade", str(bad), str(tmp_path / "no.ssk")]) == stretchskin.CorruptError.code
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.ssk", "up.ssk"]
