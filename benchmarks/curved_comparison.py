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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the rows to this file")
    args = ap.parse_args()
    cases = [("press-sphere", None), ("contour", None), ("contour-repeat", None),
             ("contour-repeat", {"mifrenn.slide_time": 0.3})]
    rows = []
    for name, ov in cases:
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


if __name__ == "__main__":
    main()
