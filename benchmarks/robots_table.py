"""Every serial arm of example-robot-data against the paper scenario: the table of docs/robots.md.

For each URDF under example-robot-data's ``robots/*/urdf/`` and ``robots/*/robots/`` it tries, in order:

1. **a serial arm?** (:func:`arms`, cheap: the URDF is validated, nothing simulated): a fixed-base model
   whose chain from the root to its tip frame carries at least 2 actuated joints and more than half of the
   model's (fingers and grippers off the chain allowed), with at most 12 actuated joints in all.
   Humanoids, quadrupeds, hands and multi-arm bodies are not serial arms and are left out (listed by name
   below the table).
2. **the tip frame**: the robot's own for a robot ``softtip robots`` knows, the flange of :data:`TIP_FRAMES`
   for three others; otherwise the deepest link of the longest chain of actuated joints; tip axis z (the
   flange convention) unless ``softtip robots`` gives another.
3. **loads**: :func:`softtip_pin.load_arm` with that tip frame (the precise refusal otherwise).
4. **runs the paper scenario** (the scenario fitted to the robot: IK start pose, gains from the model),
   for its full 5 s, every arm at once on the kernel's threads (:func:`softtip_pin.simulate_batch`).
5. **converges**: the summary's ``converged`` (the normal force settled and held), or the reason not.

Run ``python benchmarks/robots_table.py`` (writes the table into docs/robots.md between its markers;
``--check`` prints it only). tests/test_robots_table.py checks that the table lists the arms :func:`arms`
finds (without running them).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "robots.md"
BEGIN, END = "<!-- robots-table:begin (benchmarks/robots_table.py) -->", "<!-- robots-table:end -->"
MAX_JOINTS = 12


def _share() -> Path:
    from softtip_pin.robot.resources import example_robot_data_share

    return example_robot_data_share() / "example-robot-data" / "robots"


def urdf_files() -> list[Path]:
    """Every URDF of example-robot-data, sorted by its path below ``robots/``."""
    base = _share()
    return sorted({*base.glob("*/urdf/*.urdf"), *base.glob("*/robots/*.urdf")}, key=lambda p: p.relative_to(base))


# The tip frames of arms softtip robots does not name: the flange the issue or the maker names, not a finger
TIP_FRAMES = {
    "talos_data/robots/talos_left_arm.urdf": "arm_left_7_link",
    "kinova_description/robots/kinova.urdf": "j2s6s200_end_effector",
    "panda_description/urdf/panda_collision.urdf": "panda_hand",
}
ACTUATED = {"revolute", "continuous", "prismatic"}


def _structure(path: Path):
    """The joints (name, type, parent, child) of a URDF, read with a locked-down parser (no validation)."""
    from lxml import etree

    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False)
    root = etree.fromstring(path.read_bytes(), parser)
    out = []
    for je in root.findall("joint"):
        pe, ce = je.find("parent"), je.find("child")
        if pe is not None and ce is not None:
            out.append((je.get("name"), je.get("type"), pe.get("link"), ce.get("link")))
    return out


def _chains(joints):
    """(actuated joints on the chain from the root, leaf link) for every leaf of the tree."""
    by_child = {c: (t, p) for _, t, p, c in joints}
    parents = {p for _, _, p, _ in joints}
    out = []
    for leaf in [c for _, _, _, c in joints if c not in parents]:
        n, link, seen = 0, leaf, set()
        while link in by_child and link not in seen:
            seen.add(link)
            t, link = by_child[link]
            n += t in ACTUATED
        out.append((n, leaf))
    return out


def classify(path: Path) -> dict:
    """What :func:`arms` decides about one URDF: ``{"file", "arm": bool, "why", "tip_frame", "tip_axis", "known"}``."""
    from softtip_pin.robot.robots import ROBOTS

    rel = path.relative_to(_share()).as_posix()
    row = {"file": rel, "arm": False, "why": "", "tip_frame": None, "tip_axis": None, "known": None}
    known = next((s for s in ROBOTS.values() if s.description and f"{s.description}/urdf/{s.urdf}" == rel), None)
    try:
        joints = _structure(path)
    except Exception as e:  # noqa: BLE001 - not XML at all: not a robot the table can read
        row["why"] = f"not a URDF this can read: {str(e)[:80]}"
        return row
    n_act = sum(t in ACTUATED for _, t, _, _ in joints)
    longest, leaf = max(_chains(joints), default=(0, None))
    if known is None and not (2 <= longest and 2 * longest > n_act and n_act <= MAX_JOINTS):
        row["why"] = f"{n_act} actuated joints, at most {longest} on one chain: not a serial arm"
        return row
    row["arm"] = True
    row["tip_frame"] = TIP_FRAMES.get(rel, leaf)
    row["tip_axis"] = (0.0, 0.0, 1.0)
    if known is not None:
        row.update(tip_frame=known.tip_frame, tip_axis=tuple(known.tip_axis), known=known.name)
    return row


def arms() -> list[dict]:
    """The serial arms of example-robot-data (cheap: no simulation)."""
    return [r for r in map(classify, urdf_files()) if r["arm"]]


def _reason(summary: dict, r) -> str:
    if not r.success:
        return f"the run failed: {r.message}"
    if not summary.get("touched"):
        return "the tip never touched the surface"
    return (f"not settled in {r.duration:g} s (final |e_n| {abs(summary.get('final_e_n', float('nan'))):.2g} N, "
            f"|e_t| {abs(summary.get('final_e_t', float('nan'))):.2g} N)")


def run_all(rows: list[dict], duration: float | None) -> list[dict]:
    """Load, fit and run each arm (the paper scenario); fills ``loads``, ``runs``, ``converged``, ``why``."""
    from softtip_pin.exceptions import SofttipError
    from softtip_pin.robot.model import load_arm
    from softtip_pin.sim.batch import simulate_batch
    from softtip_pin.sim.scenario import PAPER, scenario_run
    from softtip_pin.studies.metrics import summarize

    base = _share()
    runs, which = [], []
    for row in rows:
        row.update(loads=False, runs=False, converged=False)
        path = base / row["file"]
        try:
            arm = load_arm(path, tip_frame=row["tip_frame"])
            row["loads"] = True
            sc = PAPER.with_(urdf=str(path), tip_frame=row["tip_frame"], tip_axis=row["tip_axis"])
            if row["known"]:
                sc = PAPER.with_(robot=row["known"])
            runs.append(scenario_run(sc, "mifrenn", duration=duration, arm=arm if not row["known"] else None))
            which.append(row)
        except (SofttipError, ValueError) as e:
            row["why"] = str(e).split("\n")[0]
    for row, r in zip(which, simulate_batch(runs), strict=True):
        s = summarize(r)
        row["runs"] = bool(r.success)
        row["converged"] = bool(s.get("converged"))
        row["why"] = "" if row["converged"] else _reason(s, r)
    return rows


def _cell(text: str) -> str:
    """A reason as a table cell: paths below example-robot-data's robots/ relative (the same on any machine)."""
    return text.replace(f"{_share()}/", "").replace("|", "\\|").replace("\n", " ")


def table(rows: list[dict], duration: float | None) -> str:
    yes = lambda b: "yes" if b else "**no**"  # noqa: E731
    lines = ["| robot (example-robot-data file) | name | tip frame, axis | loads | runs the paper scenario | "
             "converges | why not |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        axis = " ".join(f"{c:g}" for c in r["tip_axis"])
        lines.append(f"| `{r['file']}` | {r['known'] or '—'} | `{r['tip_frame']}`, {axis} | {yes(r['loads'])} | "
                     f"{yes(r['runs']) if r['loads'] else '—'} | {yes(r['converged']) if r['runs'] else '—'} | "
                     f"{_cell(r['why'])} |")
    others = [c["file"] for c in map(classify, urdf_files()) if not c["arm"]]
    lines += ["", f"The paper scenario for {duration or 5:g} s (MiFRENN, the scenario fitted to each robot: IK start "
              "pose, gains from the model). Not serial arms, so not in the table: "
              + ", ".join(f"`{o}`" for o in others) + "."]
    return "\n".join(lines)


def write(text: str) -> None:
    doc = DOC.read_text()
    new = f"{BEGIN}\n{text}\n{END}"
    if BEGIN in doc:
        doc = re.sub(re.escape(BEGIN) + r".*?" + re.escape(END), lambda _: new, doc, flags=re.S)
    else:
        doc = doc.rstrip("\n") + "\n\n## Every serial arm of example-robot-data\n\n" + new + "\n"
    DOC.write_text(doc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=None, help="seconds of each run (default: the scenario's 5)")
    ap.add_argument("--check", action="store_true", help="print the table, do not write docs/robots.md")
    args = ap.parse_args(argv)
    rows = run_all(arms(), args.duration)
    text = table(rows, args.duration)
    print(text)
    if not args.check:
        write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
