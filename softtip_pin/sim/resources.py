"""Caps on what a caller may ask for: threads, worker processes and memory (docs/reliability.md, round 4).

Every resource a caller can ask for has a cap or an up-front estimate. This module holds the caps on
threads and processes and the memory they are derived from:

* :func:`memory_limit`: the bytes this process may still take: the kernel's ``MemAvailable`` and, under
  an address-space limit (``ulimit -v``, ``RLIMIT_AS``), the address space left below it.
* :func:`thread_cap`: the most threads :func:`~softtip_pin.sim.batch.simulate_batch` (and a sweep's
  ``--processes`` with the threads backend) starts: :data:`PER_CORE` a core, at least :data:`MIN_CAP`,
  at most :data:`HARD_CAP`, and no more than half of :func:`memory_limit` holds at
  :func:`thread_address_space` each (a thread's stack and, for the first few, its malloc arena: 1000
  threads under a 4 GB limit aborted the process before, "terminate called without an active exception").
* :func:`process_cap`: the most worker processes a sweep starts: the same core rule, and half the
  available memory at :data:`WORKER_MEMORY` a worker.

A request above a cap is refused in one line (:class:`~softtip_pin.exceptions.ParameterError`, naming the
cap and why) rather than clamped: a number the caller chose is never silently changed. More threads or
processes than cores run no faster (the rollouts are CPU-bound), so the cap costs nothing but memory.
"""

from __future__ import annotations

import os

import numpy as np

from ..exceptions import ParameterError

__all__ = ["memory_limit", "thread_cap", "process_cap", "check_threads", "check_processes", "PER_CORE", "MIN_CAP",
           "HARD_CAP", "WORKER_MEMORY"]

PER_CORE = 8
"""Threads or processes a core allowed (more run no faster: the cap is there for memory)."""
MIN_CAP = 64
"""The core rule's floor: a script asking for 64 threads runs on any machine with the memory."""
HARD_CAP = 1024
"""Never more threads or processes than this, whatever the machine."""
WORKER_MEMORY = 256 * 1024**2
"""[bytes] A sweep worker process: Python, numpy, Pinocchio and the arm (about 150 MB resident, measured)."""
ARENA = 64 * 1024**2
"""[bytes] glibc's malloc arena a thread may reserve (at most 8 a core): address space, counted under ulimit -v."""


def _vm_size() -> int:
    """The address space this process uses (VmSize) [bytes], 0 where unknown."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def memory_limit() -> int:
    """The memory this process may still take [bytes]: MemAvailable, and the address space left under RLIMIT_AS."""
    from ..robot.model import _available_memory

    avail = _available_memory()
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ImportError, OSError, ValueError):
        return avail
    if soft != resource.RLIM_INFINITY and soft > 0:
        avail = min(avail, max(0, soft - _vm_size()))
    return avail


def thread_stack() -> int:
    """[bytes] The stack a new thread reserves (glibc: RLIMIT_STACK's soft limit; 32 MiB where it is unlimited)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_STACK)[0]
    except (ImportError, OSError, ValueError):
        return 8 * 1024**2
    return 32 * 1024**2 if soft == resource.RLIM_INFINITY or soft <= 0 else int(soft)


def thread_address_space(n: int) -> int:
    """[bytes] The address space ``n`` new threads reserve: n stacks and up to 8 malloc arenas a core."""
    arenas = min(n, 8 * (os.cpu_count() or 1))
    return n * (thread_stack() + 64 * 1024) + arenas * ARENA


def _core_cap() -> int:
    return min(HARD_CAP, max(MIN_CAP, PER_CORE * (os.cpu_count() or 1)))


def thread_cap() -> tuple[int, str]:
    """The most threads a batch may start here, and why (for the refusal's message)."""
    cores, half = _core_cap(), memory_limit() // 2
    n = cores
    while n > 1 and thread_address_space(n) > half:
        n = max(1, n * 3 // 4)
    if n == cores:
        return n, f"{PER_CORE} a core on {os.cpu_count() or 1} cores, at least {MIN_CAP}, at most {HARD_CAP}"
    return n, (f"what half of the {memory_limit() / 2**20:.0f} MiB this process may still take holds, at "
               f"{thread_stack() / 2**20:.0f} MiB of stack a thread")


def process_cap() -> tuple[int, str]:
    """The most worker processes a sweep may start here, and why."""
    from ..robot.model import _available_memory

    cores = _core_cap()
    by_memory = max(1, int(_available_memory() // 2 // WORKER_MEMORY))
    if by_memory >= cores:
        return cores, f"{PER_CORE} a core on {os.cpu_count() or 1} cores, at least {MIN_CAP}, at most {HARD_CAP}"
    return by_memory, (f"half the {_available_memory() / 2**30:.1f} GiB available at about "
                       f"{WORKER_MEMORY / 2**20:.0f} MiB a worker")


def _check(name: str, value, cap: tuple[int, str], what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, value, f"a whole number of {what} >= 1")
    n, why = cap
    if not 1 <= int(value) <= n:
        raise ParameterError(name, int(value), f"an integer in [1, {n}] ({what}: {why}; more than the cores run "
                                               "no faster)")
    return int(value)


def check_threads(name: str, value) -> int:
    """``value`` as a thread count, or a :class:`ParameterError` naming ``name`` and :func:`thread_cap`."""
    return _check(name, value, thread_cap(), "threads")


def check_processes(name: str, value) -> int:
    """``value`` as a worker-process count, or a :class:`ParameterError` naming ``name`` and :func:`process_cap`."""
    return _check(name, value, process_cap(), "worker processes")
