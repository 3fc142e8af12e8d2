"""``softtip urdf``: write a variant of the shipped 3-DoF arm's URDF."""

from __future__ import annotations

import argparse
from pathlib import Path

from .flags import HelpFormatter


def _cmd_urdf(args: argparse.Namespace) -> int:
    from dataclasses import fields

    from ..robot.arm_params import DEFAULT_ARM, ArmParams, write_arm_urdf

    values = {f.name: getattr(args, f.name) for f in fields(ArmParams) if getattr(args, f.name, None) is not None}
    out = Path(args.out)
    # a variant is named after its file, as softtip run --urdf FILE and its folders call it (my_arm.urdf: my_arm)
    values.setdefault("name", out.stem or DEFAULT_ARM.name)
    params = ArmParams(**{**{f.name: getattr(DEFAULT_ARM, f.name) for f in fields(ArmParams)}, **values})
    write_arm_urdf(out, params)
    print(f"wrote {out}  ({params})")
    return 0


def add_command(sub) -> None:
    """Register ``softtip urdf``."""
    p = sub.add_parser("urdf", help="write a variant of the 3-DoF arm's URDF",
                       description="Write the planar 3-DoF soft-tip arm with other parameters. "
                       "Unspecified parameters keep the shipped arm's values. The tip radius is simulated too: "
                       "softtip run --urdf FILE gives the tip (and the controllers' nominal tip) that radius.",
                       epilog="""examples:
  softtip urdf --l1 0.5 --out my_arm.urdf          a longer first link
  softtip urdf --tip-radius 0.02 --out big_tip.urdf   a 20 mm soft tip
  softtip run --urdf big_tip.urdf                  then simulate it (tip frame 'tip', tip axis x; r = 20 mm)
  softtip info my_arm.urdf                         its joints, masses and limits
""", formatter_class=HelpFormatter)
    from ..robot.arm_params import ArmParams

    units = ArmParams.field_units()
    for name, unit in units.items():
        extra = (": the sphere drawn at the tip, and the simulated tip's radius (true and nominal) when softtip "
                 "run --urdf loads this file; run --radius overrides the true one" if name == "tip_radius" else "")
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, metavar="X",
                       help=f"[{unit}] (default {getattr(ArmParams(), name):g}){extra}")
    p.add_argument("--name", default=None, help="robot name in the file (default: the file's stem, as softtip run "
                   "--urdf FILE names it)")
    p.add_argument("--out", required=True, metavar="FILE", help="where to write the URDF")
    p.set_defaults(func=_cmd_urdf)
