"""Cross-binding agreement: the Python, C and TypeScript decoders decode every valid
vector to the same positions within the spec's tolerance. Both other decoders are built by
./setup.sh (bindings/c/build/ssk-decode, bindings/ts/dist); a missing build fails, never skips."""
from __future__ import annotations

import argparse
import shutil
import subprocess

import numpy as np
import pytest

import stretchskin
from conftest import ROOT, VECTORS, read_manifest
from test_vectors import tolerance

VALID = [r for r in read_manifest() if r["expect"] == "ok"]
C_DECODER = ROOT / "bindings" / "c" / "build" / "ssk-decode"
TS_DECODER = ROOT / "bindings" / "ts" / "dist" / "src" / "cli" / "ssk-decode.js"


def decoders():
    if not C_DECODER.exists():
        pytest.fail(f"{C_DECODER} is missing: run ./setup.sh --no-demo")
    if not TS_DECODER.exists():
        pytest.fail(f"{TS_DECODER} is missing: run ./setup.sh --no-demo")
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed")
    return {"c": [str(C_DECODER)], "ts": [node, str(TS_DECODER)]}


@pytest.mark.parametrize("row", VALID, ids=[r["path"] for r in VALID])
def test_all_decoders_agree(row, tmp_path):
    path = VECTORS / row["path"]
    a = stretchskin.open(path)
    py = a.frames()
    tau = tolerance(a, list(range(a.frame_count)), py)[:, None, None]
    outputs = {}
    for name, cmd in decoders().items():
        out = tmp_path / f"{name}.f32"
        proc = subprocess.run(cmd + [str(path), str(out)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, f"{name}: {proc.stderr}"
        outputs[name] = np.fromfile(out, dtype="<f4").reshape(py.shape)
        assert (np.abs(outputs[name].astype(np.float64) - py) <= tau).all(), f"{name} differs from Python"
    assert (np.abs(outputs["c"].astype(np.float64) - outputs["ts"]) <= 2 * tau).all()


@pytest.mark.parametrize("frames", ["1:3", "0:1"])
def test_frame_ranges_agree(frames, tmp_path):
    path = VECTORS / "valid" / "worm-scaled.ssk"
    lo, hi = map(int, frames.split(":"))
    py = stretchskin.open(path).frames(lo, hi)
    for name, cmd in decoders().items():
        out = tmp_path / f"{name}.f32"
        proc = subprocess.run(cmd + [str(path), str(out), "--frames", frames], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, f"{name}: {proc.stderr}"
        got = np.fromfile(out, dtype="<f4").reshape(py.shape)
        assert np.abs(got.astype(np.float64) - py).max() < 1e-3


DIFFERENTIAL = ROOT / "bindings" / "c" / "fuzz" / "differential"


@pytest.mark.parametrize("path,code", [
    (VECTORS / "invalid/crc-SKIN.ssk", 5), (VECTORS / "invalid/skin-weights-sum.ssk", 6),
    (VECTORS / "invalid/bad-signature.ssk", 1),
    # the differential fuzz's Draco-version inputs: Debian's Draco 1.5.5 decodes their bind pose
    (DIFFERENTIAL / "draco-byte47.ssk", 10), (DIFFERENTIAL / "draco-byte66.ssk", 10),
    (DIFFERENTIAL / "draco-byte66-fblk.ssk", 10),
    # STRM's Block_Offset constraint is checked before RSDL's reserved bytes (file order)
    (DIFFERENTIAL / "strm-offset-rsdl-reserved.ssk", 6)], ids=lambda v: getattr(v, "name", str(v)))
def test_all_decoders_reject_with_the_same_code(path, code, tmp_path):
    for name, cmd in decoders().items():
        proc = subprocess.run(cmd + [str(path), str(tmp_path / "x.f32")], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode != 0, name
        assert not (tmp_path / "x.f32").exists(), f"{name} left a partial output file"
        assert stretchskin.errors.CODES[code].name in proc.stderr, f"{name}: {proc.stderr}"


def test_a_wide_block_is_decoded_by_every_binding(tmp_path):
    """One block of 4096 bones x 1024 frames (every width 0): legal (spec section 12 has no bound
    on B n), though one binding refused it with a decoded-size limit of its own. Each decoder
    gives frame 700 (the rest pose) without a LIMIT; not a conformance vector, because decoding
    all of its 2^22 bone-frames in every conformance and prefix test costs minutes."""
    import make_memory_cases as mc
    rig, bind = mc.triangle((0, 2048, 4095))
    data = mc.assemble(mc.before_strm(rig, bind, 1024, 0.1), mc.strm_head(1024, 1),
                       [(0, 1024, mc.fblk(0, 1024, 0, [0] * 6, mc.zstd_compressor().compress(b"")))])
    path = tmp_path / "wide.ssk"
    path.write_bytes(data)
    py = stretchskin.open(path).frames(700, 701)
    np.testing.assert_array_equal(py[0], stretchskin.open(path).rig.vertices)
    for name, cmd in decoders().items():
        out = tmp_path / f"{name}.f32"
        proc = subprocess.run(cmd + [str(path), str(out), "--frames", "700:701"], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, f"{name}: {proc.stderr}"
        np.testing.assert_array_equal(np.fromfile(out, dtype="<f4").reshape(py.shape), py)


def batch_decoders():
    """The C, TypeScript and streamed TypeScript batch decoders of tools/difffuzz.py."""
    import difffuzz
    args = argparse.Namespace(c=difffuzz.C_BATCH, ts=difffuzz.TS_BATCH, ts_stream=True, extra=[], timeout=60.0)
    return difffuzz.batch_decoders(args)


GROUP_VECTORS = [r for r in VALID if (VECTORS / r["path"].replace(".ssk", ".groups.json")).exists()]


@pytest.mark.parametrize("row", GROUP_VECTORS, ids=[r["path"] for r in GROUP_VECTORS])
def test_all_decoders_agree_on_every_particle_group(row, tmp_path):
    """The batch decoders (tools/difffuzz.py's protocol: the surface's frames, then every other
    group's, [F, G, 3] each) give every group of a vector with particle groups (spec 16) as
    Python does, within the spec's tolerance."""
    import difffuzz
    assert len(GROUP_VECTORS) >= 2
    path = tmp_path / "v.ssk"
    path.write_bytes((VECTORS / row["path"]).read_bytes())
    code, frames, tau = difffuzz.decode_python(path.read_bytes(), 60.0)
    assert code == 0 and isinstance(frames, list) and len(frames) == len(stretchskin.open(path).groups)
    for batch in batch_decoders():
        try:
            got = batch.decode(path)
        finally:
            batch.stop()
        assert got == 0, batch.name
        others = {batch.name: got}
        why, _ = difffuzz.compare(path, code, frames, tau, others, {"ts-stream"} & {batch.name})
        assert why is None, f"{batch.name}: {why}"


@pytest.mark.parametrize("row", GROUP_VECTORS, ids=[r["path"] for r in GROUP_VECTORS])
def test_ssk_decode_gives_each_group(row, tmp_path):
    """``ssk-decode IN OUT --group NAME`` of every binding: the group's frames as Python decodes
    them; an unknown name is a usage error (64)."""
    path = VECTORS / row["path"]
    a = stretchskin.open(path)
    tau = tolerance(a, list(range(a.frame_count)), a.frames())[:, None, None]
    for name, cmd in decoders().items():
        for g in a.groups:
            out = tmp_path / f"{name}-{g.name}.f32"
            proc = subprocess.run(cmd + [str(path), str(out), "--group", g.name], capture_output=True, text=True,
                                  timeout=120)
            assert proc.returncode == 0, f"{name} {g.name}: {proc.stderr}"
            py = a.frames(group=g.name)
            got = np.fromfile(out, dtype="<f4").reshape(py.shape)
            assert (np.abs(got.astype(np.float64) - py) <= tau).all(), f"{name} {g.name}"
        proc = subprocess.run(cmd + [str(path), str(tmp_path / "x.f32"), "--group", "vapour"], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 64 and "vapour" in proc.stderr, name


def test_batch_decoders_meet_faults_in_the_same_order():
    """The differential fuzz's two-block reproducer: block 0's liquid PBLK names the wrong group
    (CORRUPT), block 1's RBLK has Packing 3 (RESERVED; a Reserved byte before 1.4). Either code conforms (spec
    section 3); every batch decoder decodes group by group, the surface first, so each meets the
    RBLK first."""
    import difffuzz
    path = DIFFERENTIAL / "groups-two-block-faults.ssk"
    assert difffuzz.decode_python(path.read_bytes(), 60.0)[0] == 3
    for batch in batch_decoders():
        try:
            assert batch.decode(path) == 3, batch.name
        finally:
            batch.stop()
