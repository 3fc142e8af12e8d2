"""``softtip info``: the model summary of a robot or a URDF (joints, limits, masses, tip frame)."""

from __future__ import annotations

import argparse

from ..exceptions import SofttipError
from ._table import shown
from ._table import table as _table
from .flags import HelpFormatter


def _cmd_info(args: argparse.Namespace) -> int:
    import numpy as np

    from ..exceptions import FrameNotFoundError
    from ..robot.robots import load_robot

    if args.urdf is not None and args.robot is not None:
        raise SofttipError("give a URDF file or --robot NAME, not both")
    no_tip = None
    try:
        arm, spec = load_robot(args.robot, urdf=args.urdf, tip_frame=args.tip_frame)
    except FrameNotFoundError:
        if args.urdf is None or args.tip_frame is not None:
            raise
        # a URDF without a frame called "tip": the model is printed all the same, from its root link
        from ..robot.model import load_arm
        from ..robot.urdf_check import read_urdf_text, validate_urdf

        root = validate_urdf(read_urdf_text(args.urdf), str(args.urdf)).root_link
        arm, spec = load_arm(args.urdf, tip_frame=root), None
        no_tip = root
    q0 = arm.neutral()
    print(f"model      {shown(arm.summary.robot_name) or '(unnamed)'}  ({shown(arm.urdf_path, 400)})")
    print(f"dof        nq={arm.nq}  nv={arm.nv}")
    if no_tip is not None:
        leaves = [lk.name for lk in arm.summary.links if lk.name not in {j.parent for j in arm.summary.joints}]
        print(f"tip frame  none: the file has no frame 'tip'; for softtip run give --tip-frame NAME (its end "
              f"links: {shown(', '.join(leaves[:8]), 200)})")
    else:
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


def add_command(sub) -> None:
    """Register ``softtip info``."""
    p = sub.add_parser("info", help="print the model summary of the shipped arm or a URDF",
                       description="Print a URDF's model summary: joints, limits, masses, tip frame.",
                       epilog="""examples:
  softtip info                              the shipped 3-DoF arm
  softtip info --robot ur5                  a robot by name (softtip robots lists them)
  softtip info my_arm.urdf                  your URDF: the model, with or without a frame called 'tip'
  softtip info my_arm.urdf --tip-frame tool0   and where that frame is at q = 0
""", formatter_class=HelpFormatter)
    p.add_argument("urdf", nargs="?", default=None, help="a URDF file (default: the shipped 3-DoF arm)")
    p.add_argument("--robot", metavar="NAME", help="a robot by name instead (softtip robots lists them)")
    p.add_argument("--tip-frame", default=None, metavar="NAME", help="frame at the tip centre (default: the "
                   "robot's; tip for a URDF file)")
    p.set_defaults(func=_cmd_info)
