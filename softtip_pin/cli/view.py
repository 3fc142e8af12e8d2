"""``softtip view``: replay a run (or a robot's start pose) on a local Meshcat server."""

from __future__ import annotations

from ..exceptions import ParameterError, SofttipError
from .flags import HelpFormatter, add_robot_flags, robot_changes
from .output import load_rollout


def _cmd_view(args) -> int:
    import softtip_viz as sv

    if args.seconds is not None and not args.seconds > 0:  # nan too
        raise ParameterError("--seconds", args.seconds, "a positive number of seconds (default: until Ctrl-C)")
    robot_flags = robot_changes(args)
    if args.path is not None and robot_flags:
        raise SofttipError("give a run folder or --robot/--urdf, not both (a run knows its robot)")
    if args.path is None:
        if not robot_flags:
            raise SofttipError("give a run folder (softtip run writes one) or --robot NAME / --urdf FILE to see "
                               "a robot's start pose on the plane")
        from ..sim.scenario import PAPER, run_scenario

        # the start pose the IK finds, held for a moment by the damping controller
        sc, arm, _ = PAPER.with_(duration=0.05, **robot_flags).prepared()
        from ..robot.mesh_paths import check_viewer_meshes

        check_viewer_meshes(arm)  # before the simulation: the page's meshes and all they name
        r = run_scenario(sc, "damping", arm=arm)
    else:
        r, _ = load_rollout(args.path)
        from softtip_viz.scene import check_meshes

        check_meshes(r)
    sv.serve(r, seconds=args.seconds)
    return 0


def add_command(sub) -> None:
    """Register ``softtip view``."""
    p = sub.add_parser("view", help="replay a run in the browser (live Meshcat server on 127.0.0.1)",
                       description="Serve a Meshcat replay of a run on 127.0.0.1, print its URL, and run until "
                       "Ctrl-C (or --seconds); the server process is stopped on exit.",
                       epilog="""examples:
  softtip view results/paper_mifrenn        replay a run; open the printed URL (Ctrl-C stops it)
  softtip view --robot panda --seconds 60   a robot's start pose on the plane, for a minute
  softtip run --view                        simulate, then replay at once
""", formatter_class=HelpFormatter)
    p.add_argument("path", nargs="?", help="a folder written by softtip run, or a rollout.npz (its robot is "
                   "in it); without one, --robot/--urdf shows that robot's start pose on the plane")
    p.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    add_robot_flags(p)
    p.set_defaults(func=_cmd_view)
