"""The differential fuzz harness (tools/difffuzz.py) finds what it is for: a batch decoder that
answers another code, or frames beyond the tolerance, is a disagreement; one that does not answer
is a hang. The decoders are stand-ins written here (the protocol of bindings/*/ssk-batch), so
that the harness itself is tested; the real decoders run in test.sh's difffuzz suite."""
from __future__ import annotations

import sys
import textwrap

import pytest

import difffuzz

STAND_IN = textwrap.dedent("""
    import sys, numpy as np
    sys.path.insert(0, {tools!r})
    import difffuzz
    mode = sys.argv[1]
    tag = sys.argv[sys.argv.index("--tag") + 1]
    for line in sys.stdin:
        path = line.strip()
        code, frames, tau = difffuzz.decode_python(open(path, "rb").read(), 10.0)
        if mode == "hang" and path.endswith("m0000002.ssk"):
            import time; time.sleep(60)
        if mode == "code" and code == 6:
            code = 5
        if code == 0:
            parts = frames if isinstance(frames, list) else [frames]     # particle groups: one after another
            if mode == "frames":
                parts = [p + (2 * tau[:, None, None] + 1).astype(np.float32) for p in parts]   # beyond tau
            np.concatenate([p.astype("<f4").ravel() for p in parts]).tofile(f"{{path}}.{{tag}}.f32")
        print(code, path, flush=True)
""")


def run(tmp_path, mode, count, timeout=10.0):
    script = tmp_path / "stand_in.py"
    script.write_text(STAND_IN.format(tools=str(difffuzz.ROOT / "tools")))
    out = tmp_path / "out"
    report = tmp_path / "report.json"
    argv = ["--count", str(count), "--seed", "3", "--c", "", "--ts", "", "--out", str(out),
            "--report", str(report), "--timeout", str(timeout)]
    args = difffuzz.parse(argv)
    args.extra = [("stand-in", [sys.executable, str(script), mode])]
    return difffuzz.run(args), out


@pytest.mark.parametrize("mode", ["agree", "code", "frames"])
def test_disagreements_are_found(tmp_path, mode):
    report, out = run(tmp_path, mode, 150)
    ok = report["outcomes"]["python"].get("0", 0)
    corrupt = report["outcomes"]["python"].get("6", 0)
    assert ok > 0 and corrupt > 0, report["outcomes"]      # the mutants reach both outcomes
    expected = {"agree": 0, "code": corrupt, "frames": ok}[mode]
    assert report["disagreements"] == expected
    assert len(list(out.glob("*.ssk"))) == expected
    assert report["outcomes"]["stand-in"] != {} and report["crashes"] == report["hangs"] == 0


def test_a_silent_decoder_is_a_hang(tmp_path):
    report, out = run(tmp_path, "hang", 6, timeout=2.0)
    assert report["hangs"] == 1 and report["outcomes"]["stand-in"]["-1"] == 1
    assert report["failed"] == 1 and [p.name for p in out.glob("*.ssk")] == [
        next(p.name for p in out.glob("*.ssk") if "-m0000002-" in p.name)]
    # the decoder was restarted: the inputs after the hang were answered
    assert sum(report["outcomes"]["stand-in"].values()) == 6
