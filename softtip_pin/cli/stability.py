"""``softtip stability``: the stability domain over knowledge × damping, measured two ways (MODEL.md §3)."""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path

from ..studies.stability import MEASURES, run_grid


def plot_map(rows: list[dict], measure: str, path: Path, title: str) -> Path:
    """ρ (spectral) or the basin radius over knowledge × Kv; a cross where there is no equilibrium."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ws = sorted({r["knowledge"] for r in rows})
    kvs = sorted({r["kv"] for r in rows})
    key = "rho" if measure == "spectral" else "basin"
    grid = np.full((len(ws), len(kvs)), np.nan)
    for r in rows:
        if r.get(key) is not None:
            grid[ws.index(r["knowledge"]), kvs.index(r["kv"])] = r[key]
    fig, ax = plt.subplots(figsize=(7, 4.4))
    if measure == "spectral":
        # log10 of the distance to the unit circle's inside, signed: stable below 0
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="coolwarm", vmin=0.99, vmax=1.01)
        label = "spectral radius ρ of the one-period map (> 1: unstable)"
    else:
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=0.0, vmax=1.0)
        label = "basin radius s (start: s·(0.5 rad, 2 mm) off the equilibrium)"
    for i in range(len(ws)):
        for j in range(len(kvs)):
            v = grid[i, j]
            ax.text(j, i, "x" if not math.isfinite(v) else (f"{v:.4f}" if measure == "spectral" else f"{v:.2f}"),
                    ha="center", va="center", fontsize=7, color="k")
    ax.set_xticks(range(len(kvs)), [f"{k:.3g}" for k in kvs])
    ax.set_yticks(range(len(ws)), [f"{w:+.2f}" for w in ws])
    ax.set_xlabel("damping injection $K_v$ [N·m·s/rad]")
    ax.set_ylabel("knowledge w (lever prior: 0 rigid, 1 nominal soft)")
    fig.colorbar(im, ax=ax, label=label)
    ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_csv(rows: list[dict], measure: str, path: Path) -> Path:
    """The grid as CSV."""
    key = "rho" if measure == "spectral" else "basin"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["knowledge", "kv", key, "settled", "settling_s"])
        for r in rows:
            w.writerow([r["knowledge"], r["kv"], r.get(key), r.get("settled", r.get("equilibrium")),
                        r.get("settling")])
    return path


def _cmd_stability(args: argparse.Namespace) -> int:
    from ..sim.scenario import SCENARIOS
    from ..studies.sweep import grid_values

    base = SCENARIOS[args.scenario]
    ch = {}
    for flag, keys in (("ki", ("gains.ki_n", "gains.ki_t")), ("kp", ("gains.kp_n", "gains.kp_t")),
                       ("surface_tilt", ("surface_tilt",)), ("radius", ("tip.radius",)), ("law", ("tip.law",))):
        val = getattr(args, flag, None)
        if val is not None:
            ch.update({k: val for k in keys})
    base = base.with_(**ch)
    ws, kvs = grid_values(args.knowledge, "--knowledge"), grid_values(args.kv, "--kv")
    out = Path(args.out)
    t0 = time.monotonic()
    procs = args.processes or min(2, os.cpu_count() or 1)
    print(f"softtip stability: {args.measure}, {args.controller}, {len(ws)} x {len(kvs)} cells on {procs} "
          f"process(es)", flush=True)

    def progress(done, total, row):
        key = "rho" if args.measure == "spectral" else "basin"
        val = row.get(key)
        shown = f"{val:.4g}" if isinstance(val, float) else str(val)
        print(f"  [{done:3d}/{total}] w={row['knowledge']:+.2f} kv={row['kv']:.3g}: {key} = {shown}"
              f"   ({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    rows = run_grid(base, args.controller, args.measure, ws, kvs, settle=args.settle, processes=procs,
                    progress=progress)
    csv_path = write_csv(rows, args.measure, out / f"{args.measure}.csv")
    ki = "from the model" if base.gains.ki_n is None else f"{base.gains.ki_n:g}"
    png = plot_map(rows, args.measure, out / f"{args.measure}.png",
                   f"{args.controller}: {args.measure} ({base.name}, kp={base.gains.kp_n:g}, ki={ki})")
    print(f"wrote:\n  {csv_path}\n  {png}")
    return 0


def add_command(sub) -> None:
    """Register ``softtip stability``."""
    from ..control.factory import CONTROLLERS

    p = sub.add_parser("stability", help="the stability domain: spectral radius or basin over knowledge × Kv",
                       description="Measure the closed loop's stability domain over MiFRENN knowledge × damping Kv: "
                       "the spectral radius of the linearised one-control-period map at the equilibrium (finite "
                       "differences), or the basin of attraction (largest start perturbation that converges).")
    p.add_argument("--measure", default="spectral", choices=MEASURES)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--controller", default="mifrenn", choices=CONTROLLERS)
    p.add_argument("--knowledge", default="-1,0,1,2", metavar="GRID", help="'a:b:n' or 'x,y,z' (default -1,0,1,2)")
    p.add_argument("--kv", default="0.01,0.03,0.1,1,10,15,20", metavar="GRID", help="'log:a:b:n' or 'x,y,z'")
    p.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s] (0: P+FF)")
    p.add_argument("--kp", type=float, metavar="K", help="proportional force gain")
    p.add_argument("--surface-tilt", type=float, metavar="RAD", help="true plane tilt [rad]")
    p.add_argument("--radius", type=float, metavar="M", help="true tip radius [m]")
    p.add_argument("--law", choices=("seed", "energy"))
    p.add_argument("--settle", type=float, default=5.0, metavar="S", help="rollout to the equilibrium [s]")
    p.add_argument("--processes", type=int, metavar="N", help="worker processes (default 2)")
    p.add_argument("--out", default="results/stability", metavar="DIR")
    p.set_defaults(func=_cmd_stability)
