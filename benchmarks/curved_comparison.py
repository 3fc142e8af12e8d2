"""The controllers on curved surfaces (docs/results.md, "Curved surfaces"): one table, every number from a run here.

    python benchmarks/curved_comparison.py [--json out.json]

Cases: press-sphere (the paper scenario on a ball of 5 cm), contour (one traverse of 5.8 cm over a
cylinder of 5 cm), contour-repeat (there and back twice, legs of 7 s), and contour-repeat with the
learners' sliding time constant doubled (0.3 s): the same settings for adaptive and mifrenn in every
row. Columns: RMS normal error [N] after the ramp (press) or over the traverse (contour); RMS tangent
error [N] (press: T − λ_d after the ramp) or tangential speed error [mm/s] (contour: the commanded
speed minus the tip centre's true tangential speed, over the traverse's sliding part); lift-off
fraction; the shape error of the surface recovered from the encoders, the nominal tip and the wrist
(softtip_pin.studies.contour); and, for the repeated traversal, the RMS normal error of each leg.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import softtip_pin as st
from softtip_pin.sim.scenario import SCENARIOS, run_scenario
from softtip_pin.studies.contour import contour_summary, traverse_mask

CONTROLLERS = ("oracle", "nominal", "adaptive", "mifrenn")


def _tangent_speed_error(r, arm) -> float:
    """RMS of the commanded speed minus the true tangential speed of O4 over the traverse, in contact [m/s]."""
    import pinocchio as pin

    sc = r.meta["scenario"]["setpoints"]
    from softtip_pin.control.controllers import Setpoints

    sp = Setpoints(**{k: (tuple(tuple(x) for x in v) if k == "steps" else v) for k, v in sc.items()})
    surf = st.Surface.from_description(r.meta["surface"])
    model, data, fid = arm.model, arm.model.createData(), arm.tip_frame_id
    m = traverse_mask(r) & r.contact
    err = []
    for k in np.flatnonzero(m):
        J = pin.computeFrameJacobian(model, data, r.q[k], fid, pin.LOCAL_WORLD_ALIGNED)
        v4 = J[:3] @ r.v[k]
        n = surf.normal_at(r.o4[k]) if surf.curved else surf.n
        t1 = surf.tangents(n)[0]
        err.append(sp.slide_velocity(r.t[k]) - float(t1 @ v4))
    return float(np.sqrt(np.mean(np.square(err)))) if err else math.nan


def row(name: str, controller: str, overrides: dict | None = None) -> dict:
    sc = SCENARIOS[name]
    if overrides:
        sc = sc.with_(**overrides)
    r = run_scenario(sc, controller)
    arm = st.load_arm()
    out = {"case": name + (" " + ",".join(f"{k}={v}" for k, v in overrides.items()) if overrides else ""),
           "controller": controller, "success": bool(r.success), "message": r.message}
    block = contour_summary(r, arm, sc.nominal.radius, sc.nominal.young_modulus)
    if block is None:  # a press: after the ramp
        after = r.t >= sc.setpoints.ramp + 0.5
        out.update(rms_normal_error=float(np.sqrt(np.mean((r.f_n_des[after] - r.f_n[after]) ** 2))),
                   rms_tangent_error=float(np.sqrt(np.mean((r.f_t_des[after] - r.f_t[after]) ** 2))),
                   lift_off_fraction=float(np.mean(~r.contact[after])), shape_error_rms=None)
        return out
    out.update(rms_normal_error=block["rms_normal_error"], rms_speed_error=_tangent_speed_error(r, arm),
               lift_off_fraction=block["lift_off_fraction"], shape_error_rms=block["shape_error_rms"],
               arc_length=block["arc_length"], recovered_radius=block["recovered_radius"])
    sp = sc.setpoints
    if math.isfinite(sp.slide_period):
        mask = traverse_mask(r)
        legs = []
        for leg in range(4):
            t0 = sp.slide_start + leg * sp.slide_period
            sel = mask & (r.t >= t0) & (r.t < t0 + sp.slide_period)
            legs.append(float(np.sqrt(np.mean((r.f_n_des[sel] - r.f_n[sel]) ** 2))) if sel.any() else math.nan)
        out["rms_normal_error_legs"] = legs
    return out


CASES = [("press-sphere", None), ("contour", None), ("contour-repeat", None),
         ("contour-repeat", {"mifrenn.slide_time": 0.3})]


def _f(x, fmt="{:.4f}"):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def markdown(rows: list[dict]) -> str:
    """The "Curved surfaces" section of docs/results.md, its heading from the numbers."""
    by = {(r["case"], r["controller"]): r for r in rows}
    cases = list(dict.fromkeys(r["case"] for r in rows))
    verdicts = []
    for case in cases:
        a, m = by.get((case, "adaptive")), by.get((case, "mifrenn"))
        if a and m:
            ratio = m["rms_normal_error"] / a["rms_normal_error"]
            word = "lower" if ratio < 0.95 else "higher" if ratio > 1.05 else "about the same"
            verdicts.append((case, ratio, word))
    better = [c for c, r, _ in verdicts if r < 0.95]
    head = ("MiFRENN's memory does not beat re-adaptation: adaptive's RMS normal error is lower or equal on every "
            "curved case" if not better else f"MiFRENN's RMS normal error is lower on {', '.join(better)}")
    out = [f"## Curved surfaces: {head}", "",
           "Generated by `python benchmarks/curved_comparison.py` (heun 1 ms, kernel; the scenarios of "
           "docs/scenario.md; the same learning settings for `adaptive` and `mifrenn` in every row, and the "
           "last block doubles the sliding time constant for both). N: RMS of f_d − N (press: after the ramp; "
           "contour: over the traverse). T: RMS of λ_d − T after the ramp (press); on the contour the tangent "
           "loop regulates a speed: the RMS of the commanded minus the true tangential speed of the tip centre "
           "[mm/s]. Shape: RMS distance of the surface recovered from the encoders, the nominal tip and the "
           "wrist to the true one (softtip_pin.studies.contour). Legs: RMS normal error of each leg of the "
           "repeated traversal (there, back, there, back).", "",
           "| case | controller | ok | RMS e_n [N] | RMS tangent | lift-off | shape [mm] | legs [N] |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        tang = (_f(r.get("rms_tangent_error")) + " N" if "rms_tangent_error" in r
                else _f(1e3 * r["rms_speed_error"], "{:.2f}") + " mm/s")
        shape = _f(1e3 * r["shape_error_rms"], "{:.2f}") if r.get("shape_error_rms") is not None else "–"
        legs = " / ".join(_f(v, "{:.3f}") for v in r["rms_normal_error_legs"]) if "rms_normal_error_legs" in r else ""
        ok = "yes" if r["success"] else f"**no** ({r['message'].split(':')[0]}: diverged)" \
            if "diverged" in r["message"] else f"**no** ({r['message'][:40]})"
        out.append(f"| {r['case']} | {r['controller']} | {ok} | {_f(r['rms_normal_error'])} | {tang} | "
                   f"{100 * r['lift_off_fraction']:.1f} % | {shape} | {legs} |")
    out += ["", "MiFRENN against adaptive, RMS normal error: " + "; ".join(
        f"{c}: ×{r:.2f} ({w})" for c, r, w in verdicts) + ".", "",
            "What the rows say. On the ball every controller regulates to a few mN (`nominal`'s tangent error, 3 "
            "mN, the largest): the contact moves by 0.2 mm, so the normal barely turns. On the cylinder "
            "`nominal` holds the tip's angle to the plane it assumes while the normal turns: the true contact "
            "angle grows until the hemispherical model no longer holds and the run stops. The learners follow "
            "the turning normal from the sliding residual (docs/mifrenn.md §8); on one traverse the "
            "one-parameter estimate carries its latest angle into the stretch not yet seen, while the network "
            "starts each stretch from its prior, so it lags more. On the way back (legs 2 and 4) both learners "
            "fall into a stick-slip chatter at the scenario's time constant (0.15 s) that the oracle does not "
            "show; doubled (0.3 s), `adaptive` is steady on every leg and the network is not: its map of the "
            "normal holds the forward pass's lag and its sets' smearing, where re-adaptation reads the local "
            "normal at every instant. The shape is recovered to a fraction of a millimetre while the tip slides "
            "steadily; during the chatter the friction is not along the motion, which the recovery assumes, and "
            "its error grows to millimetres. The memory would pay where the residual cannot be read fast (no "
            "motion, a noisy one); this model "
            "has no such case yet.", ""]
    return "\n".join(out) + "\n"


def run_all() -> list[dict]:
    return [row(name, c, ov) for name, ov in CASES for c in CONTROLLERS]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--markdown", help="also write the docs/results.md section to this file")
    args = ap.parse_args()
    rows = []
    for name, ov in CASES:
        for c in CONTROLLERS:
            rows.append(row(name, c, ov))
            x = rows[-1]
            legs = " legs " + " ".join(f"{v:.3f}" for v in x["rms_normal_error_legs"]) if "rms_normal_error_legs" in x \
                else ""
            tang = (f"T {x['rms_tangent_error']:.4f} N" if "rms_tangent_error" in x
                    else f"speed {1e3 * x['rms_speed_error']:.2f} mm/s")
            shape = f"shape {1e3 * x['shape_error_rms']:.3f} mm" if x.get("shape_error_rms") is not None else ""
            print(f"{x['case']:<38} {c:<9} {'ok ' if x['success'] else 'FAIL'} N {x['rms_normal_error']:.4f} N  "
                  f"{tang}  lift-off {100 * x['lift_off_fraction']:.1f} %  {shape}{legs}  {x['message'][:60]}",
                  flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(markdown(rows))


if __name__ == "__main__":
    main()
