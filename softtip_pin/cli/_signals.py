"""SIGTERM handled like Ctrl-C: the command keeps its partial results, then exits 143.

The bookkeeping lives beneath every layer, in :mod:`softtip_pin._interrupts` (the viewer and the
studies check it too); this module keeps the names the CLI uses.
"""

from __future__ import annotations

from .._interrupts import Terminated, acknowledge, on_signal, pending, raise_pending, was_terminated

__all__ = ["Terminated", "was_terminated", "acknowledge", "pending", "raise_pending", "_on_sigterm"]

_on_sigterm = on_signal
