"""The import rules of docs/architecture.md, checked on the source: each room of the package
imports only the rooms the document allows it."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "codec" / "src" / "stretchskin"
DOC = ROOT / "docs" / "architecture.md"


def allowed_imports() -> dict[str, set[str]]:
    """The table of docs/architecture.md: ``| room | may import |`` rows between the markers."""
    text = DOC.read_text(encoding="utf-8")
    block = text[text.index("<!-- import-rules:begin -->"):text.index("<!-- import-rules:end -->")]
    rules = {}
    for line in block.splitlines():
        m = re.match(r"\|\s*`([\w.]+)`\s*\|\s*(.*?)\s*\|", line)
        if m:
            rules[m.group(1)] = set(re.findall(r"`([\w.]+)`", m.group(2)))
    return rules


def room_of(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    return rel.parts[0]


def imported_rooms(path: Path, source: str | None = None) -> set[str]:
    """The package rooms that ``path`` imports (relative imports and ``stretchskin.x`` imports)."""
    package = list(path.relative_to(PACKAGE).parts[:-1])
    out = set()
    text = path.read_text(encoding="utf-8") if source is None else source
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[:len(package) - (node.level - 1)]
            target = base + (node.module.split(".") if node.module else [])
            if target:
                out.add(target[0])
            else:
                out.update(a.name for a in node.names)            # from .. import x
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("stretchskin."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("stretchskin."))
    return out


def test_every_room_is_in_the_table():
    rules = allowed_imports()
    rooms = {room_of(p) for p in PACKAGE.rglob("*.py")}
    assert rooms <= set(rules), f"rooms missing from docs/architecture.md: {sorted(rooms - set(rules))}"


def test_imports_follow_the_rules():
    rules = allowed_imports()
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        room = room_of(path)
        extra = imported_rooms(path) - rules[room] - {room}
        if extra:
            bad.append(f"{path.relative_to(ROOT)} ({room}) imports {sorted(extra)}")
    assert not bad, "\n".join(bad)


def test_the_key_rules_are_in_the_table():
    """container/ is framing only; the decoder never reaches the encoder."""
    rules = allowed_imports()
    assert not rules["container"] & {"encoder", "decode", "common", "ingest"}
    assert "encoder" not in rules["decode"] and "encoder" not in rules["common"]
    assert "encoder" not in rules["gltf"]


def test_a_rule_breach_is_found():
    """The checker itself: a decode module importing the encoder, in each spelling, is reported."""
    probe = PACKAGE / "decode" / "probe.py"
    for source in ("from ..encoder import writer\n", "from ..encoder.writer import x\n",
                   "import stretchskin.encoder.writer\n", "from stretchskin.encoder import api\n", "from .. import encoder\n"):
        assert "encoder" in imported_rooms(probe, source), source
    assert imported_rooms(probe, "from .stream import parse_block\n") == {"decode"}
