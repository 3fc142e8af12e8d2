"""The simulation sub-commands of ``softtip``: run, plot, view, compare, sweep.

They sit on top of the library and load :mod:`softtip_viz` (figures, Meshcat) only when
they draw; the library itself never imports it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._validate import check_range
from .exceptions import ParameterError, SimulationError, SimulationInterrupted, SofttipError

RUN_EPILOG = """\
what it writes to --out DIR:
  rollout.npz     t, q, v, tau, f_n, f_t, f_n_des, f_t_des, p, theta_p, contact, slip, ... (softtip_pin.Rollout.load)
  summary.json    controller, duration, settling times, overshoot, final errors, real-time factor, parameters
  rollout.html    the Meshcat animation, self-contained and offline (open it in a browser)
  forces.png errors.png contact.png joints.png mifrenn.png

examples:
  softtip run                                   paper scenario, MiFRENN controller -> results/paper_mifrenn
  softtip run --controller oracle               the known-Jacobian best case
  softtip run --young-modulus 5e4 --surface-tilt 0.3 --out results/robust   a plant the controller is not told about
  softtip run --view                            and replay it in the browser until Ctrl-C
"""


def _progress_printer(label: str):
    tty = sys.stderr.isatty()
    state = {"last": -1, "t0": time.monotonic()}

    def report(frac: float) -> None:
        pct = int(frac * 100)
        if tty:
            if pct != state["last"]:
                bar = "#" * (pct // 4)
                el = time.monotonic() - state["t0"]
                print(f"\r  {label} [{bar:<25s}] {pct:3d}%  {el:5.1f} s", end="", file=sys.stderr, flush=True)
                if frac >= 1.0:
                    print(file=sys.stderr)
        elif pct // 25 != state["last"] // 25 or frac >= 1.0:
            print(f"  {label}: {pct}%", file=sys.stderr, flush=True)
        state["last"] = pct

    return report


def _prepare_out(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".softtip-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise SofttipError(f"cannot write to the output folder {out}: {e.strerror}; choose another --out") from None
    return out


RUN_OUTPUTS = ("rollout.npz", "summary.json", "rollout.html")
"""What ``softtip run`` writes besides the figures (``softtip_viz.FIGURES``)."""


class FolderBusyError(SofttipError):
    """Another softtip command is writing to the same output folder."""


@contextlib.contextmanager
def _folder_lock(out: Path):
    """Hold ``out/.softtip.lock`` for the command's lifetime: a second run into the same folder is refused."""
    import fcntl

    lock = out / ".softtip.lock"
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as e:
        raise SofttipError(f"cannot create {lock}: {e.strerror}; choose another --out") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            owner = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            raise FolderBusyError(f"{out} is being written by another softtip command (pid {owner}); wait for it "
                                  "to finish, or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield out
    finally:
        os.close(fd)


def _clear_previous_run(out: Path) -> None:
    """Remove a previous run's outputs, so the folder never mixes two runs.

    An old rollout.html or mifrenn.png would otherwise sit beside a --no-html or an oracle
    run's results. Only done in a folder that holds a previous run (rollout.npz or summary.json).
    """
    from softtip_viz.figures import FIGURES

    if not any((out / name).exists() for name in ("rollout.npz", "summary.json")):
        return
    for name in (*RUN_OUTPUTS, *FIGURES):
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()


def _float_flag(args, flag: str, low: float, high: float, unit: str = "", **kw) -> None:
    val = getattr(args, flag, None)
    if val is not None:
        check_range(f"--{flag.replace('_', '-')}", val, low, high, unit=unit, **kw)


BYTES_PER_SAMPLE = 1024
"""Memory a rollout sample needs, generously [bytes]: the logged arrays (about 40 floats for the
3-DoF arm and a controller's internals), the copies made while saving and plotting."""
MAX_ROLLOUT_MEMORY = 4 * 1024**3
"""Most memory a rollout may take [bytes] (also at most half of the memory available)."""


def check_rollout_fits(duration: float, dt: float, what: str = "the rollout") -> int:
    """The number of samples of a rollout, refused by an estimate *before* anything is allocated."""
    from .model import _available_memory

    samples = duration / dt + 1
    need = samples * BYTES_PER_SAMPLE
    budget = min(MAX_ROLLOUT_MEMORY, _available_memory() // 2)
    if not math.isfinite(need) or need > budget:
        raise ParameterError("--duration / --dt", f"{duration:g} s / {dt:g} s",
                             f"at most {budget / BYTES_PER_SAMPLE:.3g} samples ({budget / 1e9:.1f} GB) for {what}, "
                             f"not {samples:.3g} (about {need / 1e9:.3g} GB): shorten --duration or raise --dt")
    return int(samples)


def _check_run_flags(args) -> None:
    """Refuse impossible flags with one line before anything runs (inf, nan, negative seeds, tiny steps)."""
    _float_flag(args, "duration", 0.0, 1e5, "s", low_open=True)
    _float_flag(args, "dt", 1e-7, 0.05, "s")
    # young_modulus, radius, friction: SoftTip checks them, naming its fields
    _float_flag(args, "surface_height", -1.0, 1.0, "m")
    _float_flag(args, "surface_tilt", -1.5, 1.5, "rad")
    _float_flag(args, "theta0", -1.5, 1.5, "rad")
    for flag in ("kv", "kp", "ki"):
        _float_flag(args, flag, 0.0, 1e6)
    _float_flag(args, "knowledge", -1e3, 1e3)
    _float_flag(args, "f_n", -1e3, 1e3, "N")
    _float_flag(args, "f_t", -1e3, 1e3, "N")
    _float_flag(args, "sensor_noise", 0.0, 1e3, "N")
    _float_flag(args, "sensor_bias", -1e3, 1e3, "N")
    _float_flag(args, "sensor_cutoff", 0.0, 1e6, "Hz", low_open=True)
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed < 2**63:
        raise ParameterError("--seed", seed, "an integer in [0, 2**63)")


def _scenario_from_args(args):
    from .scenario import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {sorted(SCENARIOS)}")
    sc = SCENARIOS[args.scenario]
    ch = {}
    if args.duration is not None:
        ch["duration"] = args.duration
    if args.dt is not None:
        ch["dt"] = args.dt
    for flag, key in (("young_modulus", "tip.young_modulus"), ("radius", "tip.radius"), ("friction", "tip.friction"),
                      ("law", "tip.law"), ("kv", "gains.kv"), ("ki", None), ("kp", None),
                      ("knowledge", "mifrenn.knowledge"), ("f_n", "setpoints.f_n"), ("f_t", "setpoints.f_t"),
                      ("surface_height", "surface_height"), ("surface_tilt", "surface_tilt"),
                      ("theta0", "theta_p0")):
        val = getattr(args, flag, None)
        if val is None:
            continue
        if flag == "ki":
            ch["gains.ki_n"] = ch["gains.ki_t"] = val
        elif flag == "kp":
            ch["gains.kp_n"] = ch["gains.kp_t"] = val
        else:
            ch[key] = val
    if getattr(args, "no_learning", False):
        ch["mifrenn.learn"] = False
    for flag, key in (("sensor_noise", "sensor.noise"), ("sensor_bias", "sensor.bias"),
                      ("sensor_cutoff", "sensor.cutoff")):
        if getattr(args, flag, None) is not None:
            ch[key] = getattr(args, flag)
    sc = sc.with_(**ch)
    every = sc.control_period / sc.dt
    if abs(every - round(every)) > 1e-9 * every:
        raise ParameterError("--dt", sc.dt, f"a step that divides the control period {sc.control_period:g} s")
    check_rollout_fits(sc.duration, sc.dt)
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        sc = sc.with_(x0=sc.x0 + rng.uniform(-0.01, 0.01), theta_p0=sc.theta_p0 + rng.uniform(-0.05, 0.05))
    return sc


def _summary_rows(s: dict) -> list[tuple[str, str]]:
    def f(x, unit="", fmt="{:.3g}"):
        if x is None or (isinstance(x, float) and not math.isfinite(x)):
            return "never" if unit == "s" else "-"
        return fmt.format(x) + (f" {unit}" if unit else "")

    return [
        ("controller", str(s.get("controller"))),
        ("converged (both errors < 2 % of f_d)", "yes" if s.get("converged") else "NO"),
        ("settling time normal / tangent", f"{f(s.get('settling_n'), 's')} / {f(s.get('settling_t'), 's')}"),
        ("overshoot normal / tangent", f"{f(s.get('overshoot_n_pct'), '%')} / {f(s.get('overshoot_t_pct'), '%')}"),
        ("final |e_n| / |e_t| (mean, last 0.5 s)", f"{f(s.get('final_e_n'), 'N')} / {f(s.get('final_e_t'), 'N')}"),
        ("in contact / slipping", f"{f(100 * s.get('contact_fraction', 0), '%')} / "
                                  f"{f(100 * s.get('slip_fraction', 0), '%')} of the time"),
        ("Coulomb cone |T| <= mu N (whole force)", ("held" if s.get("cone_held") else "VIOLATED") +
         f", max |T|/(mu N) rolling {f(s.get('max_cone_ratio_rolling'))}"),
        ("simulated / wall time", f"{f(s.get('duration'), 's')} / {f(s.get('wall_time'), 's')} "
                                  f"({f(s.get('real_time_factor'), 'x real time')})"),
    ]


def _print_table(rows, header=None) -> None:
    from .cli import _table

    print(_table(rows, header))


def _cmd_run(args: argparse.Namespace) -> int:
    from .metrics import summarize
    from .model import load_arm
    from .scenario import run_scenario

    _check_run_flags(args)
    sc = _scenario_from_args(args)
    out = _prepare_out(args.out or f"results/{args.scenario}_{args.controller}")
    with _folder_lock(out):
        _clear_previous_run(out)
        return _run_into(args, sc, out, load_arm, run_scenario, summarize)


def _run_into(args, sc, out: Path, load_arm, run_scenario, summarize) -> int:
    from .cli import was_terminated

    arm = load_arm()
    print(f"softtip run: {sc.name} scenario, {args.controller} controller, {sc.duration:g} s at dt = {sc.dt:g} s "
          f"({args.integrator}), control at {1 / sc.control_period:g} Hz", flush=True)
    failed = None
    try:
        r = run_scenario(sc, args.controller, arm=arm, progress=_progress_printer("simulating"),
                         raise_on_error=True, integrator=args.integrator)
    except SimulationError as e:  # a diverged or interrupted rollout: save what there is
        failed = e
        r = e.rollout
    s = summarize(r)
    s.update(controller=args.controller, scenario=sc.name, wall_time=r.meta.get("wall_time"),
             parameters=sc.as_dict(), seed=args.seed, integrator=args.integrator)
    if failed is not None:
        s["real_time_factor"] = None
    paths = [r.save(out / "rollout.npz")]
    from ._io import atomic_write_text
    from .rollout import _jsonable

    paths.append(atomic_write_text(out / "summary.json", json.dumps(
        {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()},
        indent=2, default=_jsonable) + "\n"))
    import softtip_viz as sv

    paths += sv.plot_rollout(r, out)
    if not args.no_html:
        paths.append(sv.export_html(r, out / "rollout.html"))
    print()
    _print_table(_summary_rows(s))
    print("\nwrote:")
    for p in paths:
        print(f"  {p}")
    if failed is not None:
        print(f"softtip: error: the rollout stopped early: {failed} (the partial rollout and its figures "
              "were written)", file=sys.stderr)
        if isinstance(failed, SimulationInterrupted):
            return 143 if was_terminated() else 130
        return 1
    if args.view:
        sv.serve(r)
    return 0


def _load_rollout(path: str):
    from .rollout import Rollout

    p = Path(path)
    if p.is_dir():
        p = p / "rollout.npz"
    if not p.exists():
        raise SofttipError(f"{path}: no rollout found (expected a folder written by softtip run, or a rollout.npz)")
    return Rollout.load(p), p


def _cmd_plot(args) -> int:
    import softtip_viz as sv

    r, p = _load_rollout(args.path)
    out = _prepare_out(args.out) if args.out else p.parent
    with _folder_lock(out):
        written = sv.plot_rollout(r, out)
        for path in written:
            print(f"wrote {path}")
        for name in set(sv.FIGURES) - {Path(w).name for w in written}:  # another rollout's figure
            with contextlib.suppress(FileNotFoundError):
                (out / name).unlink()
        if args.html:
            print(f"wrote {sv.export_html(r, out / 'rollout.html')}")
    return 0


def _cmd_view(args) -> int:
    import softtip_viz as sv

    if args.seconds is not None and not args.seconds > 0:  # nan too
        raise ParameterError("--seconds", args.seconds, "a positive number of seconds (default: until Ctrl-C)")
    r, _ = _load_rollout(args.path)
    sv.serve(r, seconds=args.seconds)
    return 0


def _cmd_compare(args) -> int:
    from .metrics import summarize

    rolls, labels, rows = [], [], []
    for path in args.paths:
        r, p = _load_rollout(path)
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
    _print_table(rows, ("controller", "converged", "t_s normal [s]", "t_s tangent [s]", "overshoot n [%]",
                        "overshoot t [%]", "final |e_n| [N]", "final |e_t| [N]"))
    if args.out:
        import softtip_viz as sv

        print(f"\nwrote {sv.plot_compare(rolls, labels, args.out)}")
    return 0


def _cmd_sweep(args) -> int:
    from .scenario import SCENARIOS
    from .sweep import grid_values, run_jobs, stability_map_jobs

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {sorted(SCENARIOS)}")
    _float_flag(args, "duration", 0.0, 1e5, "s", low_open=True)
    for flag in ("kp", "ki"):
        _float_flag(args, flag, 0.0, 1e6)
    if args.processes is not None and not 1 <= args.processes <= 1024:
        raise ParameterError("--processes", args.processes, "an integer in [1, 1024]")
    base = SCENARIOS[args.scenario]
    check_rollout_fits(args.duration if args.duration is not None else base.duration, base.dt, "each rollout")
    knowledge, kv = grid_values(args.knowledge, "--knowledge"), grid_values(args.kv, "--kv")
    out = _prepare_out(args.out)
    if args.duration is not None:
        base = base.with_(duration=args.duration)
    if args.ki is not None:
        base = base.with_(**{"gains.ki_n": args.ki, "gains.ki_t": args.ki})
    if args.kp is not None:
        base = base.with_(**{"gains.kp_n": args.kp, "gains.kp_t": args.kp})
    jobs = stability_map_jobs(base, knowledge, kv, integrator=args.integrator)
    t0 = time.monotonic()

    def progress(done, total, row):
        el = time.monotonic() - t0
        state = f"settled in {row['settling']:.2f} s" if row.get("converged") else "not converged"
        print(f"  [{done:3d}/{total}] {row['label']:24s} {state}   ({el:.0f} s)", file=sys.stderr, flush=True)

    print(f"softtip sweep: {len(jobs)} rollouts of {base.duration:g} s on "
          f"{args.processes or os.cpu_count()} {'Dask workers' if args.backend == 'dask' else 'processes'}; "
          f"results append to {out / 'results.jsonl'} (re-run to resume)", flush=True)
    rows = run_jobs(jobs, out / "results.jsonl", processes=args.processes, backend=args.backend, progress=progress)
    import csv

    from ._io import atomic_write

    def write_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["knowledge", "kv", "converged", "settling_s", "overshoot_n_pct", "final_e_n", "final_e_t"])
            for r in rows:
                w.writerow([r["knowledge"], r["kv"], int(bool(r["converged"])), r.get("settling"),
                            r.get("overshoot_n_pct"), r.get("final_e_n"), r.get("final_e_t")])

    csv_path = atomic_write(out / "stability_map.csv", write_csv)
    import softtip_viz as sv

    png = sv.plot_stability_map(rows, out / "stability_map.png",
                                title=f"MiFRENN stability domain ({base.name}, {base.duration:g} s, "
                                      f"kp={base.gains.kp_n:g}, ki={base.gains.ki_n:g})")
    n_ok = sum(bool(r["converged"]) for r in rows)
    print(f"\n{n_ok} of {len(rows)} cells converged\nwrote:\n  {csv_path}\n  {png}\n  {out / 'results.jsonl'}")
    return 0


def _add_scenario_flags(p) -> None:
    from .controllers import CONTROLLERS
    from .simulate import INTEGRATORS

    from .scenario import SCENARIOS

    p.add_argument("--scenario", default="paper", choices=tuple(SCENARIOS), metavar="NAME",
                   help=f"named scenario, one of {', '.join(SCENARIOS)} (default: paper; listed below and in "
                        "docs/scenario.md)")
    p.add_argument("--controller", default="mifrenn", choices=CONTROLLERS, help="default: mifrenn (the paper's)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time [s] (default 5)")
    p.add_argument("--dt", type=float, metavar="S", help="integration step [s] (default 0.001; divides 1 ms)")
    p.add_argument("--integrator", default="heun", choices=tuple(INTEGRATORS),
                   help="default: heun (rk4 for conservation-sensitive work; docs/integrator.md)")
    p.add_argument("--seed", type=int, metavar="N", help="perturb the start (x0 ±1 cm, theta_p0 ±0.05 rad), seeded")
    g = p.add_argument_group("the true plant (the controllers are not told)")
    g.add_argument("--young-modulus", type=float, metavar="PA", help="E of the tip [Pa] (default 1e5)")
    g.add_argument("--radius", type=float, metavar="M", help="true tip radius [m] (nominal stays 0.015)")
    g.add_argument("--friction", type=float, metavar="MU", help="Coulomb coefficient (default 1)")
    g.add_argument("--law", choices=("seed", "energy"), help="contact law (default seed)")
    g.add_argument("--surface-height", type=float, metavar="M", help="plane height [m] (default 0)")
    g.add_argument("--surface-tilt", type=float, metavar="RAD", help="plane tilt [rad] (default 0)")
    g.add_argument("--theta0", type=float, metavar="RAD", help="initial contact angle theta_p [rad] (default 0.3)")
    g = p.add_argument_group("the wrist force/torque sensor (what the controllers read)")
    g.add_argument("--sensor-noise", type=float, metavar="N", help="force noise std per axis [N] (default 0)")
    g.add_argument("--sensor-bias", type=float, metavar="N", help="constant force offset [N], seeded direction "
                   "(default 0)")
    g.add_argument("--sensor-cutoff", type=float, metavar="HZ", help="first-order low-pass cutoff [Hz] (default: none)")
    g = p.add_argument_group("the controller")
    g.add_argument("--kv", type=float, metavar="K", help="damping injection Kv [N·m·s/rad] (default 1)")
    g.add_argument("--kp", type=float, metavar="K", help="proportional force gain, both loops (default 0.5)")
    g.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s], both loops; 0: P+FF only")
    g.add_argument("--knowledge", type=float, metavar="W", help="MiFRENN knowledge w (1: along link 3, 0: rigid)")
    g.add_argument("--no-learning", action="store_true", help="freeze the MiFRENN (knowledge only)")
    g.add_argument("--f-n", type=float, metavar="N", help="desired normal force [N] (default 1)")
    g.add_argument("--f-t", type=float, metavar="N", help="desired tangent force [N] (default 0.3)")


def _scenario_listing() -> str:
    import textwrap

    from .scenario import SCENARIOS

    lines = ["scenarios (--scenario NAME):"]
    for name, sc in SCENARIOS.items():
        lines += textwrap.wrap(sc.description, 100, initial_indent=f"  {name:<10s}  ", subsequent_indent=" " * 14)
    return "\n".join(lines) + "\n\n"


def add_commands(sub) -> None:
    """Register run, plot, view, compare and sweep on the ``softtip`` parser."""
    p = sub.add_parser("run", help="simulate a scenario and write rollout, summary, figures, animation",
                       description="Simulate the paper scenario (or another) under a force controller, then "
                       "write the rollout, a summary, figures and a Meshcat animation. Never blocks unless --view.",
                       epilog=_scenario_listing() + RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_scenario_flags(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<scenario>_<controller>)")
    p.add_argument("--view", action="store_true", help="then replay in the browser (live server) until Ctrl-C")
    p.add_argument("--no-html", action="store_true", help="skip the Meshcat animation (faster)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("plot", help="redraw the figures of a run", description="Redraw the figures of a run.")
    p.add_argument("path", help="a folder written by softtip run, or a rollout.npz")
    p.add_argument("--out", metavar="DIR", help="where to write (default: beside the rollout)")
    p.add_argument("--html", action="store_true", help="also re-export rollout.html")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("view", help="replay a run in the browser (live Meshcat server on 127.0.0.1)",
                       description="Serve a Meshcat replay of a run on 127.0.0.1, print its URL, and run until "
                       "Ctrl-C (or --seconds); the server process is stopped on exit.")
    p.add_argument("path", help="a folder written by softtip run, or a rollout.npz")
    p.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("compare", help="compare runs side by side (table and figure)",
                       description="Print settling times, overshoot and final errors of several runs side by side.")
    p.add_argument("paths", nargs="+", help="folders written by softtip run (or rollout.npz files)")
    p.add_argument("--out", metavar="PNG", help="also write a figure of the forces")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("sweep", help="the stability map: MiFRENN knowledge × damping Kv, on all cores",
                       description="Run the MiFRENN controller over a grid of knowledge w and damping Kv and write "
                       "stability_map.png / .csv. Finished cells are kept in results.jsonl: re-run to resume.")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--knowledge", default="-1:1.5:6", metavar="GRID", help="'a:b:n' or 'x,y,z' (default -1:1.5:6)")
    p.add_argument("--kv", default="log:0.01:10:7", metavar="GRID", help="'log:a:b:n', 'a:b:n' or 'x,y,z'")
    p.add_argument("--duration", type=float, metavar="S", help="each rollout [s] (default 5)")
    p.add_argument("--kp", type=float, metavar="K", help="proportional force gain (default 0.5)")
    p.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s] (default 4)")
    p.add_argument("--integrator", default="heun", choices=("euler", "heun", "rk4"),
                   help="default heun (within 2e-4 of f_d of rk4 at 1 ms: docs/integrator.md)")
    p.add_argument("--processes", type=int, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--backend", default="processes", choices=("processes", "dask"))
    p.add_argument("--out", default="results/stability_map", metavar="DIR")
    p.set_defaults(func=_cmd_sweep)
