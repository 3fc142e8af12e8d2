"""``softtip stability``: the stability domain over knowledge × damping, measured two ways (docs/controllers.md)."""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path

from ..studies.stability import BASIN_STARTS, MEASURES, PRIORS, run_grid
from .flags import HelpFormatter

DEFAULT_VALUES = {"lever": "-1,0,1,2", "normal": "-0.8:0.8:17", "normal-assumed": "-0.8:0.8:17",
                  "curvature": "-20,-10,0,10,20"}
"""The default values on each knowledge axis (``--knowledge``)."""


CELL_WIDTH, CELL_HEIGHT = 1.05, 0.36
"""[in] the room of one cell of the stability map: its two-line label (``1.00212`` / ``unstable``, 7 pt) fits."""


def on_kernel_threads(scenario, controller: str, measure: str) -> bool:
    """True when :func:`~softtip_pin.studies.stability.run_grid` runs the cells on the kernel's threads.

    Its ``backend="auto"`` rule: a built-in controller, the kernel installed and supporting the robot
    (both measures); otherwise a pool of worker processes (or this process, for one).
    """
    from ..sim import kernel
    from ..studies.sweep import BUILT_IN, _arm

    return bool(measure in MEASURES and controller in BUILT_IN and kernel.available()
                and not kernel.unsupported_reason(_arm(scenario)))


def e_star(mu: float, f_d: float, l_d: float) -> float:
    r"""The normal error past which the prior's command :math:`f_d\hat n + \lambda_d\hat t` leaves the true cone.

    :math:`e^* = \arctan((\mu f_d - \lambda_d)/(f_d + \mu\lambda_d))` [rad] (issue 18; docs/results.md).
    """
    return math.atan2(mu * f_d - l_d, f_d + mu * l_d)


def time_constants(rho, period: float):
    """The slowest mode's time constant ``-T / ln ρ`` [s] where ρ < 1, NaN elsewhere (ρ per period ``T`` [s])."""
    import numpy as np

    rho = np.asarray(rho, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((rho > 0) & (rho < 1), -period / np.log(np.where(rho > 0, rho, 1.0)), np.nan)


def plot_map(rows: list[dict], measure: str, path: Path, title: str, period: float = 1e-3,
             edges: dict[str, float] | None = None) -> Path:
    """Write :func:`map_figure` to ``path`` (PNG); returns it."""
    fig = map_figure(rows, measure, title, period, edges)  # (selects the Agg backend)
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    from .._io import atomic_write

    try:  # a temporary renamed over the name: a link planted there is replaced, never written through
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)
    return path


def map_figure(rows: list[dict], measure: str, title: str, period: float = 1e-3,
               edges: dict[str, float] | None = None):
    """ρ (spectral) or the basin radius over knowledge × Kv; a cross where there is no equilibrium.

    The spectral map is coloured by what ρ means: a stable cell (ρ < 1) by its slowest mode's time
    constant −T/ln ρ on a log scale (ρ = 0.9993 at 1 ms is 1.4 s: slow, and stable), an unstable one
    (ρ ≥ 1) in red; a linear scale around 1 made 0.9993 look like the boundary. The y axis is the
    rows' knowledge axis (``prior``, :data:`~softtip_pin.studies.stability.PRIORS`); ``edges`` draws a
    horizontal line at each named value on it (e* and atan μ on the normal axis).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib import patheffects
    from matplotlib.colors import ListedColormap, LogNorm

    ws = sorted({r["knowledge"] for r in rows})
    kvs = sorted({r["kv"] for r in rows})
    key = "rho" if measure == "spectral" else "basin"
    grid = np.full((len(ws), len(kvs)), np.nan)
    for r in rows:
        if r.get(key) is not None:
            grid[ws.index(r["knowledge"]), kvs.index(r["kv"])] = r[key]
    # the figure is sized to the grid, so every cell's two-line label fits its cell at every default grid
    # (17 x 7 on the normal axes): about 1.05 in a column and 0.36 in a row, plus the margins
    n_edges = sum(1 for v in (edges or {}).values() if len(ws) > 1 and ws[0] <= v <= ws[-1])
    fig = plt.figure(figsize=(max(7.6, 3.0 + CELL_WIDTH * len(kvs)),
                              max(4.6, 2.1 + CELL_HEIGHT * len(ws) + 0.25 * n_edges)), layout="constrained")
    ax = fig.add_subplot()
    if measure == "spectral":
        tau = time_constants(grid, period)
        finite = tau[np.isfinite(tau)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.1, 10.0)
        if hi <= lo * 1.01:
            lo, hi = lo / 2, hi * 2
        im = ax.imshow(tau, origin="lower", aspect="auto", cmap="viridis_r", norm=LogNorm(vmin=lo, vmax=hi))
        unstable = np.where(np.isfinite(grid) & (grid >= 1.0), 1.0, np.nan)
        ax.imshow(unstable, origin="lower", aspect="auto", cmap=ListedColormap(["#d62728"]), vmin=0, vmax=1)
        label = f"stable (ρ < 1): slowest time constant −T/ln ρ [s], T = {period * 1e3:g} ms"
    else:
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=0.0, vmax=1.0)
        label = ("basin radius s (start: s·(0.5 rad, 2 mm) off the equilibrium, from rest)"
                 if rows and rows[0].get("start") == "rest" else
                 "basin radius s (a tip push of s·20 mN·s at the equilibrium)")
    for i in range(len(ws)):
        for j in range(len(kvs)):
            v = grid[i, j]
            if not math.isfinite(v):
                text = "no\nequilibrium"
            elif measure == "spectral":
                text = f"{v:.5f}\n" + (f"τ {-period / math.log(v):.2g} s" if 0 < v < 1 else "unstable")
            else:
                text = f"{v:.2f}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7, color="k", zorder=5,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
    ax.set_xticks(range(len(kvs)), [f"{k:.3g}" for k in kvs])
    ax.set_yticks(range(len(ws)), [f"{w:+.2f}" for w in ws])
    ax.set_xlabel("damping injection $K_v$ [N·m·s/rad]")
    prior = rows[0].get("prior", "lever") if rows else "lever"
    ax.set_ylabel(PRIORS.get(prior, prior), fontsize=8 if prior != "lever" else 10)
    # the named values (e*, atan μ) as lines between the rows, named in a legend below the axes, never over a cell
    handles = []
    for (name, val), style in zip((edges or {}).items(), ("-", "--", ":", "-."), strict=False):
        if len(ws) > 1 and ws[0] <= val <= ws[-1]:  # the value's place between the cells (linear in between)
            y = float(np.interp(val, ws, range(len(ws))))
            handles.append(ax.axhline(y, color="k", lw=1.6, ls=style, zorder=4, label=f"{name}: the line at its value",
                                      path_effects=[patheffects.withStroke(linewidth=3.2, foreground="w")]))
    fig.colorbar(im, ax=ax, label=label)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
    if measure == "spectral":
        title += "\nstability domain: ρ < 1 (coloured by the slowest time constant); red: ρ ≥ 1, unstable"
    ax.set_title(title, fontsize=10, wrap=True)
    return fig


def write_csv(rows: list[dict], measure: str, path: Path) -> Path:
    """The grid as CSV."""
    key = "rho" if measure == "spectral" else "basin"
    path.parent.mkdir(parents=True, exist_ok=True)
    from .._io import atomic_write

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["knowledge", "kv", key, "settled", "settling_s"])
            for r in rows:
                w.writerow([r["knowledge"], r["kv"], r.get(key), r.get("settled", r.get("equilibrium")),
                            r.get("settling")])

    return atomic_write(path, write)  # never through a link planted at the name


def _cmd_stability(args: argparse.Namespace) -> int:
    from ..exceptions import ParameterError
    from ..sim.scenario import SCENARIOS
    from ..studies.sweep import check_cells, grid_values
    from .flags import check_rollout_fits, float_flag

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {', '.join(SCENARIOS)}")
    if args.processes is not None and not 1 <= args.processes <= 1024:
        raise ParameterError("--processes", args.processes, "an integer in [1, 1024]")
    base = SCENARIOS[args.scenario]
    ch = {}
    for flag, keys in (("ki", ("gains.ki_n", "gains.ki_t")), ("kp", ("gains.kp_n", "gains.kp_t")),
                       ("surface_tilt", ("surface_tilt",)), ("radius", ("tip.radius",)), ("law", ("tip.law",)),
                       ("friction", ("tip.friction",))):
        val = getattr(args, flag, None)
        if val is not None:
            ch.update({k: val for k in keys})
    base = base.with_(**ch)
    prior = args.prior
    ws = grid_values(args.knowledge if args.knowledge is not None else DEFAULT_VALUES[prior], "--knowledge")
    kvs = grid_values(args.kv, "--kv")
    check_cells(ws, kvs)
    float_flag(args, "settle", 0.0, 1e5, "s", low_open=True)
    # each cell's settling rollout is one rollout at the control period (studies/stability.py)
    check_rollout_fits(args.settle, base.control_period, "each settling rollout (--settle)")
    out = Path(args.out)
    t0 = time.monotonic()
    procs = args.processes or min(2, os.cpu_count() or 1)
    where = (f"{procs} of the kernel's threads" if on_kernel_threads(base, args.controller, args.measure)
             else f"{procs} worker process{'es' if procs != 1 else ''}" if procs > 1 else "this process")
    print(f"softtip stability: {args.measure}, {args.controller}, {prior} prior, {len(ws)} x {len(kvs)} cells on "
          f"{where}", flush=True)

    def progress(done, total, row):
        key = "rho" if args.measure == "spectral" else "basin"
        val = row.get(key)
        shown = f"{val:.6g}" if isinstance(val, float) else ("no equilibrium" if val is None else str(val))
        if val is None and row.get("why"):
            shown = str(row["why"]).split(";")[0][:90]
        print(f"  [{done:3d}/{total}] {prior}={row['knowledge']:+.3g} kv={row['kv']:.3g}: {key} = {shown}"
              f"   (wall clock {time.monotonic() - t0:.0f} s since the start)", file=sys.stderr, flush=True)

    rows = run_grid(base, args.controller, args.measure, ws, kvs, settle=args.settle, processes=procs,
                    progress=progress, prior=prior, basin_start=args.basin_from)
    csv_path = write_csv(rows, args.measure, out / f"{args.measure}.csv")
    ki = "from the model" if base.gains.ki_n is None else f"{base.gains.ki_n:g}"
    edges = None
    if prior.startswith("normal"):
        mu, sp = base.tip.friction, base.setpoints
        edges = {f"e* = {e_star(mu, sp.f_n, sp.f_t):.2f} (μ = {mu:g})": e_star(mu, sp.f_n, sp.f_t),
                 f"atan μ = {math.atan(mu):.2f}": math.atan(mu)}
    png = plot_map(rows, args.measure, out / f"{args.measure}.png",
                   f"{args.controller}: {args.measure} ({base.name}, kp={base.gains.kp_n:g}, ki={ki}, "
                   f"μ={base.tip.friction:g})", period=base.control_period, edges=edges)
    print(f"wrote:\n  {csv_path}\n  {png}")
    return 0


def add_command(sub) -> None:
    """Register ``softtip stability``."""
    from ..control.factory import CONTROLLERS

    p = sub.add_parser("stability", help="the stability domain: spectral radius or basin over knowledge × Kv",
                       description="Measure the closed loop's stability domain over MiFRENN knowledge × damping Kv: "
                       "the spectral radius of the linearised one-control-period map at the equilibrium (finite "
                       "differences), or the basin of attraction (largest start perturbation that converges).",
                       epilog="""grids: 'a:b:n' is n values from a to b, 'log:a:b:n' n values spaced evenly in log,
'x,y,z' a list.

examples:
  softtip stability                                  spectral radius on the default grid -> results/stability
  softtip stability --measure basin --knowledge 0,1 --kv 0.1,1,10 --out results/basin
  softtip stability --knowledge -1:2:4 --kv log:0.01:20:8 --ki 0 --out results/stability_pff
  softtip stability --scenario tilt --surface-tilt 0.3 --law energy --out results/stability_hard
  softtip stability --prior normal --measure basin --kv 0.3,1,3 --friction 0.8 --out results/normal_mu08
                                                     the basin over the normal error e (true plane tilted)
  softtip stability --prior curvature --knowledge -20,0,20 --out results/curved
                                                     assumed plane, true cylinder of radius 1/|k|

knowledge axes (--prior): lever (MiFRENN's w), normal (e: the true plane tilted by e, the assumed flat),
normal-assumed (the same e, the assumed plane turned by -e on a flat truth), curvature (1/R).

rho < 1 is stable; rho is per control period T (1 ms), so the slowest mode decays with the time
constant -T / ln(rho): rho = 0.9993 is 1.4 s, slow but stable. The figure colours stable cells by it.
""", formatter_class=HelpFormatter)
    p.add_argument("--measure", default="spectral", choices=MEASURES,
                   help="spectral: rho of the linearised one-period map at the equilibrium (default); basin: the "
                   "largest start perturbation s in [0, 1] that still converges (slower: a bisection per cell)")
    from ..sim.scenario import SCENARIOS

    p.add_argument("--scenario", default="paper", choices=tuple(SCENARIOS), metavar="NAME",
                   help=f"the scenario whose equilibrium is measured, one of {', '.join(SCENARIOS)} (default: paper)")
    p.add_argument("--controller", default="mifrenn", choices=CONTROLLERS, help="default: mifrenn (the paper's)")
    p.add_argument("--prior", default="lever", choices=tuple(PRIORS), help="the knowledge axis: what the "
                   "controller's prior gets wrong (default lever: MiFRENN's knowledge w; normal: the normal error "
                   "e [rad]; normal-assumed: the same e, the assumed plane turned instead; curvature: 1/R [1/m] "
                   "of a true cylinder under an assumed plane)")
    defaults = "; ".join(f"{k} {v}" for k, v in DEFAULT_VALUES.items())
    p.add_argument("--knowledge", default=None, metavar="GRID", help="the values on the --prior axis: 'a:b:n' or "
                   f"'x,y,z' (default: {defaults})")
    p.add_argument("--kv", default="0.01,0.03,0.1,1,10,15,20", metavar="GRID", help="damping injection Kv "
                   "[N·m·s/rad]: 'log:a:b:n', 'a:b:n' or 'x,y,z' (default 0.01,0.03,0.1,1,10,15,20)")
    p.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s] (0: P+FF)")
    p.add_argument("--kp", type=float, metavar="K", help="proportional force gain")
    p.add_argument("--surface-tilt", type=float, metavar="RAD", help="true plane tilt [rad]")
    p.add_argument("--radius", type=float, metavar="M", help="true tip radius [m]")
    p.add_argument("--law", choices=("seed", "energy"), help="true contact law (default: the scenario's, seed)")
    p.add_argument("--friction", type=float, metavar="MU", help="true Coulomb coefficient (default: the "
                   "scenario's, 1)")
    p.add_argument("--basin-from", default="equilibrium", choices=BASIN_STARTS,
                   help="the basin's perturbations: equilibrium (default): a tip push of s·20 mN·s at the "
                   "equilibrium the spectral map linearises (the two maps then agree: rho < 1 where the basin "
                   "is > 0); rest: from rest at a posture s·(0.5 rad, 2 mm) off it, integrators empty, the "
                   "learning at its knowledge (the start a user makes, first press included)")
    p.add_argument("--settle", type=float, default=5.0, metavar="S", help="simulated time [s] of the rollout that "
                   "finds the equilibrium (with Kv = 1) before each cell is measured (default 5)")
    p.add_argument("--processes", type=int, metavar="N",
                   help="threads (a built-in controller: the kernel's) or worker processes (default 2)")
    p.add_argument("--out", default="results/stability", metavar="DIR", help="folder of <measure>.csv and "
                   "<measure>.png (default: results/stability)")
    p.set_defaults(func=_cmd_stability)
