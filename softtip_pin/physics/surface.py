r"""The rigid surface the tip touches, behind one small interface: plane, sphere, cylinder (docs/model.md).

Every surface is a signed distance :math:`\varphi(x)` (positive in free space), its outward unit
normal :math:`n = \nabla\varphi` and its curvature :math:`H = \nabla^2\varphi`, evaluated wherever
the plant asks (at the tip centre O4), plus a tangent basis at a normal. The plant reads only:

* :meth:`Surface.phi` (x) → φ [m];
* :meth:`Surface.normal_at` (x) → n;
* :meth:`Surface.hessian` (x) → H [1/m] (3×3, symmetric, :math:`Hn = 0` since :math:`|\nabla\varphi| = 1`);
* :meth:`Surface.local` (x) → ``(φ, n, H)`` in one pass (``H`` is None on a plane: zero curvature);
* :meth:`Surface.tangents` (n) → ``(t1, t2, e)``: :math:`t_1 = e\times n/|e\times n|`, :math:`t_2 = n\times t_1`
  with :math:`e` the bend axis b (world +y for the planar x–z arm), so that on a plane the basis is
  the one it always was. Where b is (within 10⁻⁶) parallel to n — on a sphere, the two points whose
  normal is ±b — :math:`b\times n` vanishes and ``e`` falls back to the world axis least aligned with
  n: the basis turns there by a jump. The rolling rows span the same tangent plane in either basis,
  so rolling and Coulomb's bound on |T| do not notice; the logged split of T into ``f_t``/``f_t2``
  and a slip direction's coordinates do. For the planar arm on a shape centred in its plane (b ⟂ n
  there) it never happens.
* :attr:`Surface.kind`, :meth:`Surface.describe` → the kind and its parameters (meta, JSON, the scene).

The shapes, each in closed form (σ = +1 outside a convex shape, σ = −1 inside a bowl or a pipe):

=========== ================================== ======================== =====================================
shape       φ                                  n                        H
=========== ================================== ======================== =====================================
plane       :math:`n\cdot(x - s_0)`            constant                 0
sphere      :math:`\sigma(\rho - R)`, ρ = |x−c| :math:`\sigma(x-c)/\rho`  :math:`\sigma(I - nn^\top)/\rho`
cylinder    :math:`\sigma(\rho - R)`, ρ = |w|   :math:`\sigma w/\rho`     :math:`\sigma(I - aa^\top - nn^\top)/\rho`
=========== ================================== ======================== =====================================

with :math:`w = (x - c) - ((x - c)\cdot a)\,a` for a cylinder of axis a through c. The arithmetic is
written out scalar by scalar (no BLAS), in the order ``kernel/include/softtip/surface.hpp`` uses, so
the two backends agree to the bit on the same inputs.

A curved shape also carries a **reference tangent plane** (``point``, ``normal``): where its outward
normal is ``normal`` (world +z by default: the top of a sphere, the bottom of a bowl). That is the
plane a scenario places it against ("the tip touches it at the start, as on the plane"), and what
``Surface.n``/``s0``/``tilt`` mean for it; the plant never reads them for a curved shape.

A mesh or a height map (``Surface.mesh``, ``Surface.heightmap``) is the exact distance to its
triangles, in :mod:`softtip_pin.physics.mesh_surface` (coal's point query, the region's n and H),
with its kernel twin in ``kernel/include/softtip/mesh_surface.hpp``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .._validate import check_range
from ..exceptions import ParameterError

__all__ = ["Surface", "Sphere", "Cylinder", "SURFACE_KINDS", "PARALLEL_TOL", "RHO_MIN"]

SURFACE_KINDS = ("plane", "sphere", "cylinder", "mesh", "heightmap")
PARALLEL_TOL = 1e-6
"""|b × n| under which the tangent basis falls back from the bend axis to a world axis."""
CYLINDER_LENGTH = 20.0
"""[m] The length of the finite coal.Cylinder that stands for an infinite cylinder in the links' check
(centred on ``center``: 10 m each way, beyond any arm's reach)."""
_FROM_DATA: dict = {}
"""The builders of the surfaces from data (mesh, heightmap, description), filled in by
:mod:`softtip_pin.physics.mesh_surface` when the package is imported (it subclasses Surface: no cycle)."""
RHO_MIN = 1e-9
"""[m] Distance from a sphere's centre (a cylinder's axis) under which the normal is undefined; there
the reference normal is used (only reached far from any contact: the centre of a bowl, deep inside a ball)."""


MAX_COORDINATE = 1e7
"""[m] Largest |coordinate| of a curved shape's centre (|x − c|² of a farther one overflows: a sphere at
(1e308, 0, 0) ended in a ZeroDivisionError in ``tangents``)."""


def _vec3(name: str, value, *, unit: bool = False, bound: float | None = None) -> np.ndarray:
    try:
        v = np.asarray(value, float)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a finite 3-vector") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(name, value, "a finite 3-vector")
    if bound is not None and float(np.max(np.abs(v))) > bound:
        raise ParameterError(name, value, f"a 3-vector with |coordinates| <= {bound:g} [m]")
    if unit:
        scale = float(np.max(np.abs(v)))  # scaled first: the norm of (0, 1e308, 1e308) overflows to inf
        if not scale > 0.0:
            raise ParameterError(name, value, "a non-zero 3-vector")
        v = v / scale
        nv = float(np.linalg.norm(v))
        if nv * scale < 1e-9:
            raise ParameterError(name, value, "a non-zero 3-vector")
        v = v / nv
    return v


@dataclass(frozen=True)
class Surface:
    """A rigid plane through ``point`` with unit ``normal`` pointing into free space (the default shape).

    ``bend_axis`` signs θp (world +y for the planar x–z arm) and fixes the tangent basis:
    ``t1 = bend_axis × normal`` (+x for the flat plane) and ``t2 = normal × t1``.
    ``Surface.sphere(...)`` and ``Surface.cylinder(...)`` build the curved shapes (module docstring).
    """

    point: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)  # [-]
    bend_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)  # [-]
    t1: np.ndarray = field(init=False, repr=False, compare=False)
    t2: np.ndarray = field(init=False, repr=False, compare=False)

    kind: ClassVar[str] = "plane"
    curved: ClassVar[bool] = False

    def __post_init__(self) -> None:
        s0 = np.asarray(self.point, float)
        n = np.asarray(self.normal, float)
        b = np.asarray(self.bend_axis, float)
        for name, vec in (("point", s0), ("normal", n), ("bend_axis", b)):
            if vec.shape != (3,) or not np.all(np.isfinite(vec)):
                raise ParameterError(name, getattr(self, name), "a finite 3-vector")
        if np.linalg.norm(n) < 1e-9:
            raise ParameterError("normal", self.normal, "a non-zero 3-vector")
        n = n / np.linalg.norm(n)
        t1 = np.cross(b, n)
        if np.linalg.norm(t1) < 1e-6:
            raise ParameterError("bend_axis", self.bend_axis, "a vector not parallel to the normal")
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        object.__setattr__(self, "point", tuple(float(x) for x in s0))
        object.__setattr__(self, "normal", tuple(float(x) for x in n))
        object.__setattr__(self, "t1", t1)
        object.__setattr__(self, "t2", t2)
        t1.setflags(write=False)
        t2.setflags(write=False)

    # --- constructors ------------------------------------------------------------------------
    @classmethod
    def plane(cls, point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), bend_axis=(0.0, 1.0, 0.0)) -> Surface:
        """The plane through ``point`` [m] with outward ``normal``: ``Surface(point, normal, bend_axis)``."""
        return cls(point=tuple(point), normal=tuple(normal), bend_axis=tuple(bend_axis))

    @classmethod
    def planar(cls, height: float = 0.0, tilt: float = 0.0, pivot_x: float = 0.0) -> Surface:
        r"""The plane of the x–z arm through (``pivot_x``, 0, ``height``), rising along +x by ``tilt`` [rad].

        The normal is :math:`(-\\sin\\alpha, 0, \\cos\\alpha)`; |tilt| ≤ 1.2 rad. Heights [m].
        """
        h = check_range("height", height, -10.0, 10.0, unit="m")
        a = check_range("tilt", tilt, -1.2, 1.2, unit="rad")
        x = check_range("pivot_x", pivot_x, -10.0, 10.0, unit="m")
        return cls(point=(x, 0.0, h), normal=(-math.sin(a), 0.0, math.cos(a)))

    @staticmethod
    def sphere(center, radius: float, inside: bool = False, *, normal=(0.0, 0.0, 1.0),
               bend_axis=(0.0, 1.0, 0.0)) -> Sphere:
        """A sphere of ``radius`` [m] centred at ``center`` [m]; ``inside=True``: the tip is inside it (a bowl).

        ``normal``: where its reference tangent plane is (the outward normal there; default +z).
        """
        return Sphere(center=tuple(center), radius=radius, inside=inside, normal=tuple(normal),
                      bend_axis=tuple(bend_axis))

    @staticmethod
    def cylinder(center, axis, radius: float, inside: bool = False, *, normal=(0.0, 0.0, 1.0),
                 bend_axis=(0.0, 1.0, 0.0)) -> Cylinder:
        """An infinite circular cylinder of ``radius`` [m] about the line through ``center`` along ``axis``.

        ``inside=True``: the tip is inside it (a pipe). On the planar x–z arm a cylinder along y is a
        circle in the arm's plane. ``normal``: where its reference tangent plane is (projected
        perpendicular to the axis; default +z).
        """
        return Cylinder(center=tuple(center), axis=tuple(axis), radius=radius, inside=inside,
                        normal=tuple(normal), bend_axis=tuple(bend_axis))

    @staticmethod
    def mesh(path_or_trimesh, position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), scale: float = 1.0, **kw):
        """A closed triangle mesh (a file: STL, OBJ, PLY, glTF, OFF; or a ``trimesh.Trimesh``), the tip outside.

        Its vertices are scaled by ``scale``, turned by roll-pitch-yaw ``rpy`` [rad] and moved to ``position``
        [m] (the world frame). The exact distance to the triangles (:mod:`softtip_pin.physics.mesh_surface`).
        """
        return _FROM_DATA["mesh"](path_or_trimesh, position, rpy, scale, **kw)

    @staticmethod
    def heightmap(z, spacing=(1e-3, 1e-3), origin=(0.0, 0.0, 0.0), **kw):
        """A height map: ``z[i, j]`` [m] is the height at (x0 + i·dx, y0 + j·dy), the tip above it."""
        return _FROM_DATA["heightmap"](z, spacing, origin, **kw)

    # --- the interface the plant reads -----------------------------------------------------------
    def phi(self, x) -> float:
        """Signed distance of the point x from the surface [m] (positive in free space)."""
        n, s0 = self.normal, self.point
        return float(n[0] * (x[0] - s0[0]) + n[1] * (x[1] - s0[1]) + n[2] * (x[2] - s0[2]))

    def normal_at(self, x) -> np.ndarray:
        r"""The outward unit normal :math:`\nabla\varphi` at x."""
        return np.array(self.normal)

    def hessian(self, x) -> np.ndarray:
        r"""The curvature :math:`\nabla^2\varphi` at x [1/m] (3×3; zero on a plane)."""
        return np.zeros((3, 3))

    def local(self, x) -> tuple[float, np.ndarray, np.ndarray | None]:
        """``(φ, n, H)`` at x in one pass; ``H`` is None where the curvature is zero (a plane)."""
        return self.phi(x), self.normal_at(x), None

    def tangents(self, n) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""``(t1, t2, e)`` at the unit normal n: :math:`t_1 = e\times n/|e\times n|`, :math:`t_2 = n\times t_1`.

        ``e`` is the bend axis, or, where it is parallel to n (|b × n| < :data:`PARALLEL_TOL`), the world
        axis least aligned with n (module docstring). Written out (the kernel's ``tangent_basis``).
        """
        b = self.bend_axis
        n0, n1, n2 = float(n[0]), float(n[1]), float(n[2])
        e0, e1, e2 = float(b[0]), float(b[1]), float(b[2])
        m0, m1, m2 = e1 * n2 - e2 * n1, e2 * n0 - e0 * n2, e0 * n1 - e1 * n0
        mm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if mm < PARALLEL_TOL:
            a = (abs(n0), abs(n1), abs(n2))
            k = 0 if a[0] <= a[1] and a[0] <= a[2] else (1 if a[1] <= a[2] else 2)
            e0, e1, e2 = (1.0 if k == 0 else 0.0), (1.0 if k == 1 else 0.0), (1.0 if k == 2 else 0.0)
            m0, m1, m2 = e1 * n2 - e2 * n1, e2 * n0 - e0 * n2, e0 * n1 - e1 * n0
            mm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if not mm > 0.0:  # n is not a unit normal (0 or NaN): refuse rather than divide by zero
            raise ParameterError("surface normal", tuple(float(x) for x in n[:3]), "a finite unit 3-vector")
        t10, t11, t12 = m0 / mm, m1 / mm, m2 / mm
        t1 = np.array([t10, t11, t12])
        t2 = np.array([n1 * t12 - n2 * t11, n2 * t10 - n0 * t12, n0 * t11 - n1 * t10])
        return t1, t2, np.array([e0, e1, e2])

    def describe(self) -> dict:
        """The kind and its parameters (JSON-serialisable: the rollout's meta, the scene)."""
        return {"kind": self.kind, "point": list(self.point), "normal": list(self.normal),
                "bend_axis": list(self.bend_axis)}

    def collision_object(self):
        """``(coal geometry, pinocchio.SE3)``: the solid behind the surface, for the links' check, or None.

        The hook of :mod:`softtip_pin.physics.link_contacts` (docs/scene.md): a plane gives a
        ``coal.Halfspace``, a ball a ``coal.Sphere``, a cylinder a ``coal.Cylinder`` of
        :data:`CYLINDER_LENGTH`; a bowl or a pipe None (coal has no complement of a shape: their links are
        checked through φ at the links' support points). A new surface (a mesh) returns its own, e.g. a
        ``coal.BVHModelOBBRSS`` and its placement; where φ is concave the check never asks for it.
        """
        import coal
        import pinocchio as pin

        n = np.array(self.normal, float)
        return coal.Halfspace(n, float(n @ np.array(self.point, float))), pin.SE3.Identity()

    @staticmethod
    def from_description(d: dict) -> Surface:
        """The surface :meth:`describe` wrote (a rollout's ``meta["surface"]``; a plane when the kind is absent).

        Each field checked where it enters: a missing one named (not a KeyError), ``inside`` a real
        boolean (the string "false" made a bowl before).
        """
        if not isinstance(d, dict):
            raise ParameterError("surface", type(d).__name__, "a dict (Surface.describe()'s)")
        kind = d.get("kind", "plane")
        if kind in ("mesh", "heightmap"):
            return _FROM_DATA["description"](d)
        if kind not in SURFACE_KINDS:
            raise ParameterError("surface kind", kind, f"one of {SURFACE_KINDS}")
        need = {"sphere": ("center", "radius"), "cylinder": ("center", "axis", "radius")}.get(kind, ())
        for key in need:
            if key not in d:
                raise ParameterError(f"surface {key}", None, f"a {kind}'s {key} (a {kind} needs {', '.join(need)})")
        bend = _vec3("bend_axis", d.get("bend_axis", (0.0, 1.0, 0.0)))
        normal = _vec3("surface normal", d.get("normal", (0.0, 0.0, 1.0)))
        inside = d.get("inside", False)
        if not isinstance(inside, (bool, np.bool_)):
            raise ParameterError("surface inside", inside, "true or false (a JSON boolean, not a string)")
        if kind == "sphere":
            return Surface.sphere(_vec3("sphere center", d["center"]), d["radius"], bool(inside),
                                  normal=tuple(normal), bend_axis=tuple(bend))
        if kind == "cylinder":
            return Surface.cylinder(_vec3("cylinder center", d["center"]), _vec3("cylinder axis", d["axis"]),
                                    d["radius"], bool(inside), normal=tuple(normal), bend_axis=tuple(bend))
        return Surface(point=tuple(_vec3("surface point", d.get("point", (0.0, 0.0, 0.0)))), normal=tuple(normal),
                       bend_axis=tuple(bend))

    # --- the plane's own -----------------------------------------------------------------------
    @property
    def n(self) -> np.ndarray:
        """The unit normal as an array (a curved shape's: at its reference point)."""
        return np.array(self.normal)

    @property
    def s0(self) -> np.ndarray:
        """A point of the plane as an array [m] (a curved shape's reference point)."""
        return np.array(self.point)

    @property
    def tilt(self) -> float:
        """Angle of the normal from +z about the bend axis [rad] (the planar tilt)."""
        n = self.n
        return float(math.atan2(-n[0], n[2]))

    def height_at(self, x: float) -> float:
        """Height of the plane along +z at (x, 0) [m]."""
        n, s0 = self.n, self.s0
        return float(s0[2] - n[0] * (x - s0[0]) / n[2]) if abs(n[2]) > 1e-12 else float("nan")


def _check_radius(radius) -> float:
    if isinstance(radius, bool):
        raise ParameterError("surface radius", radius, "a radius > 0 [m]")
    return check_range("surface radius", radius, 0.0, 1e6, low_open=True, unit="m")


class _Curved(Surface):
    """What the sphere and the cylinder share: their normal and curvature come from their one-pass ``local``."""

    def normal_at(self, x) -> np.ndarray:
        """The outward normal at x: away from the centre or the axis (a ball, a cylinder), towards it (inside)."""
        return self.local(x)[1]

    def hessian(self, x) -> np.ndarray:
        """σ (I − n nᵀ)/ρ for a sphere, σ (I − a aᵀ − n nᵀ)/ρ for a cylinder [1/m] (the module docstring)."""
        return self.local(x)[2]


@dataclass(frozen=True)
class Sphere(_Curved):
    """A sphere (``inside=False``) or a spherical bowl (``inside=True``): see :meth:`Surface.sphere`."""

    point: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), init=False)  # [m] derived
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    radius: float = 0.05  # [m]
    inside: bool = False

    kind: ClassVar[str] = "sphere"
    curved: ClassVar[bool] = True

    def __post_init__(self) -> None:
        c = _vec3("sphere center", self.center, bound=MAX_COORDINATE)
        R = _radius_of(self)
        ref = _vec3("sphere normal", self.normal, unit=True)
        b = _vec3("bend_axis", self.bend_axis, unit=True)
        if not isinstance(self.inside, (bool, np.bool_)):
            raise ParameterError("inside", self.inside, "True or False")
        sigma = -1.0 if self.inside else 1.0
        object.__setattr__(self, "center", tuple(float(x) for x in c))
        object.__setattr__(self, "radius", R)
        object.__setattr__(self, "inside", bool(self.inside))
        object.__setattr__(self, "bend_axis", tuple(float(x) for x in b))
        object.__setattr__(self, "normal", tuple(float(x) for x in ref))
        object.__setattr__(self, "point", tuple(float(x) for x in c + sigma * R * ref))
        super().__post_init__()

    def local(self, x) -> tuple[float, np.ndarray, np.ndarray]:
        """``(φ, n, H)`` at x (module docstring; the kernel's ``surface_local``)."""
        return _finish(self, *_radial(self, x, None), None)

    def phi(self, x) -> float:
        """Signed distance [m]: |x − c| − R outside a ball, R − |x − c| inside a bowl."""
        return _radial(self, x, None)[4]

    def describe(self) -> dict:
        """The kind and its parameters."""
        out = super().describe()
        out.update(center=list(self.center), radius=self.radius, inside=self.inside)
        return out

    def collision_object(self):
        """A ``coal.Sphere`` at the centre (a ball); None for a bowl (:meth:`Surface.collision_object`)."""
        if self.inside:
            return None
        import coal
        import pinocchio as pin

        return coal.Sphere(self.radius), pin.SE3(np.eye(3), np.array(self.center, float))


@dataclass(frozen=True)
class Cylinder(_Curved):
    """A circular cylinder (``inside=False``) or a pipe (``inside=True``): see :meth:`Surface.cylinder`."""

    point: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), init=False)  # [m] derived
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] a point of the axis
    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)  # [-] unit direction of the axis
    radius: float = 0.05  # [m]
    inside: bool = False

    kind: ClassVar[str] = "cylinder"
    curved: ClassVar[bool] = True

    def __post_init__(self) -> None:
        c = _vec3("cylinder center", self.center, bound=MAX_COORDINATE)
        a = _vec3("cylinder axis", self.axis, unit=True)
        R = _radius_of(self)
        b = _vec3("bend_axis", self.bend_axis, unit=True)
        if not isinstance(self.inside, (bool, np.bool_)):
            raise ParameterError("inside", self.inside, "True or False")
        ref = _vec3("cylinder normal", self.normal, unit=True)
        ref = ref - float(ref @ a) * a  # the reference normal, perpendicular to the axis
        if np.linalg.norm(ref) < 1e-6:
            raise ParameterError("cylinder normal", self.normal, "a direction not along the cylinder's axis")
        ref /= np.linalg.norm(ref)
        sigma = -1.0 if self.inside else 1.0
        object.__setattr__(self, "center", tuple(float(x) for x in c))
        object.__setattr__(self, "axis", tuple(float(x) for x in a))
        object.__setattr__(self, "radius", R)
        object.__setattr__(self, "inside", bool(self.inside))
        object.__setattr__(self, "bend_axis", tuple(float(x) for x in b))
        object.__setattr__(self, "normal", tuple(float(x) for x in ref))
        object.__setattr__(self, "point", tuple(float(x) for x in c + sigma * R * ref))
        super().__post_init__()

    def local(self, x) -> tuple[float, np.ndarray, np.ndarray]:
        """``(φ, n, H)`` at x (module docstring; the kernel's ``surface_local``)."""
        return _finish(self, *_radial(self, x, self.axis), self.axis)

    def phi(self, x) -> float:
        """Signed distance [m]: ρ − R outside, R − ρ inside a pipe (ρ the distance from the axis)."""
        return _radial(self, x, self.axis)[4]

    def describe(self) -> dict:
        """The kind and its parameters."""
        out = super().describe()
        out.update(center=list(self.center), axis=list(self.axis), radius=self.radius, inside=self.inside)
        return out

    def collision_object(self):
        """A ``coal.Cylinder`` of :data:`CYLINDER_LENGTH` about the axis; None for a pipe (see the base's)."""
        if self.inside:
            return None
        import coal
        import pinocchio as pin

        a = np.array(self.axis, float)
        z = np.array([0.0, 0.0, 1.0])
        R = pin.Quaternion.FromTwoVectors(z, a).matrix()  # coal's cylinder lies along its local z
        return coal.Cylinder(self.radius, CYLINDER_LENGTH), pin.SE3(R, np.array(self.center, float))


def _radius_of(s) -> float:
    return _check_radius(s.radius)


def _radial(s, x, a) -> tuple[float, float, float, float, float]:
    r"""``(w0, w1, w2, ρ, φ)``: the radial vector w from the centre (the axis a), ρ = |w|, and φ.

    φ = σ(ρ − R) is computed as :math:`\sigma(\rho^2 - R^2)/(\rho + R)` with
    :math:`\rho^2 - R^2 = 2\sigma R\,(n_0\cdot e) + |e_\perp|^2`, e = x − P from the reference point
    P = c + σR n0 (e⊥ without its part along the axis): no cancellation of two numbers of size R
    near P, so a radius of 10⁶ m still gives φ to rounding of φ itself (|x − c| − R would lose R·ε,
    0.2 nm there). The kernel's ``surface_radial`` in the same order.
    """
    c, P, n0, R = s.center, s.point, s.normal, s.radius
    x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
    w0, w1, w2 = x0 - c[0], x1 - c[1], x2 - c[2]
    e0, e1, e2 = x0 - P[0], x1 - P[1], x2 - P[2]
    if a is not None:
        da = w0 * a[0] + w1 * a[1] + w2 * a[2]
        w0, w1, w2 = w0 - da * a[0], w1 - da * a[1], w2 - da * a[2]
        ea = e0 * a[0] + e1 * a[1] + e2 * a[2]
        e0, e1, e2 = e0 - ea * a[0], e1 - ea * a[1], e2 - ea * a[2]
    rho = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    ne = n0[0] * e0 + n0[1] * e1 + n0[2] * e2
    if s.inside:
        phi = (2.0 * R * ne - (e0 * e0 + e1 * e1 + e2 * e2)) / (rho + R)
    else:
        phi = (2.0 * R * ne + (e0 * e0 + e1 * e1 + e2 * e2)) / (rho + R)
    return w0, w1, w2, rho, phi


def _finish(s, w0: float, w1: float, w2: float, rho: float, phi: float, a) -> tuple[float, np.ndarray, np.ndarray]:
    """φ, n = σ w/ρ and H = σ(I − a aᵀ − n nᵀ)/ρ from the radial vector w (the kernel's order)."""
    if not rho > RHO_MIN:
        return phi, np.array(s.normal), np.zeros((3, 3))
    if s.inside:
        n0, n1, n2 = -(w0 / rho), -(w1 / rho), -(w2 / rho)
        inv = -1.0 / rho
    else:
        n0, n1, n2 = w0 / rho, w1 / rho, w2 / rho
        inv = 1.0 / rho
    n = (n0, n1, n2)
    return phi, np.array(n), projector_hessian(n, a, inv)


def projector_hessian(n, a, inv: float) -> np.ndarray:
    r"""``(I − n nᵀ − a aᵀ) · inv`` written out in the kernel's order (a None: ``(I − n nᵀ) · inv``).

    The Hessian of a distance to a line of direction a (a cylinder's axis, a mesh edge) or to a point
    (a sphere's centre, a mesh vertex), with inv = ±1/ρ.
    """
    H = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            h = (1.0 if i == j else 0.0) - n[i] * n[j]
            if a is not None:
                h = h - a[i] * a[j]
            H[i, j] = h * inv
    return H
