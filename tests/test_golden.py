"""Golden files: the encoder writes the same bytes as recorded, for several settings.
A missing or different golden table fails; only tools/make_golden.py --update rewrites it."""
from __future__ import annotations

import pytest

import make_golden


def test_encoder_output_matches_the_golden_table():
    assert make_golden.GOLDEN.exists(), "tests/golden/encoder.tsv is missing: run tools/make_golden.py --update"
    known = make_golden.read_table()
    assert known, "the golden table has no rows"
    outs = make_golden.outputs()
    key = make_golden.platform_key()
    if key in known:
        assert make_golden.rows(outs, key) == known[key]
        return
    # another CPU kind rounds differently: the sizes of every recorded platform within 1%
    for rows in known.values():
        sizes = {line.split("\t")[1]: int(line.split("\t")[2]) for line in rows}
        assert set(sizes) == set(outs), f"golden settings {sorted(sizes)} != {sorted(outs)}"
        for name, data in outs.items():
            assert abs(len(data) - sizes[name]) <= 0.01 * sizes[name], (key, name, len(data), sizes[name])


def test_same_bytes_on_a_second_run():
    first, second = make_golden.outputs(), make_golden.outputs()
    assert first == second


def _chunks(data: bytes):
    from stretchskin.container import layout
    out, off = [], layout.HEADER_SIZE
    while off + layout.CHUNK_HEAD.size <= len(data):
        ctype, n = layout.CHUNK_HEAD.unpack_from(data, off)
        out.append((ctype.decode("latin-1"), off, data[off:off + layout.CHUNK_OVERHEAD + n]))
        off += layout.CHUNK_OVERHEAD + n
    return out


def test_golden_archive_bytes():
    """The bytes of one golden archive are kept; a difference names the chunks that changed."""
    outs = make_golden.outputs()
    for name, path in make_golden.GOLDEN_BYTES.items():
        assert path.exists(), f"{path} is missing: run tools/make_golden.py --update"
        expected, got = path.read_bytes(), outs[name]
        if got != expected:
            old, new = _chunks(expected), _chunks(got)
            changed = [f"{a[0]}#{i} at {a[1]}: {len(a[2])} -> {len(b[2])} bytes"
                       for i, (a, b) in enumerate(zip(old, new)) if a[2] != b[2]]
            pytest.fail(f"{name}: {len(expected)} -> {len(got)} bytes; chunks that differ: {changed}; "
                        f"chunk counts {len(old)} -> {len(new)}")
