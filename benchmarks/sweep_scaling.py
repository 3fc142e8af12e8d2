"""Sweep scaling from 1 to N worker processes, measured side by side in one run.

    python benchmarks/sweep_scaling.py [--cells 168] [--workers 2] [--repeat 3]

Runs the same stability-map grid (``--cells`` rollouts of the paper scenario, mifrenn) through
``softtip_pin.studies.sweep.run_jobs`` with 1 and with N worker processes, interleaved, best of
``--repeat``. Both go through the worker pool (one worker is a pool of one), so both pay the same
process start. Prints wall time, the CPU time the workers used, the cores they got (CPU / wall),
and the speed-up; the machine's load average is printed beside it, because on a shared machine the
speed-up is bounded by the cores the others leave free (the load average before the run is
the others'; after it, it includes the benchmark's own workers).
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def measure(jobs, workers: int) -> tuple[float, float]:
    """(wall, CPU of the workers) of one sweep of ``jobs`` on ``workers`` pool processes."""
    from softtip_pin.studies.sweep import _run_pool, job_setup

    tasks = [(j, job_setup(j)) for j in jobs]
    rows: list = []
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    _run_pool(tasks, workers, rows.extend)
    wall = time.perf_counter() - t0
    if len(rows) != len(jobs) or not all(r.get("success") for r in rows):
        raise SystemExit("sweep_scaling: a rollout failed; the timing would not be of the same work")
    return wall, _children_cpu() - cpu0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=int, default=168, help="rollouts in the sweep (default 168)")
    ap.add_argument("--workers", type=int, default=2, help="the parallel side (default 2)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions, best kept (default 3)")
    a = ap.parse_args(argv)
    import numpy as np

    from softtip_pin.sim.scenario import PAPER
    from softtip_pin.studies.sweep import stability_map_jobs

    n_w = max(1, int(round(np.sqrt(a.cells / 2))))
    n_k = max(1, -(-a.cells // n_w))
    jobs = stability_map_jobs(PAPER, np.linspace(0.0, 1.0, n_w), np.geomspace(0.5, 4.0, n_k))[:a.cells]
    best = {1: (float("inf"), 0.0), a.workers: (float("inf"), 0.0)}
    load0 = os.getloadavg()[0]  # before our own workers add to it
    for i in range(a.repeat):
        for w in (1, a.workers):
            wall, cpu = measure(jobs, w)
            if wall < best[w][0]:
                best[w] = (wall, cpu)
        print(f"  repetition {i + 1}/{a.repeat} done", file=sys.stderr)
    (w1, c1), (wn, cn) = best[1], best[a.workers]
    print(f"sweep_scaling: {len(jobs)} rollouts of 5 s (paper, mifrenn), best of {a.repeat}, interleaved, "
          f"{os.cpu_count()} cores")
    print(f"{'workers':>8}  {'wall s':>7}  {'CPU s':>6}  {'cores used':>10}")
    print(f"{1:>8}  {w1:7.2f}  {c1:6.2f}  {c1 / w1:10.2f}")
    print(f"{a.workers:>8}  {wn:7.2f}  {cn:6.2f}  {cn / wn:10.2f}")
    print(f"speed-up 1 -> {a.workers}: {w1 / wn:.2f}x (goal >= 1.8x for 2); load average before the run "
          f"{load0:.2f} (other jobs; after it, ours included: {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
