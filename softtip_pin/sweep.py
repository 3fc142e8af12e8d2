"""Many rollouts on all cores (or on Dask), resumable: every finished cell is on disk at once.

A sweep is a list of :class:`Job` (a scenario, a controller and a label). :func:`run_jobs`
runs them in worker processes (each loads the arm once) and appends one JSON line per
finished job to ``results.jsonl``; a re-run skips the labels already there, so an
interrupted sweep resumes where it stopped. ``backend="dask"`` sends the jobs to a
``dask.distributed`` cluster instead (``pip install 'softtip-pin[dask]'``).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .exceptions import BackendNotFoundError, ParameterError, SofttipError
from .metrics import summarize
from .scenario import Scenario

__all__ = ["Job", "run_job", "run_batch", "batches", "run_jobs", "stability_map_jobs", "read_results"]


@dataclass(frozen=True)
class Job:
    """One rollout of a sweep; ``label`` identifies it in the results file."""

    label: str
    scenario: Scenario
    controller: str = "mifrenn"
    integrator: str = "heun"
    params: tuple[tuple[str, float], ...] = ()  # what varies, for the table: (("knowledge", 0.5), ...)


_ARM = None


def _arm():
    global _ARM
    if _ARM is None:
        from .model import load_arm

        _ARM = load_arm()
    return _ARM


def run_job(job: Job) -> dict:
    """Run one job and return its summary (a JSON-serialisable dict)."""
    from .scenario import run_scenario

    try:
        r = run_scenario(job.scenario, job.controller, arm=_arm(), integrator=job.integrator)
    except SofttipError as e:  # a cell that cannot run is a result too, not the end of the sweep
        s = {"converged": False, "success": False, "message": str(e), "settling": math.inf}
    else:
        s = summarize(r)
    s.update(label=job.label, controller=job.controller, **dict(job.params))
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()}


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
    """The summaries in a ``results.jsonl`` (a torn last line from an interruption is skipped)."""
    path = Path(path)
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def _append(path: Path, row: dict) -> None:
    line = json.dumps(row) + "\n"
    if path.is_file() and path.stat().st_size:
        with open(path, "rb") as fh:  # a torn last line from an interruption: start on a fresh line
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) != b"\n":
                line = "\n" + line
    with open(path, "a", encoding="utf-8") as fh:  # one write per line, then fsync: a crash loses at most it
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())


def run_jobs(jobs: Sequence[Job], results: str | Path, *, processes: int | None = None, backend: str = "processes",
             progress: Callable[[int, int, dict], None] | None = None, scheduler: str | None = None) -> list[dict]:
    """Run ``jobs`` (skipping labels already in ``results``) and return all summaries.

    Args:
        jobs: The jobs.
        results: The ``results.jsonl`` file, appended to as jobs finish.
        processes: Worker processes (default: all cores); 1 runs in this process.
        backend: ``"processes"`` or ``"dask"``.
        progress: Called as ``progress(done, total, summary)`` after each job.
        scheduler: Address of a Dask scheduler (default: a local cluster).

    """
    results = Path(results)
    results.parent.mkdir(parents=True, exist_ok=True)
    done = {row.get("label") for row in read_results(results)}
    todo = [j for j in jobs if j.label not in done]
    total, finished = len(jobs), len(jobs) - len(todo)

    def collect(rows) -> None:  # every backend: append each summary as it arrives, then report
        nonlocal finished
        for row in rows:
            _append(results, row)
            finished += 1
            if progress:
                progress(finished, total, row)

    if backend == "processes":
        n = processes or os.cpu_count() or 1
        if n <= 1 or len(todo) <= 1:
            collect(run_job(job) for job in todo)
        else:
            with ProcessPoolExecutor(max_workers=n) as pool:
                futures = [pool.submit(run_batch, batch) for batch in batches(todo, n)]
                try:
                    collect(row for fut in as_completed(futures) for row in fut.result())
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    elif backend == "dask":
        try:
            from dask.distributed import Client
            from dask.distributed import as_completed as dask_completed
        except ImportError:
            raise BackendNotFoundError("the dask backend", "dask[distributed]", "dask") from None
        with Client(scheduler) if scheduler else Client(processes=True, n_workers=processes or os.cpu_count()) as client:
            collect(fut.result() for fut in dask_completed(client.map(run_job, todo, pure=False)))
    else:
        raise ParameterError("backend", backend, "'processes' or 'dask'")
    order = {j.label: i for i, j in enumerate(jobs)}
    rows = [r for r in read_results(results) if r.get("label") in order]
    return sorted(rows, key=lambda r: order[r["label"]])


def stability_map_jobs(base: Scenario, knowledge: Iterable[float], kv: Iterable[float],
                       integrator: str = "heun") -> list[Job]:
    """The grid knowledge w × damping Kv for the ``mifrenn`` controller."""
    jobs = []
    for w in knowledge:
        for k in kv:
            sc = base.with_(**{"mifrenn.knowledge": float(w), "gains.kv": float(k)})
            jobs.append(Job(f"w={w:+.3f},kv={k:.4g}", sc, "mifrenn", integrator,
                            (("knowledge", float(w)), ("kv", float(k)))))
    return jobs


def grid_values(spec: str, name: str) -> list[float]:
    """Parse ``"a:b:n"`` (n values from a to b) or ``"x,y,z"``; log spacing with ``"log:a:b:n"``."""
    try:
        if spec.startswith("log:"):
            a, b, n = spec[4:].split(":")
            return [float(x) for x in np.geomspace(float(a), float(b), int(n))]
        if ":" in spec:
            a, b, n = spec.split(":")
            return [float(x) for x in np.linspace(float(a), float(b), int(n))]
        return [float(x) for x in spec.split(",")]
    except ValueError:
        raise ParameterError(name, spec, "'a:b:n', 'log:a:b:n' or 'x,y,z'") from None
