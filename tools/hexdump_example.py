"""Annotated hexdump of a small archive, for spec section 14.

    python tools/hexdump_example.py [FILE]            # print (default tests/vectors/valid/minimal.ssk)
    python tools/hexdump_example.py --update-spec     # rewrite the block in format-spec/spec.md
"""
from __future__ import annotations

import struct
import sys
from pathlib import Path

import msgpack

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "codec" / "src"))
from stretchskin.container import layout  # noqa: E402

BEGIN, END = "<!-- hexdump:begin -->", "<!-- hexdump:end -->"


def hexline(data: bytes, off: int, n: int, note: str, width: int = 16) -> list[str]:
    out = []
    for i in range(0, max(n, 1), width):
        chunk = data[off + i:off + min(n, i + width)]
        text = " ".join(f"{b:02x}" for b in chunk)
        out.append(f"{off + i:06x}  {text:<{3 * width}} {note if i == 0 else ''}".rstrip())
    return out


def zstd_note(data: bytes, off: int, n: int, content: str) -> str:
    """What a zstd frame's header says (RFC 8878 3.1.1.1: single segment, content checksum)."""
    fhd = data[off + 4]
    parts = ["single segment" if fhd & 0x20 else "windowed", "content checksum in its last 4 bytes" if fhd & 0x04 else "no checksum"]
    return f"zstd frame ({content}; Frame_Header_Descriptor 0x{fhd:02x}: {', '.join(parts)})"


def dump(data: bytes) -> list[str]:
    lines = hexline(data, 0, 8, "Signature")
    major, minor, flags = struct.unpack_from("<BBH", data, 8)
    lines += hexline(data, 8, 4, f"Version_Major {major}, Version_Minor {minor}, Flags {flags}")
    off = layout.HEADER_SIZE
    while off < len(data):
        t, n = struct.unpack_from("<4sI", data, off)
        name = t.decode()
        lines.append("")
        lines += hexline(data, off, 8, f"chunk {name}, Length {n}")
        p = off + 8
        if t == layout.META:
            meta = msgpack.unpackb(data[p:p + n], raw=False)
            lines += hexline(data, p, n, "msgpack map: " + ", ".join(f"{k}={v!r}" for k, v in meta.items()), 16)
        elif t == layout.BIND:
            d = struct.unpack_from("<I", data, p)[0]
            lines += hexline(data, p, 4, f"Draco_Size {d}")
            lines += hexline(data, p + 4, min(d, 32), f"Draco bitstream ('DRACO' magic), {d} bytes (first 32 shown)")
            lc = struct.unpack_from("<I", data, p + 4 + d)[0]
            lines += hexline(data, p + 4 + d, 4, f"Loose_Count {lc}")
        elif t == layout.BONE:
            b = struct.unpack_from("<I", data, p)[0]
            lines += hexline(data, p, 4, f"Bone_Count {b}")
            for j in range(b):
                rec = struct.unpack_from("<i3f4f", data, p + 4 + 32 * j)
                lines += hexline(data, p + 4 + 32 * j, 32, f"bone {j}: Parent {rec[0]}, Pivot {tuple(round(x, 6) for x in rec[1:4])}, "
                                 f"Orientation {tuple(round(x, 6) for x in rec[4:8])}")
        elif t == layout.SKIN:
            k, isz, wsz, r = struct.unpack_from("<BBBB", data, p)
            lines += hexline(data, p, 4, f"Influences {k}, Index_Size {isz}, Weight_Size {wsz}, Reserved {r}")
            lines += hexline(data, p + 4, n - 4, zstd_note(data, p + 4, n - 4, "index planes then weight planes"))
        elif t == layout.STRM:
            fc, bc, mode, _, rs, ts, ss = layout.STRM_HEAD.unpack_from(data, p)
            lines += hexline(data, p, 12, f"Frame_Count {fc}, Block_Count {bc}, Scale_Mode {mode}, Reserved")
            lines += hexline(data, p + 12, 24, f"Rotation_Step {rs:g}, Translation_Step {ts:g}, Scale_Step {ss:g}")
            for i in range(bc):
                o, ff, nf = layout.STRM_ENTRY.unpack_from(data, p + 36 + 16 * i)
                lines += hexline(data, p + 36 + 16 * i, 16, f"block {i}: Block_Offset {o}, First_Frame {ff}, Block_Frames {nf}")
        elif t == layout.FBLK:
            ff, nf, pred, c = layout.FBLK_HEAD.unpack_from(data, p)
            widths = list(data[p + 10:p + 10 + c])
            lines += hexline(data, p, 10, f"First_Frame {ff}, Block_Frames {nf}, Predictor {pred}, Plane_Count {c}")
            lines += hexline(data, p + 10, c, f"Width {widths}")
            lines += hexline(data, p + 10 + c, n - 10 - c, zstd_note(data, p + 10 + c, n - 10 - c, "the planes"))
        lines += hexline(data, p + n, 4, f"CRC-32 of '{name}' + payload")
        off = p + n + 4
    return lines


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    path = ROOT / "tests" / "vectors" / "valid" / "minimal.ssk"
    if argv and argv[0] != "--update-spec":
        path = Path(argv[0])
    text = "\n".join(dump(path.read_bytes()))
    if argv and argv[0] == "--update-spec":
        spec = ROOT / "format-spec" / "spec.md"
        s = spec.read_text()
        a, b = s.index(BEGIN) + len(BEGIN), s.index(END)
        spec.write_text(s[:a] + "\n```\n" + text + "\n```\n" + s[b:])
    else:
        print(text)


if __name__ == "__main__":
    main()
