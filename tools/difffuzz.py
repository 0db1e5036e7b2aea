"""Differential fuzzing: the same mutants go to every decoder, which must give the same outcome.

    python tools/difffuzz.py [--count N] [--seed S] [--out DIR] [--report FILE]
                             [--c PATH] [--ts PATH] [--no-ts-stream] [--timeout SECONDS]

Decoders: the Python reference (in this process), the C decoder (``ssk-batch``, any build, e.g.
the ASan one) and the TypeScript decoder on the whole buffer and through its streaming reader
(``ssk-batch.js`` and ``ssk-batch.js --stream``). Each opens a mutant with the fuzz limits and
decodes every frame block by block in file order (the protocol is in bindings/c/tools/ssk-batch.c
and bindings/ts/src/cli/ssk-batch.ts). The outcome must be the same everywhere: the same error
code of spec section 13, or, when all succeed, frames that agree with the Python decoder's within
the tolerance of spec section 10,

    tau_f = 1e-5 D + 1e-6 (X_f + T_f)

per frame and coordinate. One difference is allowed: a streaming reader, which spec section 3
lets interleave the chunk-reading steps 1-6 with the payload checks of step 7, may report a
payload fault of an earlier chunk where the whole-file decoders report a later chunk's step 1-6
fault (a cut-off file with a damaged META, say), or, as it checks STRM's Block_Offset constraints
when each block arrives, a fault of RSDL or of an earlier block where they report those
(``CORRUPT``); such inputs are counted as ``stream_order``.
Anything else is a disagreement; a decoder that answers with no typed
code (99), dies or takes longer than ``--timeout`` seconds on one input is a crash or a hang.

Mutants come from the conformance vectors (tests/vectors/*/*.ssk) by seven mutators, each applied
1-3 times:

- ``raw``: tools/fuzz_decoder.py's structured byte mutations (flips, insertions, deletions,
  truncations, chunk swaps and copies, lying lengths, payload damage with the CRC recomputed);
- ``meta``: one value or key of META's msgpack map replaced by an edge case (integers at the type
  limits, floats, NaN, booleans, nil, binaries, timestamps of every length, nested maps with
  integer, nil, float, boolean or binary keys, ``__proto__``), re-packed, CRC recomputed;
- ``zstd``: bytes of a SKIN, FBLK or RBLK zstd frame damaged, CRC recomputed (the content
  checksum of spec 1.2 must catch it in every decoder);
- ``content``: a SKIN, FBLK or RBLK frame decompressed, its content damaged (bytes flipped or set
  to extremes), recompressed with a checksum and the chunk, its CRC and the block index rewritten,
  so that the damage reaches every decoder's value checks;
- ``values``: as ``content``, but a few bytes move by 1 or 2, so that most mutants stay valid and
  their frames are compared;
- ``header``: a field before the zstd frame of a SKIN, FBLK or RBLK payload (counts, predictor,
  widths, steps) set to an edge value, CRC recomputed;
- ``draco``: a byte of BIND's Draco bitstream changed (high bit flipped, moved by one, set to 0,
  255 or a random value), CRC recomputed, so that the Draco libraries of the three decoders
  (Debian's 1.5.5 with the checks of spec section 5 in C, 1.5.7 in DracoPy, 1.5.9 in draco3d)
  meet the same damaged bitstreams.

``--sweep FILE`` replaces the random mutants with every one-byte change of FILE's Draco bitstream
(255 per byte), for an exhaustive comparison of the Draco libraries on one file.

Disagreeing inputs are kept in ``--out`` with a line each in ``--out/disagreements.txt``; the
report (``--report``, JSON) gives the counts per decoder and mutator. Exit status 1 when any
input disagrees, crashes or hangs.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import msgpack
import numpy as np
import zstandard

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import fuzz_decoder  # noqa: E402
import stretchskin  # noqa: E402
from stretchskin.container import layout  # noqa: E402

C_BATCH = ROOT / "bindings" / "c" / "build" / "ssk-batch"
TS_BATCH = ROOT / "bindings" / "ts" / "dist" / "src" / "cli" / "ssk-batch.js"
CRASH = 99                      # a batch decoder's answer for an error that is not a typed code
HANG = -1                       # no answer within the timeout
_PACK = zstandard.ZstdCompressor(level=3, write_checksum=True, write_content_size=True)
_UNPACK = zstandard.ZstdDecompressor()


# --------------------------------------------------------------------------------------------
# chunk editing


def _zstd_at(ctype: bytes, payload: bytes) -> int | None:
    """Offset of the zstd frame inside a SKIN, FBLK, RBLK or PBLK payload (spec 7, 9, 15.2, 16.2)."""
    if ctype == layout.SKIN:
        return 4
    if ctype == layout.FBLK and len(payload) >= layout.FBLK_HEAD.size:
        return layout.FBLK_HEAD.size + payload[9]
    if ctype == layout.RBLK:
        return layout.RBLK_HEAD.size
    if ctype == layout.PBLK:
        return layout.PBLK_HEAD.size + layout.RBLK_HEAD.size
    return None


def _chunk_list(data) -> list[tuple[bytes, int, int]]:
    return [(bytes(data[o:o + 4]), o, n) for o, n in fuzz_decoder._chunks(data)]


def _replace(data: bytes, off: int, n: int, payload: bytes) -> bytes:
    """The chunk at ``off`` with a new payload (Length and CRC rewritten), the block index fixed."""
    ctype = data[off:off + 4]
    head = ctype + struct.pack("<I", len(payload))
    crc = struct.pack("<I", zlib.crc32(payload, zlib.crc32(ctype)) & 0xFFFFFFFF)
    out = bytearray(data[:off] + head + payload + crc + data[off + 12 + n:])
    cs = _chunk_list(out)
    strm = [c for c in cs if c[0] == layout.STRM]
    blocks = [o for t, o, _ in cs if t == layout.FBLK]
    if strm:
        _, so, sn = strm[0]
        for i, o in enumerate(blocks):
            at = so + 8 + layout.STRM_HEAD.size + 16 * i
            if at + 8 <= so + 8 + sn:
                struct.pack_into("<Q", out, at, o)
        fuzz_decoder._recrc(out, so, sn)
    return bytes(out)


def _pick(data: bytes, rng, types) -> tuple[bytes, int, int] | None:
    cs = [c for c in _chunk_list(data) if c[0] in types and c[2] > 0]
    return cs[int(rng.integers(len(cs)))] if cs else None


# --------------------------------------------------------------------------------------------
# mutators


class _Ext:
    """An extension value of any type code, -1 (timestamp) included, which msgpack-python's
    ExtType refuses: packed as a placeholder, then spliced in (:func:`_pack`)."""

    def __init__(self, code: int, data: bytes, canonical: bool = True):
        self.code, self.data, self.canonical = code, data, canonical
        self.marker = os.urandom(8)

    def encoded(self) -> bytes:
        n, code = len(self.data), struct.pack("b", self.code)
        fix = {1: 0xD4, 2: 0xD5, 4: 0xD6, 8: 0xD7, 16: 0xD8}
        if self.canonical and n in fix:
            return bytes([fix[n]]) + code + self.data
        return bytes([0xC7, n]) + code + self.data


def _pack(obj) -> bytes:
    exts = []

    def default(o):
        if isinstance(o, _Ext):
            exts.append(o)
            return msgpack.ExtType(127, o.marker)
        raise TypeError(type(o).__name__)

    out = msgpack.packb(obj, use_bin_type=True, datetime=False, default=default)
    for e in exts:
        out = out.replace(b"\xd7\x7f" + e.marker, e.encoded(), 1)
    return out


def _edge_value(rng):
    """An edge-case msgpack value."""
    r = int(rng.integers(22))
    ts_len = [4, 8, 12][r % 3]
    nanos = int(rng.choice([0, 1, 999_999_999, 1_000_000_000, (1 << 30) - 1, (1 << 32) - 1]))
    if ts_len == 4:
        ts = struct.pack(">I", int(rng.integers(1 << 32)))
    elif ts_len == 8:
        ts = struct.pack(">Q", ((nanos & ((1 << 30) - 1)) << 34) | int(rng.integers(1 << 34)))
    else:
        ts = struct.pack(">Iq", nanos, int(rng.integers(-(1 << 40), 1 << 40)))
    return [
        0, -1, 1, (1 << 63) - 1, -(1 << 63), (1 << 64) - 1, 1 << 24, (1 << 24) + 1, 1 << 28, 4097,
        0.5, -0.0, float("nan"), float("inf"), 1e308, True, None, b"\x00\x01", "x" * int(rng.integers(0, 40)),
        _Ext(-1, ts, canonical=bool(rng.integers(4))), _Ext(-1, ts[:int(rng.integers(len(ts) + 1))]),
        _Ext(int(rng.integers(-128, 128)), b"\x00" * int(rng.integers(0, 9))),
    ][r]


def _odd_map(rng):
    """A nested map whose keys are of every msgpack type (some allowed, some not)."""
    keys = [1, -5, None, "s", "__proto__", 0.5, True, b"k", _Ext(3, b"")]
    k = keys[int(rng.integers(len(keys)))]
    return {k: _edge_value(rng), "ok": 1}


def mutate_meta(data: bytes, rng) -> bytes:
    c = _pick(data, rng, {layout.META})
    if c is None:
        return data
    _, off, n = c
    try:
        meta = msgpack.unpackb(data[off + 8:off + 8 + n], raw=False, strict_map_key=False, timestamp=0)
    except Exception:       # noqa: BLE001 - already damaged: nothing structured to do
        return data
    if not isinstance(meta, dict) or not meta:
        return data
    key = list(meta)[int(rng.integers(len(meta)))]
    r = int(rng.integers(8))
    if r == 0:
        meta[key] = _edge_value(rng)
    elif r == 1:
        meta["encoder" if rng.integers(2) else "zz_unknown"] = _odd_map(rng)
    elif r == 2:
        meta["__proto__"] = _edge_value(rng)
    elif r == 3 and isinstance(meta.get(key), list) and meta[key]:
        lst = meta[key]
        lst[int(rng.integers(len(lst)))] = _edge_value(rng)
    elif r == 4:                                    # times: exact comparison of ints and floats
        f = meta.get("frame_count", 1)
        if isinstance(f, int) and 1 <= f <= 64:
            base = int(rng.choice([0, 1 << 53, (1 << 62)]))
            times = [base + i for i in range(f)]
            if f > 1 and rng.integers(2):
                times[int(rng.integers(f))] = float(times[0])
            meta.pop("dt", None)
            meta.pop("t0", None)
            meta["times"] = times
    elif r == 5:
        meta.pop(key)
    elif r == 6:
        meta[_edge_value(rng) if rng.integers(2) else 7] = 1       # a top-level key that is not a string
    else:
        meta[key] = {"nested": _odd_map(rng)} if rng.integers(2) else [_odd_map(rng)]
    try:
        payload = _pack(meta)
    except Exception:       # noqa: BLE001 - e.g. an unhashable or unpackable edge case
        return data
    return _replace(data, off, n, payload)


def _pgrp_frames(p: bytes) -> list[tuple[int, int, int]]:
    """(start, end, offset of the field's Size) of each zstd frame of a PGRP payload (spec 16.1):
    Ids, Attribute, the Positions' (after its RBLK head) and the Weights' (after its SKIN head)."""
    at, out = layout.PGRP_HEAD.size + (p[1] if len(p) > 1 else 0), []
    for skip in (0, 0, layout.RBLK_HEAD.size, layout.SKIN_HEAD.size):
        if at + 4 > len(p):
            break
        size = struct.unpack_from("<I", p, at)[0]
        start, end = at + 4 + skip, min(len(p), at + 4 + size)
        if size > skip and start < end:
            out.append((start, end, at))
        at += 4 + size
    return out


def _framed(data: bytes, rng):
    """(type, offset, length, payload, where its zstd frame starts, where it ends, the offset of
    a Size field that counts it or None) of a random SKIN, FBLK, RBLK, PBLK or PGRP chunk's zstd
    frame, or None when there is none or its payload is too short to say where."""
    c = _pick(data, rng, {layout.SKIN, layout.FBLK, layout.RBLK, layout.PBLK, layout.PGRP})
    if c is None:
        return None
    t, off, n = c
    p = data[off + 8:off + 8 + n]
    if t == layout.PGRP:
        frames = _pgrp_frames(p)
        if not frames:
            return None
        start, end, size_at = frames[int(rng.integers(len(frames)))]
        return t, off, n, p, start, end, size_at
    at = _zstd_at(t, p)
    return None if at is None else (t, off, n, p, at, len(p), None)


def mutate_zstd(data: bytes, rng) -> bytes:
    c = _framed(data, rng)
    if c is None or c[4] >= c[5]:
        return data
    t, off, n, p, at, end, _ = c
    p = bytearray(p)
    for _ in range(int(rng.integers(1, 4))):
        i = at + int(rng.integers(end - at))
        if rng.integers(2):
            p[i] ^= 1 << int(rng.integers(8))
        else:
            p[i] = int(rng.integers(256))
    return _replace(data, off, n, bytes(p))


def _recompressed(data: bytes, rng, change, count: int) -> bytes:
    """A SKIN, FBLK, RBLK, PBLK or PGRP frame decompressed, ``change(byte, rng)`` applied to 1 to ``count``
    of its bytes, recompressed with a checksum; chunk, CRC and block index rewritten."""
    c = _framed(data, rng)
    if c is None:
        return data
    t, off, n, p, at, end, size_at = c
    try:
        raw = bytearray(_UNPACK.decompressobj().decompress(p[at:end]))
    except zstandard.ZstdError:
        return data
    if not raw:
        return data
    for _ in range(int(rng.integers(1, count))):
        i = int(rng.integers(len(raw)))
        raw[i] = change(raw[i], rng)
    frame = _PACK.compress(bytes(raw))
    out = bytearray(p[:at] + frame + p[end:])
    if size_at is not None:                           # a PGRP field: its Size counts the new frame
        struct.pack_into("<I", out, size_at, struct.unpack_from("<I", out, size_at)[0] + len(frame) - (end - at))
    return _replace(data, off, n, bytes(out))


def mutate_content(data: bytes, rng) -> bytes:
    """Bytes of a frame's content set to extremes, so that the damage reaches the value checks."""
    return _recompressed(data, rng, lambda b, r: int(r.choice([0, 1, 0x7F, 0x80, 0xFE, 0xFF, int(r.integers(256))])), 6)


def mutate_values(data: bytes, rng) -> bytes:
    """A few bytes of a frame's content moved by a small step, so that the archive mostly stays
    valid and the decoders' frames, not only their codes, are compared."""
    return _recompressed(data, rng, lambda b, r: (b + int(r.choice([-2, -1, 1, 2]))) & 0xFF, 4)


def mutate_header(data: bytes, rng) -> bytes:
    c = _framed(data, rng)
    if c is None or not c[3]:
        return data
    t, off, n, p, at, _, _ = c
    p = bytearray(p)
    at = min(at, len(p))                              # a cut-off header: its bytes that are there
    i = int(rng.integers(at))
    if t == layout.RBLK and 8 <= i < 16:                # Step: an edge float64
        v = float(rng.choice([0.0, -1.0, 1e-300, 1e300, float("inf"), float("nan"), 5e-324]))
        struct.pack_into("<d", p, 8, v)
    else:
        p[i] = int(rng.choice([0, 1, 2, 3, 4, 5, 8, 9, 0x7F, 0xFF]))
    return _replace(data, off, n, bytes(p))


def _draco(data: bytes, rng):
    """(chunk offset, payload length, payload, Draco_Size) of the BIND chunk, or None."""
    c = _pick(data, rng, (layout.BIND,))
    if c is None:
        return None
    _, off, n = c
    p = data[off + 8:off + 8 + n]
    d = struct.unpack_from("<I", p)[0] if n >= 4 else 0
    return (off, n, p, d) if 0 < d <= n - 4 else None


def mutate_draco(data: bytes, rng) -> bytes:
    c = _draco(data, rng)
    if c is None:
        return data
    off, n, p, d = c
    p = bytearray(p)
    i = 4 + int(rng.integers(d))
    p[i] = int(rng.choice([p[i] ^ 0x80, (p[i] + 1) & 0xFF, (p[i] - 1) & 0xFF, 0, 0xFF, int(rng.integers(256))]))
    return _replace(data, off, n, bytes(p))


def draco_sweep(data: bytes):
    """(count, mutants): every one-byte change of the BIND chunk's Draco bitstream, CRC
    recomputed, in order (255 per byte)."""
    c = _draco(data, np.random.default_rng(0))
    if c is None:
        raise SystemExit("difffuzz: the sweep's file has no BIND chunk with a Draco bitstream")
    off, n, p, d = c
    mutants = (("draco-sweep", _replace(data, off, n, p[:i] + bytes([v]) + p[i + 1:]))
               for i in range(4, 4 + d) for v in range(256) if v != p[i])
    return 255 * d, mutants


MUTATORS = {
    "raw": fuzz_decoder.mutate,
    "meta": mutate_meta,
    "zstd": mutate_zstd,
    "content": mutate_content,
    "values": mutate_values,
    "header": mutate_header,
    "draco": mutate_draco,
}


def make_mutant(seeds: dict, rng, names=tuple(MUTATORS)) -> tuple[str, bytes]:
    """A mutant of a valid vector (half the time) or of an invalid one (each with one fault)."""
    name = names[int(rng.integers(len(names)))]
    pool = seeds["valid" if rng.integers(2) else "invalid"]
    data = pool[int(rng.integers(len(pool)))]
    for _ in range(int(rng.integers(1, 4))):
        data = MUTATORS[name](data, rng)
    return name, data


# --------------------------------------------------------------------------------------------
# decoders


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def decode_python(data: bytes, timeout: float):
    """(code, frames float32 [F, N, 3] or None, tau [F] or None), in the batch protocol's order;
    for a file with particle groups (spec 16) the frames are a list: the surface's [F, N, 3],
    then every other group's [F, G, 3], the order in which a batch decoder writes them."""
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        a = stretchskin.open(data, limits=fuzz_decoder.FUZZ_LIMITS)
        h = a.header
        groups = []
        for g in range(len(a.groups)):
            parts = []
            for b in range(h.block_count):
                first = int(h.first_frames[b])
                parts.append(a.frames(first, first + int(h.block_frames[b]), group=g))
            groups.append(np.concatenate(parts))
        frames = groups[0]
        v = a.rig.vertices.astype(np.float64)
        diag = float(np.linalg.norm(v.max(0) - v.min(0)))
        x = np.abs(frames.astype(np.float64)).max(axis=(1, 2))
        t = np.abs(a.bone_matrices()[..., 3]).max(axis=(1, 2))
        return 0, frames if len(groups) == 1 else groups, 1e-5 * diag + 1e-6 * (x + t)
    except stretchskin.StretchSkinError as exc:
        return exc.code, None, None
    except _Timeout:
        return HANG, None, None
    except Exception:       # noqa: BLE001 - any other exception is what we hunt
        return CRASH, None, None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)


class BatchDecoder:
    """A batch decoder process: paths in on stdin, ``CODE PATH`` lines out; restarted after a hang
    or a death."""

    def __init__(self, name: str, cmd: list[str], timeout: float, streaming: bool = False):
        self.name, self.cmd, self.timeout, self.streaming = name, cmd, timeout, streaming
        self.proc = None

    def _start(self):
        self.proc = subprocess.Popen(self.cmd + ["--tag", self.name], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, bufsize=0)
        self._buf = b""

    def decode(self, path: Path):
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        try:
            self.proc.stdin.write(str(path).encode() + b"\n")
        except BrokenPipeError:
            self.stop()
            return CRASH
        deadline = time.monotonic() + self.timeout
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            ready = select.select([self.proc.stdout], [], [], max(0.0, left))[0] if left > 0 else []
            if not ready:
                self.stop()
                return HANG
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:                           # died
                self.stop()
                return CRASH
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        code, got = line.decode().split(" ", 1)
        if got != str(path):
            raise RuntimeError(f"{self.name}: answered for {got!r}, asked for {path}")
        return int(code)

    def stop(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


def batch_decoders(args) -> list[BatchDecoder]:
    out = []
    if args.c:
        out.append(BatchDecoder("c", [str(args.c)], args.timeout))
    if args.ts:
        node = shutil.which("node")
        if node is None:
            raise SystemExit("difffuzz: node is not installed (needed for --ts)")
        out.append(BatchDecoder("ts", [node, str(args.ts)], args.timeout))
        if args.ts_stream:
            out.append(BatchDecoder("ts-stream", [node, str(args.ts), "--stream"], args.timeout, streaming=True))
    out += [BatchDecoder(name, cmd, args.timeout) for name, cmd in args.extra]
    return out


# --------------------------------------------------------------------------------------------


#: codes of chunk-reading steps 1-6 (spec section 3), which a whole-file decoder reports for the
#: whole file before any payload's own check (step 7), and which a streaming decoder, which MAY
#: interleave the steps, may find after a payload fault in an earlier chunk (CORRUPT also for
#: STRM's Block_Offset constraints, which a streaming decoder checks as the blocks arrive)
CHUNK_STEP_CODES = {4, 5, 6, 7, 8, 9}
TYPED = set(range(1, 11))


def compare(path: Path, py_code, py_frames, tau, others: dict, streaming: set) -> tuple[str | None, list]:
    """(why the outcomes differ or None, the streaming decoders whose code differs in the order
    section 3 allows them)."""
    whole = {"python": py_code, **{k: v for k, v in others.items() if k not in streaming}}
    if len(set(whole.values())) > 1:
        return "codes " + " ".join(f"{k}={v}" for k, v in {**whole, **others}.items()), []
    reordered = []
    for name in streaming & set(others):
        got = others[name]
        if got != py_code:
            if py_code in CHUNK_STEP_CODES and got in TYPED:
                reordered.append(name)
            else:
                return "codes " + " ".join(f"{k}={v}" for k, v in {**whole, **others}.items()), []
    if py_code != 0:
        return None, reordered
    segments = py_frames if isinstance(py_frames, list) else [py_frames]
    size = sum(p.size for p in segments)
    for name in others:
        f = Path(f"{path}.{name}.f32")
        got = np.fromfile(f, dtype="<f4") if f.exists() else np.zeros(0, np.float32)
        if got.size != size:
            return f"{name}: {got.size} floats, python {size}", []
        at = 0
        for g, want in enumerate(segments):
            part = got[at:at + want.size].reshape(want.shape).astype(np.float64)
            at += want.size
            err = np.abs(part - want).max(axis=(1, 2)) if want.shape[1] else np.zeros(len(want))
            if not (err <= tau).all():              # NaN in either fails too
                k = int(np.argmax(~(err <= tau)))
                return f"{name}: group {g} frame {k} differs by {err[k]:.6g}, tau {tau[k]:.6g}", []
    return None, reordered


def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    seeds = {kind: [p.read_bytes() for p in sorted((fuzz_decoder.VECTORS / kind).glob("*.ssk"))
                    if p.stat().st_size <= args.max_size or layout.RSDL in p.read_bytes()]
             for kind in ("valid", "invalid")}
    work = Path(tempfile.mkdtemp(prefix="ssk-difffuzz-"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    decoders = batch_decoders(args)
    streaming = {d.name for d in decoders if d.streaming}
    stream_order = collections.Counter()
    names = ["python"] + [d.name for d in decoders]
    outcomes = {n: collections.Counter() for n in names}
    per_mutator = collections.Counter()
    decoded = collections.Counter()             # mutants that decode, whose frames are compared
    bad = {"failed": 0, "disagreements": 0, "crashes": 0, "hangs": 0}
    slowest = collections.defaultdict(float)
    signal.signal(signal.SIGALRM, _alarm)
    log = (out / "disagreements.txt").open("a")
    if args.sweep:
        count, mutants = draco_sweep(Path(args.sweep).read_bytes())
    else:
        names = tuple(args.mutators)
        mutants = (make_mutant(seeds, rng, names) for _ in range(args.count))
        count = args.count
    it = enumerate(mutants)
    if args.progress:
        from tqdm import tqdm
        it = tqdm(it, unit="mutant", total=count)
    start = time.perf_counter()
    try:
        for i, (mutator, data) in it:
            per_mutator[mutator] += 1
            path = work / f"m{i:07d}.ssk"
            path.write_bytes(data)
            t0 = time.perf_counter()
            py_code, py_frames, tau = decode_python(data, args.timeout)
            slowest["python"] = max(slowest["python"], time.perf_counter() - t0)
            others = {}
            for d in decoders:
                t0 = time.perf_counter()
                others[d.name] = d.decode(path)
                slowest[d.name] = max(slowest[d.name], time.perf_counter() - t0)
            for n, c in {"python": py_code, **others}.items():
                outcomes[n][c] += 1
            decoded[mutator] += py_code == 0
            why, reordered = compare(path, py_code, py_frames, tau, others, streaming)
            for name in reordered:
                stream_order[name] += 1
            crashed = [n for n, c in {"python": py_code, **others}.items() if c in (CRASH, HANG)]
            bad["crashes"] += sum(1 for n, c in {"python": py_code, **others}.items() if c == CRASH)
            bad["hangs"] += sum(1 for n, c in {"python": py_code, **others}.items() if c == HANG)
            if why or crashed:
                bad["disagreements"] += bool(why)
                bad["failed"] += 1
                keep = out / f"seed{args.seed}-m{i:07d}-{mutator}.ssk"
                shutil.copyfile(path, keep)
                print(f"{keep.name}: {why or 'crash/hang ' + ','.join(crashed)}", file=log, flush=True)
                if not args.progress:
                    print(f"DIFF {keep}: {why or 'crash/hang ' + ','.join(crashed)}", flush=True)
            for f in work.glob(f"m{i:07d}.ssk*"):
                f.unlink()
    finally:
        for d in decoders:
            d.stop()
        log.close()
        shutil.rmtree(work, ignore_errors=True)
    return {"mutants": count, "seed": args.seed, "seconds": round(time.perf_counter() - start, 1),
            "decoders": names, "mutators": dict(per_mutator), "decoded": dict(decoded), **bad, "stream_order": dict(stream_order),
            "outcomes": {n: {str(k): v for k, v in sorted(c.items())} for n, c in outcomes.items()},
            "slowest_s": {k: round(v, 3) for k, v in slowest.items()}}


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "out" / "difffuzz"), help="where disagreeing inputs are kept")
    ap.add_argument("--report", default=None, help="write the JSON report here too")
    ap.add_argument("--c", default=str(C_BATCH), help="the C batch decoder ('' for none)")
    ap.add_argument("--ts", default=str(TS_BATCH), help="the TypeScript batch decoder script ('' for none)")
    ap.add_argument("--no-ts-stream", dest="ts_stream", action="store_false",
                    help="skip the TypeScript streaming reader")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds per input and decoder (a hang beyond)")
    ap.add_argument("--max-size", type=int, default=6000,
                    help="seeds larger than this are left out (speed), except those with a residual layer")
    ap.add_argument("--progress", action="store_true", help="a tqdm bar instead of a line per disagreement")
    ap.add_argument("--mutators", nargs="+", choices=list(MUTATORS), default=list(MUTATORS),
                    help="draw from these mutators only")
    ap.add_argument("--sweep", metavar="FILE", default=None,
                    help="instead of random mutants: every one-byte change of FILE's Draco bitstream")
    args = ap.parse_args(argv)
    args.extra = []             # more batch decoders: (name, command), for tests
    return args


def main(argv=None) -> int:
    args = parse(argv)
    for name in ("c", "ts"):
        p = getattr(args, name)
        if p and not Path(p).exists():
            raise SystemExit(f"difffuzz: {p} is missing (build it, or pass --{name} '')")
    report = run(args)
    text = json.dumps(report, indent=1)
    print(text)
    if args.report:
        Path(args.report).write_text(text + "\n")
    failed = report["failed"]
    print(f"{report['mutants'] - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
