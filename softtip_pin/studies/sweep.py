"""Many rollouts on all cores (or on Dask), resumable: every finished cell is on disk at once.

A sweep is a list of :class:`Job` (a scenario, a controller and a label). :func:`run_jobs`
runs them in worker processes (each loads the arm once) and appends one JSON line per
finished job to ``results.jsonl``; a re-run skips the labels already there, so an
interrupted sweep resumes where it stopped. ``backend="dask"`` sends the jobs to a
``dask.distributed`` cluster instead (``pip install 'softtip-pin[dask]'``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import BackendNotFoundError, ParameterError, SofttipError
from ..sim.scenario import Scenario
from .metrics import summarize

__all__ = ["Job", "run_job", "run_batch", "batches", "run_jobs", "stability_map_jobs", "read_results", "job_setup",
           "cell_id", "SweepBusyError", "StaleResultsError", "BACKENDS"]

BACKENDS = ("auto", "threads", "processes", "dask")
CONNECT_TIMEOUT = 10.0
"""[s] How long ``--scheduler`` waits for a Dask scheduler's handshake before giving up (one line)."""
"""Where :func:`run_jobs` runs the cells."""

MAX_GRID = 10000
MAX_CELLS = 10000
"""Most cells of a grid (the product of its axes): each cell is a rollout, and its summary is kept in memory."""


def check_cells(*axes, names: str = "--knowledge × --kv") -> int:
    """The number of cells of the grid ``axes`` span, refused over :data:`MAX_CELLS` before any job is built."""
    n = math.prod(len(a) for a in axes)
    if n > MAX_CELLS:
        raise ParameterError(names, " × ".join(str(len(a)) for a in axes),
                             f"a grid of at most {MAX_CELLS} cells, not {n} (each cell is a rollout, its summary kept "
                             "in memory); use fewer values, or split the grid into several --out folders")
    return n
"""Most values in one axis of a grid."""
MAX_RESULTS_BYTES = 256 * 1024 * 1024
"""Largest ``results.jsonl`` read back [bytes]."""


class SweepBusyError(SofttipError):
    """Another sweep holds the results file's lock."""


class StaleResultsError(SofttipError, ValueError):
    """The results file holds cells made with other parameters than this sweep's."""


@dataclass(frozen=True)
class Job:
    """One rollout of a sweep; ``label`` identifies it in the results file."""

    label: str
    scenario: Scenario
    controller: str = "mifrenn"
    integrator: str = "heun"
    params: tuple[tuple[str, float], ...] = ()  # what varies, for the table: (("knowledge", 0.5), ...)


_ARMS: dict = {}


def _arm(scenario: Scenario):
    """The scenario's robot, loaded once per worker process."""
    key = (scenario.robot, scenario.urdf, scenario.tip_frame)
    if key not in _ARMS:
        from ..robot.robots import load_robot

        _ARMS[key] = load_robot(scenario.robot, urdf=scenario.urdf, tip_frame=scenario.tip_frame)[0]
    return _ARMS[key]


def run_job(job: Job) -> dict:
    """Run one job and return its summary (a JSON-serialisable dict)."""
    from ..sim.scenario import run_scenario

    try:
        r = run_scenario(job.scenario, job.controller, arm=_arm(job.scenario), integrator=job.integrator)
    except SofttipError as e:  # a cell that cannot run is a result too, not the end of the sweep
        s = {"converged": False, "success": False, "message": str(e), "settling": math.inf}
    else:
        s = summarize(r)
    s.update(label=job.label, controller=job.controller, **dict(job.params))
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()}


def job_setup(job: Job) -> dict:
    """Every parameter of a job's rollout, flattened (``"tip.radius"``…): its identity in a results file."""
    flat: dict = {"controller": job.controller, "integrator": job.integrator}

    def walk(prefix: str, value) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat[prefix] = value

    walk("", job.scenario.as_dict())
    from ..sim.rollout import _jsonable

    return json.loads(json.dumps(flat, sort_keys=True, default=_jsonable))


def cell_id(setup: dict) -> str:
    """A short hash of a job's setup (see :func:`job_setup`)."""
    text = json.dumps(setup, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _valid_row(row, params: Iterable[str] = ()) -> bool:
    """A results line that can be trusted: the keys a summary has, with their types, and its own hash."""
    if not isinstance(row, dict):
        return False
    if not (isinstance(row.get("label"), str) and isinstance(row.get("cell"), str)
            and isinstance(row.get("setup"), dict) and isinstance(row.get("converged"), bool)
            and isinstance(row.get("success"), bool)):
        return False
    for key in ("settling", *params):
        v = row.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            return False
    return cell_id(row["setup"]) == row["cell"]


def _read_lines(path: Path) -> tuple[list[dict], int]:
    """The parsed lines of a results file and the number that could not be trusted."""
    from .._io import read_regular_file

    if not os.path.lexists(path):
        return [], 0
    data = read_regular_file(path, MAX_RESULTS_BYTES, lambda fault: SofttipError(f"{path}: {fault}"),
                             "a results.jsonl file written by a sweep", " for a sweep's results",
                             follow_symlinks=False)  # a sweep's own file: a link planted there is refused
    rows, damaged = [], 0
    for raw in data.split(b"\n"):
        if not raw.strip():
            continue
        try:
            row = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            damaged += 1
            continue
        if _valid_row(row):
            rows.append(row)
        elif _legacy_row(row):
            raise StaleResultsError(
                f"{path} was written by an older softtip, whose lines do not record their parameters (cell "
                f"'{str(row['label'])[:60]}'); give this sweep another --out, or delete that file to start afresh")
        else:
            damaged += 1
    return rows, damaged


def _legacy_row(row) -> bool:
    """A complete summary from before cells carried their parameters: not damage, but of unknown identity."""
    return (isinstance(row, dict) and "cell" not in row and isinstance(row.get("label"), str)
            and isinstance(row.get("converged"), bool) and isinstance(row.get("success"), bool))


def run_batch(jobs: Sequence[Job]) -> list[dict]:
    """Run several jobs in this process (one worker's share of a sweep) and return their summaries."""
    return [run_job(job) for job in jobs]


def batches(jobs: Sequence[Job], workers: int, per_worker: int = 4) -> list[list[Job]]:
    """Split ``jobs`` into about ``per_worker`` batches a worker (contiguous, sizes differing by at most one).

    A batch is the unit a worker process receives: the process, its imports and its arm serve
    every rollout of the batch, and its results are appended when the batch ends (several batches a
    worker keep both cores busy to the end and the results file current).
    """
    n = max(1, min(len(jobs), workers * per_worker))
    size, extra = divmod(len(jobs), n)
    out, i = [], 0
    for b in range(n):
        k = size + (1 if b < extra else 0)
        out.append(list(jobs[i:i + k]))
        i += k
    return [b for b in out if b]


def read_results(path: str | Path) -> list[dict]:
    """The trusted summaries in a ``results.jsonl``: damaged lines (torn, wrong types, not UTF-8) are skipped."""
    return _read_lines(Path(path))[0]


SYNC_EVERY = 0.5
"""[s] On the kernel's threads, results.jsonl is fsynced at most this often (and at the end, interrupted or
not): each line is written and flushed at once (a killed sweep loses none: the OS holds it), and one
fsync a cell (about 10 ms here) would stall the thread that feeds the others."""


def _fsync(path: Path) -> None:
    """Sync the results written without fsync to disk (never through a link: they were written without one)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:  # gone, or a link planted since: nothing of ours to sync
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _append(path: Path, row: dict, sync: bool = True) -> None:
    """One row, one write (then fsync unless ``sync`` is False); never through a link at ``path``."""
    from .._io import append_line

    append_line(path, json.dumps(row) + "\n", "remove it, or give the sweep another --out", sync=sync)


@contextlib.contextmanager
def _locked(results: Path):
    """Hold ``<results>.lock`` exclusively; a second sweep on the same file is refused, not interleaved."""
    from .._io import exclusive_lock

    def busy(owner: str) -> SofttipError:
        return SweepBusyError(f"{results} is being written by another sweep (pid {owner}); wait for it to finish, "
                              "or give this one another --out")

    with exclusive_lock(results.with_name(results.name + ".lock"), busy):
        yield


def _varying_keys(setups: list[dict]) -> set[str]:
    keys = set().union(*setups) if setups else set()
    return {k for k in keys if len({json.dumps(s.get(k), sort_keys=True) for s in setups}) > 1}


def _refuse_other_parameters(results: Path, rows: list[dict], jobs: Sequence[Job], setups: list[dict]) -> None:
    """Refuse a results file holding rows made with other parameters than this sweep's."""
    by_label = dict(zip((j.label for j in jobs), setups, strict=True))
    varying = _varying_keys(setups)
    for row in rows:
        mine = by_label.get(row["label"])
        if mine is not None:
            if row["cell"] == cell_id(mine):
                continue
            diff = sorted(k for k in set(mine) | set(row["setup"]) if mine.get(k) != row["setup"].get(k))
        else:  # another cell of the grid: it must share every parameter this grid does not vary
            ref = setups[0]
            diff = sorted(k for k in set(ref) | set(row["setup"])
                          if k not in varying and ref.get(k) != row["setup"].get(k))
            if not diff:
                continue
        shown = "; ".join(f"{k} {row['setup'].get(k)!r} -> {(mine or setups[0]).get(k)!r}" for k in diff[:4])
        more = f" and {len(diff) - 4} more" if len(diff) > 4 else ""
        raise StaleResultsError(
            f"{results} holds results made with other parameters (cell '{row['label']}': {shown}{more}); "
            "give this sweep another --out, or delete that file to start afresh")


def run_jobs(jobs: Sequence[Job], results: str | Path, *, processes: int | None = None, backend: str = "auto",
             progress: Callable[[int, int, dict], None] | None = None, scheduler: str | None = None,
             announce: Callable[[int, int], None] | None = None) -> list[dict]:
    """Run ``jobs`` (skipping those already in ``results``) and return all summaries.

    A job is done when ``results`` holds a trusted line with its label *and* the hash of all its
    parameters (:func:`job_setup`); a file with lines made with other parameters is refused
    (:class:`StaleResultsError`), damaged lines are re-run, duplicates resolved (the last wins) and
    the file rewritten without them. ``<results>.lock`` keeps a second sweep on the same file out
    (:class:`SweepBusyError`). Worker processes die with this one, even on SIGKILL.

    Args:
        jobs: The jobs (labels unique).
        results: The ``results.jsonl`` file, appended to as jobs finish.
        processes: Worker processes or threads (default: all cores); 1 runs in this process.
        backend: ``"auto"`` (default: ``"threads"`` when every cell's controller is a built-in one the kernel
            runs compiled, else ``"processes"``), ``"threads"`` (:func:`~softtip_pin.sim.batch.simulate_batch`:
            C++ threads in this process, no worker to start, nothing pickled), ``"processes"`` (a local pool;
            any controller) or ``"dask"``.
        progress: Called as ``progress(done, total, summary)`` after each job.
        scheduler: Address of a Dask scheduler (default: a local cluster).
        announce: Called once as ``announce(to_run, total)`` before any job runs (a resumed sweep runs
            only the jobs not yet in ``results``).

    """
    if backend not in BACKENDS:
        raise ParameterError("backend", backend, " or ".join(f"'{b}'" for b in BACKENDS))
    labels = [j.label for j in jobs]
    if len(set(labels)) != len(labels):
        raise ParameterError("jobs", sorted({x for x in labels if labels.count(x) > 1})[:5], "unique labels")
    results = Path(results)
    try:
        results.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SofttipError(f"cannot create the folder {results.parent}: {e.strerror}; choose another --out") from None
    with _locked(results):
        return _run_locked(jobs, results, processes, backend, progress, scheduler, announce)


def _run_locked(jobs, results: Path, processes, backend, progress, scheduler, announce=None) -> list[dict]:
    setups = [job_setup(j) for j in jobs]
    cells = {j.label: cell_id(su) for j, su in zip(jobs, setups, strict=True)}
    rows, damaged = _read_lines(results)
    _refuse_other_parameters(results, rows, jobs, setups)
    latest: dict[tuple[str, str], dict] = {}
    for row in rows:  # duplicates: the last line of a cell wins
        latest[(row["label"], row["cell"])] = row
    if damaged or len(latest) != len(rows):  # rewrite without damaged lines and duplicates, atomically
        from .._io import atomic_write_text

        atomic_write_text(results, "".join(json.dumps(r) + "\n" for r in latest.values()))
    todo = [(j, su) for j, su in zip(jobs, setups, strict=True) if (j.label, cells[j.label]) not in latest]
    total, finished = len(jobs), len(jobs) - len(todo)
    if announce:
        announce(len(todo), total)

    import time

    last_sync = [time.monotonic()]

    def collect(rows) -> None:  # every backend: append each summary as it arrives, then report
        nonlocal finished
        for row in rows:
            now = time.monotonic()
            sync = backend != "threads" or now - last_sync[0] >= SYNC_EVERY
            _append(results, row, sync)
            if sync:
                last_sync[0] = now
            latest[(row["label"], row["cell"])] = row
            finished += 1
            if progress:
                progress(finished, total, row)

    tasks = [(j, su) for j, su in todo]
    if backend == "auto":
        backend = "threads" if _threads_can_run(tasks) else "processes"
    if backend == "threads":  # compiled controllers: C++ threads in this process (sim/batch.py)
        why = _threads_cannot_run(tasks)
        if why:
            raise ParameterError("backend", "threads", f"'processes' ({why})")
        from ..sim.resources import check_threads, thread_cap

        n = check_threads("processes", processes) if processes is not None else min(os.cpu_count() or 1,
                                                                                      thread_cap()[0])
        try:
            _run_threads(tasks, n, collect)
        finally:
            _fsync(results)  # the lines since the last fsync, interrupted or not
    elif backend == "processes":
        from ..sim.resources import check_processes

        n = check_processes("processes", processes) if processes is not None else os.cpu_count() or 1
        if n <= 1 or len(todo) <= 1:
            collect(_run_cell(t) for t in tasks)
        else:
            _run_pool(tasks, n, collect)
    elif backend == "dask":
        try:
            from dask.distributed import Client
        except ImportError:
            raise BackendNotFoundError("the dask backend", "dask[distributed]", "dask") from None
        from .._interrupts import deferred, raise_pending

        if scheduler is not None:
            scheduler = check_scheduler(scheduler)
        elif processes is not None:
            from ..sim.resources import check_processes

            check_processes("processes", processes)
        # signals recorded, not raised, while Dask runs (an exception inside its start or its event loop printed
        # a 27-line traceback); the loop below polls them and ends cleanly: the cluster closed, exit 143/130
        with deferred(), _quiet_dask():
            try:
                # a local cluster on loopback only: scheduler, workers and the dashboard (distributed serves the
                # dashboard on 0.0.0.0:8787 otherwise; dashboard_address=None does not turn it off through Client)
                client = _connect(scheduler) if scheduler else Client(
                    processes=True, n_workers=processes or os.cpu_count(), host="127.0.0.1",
                    dashboard_address="127.0.0.1:0")
            except (OSError, TimeoutError, ValueError) as e:
                raise_pending()
                where = f"the Dask scheduler at {scheduler}" if scheduler else "a local Dask cluster"
                raise SofttipError(f"cannot connect to {where} ({type(e).__name__}: {str(e)[:160]}); check the "
                                   "address (tcp://HOST:PORT), or leave --scheduler out for a local cluster") from None
            from dask.distributed import wait

            pending_futures: set = set()
            interrupted = None
            try:
                pending_futures = set(client.map(_run_cell, tasks, pure=False))
                while pending_futures:
                    raise_pending()  # a signal: stop here, the client (and a local cluster) closed below
                    try:
                        done, pending_futures = wait(pending_futures, timeout=0.2, return_when="FIRST_COMPLETED")
                    except TimeoutError:  # none finished in 0.2 s (distributed raises, not returns)
                        continue
                    collect(f.result() for f in done)
                raise_pending()
            except KeyboardInterrupt as e:  # Terminated (SIGTERM) too
                interrupted = e
            finally:
                try:
                    if pending_futures:
                        client.cancel(list(pending_futures))
                    client.close()
                except Exception:  # noqa: BLE001 - a cluster closed while it was starting: nothing to keep
                    if interrupted is None:
                        raise
            if interrupted is not None:
                raise interrupted
    return [latest[(j.label, cells[j.label])] for j in jobs]


def check_scheduler(address) -> str:
    """A ``--scheduler`` address, checked where it enters: ``tcp://HOST:PORT`` (or ``HOST:PORT``), else one line.

    Only ``tcp://`` works here: ``tls://`` needs certificates softtip passes none of, ``ucx://`` a library
    not installed, and either ended in an internal error.
    """
    import re

    if not isinstance(address, str) or len(address) > 300:
        raise ParameterError("--scheduler", address, "a Dask scheduler's address tcp://HOST:PORT")
    m = re.fullmatch(r"(?:(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)"
                     r":(?P<port>[0-9]{1,5})/?", address.strip())
    scheme = (m.group("scheme") or "tcp").lower() if m else None
    if m is None or scheme != "tcp" or not 1 <= int(m.group("port")) <= 65535:
        why = (f" ({scheme}:// is not supported here: tls:// needs certificates softtip does not pass, ucx:// a "
               "library not installed)" if m is not None and scheme != "tcp" else "")
        raise ParameterError("--scheduler", address, f"a Dask scheduler's address tcp://HOST:PORT{why}")
    return f"tcp://{m.group('host')}:{int(m.group('port'))}"


def _connect(address: str, timeout: float | None = None):
    """A Dask ``Client`` on the scheduler at ``address``, within ``timeout`` (:data:`CONNECT_TIMEOUT`), in one line.

    The connection is made on a helper thread while this one polls for SIGTERM/Ctrl-C every 0.1 s (a
    scheduler that accepts and never answers held the process for over 60 s, SIGTERM ignored); whatever
    distributed raises (a server that is no Dask scheduler: an HTTP reply or a 2⁴⁰-byte frame header read
    as a frame, MemoryError; a refused or timed-out connection) becomes one line naming the address.
    """
    import threading
    import time

    from dask.distributed import Client

    from .._interrupts import raise_pending

    timeout = CONNECT_TIMEOUT if timeout is None else float(timeout)
    box: dict = {}

    def connect() -> None:
        try:
            box["client"] = Client(address, timeout=timeout)
        except BaseException as e:  # noqa: BLE001 - reported below, in one line
            box["error"] = e

    th = threading.Thread(target=connect, name="softtip-dask-connect", daemon=True)
    th.start()
    deadline = time.monotonic() + timeout + 2.0
    while th.is_alive() and time.monotonic() < deadline:
        raise_pending()  # SIGTERM/Ctrl-C: within 0.1 s (the helper thread is a daemon: it dies with the process)
        th.join(0.1)
    raise_pending()
    if "client" in box:
        return box["client"]
    e = box.get("error")
    if e is None:
        what = f"no answer in {timeout:g} s"
    elif isinstance(e, MemoryError):
        what = "it sent a message too large to read: it is not a Dask scheduler"
    else:
        what = f"{type(e).__name__}: {' '.join(str(e).split())[:160]}"
    raise SofttipError(f"cannot connect to the Dask scheduler at {address} ({what}); check the address "
                       "(tcp://HOST:PORT of a running `dask scheduler`), or leave --scheduler out for a local cluster")


@contextlib.contextmanager
def _quiet_dask():
    """Dask's own log lines kept off the terminal (a cancelled task's warning when a sweep is interrupted).

    Here and in the local cluster's worker processes, which read ``DASK_LOGGING__DISTRIBUTED`` at start.
    """
    import logging

    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [lg.level for lg in loggers]
    env = os.environ.get("DASK_LOGGING__DISTRIBUTED")
    os.environ["DASK_LOGGING__DISTRIBUTED"] = "critical"
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, lev in zip(loggers, levels, strict=True):
            lg.setLevel(lev)
        if env is None:
            os.environ.pop("DASK_LOGGING__DISTRIBUTED", None)
        else:
            os.environ["DASK_LOGGING__DISTRIBUTED"] = env


def _run_cells(tasks: list[tuple[Job, dict]]) -> list[dict]:
    return [_run_cell(t) for t in tasks]


def _run_cell(task: tuple[Job, dict]) -> dict:
    job, setup = task
    row = run_job(job)
    row.update(cell=cell_id(setup), setup=setup)
    return row


BUILT_IN = ("mifrenn", "adaptive", "oracle", "nominal", "damping")
"""The controllers the kernel runs compiled: a sweep of these runs on C++ threads, in this process."""


def _threads_cannot_run(tasks) -> str:
    """Why the cells cannot run on the kernel's threads ("" when they can: built-in controllers, kernel robots)."""
    from ..sim import kernel

    if not kernel.available():
        return kernel.unavailable_reason()
    for job, _ in tasks:
        if not isinstance(job.controller, str) or job.controller not in BUILT_IN:
            return f"the controller of cell '{job.label}' is not one of the built-in {', '.join(BUILT_IN)}"
    robots = {(job.scenario.robot, job.scenario.urdf, job.scenario.tip_frame): job.scenario for job, _ in tasks}
    for sc in robots.values():
        try:
            why = kernel.unsupported_reason(_arm(sc))
        except SofttipError as e:  # a robot that does not load: each cell's row says so, in a worker
            return str(e)
        if why:
            return why
    return ""


def _threads_can_run(tasks) -> bool:
    return bool(tasks) and not _threads_cannot_run(tasks)


def _run_threads(tasks, n: int, collect) -> None:
    """Run ``tasks`` with :func:`~softtip_pin.sim.batch.simulate_batch` on ``n`` C++ threads.

    The rows are those :func:`run_job` gives (the same rollout, :func:`~softtip_pin.studies.metrics.summarize`),
    each appended as its cell finishes; a cell whose preparation fails is a result row, as in a worker.
    Ctrl-C/SIGTERM: the finished cells are on disk, then the interruption propagates (the sweep resumes).
    """
    from ..sim.batch import simulate_batch
    from ..sim.scenario import scenario_run

    owners = []

    def runs():  # each cell built while the threads run the previous ones
        for job, setup in tasks:
            try:
                run = scenario_run(job.scenario, job.controller, arm=_arm(job.scenario), integrator=job.integrator)
            except SofttipError as e:
                collect([_row(job, setup, {"converged": False, "success": False, "message": str(e),
                                           "settling": math.inf})])
                continue
            owners.append((job, setup))
            yield run

    def on_result(i: int, r) -> None:
        job, setup = owners[i]
        collect([_row(job, setup, summarize(r))])

    simulate_batch(runs(), threads=n, on_result=on_result, keep=False)


def _row(job: Job, setup: dict, s: dict) -> dict:
    """A results line: a summary with the job's label, controller, parameters, cell hash and setup (run_job's)."""
    s.update(label=job.label, controller=job.controller, **dict(job.params))
    row = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()}
    row.update(cell=cell_id(setup), setup=setup)
    return row


def _worker_init(parent_pid: int) -> None:
    """In each worker: die with the parent (even on SIGKILL), and leave Ctrl-C to the parent."""
    import signal

    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_pool(tasks, n: int, collect) -> None:
    """Run ``tasks`` on ``n`` workers; on any interruption the workers are killed, never waited for."""
    pool = ProcessPoolExecutor(max_workers=n, initializer=_worker_init, initargs=(os.getpid(),))
    futures = []
    try:
        # batched: a worker process, its imports and its arm serve several cells (no start per rollout)
        futures = [pool.submit(_run_cells, batch) for batch in batches(tasks, n)]
        collect(row for fut in as_completed(futures) for row in fut.result())
    except BaseException:
        _kill_pool(pool, futures)
        raise
    pool.shutdown(wait=True)


def _kill_pool(pool: ProcessPoolExecutor, futures) -> None:
    """Kill the workers and wait until the executor's manager thread has closed its wake-up pipe.

    At most 5 s, a second Ctrl-C included: Python 3.11's exit hook writes to that pipe without a
    lock, and a close racing it printed an OSError traceback at exit.
    """
    import time

    deadline = time.monotonic() + 5.0
    steps = [lambda: [f.cancel() for f in futures]]
    procs = list((getattr(pool, "_processes", None) or {}).values())  # the executor's own worker table
    steps += [lambda p=p: p.kill() for p in procs]
    steps.append(lambda: pool.shutdown(wait=False, cancel_futures=True))
    steps += [lambda p=p: p.join(timeout=2) for p in procs]
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        steps.append(lambda: manager.join(timeout=max(0.0, deadline - time.monotonic())))
    for step in steps:
        while True:
            try:
                step()
                break
            except KeyboardInterrupt:  # a second Ctrl-C while cleaning up: finish the cleanup first
                if time.monotonic() > deadline:
                    break
            except Exception:  # noqa: BLE001 - a worker already gone
                break


def stability_map_jobs(base: Scenario, knowledge: Iterable[float], kv: Iterable[float],
                       integrator: str = "heun", prior: str = "lever") -> list[Job]:
    """The grid knowledge × damping Kv for the ``mifrenn`` controller, the knowledge on the ``prior`` axis.

    ``prior``: what the controller's prior gets wrong (:data:`softtip_pin.studies.stability.PRIORS`):
    ``lever``, MiFRENN's knowledge w; ``normal``, the true plane tilted by e under the assumed flat one;
    ``normal-assumed``, the assumed one turned instead; ``curvature``, a true cylinder of 1/|κ|. The base
    is fitted to its robot (start pose by IK, the gains it leaves to the model) once per knowledge value
    (once in all on the lever axis, which leaves the plant alone): every cell of a row starts from the
    same pose with the same other gains, and varies Kv only.
    """
    from .priors import PRIORS, prior_scenario

    if prior not in PRIORS:
        raise ParameterError("prior axis", prior, f"one of {', '.join(PRIORS)}")
    knowledge, kv = [float(w) for w in knowledge], [float(k) for k in kv]
    check_cells(knowledge, kv)
    arm = _arm(base)
    fitted = base.prepared(arm)[0] if prior == "lever" else None
    w_text, kv_text = _labels(knowledge, "+.3f"), _labels(kv, ".4g")
    name = "w" if prior == "lever" else prior
    jobs = []
    for w in knowledge:
        row = prior_scenario(fitted, prior, w) if fitted is not None else \
            prior_scenario(base, prior, w).prepared(arm)[0]
        for k in kv:
            sc = row.with_(**{"gains.kv": k})
            jobs.append(Job(f"{name}={w_text[w]},kv={kv_text[k]}", sc, "mifrenn", integrator,
                            (("knowledge", w), ("kv", k))))
    return jobs


def _labels(values: list[float], short: str) -> dict[float, str]:
    """Each value's text in a label.

    ``short`` (the labels of earlier sweeps, so they resume), or the exact
    value (``repr``) for values that ``short`` would print alike (w = 0.1231 and 0.1234 both "+0.123").
    """
    texts = {v: format(v, short) for v in values}
    seen: dict[str, set] = {}
    for v, t in texts.items():
        seen.setdefault(t, set()).add(v)
    return {v: (t if len(seen[t]) == 1 else ("+" if short.startswith("+") and v >= 0 else "") + repr(v))
            for v, t in texts.items()}


def grid_values(spec: str, name: str) -> list[float]:
    """Parse ``"a:b:n"`` (n values from a to b) or ``"x,y,z"``; log spacing with ``"log:a:b:n"``."""
    allowed = f"'a:b:n', 'log:a:b:n' or 'x,y,z' of finite numbers, 1 <= n <= {MAX_GRID}"
    try:
        if spec.startswith("log:") or ":" in spec:
            log = spec.startswith("log:")
            a, b, n = (spec[4:] if log else spec).split(":")
            a, b, n = float(a), float(b), int(n)
            if not (1 <= n <= MAX_GRID and math.isfinite(a) and math.isfinite(b)) or (log and (a <= 0 or b <= 0)):
                raise ValueError(spec)
            values = np.geomspace(a, b, n) if log else np.linspace(a, b, n)
        else:
            values = [float(x) for x in spec.split(",")]
        values = [float(x) for x in values]
        if not values or len(values) > MAX_GRID or not all(math.isfinite(x) for x in values):
            raise ValueError(spec)
        return values
    except ValueError:
        raise ParameterError(name, spec, allowed) from None
