"""Force error of every scenario of the library, and of a passive bounce, per integrator and step.

Criterion: a scheme is good enough for a case when max |f(t) - f_ref(t)| stays below 1 % of the
reference's peak normal force, for the normal force N and the tangential force T, compared on the
coarse grid; f_ref is rk4 at a ten times smaller step. The controller runs at its fixed 1 ms period
whatever the step, so the comparison measures the integration, not another sampled-data controller.
Costs are wall times measured side by side in this run (plant evaluations, not seconds, are what
the C++ kernel changes; the ratios carry over). Prints the table and writes
docs/figures/integrator_accuracy.{png,csv}.

    python benchmarks/integrator_accuracy.py [--cases paper,bounce] [--schemes heun:0.001,rk4:0.001]
"""

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

import softtip_pin as st
from softtip_pin.sim.scenario import SCENARIOS, run_scenario
from softtip_pin.sim.simulate import zero_torque

FIG = Path(__file__).resolve().parent.parent / "docs" / "figures"
DEFAULT_SCHEMES = "euler:0.001,heun-fixed:0.001,heun:0.001,heun:0.0005,rk4-fixed:0.001,rk4:0.001"
# "-fixed": no impact pieces (substep_tol = inf), the scheme before this benchmark chose the default


def bounce(arm, integrator, dt, duration=2.0, **kw):
    """The passive arm swings down onto a frictionless plane 4 mm above its lowest reach (energy law)."""
    q0 = np.array([-math.pi / 2 + 0.35, -0.1, -0.1])
    h = arm.tip_position(q0)[2] - 0.015 + 0.004
    tip = st.SoftTip(law="energy", friction=0.0, young_modulus=2e5)  # [Pa] the hard case docs/integrator.md measured
    return st.simulate(arm, tip, st.Surface.planar(height=h), zero_torque, q0,
                       duration=duration, dt=dt, integrator=integrator, raise_on_error=False, control_period=1e-3,
                       **kw)


def run_case(arm, case, scheme, dt, duration):
    integrator, _, fixed = scheme.partition("-")
    kw = {"substep_tol": math.inf} if fixed else {}
    if case == "bounce":
        return bounce(arm, integrator, dt, duration, **kw)
    sc = SCENARIOS[case]
    return run_scenario(sc, "mifrenn", arm=arm, dt=dt, integrator=integrator,
                        duration=min(duration, sc.duration) if duration else sc.duration, **kw)


def errors(r, ref, stride):
    """Max force errors over peak N, away from the discontinuities of a stick/slip or contact change.

    At a slip -> stick change the tangential force jumps (mu N to the rolling multiplier): an event
    located a fraction of a step apart puts the two runs on either side of the jump for one sample, an
    error of the jump's size that says nothing of the integration. One sample either side of a mode
    change in either run is left out; the largest event-time offset is reported instead.
    """
    n = min(len(r), len(ref.t[::stride]))
    a, b = r.truncated(n), ref
    mode_a = a.slip.astype(int) + 2 * a.contact
    mode_b = b.slip[::stride][:n].astype(int) + 2 * b.contact[::stride][:n]
    near = np.zeros(n, bool)
    for m in (mode_a, mode_b):
        ch = np.flatnonzero(np.diff(m)) + 1
        for d in (-1, 0, 1):
            near[np.clip(ch + d, 0, n - 1)] = True
    keep = ~near
    peak = float(np.nanmax(np.abs(ref.f_n)))
    e_n = float(np.nanmax(np.abs(a.f_n - b.f_n[::stride][:n])[keep])) / peak
    e_t = float(np.nanmax(np.abs(a.f_t - b.f_t[::stride][:n])[keep])) / peak
    ev_a = a.t[np.flatnonzero(np.diff(mode_a)) + 1]
    ev_b = b.t[np.flatnonzero(np.diff(b.slip.astype(int) + 2 * b.contact)) + 1]
    offset = max((float(np.min(np.abs(ev_b - x))) for x in ev_a), default=0.0) if ev_b.size else 0.0
    return e_n, e_t, peak, offset


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=",".join(list(SCENARIOS) + ["bounce"]))
    ap.add_argument("--schemes", default=DEFAULT_SCHEMES, help="integrator:dt pairs")
    ap.add_argument("--duration", type=float, default=3.0, help="cap on each case's duration [s]")
    ap.add_argument("--csv", default=str(FIG / "integrator_accuracy.csv"))
    args = ap.parse_args()
    arm = st.load_arm()
    schemes = [(s.split(":")[0], float(s.split(":")[1])) for s in args.schemes.split(",")]
    rows = []
    head = (f"{'case':10s} {'scheme':18s} {'max|dN|/Npk':>11s} {'max|dT|/Npk':>11s} {'<=1%':>5s} {'cost':>6s} "
            f"{'pieces':>7s} {'event dt':>9s} {'peak N':>7s}")
    print(head)
    for case in args.cases.split(","):
        cost = {}
        for integ, dt in schemes:
            t0 = time.perf_counter()
            r = run_case(arm, case, integ, dt, args.duration)
            cost[(integ, dt)] = (time.perf_counter() - t0, r)
        ref_dt = min(dt for _, dt in schemes) / 10
        ref = run_case(arm, case, "rk4", ref_dt, args.duration)
        base = cost.get(("heun-fixed", 0.001), next(iter(cost.values())))[0]
        for (integ, dt), (wall, r) in cost.items():
            stride = int(round(dt / ref_dt))
            e_n, e_t, peak, off = errors(r, ref, stride) if r.success else (math.nan,) * 4
            ok = bool(max(e_n, e_t) <= 0.01)
            pieces = r.meta.get("extra_pieces", 0) / max(1, len(r) - 1)
            rows.append((case, integ, dt, e_n, e_t, ok, wall / base, pieces, off, peak))
            print(f"{case:10s} {integ + ' ' + format(dt * 1e3, 'g') + ' ms':18s} {e_n:11.2e} {e_t:11.2e} "
                  f"{'yes' if ok else 'NO':>5s} {wall / base:6.2f} {pieces:7.3f} {off * 1e3:7.2f}ms {peak:7.2f}",
                  flush=True)
    out = Path(args.csv)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "integrator", "dt_s", "max_err_N_over_peak", "max_err_T_over_peak", "within_1pct",
                    "cost_vs_fixed_heun_1ms", "extra_pieces_per_step", "max_event_offset_s", "peak_N"])
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r[0] for r in rows))
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(schemes)
    for i, (integ, dt) in enumerate(schemes):
        vals = [max(r[3], r[4]) for c in cases for r in rows if r[0] == c and r[1] == integ and r[2] == dt]
        ax.bar(np.arange(len(cases)) + i * width, vals, width, label=f"{integ} {dt * 1e3:g} ms")
    ax.axhline(0.01, color="k", ls="--", lw=0.8, label="1 % of peak N")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(cases)) + 0.4 - width / 2, cases)
    ax.set_ylabel("max force error / peak N (vs 10x finer rk4)")
    ax.set_title("Integrator accuracy over the scenario library and a passive bounce")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=120)
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
