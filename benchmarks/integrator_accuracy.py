"""Error of the paper scenario's force trajectory against a ten-times-finer reference, per integrator and step.

Criterion (the project's speed target): a step is good enough when max |f(t) - f_ref(t)| stays
below 1 % of f_d for both the normal and the tangent force, compared on the coarse grid, where
f_ref comes from rk4 at a ten times smaller step. Prints the table and writes
docs/figures/integrator_accuracy.{png,csv}.

    python benchmarks/integrator_accuracy.py [--controller mifrenn] [--duration 5]
"""

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import softtip_pin as st
from softtip_pin.scenario import PAPER, run_scenario

FIG = Path(__file__).resolve().parent.parent / "docs" / "figures"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="mifrenn")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--steps", default="0.00025,0.0005,0.001")
    ap.add_argument("--integrators", default="rk4,heun,euler")
    args = ap.parse_args()
    arm = st.load_arm()
    f_d = PAPER.setpoints.f_n
    steps = [float(s) for s in args.steps.split(",")]
    refs = {dt: run_scenario(PAPER, args.controller, arm=arm, duration=args.duration, dt=dt / 10) for dt in steps}
    rows = []
    print(f"{'integrator':10s} {'dt [s]':>8s} {'max|dfn|/fd':>12s} {'max|dft|/fd':>12s} {'<=1%':>5s} {'wall [s]':>9s} "
          f"{'x real time':>11s}")
    for integ in args.integrators.split(","):
        for dt in steps:
            t0 = time.perf_counter()
            r = run_scenario(PAPER, args.controller, arm=arm, duration=args.duration, dt=dt, integrator=integ)
            wall = time.perf_counter() - t0
            ref = refs[dt]
            n = min(len(r), len(ref.t[::10]))
            en = np.abs(r.f_n[:n] - ref.f_n[::10][:n]).max() / f_d if r.success else np.nan
            et = np.abs(r.f_t[:n] - ref.f_t[::10][:n]).max() / f_d if r.success else np.nan
            ok = bool(max(en, et) <= 0.01)
            rows.append((integ, dt, en, et, ok, wall, args.duration / wall))
            print(f"{integ:10s} {dt:8.4f} {en:12.2e} {et:12.2e} {'yes' if ok else 'no':>5s} {wall:9.2f} "
                  f"{args.duration / wall:11.1f}")
    FIG.mkdir(parents=True, exist_ok=True)
    with open(FIG / "integrator_accuracy.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["integrator", "dt_s", "max_err_fn_over_fd", "max_err_ft_over_fd", "within_1pct", "wall_s",
                    "real_time_factor"])
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for integ in args.integrators.split(","):
        sel = [r for r in rows if r[0] == integ]
        ax.loglog([r[1] for r in sel], [max(r[2], r[3]) for r in sel], "o-", label=integ)
    ax.axhline(0.01, color="k", ls="--", lw=0.8, label="1 % of $f_d$")
    ax.set_xlabel("step dt [s]")
    ax.set_ylabel("max force error / $f_d$ vs 10x finer rk4")
    ax.set_title(f"Paper scenario, {args.controller} controller, {args.duration:g} s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(FIG / "integrator_accuracy.png", dpi=120)
    print(f"wrote {FIG / 'integrator_accuracy.csv'} and .png")


if __name__ == "__main__":
    main()
