"""Load-proof stand-ins for "it was quick" (issue 25: no test asserts a speed or a time).

- :func:`allocates_at_most`: "refused before allocating" is a bound on the peak of Python's allocations
  (``tracemalloc`` sees numpy's buffers too), which no load changes.
- :func:`finishes`: "does not block" / "stopped at once" is a watchdog: the call runs in a thread and must end
  within a timeout chosen hundreds of times longer than it takes at any load; the timeout is a hang
  detector, never a measured speed.
"""

from __future__ import annotations

import threading
import tracemalloc
from contextlib import contextmanager

HANG = 300.0  # s: a watchdog's patience; a call that would take this long is hung, not slow


@contextmanager
def allocates_at_most(limit_bytes: int):
    """Assert that the block's Python allocations (numpy's included) peak below ``limit_bytes``."""
    was = tracemalloc.is_tracing()
    if not was:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    try:
        yield
    finally:
        peak = tracemalloc.get_traced_memory()[1] - base
        if not was:
            tracemalloc.stop()
    assert peak < limit_bytes, f"the block allocated {peak / 2**20:.0f} MB (at most {limit_bytes / 2**20:.0f} MB)"


def finishes(fn, *args, timeout: float = HANG, **kwargs):
    """Run ``fn(*args, **kwargs)`` in a thread; assert it ends (returns or raises) before the watchdog; return
    ``(result, exception)``."""
    box: dict = {}

    def target():
        try:
            box["result"] = fn(*args, **kwargs)
        except BaseException as e:  # noqa: BLE001 - handed back to the test
            box["error"] = e

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout)
    assert not th.is_alive(), f"{getattr(fn, '__name__', fn)} did not end: it blocks"
    return box.get("result"), box.get("error")
