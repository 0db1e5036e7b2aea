"""``stretchskin bench`` from a wheel, outside the checkout.

Builds a wheel of ``codec/`` (from a copy, so the checkout gets no ``build/``), installs it with
``--no-deps`` into a new venv and runs the installed ``stretchskin bench`` from a temporary
folder. The new venv reaches the dependencies already installed for this interpreter through a
``.pth`` line naming their site-packages; that folder's own ``.pth`` files are not read, so the
editable install of the checkout stays out, and the test checks that nothing on the venv's
``sys.path`` lies in the checkout.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WORM = ROOT.parent / "shared" / "data" / "sibernetic" / "worm-alone-halfres.npz"

# every method of the sweep, by record name; the first three need the bench extra
EXTRA_METHODS = {"fpzip": "fpzip", "sz3": "pysz", "zfp": "zfpy"}
BASE_METHODS = {"raw-f32", "zstd-f32", "quant-delta-zstd", "quant-delta-bound", "draco", "pca-f16", "stretchskin"}


def _run(cmd, cwd, env, timeout=120):
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def _setuptools_builds_here() -> bool:
    """Whether this interpreter's setuptools meets the build requirement (then no index is needed)."""
    try:
        return int(metadata.version("setuptools").split(".")[0]) >= 77
    except (metadata.PackageNotFoundError, ValueError):
        return False


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv python, venv stretchskin, environment, work folder outside the checkout)."""
    if not WORM.is_file():
        pytest.fail(f"shared data not found: {WORM}")
    base = tmp_path_factory.mktemp("bench-install")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONNOUSERSITE"] = "1"
    src = base / "codec"
    shutil.copytree(ROOT / "codec", src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    wheels = base / "wheels"
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", src, "-w", wheels]
    if _setuptools_builds_here():
        cmd.insert(5, "--no-build-isolation")
    r = _run(cmd, base, env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    (wheel,) = wheels.glob("stretchskin-*.whl")

    venv = base / "venv"
    r = _run([sys.executable, "-m", "venv", "--without-pip", venv], base, env)
    assert r.returncode == 0, r.stderr
    py = venv / "bin" / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], base, env)
                .stdout.strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_stretchskin_test_deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    r = _run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps", "--no-index", wheel],
             base, env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr

    work = base / "work"
    work.mkdir()
    probe = ("import json, sys, stretchskin, stretchskin.bench; "
             "print(json.dumps([stretchskin.__file__, stretchskin.__version__, sys.path]))")
    r = _run([py, "-c", probe], work, env)
    assert r.returncode == 0, r.stderr
    where, version, path = json.loads(r.stdout)
    assert Path(where).is_relative_to(venv), f"stretchskin imported from {where}, not from the wheel"
    assert version == metadata.version("stretchskin")
    inside = [p for p in path if p and Path(p).resolve().is_relative_to(ROOT) and not
              any(Path(p).resolve().is_relative_to(Path(d).resolve()) for d in deps)]
    assert not inside, f"the venv reaches into the checkout: {inside}"
    return py, venv / "bin" / "stretchskin", env, work


def _records(out: Path):
    lines = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines() if line.strip()]
    return lines[0], [r for r in lines if r.get("type") == "run"]


def test_the_wheel_runs_the_quick_benchmark_and_its_plots_outside_the_checkout(installed):
    _, stretchskin, env, work = installed
    out = work / "quick"
    r = _run([stretchskin, "bench", WORM, "--quick", "--frames", "8", "--plot", "--out", out, "--no-progress"],
             work, env, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    env_rec, runs = _records(out)
    assert env_rec["git_commit"] is None          # an installed copy: no checkout's commit
    assert {r["method"] for r in runs} == BASE_METHODS | set(EXTRA_METHODS)
    assert all(r["status"] == "ok" for r in runs), [(r["method"], r.get("error")) for r in runs]
    # every run was decoded for real and held to its method's promise
    kinds = {r["curve"]: r["check"].split("<=")[0] for r in runs}
    assert kinds["stretchskin-fitted"] == "reference" and kinds["raw-f32"] == kinds["fpzip"] == "exact"
    assert kinds["stretchskin-bound"] == kinds["quant-delta-bound"] == "max_abs"
    assert kinds["sz3"] == kinds["zfp"] == kinds["draco-perm"] == "max_abs" and kinds["pca-f16"] == "digest"
    assert f"{len(runs)} runs: {len(runs)} ok" in r.stdout
    assert "bounds, worm-alone-halfres" in r.stdout
    assert (out / "rd-worm-alone-halfres.png").stat().st_size > 1000
    summary = (out / "summary.md").read_text()
    assert "| stretchskin-" in summary and "| bound / diag | stretchskin-bound | sz3 | zfp |" in summary


def test_a_plain_install_runs_stretchskin_and_the_base_baselines_and_names_the_extra(installed):
    """The bench extra's modules made unimportable in the installed venv, as without the extra."""
    py, _, env, work = installed
    out = work / "plain"
    blocked = list(EXTRA_METHODS.values()) + ["matplotlib"]
    argv = ["bench", str(WORM), "--quick", "--frames", "4", "--out", str(out), "--no-progress"]
    code = (f"import sys\nfor m in {blocked!r}: sys.modules[m] = None\n"
            f"from stretchskin.cli import main\nsys.exit(main({argv!r}))")
    r = _run([py, "-c", code], work, env, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    for method, module in EXTRA_METHODS.items():
        assert r.stdout.count(f"{method}: skipped, needs `pip install stretchskin[bench]` ({module})") == 1, r.stdout
    _, runs = _records(out)
    assert {r["method"] for r in runs if r["status"] == "skipped"} == set(EXTRA_METHODS)
    ok = [r for r in runs if r["status"] == "ok"]
    assert {r["method"] for r in ok} == BASE_METHODS and len(ok) + 5 == len(runs)
    r = _run([py, "-c", code.replace(repr(argv), repr(argv + ["--plot"]))], work, env)
    assert r.returncode == 2 and "matplotlib" in r.stderr and "stretchskin[bench]" in r.stderr, r.stderr
