"""``softtip compare``: runs side by side, a table and a figure."""

from __future__ import annotations

import math

from ._table import shown
from .flags import HelpFormatter
from .output import load_rollout, print_table


def _fmt(x, spec="{:.3f}") -> str:
    """A metric: '-' when not applicable (None, NaN), 'never' for an infinite settling time."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    return spec.format(x)


def _row(label: str, s: dict) -> tuple[str, ...]:
    """One run's row: what can be measured is, whatever the rollout logged."""
    if not s.get("setpoints", True):
        conv = "n/a (no set-points)"
    elif not s.get("touched", True):
        conv = "n/a (never touched)"
    else:
        conv = "yes" if s.get("converged") else "no"
    frac = s.get("contact_fraction")
    return (label, conv, _fmt(s.get("settling_n")), _fmt(s.get("settling_t")), _fmt(s.get("overshoot_n_pct"), "{:.1f}"),
            _fmt(s.get("overshoot_t_pct"), "{:.1f}"), _fmt(s.get("final_e_n"), "{:.1e}"),
            _fmt(s.get("final_e_t"), "{:.1e}"), _fmt(s.get("final_f_n"), "{:.3g}"), _fmt(s.get("final_f_t"), "{:.3g}"),
            _fmt(100 * frac if frac is not None else None, "{:.0f}"))


def _cmd_compare(args) -> int:
    from ..studies.metrics import summarize

    rolls, labels, rows, summaries = [], [], [], []
    for path in args.paths:
        r, p = load_rollout(path)
        s = summarize(r)
        lab = str(r.meta.get("controller", p.parent.name))
        if lab in labels:
            lab = f"{lab} ({p.parent.name})"
        rolls.append(r)
        labels.append(lab)
        summaries.append(s)
        rows.append(_row(lab, s))
    print_table(rows, ("controller", "converged", "t_s normal [s]", "t_s tangent [s]", "overshoot n [%]",
                        "overshoot t [%]", "final |e_n| [N]", "final |e_t| [N]", "final N [N]", "final T [N]",
                        "in contact [%]"))
    notes = [lab for lab, s in zip(labels, summaries, strict=True) if not s.get("setpoints", True)]
    if notes:
        print(f"\n{shown(', '.join(notes), 400)}: no set-points in the rollout (a controller of your own passed "
              "to simulate): the forces and contact are measured, the set-point metrics are '-' (run_scenario(PAPER, "
              "your_controller) logs the scenario's set-points)")
    if args.out:
        import softtip_viz as sv

        print(f"\nwrote {sv.plot_compare(rolls, labels, args.out)}")
    return 0


def add_command(sub) -> None:
    """Register ``softtip compare``."""
    p = sub.add_parser("compare", help="compare runs side by side (table and figure)",
                       description="Print settling times, overshoot, final errors and final forces of several runs "
                       "side by side (a rollout without set-points gets its forces and contact only).",
                       epilog="""examples:
  softtip compare results/paper_mifrenn results/paper_oracle
  softtip compare results/paper_* --out compare.png      and a figure of the forces
  softtip compare results/paper_mifrenn mine.npz         against a rollout saved from Python
""", formatter_class=HelpFormatter)
    p.add_argument("paths", nargs="+", help="folders written by softtip run (or rollout.npz files)")
    p.add_argument("--out", metavar="PNG", help="also write a figure of the forces")
    p.set_defaults(func=_cmd_compare)
