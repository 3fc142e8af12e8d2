"""The robot's collision geometry: Pinocchio's GeometryModel of every link, and which links are "the tip".

:func:`collision_geometry` builds it for an :class:`~softtip_pin.robot.model.Arm` (docs/scene.md):

* each link's ``<collision>`` elements; a link that has none is given its ``<visual>`` elements instead
  (the shipped arm has no collision elements: its cylinders, joint spheres and base box are used as drawn);
* every mesh goes through :mod:`softtip_pin.robot.mesh_paths` first (resolved inside the robot's folders,
  checked like the viewer's, at most :data:`~softtip_pin.robot.mesh_paths.MAX_TOTAL_MESH_BYTES` in all), and
  Pinocchio is handed the URDF with those checked absolute paths (``package_dirs=[]``): it opens only the
  files checked here;
* **the tip** is the tip frame's own link and every link fixed below it (a chain of fixed joints from the tip
  frame): their geometry is the soft tip, which touches by design, and is never checked. The tip frame's
  parent link (the shipped arm's link 3, UR5's ``wrist_3_link``, Panda's hand and fingers) is checked: a rigid
  flange or finger that reaches the surface is an event.
* **the mount** is every link fixed to the world (the root link and what is fixed to it: no joint moves it):
  it is where the robot stands, so whether the surface runs through it is the set-up's, not the motion's,
  and it is not checked either. (The shipped arm's table runs through its shoulder's axis: its link 1's
  collision cylinder starts at the base box's face, :func:`~softtip_pin.robot.arm_params.arm_urdf_string`.)
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import URDFError

__all__ = ["CollisionGeometry", "collision_geometry", "collision_urdf_text", "tip_frames"]


def collision_urdf_text(urdf_path, package_dirs=()) -> str:
    """The URDF for the links' check: collision geometry (a link's visual where it has none), meshes checked.

    Every ``<visual>`` is removed after being copied (origin and geometry) into a ``<collision>`` of a link
    that has none; every mesh is replaced by its checked absolute path (:func:`~.mesh_paths.resolve_mesh`,
    :func:`~.mesh_paths.check_mesh_file`), the bytes added up against ``MAX_TOTAL_MESH_BYTES``.
    """
    from lxml import etree

    from .mesh_paths import _locked_parser, check_mesh_elements, mesh_roots
    from .urdf_check import read_urdf_text

    root = etree.fromstring(read_urdf_text(urdf_path).encode("utf-8"), _locked_parser())
    for link in root.iter("link"):
        visuals = link.findall("visual")
        if link.find("collision") is None:
            for vis in visuals:
                coll = etree.SubElement(link, "collision")
                if vis.get("name"):
                    coll.set("name", vis.get("name"))
                for child in vis:
                    if child.tag in ("origin", "geometry"):
                        coll.append(copy.deepcopy(child))
        for vis in visuals:
            link.remove(vis)
    check_mesh_elements(root, urdf_path, package_dirs, mesh_roots(urdf_path, package_dirs),
                        "; simplify them, or run without the link check", "collision meshes")
    return etree.tostring(root, encoding="unicode")


def tip_frames(model, tip_frame_id: int) -> set[int]:
    """The frames of "the tip": the tip frame and every frame fixed below it (same joint, parent chain through it)."""
    joint = model.frames[tip_frame_id].parentJoint
    out = set()
    for fid, _frame in enumerate(model.frames):
        f, seen = fid, 0
        while model.frames[f].parentJoint == joint and seen <= len(model.frames):
            if f == tip_frame_id:
                out.add(fid)
                break
            parent = model.frames[f].parentFrame
            if parent == f:
                break
            f, seen = parent, seen + 1
    return out


@dataclass
class CollisionGeometry:
    """The links' collision objects of an arm (:func:`collision_geometry`).

    Attributes:
        model: Pinocchio's ``GeometryModel`` (every object, the tip's included).
        checked: Indices of the objects checked against the surface (all but the tip's).
        links: The link (frame) name of each object.
        tip_links: The links that are "the tip" (never checked).
        mount_links: The links fixed to the world (never checked).

    """

    model: object
    checked: list[int]
    links: list[str]
    tip_links: list[str] = field(default_factory=list)
    mount_links: list[str] = field(default_factory=list)

    @property
    def checked_links(self) -> list[str]:
        """The names of the links checked, each once, in the model's order."""
        return list(dict.fromkeys(self.links[i] for i in self.checked))


def collision_geometry(arm) -> CollisionGeometry:
    """The collision geometry of ``arm``'s links (module docstring): Pinocchio's GeometryModel, the tip excluded."""
    import pinocchio as pin

    text = collision_urdf_text(arm.urdf_path, arm.package_dirs)
    try:
        gm = pin.buildGeomFromUrdfString(arm.model, text, pin.GeometryType.COLLISION, package_dirs=[])
    except (ValueError, RuntimeError) as e:
        raise URDFError(arm.urdf_path, f"Pinocchio could not build its collision geometry ({str(e)[:300]}).") from e
    tip = tip_frames(arm.model, arm.tip_frame_id)
    links = [arm.model.frames[o.parentFrame].name for o in gm.geometryObjects]
    checked = [i for i, o in enumerate(gm.geometryObjects) if o.parentFrame not in tip and o.parentJoint != 0]
    tip_links = sorted({links[i] for i, o in enumerate(gm.geometryObjects) if o.parentFrame in tip} |
                       {arm.model.frames[f].name for f in tip if arm.model.frames[f].type == pin.FrameType.BODY})
    mount = sorted({f.name for f in arm.model.frames if f.parentJoint == 0 and f.type == pin.FrameType.BODY
                    and f.name != "universe"})
    return CollisionGeometry(gm, checked, links, tip_links, mount)


def support_points(geometry, rim: int = 64) -> tuple[np.ndarray, np.ndarray]:
    r"""``(points (m, 3), radii (m,))`` in the geometry's own frame: the shape is the convex hull of the balls.

    A box: its 8 corners (radius 0); a sphere: its centre (its radius); a capsule: its two end centres (its
    radius); a cylinder: ``rim`` points on each end circle (so a concave φ's maximum over it is found to
    :math:`r(1-\cos(\pi/\text{rim}))`, 0.12 % of its radius at 64); a mesh or a convex: its vertices; anything
    else: the corners of its local bounding box (conservative: it may report a touch that is not).
    Where φ is concave (a plane, a bowl, a pipe) the deepest point of a convex hull of balls is at one of them.
    """
    import coal

    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide, float)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) * h
        return corners, np.zeros(8)
    if isinstance(geometry, coal.Sphere):
        return np.zeros((1, 3)), np.array([float(geometry.radius)])
    if isinstance(geometry, coal.Capsule):
        h = float(geometry.halfLength)
        return np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), np.full(2, float(geometry.radius))
    if isinstance(geometry, coal.Cylinder):
        h, r = float(geometry.halfLength), float(geometry.radius)
        a = 2.0 * np.pi * np.arange(rim) / rim
        ring = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(rim)], axis=1)
        pts = np.concatenate([ring + [0.0, 0.0, -h], ring + [0.0, 0.0, h]])
        return pts, np.zeros(len(pts))
    if hasattr(geometry, "vertices") and getattr(geometry, "num_vertices", 0):
        pts = np.array(geometry.vertices(), float).reshape(-1, 3)
        return pts, np.zeros(len(pts))
    if hasattr(geometry, "points") and callable(geometry.points):
        pts = np.array(geometry.points(), float).reshape(-1, 3)
        return pts, np.zeros(len(pts))
    geometry.computeLocalAABB()
    box = geometry.aabb_local
    lo, hi = np.asarray(box.min_, float), np.asarray(box.max_, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return corners, np.zeros(8)
