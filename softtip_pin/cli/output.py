"""The output folder of a command, and what a command prints while it works.

The folder is made and probed, locked against a second command, and cleared of a previous run's
files; progress goes to stderr, tables to stdout.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

from ..exceptions import SofttipError


def progress_printer(label: str):
    """A ``progress(fraction)`` callback: a bar on a terminal, a line every 25 % otherwise (stderr)."""
    tty = sys.stderr.isatty()
    state = {"last": -1, "t0": time.monotonic()}

    def report(frac: float) -> None:
        pct = int(frac * 100)
        if tty:
            if pct != state["last"]:
                bar = "#" * (pct // 4)
                el = time.monotonic() - state["t0"]
                print(f"\r  {label} [{bar:<25s}] {pct:3d}%  {el:5.1f} s", end="", file=sys.stderr, flush=True)
                if frac >= 1.0:
                    print(file=sys.stderr)
        elif pct // 25 != state["last"] // 25 or frac >= 1.0:
            print(f"  {label}: {pct}%", file=sys.stderr, flush=True)
        state["last"] = pct

    return report


def prepare_out(path: str) -> Path:
    """Make the output folder and probe that it is writable (one line naming it otherwise)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".softtip-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise SofttipError(f"cannot write to the output folder {out}: {e.strerror}; choose another --out") from None
    return out


RUN_OUTPUTS = ("rollout.npz", "summary.json", "rollout.html")
"""What ``softtip run`` writes besides the figures (``softtip_viz.FIGURES``)."""


class FolderBusyError(SofttipError):
    """Another softtip command is writing to the same output folder."""


@contextlib.contextmanager
def folder_lock(out: Path):
    """Hold ``out/.softtip.lock`` for the command's lifetime: a second run into the same folder is refused."""
    from .._io import exclusive_lock

    def busy(owner: str) -> SofttipError:
        return FolderBusyError(f"{out} is being written by another softtip command (pid {owner}); wait for it "
                               "to finish, or choose another --out")

    with exclusive_lock(out / ".softtip.lock", busy):
        yield out


def clear_previous_run(out: Path) -> None:
    """Remove a previous run's outputs, so the folder never mixes two runs.

    An old rollout.html or mifrenn.png would otherwise sit beside a --no-html or an oracle
    run's results. Only done in a folder that holds a previous run (rollout.npz or summary.json).
    """
    from softtip_viz.figures import FIGURES

    if not any((out / name).exists() for name in ("rollout.npz", "summary.json")):
        return
    for name in (*RUN_OUTPUTS, *FIGURES):
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()


def print_table(rows, header=None) -> None:
    """Print rows as an aligned table (names read from files escaped by the caller)."""
    from ._table import table

    print(table(rows, header))


def load_rollout(path: str):
    """``(Rollout, path)`` from a run folder or a rollout.npz (one line when there is none)."""
    from ..sim.rollout import Rollout

    p = Path(path)
    if p.is_dir():
        p = p / "rollout.npz"
    if not p.exists():
        raise SofttipError(f"{path}: no rollout found (expected a folder written by softtip run, or a rollout.npz)")
    return Rollout.load(p), p
