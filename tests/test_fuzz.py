"""A short fixed-seed fuzz pass over the Python decoder (the long runs are in tools/fuzz_decoder.py):
mutated real vectors give only the library's typed errors, fast, in bounded memory."""
from __future__ import annotations

import fuzz_decoder
from stretchskin.decode import skin


def test_fixed_seed_mutations_raise_only_typed_errors():
    report = fuzz_decoder.run_mutations(4000, seed=11, per_input_s=5.0)
    assert report["failures"] == []
    codes = report["codes"]
    # the mutations reach every layer: decodes, CRCs, payload checks, chunk order, the bind pose
    for code in (0, 1, 4, 5, 6, 9, 10):
        assert codes.get(code, 0) > 0, codes
    assert report["slowest_s"] < 5.0
    assert report["peak_rss_mb"] < 1024


def test_the_oracle_catches_an_untyped_exception(monkeypatch):
    real = skin.parse_skin

    def buggy(payload, offset, vertex_count, *args):
        if vertex_count > 100:                          # any worm or Sibernetic mesh reaching SKIN
            raise IndexError("planted bug")
        return real(payload, offset, vertex_count, *args)
    monkeypatch.setattr("stretchskin.decode.archive.parse_skin", buggy)
    report = fuzz_decoder.run_mutations(600, seed=3)
    assert any("planted bug" in why for _, why in report["failures"])
