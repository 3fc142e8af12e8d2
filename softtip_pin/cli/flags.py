"""The flags several commands share: the robot, the scenario, the plant, the sensor, the controller.

Each is checked before anything runs or is written (one line, naming the flag and its range).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from .._validate import check_range
from ..exceptions import ParameterError, SofttipError


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` text: a one-paragraph description wrapped to the terminal, an epilog of examples kept as written.

    (argparse's RawDescriptionHelpFormatter keeps both raw, so a long description ran off the screen.)
    """

    def _fill_text(self, text, width, indent):
        if "\n" in text.strip("\n"):  # several lines: examples, tables
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def float_flag(args, flag: str, low: float, high: float, unit: str = "", **kw) -> None:
    """Refuse ``args.<flag>`` outside [low, high] with one line naming ``--flag`` (None: not given)."""
    val = getattr(args, flag, None)
    if val is not None:
        check_range(f"--{flag.replace('_', '-')}", val, low, high, unit=unit, **kw)


MIN_KEPT = 100
"""Fewest samples ``--log-every`` may keep (the summary and the figures are measured on them)."""

BYTES_PER_SAMPLE = 1024
"""Memory a rollout sample needs, generously [bytes]: the logged arrays (about 40 floats for the
3-DoF arm and a controller's internals), the copies made while saving and plotting."""




def check_rollout_fits(duration: float, dt: float, what: str = "the rollout", log_every: int | None = None,
                       backend: str | None = None, sensor=None) -> int:
    """The number of samples of a rollout, refused by an estimate *before* anything is allocated.

    The kernel allocates only the samples ``log_every`` keeps, and draws a noisy sensor's noise for
    the whole rollout up front (6 numbers a sensor sample); the Python backend logs every step and
    thins at the end. ``log_every=None``: the command has no ``--log-every`` (the remedy omits it).
    """
    from ..sim.rollout_log import rollout_budget
    from ..sim.simulate import resolve_backend

    samples = duration / dt + 1
    kernel = math.isfinite(samples) and resolve_backend(backend) == "kernel"
    if log_every is not None and log_every > 1 and kernel:
        samples = math.ceil(samples / log_every)
    need = samples * BYTES_PER_SAMPLE
    if kernel and sensor is not None and sensor.noise > 0.0:
        need += (duration * min(sensor.rate, 1.0 / dt) + 2) * 6 * 8
    remedy = "shorten --duration or raise --dt" + (" or --log-every" if log_every is not None else "")
    budget = rollout_budget()
    if not math.isfinite(need) or need > budget:
        raise ParameterError("--duration / --dt", f"{duration:g} s / {dt:g} s",
                             f"at most {budget / BYTES_PER_SAMPLE:.3g} samples ({budget / 1e9:.1f} GB) for {what}, "
                             f"not {samples:.3g} (about {need / 1e9:.3g} GB): {remedy}")
    return int(samples)


def check_run_flags(args) -> None:
    """Refuse impossible flags with one line before anything runs (inf, nan, negative seeds, tiny steps)."""
    float_flag(args, "duration", 0.0, 1e5, "s", low_open=True)
    float_flag(args, "dt", 1e-7, 0.05, "s")
    # young_modulus, radius, friction: SoftTip checks them, naming its fields
    float_flag(args, "surface_height", -1.0, 1.0, "m")
    float_flag(args, "surface_radius", 0.0, 1e6, "m", low_open=True)
    float_flag(args, "surface_tilt", -1.5, 1.5, "rad")
    float_flag(args, "theta0", -1.5, 1.5, "rad")
    # the tip centre's start distance from the surface: finite and at most 2 m here; z0 <= 0 is refused by the
    # scenario, whose sentence says why (the tip centre would start inside the surface)
    float_flag(args, "z0", -2.0, 2.0, "m")
    for flag in ("kv", "kp", "ki"):
        float_flag(args, flag, 0.0, 1e6)
    float_flag(args, "knowledge", -1e3, 1e3)
    float_flag(args, "normal_prior_bound", 0.0, 1.5, "rad")
    float_flag(args, "f_n", -1e3, 1e3, "N")
    float_flag(args, "f_t", -1e3, 1e3, "N")
    float_flag(args, "sensor_noise", 0.0, 1e3, "N")
    float_flag(args, "sensor_bias", -1e3, 1e3, "N")
    float_flag(args, "sensor_cutoff", 0.0, 1e6, "Hz", low_open=True)
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed < 2**63:
        raise ParameterError("--seed", seed, "an integer in [0, 2**63)")


def robot_changes(args) -> dict:
    """Scenario fields from --robot, --urdf, --tip-frame, --tip-axis (checked, nothing loaded)."""
    from ..robot.robots import parse_tip_axis, robot_spec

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


def scenario_from_args(args):
    """The named scenario with every flag of ``softtip run`` applied (checked; nothing is loaded)."""
    from ..sim.scenario import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise ParameterError("--scenario", args.scenario, f"one of {sorted(SCENARIOS)}")
    sc = SCENARIOS[args.scenario]
    ch = robot_changes(args)
    if args.duration is not None:
        ch["duration"] = args.duration
    if args.dt is not None:
        ch["dt"] = args.dt
    for flag, key in (("young_modulus", "tip.young_modulus"), ("radius", "tip.radius"), ("friction", "tip.friction"),
                      ("law", "tip.law"), ("kv", "gains.kv"), ("ki", None), ("kp", None),
                      ("knowledge", "mifrenn.knowledge"), ("normal_prior_bound", "mifrenn.normal_prior_bound"),
                      ("f_n", "setpoints.f_n"), ("f_t", "setpoints.f_t"),
                      ("surface_height", "surface_height"), ("surface_tilt", "surface_tilt"),
                      ("surface", "surface_shape"), ("surface_radius", "surface_radius"),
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
    if getattr(args, "surface_inside", False):
        ch["surface_inside"] = True
    for flag, key in (("surface_file", "surface_file"), ("surface_position", "surface_position"),
                      ("surface_rpy", "surface_rpy"), ("surface_scale", "surface_scale"),
                      ("surface_spacing", "surface_spacing"), ("surface_z_scale", "surface_z_scale")):
        val = getattr(args, flag, None)
        if val is not None:
            ch[key] = tuple(val) if isinstance(val, list) else val
    shape = ch.get("surface_shape", sc.surface_shape)
    if shape == "plane":
        for flag, key in (("--surface-radius", "surface_radius"), ("--surface-inside", "surface_inside")):
            if key in ch:
                raise ParameterError(flag, ch[key], "a curved surface: add --surface sphere or --surface cylinder")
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
    log_every = getattr(args, "log_every", None)
    steps = int(round(sc.duration / sc.dt)) + 1
    if log_every is not None and log_every > 1 and -(-steps // log_every) < min(MIN_KEPT, steps):
        # the summary (touched, pressed, settling) is read from the kept samples: with a handful of them a
        # touchdown between two is not seen, and the run would report "never touched"
        raise ParameterError("--log-every", log_every, f"at most {max(1, steps // MIN_KEPT)} for {steps} samples "
                             f"(keep at least {MIN_KEPT}: the summary is measured on the kept samples)")
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        sc = sc.with_(x0=sc.x0 + rng.uniform(-0.01, 0.01), theta_p0=sc.theta_p0 + rng.uniform(-0.05, 0.05))
    return sc


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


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


def add_scenario_flags(p) -> None:
    """The scenario, plant, sensor and controller flags of ``softtip run``."""
    from ..control.factory import CONTROLLERS
    from ..sim.scenario import SCENARIOS
    from ..sim.simulate import INTEGRATORS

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
    g.add_argument("--surface", choices=("plane", "sphere", "cylinder", "mesh", "heightmap"),
                   help="the surface's shape (default: the "
                   "scenario's, a plane for most): a sphere or a cylinder (along y: a circle in the arm's plane) "
                   "touching the tip at the start where the plane would (docs/model.md, curved surfaces); a mesh "
                   "or a height map from --surface-file")
    g.add_argument("--surface-file", metavar="PATH", help="--surface mesh: a closed mesh (.stl .obj .ply .glb .gltf "
                   ".off); --surface heightmap: a .npy of heights [m] or a 16-bit .png")
    g.add_argument("--surface-position", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="where the mesh's origin goes [m] (a height map: its origin x0 y0 z0; default 0 0 0)")
    g.add_argument("--surface-rpy", type=float, nargs=3, metavar=("R", "P", "Y"),
                   help="the mesh's roll, pitch, yaw [rad] (default 0 0 0)")
    g.add_argument("--surface-scale", type=float, metavar="S", help="the mesh's scale (default 1: metres)")
    g.add_argument("--surface-spacing", type=float, nargs=2, metavar=("DX", "DY"),
                   help="the height map's grid spacing [m]")
    g.add_argument("--surface-z-scale", type=float, metavar="M", help="a PNG height map's metres a count")
    g.add_argument("--surface-radius", type=float, metavar="M",
                   help="its radius [m] (default 0.05; more than the tip's)")
    g.add_argument("--surface-inside", action="store_true", help="the tip inside it: a bowl or a pipe (concave)")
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
    g.add_argument("--normal-prior-bound", type=float, metavar="RAD",
                   help="the learners (mifrenn, adaptive, force-velocity): the largest error of the assumed surface "
                        "normal you expect [rad] (default 1.2: nothing known; docs/mifrenn.md §9)")
    g.add_argument("--f-n", type=float, metavar="N", help="desired normal force [N] (default 1)")
    g.add_argument("--f-t", type=float, metavar="N", help="desired tangent force [N] (default 0.3)")


def scenario_listing() -> str:
    """The scenario library, one wrapped line each, for ``--help``."""
    import textwrap

    from ..sim.scenario import SCENARIOS

    lines = ["scenarios (--scenario NAME):"]
    for name, sc in SCENARIOS.items():
        lines += textwrap.wrap(sc.description, 100, initial_indent=f"  {name:<10s}  ", subsequent_indent=" " * 14)
    return "\n".join(lines) + "\n\n"
