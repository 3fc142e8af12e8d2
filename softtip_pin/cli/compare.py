"""``softtip compare``: runs side by side, a table and a figure."""

from __future__ import annotations

import math
from pathlib import Path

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
    elif s.get("curved_traverse"):
        conv = "n/a (a traverse)"  # judged by softtip run's contour block (summary.json), nothing settles
    else:
        conv = "yes" if s.get("converged") else "no"
    frac = s.get("contact_fraction")
    settle = (None, None) if s.get("curved_traverse") else (s.get("settling_n"), s.get("settling_t"))
    return (label, conv, _fmt(settle[0]), _fmt(settle[1]), _fmt(s.get("overshoot_n_pct"), "{:.1f}"),
            _fmt(s.get("overshoot_t_pct"), "{:.1f}"), _fmt(s.get("final_e_n"), "{:.1e}"),
            _fmt(s.get("final_e_t"), "{:.1e}"), _fmt(s.get("final_f_n"), "{:.3g}"), _fmt(s.get("final_f_t"), "{:.3g}"),
            _fmt(100 * frac if frac is not None else None, "{:.0f}"))


def run_identity(r, path) -> dict:
    """What a rollout is: robot, scenario, controller and what changed, from its meta (a Python-saved one has less)."""
    m = r.meta if isinstance(r.meta, dict) else {}
    sc = m.get("scenario")
    scenario = sc.get("name") if isinstance(sc, dict) else (sc if isinstance(sc, str) else None)
    robot = m.get("robot") or (Path(str(m["urdf"])).stem if m.get("urdf") else None)
    changed = [str(c) for c in (m.get("changed") or [])]
    return {"robot": str(robot) if robot else "?", "scenario": str(scenario) if scenario else None,
            "controller": str(m.get("controller") or "?"), "changed": changed, "source": _short(str(path))}


def _short(path: str, width: int = 40) -> str:
    """A path as given, or its last two parts after '…/' when it is longer than ``width``."""
    parts = Path(path).parts
    return path if len(path) <= width or len(parts) <= 2 else "…/" + "/".join(parts[-2:])


def run_label(ident: dict) -> str:
    """``scenario, controller[, change, ...]`` (the robot has its own column; the figure adds it)."""
    parts = [ident["scenario"] or "no scenario", ident["controller"]]
    return ", ".join(parts + ident["changed"])


def run_labels(idents: list[dict]) -> list[str]:
    """A distinct label per run: the same run from two places is told apart by where it was read."""
    labels = [f"{i['robot']}: {run_label(i)}" for i in idents]
    return [f"{lab} [{i['source']}]" if labels.count(lab) > 1 else lab for lab, i in zip(labels, idents, strict=True)]


def _cmd_compare(args) -> int:
    from ..studies.metrics import summarize

    rolls, idents, summaries = [], [], []
    for path in args.paths:
        r, p = load_rollout(path)
        rolls.append(r)
        idents.append(run_identity(r, path))
        s = summarize(r)
        from ..studies.contour import traverse_mask

        surface = r.meta.get("surface") if isinstance(r.meta, dict) else None
        s["curved_traverse"] = bool(len(r) and traverse_mask(r).any() and isinstance(surface, dict)
                                    and surface.get("kind", "plane") != "plane")
        summaries.append(s)
    labels = run_labels(idents)
    rows = []
    for k, (ident, s) in enumerate(zip(idents, summaries, strict=True)):
        full = labels[k].split(": ", 1)[1]  # the label without the robot, which has its column
        rows.append((str(k + 1), shown(ident["robot"], 40), shown(full, 120), *_row("", s)[1:]))
    print_table(rows, ("#", "robot", "scenario, controller, changed", "converged", "t_s normal [s]",
                       "t_s tangent [s]", "overshoot n [%]", "overshoot t [%]", "final |e_n| [N]", "final |e_t| [N]",
                       "final N [N]", "final T [N]", "in contact [%]"))
    notes = [str(k + 1) for k, s in enumerate(summaries) if not s.get("setpoints", True)]
    if notes:
        print(f"\nrun {shown(', '.join(notes), 400)}: no set-points in the rollout (a controller of your own passed "
              "to simulate): the forces and contact are measured, the set-point metrics are '-' (run_scenario(PAPER, "
              "your_controller) logs the scenario's set-points)")
    if args.out:
        import softtip_viz as sv

        print(f"\nwrote {sv.plot_compare(rolls, [f'{k + 1}. {lab}' for k, lab in enumerate(labels)], args.out)}")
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
