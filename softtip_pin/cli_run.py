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
  softtip run --robot ur5                       on example-robot-data's UR5 -> results/paper_ur5_mifrenn
  softtip run --urdf my_arm.urdf --tip-frame tool --tip-axis z   your own robot (docs/robots.md)
  softtip run --view                            and replay it in the browser until Ctrl-C

the start pose comes from inverse kinematics (the tip touching the plane at --theta0), the plane goes
under the tip, and the gains not given come from the model (Kv from the wrist inertia, ki from the
contact stiffness); the run prints what it chose.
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
    from ._io import exclusive_lock

    def busy(owner: str) -> SofttipError:
        return FolderBusyError(f"{out} is being written by another softtip command (pid {owner}); wait for it "
                               "to finish, or choose another --out")

    with exclusive_lock(out / ".softtip.lock", busy):
        yield out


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


def check_rollout_fits(duration: float, dt: float, what: str = "the rollout", log_every: int | None = None,
                       backend: str | None = None, sensor=None) -> int:
    """The number of samples of a rollout, refused by an estimate *before* anything is allocated.

    The kernel allocates only the samples ``log_every`` keeps, and draws a noisy sensor's noise for
    the whole rollout up front (6 numbers a sensor sample); the Python backend logs every step and
    thins at the end. ``log_every=None``: the command has no ``--log-every`` (the remedy omits it).
    """
    from .model import _available_memory
    from .simulate import resolve_backend

    samples = duration / dt + 1
    kernel = math.isfinite(samples) and resolve_backend(backend) == "kernel"
    if log_every is not None and log_every > 1 and kernel:
        samples = math.ceil(samples / log_every)
    need = samples * BYTES_PER_SAMPLE
    if kernel and sensor is not None and sensor.noise > 0.0:
        need += (duration * min(sensor.rate, 1.0 / dt) + 2) * 6 * 8
    remedy = "shorten --duration or raise --dt" + (" or --log-every" if log_every is not None else "")
    budget = min(MAX_ROLLOUT_MEMORY, _available_memory() // 2)
    if not math.isfinite(need) or need > budget:
        raise ParameterError("--duration / --dt", f"{duration:g} s / {dt:g} s",
                             f"at most {budget / BYTES_PER_SAMPLE:.3g} samples ({budget / 1e9:.1f} GB) for {what}, "
                             f"not {samples:.3g} (about {need / 1e9:.3g} GB): {remedy}")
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


def _robot_changes(args) -> dict:
    """Scenario fields from --robot, --urdf, --tip-frame, --tip-axis (checked, nothing loaded)."""
    from .robots import parse_tip_axis, robot_spec

    ch = {}
    robot, urdf = getattr(args, "robot", None), getattr(args, "urdf", None)
    if robot is not None and urdf is not None:
        raise ParameterError("--robot and --urdf", f"{robot}, {urdf}", "one of them (a robot by name, or a URDF file)")
    if robot is not None:
        robot_spec(robot)
        ch["robot"] = robot
    if urdf is not None:
        if not Path(urdf).is_file():
            raise SofttipError(f"{urdf}: no such URDF file; give the path of a .urdf (or --robot NAME, see "
                               "'softtip robots')")
        ch["urdf"] = str(Path(urdf).resolve())
    if getattr(args, "tip_frame", None) is not None:
        ch["tip_frame"] = args.tip_frame
    if getattr(args, "tip_axis", None) is not None:
        ch["tip_axis"] = parse_tip_axis(args.tip_axis)
    return ch


def _scenario_from_args(args):
    from .scenario import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {sorted(SCENARIOS)}")
    sc = SCENARIOS[args.scenario]
    ch = _robot_changes(args)
    if args.duration is not None:
        ch["duration"] = args.duration
    if args.dt is not None:
        ch["dt"] = args.dt
    for flag, key in (("young_modulus", "tip.young_modulus"), ("radius", "tip.radius"), ("friction", "tip.friction"),
                      ("law", "tip.law"), ("kv", "gains.kv"), ("ki", None), ("kp", None),
                      ("knowledge", "mifrenn.knowledge"), ("f_n", "setpoints.f_n"), ("f_t", "setpoints.f_t"),
                      ("surface_height", "surface_height"), ("surface_tilt", "surface_tilt"),
                      ("theta0", "theta_p0"), ("z0", "z0")):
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
    check_rollout_fits(sc.duration, sc.dt, log_every=getattr(args, "log_every", None),
                       backend=getattr(args, "backend", None), sensor=sc.sensor)
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        sc = sc.with_(x0=sc.x0 + rng.uniform(-0.01, 0.01), theta_p0=sc.theta_p0 + rng.uniform(-0.05, 0.05))
    return sc


def _summary_rows(s: dict) -> list[tuple[str, str]]:
    touched = s.get("touched", True)

    def f(x, unit="", fmt="{:.3g}"):
        if not touched and unit != "x real time" and x is None:
            return "n/a"
        if x is None or (isinstance(x, float) and not math.isfinite(x)):
            return "never" if unit == "s" else "-"
        return fmt.format(x) + (f" {unit}" if unit else "")

    def pct(x):
        return "n/a" if x is None else f(100 * x, "%")

    rows = [
        ("robot", str(s.get("robot_line", s.get("robot", "")))),
        ("controller", str(s.get("controller"))),
    ]
    if s.get("changed"):
        rows.append(("changed parameters", ", ".join(s["changed"])))
    if not touched:
        return rows + [
            ("converged (both errors < 2 % of f_d)", "n/a: never touched the surface"),
            ("settling / overshoot / final errors", "n/a (no contact)"),
            ("simulated / wall time", f"{f(s.get('duration'), 's')} / {f(s.get('wall_time'), 's')}"),
        ]
    return rows + [
        ("converged (both errors < 2 % of f_d)", "yes" if s.get("converged") else "NO"),
        ("settling time normal / tangent", f"{f(s.get('settling_n'), 's')} / {f(s.get('settling_t'), 's')}"),
        ("overshoot normal / tangent", f"{f(s.get('overshoot_n_pct'), '%')} / {f(s.get('overshoot_t_pct'), '%')}"),
        ("final |e_n| / |e_t| (mean, last 0.5 s)", f"{f(s.get('final_e_n'), 'N')} / {f(s.get('final_e_t'), 'N')}"),
        ("in contact / slipping", f"{pct(s.get('contact_fraction'))} / {pct(s.get('slip_fraction'))} of the time"),
        ("Coulomb cone |T| <= mu N (whole force)", ("held" if s.get("cone_held") else "VIOLATED") +
         f", max |T|/(mu N) rolling {f(s.get('max_cone_ratio_rolling'))}"),
        ("simulated / wall time", f"{f(s.get('duration'), 's')} / {f(s.get('wall_time'), 's')} "
                                  f"({f(s.get('real_time_factor'), 'x real time')})"),
    ]


def _print_table(rows, header=None) -> None:
    from ._table import table

    print(table(rows, header))


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


def _robot_line(sc, arm) -> str:
    from .prepare import robot_label

    axis = " ".join(f"{c:g}" for c in (sc.tip_axis or (1.0, 0.0, 0.0)))
    from ._table import shown

    return f"{shown(robot_label(sc), 200)} ({arm.nv} joints), tip frame '{shown(arm.tip_frame)}', tip axis ({axis})"


def _not_converged_hint(r, s) -> str | None:
    """A hint when the errors were still shrinking at the end: the duration was too short."""
    if s.get("converged") or not s.get("touched", True) or not r.success or len(r) < 20:
        return None
    ramp = float(r.meta.get("scenario", {}).get("setpoints", {}).get("ramp", 0.0))
    if r.duration < ramp + 1.0:
        return (f"not converged in {r.duration:g} s, which is short: the set-points ramp in over {ramp:g} s and the "
                f"force loops need a few seconds more; try --duration 5")
    err = np.maximum(np.abs(r.f_n_des - r.f_n), np.abs(r.f_t_des - r.f_t))
    n = len(err)
    late, mid = np.nanmean(err[int(0.9 * n):]), np.nanmean(err[int(0.4 * n):int(0.5 * n)])
    if late < 0.7 * mid:
        return (f"not converged in {r.duration:g} s, but the force errors were still falling ({mid:.2g} N at "
                f"mid-run, {late:.2g} N at the end): try --duration {max(2 * r.duration, 5):g}")
    return None


def _cmd_run(args: argparse.Namespace) -> int:
    from .metrics import summarize
    from .prepare import changed_parameters, robot_label
    from .scenario import SCENARIOS, run_scenario

    _check_run_flags(args)
    sc = _scenario_from_args(args)  # bad flags end here, before any folder is made
    changed = changed_parameters(SCENARIOS[args.scenario], sc)
    sc, arm, notes = sc.prepared()  # robot, IK start pose, gains: these can fail too
    robot = robot_label(sc)
    default_out = f"results/{args.scenario}_{args.controller}" if robot == "arm3" else \
        f"results/{args.scenario}_{robot}_{args.controller}"
    out = _prepare_out(args.out or default_out)
    with _folder_lock(out):
        _clear_previous_run(out)
        return _run_into(args, sc, arm, notes, changed, robot, out, run_scenario, summarize)


def _run_into(args, sc, arm, notes, changed, robot, out: Path, run_scenario, summarize) -> int:
    from ._signals import was_terminated

    print(f"softtip run: {sc.name} scenario on {_robot_line(sc, arm)}, {args.controller} controller, "
          f"{sc.duration:g} s at dt = {sc.dt:g} s ({args.integrator}), control at {1 / sc.control_period:g} Hz",
          flush=True)
    for note in notes:
        print(f"  {note}", flush=True)
    failed = None
    try:
        r = run_scenario(sc, args.controller, arm=arm, progress=_progress_printer("simulating"),
                         raise_on_error=True, integrator=args.integrator, backend=args.backend,
                         log_every=args.log_every)
    except SimulationError as e:  # a diverged or interrupted rollout: save what there is
        failed = e
        r = e.rollout
    r.meta["changed"] = changed
    r.meta["notes"] = notes
    s = summarize(r)
    s.update(controller=args.controller, scenario=sc.name, wall_time=r.meta.get("wall_time"),
             parameters=sc.as_dict(), seed=args.seed, integrator=args.integrator, robot=robot,
             tip_frame=arm.tip_frame, robot_line=_robot_line(sc, arm), changed=changed, notes=notes)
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
    if not s.get("touched", True):
        gap = max(float(np.nanmin(-r.p)) * 1e3, 0.0) if len(r) else float("nan")  # [mm]
        where = "it rested on it without pressing" if gap < 1e-6 else f"it came no closer than {gap:.3g} mm"
        why = ("the damping controller applies no force" if args.controller == "damping"
               else "the force loop kept it off")
        print(f"softtip: error: the tip never touched the surface ({where}; {why}): the metrics are n/a; try another "
              "--controller, a smaller --z0, or a --surface-height nearer the tip", file=sys.stderr)
        return 1
    hint = _not_converged_hint(r, s)
    if hint:
        print(f"hint: {hint}")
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
    robot_flags = _robot_changes(args)
    if args.path is not None and robot_flags:
        raise SofttipError("give a run folder or --robot/--urdf, not both (a run knows its robot)")
    if args.path is None:
        if not robot_flags:
            raise SofttipError("give a run folder (softtip run writes one) or --robot NAME / --urdf FILE to see "
                               "a robot's start pose on the plane")
        from .scenario import PAPER, run_scenario

        # the start pose the IK finds, held for a moment by the damping controller
        r = run_scenario(PAPER.with_(duration=0.05, **robot_flags), "damping")
    else:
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
    from .prepare import robot_label
    from .scenario import SCENARIOS
    from .sweep import grid_values, run_jobs, stability_map_jobs

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {sorted(SCENARIOS)}")
    _float_flag(args, "duration", 0.0, 1e5, "s", low_open=True)
    for flag in ("kp", "ki"):
        _float_flag(args, flag, 0.0, 1e6)
    if args.processes is not None and not 1 <= args.processes <= 1024:
        raise ParameterError("--processes", args.processes, "an integer in [1, 1024]")
    base = SCENARIOS[args.scenario].with_(**_robot_changes(args))
    check_rollout_fits(args.duration if args.duration is not None else base.duration, base.dt, "each rollout")
    knowledge, kvs = grid_values(args.knowledge, "--knowledge"), grid_values(args.kv, "--kv")
    out = _prepare_out(args.out)
    if args.duration is not None:
        base = base.with_(duration=args.duration)
    if args.ki is not None:
        base = base.with_(**{"gains.ki_n": args.ki, "gains.ki_t": args.ki})
    if args.kp is not None:
        base = base.with_(**{"gains.kp_n": args.kp, "gains.kp_t": args.kp})
    jobs = stability_map_jobs(base, knowledge, kvs, integrator=args.integrator)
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
                                title=f"MiFRENN stability domain ({base.name} on {robot_label(base)}, "
                                      f"{base.duration:g} s, kp={_gain(base.gains.kp_n)}, ki={_gain(base.gains.ki_n)})")
    n_ok = sum(bool(r["converged"]) for r in rows)
    print(f"\n{n_ok} of {len(rows)} cells converged\nwrote:\n  {csv_path}\n  {png}\n  {out / 'results.jsonl'}")
    return 0


def _gain(x) -> str:
    return "model" if x is None else f"{x:g}"


def add_robot_flags(p) -> None:
    """--robot, --urdf, --tip-frame, --tip-axis (run, sweep; docs/robots.md)."""
    g = p.add_argument_group("the robot (docs/robots.md; 'softtip robots' lists the names)")
    g.add_argument("--robot", metavar="NAME", help="a robot by name: arm3 (the shipped planar arm, default), ur5, "
                   "panda, ... from example-robot-data")
    g.add_argument("--urdf", metavar="FILE", help="a fixed-base URDF of your own instead (use with --tip-frame)")
    g.add_argument("--tip-frame", metavar="NAME", help="frame at the tip centre O4 (default: the robot's; 'tip' "
                   "for --urdf)")
    g.add_argument("--tip-axis", metavar="AXIS", help="axis of that frame pointing from the robot into the tip: "
                   "x, y, z, -x, -y, -z or 'ax ay az' (default: the robot's; x for --urdf)")


def _add_scenario_flags(p) -> None:
    from .controllers import CONTROLLERS
    from .scenario import SCENARIOS
    from .simulate import INTEGRATORS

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
    g.add_argument("--z0", type=float, metavar="M", help="start distance of the tip centre from the plane [m] "
                   "(default 0.015 = r: touching; larger: start above it)")
    g = p.add_argument_group("the wrist force/torque sensor (what the controllers read)")
    g.add_argument("--sensor-noise", type=float, metavar="N", help="force noise std per axis [N] (default 0)")
    g.add_argument("--sensor-bias", type=float, metavar="N", help="constant force offset [N], seeded direction "
                   "(default 0)")
    g.add_argument("--sensor-cutoff", type=float, metavar="HZ", help="first-order low-pass cutoff [Hz] (default: none)")
    g = p.add_argument_group("the controller")
    g.add_argument("--kv", type=float, metavar="K", help="damping injection Kv [N·m·s/rad] (default: from the "
                   "model, 0.35 I_min/T: 0.99 on the shipped arm)")
    g.add_argument("--kp", type=float, metavar="K", help="proportional force gain, both loops (default 0.5)")
    g.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s], both loops; 0: P+FF only "
                   "(default: from the contact stiffness, at most 4)")
    g.add_argument("--knowledge", type=float, metavar="W", help="MiFRENN knowledge w (1: along link 3, 0: rigid)")
    g.add_argument("--no-learning", action="store_true", help="freeze the MiFRENN (knowledge only)")
    g.add_argument("--f-n", type=float, metavar="N", help="desired normal force [N] (default 1)")
    g.add_argument("--f-t", type=float, metavar="N", help="desired tangent force [N] (default 0.3)")


def _cmd_robots(args) -> int:
    from .robots import ROBOTS, robot_table

    rows = robot_table()
    ok = [(n, ROBOTS[n].title, d, f, a, ROBOTS[n].note) for n, f, a, d, st in rows if st == "ok"]
    _print_table(ok, ("robot", "what", "joints", "tip frame", "tip axis", "note"))
    bad = [(n, st) for n, _f, _a, _d, st in rows if st != "ok"]
    if bad:
        print("\nknown but not loadable here:")
        for n, st in bad:
            print(f"  {n}: {st}")
    print("\nrun one: softtip run --robot NAME; your own: softtip run --urdf FILE --tip-frame NAME --tip-axis AXIS")
    return 0


def _scenario_listing() -> str:
    import textwrap

    from .scenario import SCENARIOS

    lines = ["scenarios (--scenario NAME):"]
    for name, sc in SCENARIOS.items():
        lines += textwrap.wrap(sc.description, 100, initial_indent=f"  {name:<10s}  ", subsequent_indent=" " * 14)
    return "\n".join(lines) + "\n\n"


def _cmd_bench(args) -> int:
    from .bench import KEYS, run_bench

    def progress(i, n):
        if not args.json:
            print(f"  repetition {i}/{n} done", file=sys.stderr, flush=True)

    res, notes = run_bench(args.duration, args.repeat, progress=progress)
    if args.json:
        if notes["mujoco_reason"]:
            print(f"softtip bench: ratio_to_mujoco is null: {notes['mujoco_reason']}", file=sys.stderr)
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
        ("(c) kernel + a cheap Python controller", us(notes["cheap_us_per_step"]),
         f"ratio_to_mujoco {res['ratio_to_mujoco']:.2f}" if mj else "ratio_to_mujoco n/a"),
        ("    MuJoCo + the same Python controller", us(mj) if mj else "n/a",
         notes["mujoco_reason"] or "mj_step, Euler"),
        ("(d) floor: the Pinocchio calls of a step", us(res["floor_us_per_step"]),
         f"ratio_to_floor {res['ratio_to_floor']:.2f}"),
    ]
    print(f"softtip bench: {notes['integrator']} at dt = {notes['dt']:g} s, {notes['duration']:g} s rollouts "
          f"(Python backend: {notes['python_duration']:g} s), best of {notes['repeat']}, interleaved")
    _print_table(rows, ("case", "cost", "ratio"))
    print("targets: realtime_factor >= 250, ratio_to_mujoco <= 1.0, ratio_to_floor <= 1.5")
    return 0


def add_commands(sub) -> None:
    """Register run, plot, view, compare, sweep, robots and bench on the ``softtip`` parser."""
    p = sub.add_parser("bench", help="time the compiled kernel against the Python backend, MuJoCo and its floor",
                       description="Time (a) the paper scenario on the kernel, (b) on the Python backend, (c) a cheap "
                       "Python controller on the kernel and on MuJoCo, (d) the Pinocchio calls of one step; "
                       "interleaved, best of N.")
    p.add_argument("--json", action="store_true", help="print one JSON object (us_per_step, realtime_factor, "
                   "python_us_per_step, ratio_to_mujoco, floor_us_per_step, ratio_to_floor)")
    p.add_argument("--repeat", type=_positive_int, default=5, metavar="N", help="repetitions, best kept (default 5)")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="simulated time per rollout (default 5)")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("run", help="simulate a scenario and write rollout, summary, figures, animation",
                       description="Simulate the paper scenario (or another) under a force controller, then "
                       "write the rollout, a summary, figures and a Meshcat animation. Never blocks unless --view.",
                       epilog=_scenario_listing() + RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_scenario_flags(p)
    add_robot_flags(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<scenario>_<controller>, "
                   "results/<scenario>_<robot>_<controller> for another robot)")
    p.add_argument("--view", action="store_true", help="then replay in the browser (live server) until Ctrl-C")
    p.add_argument("--no-html", action="store_true", help="skip the Meshcat animation (faster)")
    p.add_argument("--backend", choices=("kernel", "python"), default=None,
                   help="the compiled kernel (default when installed) or the pure-Python reference loop")
    p.add_argument("--log-every", type=_positive_int, default=1, metavar="N",
                   help="keep every N-th sample in the rollout (long runs: less memory; default 1)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("robots", help="list the robots softtip run --robot knows, with tip frame and axis",
                       description="List the robots known by name (the shipped arm and example-robot-data's arms) "
                       "that load here, each with its default tip frame and tip axis.")
    p.set_defaults(func=_cmd_robots)

    p = sub.add_parser("plot", help="redraw the figures of a run", description="Redraw the figures of a run.")
    p.add_argument("path", help="a folder written by softtip run, or a rollout.npz")
    p.add_argument("--out", metavar="DIR", help="where to write (default: beside the rollout)")
    p.add_argument("--html", action="store_true", help="also re-export rollout.html")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("view", help="replay a run in the browser (live Meshcat server on 127.0.0.1)",
                       description="Serve a Meshcat replay of a run on 127.0.0.1, print its URL, and run until "
                       "Ctrl-C (or --seconds); the server process is stopped on exit.")
    p.add_argument("path", nargs="?", help="a folder written by softtip run, or a rollout.npz (its robot is "
                   "in it); without one, --robot/--urdf shows that robot's start pose on the plane")
    p.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    add_robot_flags(p)
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("compare", help="compare runs side by side (table and figure)",
                       description="Print settling times, overshoot and final errors of several runs side by side.")
    p.add_argument("paths", nargs="+", help="folders written by softtip run (or rollout.npz files)")
    p.add_argument("--out", metavar="PNG", help="also write a figure of the forces")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("sweep", help="the stability map: MiFRENN knowledge × damping Kv, on all cores",
                       description="Run the MiFRENN controller over a grid of knowledge w and damping Kv and write "
                       "stability_map.png / .csv. Finished cells are kept in results.jsonl: re-run to resume.",
                       epilog="grids: 'a:b:n' is n values from a to b, 'log:a:b:n' n values spaced evenly in log, "
                       "'x,y,z' a list.\nexample: softtip sweep --knowledge 0,1 --kv log:0.1:10:5 --duration 3 "
                       "--out results/map_small", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="paper", help="named scenario of every cell (default: paper)")
    p.add_argument("--knowledge", default="-1:1.5:6", metavar="GRID",
                   help="MiFRENN knowledge w (1: force along link 3, 0: rigid tip, < 0: a wrong belief); "
                   "'a:b:n' or 'x,y,z' (default: -1:1.5:6)")
    p.add_argument("--kv", default="log:0.01:10:7", metavar="GRID",
                   help="damping injection Kv [N·m·s/rad]: 'log:a:b:n', 'a:b:n' or 'x,y,z' (default: log:0.01:10:7)")
    p.add_argument("--duration", type=float, metavar="S", help="each rollout [s] (default: the scenario's, 5)")
    p.add_argument("--kp", type=float, metavar="K", help="proportional force gain, both loops (default 0.5)")
    p.add_argument("--ki", type=float, metavar="K", help="integral force gain [1/s], both loops (default: from the "
                   "contact stiffness, at most 4)")
    p.add_argument("--integrator", default="heun", choices=("euler", "heun", "rk4"),
                   help="default: heun (within 2e-4 of f_d of rk4 at 1 ms: docs/integrator.md)")
    p.add_argument("--processes", type=int, metavar="N", help="worker processes (default: all cores, "
                   f"{os.cpu_count()} here)")
    p.add_argument("--backend", default="processes", choices=("processes", "dask"),
                   help="processes: a local pool (default); dask: a dask.distributed cluster "
                   "(pip install 'softtip-pin[dask]')")
    p.add_argument("--out", default="results/stability_map", metavar="DIR",
                   help="folder of results.jsonl, stability_map.csv and .png (default: results/stability_map)")
    add_robot_flags(p)
    p.set_defaults(func=_cmd_sweep)

    from .cli_stability import add_command as add_stability

    add_stability(sub)
