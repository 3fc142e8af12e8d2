"""The output folder of a command, and what a command prints while it works.

The folder is made and probed, locked against a second command, and cleared of a previous run's
files (only those the run recorded as its own in the folder's manifest, :class:`OutputRecord`);
progress goes to stderr, tables to stdout.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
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
    from .._io import probe_writable

    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe_writable(out)  # a unique name, O_EXCL: a link planted in the folder is never written through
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


MANIFEST = ".softtip-files.json"
"""The folder's record of the files softtip wrote there (name, size, modification time)."""


def _stat_entry(path: Path) -> dict | None:
    try:
        st = os.lstat(path)
    except OSError:
        return None
    if not stat.S_ISREG(st.st_mode):
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


class OutputRecord:
    """The manifest of an output folder: the files softtip wrote there, and only those are ever removed.

    A run clears the files the previous command recorded (:meth:`clear`) and records each file as it
    writes it (:meth:`add`, the manifest rewritten atomically each time, so a killed run leaves an exact
    record). A recorded file is removed only while it is still the very file written (a regular file of
    the recorded size and modification time): a file a user put there, or replaced ours with, is kept,
    and so is everything in a folder without a manifest (a folder of softtip before 0.4, or your own).
    Call it while holding the folder's lock.
    """

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.files: dict[str, dict] = {}

    def recorded(self) -> dict[str, dict]:
        """The manifest's files ({} when there is none, or it is damaged)."""
        from .._io import read_regular_file

        try:
            data = read_regular_file(self.out / MANIFEST, 1 << 20, lambda fault: ValueError(fault), "a manifest",
                                     follow_symlinks=False)
            files = json.loads(data.decode("utf-8")).get("files", {})
        except (ValueError, AttributeError, UnicodeDecodeError):
            return {}
        return {k: v for k, v in files.items() if isinstance(k, str) and "/" not in k and isinstance(v, dict)}

    def ours(self, name: str, recorded: dict[str, dict] | None = None) -> bool:
        """True when ``name`` is still the very file softtip recorded."""
        rec = (self.recorded() if recorded is None else recorded).get(name)
        now = _stat_entry(self.out / name)
        return rec is not None and now is not None and now == {"size": rec.get("size"), "mtime_ns": rec.get("mtime_ns")}

    def clear(self, names=None) -> list[str]:
        """Remove the recorded files (of ``names``, default all) that are still ours; returns their names."""
        recorded = self.recorded()
        removed = []
        for name in list(recorded):
            if names is not None and name not in names:
                continue
            if self.ours(name, recorded):
                with contextlib.suppress(FileNotFoundError):
                    (self.out / name).unlink()
                    removed.append(name)
        self.files = {k: v for k, v in recorded.items() if k not in removed and self.ours(k, recorded)}
        self._write()
        return removed

    def add(self, path: Path) -> Path:
        """Record ``path`` (a file just written in the folder) as softtip's; returns it."""
        path = Path(path)
        entry = _stat_entry(path)
        if entry is not None and path.parent.resolve() == self.out.resolve():
            self.files[path.name] = entry
            self._write()
        return path

    def _write(self) -> None:
        from .._io import atomic_write_text

        atomic_write_text(self.out / MANIFEST, json.dumps({"written_by": "softtip", "files": self.files},
                                                          indent=1) + "\n")


def clear_previous_run(out: Path) -> OutputRecord:
    """Remove a previous run's outputs, so the folder never mixes two runs; returns the folder's record.

    An old rollout.html or mifrenn.png would otherwise sit beside a --no-html or an oracle run's
    results. Only the files a previous command recorded in the manifest are removed (a user's
    ``summary.json`` or ``mifrenn.png`` stays), and the temporaries a killed run left.
    """
    from softtip_viz.figures import FIGURES

    from .._io import remove_stale_temporaries

    remove_stale_temporaries(out, (*RUN_OUTPUTS, *FIGURES, MANIFEST))
    record = OutputRecord(out)
    record.clear()
    return record


def not_ours(out: Path, names, written) -> list[str]:
    """Files of ``names`` in ``out`` that this command did not write (an earlier run's, or a user's)."""
    mine = {Path(w).name for w in written}
    return sorted(n for n in names if n not in mine and os.path.lexists(out / n))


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
