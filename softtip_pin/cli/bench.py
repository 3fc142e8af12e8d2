"""``softtip bench``: the kernel's speed against the Python backend, MuJoCo and its Pinocchio floor."""

from __future__ import annotations

import json
import sys

from .flags import HelpFormatter, positive_int
from .output import print_table


def _cmd_bench(args) -> int:
    from ..studies.bench import KEYS, run_bench

    def progress(i, n):
        if not args.json:
            print(f"  repetition {i}/{n} done", file=sys.stderr, flush=True)

    res, notes = run_bench(args.duration, args.repeat, progress=progress)
    if args.json:
        if notes["mujoco_reason"]:
            print(f"softtip bench: ratio_to_mujoco and ratio_to_mujoco_native are null: {notes['mujoco_reason']}",
                  file=sys.stderr)
        print(json.dumps({k: res[k] for k in KEYS}))
        return 0
    mj = notes["mujoco_us_per_step"]

    def us(x):
        return f"{x:.2f} µs/step"

    rows = [
        ("(a) kernel, paper scenario, built-in MiFRENN", us(res["us_per_step"]),
         f"realtime_factor {res['realtime_factor']:.0f}x"),
        ("    of which the compiled loop", us(notes["loop_us_per_step"]),
         f"{notes['loop_us_per_step'] / res['floor_us_per_step']:.2f}x the floor"),
        ("(b) Python backend, the same", us(res["python_us_per_step"]),
         f"{res['python_us_per_step'] / res['us_per_step']:.0f}x slower than (a)"),
        ("(c) kernel + a cheap Python controller, in contact", us(notes["cheap_us_per_step"]),
         (f"ratio_to_mujoco {res['ratio_to_mujoco']:.2f}" if mj else "ratio_to_mujoco n/a")
         + f", contact_fraction {res['contact_fraction']:.3f}"),
        ("    MuJoCo + the same Python controller", us(mj) if mj else "n/a",
         f"mj_step, Euler, contact {notes['mujoco_contact_fraction']:.3f}" if mj else notes["mujoco_reason"]),
        ("    MuJoCo's native rollout of the same law", us(notes["mujoco_native_us_per_step"]) if mj else "n/a",
         f"ratio_to_mujoco_native {res['ratio_to_mujoco_native']:.2f} ((a) / this)" if mj else "n/a"),
        ("(d) floor: the Pinocchio calls of a step", us(res["floor_us_per_step"]),
         f"ratio_to_floor {res['ratio_to_floor']:.2f}"),
        ("(e) (a) on a curved surface (press-sphere)", us(notes["curved_us_per_step"]),
         f"wall {notes['ratio_curved_wall']:.2f}x (a)"),
        ("    of which the compiled loop", us(notes["curved_loop_us_per_step"]),
         f"ratio_curved {notes['ratio_curved']:.2f} (the loops)"),
        (f"(f) (e) on a mesh of {notes['mesh_triangles']} triangles", us(notes["mesh_us_per_step"]),
         f"wall {notes['mesh_us_per_step'] / res['us_per_step']:.2f}x (a)"),
        ("    of which the compiled loop", us(notes["mesh_loop_us_per_step"]),
         f"ratio_mesh {notes['ratio_mesh']:.2f} (the loops; target <= 2)"),
    ]
    print(f"softtip bench: {notes['integrator']} at dt = {notes['dt']:g} s, {notes['duration']:g} s rollouts "
          f"(Python backend: {notes['python_duration']:g} s), best of {notes['repeat']}, interleaved")
    print_table(rows, ("case", "cost", "ratio"))
    if mj:
        k = -notes["mujoco_stiffness"]
        print(f"MuJoCo's tip: solref \"{k:.4g} -5\", solimp \"0.9 0.9\", calibrated for this arm to the seed law at "
              "2 mm (docs/performance.md)")
    from ..studies.bench import targets_line

    print(targets_line())
    return 0


def add_command(sub) -> None:
    """Register ``softtip bench``."""
    p = sub.add_parser("bench", help="time the compiled kernel against the Python backend, MuJoCo and its floor",
                       description="Time (a) the paper scenario on the kernel, (b) on the Python backend, (c) a cheap "
                       "Python controller pressing the tip on the plane, on the kernel and on MuJoCo (whose tip is "
                       "calibrated to the seed law), and MuJoCo's native rollout of that law, (d) the Pinocchio calls "
                       "of one step, (e) (a) on a curved surface (a ball); interleaved, best of N.",
                       epilog="""examples:
  softtip bench                          the table (about a minute; run nothing else meanwhile)
  softtip bench --json                   one JSON object, for scripts and CI
  softtip bench --repeat 3 --duration 2  quicker, noisier
""", formatter_class=HelpFormatter)
    p.add_argument("--json", action="store_true", help="print one JSON object (us_per_step, realtime_factor, "
                   "python_us_per_step, ratio_to_mujoco, ratio_to_mujoco_native, contact_fraction, floor_us_per_step, "
                   "ratio_to_floor)")
    p.add_argument("--repeat", type=positive_int, default=5, metavar="N", help="repetitions, best kept (default 5)")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="simulated time per rollout (default 5)")
    p.set_defaults(func=_cmd_bench)
