"""The ``softtip`` command: one entry point, one sub-command per job.

Errors the user can fix print one line, ``softtip: error: …``, and exit with 2;
an interrupted run exits with 130. No traceback reaches the terminal unless
``SOFTTIP_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ._table import table as _table
from .exceptions import SofttipError

EPILOG = """\
examples:
  softtip run                           the paper scenario, MiFRENN controller -> results/paper_mifrenn
  softtip run --controller oracle       the known-Jacobian best case -> results/paper_oracle
  softtip compare results/paper_mifrenn results/paper_oracle
  softtip view results/paper_mifrenn    replay in the browser (Ctrl-C to stop)
  softtip info                          the shipped arm's model summary
  softtip check-urdf my_robot.urdf --tip-frame tool0
  softtip urdf --l1 0.5 --tip-radius 0.02 --out my_arm.urdf
"""


def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    from .model import load_arm

    arm = load_arm(args.urdf, tip_frame=args.tip_frame)
    q0 = arm.neutral()
    print(f"model      {arm.summary.robot_name or '(unnamed)'}  ({arm.urdf_path})")
    print(f"dof        nq={arm.nq}  nv={arm.nv}")
    print(f"tip frame  {arm.tip_frame}  at q=0: {np.array2string(arm.tip_position(q0), precision=4)} m")
    print(f"mass       {arm.total_mass:.4g} kg in all\n")
    rows = []
    urdf_type = {j.name: j.type for j in arm.summary.joints}
    for i, name in enumerate(arm.joint_names, start=1):
        j = arm.model.joints[i]
        lo, hi = arm.model.lowerPositionLimit[j.idx_q], arm.model.upperPositionLimit[j.idx_q]
        child_mass = arm.model.inertias[i].mass
        rows.append((name, urdf_type.get(name, j.shortname()), f"[{lo:+.3g}, {hi:+.3g}]", f"{child_mass:.4g}"))
    print(_table(rows, ("joint", "type", "limits", "body mass [kg]")))
    g = arm.gravity(q0)
    print(f"\ngravity torque at q=0 [N·m]: {np.array2string(g, precision=4)}")
    return 0


def _cmd_check_urdf(args: argparse.Namespace) -> int:
    from .model import load_arm

    arm = load_arm(args.path, tip_frame=args.tip_frame)
    s = arm.summary
    print(f"OK  {args.path}: robot '{s.robot_name}', root link '{s.root_link}'")
    rows = [(j.name, j.type, j.parent, j.child) for j in s.joints]
    print(_table(rows, ("joint", "type", "parent", "child")))
    print()
    print(_table([(lk.name, f"{lk.mass:.4g}") for lk in s.links], ("link", "mass [kg]")))
    print(f"\nactuated joints: {len(s.actuated_joints)} (nv={arm.nv}); tip frame: '{arm.tip_frame}'; "
          f"total mass: {s.total_mass:.4g} kg")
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
    p.add_argument("--tip-frame", default="tip", metavar="NAME", help="frame at the tip centre (default: tip)")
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


def main(argv: list[str] | None = None) -> int:
    """Run the ``softtip`` command; return its exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SofttipError as e:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(f"softtip: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("softtip: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        if os.environ.get("SOFTTIP_DEBUG"):
            raise
        print(f"softtip: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
