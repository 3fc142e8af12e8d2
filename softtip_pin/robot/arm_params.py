r"""The shipped planar 3-DoF soft-tip arm, generated from one parameter set.

The arm moves in the world x–z plane. Joint angles are measured from +x towards
+z, so every revolute axis is :math:`-\hat y` (a positive rotation about
:math:`+\hat y` would turn +x towards −z). Link *i* is a uniform cylinder of
length :math:`l_i` along its local x axis, its centre of mass at :math:`l_i/2`.
A fixed joint puts the frame ``tip`` at the hemisphere centre
:math:`O_4 = (D_x, D_z)`, at the end of link 3; the tip's visual is a sphere of
radius *r*.

``urdf/softtip_arm3.urdf`` is :func:`arm_urdf_string` of :data:`DEFAULT_ARM`,
and a test holds the committed file to the generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .._validate import check_range
from ..exceptions import ParameterError

__all__ = ["ArmParams", "DEFAULT_ARM", "arm_urdf_string", "write_arm_urdf"]


@dataclass(frozen=True)
class ArmParams:
    r"""Geometry and inertia of the planar 3-link arm.

    Inertias follow from a uniform solid cylinder of radius ``link_radius``:
    :math:`I_{yy} = m(3\rho^2 + l^2)/12` about the centre of mass.
    """

    l1: float = 0.4  # [m] link 1 length
    l2: float = 0.3  # [m] link 2 length
    l3: float = 0.2  # [m] link 3 length, from joint 3 to the tip centre O4
    m1: float = 1.0  # [kg] link 1 mass
    m2: float = 0.6  # [kg] link 2 mass
    m3: float = 0.3  # [kg] link 3 mass (the tip's mass included)
    link_radius: float = 0.02  # [m] radius of the cylinders (inertia and drawing)
    tip_radius: float = 0.015  # [m] radius r of the soft hemispherical tip (drawn, and simulated: prepare)
    joint_limit: float = math.pi  # [rad] symmetric joint limit |q_i| <= joint_limit
    effort_limit: float = 50.0  # [N·m] declared actuator limit (not enforced by the plant)
    name: str = "arm3"  # the shipped arm has one name: softtip robots, run_scenario, Rollout, URDF

    def __post_init__(self) -> None:
        for f in ("l1", "l2", "l3"):
            check_range(f, getattr(self, f), 1e-3, 10.0, unit="m")
        for f in ("m1", "m2", "m3"):
            check_range(f, getattr(self, f), 1e-4, 1e3, low_open=True, unit="kg")
        check_range("link_radius", self.link_radius, 1e-4, 1.0, low_open=True, unit="m")
        check_range("tip_radius", self.tip_radius, 1e-4, 1.0, low_open=True, unit="m")
        check_range("joint_limit", self.joint_limit, 0.0, 2 * math.pi, low_open=True, unit="rad")
        check_range("effort_limit", self.effort_limit, 0.0, 1e6, low_open=True, unit="N·m")
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ParameterError("name", self.name, "letters, digits, '_' or '-'")

    @property
    def lengths(self) -> np.ndarray:
        """Link lengths ``[l1, l2, l3]`` [m]."""
        return np.array([self.l1, self.l2, self.l3])

    @property
    def masses(self) -> np.ndarray:
        """Link masses ``[m1, m2, m3]`` [kg]."""
        return np.array([self.m1, self.m2, self.m3])

    def link_inertia(self, i: int) -> np.ndarray:
        """Rotational inertia of link ``i`` (0-based) about its centre of mass [kg·m²]."""
        m, length, rho = self.masses[i], self.lengths[i], self.link_radius
        ixx = 0.5 * m * rho**2
        iyy = m * (3 * rho**2 + length**2) / 12.0
        return np.diag([ixx, iyy, iyy])

    @classmethod
    def field_units(cls) -> dict[str, str]:
        """Unit of each numeric field, for ``--help`` texts."""
        units = {"l1": "m", "l2": "m", "l3": "m", "m1": "kg", "m2": "kg", "m3": "kg",
                 "link_radius": "m", "tip_radius": "m", "joint_limit": "rad", "effort_limit": "N·m"}
        return {f.name: units[f.name] for f in fields(cls) if f.name in units}


DEFAULT_ARM = ArmParams()
"""The arm shipped as ``urdf/softtip_arm3.urdf``."""


def _tf(xyz=(0.0, 0.0, 0.0), pitch: float = 0.0) -> np.ndarray:
    c, s = math.cos(pitch), math.sin(pitch)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[:3, 3] = xyz
    return T


def _link_collisions(name: str, i: int, length: float, rho: float) -> list:
    """Link ``i``'s collision geometry (the links' check against the surface, docs/scene.md).

    The link's cylinder, and its joint's hub (the drawn sphere of 1.3ρ) from the elbow on. Link 1 starts at
    the face of the base box (2ρ from the shoulder) and has no hub: the shoulder sits in the base, which is
    mounted in the table (the paper's plane runs through the shoulder's axis), so what is inside the base is
    the mount, not a contact. The base has no collision geometry (the mount is never checked).
    """
    import yourdfpy as y

    start = min(2.0 * rho, 0.5 * length) if i == 0 else 0.0
    out = [y.Collision(name=f"{name}_collision", origin=_tf(((start + length) / 2, 0, 0), math.pi / 2),
                       geometry=y.Geometry(cylinder=y.Cylinder(radius=rho, length=length - start)))]
    if i > 0:
        out.append(y.Collision(name=f"{name}_joint_collision", origin=_tf((0, 0, 0)),
                               geometry=y.Geometry(sphere=y.Sphere(radius=1.3 * rho))))
    return out


def arm_urdf_string(params: ArmParams = DEFAULT_ARM) -> str:
    """The URDF of the arm described by ``params``, built with yourdfpy."""
    import yourdfpy as y

    grey = y.Material(name="grey", color=y.Color(rgba=np.array([0.55, 0.57, 0.6, 1.0])))
    blue = y.Material(name="blue", color=y.Color(rgba=np.array([0.2, 0.4, 0.8, 1.0])))
    silicone = y.Material(name="silicone", color=y.Color(rgba=np.array([0.95, 0.55, 0.2, 1.0])))
    rho = params.link_radius
    links = [
        y.Link(
            name="base",
            visuals=[y.Visual(name="base_visual", origin=_tf((0, 0, 0)),
                              geometry=y.Geometry(box=y.Box(size=np.array([4 * rho, 4 * rho, 4 * rho]))),
                              material=grey)],
        )
    ]
    joints = []
    parent = "base"
    offset = 0.0
    for i in range(3):
        length, m = float(params.lengths[i]), float(params.masses[i])
        name = f"link{i + 1}"
        links.append(
            y.Link(
                name=name,
                inertial=y.Inertial(origin=_tf((length / 2, 0, 0)), mass=m, inertia=params.link_inertia(i)),
                collisions=_link_collisions(name, i, length, rho),
                visuals=[
                    y.Visual(name=f"{name}_visual", origin=_tf((length / 2, 0, 0), math.pi / 2),
                             geometry=y.Geometry(cylinder=y.Cylinder(radius=rho, length=length)),
                             material=blue),
                    y.Visual(name=f"{name}_joint_visual", origin=_tf((0, 0, 0)),
                             geometry=y.Geometry(sphere=y.Sphere(radius=1.3 * rho)), material=grey),
                ],
            )
        )
        joints.append(
            y.Joint(
                name=f"joint{i + 1}", type="revolute", parent=parent, child=name,
                origin=_tf((offset, 0, 0)), axis=np.array([0.0, -1.0, 0.0]),
                limit=y.Limit(effort=params.effort_limit, velocity=20.0,
                              lower=-params.joint_limit, upper=params.joint_limit),
            )
        )
        parent, offset = name, length
    links.append(
        y.Link(
            name="tip",
            visuals=[y.Visual(name="tip_visual", origin=_tf((0, 0, 0)),
                              geometry=y.Geometry(sphere=y.Sphere(radius=params.tip_radius)),
                              material=silicone)],
        )
    )
    joints.append(y.Joint(name="tip_joint", type="fixed", parent="link3", child="tip",
                          origin=_tf((params.l3, 0, 0))))
    robot = y.Robot(name=params.name, links=links, joints=joints, materials=[grey, blue, silicone])
    urdf = y.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    from lxml import etree

    raw = urdf.write_xml_string()
    tree = etree.fromstring(raw if isinstance(raw, bytes) else raw.encode("utf-8"))
    tree.insert(0, etree.Comment(
        f" Generated by softtip_pin.robot.arm_params from {params!r}; "
        "regenerate with `softtip urdf`, do not edit by hand. "
    ))
    etree.indent(tree, space="  ")
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8").decode("utf-8") + "\n"


def write_arm_urdf(path: str | Path, params: ArmParams = DEFAULT_ARM) -> Path:
    """Write the arm's URDF to ``path`` atomically and return the path."""
    from .._io import atomic_write_text

    return atomic_write_text(Path(path), arm_urdf_string(params))
