"""The evidence of issues 4 and 10, regenerated: controllers, the hard cases, set-point steps, the stability domain.

    python benchmarks/paper_evidence.py            # 2 processes; writes docs/results.md and docs/figures/*

Every number in docs/results.md comes from this script. The stability maps are the same code as
`softtip stability --measure spectral|basin`.
"""

import argparse
import json
import math
import time
from pathlib import Path

import softtip_pin as st
from softtip_pin.cli.stability import plot_map, write_csv
from softtip_pin.sim.scenario import PAPER, SCENARIOS, run_scenario
from softtip_pin.studies.stability import run_grid
from softtip_pin.studies.sweep import Job, run_jobs

ROOT = Path(__file__).resolve().parent.parent
FIG = ROOT / "docs" / "figures"
CONTROLLERS = ("oracle", "nominal", "adaptive", "mifrenn", "damping")
PFF = {"gains.ki_n": 0.0, "gains.ki_t": 0.0}
AXIS = (math.cos(0.1), 0.0, math.sin(0.1))
HARD = [  # (label, base scenario, changes): the plant differs from what the controllers assume
    ("energy law", PAPER, {"tip.law": "energy"}),
    ("energy law, tilt +0.3", PAPER, {"tip.law": "energy", "surface_tilt": 0.3}),
    ("tilt +0.3", PAPER, {"surface_tilt": 0.3}),
    ("tilt -0.3", PAPER, {"surface_tilt": -0.3}),
    ("tilt -0.3, r 18 mm", PAPER, {"surface_tilt": -0.3, "tip.radius": 0.018}),
    ("r +20 %", PAPER, {"tip.radius": 0.018}),
    ("tip axis +0.1 rad", PAPER, {"tip.axis": AXIS}),
    ("E -50 %, r +20 %, h +2 mm, tilt +0.3", PAPER,
     {"tip.young_modulus": 0.5e5, "tip.radius": 0.018, "surface_height": 0.002, "surface_tilt": 0.3}),
    ("noisy wrist sensor", SCENARIOS["noisy"], {}),
]
EDGE_TILTS = tuple(round(-0.8 + 0.1 * i, 1) for i in range(17))  # the unknown tilt e [rad] (issue 18)
EDGE_CONTROLLERS = ("oracle", "nominal", "adaptive", "mifrenn")
KNOWLEDGE = (-1.0, 0.0, 1.0, 2.0)
KV_SPECTRAL = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 15.0, 20.0)
KV_BASIN = (0.03, 0.1, 0.3, 1.0, 3.0, 10.0)
KV_NORMAL = (0.3, 1.0, 3.0)
NORMAL_MAPS = [(f"normal_mu{mu:g}_{tag}".replace(".", ""), mu, lab, PAPER.with_(**{"tip.friction": mu}, **g))
               for mu in (1.0, 0.8) for tag, lab, g in (("ki4", "ki = 4", {}), ("pff", "P+FF", PFF))]
MAP_CASES = [("paper", "the paper scenario (ki = 4)", PAPER),
             ("energy_tilt_pff", "energy law, unknown tilt +0.3, P+FF", PAPER.with_(
                 **PFF, **{"tip.law": "energy", "surface_tilt": 0.3}))]


def _grid_table(rows, kvs, key: str, spec: str) -> list[str]:
    """Markdown rows of ``key`` over knowledge (lines) x Kv (columns); '-' where it is missing."""
    out = ["| w \\ Kv | " + " | ".join(f"{k:g}" for k in kvs) + " |", "|" + "---|" * (1 + len(kvs))]
    for w in KNOWLEDGE:
        cells = []
        for k in kvs:
            r = next(r for r in rows if r["knowledge"] == w and r["kv"] == k)
            cells.append("-" if r.get(key) is None else spec.format(r[key]))
        out.append(f"| {w:+g} | " + " | ".join(cells) + " |")
    return out


def fmt(x, spec="{:.2f}"):
    return "never" if x is None or (isinstance(x, float) and not math.isfinite(x)) else spec.format(x)


def table(rows, extra=(), first="case"):
    head = [first, "converged", "settling n [s]", "settling t [s]", "final abs(e_n) [N]",
            "final abs(e_t) [N]"] + [e[0] for e in extra]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"].replace(" | ", ", "), "yes" if r["converged"] else "**no**",
                 fmt(r.get("settling_n")), fmt(r.get("settling_t")),
                 fmt(r.get("final_e_n"), "{:.1e}"), fmt(r.get("final_e_t"), "{:.1e}")]
        cells += [e[1](r) for e in extra]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def hard_jobs(I):
    jobs = []
    for lab, base, ch in HARD:
        for integral, gains in (("ki = 4", {}), ("P+FF", PFF)):
            for c in CONTROLLERS:
                jobs.append(Job(f"{c} | {lab} | {integral}", base.with_(**ch, **gains), c, I,
                                (("case", 0.0),)))
    return jobs


def case_matrix(rows):
    """Controller × case: 'yes (t_s)' or 'no (e_n / e_t)'."""
    by = {r["label"]: r for r in rows}
    out = []
    for integral in ("ki = 4", "P+FF"):
        out.append(f"\n**{integral}**\n")
        head = ["case"] + list(CONTROLLERS)
        out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for lab, _, _ in HARD:
            cells = [lab]
            for c in CONTROLLERS:
                r = by[f"{c} | {lab} | {integral}"]
                cells.append(f"yes, {fmt(r.get('settling'))} s" if r["converged"] else
                             f"**no**, {fmt(r.get('final_e_n'), '{:.2g}')} / {fmt(r.get('final_e_t'), '{:.2g}')} N")
            out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def adds_over_adaptive(rows):
    by = {r["label"]: r for r in rows}
    both = only_m = only_a = neither = 0
    faster = slower = 0
    oracle_not_m = []
    for lab, _, _ in HARD:
        for integral in ("ki = 4", "P+FF"):
            m, a, o = (by[f"{c} | {lab} | {integral}"] for c in ("mifrenn", "adaptive", "oracle"))
            if m["converged"] and a["converged"]:
                both += 1
                d = (m.get("settling") or 0) - (a.get("settling") or 0)
                faster += d < -0.05
                slower += d > 0.05
            elif m["converged"]:
                only_m += 1
            elif a["converged"]:
                only_a += 1
            else:
                neither += 1
            if o["converged"] and not m["converged"]:
                oracle_not_m.append(f"{lab} ({integral})")
    return both, only_m, only_a, neither, faster, slower, oracle_not_m


def e_star(mu: float, f_d: float = 1.0, l_d: float = 0.3) -> float:
    """The tilt past which the prior's command f_d n_hat + l_d t_hat leaves the true cone (issue 18)."""
    return math.atan((mu * f_d - l_d) / (f_d + mu * l_d))


def edge_section(rows) -> str:
    """The unknown tilt e over [-0.8, 0.8]: who converges, with and without integral action."""
    by = {r["label"]: r for r in rows}
    out = []
    for integral in ("ki = 4", "P+FF"):
        out.append(f"\n**{integral}**\n")
        head = ["tilt e [rad]"] + list(EDGE_CONTROLLERS)
        out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for e in EDGE_TILTS:
            cells = [f"{e:+.1f}"]
            for c in EDGE_CONTROLLERS:
                r = by[f"{c} | {e:+.1f} | {integral}"]
                cells.append(f"yes, {fmt(r.get('final_e_t'), '{:.0e}')} N" if r["converged"] else
                             f"**no**, {fmt(r.get('final_e_n'), '{:.2g}')} / {fmt(r.get('final_e_t'), '{:.2g}')} N")
            out.append("| " + " | ".join(cells) + " |")
    gaps = [f"{c} at {e:+.1f} ({integral})" for e in EDGE_TILTS for integral in ("ki = 4", "P+FF")
            for c in ("adaptive", "mifrenn") if by[f"oracle | {e:+.1f} | {integral}"]["converged"]
            and not by[f"{c} | {e:+.1f} | {integral}"]["converged"]]
    same = all(by[f"adaptive | {e:+.1f} | {i}"]["converged"] == by[f"mifrenn | {e:+.1f} | {i}"]["converged"]
               for e in EDGE_TILTS for i in ("ki = 4", "P+FF"))
    heading = ("## The unknown tilt: both learners converge wherever the oracle does"
               if not gaps else "## The unknown tilt: the learners converge wherever the oracle does, except "
               + ", ".join(gaps))
    lines = [heading, "",
             "The true plane tilted by e about the nominal contact point, the controllers assuming it flat "
             "(μ = 1, f_d = 1 N, λ_d = 0.3 N). Cell: `yes, final |e_t|` or `no, final |e_n| / |e_t|`. "
             f"The prior's command f_d n̂ + λ_d t̂ leaves the true cone past e* = {e_star(1.0):.2f} rad "
             f"(μ = 1; {e_star(0.8):.2f} at μ = 0.8); a force along the assumed normal alone past atan μ = "
             f"{math.atan(1.0):.3f} rad. The learners hold their tangential set-point inside the cone of every "
             "plane within `normal_prior_bound` (default 1.2 rad) of the learned one until the plane is learned, "
             "and the "
             "network's plane angle does not read the force (docs/mifrenn.md §9).", *out, ""]
    lines.append("`adaptive` and `mifrenn` converge on the same cells: on a plane the network's extra inputs "
                 "have nothing to represent, so the edge is not the network's merit." if same else
                 "`adaptive` and `mifrenn` differ on some cells (above).")
    return "\n".join(lines) + "\n"


def assumed_section(edge, assumed) -> str:
    """The normal error either way round: the true plane tilted by e, or the assumed one turned by -e."""
    by_t = {r["label"]: r for r in edge}
    by_a = {r["label"]: r for r in assumed}
    head = ["e [rad]"] + [f"{c}, {i}" for i in ("ki = 4", "P+FF") for c in ("adaptive", "mifrenn")]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    differ = []
    for e in EDGE_TILTS[::2]:
        cells = [f"{e:+.1f}"]
        for i in ("ki = 4", "P+FF"):
            for c in ("adaptive", "mifrenn"):
                a, t = by_a[f"{c} | {e:+.1f} | {i}"]["converged"], by_t[f"{c} | {e:+.1f} | {i}"]["converged"]
                cells.append(f"{'yes' if t else '**no**'} / {'yes' if a else '**no**'}")
                if a != t:
                    differ.append(f"{c} at {e:+.1f} ({i})")
        out.append("| " + " | ".join(cells) + " |")
    heading = ("### The same error either way round: true plane tilted or assumed plane turned, the same cells converge"
               if not differ else "### The same error either way round: the cells agree except " + ", ".join(differ))
    note = ("" if not differ else "\n\nWhere they differ the two are not the same experiment: the start pose is placed "
            "at θ₀ = 0.3 rad from the vertical in both, so its angle to the *true* normal differs by e, and at the "
            "cone's edge the first touch decides.")
    return (f"{heading}\n\nCell: converged with the true plane tilted by e / with the assumed normal turned "
            "by −e on a flat truth (so the true normal is e from the assumed one in both).\n\n"
            + "\n".join(out) + note + "\n")


def normal_map_section(maps) -> str:
    """The basin over the normal error e × Kv, μ = 1 and 0.8, with and without integral action."""
    text = ["\n## The stability domain over the normal prior: the basin over e × Kv, with e* drawn\n",
            "The controller assumes the plane flat, the true one is tilted by e (`softtip stability --prior normal "
            "--measure basin`). Basin: the largest s in [0, 1] for which a start at rest s·(0.5 rad, 2 mm) off the "
            "equilibrium's contact angle and penetration still converges, the learning active from the prior "
            "(ψ̂ = 0), no ramp; \"no equilibrium\": the Kv = 1 settle run from the scenario's start does not "
            "settle (it diverges). Red lines: e* (solid), past which the prior's command f_d n̂ + λ_d t̂ leaves "
            "the true cone, and atan μ (dashed), past which a force along the assumed normal alone does.\n"]
    for key, mu, lab, _ in NORMAL_MAPS:
        rows = maps[(key, "normal")]
        full = [e for e in EDGE_TILTS if all((r.get("basin") or 0.0) >= 1.0 for r in rows if r["knowledge"] == e)]
        none = [e for e in EDGE_TILTS if all(r.get("basin") is None for r in rows if r["knowledge"] == e)]
        part = sorted({(r["knowledge"], r["kv"]) for r in rows if r.get("basin") is not None and r["basin"] < 1.0})
        desc = (f"full (s = 1) at every Kv for e in {fmt(min(full), '{:+.1f}')} … {fmt(max(full), '{:+.1f}')}"
                if full else "nowhere full at every Kv")
        if none:
            desc += f"; no equilibrium at e = {', '.join(f'{e:+.1f}' for e in none)}"
        if part:
            desc += "; smaller at " + ", ".join(f"(e {e:+.1f}, Kv {k:g})" for e, k in part)
        text.append(f"### μ = {mu:g}, {lab}: the basin is {desc} (e* = {e_star(mu):.2f} rad, atan μ = "
                    f"{math.atan(mu):.2f} rad)\n")
        head = ["e \\ Kv"] + [f"{k:g}" for k in KV_NORMAL]
        tab = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for e in EDGE_TILTS:
            cells = []
            for k in KV_NORMAL:
                r = next(r for r in rows if r["knowledge"] == e and r["kv"] == k)
                cells.append("no equilibrium" if r.get("basin") is None else f"{r['basin']:.2f}")
            tab.append(f"| {e:+.1f} | " + " | ".join(cells) + " |")
        text.append("\n".join(tab) + "\n")
        text.append(f"![basin over the normal error, mu = {mu:g}, {lab}](figures/stability/{key}_basin.png)\n")
    return "\n".join(text)


def spectral_heading(rows):
    kvs = sorted({r["kv"] for r in rows})
    moves = []
    for k in kvs:
        signs = {(r["rho"] is not None and r["rho"] < 1.0) for r in rows if r["kv"] == k}
        if len(signs) > 1:
            moves.append(k)
    return moves


def basin_spread(rows):
    kvs = sorted({r["kv"] for r in rows})
    spread = {}
    for k in kvs:
        vals = [r["basin"] for r in rows if r["kv"] == k and r.get("basin") is not None]
        spread[k] = (min(vals), max(vals)) if vals else (math.nan, math.nan)
    return spread


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--integrator", default="heun")
    ap.add_argument("--out", default=str(ROOT / "results" / "evidence"))
    ap.add_argument("--no-maps", action="store_true", help="skip the stability maps (the slowest part)")
    args = ap.parse_args()
    I = args.integrator
    groups = {"controllers": [Job(c, PAPER, c, I) for c in CONTROLLERS], "hard": hard_jobs(I)}
    steps = {"setpoints.steps": ((2.0, 1.5, 0.45), (3.5, 0.8, -0.2)), "duration": 5.0}
    groups["steps"] = [Job(f"{c}, ki={ki:g}", PAPER.with_(**steps, **{"gains.ki_n": ki, "gains.ki_t": ki}), c, I)
                       for ki in (4.0, 0.0) for c in ("oracle", "nominal", "adaptive", "mifrenn")]
    groups["edge"] = [Job(f"{c} | {e:+.1f} | {integral}", PAPER.with_(surface_tilt=e, **gains), c, I,
                          (("tilt", e),))
                      for e in EDGE_TILTS for integral, gains in (("ki = 4", {}), ("P+FF", PFF))
                      for c in EDGE_CONTROLLERS]
    # the same normal error the other way round: the assumed plane turned by -e on a flat truth
    groups["edge_assumed"] = [
        Job(f"{c} | {e:+.1f} | {integral}", PAPER.with_(**{"nominal.normal": (math.sin(e), 0.0, math.cos(e))},
                                                        **gains), c, I, (("tilt", e),))
        for e in EDGE_TILTS[::2] for integral, gains in (("ki = 4", {}), ("P+FF", PFF))
        for c in ("adaptive", "mifrenn")]
    out = Path(args.out)
    t0 = time.monotonic()
    results = {}
    for name, jobs in groups.items():
        results[name] = run_jobs(jobs, out / f"{name}.jsonl", processes=args.processes,
                                 progress=lambda d, n, r, name=name: print(f"  {name}: [{d}/{n}] {r['label']}",
                                                                           flush=True))
    print(f"rollouts in {time.monotonic() - t0:.0f} s", flush=True)
    maps = {}
    if not args.no_maps:
        for key, _, sc in MAP_CASES:
            for measure, kvs in (("spectral", KV_SPECTRAL), ("basin", KV_BASIN)):
                cache = out / f"map_{key}_{measure}_v2.json"  # delete it to recompute this map (v2: basin about x*)
                if cache.is_file():
                    rows = json.loads(cache.read_text())
                else:
                    rows = run_grid(sc, "mifrenn", measure, KNOWLEDGE, kvs, processes=args.processes,
                                    progress=lambda d, n, r, m=measure, k=key: print(f"  {k} {m}: [{d}/{n}]",
                                                                                     flush=True))
                    cache.parent.mkdir(parents=True, exist_ok=True)
                    cache.write_text(json.dumps(rows))
                write_csv(rows, measure, FIG / "stability" / f"{key}_{measure}.csv")
                plot_map(rows, measure, FIG / "stability" / f"{key}_{measure}.png",
                         f"mifrenn {measure}: {key}")
                maps[(key, measure)] = rows
        for key, mu, lab, sc in NORMAL_MAPS:
            cache = out / f"map_{key}_basin_rest.json"
            if cache.is_file():
                rows = json.loads(cache.read_text())
            else:
                rows = run_grid(sc, "mifrenn", "basin", EDGE_TILTS, KV_NORMAL, processes=args.processes,
                                prior="normal", basin_start="rest",
                                progress=lambda d, n, r, k=key: print(f"  {k}: [{d}/{n}]", flush=True))
                cache.parent.mkdir(parents=True, exist_ok=True)
                cache.write_text(json.dumps(rows))
            write_csv(rows, "basin", FIG / "stability" / f"{key}_basin.csv")
            edges = {f"e* = {e_star(mu):.2f}": e_star(mu), f"atan μ = {math.atan(mu):.2f}": math.atan(mu)}
            plot_map(rows, "basin", FIG / "stability" / f"{key}_basin.png",
                     f"mifrenn basin over the normal error e: μ = {mu:g}, {lab}", edges=edges)
            maps[(key, "normal")] = rows
        print(f"maps done at {time.monotonic() - t0:.0f} s", flush=True)
    import softtip_viz as sv

    arm = st.load_arm()
    FIG.mkdir(parents=True, exist_ok=True)
    rolls = [run_scenario(PAPER, c, arm=arm, integrator=I) for c in CONTROLLERS]
    sv.plot_compare(rolls, list(CONTROLLERS), FIG / "controllers_compare.png")
    hard_fig = PAPER.with_(**PFF, **{"tip.law": "energy", "surface_tilt": 0.3})
    rolls = [run_scenario(hard_fig, c, arm=arm, integrator=I) for c in CONTROLLERS[:4]]
    sv.plot_compare(rolls, list(CONTROLLERS[:4]), FIG / "energy_tilt_pff.png")
    text = render(results, maps, I)
    import sys as _sys

    _sys.path.insert(0, str(Path(__file__).parent))
    from curved_comparison import markdown as curved_markdown
    from curved_comparison import run_all as curved_rows

    text += "\n" + curved_markdown(curved_rows())  # the curved surfaces (benchmarks/curved_comparison.py)
    (ROOT / "docs" / "results.md").write_text(text)
    print(f"wrote {ROOT / 'docs' / 'results.md'} ({time.monotonic() - t0:.0f} s)")


def render(results, maps, I):
    hard = results["hard"]
    both, only_m, only_a, neither, faster, slower, oracle_not_m = adds_over_adaptive(hard)
    n_cells = 2 * len(HARD)
    if only_m == 0 and faster == 0:
        adds = (f"Nothing measurable. Of the {n_cells} case × integral cells, `mifrenn` and `adaptive` both converge "
                f"in {both}, only `mifrenn` in {only_m}, only `adaptive` in {only_a}, neither in {neither}; where "
                f"both converge `mifrenn` settles more than 50 ms faster in {faster} and slower in {slower}. What "
                "regulates the forces is the identification of the plane from the rolling constraint, which the "
                "two-parameter baseline does as well: on a plane the normal and the lever are constants, so the "
                "network's dependence on the contact angle and the force has nothing to represent.")
    else:
        adds = (f"Of the {n_cells} case × integral cells, both converge in {both}, only `mifrenn` in {only_m}, "
                f"only `adaptive` in {only_a}, neither in {neither}; where both converge `mifrenn` settles more "
                f"than 50 ms faster in {faster} and slower in {slower}.")
    gap = ("`mifrenn` converges wherever `oracle` does." if not oracle_not_m else
           "`oracle` converges and `mifrenn` does not in: " + ", ".join(oracle_not_m) + ".")
    text = f"""# Results (generated by `python benchmarks/paper_evidence.py`; do not edit by hand)

Integrator `{I}` at 1 ms, controller at 1 kHz, 5 s rollouts. Converged: both force errors (of the
true N and T, along the true plane) inside 2 % of f_d = 1 N until the end; final errors are the
mean over the last 0.5 s. Every non-oracle controller reads only the encoders and the wrist
force/torque sensor (docs/controllers.md).

## The five controllers on the paper scenario (kv = 1, kp = 0.5, ki = 4 /s)

{table(results["controllers"])}

![forces of the five controllers](figures/controllers_compare.png)

## The hard cases: every controller × case, with and without integral action

Cell: `yes, settling time` or `no, final |e_n| / |e_t|`. The controllers are told nothing about
the plant's change (the nominal tip is r̂ = 15 mm on the flat plane z = 0, seed law).
{case_matrix(hard)}

{gap}

Full numbers:

{table(hard)}

![energy law, tilt +0.3, P+FF](figures/energy_tilt_pff.png)

{edge_section(results["edge"])}
{assumed_section(results["edge"], results["edge_assumed"])}
## What MiFRENN adds over the two-parameter `adaptive` baseline

{adds}

## Set-point steps (1 N / 0.3 N, then 1.5 / 0.45 at 2 s, then 0.8 / -0.2 at 3.5 s)

{table(results["steps"], [("after step 1 [s]", lambda r: fmt((r.get("settling_after_steps") or [None])[0])),
                          ("after step 2 [s]", lambda r: fmt((r.get("settling_after_steps") or [None, None])[1]))])}
"""
    if maps:
        text += stability_section(maps)
        text += normal_map_section(maps)
    return text


def stability_section(maps):
    text = """
## The stability domain over knowledge × damping (docs/controllers.md)

Knowledge w is the MiFRENN's prior for the rolling lever, d̂₀ = r̂ − w p̂(f, θ) (w = 0 the rigid
tip, w = 1 the nominal soft tip, w < 0 and w = 2 wrong beliefs); its prior for the plane is the
assumed one. **Spectral radius**: ρ of the linearised one-control-period map at the equilibrium
(finite differences, `softtip_pin.studies.stability`), the equilibrium found with Kv = 1 and the map
linearised with the cell's Kv (the equilibrium does not depend on Kv). **Basin**: the largest s
in [0, 1] for which a tip push of s·20 mN·s at that same equilibrium (the whole state as the Kv = 1
settle run left it, then the cell's Kv) returns: both errors end inside 2 % of f_d and its distance
from the unpushed loop does not grow (bisection from s = 10⁻³; docs/stability.md). The two measures
then ask one question near x*: ρ < 1 exactly where the basin is > 0. A cell marked "-" has no
equilibrium to measure around (the Kv = 1 rollout did not settle).
Rerunning the script reuses `results/evidence/map_*.json`; delete them to recompute.
`softtip stability --measure spectral|basin` computes the same maps.
"""
    for key, title, _ in MAP_CASES:
        sp, ba = maps[(key, "spectral")], maps[(key, "basin")]
        moves = spectral_heading(sp)
        stable_kv = sorted({r["kv"] for r in sp if r["rho"] is not None and r["rho"] < 1.0})
        spread = basin_spread(ba)
        varies = [k for k, (lo, hi) in spread.items() if math.isfinite(lo) and hi - lo > 1.5 / 32]
        h_sp = ("knowledge moves the boundary" if moves else
                "only damping sets the boundary; knowledge does not move it")
        h_ba = ("knowledge changes the basin" if varies else "knowledge does not change the basin")
        rho_rows = _grid_table(sp, KV_SPECTRAL, "rho", "{:.5f}")
        b_rows = _grid_table(ba, KV_BASIN, "basin", "{:.3f}")
        rho_spread = max((max(v) - min(v)) for v in (
            [r["rho"] for r in sp if r["kv"] == k and r["rho"] is not None] or [0.0] for k in KV_SPECTRAL))
        basin_note = "; ".join(f"Kv = {k:g}: {fmt(lo, '{:.3f}')} to {fmt(hi, '{:.3f}')}"
                               for k, (lo, hi) in spread.items())
        taus = [-1e-3 / math.log(r["rho"]) for r in sp if r["kv"] == 1.0 and r["rho"] is not None and r["rho"] < 1]
        tau_note = (f"{min(taus):.2f} to {max(taus):.2f} s at Kv = 1 across w" if taus else "not defined at Kv = 1")
        lo_kv = min(stable_kv) if stable_kv else math.nan
        hi_kv = max(stable_kv) if stable_kv else math.nan
        text += f"""
### {title}: spectral radius — {h_sp}

ρ < 1 for Kv in [{fmt(lo_kv, '{:g}')}, {fmt(hi_kv, '{:g}')}] on this grid{'' if not moves else
    ' for some w; the sign of ρ − 1 changes with w at Kv = ' + ', '.join(f'{k:g}' for k in moves)}.
At any one Kv, knowledge changes ρ by at most {rho_spread:.1e}. ρ is per 1 ms period: the slowest
mode's time constant is −T / ln ρ, {tau_note}.

{chr(10).join(rho_rows)}

![spectral radius]({'figures/stability/' + key + '_spectral.png'})

### {title}: basin of attraction — {h_ba}

Basin radius across w, per Kv: {basin_note}.

{chr(10).join(b_rows)}

![basin]({'figures/stability/' + key + '_basin.png'})
"""
    return text


if __name__ == "__main__":
    main()
