"""``softtip check-urdf``: validate an untrusted URDF and summarise it."""

from __future__ import annotations

import argparse

from ._table import shown
from ._table import table as _table
from .flags import HelpFormatter


def _cmd_check_urdf(args: argparse.Namespace) -> int:
    from ..robot.mesh_paths import check_viewer_meshes
    from ..robot.model import load_arm

    arm = load_arm(args.path, tip_frame=args.tip_frame)
    check_viewer_meshes(arm)  # what softtip run's page would read: every mesh and every file it names
    s = arm.summary
    print(f"OK  {shown(args.path, 400)}: robot '{shown(s.robot_name)}', root link '{shown(s.root_link)}'")
    rows = [(j.name, j.type, j.parent, j.child) for j in s.joints]
    print(_table(rows, ("joint", "type", "parent", "child")))
    print()
    print(_table([(lk.name, f"{lk.mass:.4g}") for lk in s.links], ("link", "mass [kg]")))
    print(f"\nactuated joints: {len(s.actuated_joints)} (nv={arm.nv}); tip frame: '{shown(arm.tip_frame)}'; "
          f"total mass: {s.total_mass:.4g} kg")
    if s.point_masses:
        names = ", ".join(f"'{shown(lk.name)}' ({lk.mass:.4g} kg)" for lk in s.point_masses[:10])
        print(f"note: links {names} have a mass and no rotational inertia: point masses (accepted)")
    off_chain = s.mimic_joints  # load_arm refused any on the chain to the tip
    if off_chain:
        names = ", ".join(f"'{shown(j.name)}' (copies '{shown(j.mimic)}')" for j in off_chain[:10])
        print(f"note: <mimic> joints {names} are independent joints in Pinocchio's model (none is on the "
              "chain to the tip frame)")
    return 0


def add_command(sub) -> None:
    """Register ``softtip check-urdf``."""
    p = sub.add_parser("check-urdf", help="validate a URDF and summarise it",
                       description="Validate a URDF (hostile content, structure, masses, inertias, tip frame) "
                       "and print its summary; exits 2 with one line naming the fault otherwise.",
                       epilog="""examples:
  softtip check-urdf my_robot.urdf --tip-frame tool0   before softtip run --urdf my_robot.urdf --tip-frame tool0
  softtip check-urdf my_arm.urdf                       a file written by softtip urdf (its tip frame is 'tip')
""", formatter_class=HelpFormatter)
    p.add_argument("path", help="the URDF file to check")
    p.add_argument("--tip-frame", default="tip", metavar="NAME", help="frame that must exist (default: tip)")
    p.set_defaults(func=_cmd_check_urdf)
