"""Signals that are never lost: SIGTERM and Ctrl-C are recorded, raised, and raised again if swallowed.

A command ends on SIGTERM as on Ctrl-C: the handler raises an exception where the program is, and the
code that catches it keeps the partial results (exit 143, or 130 for Ctrl-C). But some libraries catch
``BaseException``: trimesh wraps its optional imports and its material loading in
``except BaseException``, so an exception raised by a signal handler inside such a block is swallowed
and the program goes on as if no signal had come (2 of 10 SIGTERMs to ``softtip run`` were lost so).

So the handler records each signal before it raises; the code that acts on an interruption
:func:`acknowledge` s it; and checkpoints after such libraries, in the viewer's loop and at the end of
every command (:func:`raise_pending`) raise any signal still unacted on.
"""

from __future__ import annotations

import signal

__all__ = ["Terminated", "on_signal", "was_terminated", "pending", "acknowledge", "raise_pending", "install",
           "deferred"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so it ends as Ctrl-C does (partial results kept), exit 143."""


_RECEIVED: list[int] = []
_ACTED = 0


def on_signal(signum, frame):
    """The handler of SIGTERM (raises :class:`Terminated`) and SIGINT (raises ``KeyboardInterrupt``)."""
    _RECEIVED.append(signum)
    if signum == signal.SIGTERM:
        raise Terminated
    raise KeyboardInterrupt


def was_terminated() -> bool:
    """True once SIGTERM has arrived (a command that kept partial results exits 143, not 130)."""
    return signal.SIGTERM in _RECEIVED


def pending() -> int | None:
    """The first signal received and not yet acted on (None when there is none)."""
    return _RECEIVED[_ACTED] if len(_RECEIVED) > _ACTED else None


def acknowledge() -> None:
    """Every signal received so far has been acted on (its exception caught by code that handles it)."""
    global _ACTED
    _ACTED = len(_RECEIVED)


def raise_pending() -> None:
    """Raise the interruption of a signal that a library swallowed (:class:`Terminated` or KeyboardInterrupt)."""
    sig = pending()
    if sig is None:
        return
    acknowledge()
    raise Terminated if sig == signal.SIGTERM else KeyboardInterrupt


def _quiet_unraisable(unraisable) -> None:
    """``sys.unraisablehook`` while installed: our signals stay quiet, anything else goes to the previous hook.

    A signal raised where Python cannot raise (a weakref callback, a ``__del__`` run by the garbage
    collector) is recorded already and raised again later (:func:`pending`): it is not printed as
    "Exception ignored" with a traceback.
    """
    if isinstance(unraisable.exc_value, (Terminated, KeyboardInterrupt)):
        return
    _PREVIOUS_HOOK[-1](unraisable)


_PREVIOUS_HOOK: list = []


def install() -> dict:
    """Install :func:`on_signal` for SIGTERM and SIGINT (main thread only); returns the previous handlers."""
    import sys
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        previous[sig] = signal.signal(sig, on_signal)
    if sys.unraisablehook is not _quiet_unraisable:
        _PREVIOUS_HOOK.append(sys.unraisablehook)
        sys.unraisablehook = _quiet_unraisable
        previous["unraisablehook"] = True
    return previous


def restore(previous: dict) -> None:
    """Put back the handlers :func:`install` replaced."""
    import sys

    for sig, handler in previous.items():
        if sig == "unraisablehook":
            sys.unraisablehook = _PREVIOUS_HOOK.pop()
            continue
        signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


def _record_only(signum, frame):
    _RECEIVED.append(signum)


class deferred:
    """Within the block, SIGTERM and Ctrl-C are only recorded, never raised.

    For a library that cannot take an exception anywhere (Dask's cluster start and its event-loop threads
    printed a 27-line traceback): the block polls :func:`raise_pending` where it can stop, and leaving the
    block raises a signal still pending. Main thread only (elsewhere it changes nothing).
    """

    def __enter__(self):
        import threading

        self._previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, _record_only)
        return self

    def __exit__(self, kind, value, tb):
        restore(self._previous)
        if kind is None:
            raise_pending()
        return False
