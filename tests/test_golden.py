"""Golden files: the encoder writes the same bytes as recorded, for several settings.
A missing or different golden table fails; only tools/make_golden.py --update rewrites it."""
from __future__ import annotations

import make_golden


def test_encoder_output_matches_the_golden_table():
    assert make_golden.GOLDEN.exists(), "tests/golden/encoder.tsv is missing: run tools/make_golden.py --update"
    expected = make_golden.GOLDEN.read_text()
    got = make_golden.table(make_golden.outputs())
    assert got == expected


def test_same_bytes_on_a_second_run():
    first, second = make_golden.outputs(), make_golden.outputs()
    assert first == second
