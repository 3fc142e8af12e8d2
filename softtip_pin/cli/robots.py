"""``softtip robots``: the robots known by name that load here."""

from __future__ import annotations

from .flags import HelpFormatter
from .output import print_table


def _cmd_robots(args) -> int:
    from ..robot.robots import ROBOTS, robot_table

    rows = robot_table()
    ok = [(n, ROBOTS[n].title, d, f, a, ROBOTS[n].note) for n, f, a, d, st in rows if st == "ok"]
    print_table(ok, ("robot", "what", "joints", "tip frame", "tip axis", "note"))
    bad = [(n, st) for n, _f, _a, _d, st in rows if st != "ok"]
    if bad:
        print("\nknown but not loadable here:")
        for n, st in bad:
            print(f"  {n}: {st}")
    print("\nrun one: softtip run --robot NAME; your own: softtip run --urdf FILE --tip-frame NAME --tip-axis AXIS")
    return 0


def add_command(sub) -> None:
    """Register ``softtip robots``."""
    p = sub.add_parser("robots", help="list the robots softtip run --robot knows, with tip frame and axis",
                       description="List the robots known by name (the shipped arm and example-robot-data's arms) "
                       "that load here, each with its default tip frame and tip axis.",
                       epilog="""examples:
  softtip robots                           the list
  softtip run --robot panda                the paper scenario on one of them
  softtip run --robot ur5 --tip-axis -z    with another tip axis than the listed one
""", formatter_class=HelpFormatter)
    p.set_defaults(func=_cmd_robots)
