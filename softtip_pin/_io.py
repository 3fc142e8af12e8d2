"""Atomic file writes: a result file is either complete or absent, never half-written."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from .exceptions import SofttipError


@contextlib.contextmanager
def exclusive_lock(lock: Path, busy: Callable[[str], Exception]) -> Iterator[None]:
    """Hold ``lock`` (a file holding the owner's pid) exclusively for the ``with`` block.

    A second holder is refused at once with ``busy(owner_pid)``, never made to wait. Closing
    the descriptor releases the lock; the file stays (removing it would race with a waiting one).
    """
    import fcntl

    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as e:
        raise SofttipError(f"cannot create the lock {lock}: {e.strerror}; choose another --out") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            owner = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            raise busy(owner) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it over ``path``.

    The rename is atomic on POSIX file systems, so an interruption leaves either the
    old file or the new one, and the temporary file is removed on any failure.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise SofttipError(f"cannot write {path}: folder {directory} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as e:
        raise SofttipError(f"cannot write {path}: {e.strerror}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _pseudo_devices() -> set[int]:
    """Device numbers of /proc and /sys, whose "regular" files block or never end."""
    out = set()
    for root in ("/proc", "/sys"):
        try:
            out.add(os.stat(root).st_dev)
        except OSError:
            pass
    return out


def read_regular_file(path: str | Path, max_bytes: int, error: Callable[[str], Exception], expected: str,
                      limit_note: str = "") -> bytes:
    """Read at most ``max_bytes`` of a regular file, refusing anything else *before* reading.

    The file is opened non-blocking (a FIFO would otherwise block the ``open``), then
    checked with ``fstat`` on the open descriptor: a FIFO, a device, a directory, or a file
    of /proc or /sys (``/proc/kmsg`` blocks, ``/proc/self/…`` lie about their size) is
    refused, as is a file over ``max_bytes``. ``error(fault)`` builds the exception.
    """
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise error("file not found; check the path.") from None
    except OSError as e:
        raise error(f"cannot be opened ({e.strerror}); check the path and its permissions.") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_dev in _pseudo_devices():
            raise error(f"not a regular file; pass {expected}.")
        if st.st_size > max_bytes:
            raise error(f"file is {st.st_size} bytes, over the {max_bytes}-byte limit{limit_note}.")
        os.set_blocking(fd, True)
        chunks, total = [], 0
        while total <= max_bytes:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > max_bytes:  # it grew while we read
            raise error(f"file is over the {max_bytes}-byte limit{limit_note}.")
        return b"".join(chunks)
    except OSError as e:
        raise error(f"cannot be read ({e.strerror}).") from None
    finally:
        os.close(fd)
