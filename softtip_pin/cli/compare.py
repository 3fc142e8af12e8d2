"""``softtip compare``: runs side by side, a table and a figure."""

from __future__ import annotations

import math

from .output import load_rollout, print_table


def _cmd_compare(args) -> int:
    from ..studies.metrics import summarize

    rolls, labels, rows = [], [], []
    for path in args.paths:
        r, p = load_rollout(path)
        s = summarize(r)
        lab = str(r.meta.get("controller", p.parent.name))
        if lab in labels:
            lab = f"{lab} ({p.parent.name})"
        rolls.append(r)
        labels.append(lab)

        def fmt(x, spec="{:.3f}"):
            return "never" if x is None or (isinstance(x, float) and not math.isfinite(x)) else spec.format(x)

        rows.append((lab, "yes" if s["converged"] else "no", fmt(s.get("settling_n")), fmt(s.get("settling_t")),
                     fmt(s.get("overshoot_n_pct"), "{:.1f}"), fmt(s.get("overshoot_t_pct"), "{:.1f}"),
                     fmt(s.get("final_e_n"), "{:.1e}"), fmt(s.get("final_e_t"), "{:.1e}")))
    print_table(rows, ("controller", "converged", "t_s normal [s]", "t_s tangent [s]", "overshoot n [%]",
                        "overshoot t [%]", "final |e_n| [N]", "final |e_t| [N]"))
    if args.out:
        import softtip_viz as sv

        print(f"\nwrote {sv.plot_compare(rolls, labels, args.out)}")
    return 0


def add_command(sub) -> None:
    """Register ``softtip compare``."""
    p = sub.add_parser("compare", help="compare runs side by side (table and figure)",
                       description="Print settling times, overshoot and final errors of several runs side by side.")
    p.add_argument("paths", nargs="+", help="folders written by softtip run (or rollout.npz files)")
    p.add_argument("--out", metavar="PNG", help="also write a figure of the forces")
    p.set_defaults(func=_cmd_compare)
