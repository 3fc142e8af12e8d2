"""Every file a message, a docstring or a doc cites exists in the repository (issue 25, item 4).

The package's string literals (read from the AST: messages, docstrings), the README and docs/*.md (and
kernel/README.md) are scanned for repository paths (``docs/model.md``, ``softtip_pin/sim/scenario.py``,
``benchmarks/live_jitter.py``, ``kernel/include/...``), bare upper-case doc names (``MODEL.md``) and
markdown links to relative files; each must exist. Paths under folders a run writes (``results/``,
``build/``) and placeholders (``my_arm.urdf``, ``DIR/...``) are not files of the repository.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = r"(?:docs|benchmarks|kernel|softtip_pin|viz|tests|urdf|\.ci|changes)"
EXT = r"(?:md|py|hpp|cpp|h|txt|toml|urdf|json|png|js|html|css|sh|yaml|yml|cfg)"
REPO_PATH = re.compile(rf"(?<![\w./-]){TOP}/[\w./-]*?\.{EXT}(?![\w])")
BARE_DOC = re.compile(r"(?<![\w./-])([A-Z][A-Z_]+\.md)\b")
MD_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _package_strings() -> list[tuple[str, str]]:
    out = []
    for path in sorted((ROOT / "softtip_pin").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), rel)):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                out.append((f"{rel}:{node.lineno}", node.value))
    return out


def _docs() -> list[Path]:
    return [ROOT / "README.md", ROOT / "kernel" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _exists(ref: str, base: Path) -> bool:
    ref = ref.split("#", 1)[0].rstrip(".,;:")
    if not ref:
        return True
    return (base / ref).exists() or (ROOT / ref).exists()


def cited(text: str, where: str, base: Path, links: bool) -> list[str]:
    """The references in ``text`` that name no file (``where: ref``)."""
    bad = []
    for m in REPO_PATH.finditer(text):
        ref = m.group(0)
        if "*" in ref or "{" in ref or re.search(r"/[A-Z]+\.", ref):  # a pattern or a placeholder (cli/NAME.py)
            continue
        if not (ROOT / ref.rstrip(".")).exists():
            bad.append(f"{where}: {ref}")
    for m in BARE_DOC.finditer(text):
        name = m.group(1)
        if not any((d / name).exists() for d in (ROOT, ROOT / "docs", base)):
            bad.append(f"{where}: {name}")
    if links:
        for m in MD_LINK.finditer(text):
            ref = m.group(1)
            if re.match(r"[a-z]+:", ref) or ref.startswith("#"):
                continue
            if not _exists(ref, base):
                bad.append(f"{where}: ]({ref})")
    return bad


def test_every_path_the_package_cites_exists():
    bad = [b for where, s in _package_strings() for b in cited(s, where, ROOT, links=False)]
    assert not bad, "the package cites files the repository does not have:\n" + "\n".join(bad)


@pytest.mark.parametrize("doc", _docs(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_path_a_doc_cites_exists(doc):
    text = doc.read_text()
    bad = []
    for i, line in enumerate(text.splitlines(), 1):
        bad += cited(line, f"{doc.relative_to(ROOT)}:{i}", doc.parent, links=True)
    assert not bad, "the docs cite files the repository does not have:\n" + "\n".join(bad)


def test_the_scan_finds_what_it_forbids():
    assert cited("see MODEL.md §6", "x", ROOT, False) == ["x: MODEL.md"]
    assert cited("in softtip_pin/scenario_nope.py", "x", ROOT, False) == ["x: softtip_pin/scenario_nope.py"]
    assert cited("[a](nope/none.md)", "x", ROOT, True) == ["x: ](nope/none.md)"]
    assert cited("docs/model.md and [m](docs/model.md#energy) and README.md", "x", ROOT, True) == []
