"""Fault injection on the writer: an interrupted encode leaves no partial output and no
temporary file, and an existing file at the output path is untouched."""
from __future__ import annotations

import errno
import io
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

import stretchskin
from stretchskin.container import atomic
from stretchskin.encoder import payloads
from openworm_rig import load_motion, load_rig

OLD = b"an earlier archive that must survive"


@pytest.fixture(scope="module")
def rig_motion(shared):
    return load_rig(shared / "openworm-reference"), load_motion(slice(0, 64), shared / "openworm-reference")


def only_target_left(folder, name="out.ssk"):
    assert sorted(os.listdir(folder)) == [name], os.listdir(folder)


def test_exception_in_a_stage(tmp_path, monkeypatch, rig_motion):
    target = tmp_path / "out.ssk"
    target.write_bytes(OLD)

    def broken(*args, **kwargs):
        raise RuntimeError("stage failed")
    monkeypatch.setattr(payloads, "block_payload", broken)
    with pytest.raises(RuntimeError, match="stage failed"):
        stretchskin.write(target, *rig_motion, max_error=0.05)
    assert target.read_bytes() == OLD
    only_target_left(tmp_path)


class FullDisk(io.RawIOBase):
    """A file that accepts ``room`` bytes, then fails like a full disk (ENOSPC)."""

    def __init__(self, real, room):
        self.real, self.room = real, room

    def writable(self):
        return True

    def write(self, b):
        if len(b) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(b)
        return self.real.write(b)

    def fileno(self):
        return self.real.fileno()

    def flush(self):
        self.real.flush()

    def close(self):
        if not self.closed:
            super().close()           # flushes through self.flush() first
            self.real.close()


@pytest.mark.parametrize("room", [0, 100, 5000])
def test_disk_full(tmp_path, monkeypatch, rig_motion, room):
    target = tmp_path / "out.ssk"
    target.write_bytes(OLD)
    real_fdopen = os.fdopen
    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, mode: FullDisk(real_fdopen(fd, mode), room))
    with pytest.raises(OSError) as info:
        stretchskin.write(target, *rig_motion, max_error=0.05)
    assert info.value.errno == errno.ENOSPC
    assert target.read_bytes() == OLD
    only_target_left(tmp_path)


def test_missing_output_directory_is_bad_input(tmp_path, rig_motion):
    with pytest.raises(stretchskin.InputError, match="does not exist"):
        stretchskin.write(tmp_path / "no" / "such" / "out.ssk", *rig_motion, max_error=0.05)
    assert os.listdir(tmp_path) == []


SLOW_ENCODE = textwrap.dedent("""
    import signal, sys, time
    signal.signal(signal.SIGINT, signal.default_int_handler)   # even when started with SIGINT ignored
    sys.path.insert(0, {tools!r})
    import numpy as np, stretchskin
    from stretchskin.encoder import payloads
    from openworm_rig import load_motion, load_rig
    rig = load_rig()
    motion = load_motion(slice(0, 4000))
    slow = payloads.block_payload
    def block_payload(q, first):           # a slow stage, so the signal lands mid-encode
        time.sleep(0.05)
        return slow(q, first)
    payloads.block_payload = block_payload
    print("started", flush=True)
    stretchskin.write(sys.argv[1], rig, motion, max_error=0.05, block_frames=8)
    print("finished", flush=True)
""")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_encode(tmp_path, sig):
    from conftest import ROOT
    target = tmp_path / "out.ssk"
    target.write_bytes(OLD)
    script = tmp_path.parent / f"slow_encode_{sig.name}.py"
    script.write_text(SLOW_ENCODE.format(tools=str(ROOT / "tools")))
    proc = subprocess.Popen([sys.executable, str(script), str(target)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "started"
    deadline = time.time() + 30
    while not any(n.endswith(".part") for n in os.listdir(tmp_path)):   # the encode is under way
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.02)
    time.sleep(0.3)
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "finished" not in out
    assert target.read_bytes() == OLD
    only_target_left(tmp_path)


def test_successful_write_replaces_the_old_file(tmp_path, rig_motion):
    target = tmp_path / "out.ssk"
    target.write_bytes(OLD)
    stretchskin.write(target, *rig_motion, max_error=0.05)
    assert stretchskin.open(target).frame_count == 64
    only_target_left(tmp_path)
