"""SIGTERM handled like Ctrl-C: the command keeps its partial results, then exits 143.

Shared by :mod:`softtip_pin.cli` (which installs the handler) and :mod:`softtip_pin.cli.commands`
(which picks the exit status), so neither imports the other.
"""

from __future__ import annotations

__all__ = ["Terminated", "was_terminated"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so it ends as Ctrl-C does (partial results kept), exit 143."""


_TERMINATED: list[int] = []


def was_terminated() -> bool:
    """True once SIGTERM has arrived (a command that kept partial results exits 143, not 130)."""
    return bool(_TERMINATED)


def _on_sigterm(signum, frame):
    _TERMINATED.append(signum)
    raise Terminated
