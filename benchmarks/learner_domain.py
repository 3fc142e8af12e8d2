"""Where the learners converge on held-out cells of (μ, e) (issue 28, "Done when"), against the oracle.

    python benchmarks/learner_domain.py [--duration 5] [--controllers oracle,adaptive,mifrenn,force-velocity]
        [--mu 0.5,0.75,1,1.5,2] [--json out.json]

The cells are μ ∈ {0.5, 0.75, 1, 1.5, 2} and e ∈ {−(atan μ + 0.2), −atan μ, −0.5 atan μ, +0.5 atan μ,
+atan μ − 0.05, +atan μ + 0.2}: on both sides of atan μ, where no force along the assumed normal stays inside the
true cone, and none of them the values the issue's table or docs/results.md's tilt grid were tuned on. Each cell is
the paper scenario (f_d = 1 N, λ_d = 0.3 N, ki = 4, 5 s) with the true plane tilted by e and the friction μ; the
controllers assume the plane flat. A cell prints ``yes`` (metrics.summarize's ``converged``: both true force
errors within 2 % of f_d to the end) or ``no e_n/e_t`` (the final true errors), and for the learners the final
plane error |ψ̂ − ψ| and, where the controller reports it, ``!`` when it says the normal was not identified.
Runs on the kernel's batch (simulate_batch), both cores.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from softtip_pin.sim.batch import simulate_batch
from softtip_pin.sim.scenario import PAPER, scenario_run
from softtip_pin.studies.metrics import summarize

MUS = (0.5, 0.75, 1.0, 1.5, 2.0)
MAX_TILT = 1.2  # [rad] Surface.planar's bound


def tilts(mu: float) -> tuple[float, ...]:
    """The held-out tilts at μ: both sides of atan μ."""
    a = math.atan(mu)
    # the plane's tilt is bounded to ±1.2 rad (Surface.planar): at μ = 2 the outer cells are ±1.2, not ±1.307
    return tuple(max(-MAX_TILT, min(MAX_TILT, e)) for e in (-(a + 0.2), -a, -0.5 * a, 0.5 * a, a - 0.05, a + 0.2))


def cell(r) -> dict:
    """The numbers a cell reports."""
    s = summarize(r)
    out = {"converged": bool(s["converged"]), "e_n": s.get("final_e_n"), "e_t": s.get("final_e_t"),
           "success": bool(r.success), "message": r.message}
    ints = r.internals or {}
    if "psi_hat" in ints and len(ints["psi_hat"]):
        e = float(r.meta["scenario"]["surface_tilt"])
        out["psi_err"] = abs(float(ints["psi_hat"][-1]) + e)  # psi = -e for a tilt e about the bend axis
    if "normal_identified" in s:  # the learners' own word (metrics.normal_identification)
        out["normal_identified"] = s["normal_identified"]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--controllers", default="oracle,adaptive,mifrenn,force-velocity")
    ap.add_argument("--mu", default=",".join(str(m) for m in MUS))
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    ctrls = args.controllers.split(",")
    mus = [float(m) for m in args.mu.split(",")]
    keys, runs = [], []
    for mu in mus:
        for e in tilts(mu):
            sc = PAPER.with_(surface_tilt=round(e, 4), duration=args.duration, **{"tip.friction": mu})
            for c in ctrls:
                keys.append((mu, round(e, 4), c))
                runs.append(scenario_run(sc, c))
    res = {k: cell(r) for k, r in zip(keys, simulate_batch(runs, threads=2), strict=True)}
    for mu in mus:
        print(f"\nμ = {mu:g} (atan μ = {math.atan(mu):.3f} rad)\n")
        print("| e [rad] | " + " | ".join(ctrls) + " |")
        print("|---|" + "---|" * len(ctrls))
        for e in tilts(mu):
            row = [f"{e:+.3f}"]
            for c in ctrls:
                x = res[(mu, round(e, 4), c)]
                txt = "yes" if x["converged"] else (f"**no** {x['e_n']:.2g}/{x['e_t']:.2g} N" if x["e_n"] is not None
                                                    else f"**no** ({x['message']})")
                if "psi_err" in x:
                    txt += f", ψ̂ off {x['psi_err']:.3f}"
                if x.get("normal_identified") is False:
                    txt += " !"
                row.append(txt)
            print("| " + " | ".join(row) + " |")
    gaps = [k for k, x in res.items() if k[2] != "oracle" and not x["converged"]
            and res.get((k[0], k[1], "oracle"), {}).get("converged")]
    by = {c: sum(1 for k in gaps if k[2] == c) for c in ctrls if c != "oracle"}
    print(f"\nlearner cells that fail where the oracle converges: {len(gaps)} ({by})"
          + "".join(f"\n  μ={k[0]:g} e={k[1]:+.3f} {k[2]}" for k in gaps))
    if args.json:
        with open(args.json, "w") as f:
            json.dump([{"mu": k[0], "e": k[1], "controller": k[2], **v} for k, v in res.items()], f, indent=1,
                      default=lambda o: float(o) if isinstance(o, np.floating) else str(o))


if __name__ == "__main__":
    main()
