"""Robots by name: the shipped arm and example-robot-data's arms, each with its tip frame and tip axis.

A soft-tip rollout needs three things from a robot besides its URDF: the frame at the
hemisphere's centre (``tip_frame``), the axis of that frame that points from the robot into
the tip (``tip_axis``, link 3's role in the paper) and, optionally, a seed configuration for
the inverse kinematics (``home``). :data:`ROBOTS` holds them for the robots we tried;
:func:`load_robot` loads one; :func:`parse_tip_axis` reads ``x``, ``-z`` or ``"ax ay az"``.
docs/robots.md tells how to run your own URDF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..exceptions import ParameterError, SofttipError
from .model import Arm, load_arm
from .resources import example_robot_urdf

__all__ = ["RobotSpec", "ROBOTS", "DEFAULT_ROBOT", "load_robot", "parse_tip_axis", "robot_table"]


@dataclass(frozen=True)
class RobotSpec:
    """A robot the CLI knows by name.

    Attributes:
        name: The name on the command line.
        description: example-robot-data's ``robots/<description>`` folder (``None``: the shipped arm).
        urdf: The file in its ``urdf/`` folder.
        tip_frame: Frame at the tip centre O4.
        tip_axis: Tip axis in the tip frame [-].
        home: Seed configuration of the IK (``None``: the neutral one).
        title: A human name.
        note: What to know before running it (shown by ``softtip robots``).

    """

    name: str
    description: str | None
    urdf: str
    tip_frame: str
    tip_axis: tuple[float, float, float]
    home: tuple[float, ...] | None = None
    title: str = ""
    note: str = ""


_UR_HOME = (0.3, -1.7, 1.9, -1.77, -math.pi / 2, 0.0)  # tool0's z axis points down
_PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4, 0.02, 0.02)

ROBOTS: dict[str, RobotSpec] = {s.name: s for s in (
    RobotSpec("arm3", None, "softtip_arm3.urdf", "tip", (1.0, 0.0, 0.0), title="the shipped planar 3-DoF arm"),
    RobotSpec("ur3", "ur_description", "ur3_robot.urdf", "tool0", (0.0, 0.0, 1.0), _UR_HOME, "Universal Robots UR3"),
    RobotSpec("ur5", "ur_description", "ur5_robot.urdf", "tool0", (0.0, 0.0, 1.0), _UR_HOME, "Universal Robots UR5"),
    RobotSpec("ur10", "ur_description", "ur10_robot.urdf", "tool0", (0.0, 0.0, 1.0), _UR_HOME,
              "Universal Robots UR10"),
    RobotSpec("panda", "panda_description", "panda.urdf", "panda_hand_tcp", (0.0, 0.0, 1.0), _PANDA_READY,
              "Franka Emika Panda (its two finger joints included)"),
    RobotSpec("xarm7", "xarm_description", "xarm7.urdf", "link_eef", (0.0, 0.0, 1.0), title="UFactory xArm 7"),
    RobotSpec("z1", "z1_description", "z1.urdf", "link06", (1.0, 0.0, 0.0), title="Unitree Z1",
              note="its x0 = 0.55 m is out of reach at theta_p0: the plane goes under the tip"),
    RobotSpec("so100", "so_arm_description", "so100.urdf", "gripper", (0.0, 0.0, 1.0), title="SO-100 arm"),
    RobotSpec("so101", "so_arm_description", "so101.urdf", "gripper_link", (0.0, 0.0, 1.0), title="SO-101 arm"),
)}
DEFAULT_ROBOT = "arm3"

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def parse_tip_axis(text) -> tuple[float, float, float]:
    """``x``, ``y``, ``z``, ``-x`` … or three numbers ``"ax ay az"`` (commas allowed) as a unit 3-vector.

    Any direction is accepted, whatever the size of its components (``"1e308 1e308 0"`` is
    (0.7071, 0.7071, 0)); a zero, infinite or NaN component list is refused.

    Raises:
        ParameterError: Anything else, or a zero vector.

    """
    if not isinstance(text, str):
        vec = np.asarray(text, float)
    else:
        t = text.strip().lower()
        sign = -1.0 if t.startswith("-") and t[1:] in _AXES else 1.0
        if t.lstrip("+-") in _AXES and len(t) <= 2:
            vec = sign * np.array(_AXES[t.lstrip("+-")])
        else:
            try:
                vec = np.array([float(c) for c in t.replace(",", " ").split()])
            except ValueError:
                vec = np.zeros(0)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or not np.any(vec):
        raise ParameterError("--tip-axis", text, "x, y, z, -x, -y, -z or three finite numbers 'ax ay az' "
                             "(not all zero)")
    # scaled by the largest component first: |(1e308, 1e308, 0)| overflows to inf (the axis would be 0),
    # and |(1e-200, 0, 0)| underflows to 0
    vec = vec / np.max(np.abs(vec))
    vec = vec / np.linalg.norm(vec) + 0.0  # + 0.0: no -0 components ("-z" is (0, 0, -1), printed so)
    return (float(vec[0]), float(vec[1]), float(vec[2]))


def robot_spec(name: str) -> RobotSpec:
    """The :class:`RobotSpec` called ``name`` (``ParameterError`` listing the names otherwise)."""
    if name not in ROBOTS:
        raise ParameterError("--robot", name, f"one of {', '.join(ROBOTS)} (softtip robots lists those that load)")
    return ROBOTS[name]


def robot_urdf(spec: RobotSpec):
    """Path of the robot's URDF."""
    if spec.description is None:
        from .resources import shipped_urdf_path

        return shipped_urdf_path()
    return example_robot_urdf(spec.description, spec.urdf)


def load_robot(name: str | None = None, *, urdf=None, tip_frame: str | None = None) -> tuple[Arm, RobotSpec]:
    """Load a robot by name, or a URDF file with its tip frame; returns the arm and its spec.

    Args:
        name: A key of :data:`ROBOTS` (default: the shipped arm); ignored when ``urdf`` is given.
        urdf: A URDF file of your own.
        tip_frame: The tip frame (default: the robot's; ``"tip"`` for a file of your own).

    """
    if urdf is not None:
        frame = tip_frame or "tip"
        arm = load_arm(urdf, tip_frame=frame)
        spec = RobotSpec(arm.summary.robot_name or "urdf", None, str(urdf), frame, (1.0, 0.0, 0.0),
                         title=f"{arm.summary.robot_name or 'robot'} from {urdf}")
        return arm, spec
    spec = robot_spec(DEFAULT_ROBOT if name is None else name)  # "" is a name, not the default: refused
    frame = tip_frame or spec.tip_frame
    try:
        arm = load_arm(robot_urdf(spec), tip_frame=frame)
    except ValueError as e:
        if isinstance(e, SofttipError):
            raise
        # Pinocchio refuses ambiguous frame names (two frames of that name, e.g. z1's gripperStator)
        raise ParameterError("--tip-frame", frame, f"a frame name that is unique in {spec.urdf} ({e})") from None
    if tip_frame is not None and tip_frame != spec.tip_frame:
        from dataclasses import replace

        spec = replace(spec, tip_frame=tip_frame)
    return arm, spec


def robot_table() -> list[tuple[str, str, str, str, str]]:
    """(name, tip frame, tip axis, dof, status) for every robot in :data:`ROBOTS`.

    The status is ``ok`` when the robot loads and the IK puts its tip on a plane at θp0 = 0.3 rad,
    else why not.
    """
    rows = []
    for spec in ROBOTS.values():
        axis = " ".join(f"{c:g}" for c in spec.tip_axis)
        try:
            arm, _ = load_robot(spec.name)
        except SofttipError as e:
            rows.append((spec.name, spec.tip_frame, axis, "-", f"does not load: {e}"))
            continue
        from .ik import place_tip

        try:  # and its tip reaches a plane at the paper's start angle
            place_tip(arm, spec.tip_axis, theta_p=0.3, distance=0.015, reach_x=0.55, q_seed=spec.home)
        except SofttipError as e:
            rows.append((spec.name, spec.tip_frame, axis, str(arm.nv), f"loads, but {e}"))
            continue
        rows.append((spec.name, spec.tip_frame, axis, str(arm.nv), "ok"))
    return rows
