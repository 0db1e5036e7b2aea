"""The stretchskin command line as a user meets it: --version, exit statuses, refusing to overwrite,
file modes, leftovers of killed writers, decode formats, clear messages for bad input and bad
files, frame rate and up axis of what encode writes, help texts; and the packaging (LICENSE)."""
from __future__ import annotations

import glob
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

import stretchskin
from stretchskin.cli import build_parser, main
from stretchskin.ingest import from_arrays, open_input

from conftest import ROOT, VECTORS, read_manifest

WORM = VECTORS / "valid" / "worm-100.ssk"           # 100 frames x 5695 vertices
OLD = b"an earlier file that must survive"
CLI = [sys.executable, "-m", "stretchskin.cli"]


def run_cli(*args, cwd=None, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300, **kwargs)


def left(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


@pytest.fixture(scope="module")
def worm8(tmp_path_factory, example):
    """The first 8 frames of the bundled example as an .npz (with its times, up and gravity)."""
    path = tmp_path_factory.mktemp("in") / "worm8.npz"
    np.savez(path, positions=example["positions"][:8], faces=example["faces"], times=example["times"][:8],
             up=example["up"], gravity=example["gravity"])
    return path


def npz(folder: Path, name: str, positions, faces, **extra) -> Path:
    path = folder / name
    np.savez(path, positions=np.asarray(positions, dtype=np.float32), faces=faces, **extra)
    return path


ENCODE_FAST = ["--quiet", "--bones", "6", "--stretch", "none"]


# --------------------------------------------------------------------------------------------- version

def test_version_from_the_one_place():
    from importlib.metadata import version
    proc = run_cli("--version")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"stretchskin {stretchskin.__version__}"
    assert version("stretchskin") == stretchskin.__version__          # the installed metadata agrees


# --------------------------------------------------------------------------------------------- overwrite

@pytest.mark.parametrize("command", ["encode", "decode", "export-gltf"])
def test_existing_output_is_kept_without_force(tmp_path, worm8, capsys, command):
    src, out, extra = {"encode": (worm8, tmp_path / "out.ssk", ENCODE_FAST),
                       "decode": (WORM, tmp_path / "out.f32", ["--frames", "0:4"]),
                       "export-gltf": (WORM, tmp_path / "out.glb", ["--frames", "0:4"])}[command]
    out.write_bytes(OLD)
    assert main([command, str(src), str(out), *extra]) == 73
    err = capsys.readouterr().err
    assert f"{out}: already exists; not overwritten (use -f/--force)" in err
    assert out.read_bytes() == OLD and left(tmp_path) == [out.name]
    assert main([command, str(src), str(out), *extra, "--force"]) == 0
    assert out.read_bytes() != OLD and left(tmp_path) == [out.name]


def test_decode_sequence_refuses_before_writing_any_frame(tmp_path, capsys):
    (tmp_path / "f_0002.obj").write_bytes(OLD)
    assert main(["decode", str(WORM), str(tmp_path / "f_%04d.obj"), "--frames", "0:4"]) == 73
    assert "f_0002.obj: already exists" in capsys.readouterr().err
    assert left(tmp_path) == ["f_0002.obj"] and (tmp_path / "f_0002.obj").read_bytes() == OLD


# --------------------------------------------------------------------------------------------- modes

@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_new_output_gets_the_umask_mode(tmp_path, umask):
    out = tmp_path / "out.f32"
    old = os.umask(umask)
    try:
        assert main(["decode", str(WORM), str(out), "--frames", "0:2"]) == 0
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask


def test_replaced_output_keeps_its_mode(tmp_path):
    out = tmp_path / "out.f32"
    out.write_bytes(OLD)
    out.chmod(0o640)
    assert main(["decode", str(WORM), str(out), "--frames", "0:2", "-f"]) == 0
    assert out.stat().st_mode & 0o777 == 0o640 and out.stat().st_size == 2 * 5695 * 12


# --------------------------------------------------------------------------------------------- leftovers

KILLED_ENCODE = textwrap.dedent("""
    import sys, time
    from stretchskin.encoder import api
    def stuck(*args, **kwargs):          # the encode is under way, its temporary file open
        print("encoding", flush=True)
        time.sleep(120)
    api.encode_source = stuck
    from stretchskin.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def test_kill_9_leftover_is_removed_by_the_next_encode(tmp_path, worm8):
    out = tmp_path / "out.ssk"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_ENCODE, "encode", str(worm8), str(out), *ENCODE_FAST],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "encoding"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    leftover = left(tmp_path)
    assert len(leftover) == 1 and re.fullmatch(r"\.out\.ssk\.[a-z0-9_]{8}\.part", leftover[0]), leftover
    assert main(["encode", str(worm8), str(out), *ENCODE_FAST]) == 0
    assert left(tmp_path) == ["out.ssk"]
    assert stretchskin.open(out).frame_count == 8


HOLD_LOCK = textwrap.dedent("""
    import fcntl, os, sys
    fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o600)
    os.write(fd, b"a writer still at work")
    fcntl.flock(fd, fcntl.LOCK_EX)
    print("locked", flush=True)
    sys.stdin.read()                     # until the test closes our stdin
""")


def test_a_running_writers_temporary_is_never_removed(tmp_path):
    out = tmp_path / "out.f32"
    stale = tmp_path / ".out.f32.dead0001.part"
    stale.write_bytes(b"left by a killed writer")
    busy = tmp_path / ".out.f32.busy0001.part"
    other = tmp_path / ".other.f32.dead0002.part"         # another target's: not ours to remove
    other.write_bytes(b"x")
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(busy)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["decode", str(WORM), str(out), "--frames", "0:2"]) == 0
        assert left(tmp_path) == sorted([busy.name, other.name, "out.f32"])
        assert busy.read_bytes() == b"a writer still at work"
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    assert main(["decode", str(WORM), str(out), "--frames", "0:2", "-f"]) == 0    # its lock is gone now
    assert left(tmp_path) == sorted([other.name, "out.f32"])


# --------------------------------------------------------------------------------------------- decode formats

def test_decode_f32_is_raw_little_endian_frames(tmp_path):
    out = tmp_path / "worm.f32"
    assert main(["decode", str(WORM), str(out), "--frames", "30:40"]) == 0
    assert left(tmp_path) == ["worm.f32"]                  # not worm.f32.npz
    got = np.fromfile(out, dtype="<f4").reshape(10, 5695, 3)
    with stretchskin.open(WORM) as a:
        assert np.array_equal(got, a.frames(30, 40))
    # the same layout as the conformance vectors' expected frames (those the manifest lists)
    row = next(r for r in read_manifest() if r["path"] == "valid/worm-100.ssk")
    listed = [int(f) for f in row["frames"].split(",")]
    expected = np.fromfile(VECTORS / "valid" / "worm-100.expected.f32", dtype="<f4").reshape(len(listed), 5695, 3)
    d = np.linalg.norm(np.ptp(expected[0], axis=0))
    for k, f in enumerate(listed):
        if 30 <= f < 40:
            assert np.abs(got[f - 30] - expected[k]).max() <= 1e-5 * d + 1e-6 * np.abs(expected[k]).max()


def test_decode_f32_to_standard_output(tmp_path):
    proc = subprocess.run([*CLI, "decode", str(WORM), "-", "--frames", "5"], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with stretchskin.open(WORM) as a:
        assert proc.stdout == a.frames(5, 6).astype("<f4").tobytes()


def test_decode_npz(tmp_path):
    out = tmp_path / "worm.npz"
    assert main(["decode", str(WORM), str(out), "--frames=-10:"]) == 0
    with np.load(out) as d, stretchskin.open(WORM) as a:
        assert np.array_equal(d["positions"], a.frames(90, 100))
        assert np.array_equal(d["faces"], a.rig.faces) and np.allclose(d["times"], a.times[90:])


@pytest.mark.parametrize("ext", ["obj", "ply"])
def test_decode_mesh_sequence_reads_back_exactly(tmp_path, ext):
    seq = tmp_path / "seq"
    seq.mkdir()
    assert main(["decode", str(WORM), str(seq / f"worm_%04d.{ext}"), "--frames", "7:10"]) == 0
    assert left(seq) == [f"worm_{i:04d}.{ext}" for i in (7, 8, 9)]         # numbered by archive frame
    back = open_input(seq)
    with stretchskin.open(WORM) as a:
        assert np.array_equal(back.frames(0, 3), a.frames(7, 10))
        assert np.array_equal(back.faces, a.rig.faces)


def test_decode_one_frame_without_a_number_field(tmp_path):
    assert main(["decode", str(WORM), str(tmp_path / "pose.obj"), "--frames", "3"]) == 0
    assert left(tmp_path) == ["pose.obj"]


@pytest.mark.parametrize("name, message", [
    ("out.bin", "unknown output format '.bin'; expected a name ending in .npz or .f32"),
    ("frames", "unknown output format '(no extension)'"),
    ("all.obj", "100 frames need a frame-number field in the file name, e.g."),
    ("f_%d_%d.ply", "expected one %d frame-number field in the file name, found 2"),
])
def test_decode_unknown_output_is_a_usage_error(tmp_path, capsys, name, message):
    assert main(["decode", str(WORM), str(tmp_path / name)]) == 64
    assert message in capsys.readouterr().err
    assert left(tmp_path) == []


# --------------------------------------------------------------------------------------------- bad files

@pytest.mark.parametrize("command", ["decode", "info", "verify", "export-gltf"])
def test_missing_or_folder_archive(tmp_path, capsys, command, worm8):
    tail = {"decode": [str(tmp_path / "o.npz")], "info": [], "verify": [str(worm8)],
            "export-gltf": [str(tmp_path / "o.glb")]}[command]
    missing = tmp_path / "missing.ssk"
    assert main([command, str(missing), *tail]) == 74
    assert f"{missing}: cannot read: no such file; expected an .ssk archive" in capsys.readouterr().err
    folder = tmp_path / "folder.ssk"
    folder.mkdir()
    assert main([command, str(folder), *tail]) == 74
    assert f"{folder}: cannot read: is a folder; expected an .ssk archive" in capsys.readouterr().err
    assert left(tmp_path) == ["folder.ssk"]


def test_missing_encoder_input(tmp_path, capsys):
    assert main(["encode", str(tmp_path / "none.npz"), str(tmp_path / "o.ssk")]) == 74
    assert "none.npz: cannot read: no such file or folder; expected an .npz file" in capsys.readouterr().err


def test_disk_full(tmp_path, monkeypatch, capsys):
    from test_faults import FullDisk
    from stretchskin.container import atomic
    out = tmp_path / "out.f32"
    out.write_bytes(OLD)
    real_fdopen = os.fdopen
    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, mode: FullDisk(real_fdopen(fd, mode), 1000))
    assert main(["decode", str(WORM), str(out), "-f"]) == 74
    assert f"{out}: cannot write: No space left on device" in capsys.readouterr().err
    assert out.read_bytes() == OLD and left(tmp_path) == ["out.f32"]


def test_output_path_is_a_folder(tmp_path, capsys, worm8):
    folder = tmp_path / "out.f32"
    folder.mkdir()
    assert main(["decode", str(WORM), str(folder)]) == 74
    assert "out.f32: cannot write: is a folder; expected a file name" in capsys.readouterr().err
    ssk = tmp_path / "out.ssk"
    ssk.mkdir()
    assert main(["encode", str(worm8), str(ssk), *ENCODE_FAST]) == 74
    assert "out.ssk: cannot write: is a folder" in capsys.readouterr().err
    assert main(["export-gltf", str(WORM), str(ssk)]) == 74
    assert left(tmp_path) == ["out.f32", "out.ssk"] and left(ssk) == [] and left(folder) == []


def test_read_only_output_folder(worm8):
    """A real read-only folder: root writes anywhere, so as root the command runs as nobody
    (util-linux setpriv)."""
    base = Path(tempfile.mkdtemp(prefix="ssk-ro-"))
    try:
        base.chmod(0o755)
        shutil.copy(WORM, base / "in.ssk")
        (base / "in.ssk").chmod(0o644)
        ro = base / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        argv = [*CLI, "decode", "in.ssk", "ro/out.npz", "--frames", "0:2"]
        if os.geteuid() == 0:
            argv = [shutil.which("setpriv"), "--reuid=65534", "--regid=65534", "--clear-groups", *argv]
        proc = subprocess.run(argv, capture_output=True, text=True, cwd=base, timeout=300)
        assert proc.returncode == 74, proc.stderr
        assert proc.stderr.strip() == "stretchskin decode: error: ro/out.npz: cannot write: Permission denied"
        assert os.listdir(ro) == []
    finally:
        (base / "ro").chmod(0o755)
        shutil.rmtree(base)


def test_broken_pipe_is_quiet():
    proc = subprocess.Popen([*CLI, "info", "--json", str(WORM)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                        # as `| head` does once it has read enough
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert err == ""


# --------------------------------------------------------------------------------------------- encoder input

def test_all_vertices_at_one_point(tmp_path, capsys, example):
    faces = example["faces"]
    flat = np.zeros((3, 1421, 3), np.float32) + np.float32([1, 2, 3])
    path = npz(tmp_path, "point.npz", flat, faces)
    assert main(["encode", str(path), str(tmp_path / "x.ssk"), "--quiet"]) == 20
    err = capsys.readouterr().err
    assert "point.npz: frame 0 has zero extent: all 1421 vertices are at [1.0, 2.0, 3.0]" in err
    assert "Traceback" not in err and left(tmp_path) == ["point.npz"]
    with pytest.raises(stretchskin.InputError, match="zero extent"):        # the API too, not DracoPy's error
        stretchskin.encode(flat, faces)


def test_collinear_vertices(example):
    faces = example["faces"]
    line = np.zeros((2, 1421, 3), np.float32)
    line[:, :, 0] = np.arange(1421)
    with pytest.raises(stretchskin.InputError, match="every one of the 2838 triangles of frame 0 has zero area"):
        from_arrays(line, faces).frames(0, 2)


@pytest.mark.parametrize("scale, offset, message", [
    (1e30, 0, r"frame 0, vertex \d+ is .*expected coordinates of magnitude at most 2\^48"),
    (1e-30, 0, r"frame 0 spans a bounding-box diagonal of 1\.\d+e-28 scene units; expected at least 2\^-40"),
    (1, 1e9, r"float32 keeps fewer than 128 steps across the mesh; expected a diagonal of at least 2\^-16"),
])
def test_coordinates_out_of_scale(tmp_path, capsys, example, scale, offset, message):
    x = example["positions"][:4].astype(np.float64)
    x = (x - x[0].mean(0)) * scale + offset
    path = npz(tmp_path, "scaled.npz", x, example["faces"])
    assert main(["encode", str(path), str(tmp_path / "x.ssk"), "--quiet"]) == 20
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert "duplicate faces" not in err and "step is too small" not in err
    with pytest.raises(stretchskin.InputError, match=message):
        stretchskin.encode(x, example["faces"])


def test_a_late_frame_beyond_the_bound(example):
    x = example["positions"][:6].copy()
    x[4, 17] = 1e20
    src = from_arrays(x, example["faces"])
    src.frames(0, 4)
    with pytest.raises(stretchskin.InputError, match=r"frame 4, vertex 17 is \[1\.00+\d*e\+20, .*at most 2\^48"):
        src.frames(0, 6)


@pytest.mark.parametrize("frames, message", [
    ("100:50", "--frames 100:50: the range is reversed (start 100 is after stop 50)"),
    ("50:20", "--frames 50:20: the range is reversed (start 50 is after stop 20)"),
    ("5:5", "--frames 5:5: the range is empty (start = stop = 5)"),
    ("0:101", "--frames 0:101: the stop 101 is outside the archive"),
    ("x:y", "--frames x:y: expected A:B with integers A and B"),
])
def test_frames_messages(tmp_path, capsys, frames, message):
    assert main(["decode", str(WORM), str(tmp_path / "o.npz"), "--frames", frames]) == 64
    err = capsys.readouterr().err
    assert message in err and "the archive has 100 frames, 0:100" in err
    assert left(tmp_path) == []


# --------------------------------------------------------------------------------------------- exit statuses

def test_exit_status_is_the_spec_code():
    """info and a decode of everything (.npz: every particle group) exit with the code of every
    invalid vector (a .f32 of the surface alone does not read a fault in a group's PBLK)."""
    rows = [r for r in read_manifest() if r["expect"] == "error"]
    codes = set()
    with tempfile.TemporaryDirectory() as tmp:
        for r in rows:
            for argv in (["info", str(VECTORS / r["path"])],
                         ["decode", "-f", str(VECTORS / r["path"]), os.path.join(tmp, "o.npz")]):
                assert main(argv) == int(r["code"]), (argv, r["error"])
            codes.add(int(r["code"]))
    assert codes == set(range(1, 11))


def test_usage_errors_are_64_and_documented(capsys):
    assert main(["decode", str(WORM)]) == 64               # OUT missing (and no --sibernetic DIR)
    with pytest.raises(SystemExit) as info:
        main(["encode", "a.npz", "b.ssk", "--fps", "30", "--dt", "0.1"])
    assert info.value.code == 64 and "not allowed with argument" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    table = out[out.index("exit status:"):]
    for code in ("0", "1-10", "20", "64", "73", "74", "130", "141"):
        assert re.search(rf"^  {code} ", table, re.M), code
    assert "2 UNSUPPORTED_VERSION" in table and "BAD_INPUT" in table


# --------------------------------------------------------------------------------------------- time and axes

def _encode(tmp_path, src, *args):
    """Encode with the fast options; the archive opened."""
    out = tmp_path / f"e{len(os.listdir(tmp_path))}.ssk"
    assert main(["encode", str(src), str(out), *ENCODE_FAST, *args]) == 0
    return stretchskin.open(out)


def test_mesh_sequence_plays_at_30_fps_unless_told(tmp_path, example):
    import trimesh
    seq = tmp_path / "seq"
    seq.mkdir()
    for i in range(4):
        trimesh.Trimesh(example["positions"][i].astype(np.float64), example["faces"], process=False).export(
            seq / f"frame{i}.ply")
    assert np.allclose(_encode(tmp_path, seq).times, np.arange(4) / 30)
    assert np.allclose(_encode(tmp_path, seq, "--fps", "24").times, np.arange(4) / 24)
    assert np.allclose(_encode(tmp_path, seq, "--dt", "0.5").times, np.arange(4) * 0.5)


def test_fps_replaces_the_inputs_times(tmp_path, worm8, example):
    t = example["times"][:8]
    assert np.allclose(_encode(tmp_path, worm8).times, t)
    assert np.allclose(_encode(tmp_path, worm8, "--fps", "10").times, t[0] + np.arange(8) / 10)


def test_up_from_the_input_else_plus_y(tmp_path, example):
    pos, faces = example["positions"][:4], example["faces"]
    told = npz(tmp_path, "told.npz", pos, faces, up=np.array([0.0, 0.0, 2.0]))
    assert _encode(tmp_path, told).metadata["up"] == [0.0, 0.0, 1.0]
    grav = npz(tmp_path, "gravity.npz", pos, faces, gravity=np.array([-9.81, 0.0, 0.0]))
    assert _encode(tmp_path, grav).metadata["up"] == [1.0, 0.0, 0.0]
    silent = npz(tmp_path, "silent.npz", pos, faces)
    assert _encode(tmp_path, silent).metadata["up"] == [0.0, 1.0, 0.0]
    assert _encode(tmp_path, told, "--up=-x").metadata["up"] == [-1.0, 0.0, 0.0]
    assert _encode(tmp_path, silent, "--up", "z").metadata["up"] == [0.0, 0.0, 1.0]
    up = _encode(tmp_path, silent, "--up", "1,1,0").metadata["up"]
    assert np.allclose(up, [2 ** -0.5, 2 ** -0.5, 0])


def test_up_auto_is_the_encoders_estimate(tmp_path, example):
    pos, faces = example["positions"][:4][:, :, [0, 2, 1]], example["faces"]    # the worm lies in x, z now
    silent = npz(tmp_path, "silent.npz", pos, faces)
    assert _encode(tmp_path, silent).metadata["up"] == [0.0, 1.0, 0.0]
    got = _encode(tmp_path, silent, "--up", "auto").metadata["up"]
    with stretchskin.open(stretchskin.encode(pos, faces, stretch="none", bones=6)) as a:
        assert got == a.metadata["up"]                         # the API's default: the estimate
    assert abs(got[2]) > 0.99


def test_horse_stands_up(tmp_path, shared):
    """horse-gallop stands on y = 0 and is 1.35 tall along +Y: the archive says +Y, so the glTF
    export needs no turn (the estimate says +X and laid it on its side)."""
    with np.load(shared / "mesh-animations" / "horse-gallop.npz") as d:
        src = npz(tmp_path, "horse4.npz", d["positions"][:4], d["faces"])
    arc = tmp_path / "horse.ssk"
    assert main(["encode", str(src), str(arc), "--quiet", "--bones", "8"]) == 0
    assert stretchskin.open(arc).metadata["up"] == [0.0, 1.0, 0.0]
    glb = tmp_path / "horse.glb"
    assert main(["export-gltf", str(arc), str(glb)]) == 0
    data = glb.read_bytes()
    length = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + length])
    skeleton_node = next(n for n in doc["nodes"] if n.get("name") == "skeleton")
    assert "rotation" not in skeleton_node


# --------------------------------------------------------------------------------------------- help

def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return parser, action.choices


def test_help_is_for_users(capsys):
    parser, subs = _subparsers()
    assert set(subs) >= {"encode", "decode", "info", "verify", "export-gltf", "bench"}
    texts = {"stretchskin": parser.format_help()}
    for name, sub in subs.items():
        assert sub.description and len(sub.description) > 40, f"{name} has no description"
        texts[name] = sub.format_help()
    for name, text in texts.items():
        for dev in (":mod:", ":func:", ":class:", "``"):
            assert dev not in text, f"{name} --help shows {dev}"
    enc = texts["encode"]
    assert "Young's modulus, Pa" in enc and "Table 1" in enc and "Piovarci, Madaras and Durikovic" in enc
    assert "-f, --force" in enc and "--fps" in enc and "--dt" in enc and "--up" in enc
    dec = texts["decode"]
    assert "%04d" in dec and ".f32" in dec and ".ply" in dec
    assert "describe an archive" in texts["stretchskin"]
    with pytest.raises(SystemExit):
        main(["info", "--help"])
    assert "Describe an archive" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------- README

def test_readme_error_conventions_hold(tmp_path):
    text = (ROOT / "README.md").read_text()
    assert "FileNotFoundError" in text and "IndexError" in text
    with pytest.raises(FileNotFoundError):
        stretchskin.open(tmp_path / "missing.ssk")
    with stretchskin.open(WORM) as a:
        for start, stop in ((0, 101), (-1, 5), (50, 40)):
            with pytest.raises(IndexError, match="outside 0:100"):
                a.frames(start, stop)
    with pytest.raises(stretchskin.StretchSkinError):
        stretchskin.open(b"not an archive at all, just bytes")


# --------------------------------------------------------------------------------------------- packaging

def test_license_in_the_wheel_and_the_sdist(tmp_path):
    """Both built from a copy of codec/ beside the repository's LICENSE, as in the checkout."""
    shutil.copy(ROOT / "LICENSE", tmp_path / "LICENSE")
    shutil.copytree(ROOT / "codec", tmp_path / "codec", symlinks=True,
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    license_text = (ROOT / "LICENSE").read_bytes()
    import setuptools
    # setup.sh puts setuptools >= 77 (pyproject's build requirement) in the venv: build offline with it
    offline = ["--no-build-isolation"] if int(setuptools.__version__.split(".")[0]) >= 77 else []
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", *offline,
                           "-w", str(tmp_path / "dist"), str(tmp_path / "codec")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    wheel, = glob.glob(str(tmp_path / "dist" / "*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        lic = [n for n in names if re.fullmatch(r"stretchskin-[^/]+\.dist-info/licenses/LICENSE", n)]
        assert lic, names
        assert z.read(lic[0]) == license_text
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-File: LICENSE" in meta and f"Version: {stretchskin.__version__}" in meta
    assert re.search(r"^Requires-Dist: pygltflib", meta, re.M)              # export-gltf from a plain install
    proc = subprocess.run([sys.executable, "-c", "import sys, setuptools.build_meta as b; "
                           "print(b.build_sdist(sys.argv[1]))", str(tmp_path / "sdist")],
                          capture_output=True, text=True, cwd=tmp_path / "codec", timeout=300)
    assert proc.returncode == 0, proc.stderr
    sdist = tmp_path / "sdist" / proc.stdout.strip().splitlines()[-1]
    with tarfile.open(sdist) as t:
        member = t.getmember(f"{sdist.name[:-len('.tar.gz')]}/LICENSE")
        assert member.isfile()                                              # the file, not a link
        assert t.extractfile(member).read() == license_text


def test_a_missing_dependency_is_named_not_a_traceback(tmp_path, example, monkeypatch, capsys):
    """A broken installation (libigl, the encoder's geometry back-end, missing) says which package."""
    from stretchskin.cli import main
    np.savez(tmp_path / "in.npz", positions=example["positions"][:4], faces=example["faces"])
    monkeypatch.setitem(sys.modules, "igl", None)
    rc = main(["encode", str(tmp_path / "in.npz"), str(tmp_path / "out.ssk"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 69 and "'igl'" in err and "Traceback" not in err
    assert not (tmp_path / "out.ssk").exists()

