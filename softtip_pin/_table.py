"""Plain-text tables for the CLI (shared by cli and cli_run, so neither imports the other)."""

from __future__ import annotations


def table(rows: list[tuple[str, ...]], header: tuple[str, ...] | None = None) -> str:
    """Rows (and an optional header with a rule under it) in left-aligned columns."""
    allrows = ([header] if header else []) + [tuple(str(c) for c in r) for r in rows]
    widths = [max(len(r[i]) for r in allrows) for i in range(len(allrows[0]))]
    lines = []
    for k, r in enumerate(allrows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)).rstrip())
        if header and k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)
