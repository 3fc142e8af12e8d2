"""Validation of robot descriptions before any third-party parser sees them.

URDFs come from the internet. Pinocchio's parser (urdfdom + tinyxml2) accepts a
negative mass and prints its errors straight to the terminal from C++; yourdfpy
silently retries with a recovering parser. So we read the file ourselves with a
locked-down lxml parser (no DTD, no entities, no network, no recovery) and check
what the dynamics need, one plain sentence per fault:

* the file exists, is a regular file and is at most :data:`MAX_URDF_BYTES`;
* no ``<!DOCTYPE`` / ``<!ENTITY`` (external entities and entity bombs live there);
* well-formed XML whose root is ``<robot>``;
* unique link and joint names, parents and children that exist, one root link,
  a tree (no link with two parents, no cycle);
* no floating or planar joint (fixed-base chains only), at least one actuated joint,
  non-zero joint axes;
* every number written in the grammar urdfdom reads (:data:`NUMBER`): plain decimals with an
  optional exponent. Python's ``float`` also takes ``1_0``, ``0x1p-1``, ``infinity`` and a
  trailing space, which urdfdom reads as 0 or drops: a validator that used ``float`` said
  "OK, 30 kg" for a robot Pinocchio loaded with 0 kg;
* every number finite; every ``<inertial>`` with a positive mass and a symmetric
  positive-definite inertia whose principal moments satisfy the triangle inequality;
* ``<mimic>`` joints are recorded: Pinocchio makes them independent joints, so
  :func:`~softtip_pin.load_arm` refuses one between the root and the tip frame, and
  ``check-urdf`` names the others (a gripper's fingers);
* mesh files only as ``package://`` or paths relative to the URDF: no absolute path, no
  ``..``, no network scheme (the viewer would otherwise open /dev/zero or files elsewhere);
* at most :data:`MAX_JOINTS` joints.

The result, :class:`URDFSummary`, is what ``softtip check-urdf`` prints.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import read_regular_file
from ..exceptions import URDFError

__all__ = ["MAX_URDF_BYTES", "URDFSummary", "JointInfo", "LinkInfo", "validate_urdf", "read_urdf_text", "NUMBER"]

MAX_URDF_BYTES = 20 * 1024 * 1024
"""Largest URDF file accepted [bytes]; larger files are refused before parsing."""

MAX_JOINTS = 1000
"""Most joints accepted: a robot description, not a stress test."""

_ACTUATED = {"revolute", "continuous", "prismatic"}
_KNOWN_TYPES = _ACTUATED | {"fixed", "floating", "planar"}
_DTD = re.compile(rb"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)

NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""One number as urdfdom reads it (``std::istringstream`` in the classic locale, whole token).

Measured against Pinocchio 4.1's urdfdom: ``1e1``, ``+1``, ``.5``, ``5.``, ``00012`` and a
leading space read as Python reads them; ``1_0``, ``0x1p-1``, ``infinity``, ``nan``, ``1,5``,
``1d0`` and a trailing space are read as 0 (the element is dropped with a message on stderr).
"""
_LEADING_SPACE = " \t\n\r"


@dataclass(frozen=True)
class JointInfo:
    """One joint of a validated URDF."""

    name: str
    type: str
    parent: str
    child: str
    mimic: str | None = None  # the joint a <mimic> joint copies; Pinocchio makes it independent



@dataclass(frozen=True)
class LinkInfo:
    """One link of a validated URDF; ``mass`` is 0 for links without ``<inertial>``.

    ``com`` and ``inertia`` (row-major 3×3 about the centre of mass, in the link frame) are what
    the validator read, so the loader can compare them with what Pinocchio loaded.
    """

    name: str
    mass: float  # [kg]
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] in the link frame
    inertia: tuple[float, ...] = (0.0,) * 9  # [kg·m²] about the centre of mass, link-frame axes
    # [m] radius of a <sphere> visual centred at the link's origin (on the tip link: the soft tip's radius,
    # which softtip_pin.sim.prepare carries to the simulation); None: there is none
    sphere_radius: float | None = None


@dataclass(frozen=True)
class URDFSummary:
    """What a validated URDF holds."""

    path: str
    robot_name: str
    root_link: str
    links: tuple[LinkInfo, ...]
    joints: tuple[JointInfo, ...]

    @property
    def actuated_joints(self) -> tuple[JointInfo, ...]:
        """Joints that carry a degree of freedom, in file order."""
        return tuple(j for j in self.joints if j.type in _ACTUATED)

    @property
    def mimic_joints(self) -> tuple[JointInfo, ...]:
        """Joints with a ``<mimic>`` element (each becomes an independent joint in Pinocchio)."""
        return tuple(j for j in self.joints if j.mimic is not None)

    @property
    def point_masses(self) -> tuple[LinkInfo, ...]:
        """Links with a mass and no rotational inertia (all six entries 0): point masses, which Pinocchio takes."""
        return tuple(lk for lk in self.links if lk.mass > 0.0 and not any(lk.inertia))

    def chain_to(self, frame: str) -> tuple[JointInfo, ...]:
        """The joints from the root link to ``frame`` (a link, or a joint's child link)."""
        by_child = {j.child: j for j in self.joints}
        link = next((j.child for j in self.joints if j.name == frame), frame)
        out = []
        while link in by_child:
            j = by_child[link]
            out.append(j)
            link = j.parent
        return tuple(reversed(out))

    @property
    def total_mass(self) -> float:
        """Sum of the link masses [kg]."""
        return float(sum(link.mass for link in self.links))

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Link and joint names: the frames Pinocchio will create."""
        return tuple(link.name for link in self.links) + tuple(j.name for j in self.joints)


def read_urdf_text(path: str | Path) -> str:
    """Read a URDF file as text after the size and DTD checks; raise URDFError.

    FIFOs, devices and files of /proc or /sys are refused before anything is read (they block).
    """
    p = Path(path)
    data = read_regular_file(p, MAX_URDF_BYTES, lambda fault: URDFError(str(p), fault),
                             "the path of a .urdf file", " for a robot description")
    return _check_bytes(str(p), data)


def _check_bytes(where: str, data: bytes) -> str:
    if _DTD.search(data):
        raise URDFError(
            where,
            "contains a <!DOCTYPE> or <!ENTITY> declaration, which is refused "
            "(external entities and entity expansion are a security risk); remove it.",
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise URDFError(where, f"is not UTF-8 text (byte {e.start}); save it as UTF-8.") from None


def _number(token: str) -> float:
    """``float(token)`` if urdfdom reads ``token`` the same way, else raise ValueError.

    ``inf`` and ``nan`` spellings come back as non-finite floats, for the caller's "not finite".
    """
    if NUMBER.fullmatch(token) is None:
        if token.strip().lower().lstrip("+-") in ("inf", "infinity", "nan"):
            return float(token)
        raise ValueError(token)
    return float(token)


def _floats(where: str, elem, attr: str, n: int, default: str) -> np.ndarray:
    raw = elem.get(attr, default)
    parts = raw.split(" ")  # urdfdom splits on spaces only; empty pieces are skipped
    try:
        vals = np.array([_number(s) for s in parts if s], dtype=float)
    except ValueError:
        raise URDFError(
            where, f"<{elem.tag}> line {elem.sourceline}: {attr}=\"{_shown(raw)}\" is not a list of numbers "
            "in plain decimal notation (urdfdom reads 1_0, hex floats and 'inf' as 0)."
        ) from None
    if vals.size != n:
        raise URDFError(
            where, f"<{elem.tag}> line {elem.sourceline}: {attr}=\"{raw}\" needs {n} numbers."
        )
    if not np.all(np.isfinite(vals)):
        raise URDFError(
            where, f"<{elem.tag}> line {elem.sourceline}: {attr}=\"{raw}\" has a non-finite number."
        )
    return vals


def _float(where: str, elem, attr: str, default: str | None = None) -> float:
    raw = elem.get(attr, default)
    if raw is None:
        raise URDFError(where, f"<{elem.tag}> line {elem.sourceline}: attribute '{attr}' is missing.")
    try:
        x = _number(raw.lstrip(_LEADING_SPACE))
    except ValueError:
        raise URDFError(
            where, f"<{elem.tag}> line {elem.sourceline}: {attr}=\"{_shown(raw)}\" is not a number in plain "
            "decimal notation (urdfdom reads 1_0, hex floats, 'inf' and a trailing space as 0)."
        ) from None
    if not math.isfinite(x):
        raise URDFError(where, f"<{elem.tag}> line {elem.sourceline}: {attr}=\"{raw}\" is not finite.")
    return x


def _shown(raw: str, limit: int = 40) -> str:
    """An attribute value for a message: control characters escaped, at most ``limit`` characters."""
    out = raw.encode("unicode_escape").decode("ascii") if not raw.isprintable() else raw
    return out if len(out) <= limit else out[:limit] + "…"


def validate_urdf(text: str, where: str = "<string>") -> URDFSummary:
    """Check a URDF document and return its summary, or raise :class:`URDFError`.

    Args:
        text: The URDF XML.
        where: The file name used in messages.

    """
    from lxml import etree  # lxml>=6.1: the recovering parser of older releases resolves entities

    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    _check_bytes(where, data)
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
        huge_tree=False, recover=False, remove_comments=True,
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        line = getattr(e, "lineno", "?")
        raise URDFError(where, f"is not well-formed XML (line {line}: {e.msg}).") from None
    if root.tag != "robot":
        raise URDFError(where, f"the root element is <{root.tag}>, expected <robot>.")
    robot_name = root.get("name", "")

    links: dict[str, float] = {}
    inertials: dict[str, tuple] = {}
    spheres: dict[str, float | None] = {}
    for le in root.findall("link"):
        name = le.get("name")
        if not name:
            raise URDFError(where, f"<link> line {le.sourceline} has no name.")
        if name in links:
            raise URDFError(where, f"link '{name}' is defined twice (line {le.sourceline}).")
        links[name], inertials[name] = _check_inertial(where, name, le)
        spheres[name] = _centred_sphere(where, le)
    if not links:
        raise URDFError(where, "has no <link>; a robot needs at least one link.")

    joints: list[JointInfo] = []
    seen: set[str] = set()
    parent_of: dict[str, str] = {}
    for je in root.findall("joint"):
        name = je.get("name")
        jtype = je.get("type")
        if not name:
            raise URDFError(where, f"<joint> line {je.sourceline} has no name.")
        if name in seen:
            raise URDFError(where, f"joint '{name}' is defined twice (line {je.sourceline}).")
        seen.add(name)
        if jtype not in _KNOWN_TYPES:
            raise URDFError(where, f"joint '{name}' has unknown type '{jtype}'.")
        if jtype in ("floating", "planar"):
            raise URDFError(
                where,
                f"joint '{name}' is {jtype}: only fixed-base robots are supported; "
                "fix the base (make it a fixed joint) or remove it.",
            )
        mimic = je.find("mimic")
        mimics = mimic.get("joint", "?") if mimic is not None else None
        pe, ce = je.find("parent"), je.find("child")
        if pe is None or ce is None or not pe.get("link") or not ce.get("link"):
            raise URDFError(where, f"joint '{name}' needs <parent link=…> and <child link=…>.")
        parent, child = pe.get("link"), ce.get("link")
        for role, ln in (("parent", parent), ("child", child)):
            if ln not in links:
                raise URDFError(where, f"joint '{name}' names {role} link '{ln}', which is not defined.")
        if child in parent_of:
            raise URDFError(
                where, f"link '{child}' has two parents ('{parent_of[child]}' and '{parent}'): "
                "the kinematics must be a tree."
            )
        parent_of[child] = parent
        origin = je.find("origin")
        if origin is not None:
            _floats(where, origin, "xyz", 3, "0 0 0")
            _floats(where, origin, "rpy", 3, "0 0 0")
        if jtype in _ACTUATED:
            ax = je.find("axis")
            axis = _floats(where, ax, "xyz", 3, "1 0 0") if ax is not None else np.array([1.0, 0, 0])
            if np.linalg.norm(axis) < 1e-12:
                raise URDFError(where, f"joint '{name}' has a zero axis; give a non-zero xyz.")
            lim = je.find("limit")
            if lim is not None:
                for attr in ("lower", "upper", "effort", "velocity"):
                    if lim.get(attr) is not None:
                        _float(where, lim, attr)
            elif jtype in ("revolute", "prismatic"):
                raise URDFError(where, f"{jtype} joint '{name}' needs a <limit> element.")
        joints.append(JointInfo(name, jtype, parent, child, mimics))

    if len(joints) > MAX_JOINTS:
        raise URDFError(where, f"has {len(joints)} joints, more than the {MAX_JOINTS} accepted.")
    for me in root.iter("mesh"):
        _check_mesh(where, me)
    roots = [ln for ln in links if ln not in parent_of]
    if len(roots) != 1:
        if not roots:
            raise URDFError(where, "every link has a parent: the joints form a cycle.")
        raise URDFError(
            where, f"has {len(roots)} root links ({', '.join(roots[:10])}): connect them into one tree."
        )
    # A tree with one root and one parent per link can still hide a cycle detached
    # from the root; walking up from every link finds it.
    for start in links:
        hops, ln = 0, start
        while ln in parent_of:
            ln = parent_of[ln]
            hops += 1
            if hops > len(links):
                raise URDFError(where, f"the joints form a cycle through link '{start}'.")
    if not any(j.type in _ACTUATED for j in joints):
        raise URDFError(
            where, "has no actuated joint (revolute, continuous or prismatic): nothing to control."
        )
    if sum(links.values()) <= 0.0:
        raise URDFError(where, "no link has a mass: the dynamics would be singular.")
    return URDFSummary(
        path=where,
        robot_name=robot_name,
        root_link=roots[0],
        links=tuple(LinkInfo(n, m, *inertials[n], sphere_radius=spheres[n]) for n, m in links.items()),
        joints=tuple(joints),
    )


def _check_mesh(where: str, me) -> None:
    """Mesh files: ``package://`` or a path relative to the URDF, never absolute, never out through ``..``.

    A hostile file could otherwise point the viewer at /dev/zero or at files outside the robot's folder.
    """
    name = (me.get("filename") or "").strip()
    if not name:
        raise URDFError(where, f"<mesh> line {me.sourceline} has no filename.")
    path = name
    if name.startswith("package://"):
        path = name[len("package://"):]
    elif "://" in name:
        scheme = name.split("://", 1)[0]
        if scheme != "file":
            raise URDFError(where, f"<mesh> line {me.sourceline}: '{name}' uses the '{scheme}://' scheme; only "
                            "package:// and relative paths are accepted (nothing is fetched from a network).")
        path = name[len("file://"):]
        if path.startswith("/"):
            raise URDFError(where, f"<mesh> line {me.sourceline}: absolute mesh path '{name}' refused; make it "
                            "relative to the URDF or use package://.")
    if path.startswith("/") or path.startswith("\\"):
        raise URDFError(where, f"<mesh> line {me.sourceline}: absolute mesh path '{name}' refused; make it "
                        "relative to the URDF or use package://.")
    if ".." in re.split(r"[/\\]", path):
        raise URDFError(where, f"<mesh> line {me.sourceline}: mesh path '{name}' climbs out with '..'; refused.")
    if me.get("scale") is not None:
        _floats(where, me, "scale", 3, "1 1 1")


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


_NO_INERTIA = ((0.0, 0.0, 0.0), (0.0,) * 9)


def _centred_sphere(where: str, le) -> float | None:
    """The radius [m] of the link's first ``<visual>`` sphere centred at the link's origin, if any."""
    for ve in le.findall("visual"):
        sphere = ve.find("geometry/sphere")
        if sphere is None:
            continue
        origin = ve.find("origin")
        xyz = _floats(where, origin, "xyz", 3, "0 0 0") if origin is not None else np.zeros(3)
        radius = _float(where, sphere, "radius")
        if np.all(np.abs(xyz) <= 1e-9) and math.isfinite(radius) and radius > 0.0:
            return float(radius)
    return None


def _check_inertial(where: str, link: str, le) -> tuple[float, tuple]:
    """The link's mass [kg] and (centre of mass, inertia about it in link axes), checked."""
    ie = le.find("inertial")
    if ie is None:
        return 0.0, _NO_INERTIA
    me = ie.find("mass")
    if me is None:
        raise URDFError(where, f"link '{link}': <inertial> has no <mass>.")
    m = _float(where, me, "value")
    if m < 0.0:
        raise URDFError(where, f"link '{link}' has mass {m:g} kg; a mass must be positive.")
    origin = ie.find("origin")
    com, rpy = np.zeros(3), np.zeros(3)
    if origin is not None:
        com = _floats(where, origin, "xyz", 3, "0 0 0")
        rpy = _floats(where, origin, "rpy", 3, "0 0 0")
    ine = ie.find("inertia")
    if ine is None:
        raise URDFError(where, f"link '{link}': <inertial> has no <inertia>.")
    v = {k: _float(where, ine, k, "0") for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    inertia = np.array(
        [[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]]
    )
    if m == 0.0:
        # The massless-frame idiom (mass 0, inertia 0, as UR's ee_link) is a frame, not a body.
        if np.any(inertia != 0.0):
            raise URDFError(
                where, f"link '{link}' has mass 0 kg but a non-zero inertia; give it a positive "
                "mass, or remove its <inertial> if it is a massless frame."
            )
        return 0.0, _NO_INERTIA
    if not np.any(inertia):
        # A mass with no rotational inertia is a point mass (talos' force-torque sensor links, issue 25):
        # Pinocchio takes it; check-urdf names it in a note. A negative or indefinite inertia stays refused.
        return m, (tuple(float(x) for x in com), (0.0,) * 9)
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] < -1e-12 * max(1.0, float(np.abs(eig).max())) or eig[-1] <= 0.0:
        raise URDFError(
            where, f"link '{link}' has an inertia that is not positive semi-definite "
            f"(eigenvalues {np.array2string(eig, precision=3)} kg·m²); a point mass has all six entries 0."
        )
    # A rigid body's principal moments obey I1 + I2 >= I3 (each is a sum of two of the three
    # second moments of the mass distribution); the tolerance admits thin rods and plates.
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-6):
        raise URDFError(
            where, f"link '{link}' has principal moments {np.array2string(eig, precision=4)} kg·m² that break "
            "the triangle inequality (I1 + I2 >= I3): no rigid body has them; check the inertia."
        )
    R = _rpy_matrix(rpy)
    return m, (tuple(float(x) for x in com), tuple(float(x) for x in (R @ inertia @ R.T).ravel()))
