"""``softtip urdf``: write a variant of the shipped 3-DoF arm's URDF."""

from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_urdf(args: argparse.Namespace) -> int:
    from dataclasses import fields

    from ..robot.arm_params import DEFAULT_ARM, ArmParams, write_arm_urdf

    values = {f.name: getattr(args, f.name) for f in fields(ArmParams) if getattr(args, f.name, None) is not None}
    params = ArmParams(**{**{f.name: getattr(DEFAULT_ARM, f.name) for f in fields(ArmParams)}, **values})
    out = Path(args.out)
    write_arm_urdf(out, params)
    print(f"wrote {out}  ({params})")
    return 0


def add_command(sub) -> None:
    """Register ``softtip urdf``."""
    p = sub.add_parser("urdf", help="write a variant of the 3-DoF arm's URDF",
                       description="Write the planar 3-DoF soft-tip arm with other parameters. "
                       "Unspecified parameters keep the shipped arm's values.")
    from ..robot.arm_params import ArmParams

    units = ArmParams.field_units()
    for name, unit in units.items():
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, metavar="X",
                       help=f"[{unit}] (default {getattr(ArmParams(), name):g})")
    p.add_argument("--name", default=None, help="robot name in the file")
    p.add_argument("--out", required=True, metavar="FILE", help="where to write the URDF")
    p.set_defaults(func=_cmd_urdf)
