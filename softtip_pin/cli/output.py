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
"""The folder's record of the files softtip wrote there (name, content hash, size)."""
MANIFEST_FORMAT = 2
"""2: each file's SHA-256, entered before the file appears ("pending") and confirmed after ("written");
1 (softtip 0.2 to 0.4): each file's size and modification time, entered after it was written."""
MAX_MANIFEST_BYTES = 1 << 20
"""Largest manifest read [bytes] (one of a run is about 1 kB)."""
MAX_SUMMARY_BYTES = 16 << 20
"""Largest summary.json read [bytes] (a paper run's is about 5 kB, a contour run's a few 100 kB)."""


def own_names() -> tuple[str, ...]:
    """Every name softtip writes in an output folder: only files of these names are ever removed."""
    from softtip_viz.figures import FIGURES

    return (*RUN_OUTPUTS, *FIGURES, "contour.png")


def _file_name_schema():
    from .._validate import Str

    return Str(255)


def manifest_schema():
    """What a manifest may hold: format 2's entries (sha256, size, state) or format 1's (size, mtime_ns)."""
    from .._validate import Int, Obj, Str

    entry = Obj({"sha256": Str(64), "size": Int(0), "mtime_ns": Int(), "state": Str(16, ("pending", "written"))},
                extra=None)
    return Obj({"written_by": Str(64), "format": Int(1, 100), "files": Obj(extra=entry)}, required=("files",))


def read_json_file(path: Path, max_bytes: int, schema, what: str):
    """A JSON file of softtip's, read whole under bounds and checked against ``schema``.

    Returns ``(value, None)``, or ``(None, fault)`` with one phrase saying what is wrong (absent, not a regular
    file, too large, too deep, not JSON, a field of the wrong type...). Never follows a symbolic link.
    """
    from .._io import read_regular_file
    from .._validate import SchemaFault, check, parse_json

    try:
        data = read_regular_file(path, max_bytes, lambda fault: SchemaFault("", fault), what, follow_symlinks=False)
        return check(parse_json(data, max_bytes), schema), None
    except SchemaFault as e:
        return None, str(e).rstrip(".")


def _regular_size(path: Path) -> int | None:
    try:
        st = os.lstat(path)
    except (OSError, ValueError):
        return None
    return st.st_size if stat.S_ISREG(st.st_mode) else None


class OutputRecord:
    """The manifest of an output folder: the files softtip wrote there, and only those are ever removed.

    Each file a command writes through :func:`~softtip_pin._io.atomic_write` inside :meth:`recording` is
    entered with its content's SHA-256 *before* it is renamed into place (state "pending"), and confirmed
    after ("written"): a run killed at any moment, by SIGKILL too, leaves a manifest that proves every file
    it wrote, so the same run again replaces them. A file is softtip's (:meth:`ours`) only while its name
    is one softtip writes (:func:`own_names`) and its content has the recorded hash: a file a user put
    there, or replaced ours with, is kept, whatever a manifest claims of it; so is everything in a folder
    without a manifest (a folder of softtip before 0.4, or your own). A manifest of format 1 (sizes and
    times, no hashes) proves nothing: its files are replaced when the run rewrites them, never removed
    (:attr:`legacy`). A damaged manifest (:attr:`fault`) proves nothing either. Call it while holding the
    folder's lock.
    """

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.fault: str | None = None
        self.legacy = False
        self.files: dict[str, dict] = self.recorded()

    def recorded(self) -> dict[str, dict]:
        """The manifest's files ({} when there is none, or it is damaged: then :attr:`fault` says why)."""
        path = self.out / MANIFEST
        if not os.path.lexists(path):
            return {}
        value, fault = read_json_file(path, MAX_MANIFEST_BYTES, manifest_schema(), "a manifest softtip wrote")
        if fault is not None:
            self.fault = fault
            return {}
        files = value["files"]
        bad = next((k for k in files if "/" in k or "\0" in k or k in ("", ".", "..") or len(k) > 255), None)
        if bad is not None:
            self.fault = f"files holds {bad[:40]!r}, not a file name"
            return {}
        self.legacy = value.get("format", 1) < MANIFEST_FORMAT or any("sha256" not in v for v in files.values())
        return files

    def ours(self, name: str, recorded: dict[str, dict] | None = None) -> bool:
        """True when ``name`` is one softtip writes and its content is what softtip recorded (its SHA-256)."""
        from .._io import sha256_file

        rec = (self.files if recorded is None else recorded).get(name)
        if rec is None or "sha256" not in rec or name not in own_names():
            return False
        size = _regular_size(self.out / name)
        if size is None or size != rec.get("size", size):
            return False
        try:
            return sha256_file(self.out / name) == rec["sha256"]
        except OSError:
            return False

    def replaceable(self, name: str) -> bool:
        """A file the run may write over without ``--force``: proven ours, or a format-1 manifest's own.

        A format-1 entry counts while the file has its recorded size and modification time: the same run
        again refreshes what an older softtip wrote (it never removes it: :meth:`clear`).
        """
        if self.ours(name):
            return True
        rec = self.files.get(name)
        if rec is None or "sha256" in rec or name not in own_names():
            return False
        try:
            st = os.lstat(self.out / name)
        except (OSError, ValueError):
            return False
        return stat.S_ISREG(st.st_mode) and (st.st_size, st.st_mtime_ns) == (rec.get("size"), rec.get("mtime_ns"))

    def clear(self, names=None) -> list[str]:
        """Remove the recorded files (of ``names``, default all) that are still ours; returns their names.

        A file the manifest cannot prove softtip's (no hash, another content, a name softtip never writes)
        is kept, and its entry is dropped unless a format-1 manifest's file is still as recorded.
        """
        removed = []
        for name in list(self.files):
            if names is not None and name not in names:
                continue
            if self.ours(name):
                with contextlib.suppress(FileNotFoundError):
                    (self.out / name).unlink()
                    removed.append(name)
        self.files = {k: v for k, v in self.files.items()
                      if k not in removed and (self.ours(k) or (names is not None and k not in names)
                                               or self.replaceable(k))}
        self._write()
        return removed

    @contextlib.contextmanager
    def recording(self):
        """Within the block, each own-named file :func:`atomic_write` puts in the folder is entered first."""
        from .._io import write_hook

        with write_hook(self):
            yield self

    def _mine(self, path: Path) -> bool:
        path = Path(path)
        return path.name in own_names() and path.parent.resolve() == self.out.resolve()

    def before(self, path: Path, tmp: Path) -> None:
        """:func:`~softtip_pin._io.write_hook`'s: ``tmp`` holds the whole content of ``path``; enter it."""
        from .._io import sha256_file

        if self._mine(path):
            self.files[Path(path).name] = {"sha256": sha256_file(tmp), "size": os.lstat(tmp).st_size,
                                           "state": "pending"}
            self._write()

    def after(self, path: Path) -> None:
        """:func:`~softtip_pin._io.write_hook`'s: ``path`` is in place; confirm its entry."""
        entry = self.files.get(Path(path).name)
        if self._mine(path) and entry is not None and entry.get("state") == "pending":
            entry["state"] = "written"
            self._write()

    def add(self, path: Path) -> Path:
        """Record ``path`` (a file just written in the folder) as softtip's, if :meth:`recording` did not yet."""
        from .._io import sha256_file

        path = Path(path)
        entry = self.files.get(path.name)
        if self._mine(path) and _regular_size(path) is not None and (entry is None or entry.get("state") != "written"):
            self.files[path.name] = {"sha256": sha256_file(path), "size": os.lstat(path).st_size, "state": "written"}
            self._write()
        return path

    def _write(self) -> None:
        from .._io import atomic_write_text

        atomic_write_text(self.out / MANIFEST, json.dumps({"written_by": "softtip", "format": MANIFEST_FORMAT,
                                                           "files": self.files}, indent=1) + "\n")
        self.legacy = any("sha256" not in v for v in self.files.values())


def clear_previous_run(out: Path) -> OutputRecord:
    """Remove a previous run's outputs, so the folder never mixes two runs; returns the folder's record.

    An old rollout.html or mifrenn.png would otherwise sit beside a --no-html or an oracle run's
    results. Only the files a previous command recorded in the manifest are removed (a user's
    ``summary.json`` or ``mifrenn.png`` stays), and the temporaries a killed run left.
    """
    from softtip_viz.figures import FIGURES

    from .._io import remove_stale_temporaries

    remove_stale_temporaries(out, (*RUN_OUTPUTS, *FIGURES, "contour.png", MANIFEST))
    record = OutputRecord(out)
    if record.fault is not None:
        print(f"note: {out}/{MANIFEST} was damaged ({record.fault}); it proves no file softtip's, so none is "
              "removed; a new one is written")
    elif record.legacy:
        print(f"note: {out}/{MANIFEST} is an older softtip's (sizes and times, no content hashes): it proves no file "
              "softtip's, so none is removed; those this run writes again are replaced")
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
