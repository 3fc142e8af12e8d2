"""The files softtip writes and reads: atomic, never through a link, bounded.

* A result file is either complete or absent, never half-written (:func:`atomic_write`: a
  temporary beside it, renamed over it; a temporary left by a killed process is removed by the next
  command in that folder, :func:`remove_stale_temporaries`).
* A file softtip opens to write in place (a lock, an appended results file, a probe) is opened with
  ``O_NOFOLLOW`` and must be a regular file with one link (:func:`open_own_file`): a symbolic link or
  a hard link planted at that name is refused, never followed, so no other file is truncated or
  appended to. A rename (:func:`atomic_write`) replaces a link itself, never what it points at.
* A file read from a user is opened non-blocking and checked before reading
  (:func:`read_regular_file`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from .exceptions import SofttipError

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


def open_own_file(path: str | Path, flags: int, remedy: str = "remove it, or choose another folder") -> int:
    """A descriptor of a file softtip writes in place, opened without following a link at ``path``.

    ``flags`` are ``os.open``'s (``O_RDWR | O_CREAT``, ``O_WRONLY | O_APPEND | O_CREAT``…); ``O_NOFOLLOW``
    is added, and the open file must be a regular file with a single link: a symbolic link, a FIFO, a
    device or a hard link to another file at that name is refused with one sentence (naming the
    ``remedy``), before anything is written.
    """
    try:
        fd = os.open(path, flags | _NOFOLLOW | _CLOEXEC | os.O_NONBLOCK, 0o644)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise SofttipError(f"{path} is a symbolic link; softtip never writes through one (it could point at "
                               f"any file): {remedy}") from None
        raise SofttipError(f"cannot open {path}: {e.strerror}; {remedy}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            what = "a hard link to another file" if stat.S_ISREG(st.st_mode) else "not a regular file"
            raise SofttipError(f"{path} is {what}; softtip writes only files of its own there: {remedy}")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def probe_writable(folder: Path) -> None:
    """Create and remove a uniquely named file in ``folder`` (``O_EXCL``: never through a planted link)."""
    fd, name = tempfile.mkstemp(prefix=".softtip-write-test.", dir=folder)
    os.close(fd)
    os.unlink(name)


def append_line(path: str | Path, line: str, remedy: str = "remove it, or choose another folder",
                sync: bool = True) -> None:
    """Append one line to ``path`` (never through a link), on a fresh line after a torn one, then fsync.

    ``sync=False`` leaves the fsync to the caller (the OS holds the line meanwhile: a killed process loses none).
    """
    fd = open_own_file(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, remedy)
    try:
        data = line.encode("utf-8")
        size = os.fstat(fd).st_size
        if size and os.pread(fd, 1, size - 1) != b"\n":  # a torn last line from an interruption
            data = b"\n" + data
        os.write(fd, data)
        if sync:
            os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def exclusive_lock(lock: Path, busy: Callable[[str], Exception]) -> Iterator[None]:
    """Hold ``lock`` (a file holding the owner's pid) exclusively for the ``with`` block.

    A second holder is refused at once with ``busy(owner_pid)``, never made to wait. Closing
    the descriptor releases the lock; the file stays (removing it would race with a waiting one).
    The lock is opened without following a link (:func:`open_own_file`): a link planted at its
    name is refused, not truncated through.
    """
    import fcntl

    fd = open_own_file(lock, os.O_RDWR | os.O_CREAT, "remove it, or choose another --out")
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
    try:  # the pid in the name: remove_stale_temporaries knows a dead writer's leftovers
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=directory)
    except OSError as e:
        raise SofttipError(f"cannot write {path}: {e.strerror}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
    try:
        write(tmp_path)
        for hook in tuple(_WRITE_HOOKS):  # a folder's manifest enters the file before it appears
            hook.before(path, tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    for hook in tuple(_WRITE_HOOKS):
        hook.after(path)
    return path


_WRITE_HOOKS: list = []


@contextlib.contextmanager
def write_hook(hook) -> Iterator[None]:
    """Within the block, :func:`atomic_write` calls ``hook.before(path, tmp)`` and ``hook.after(path)``.

    ``before`` once ``tmp`` holds the whole content and before it is renamed to ``path``, ``after`` after
    the rename. An output folder's manifest (softtip_pin.cli.output.OutputRecord) records each file so, with its content
    hash, before it appears: a run killed at any moment leaves a manifest that proves every file it wrote.
    """
    _WRITE_HOOKS.append(hook)
    try:
        yield
    finally:
        _WRITE_HOOKS.remove(hook)


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """The SHA-256 of a file's content (hex), read in chunks, never through a link."""
    import hashlib

    h = hashlib.sha256()
    fd = os.open(path, os.O_RDONLY | _NOFOLLOW | _CLOEXEC | os.O_NONBLOCK)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(errno.EINVAL, "not a regular file")
        while True:
            b = os.read(fd, chunk)
            if not b:
                break
            h.update(b)
    finally:
        os.close(fd)
    return h.hexdigest()


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def remove_stale_temporaries(folder: Path, names: Iterable[str]) -> list[Path]:
    """Remove the temporaries :func:`atomic_write` left for ``names`` in ``folder`` when its writer was killed.

    ``.<name>.<pid>.<8 characters>.tmp`` whose process is gone, and the older ``.<name>.<8 characters>.tmp``
    (no pid) of softtip before 0.4. Call it while holding the folder's lock, so no live writer of these
    names can be in that folder. Returns what was removed.
    """
    pattern = re.compile(r"^\.(?P<name>" + "|".join(re.escape(n) for n in names) +
                         r")\.(?:(?P<pid>\d+)\.)?[a-z0-9_]{8}\.tmp$")
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = pattern.match(e.name)
        if not m or e.is_dir(follow_symlinks=False):
            continue
        if m.group("pid") is not None and _alive(int(m.group("pid"))):
            continue
        with contextlib.suppress(OSError):
            os.unlink(e.path)
            removed.append(Path(e.path))
    return removed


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
                      limit_note: str = "", follow_symlinks: bool = True) -> bytes:
    """Read at most ``max_bytes`` of a regular file, refusing anything else *before* reading.

    The file is opened non-blocking (a FIFO would otherwise block the ``open``), then
    checked with ``fstat`` on the open descriptor: a FIFO, a device, a directory, or a file
    of /proc or /sys (``/proc/kmsg`` blocks, ``/proc/self/…`` lie about their size) is
    refused, as is a file over ``max_bytes``. ``error(fault)`` builds the exception.
    ``follow_symlinks=False`` refuses a symbolic link (a file softtip wrote itself, such as a sweep's
    results, is never a link).
    """
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | _CLOEXEC
    if not follow_symlinks:
        flags |= _NOFOLLOW
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise error("file not found; check the path.") from None
    except OSError as e:
        if e.errno == errno.ELOOP and not follow_symlinks:
            raise error("a symbolic link; softtip reads and appends only a file of its own there (remove the "
                        "link, or choose another folder).") from None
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
