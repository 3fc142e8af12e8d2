"""``softtip sweep``: the convergence map over a prior's error and damping, on all cores, resumable.

The default axis is the normal error e (the true plane tilted by e under the assumed flat one), the
axis that moves the domain; the lever prior (MiFRENN's knowledge w, ``--prior lever``) moves nothing
on the paper's plant: every w settles alike (the network learns the direction whatever its prior,
docs/results.md), so its map's rows are identical.
"""

from __future__ import annotations

import os
import sys
import time

from ..exceptions import ParameterError
from .flags import HelpFormatter, add_robot_flags, check_rollout_fits, float_flag, robot_changes
from .output import prepare_out

DEFAULT_VALUES = {"lever": "-1:1.5:6", "normal": "-0.8:0.8:9", "normal-assumed": "-0.8:0.8:9",
                  "curvature": "-20,-10,0,10,20"}
"""The default values on each knowledge axis of ``softtip sweep`` (``--knowledge``); the default axis: normal."""


def _cmd_sweep(args) -> int:
    from ..sim.prepare import robot_label
    from ..sim.scenario import SCENARIOS
    from ..studies.sweep import check_cells, grid_values, run_jobs, stability_map_jobs

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {sorted(SCENARIOS)}")
    float_flag(args, "duration", 0.0, 1e5, "s", low_open=True)
    for flag in ("kp", "ki"):
        float_flag(args, flag, 0.0, 1e6)
    if args.processes is not None:  # capped by cores and memory (sim/resources.py), before the folder is made
        from ..sim.resources import check_processes, check_threads

        (check_threads if args.backend in ("auto", "threads") else check_processes)("--processes", args.processes)
    if args.scheduler is not None and args.backend != "dask":
        raise ParameterError("--scheduler", args.scheduler, "given with --backend dask (the processes backend has no "
                             "scheduler)")
    if args.scheduler is not None:
        from ..studies.sweep import check_scheduler

        args.scheduler = check_scheduler(args.scheduler)
    base = SCENARIOS[args.scenario].with_(**robot_changes(args))
    check_rollout_fits(args.duration if args.duration is not None else base.duration, base.dt, "each rollout")
    knowledge = grid_values(args.knowledge if args.knowledge is not None else DEFAULT_VALUES[args.prior],
                            "--knowledge")
    kvs = grid_values(args.kv, "--kv")
    check_cells(knowledge, kvs)  # before the folder is made
    out = prepare_out(args.out)
    if args.duration is not None:
        base = base.with_(duration=args.duration)
    if args.ki is not None:
        base = base.with_(**{"gains.ki_n": args.ki, "gains.ki_t": args.ki})
    if args.kp is not None:
        base = base.with_(**{"gains.kp_n": args.kp, "gains.kp_t": args.kp})
    jobs = stability_map_jobs(base, knowledge, kvs, integrator=args.integrator, prior=args.prior)
    t0 = time.monotonic()

    def progress(done, total, row):
        el = time.monotonic() - t0
        state = (f"settled at t = {row['settling']:.2f} s" if row.get("converged") else
                 f"not settled in {base.duration:g} s" if row.get("success") else failure(row))
        print(f"  [{done:3d}/{total}] {row['label']:24s} {state:24s} (wall clock {el:.0f} s since the start)",
              file=sys.stderr, flush=True)

    from ..studies.sweep import _threads_can_run

    n_workers = args.processes or os.cpu_count()
    threads = args.backend == "threads" or (args.backend == "auto" and _threads_can_run([(j, None) for j in jobs]))
    kind = "Dask workers" if args.backend == "dask" else "threads (in this process)" if threads else "processes"
    workers = f"{n_workers} {kind}"

    def announce(to_run, total):
        done = total - to_run
        kept = f", {done} already in {out / 'results.jsonl'}" if done else ""
        what = f"{to_run} rollout{'s' if to_run != 1 else ''} of {base.duration:g} s to run on {workers}" if to_run \
            else "nothing to run"
        print(f"softtip sweep: {total} cells{kept}: {what}; results append to {out / 'results.jsonl'} (re-run "
              "to resume)", flush=True)

    rows = run_jobs(jobs, out / "results.jsonl", processes=args.processes, backend=args.backend, progress=progress,
                    scheduler=args.scheduler, announce=announce)
    import csv

    from .._io import atomic_write

    def write_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["knowledge", "kv", "status", "converged", "settling_s", "overshoot_n_pct", "final_e_n",
                        "final_e_t", "stopped_at_s", "why"])
            for r in rows:
                failed = not r.get("success")
                w.writerow([r["knowledge"], r["kv"], cell_status(r), int(bool(r["converged"])), r.get("settling"),
                            r.get("overshoot_n_pct"), r.get("final_e_n"), r.get("final_e_t"),
                            r.get("duration") if failed else None, r.get("message") if failed else None])

    csv_path = atomic_write(out / "stability_map.csv", write_csv)
    import softtip_viz as sv

    from ..studies.stability import PRIORS

    png = sv.plot_stability_map(rows, out / "stability_map.png",
                                title=f"where the MiFRENN settles within {base.duration:g} s, over the {args.prior} "
                                      f"prior\n({base.name} on {robot_label(base)}, kp={_gain(base.gains.kp_n)}, "
                                      f"ki={_gain(base.gains.ki_n)})",
                                ylabel=PRIORS[args.prior], note=PRIOR_NOTES.get(args.prior))
    n_ok = sum(bool(r["converged"]) for r in rows)
    n_failed = sum(not r.get("success") for r in rows)
    failed = (f"; {n_failed} failed: the rollout stopped early (status 'failed' in the CSV, '!' on the map)"
              if n_failed else "")
    print(f"\n{n_ok} of {len(rows)} cells settled within {base.duration:g} s{failed} (a convergence map from the "
          f"scenario's start, not a stability test: softtip stability)\nwrote:\n  {csv_path}\n  {png}\n  "
          f"{out / 'results.jsonl'}")
    return 0


def cell_status(row: dict) -> str:
    """``settled``, ``not settled`` (ran its whole duration) or ``failed`` (stopped early, or could not run)."""
    if not row.get("success"):
        return "failed"
    return "settled" if row.get("converged") else "not settled"


def failure(row: dict) -> str:
    """A failed cell's progress words: when it stopped and why, never a settling time."""
    why = str(row.get("message") or "")
    why = why.split(": ", 1)[1] if why.startswith("t = ") and ": " in why else why
    at = row.get("duration")
    when = f"FAILED at t = {at:.3f} s" if isinstance(at, (int, float)) else "FAILED"
    return f"{when}: {why.split(';')[0][:70]}"


PRIOR_NOTES = {"lever": "the lever prior moves nothing here: every knowledge row settles alike (the normal prior, "
                        "softtip sweep's default, moves the domain)"}
"""A line under the figure for an axis that does not move the domain."""


def _gain(x) -> str:
    return "model" if x is None else f"{x:g}"


def add_command(sub) -> None:
    """Register ``softtip sweep``."""
    p = sub.add_parser("sweep", help="the convergence map: a prior's error (default the normal's) × damping Kv, "
                       "on all cores",
                       description="Run the MiFRENN controller over a grid of a prior's error (default: the normal "
                       "error e, the true plane tilted under the assumed one) and damping Kv and write "
                       "stability_map.png / .csv. Finished cells are kept in results.jsonl: re-run to resume.",
                       epilog="""grids: 'a:b:n' is n values from a to b, 'log:a:b:n' n values spaced evenly in log,
'x,y,z' a list.

examples:
  softtip sweep                                      the default map: normal error e x Kv (9 x 7 cells)
                                                     -> results/stability_map
  softtip sweep --knowledge -0.4,0,0.4 --kv log:0.1:10:5 --duration 3 --out results/map_small
  softtip sweep --prior lever --knowledge -1:1.5:6 --robot ur5 --out results/map_ur5
                                                     MiFRENN's knowledge w (it moves nothing on the paper's plant)
  softtip sweep --out results/map_small              again: resumes, running only the missing cells
  softtip sweep --backend dask --scheduler tcp://127.0.0.1:8786   on a running Dask cluster

a cell is 'settled' when both force errors stay inside 2 % of f_d until the end of its rollout: a
convergence map of that duration, not a stability test (slow but stable cells show as not settled;
softtip stability measures the spectral radius).
""", formatter_class=HelpFormatter)
    p.add_argument("--scenario", default="paper", help="named scenario of every cell (default: paper)")
    from ..studies.stability import PRIORS

    p.add_argument("--prior", default="normal", choices=tuple(PRIORS), help="the knowledge axis: what the "
                   "controller's prior gets wrong (default normal: the normal error e [rad], the true plane tilted "
                   "by e, the axis that moves the domain; normal-assumed: the assumed plane turned instead; lever: "
                   "MiFRENN's knowledge w, which moves nothing on the paper's plant; curvature: 1/R [1/m] of a true "
                   "cylinder under an assumed plane)")
    defaults = "; ".join(f"{k} {v}" for k, v in DEFAULT_VALUES.items())
    p.add_argument("--knowledge", default=None, metavar="GRID",
                   help=f"the values on the --prior axis; 'a:b:n' or 'x,y,z' (default: {defaults})")
    p.add_argument("--kv", default="log:0.01:10:7", metavar="GRID",
                   help="damping injection Kv [N·m·s/rad]: 'log:a:b:n', 'a:b:n' or 'x,y,z' (default: log:0.01:10:7)")
    p.add_argument("--duration", type=float, metavar="S", help="each rollout [s] (default: the scenario's, 5)")
    p.add_argument("--kp", type=float, metavar="K", help="proportional force gain, both loops (default 0.5)")
    p.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s], both loops (default: from the "
                   "contact stiffness, at most 4)")
    p.add_argument("--integrator", default="heun", choices=("euler", "heun", "rk4"),
                   help="default: heun (within 2e-4 of f_d of rk4 at 1 ms: docs/integrator.md)")
    p.add_argument("--processes", type=int, metavar="N", help="worker processes, or threads (default: all cores, "
                   f"{os.cpu_count()} here)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="with --backend dask: run on an existing cluster, e.g. "
                   "tcp://127.0.0.1:8786 (default: a local cluster, all of it on 127.0.0.1)")
    p.add_argument("--backend", default="auto", choices=("auto", "threads", "processes", "dask"),
                   help="auto (default): threads when the kernel runs the controller compiled, else processes; "
                   "threads: the kernel's C++ threads in this process (no workers to start); processes: a local "
                   "pool; dask: a dask.distributed cluster (pip install 'softtip-pin[dask]')")
    p.add_argument("--out", default="results/stability_map", metavar="DIR",
                   help="folder of results.jsonl, stability_map.csv and .png (default: results/stability_map)")
    add_robot_flags(p)
    p.set_defaults(func=_cmd_sweep)
