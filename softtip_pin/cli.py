"""The ``softtip`` command: one entry point, one sub-command per job.

Errors the user can fix print one line, ``softtip: error: …``, and exit with 2;
an interrupted run exits with 130 (Ctrl-C) or 143 (SIGTERM). No traceback reaches the
terminal unless ``SOFTTIP_DEBUG=1`` is set.

Everything printed that came from a file (link, joint and robot names, paths, messages) goes
through :func:`shown`: control characters escaped, at most :data:`MAX_NAME` characters, so a
name cannot forge lines or flood the terminal. A terminal that cannot encode a character
(``LANG=C`` with ASCII, Latin-1) gets a backslash escape instead of a UnicodeEncodeError.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from ._signals import Terminated, _on_sigterm, was_terminated  # noqa: F401 - re-exported
from ._table import MAX_MESSAGE, MAX_NAME, shown  # noqa: F401 - re-exported
from ._table import table as _table
from .exceptions import SofttipError

EPILOG = """\
examples:
  softtip run                           the paper scenario, MiFRENN controller -> results/paper_mifrenn
  softtip run --controller oracle       the known-Jacobian best case -> results/paper_oracle
  softtip compare results/paper_mifrenn results/paper_oracle
  softtip view results/paper_mifrenn    replay in the browser (Ctrl-C to stop)
  softtip info                          the shipped arm's model summary
  softtip robots                        the robots known by name (softtip run --robot ur5)
  softtip check-urdf my_robot.urdf --tip-frame tool0
  softtip urdf --l1 0.5 --tip-radius 0.02 --out my_arm.urdf
"""


def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    from .robots import load_robot

    if args.urdf is not None and args.robot is not None:
        raise SofttipError("give a URDF file or --robot NAME, not both")
    arm, spec = load_robot(args.robot, urdf=args.urdf, tip_frame=args.tip_frame)
    q0 = arm.neutral()
    print(f"model      {shown(arm.summary.robot_name) or '(unnamed)'}  ({shown(arm.urdf_path, 400)})")
    print(f"dof        nq={arm.nq}  nv={arm.nv}")
    print(f"tip frame  {shown(arm.tip_frame)}  at q=0: {np.array2string(arm.tip_position(q0), precision=4)} m")
    if args.urdf is None:
        print(f"tip axis   {' '.join(f'{c:g}' for c in spec.tip_axis)} (in the tip frame; softtip run --tip-axis)")
    print(f"mass       {arm.total_mass:.4g} kg in all\n")
    rows = []
    urdf_type = {j.name: j.type for j in arm.summary.joints}
    for i, name in enumerate(arm.joint_names, start=1):
        j = arm.model.joints[i]
        lo, hi = arm.model.lowerPositionLimit[j.idx_q], arm.model.upperPositionLimit[j.idx_q]
        child_mass = arm.model.inertias[i].mass
        # a continuous joint is stored as (cos, sin): Pinocchio's "limits" are the bounds of those, ±1
        limits = "continuous (no limits)" if j.nq == 2 and j.nv == 1 else f"[{lo:+.3g}, {hi:+.3g}]"
        rows.append((name, urdf_type.get(name, j.shortname()), limits, f"{child_mass:.4g}"))
    print(_table(rows, ("joint", "type", "limits", "body mass [kg]")))
    g = arm.gravity(q0)
    print(f"\ngravity torque at q=0 [N·m]: {np.array2string(g, precision=4)}")
    return 0


def _cmd_check_urdf(args: argparse.Namespace) -> int:
    from .model import load_arm

    arm = load_arm(args.path, tip_frame=args.tip_frame)
    s = arm.summary
    print(f"OK  {shown(args.path, 400)}: robot '{shown(s.robot_name)}', root link '{shown(s.root_link)}'")
    rows = [(j.name, j.type, j.parent, j.child) for j in s.joints]
    print(_table(rows, ("joint", "type", "parent", "child")))
    print()
    print(_table([(lk.name, f"{lk.mass:.4g}") for lk in s.links], ("link", "mass [kg]")))
    print(f"\nactuated joints: {len(s.actuated_joints)} (nv={arm.nv}); tip frame: '{shown(arm.tip_frame)}'; "
          f"total mass: {s.total_mass:.4g} kg")
    off_chain = s.mimic_joints  # load_arm refused any on the chain to the tip
    if off_chain:
        names = ", ".join(f"'{shown(j.name)}' (copies '{shown(j.mimic)}')" for j in off_chain[:10])
        print(f"note: <mimic> joints {names} are independent joints in Pinocchio's model (none is on the "
              "chain to the tip frame)")
    return 0


def _cmd_urdf(args: argparse.Namespace) -> int:
    from dataclasses import fields

    from .arm_params import DEFAULT_ARM, ArmParams, write_arm_urdf

    values = {f.name: getattr(args, f.name) for f in fields(ArmParams) if getattr(args, f.name, None) is not None}
    params = ArmParams(**{**{f.name: getattr(DEFAULT_ARM, f.name) for f in fields(ArmParams)}, **values})
    out = Path(args.out)
    write_arm_urdf(out, params)
    print(f"wrote {out}  ({params})")
    return 0


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, with where to look for help."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"softtip: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``softtip`` command."""
    from . import __version__
    from .arm_params import ArmParams

    parser = _Parser(
        prog="softtip",
        description="Simulate and control a robot whose end-effector is a soft hemispherical fingertip "
        "pressing on a rigid surface (Pinocchio dynamics, MiFRENN force control, Meshcat replay).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"softtip-pin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("info", help="print the model summary of the shipped arm or a URDF",
                       description="Print a URDF's model summary: joints, limits, masses, tip frame.")
    p.add_argument("urdf", nargs="?", default=None, help="a URDF file (default: the shipped 3-DoF arm)")
    p.add_argument("--robot", metavar="NAME", help="a robot by name instead (softtip robots lists them)")
    p.add_argument("--tip-frame", default=None, metavar="NAME", help="frame at the tip centre (default: the "
                   "robot's; tip for a URDF file)")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("check-urdf", help="validate a URDF and summarise it",
                       description="Validate a URDF (hostile content, structure, masses, inertias, tip frame) "
                       "and print its summary; exits 2 with one line naming the fault otherwise.")
    p.add_argument("path", help="the URDF file to check")
    p.add_argument("--tip-frame", default="tip", metavar="NAME", help="frame that must exist (default: tip)")
    p.set_defaults(func=_cmd_check_urdf)

    p = sub.add_parser("urdf", help="write a variant of the 3-DoF arm's URDF",
                       description="Write the planar 3-DoF soft-tip arm with other parameters. "
                       "Unspecified parameters keep the shipped arm's values.")
    units = ArmParams.field_units()
    for name, unit in units.items():
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, metavar="X",
                       help=f"[{unit}] (default {getattr(ArmParams(), name):g})")
    p.add_argument("--name", default=None, help="robot name in the file")
    p.add_argument("--out", required=True, metavar="FILE", help="where to write the URDF")
    p.set_defaults(func=_cmd_urdf)

    _add_later_commands(sub)
    return parser


def _add_later_commands(sub) -> None:
    """Sub-commands that need the simulator and the viewer (registered by :mod:`softtip_pin.cli_run`)."""
    try:
        from .cli_run import add_commands
    except ImportError:  # pragma: no cover - during bootstrap only
        return
    add_commands(sub)


def _tolerant_streams() -> None:
    """A terminal that cannot encode a character gets a backslash escape instead of a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass


def _error_line(message: object) -> str:
    return f"softtip: error: {shown(message, MAX_MESSAGE)}"


def main(argv: list[str] | None = None) -> int:
    """Run the ``softtip`` command; return its exit status."""
    import threading

    _tolerant_streams()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args.func(args) or 0)
    except SofttipError as e:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(_error_line(e), file=sys.stderr)
        return 2
    except Terminated:
        print("softtip: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("softtip: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(_error_line(f"{e.strerror or e}: {e.filename or ''}".rstrip(": ")), file=sys.stderr)
        return 2
    except MemoryError:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(_error_line("out of memory; choose a shorter --duration, a larger --dt or a smaller model"),
              file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - the last net: a bug still ends in one line, not a traceback
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(_error_line(f"internal error ({type(e).__name__}: {e}); run with SOFTTIP_DEBUG=1 for the traceback "
                          "and report it"), file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
