"""The ``softtip`` command: one entry point, one sub-command per job.

Errors the user can fix print one line, ``softtip: error: …``, and exit with 2;
an interrupted run exits with 130 (Ctrl-C) or 143 (SIGTERM). No traceback reaches the
terminal unless ``SOFTTIP_DEBUG=1`` is set.

Everything printed that came from a file (link, joint and robot names, paths, messages) goes
through :func:`shown`: control characters escaped, at most :data:`MAX_NAME` characters, so a
name cannot forge lines or flood the terminal. A terminal that cannot encode a character
(``LANG=C`` with ASCII, Latin-1) gets a backslash escape instead of a UnicodeEncodeError.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

from .._interrupts import acknowledge, install, pending, restore, was_terminated
from ..exceptions import SofttipError
from . import bench, check_urdf, compare, info, live, plot, robots, run, stability, sweep, urdf, view
from ._table import MAX_MESSAGE, shown

COMMANDS = (info, check_urdf, urdf, bench, run, live, robots, plot, view, compare, sweep, stability)
"""The command modules, in the order of ``softtip --help``; each has ``add_command(sub)``."""

EPILOG = """\
examples:
  softtip run                           the paper scenario, MiFRENN controller -> results/paper_mifrenn
  softtip run --controller oracle       the known-Jacobian best case -> results/paper_oracle
  softtip compare results/paper_mifrenn results/paper_oracle
  softtip view results/paper_mifrenn    replay in the browser (Ctrl-C to stop)
  softtip live                          the closed loop in real time in the browser, steered while it runs
  softtip info                          the shipped arm's model summary
  softtip robots                        the robots known by name (softtip run --robot ur5)
  softtip check-urdf my_robot.urdf --tip-frame tool0
  softtip urdf --l1 0.5 --tip-radius 0.02 --out my_arm.urdf
"""


VALUE_LIKE = re.compile(r"^-(\.?\d|[xyzXYZ]$)")
"""Arguments that start with a minus sign but are values, not options: ``-z`` (``--tip-axis -z``),
``-1:1.5:6`` (a grid), ``-1e-3``, ``-.5`` and ``"-1 0 0"``. argparse's own rule takes only ``-1`` and
``-1.5`` for values, so ``--tip-axis -z`` was "expected one argument". No option of softtip looks like
this (they are ``-h`` and long options)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, with where to look for help.

    A value that starts with a minus sign (:data:`VALUE_LIKE`) is a value: ``--tip-axis -z`` and
    ``--knowledge -1:1.5:6`` parse as written in ``--help``.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # argparse reads this pattern to tell a value beginning with "-" from an option (3.10 to 3.14);
        # tests/test_cli.py checks every spelling, so a Python that stops reading it fails there
        self._negative_number_matcher = VALUE_LIKE

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"softtip: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``softtip`` command."""
    from .. import __version__

    parser = _Parser(
        prog="softtip",
        description="Simulate and control a robot whose end-effector is a soft hemispherical fingertip "
        "pressing on a rigid surface (Pinocchio dynamics, MiFRENN force control, Meshcat replay).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"softtip-pin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    for command in COMMANDS:
        command.add_command(sub)
    return parser


def _tolerant_streams() -> None:
    """A terminal that cannot encode a character gets a backslash escape instead of a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass


def _error_line(message: object) -> str:
    return f"softtip: error: {shown(message, MAX_MESSAGE)}"


def _interrupted() -> int:
    acknowledge()
    if was_terminated():
        print("softtip: terminated", file=sys.stderr)
        return 143
    print("softtip: interrupted", file=sys.stderr)
    return 130


def main(argv: list[str] | None = None) -> int:
    """Run the ``softtip`` command; return its exit status.

    SIGTERM and Ctrl-C are recorded by :mod:`softtip_pin._interrupts` before they raise: one that a
    library swallowed (trimesh catches ``BaseException``) still ends the command, with 143 or 130.
    """
    _tolerant_streams()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = install()
    try:
        status = int(args.func(args) or 0)
        if pending() is not None:  # a signal swallowed on the way: the command did not stop for it
            return _interrupted()
        return status
    except SofttipError as e:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        if pending() is not None:
            return _interrupted()
        print(_error_line(e), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Terminated (SIGTERM) too
        return _interrupted()
    except OSError as e:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        if pending() is not None:  # the signal's consequence (a library's state cut mid-way), not the error
            return _interrupted()
        print(_error_line(f"{e.strerror or e}: {e.filename or ''}".rstrip(": ")), file=sys.stderr)
        return 2
    except MemoryError:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(_error_line("out of memory; choose a shorter --duration, a larger --dt or a smaller model"),
              file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - the last net: a bug still ends in one line, not a traceback
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        if pending() is not None:
            # a SIGTERM or Ctrl-C that a library caught and turned into another error (matplotlib, cut in the
            # middle of a transform, raised "Invalid affine transformation matrix"): the signal ended the command
            return _interrupted()
        print(_error_line(f"internal error ({type(e).__name__}: {e}); run with SOFTTIP_DEBUG=1 for the traceback "
                          "and report it"), file=sys.stderr)
        return 1
    finally:
        restore(previous)
