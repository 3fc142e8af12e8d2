"""Plain-text tables for the CLI (shared by cli and cli_run, so neither imports the other)."""

from __future__ import annotations

import unicodedata

MAX_NAME = 80
"""Longest name printed in a table cell [characters]; longer ones end with "…"."""
MAX_MESSAGE = 2000
"""Longest error message printed [characters]."""


def shown(text: object, limit: int = MAX_NAME) -> str:
    """``text`` safe for one terminal line: control and format characters escaped, at most ``limit`` characters.

    A link named ``"a&#10;OK  robot …"`` would otherwise print a forged line; one of 1 MB, 1 MB.
    """
    s = str(text)
    if len(s) > 4 * limit:
        s = s[: 4 * limit]
    if not s.isprintable():
        s = "".join(c if c.isprintable() and unicodedata.category(c)[0] != "C"
                    else c.encode("unicode_escape").decode("ascii") for c in s)
    return s if len(s) <= limit else s[: limit - 1] + "…"


def table(rows: list[tuple[str, ...]], header: tuple[str, ...] | None = None) -> str:
    """Rows (and an optional header with a rule under it) in left-aligned columns, every cell :func:`shown`."""
    allrows = ([header] if header else []) + [tuple(shown(c) for c in r) for r in rows]
    widths = [max(len(r[i]) for r in allrows) for i in range(len(allrows[0]))]
    lines = []
    for k, r in enumerate(allrows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)).rstrip())
        if header and k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)
