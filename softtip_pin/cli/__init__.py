"""The command line: ``softtip COMMAND``, one module a command, and what they share.

:mod:`.main` is the thin dispatcher (the parser, the one-line errors, the exit codes); each command
lives in a module of its own; the shared pieces are the flags (:mod:`.flags`), the output folder
(:mod:`.output`), the table and the escaping of names read from files (:mod:`._table`) and the
signal handling (:mod:`._signals`). The CLI is the top layer: it may import every layer below it
and ``softtip_viz``; nothing imports it.
"""

from .main import build_parser, main

__all__ = ["main", "build_parser"]
