"""The evidence of issue 4, regenerated: controller table, P+FF study, robustness, set-point steps.

    python benchmarks/paper_evidence.py            # all cores; writes docs/results.md and docs/figures/*

Every number in docs/results.md comes from this script (and `softtip sweep` for the stability map).
"""

import argparse
import math
import time
from pathlib import Path

import softtip_pin as st
from softtip_pin.scenario import PAPER, run_scenario
from softtip_pin.sweep import Job, run_jobs

ROOT = Path(__file__).resolve().parent.parent
FIG = ROOT / "docs" / "figures"


def fmt(x, spec="{:.2f}"):
    return "never" if x is None or (isinstance(x, float) and not math.isfinite(x)) else spec.format(x)


def table(rows, extra=()):
    head = ["case", "converged", "settling n [s]", "settling t [s]", "overshoot n [%]", "overshoot t [%]",
            "final abs(e_n) [N]", "final abs(e_t) [N]"] + [e[0] for e in extra]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"], "yes" if r["converged"] else "**no**", fmt(r.get("settling_n")), fmt(r.get("settling_t")),
                 fmt(r.get("overshoot_n_pct"), "{:.1f}"), fmt(r.get("overshoot_t_pct"), "{:.1f}"),
                 fmt(r.get("final_e_n"), "{:.1e}"), fmt(r.get("final_e_t"), "{:.1e}")]
        cells += [e[1](r) for e in extra]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--processes", type=int)
    ap.add_argument("--integrator", default="heun")
    ap.add_argument("--out", default=str(ROOT / "results" / "evidence"))
    args = ap.parse_args()
    I = args.integrator
    pff = {"gains.ki_n": 0.0, "gains.ki_t": 0.0}
    groups = {}
    groups["controllers"] = [Job(c, PAPER, c, I) for c in ("mifrenn", "oracle", "nominal", "damping")]
    groups["pff"] = [
        Job("oracle, P+FF", PAPER.with_(**pff), "oracle", I),
        Job("nominal, P+FF", PAPER.with_(**pff), "nominal", I),
        Job("mifrenn w=0, frozen, P+FF", PAPER.with_(**pff, **{"mifrenn.knowledge": 0.0, "mifrenn.learn": False}),
            "mifrenn", I),
        Job("mifrenn w=0, learning, P+FF", PAPER.with_(**pff, **{"mifrenn.knowledge": 0.0}), "mifrenn", I),
        Job("mifrenn w=-1, learning, P+FF", PAPER.with_(**pff, **{"mifrenn.knowledge": -1.0}), "mifrenn", I),
        Job("mifrenn w=1, frozen, P+FF", PAPER.with_(**pff, **{"mifrenn.learn": False}), "mifrenn", I),
        Job("mifrenn w=1, learning, P+FF", PAPER.with_(**pff), "mifrenn", I),
    ]
    robust = [("E -50 %", {"tip.young_modulus": 0.5e5}), ("E +50 %", {"tip.young_modulus": 1.5e5}),
              ("r -20 %", {"tip.radius": 0.012}), ("r +20 %", {"tip.radius": 0.018}),
              ("height -2 mm", {"surface_height": -0.002}), ("height +2 mm", {"surface_height": 0.002}),
              ("tilt -0.5 rad", {"surface_tilt": -0.5}), ("tilt +0.5 rad", {"surface_tilt": 0.5}),
              ("theta_p0 -0.8 rad", {"theta_p0": -0.8}),
              ("all: E -50 %, r +20 %, h +2 mm, tilt +0.3", {"tip.young_modulus": 0.5e5, "tip.radius": 0.018,
                                                           "surface_height": 0.002, "surface_tilt": 0.3})]
    groups["robust"] = [Job(f"mifrenn, {lab}", PAPER.with_(**ch), "mifrenn", I) for lab, ch in robust]
    groups["robust_pff"] = [Job(f"{c}, P+FF, {lab}", PAPER.with_(**pff, **ch), c, I)
                            for lab, ch in robust for c in ("mifrenn", "nominal")]
    steps = {"setpoints.steps": ((2.0, 1.5, 0.45), (3.5, 0.8, -0.2)), "duration": 5.0}
    groups["steps"] = []
    for kp, ki in ((0.5, 4.0), (0.5, 0.0), (1.0, 4.0)):
        g = {"gains.kp_n": kp, "gains.kp_t": kp, "gains.ki_n": ki, "gains.ki_t": ki}
        for c, ch, lab in (("oracle", {}, "oracle"), ("nominal", {}, "nominal"), ("mifrenn", {}, "mifrenn w=1"),
                           ("mifrenn", {"mifrenn.knowledge": 0.0}, "mifrenn w=0")):
            groups["steps"].append(Job(f"{lab}, kp={kp:g}, ki={ki:g}", PAPER.with_(**steps, **g, **ch), c, I))
    out = Path(args.out)
    t0 = time.monotonic()
    results = {}
    for name, jobs in groups.items():
        results[name] = run_jobs(jobs, out / f"{name}.jsonl", processes=args.processes,
                                 progress=lambda d, n, r: print(f"  {name}: [{d}/{n}] {r['label']}", flush=True))
    print(f"ran in {time.monotonic() - t0:.0f} s")
    # figure: the four controllers side by side
    import softtip_viz as sv

    arm = st.load_arm()
    rolls = [run_scenario(PAPER, c, arm=arm, integrator=I) for c in ("mifrenn", "oracle", "nominal", "damping")]
    FIG.mkdir(parents=True, exist_ok=True)
    sv.plot_compare(rolls, ["mifrenn", "oracle", "nominal", "damping"], FIG / "controllers_compare.png")
    sv.plot_rollout(rolls[0], FIG)
    pff_rolls = [run_scenario(j.scenario, j.controller, arm=arm, integrator=I) for j in groups["pff"][1:4]]
    sv.plot_compare(pff_rolls, [j.label for j in groups["pff"][1:4]], FIG / "pff_learning.png")
    step_jobs = groups["steps"][4:8]
    step_rolls = [run_scenario(j.scenario, j.controller, arm=arm, integrator=I) for j in step_jobs]
    sv.plot_compare(step_rolls, [j.label for j in step_jobs], FIG / "setpoint_steps.png")
    rtf = lambda r: fmt(r.get("real_time_factor"), "{:.1f}")  # noqa: E731
    text = f"""# Results (generated by `python benchmarks/paper_evidence.py`; do not edit by hand)

Paper scenario (docs/scenario.md), integrator `{I}` at 1 ms, controller at 1 kHz. Settling: both
force errors inside 2 % of f_d = 1 N until the end of the 5 s rollout. Overshoot in % of f_d.

## The four controllers (same gains: kv = 1, kp = 0.5, ki = 4 /s)

{table(results["controllers"], [("x real time", rtf)])}

![forces of the four controllers](figures/controllers_compare.png)

## What learning adds, without integral action (P+FF: ki = 0)

With integral action a wrong direction is hidden by the integrators (the nominal rigid-tip
controller converges too, above). Without them a wrong direction leaves a steady-state error.

{table(results["pff"])}

![P+FF: nominal, frozen and learning MiFRENN](figures/pff_learning.png)

## Robustness of `mifrenn` (with integral action): the plant differs from what it assumes

{table(results["robust"])}

## Robustness without integral action: `mifrenn` (learning) against `nominal`

{table(results["robust_pff"])}

## Transients: set-point steps (1 N / 0.3 N, then 1.5 / 0.45 at 2 s, then 0.8 / -0.2 at 3.5 s)

"after step 1/2": time for both errors to re-enter the 2 % band after each step.

{table(results["steps"], [("after step 1 [s]", lambda r: fmt((r.get("settling_after_steps") or [None])[0])),
                          ("after step 2 [s]", lambda r: fmt((r.get("settling_after_steps") or [None, None])[1])),
                          ("slipping [%]", lambda r: fmt(100 * (r.get("slip_fraction") or 0), "{:.0f}"))])}

![set-point steps](figures/setpoint_steps.png)
"""
    (ROOT / "docs" / "results.md").write_text(text)
    print(f"wrote {ROOT / 'docs' / 'results.md'}")


if __name__ == "__main__":
    main()
