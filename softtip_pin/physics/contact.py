r"""The soft hemispherical tip on a rigid surface: geometry, restitution force and contact laws.

Geometry (docs/model.md, generalised to 3-D). The plane passes through ``point`` with unit
normal :math:`n` pointing into free space; on a curved surface
(:mod:`softtip_pin.physics.surface`, docs/model.md, curved surfaces) its signed distance φ and its normal n at O4
take the plane's d and n. The tip is a hemisphere of radius *r* centred
at the tip frame's origin :math:`O_4`; the unit vector :math:`u` along the tip axis (the
tip frame's x axis, link 3's role) points from the link into the tip. With the signed
distance :math:`d = n\cdot(O_4 - s_0)`:

* penetration, eq. (1): :math:`p = r - d` (planar case: :math:`p = r - D_z`); contact iff p > 0;
* contact angle: :math:`\cos\theta_p = -u\cdot n`; planar case :math:`\theta_p = -\pi/2 - q_{123}`,
  signed about the plane's bend axis :math:`b` (world +y for the x–z arm);
* :math:`O_5 = O_4 - d\,n`, the point of maximum penetration depth (projection of O4);
* :math:`O_p = O_4 + (d/\cos\theta_p)\,u`, where the line of link 3 meets the plane
  (planar: :math:`(D_x - D_z\tan\theta_p, 0)`).

Restitution force, eq. (2) (Inoue & Hirai, lossless elastic regime):
:math:`f_c = E\pi p^2/\cos\theta_p` for p > 0, else 0. Its inverse
:math:`p = \sqrt{f\cos\theta_p/(E\pi)}` (the paper's worked example prints 6 µm for
1 N, 50 kPa, 10°; the equation gives 2.5 mm — the equation is the contract).

Contact laws (one interface, :func:`contact_wrench`):

``seed`` (default)
    :math:`f_c` (plus :math:`\xi\dot p`) along :math:`-u` through O4: the paper's law.
    Not conservative (its generalized force has a curl).
``energy``
    The Inoue–Hirai potential :math:`P = \pi E p^3/(3\cos^2\theta_p)`; the wrench is
    :math:`-\nabla P`: a force :math:`\pi E p^2/\cos^2\theta_p` along :math:`n` at O4 and a
    torque :math:`\tfrac{2\pi E p^3}{3\cos^3\theta_p}\,(n\times u)`. Conservative.

The optional viscous term :math:`\xi\dot p` (Arimoto's soft tip) adds along the law's
force direction; the total is clamped at zero so the tip never pulls on the surface.
On a curved surface the energy law's force gains :func:`energy_curvature_force`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._linalg import dot, skew
from .._validate import check_range
from ..exceptions import ParameterError
from .surface import Cylinder, Sphere, Surface

__all__ = [
    "CONTACT_LAWS",
    "COS_THETA_MIN",
    "SoftTip",
    "Surface",
    "Sphere",
    "Cylinder",
    "ContactGeometry",
    "restitution_force",
    "skew",
    "penetration_for_force",
    "elastic_energy",
    "contact_geometry",
    "contact_wrench",
    "energy_curvature_force",
]

CONTACT_LAWS = ("seed", "energy")
COS_THETA_MIN = math.cos(math.radians(75.0))
r"""Smallest :math:`\cos\theta_p` accepted (|θp| < 75°). Past it the hemisphere's side, not its
face, would touch and eq. (2) grows without bound; the functions refuse instead of returning inf."""


def _check_cos(cos_theta: float, where: str) -> None:
    if not cos_theta > COS_THETA_MIN:
        ang = math.degrees(math.acos(max(-1.0, min(1.0, cos_theta))))
        raise ParameterError(
            f"{where}: contact angle |theta_p|", f"{ang:.1f} deg",
            f"|theta_p| < 75 deg (cos theta_p > {COS_THETA_MIN:.3f}); the hemispherical tip model does not hold "
            "beyond it",
        )


def restitution_force(p: float, theta_p: float, young_modulus: float) -> float:
    r"""Eq. (2): :math:`f_c = E\pi p^2/\cos\theta_p` for p > 0, else 0 [N].

    Args:
        p: Penetration [m].
        theta_p: Contact relative angle [rad], |θp| < 75°.
        young_modulus: E [Pa], > 0.

    """
    E = check_range("young_modulus", young_modulus, 0.0, low_open=True, unit="Pa")
    c = math.cos(theta_p)
    _check_cos(c, "restitution_force")
    if not math.isfinite(p):
        raise ParameterError("p", p, "a finite penetration [m]")
    return E * math.pi * p * p / c if p > 0.0 else 0.0


def penetration_for_force(f: float, theta_p: float, young_modulus: float) -> float:
    r"""Inverse of eq. (2): :math:`p = \sqrt{f\cos\theta_p/(E\pi)}` [m] for a force f ≥ 0 [N]."""
    E = check_range("young_modulus", young_modulus, 0.0, low_open=True, unit="Pa")
    f = check_range("f", f, 0.0, unit="N")
    c = math.cos(theta_p)
    _check_cos(c, "penetration_for_force")
    return math.sqrt(f * c / (E * math.pi))


def elastic_energy(p: float, theta_p: float, young_modulus: float) -> float:
    r"""The ``energy`` law's potential :math:`\pi E p^3/(3\cos^2\theta_p)` [J] (0 for p ≤ 0)."""
    c = math.cos(theta_p)
    _check_cos(c, "elastic_energy")
    return math.pi * young_modulus * p**3 / (3.0 * (c * c)) if p > 0.0 else 0.0


@dataclass(frozen=True)
class SoftTip:
    """The soft hemispherical fingertip.

    The tip axis is the tip frame's x axis (link 3's direction for the shipped arm).

    The defaults are the paper scenario's tip (``PAPER.tip``, docs/scenario.md): r = 15 mm and
    E = 100 kPa, a soft silicone (the range of soft silicones, 50 kPa – 1 MPa) that sinks p ≈ 1.7 mm at the
    1 N set-point, deep enough for the soft-contact geometry to matter and well inside the hemisphere.
    (Before 0.2 the class default was 200 kPa while the scenario used 100 kPa: ``st.SoftTip()`` was not
    the paper's tip.) The nominal modulus the controllers assume is ``NominalContact.young_modulus``,
    also 100 kPa.
    """

    radius: float = 0.015  # [m] hemisphere radius r
    young_modulus: float = 1.0e5  # [Pa] E of the silicone (the paper scenario's)
    damping: float = 0.0  # [N·s/m] viscous coefficient xi of the optional term xi * pdot
    friction: float = 1.0  # [-] Coulomb coefficient mu between tip and surface (math.inf: never slips)
    law: str = "seed"  # "seed" (eq. 2 along link 3) or "energy" (Inoue-Hirai potential)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)  # [-] tip axis in the tip frame

    def __post_init__(self) -> None:
        # stored as the floats they were checked as (SoftTip(radius="0.015") is refused, never kept a string)
        object.__setattr__(self, "radius", check_range("radius", self.radius, 1e-4, 0.5, unit="m"))
        object.__setattr__(self, "young_modulus", check_range("young_modulus", self.young_modulus, 1e2, 1e10,
                                                              unit="Pa"))
        object.__setattr__(self, "damping", check_range("damping", self.damping, 0.0, 1e4, unit="N·s/m"))
        if self.friction != math.inf:  # inf: a perfectly rough surface, the tip never slips
            object.__setattr__(self, "friction", check_range("friction", self.friction, 0.0, 100.0))
        if self.law not in CONTACT_LAWS:
            raise ParameterError("law", self.law, f"one of {CONTACT_LAWS}")
        a = np.asarray(self.axis, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
            raise ParameterError("axis", self.axis, "a non-zero 3-vector in the tip frame")
        object.__setattr__(self, "axis", tuple(float(x) for x in a / np.linalg.norm(a)))


@dataclass(frozen=True)
class ContactGeometry:
    """The contact quantities of one state (world frame)."""

    p: float  # [m] penetration r - d
    theta_p: float  # [rad] signed contact angle
    cos_theta: float  # [-]
    distance: float  # [m] signed distance d of O4 from the plane
    o4: np.ndarray  # [m] tip centre
    o5: np.ndarray  # [m] point of maximum penetration depth
    op: np.ndarray  # [m] where the tip axis meets the plane (nan if parallel)
    u: np.ndarray  # [-] tip axis

    @property
    def in_contact(self) -> bool:
        """True when the tip penetrates the plane."""
        return self.p > 0.0


def signed_angle(u: np.ndarray, n: np.ndarray, b: np.ndarray) -> float:
    r"""θp: the angle from :math:`-n` to :math:`u`, signed by :math:`((-n)\times u)\cdot b`."""
    # (-n) x u, written out: np.cross costs ~100 us a call
    cx = -(n[1] * u[2] - n[2] * u[1])
    cy = -(n[2] * u[0] - n[0] * u[2])
    cz = -(n[0] * u[1] - n[1] * u[0])
    # n . u written out: numpy's 3-vector dot goes through OpenBLAS, whose rounding depends on the CPU
    ang = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), -(n[0] * u[0] + n[1] * u[1] + n[2] * u[2]))
    return -ang if cx * b[0] + cy * b[1] + cz * b[2] < 0.0 else ang


def contact_points(o4: np.ndarray, u: np.ndarray, n: np.ndarray, d: float,
                   cos_theta: float) -> tuple[np.ndarray, np.ndarray]:
    r"""``(O5, Op)``: :math:`O_5 = O_4 - d\,n` and :math:`O_p = O_4 + (d/\cos\theta_p)\,u` (nan if parallel)."""
    o5 = o4 - d * n
    op = o4 + (d / cos_theta) * u if abs(cos_theta) > 1e-12 else np.full(3, np.nan)
    return o5, op


def contact_geometry(o4: np.ndarray, u: np.ndarray, tip: SoftTip, surface: Surface) -> ContactGeometry:
    """Penetration, angle, O5 (the contact point Cs on a curved surface) and Op for a tip centre ``o4`` and axis ``u``.

    On a curved surface (docs/model.md) φ and n are evaluated at O4: p = r − φ(O4), Cs = O4 − φ n,
    cos θp = −u·n, and Op is where the tip axis meets the tangent plane at Cs.
    """
    if surface.curved:
        d, n, _ = surface.local(o4)
    else:
        n = surface.n
        d = dot(n, o4 - surface.s0)
    c = -dot(u, n)
    o5, op = contact_points(o4, u, n, d, c)
    theta = signed_angle(u, n, np.asarray(surface.bend_axis, float))
    return ContactGeometry(tip.radius - d, theta, c, d, o4.copy(), o5, op, u.copy())


def contact_wrench(law: str, E: float, xi: float, p: float, cos_theta: float, pdot: float,
                   u: np.ndarray, n: np.ndarray, force_out: np.ndarray, torque_out: np.ndarray) -> tuple[float, float]:
    r"""Contact force and torque on the tip at O4 (world), written into ``force_out``/``torque_out``.

    Args:
        law: ``"seed"`` or ``"energy"``.
        E: Young modulus [Pa].
        xi: Viscous coefficient [N·s/m].
        p: Penetration [m] (> 0 in contact).
        cos_theta: :math:`\cos\theta_p` (> COS_THETA_MIN).
        pdot: Penetration rate [m/s].
        u: Tip axis (world).
        n: Surface normal (world).
        force_out: (3,) receives the force at O4 [N].
        torque_out: (3,) receives the torque [N·m].

    Returns:
        ``(f_n, normal_component)``: the law's force magnitude [N] (the measured normal
        force) and its component along the surface normal [N] (for the friction cone).

    """
    if p <= 0.0:
        force_out[:] = 0.0
        torque_out[:] = 0.0
        return 0.0, 0.0
    if law == "seed":
        f = E * math.pi * p * p / cos_theta + xi * pdot
        f = f if f > 0.0 else 0.0
        force_out[:] = u
        force_out *= -f
        return f, f * cos_theta
    # energy law: force along n, plus the torque from d(cos theta)/dq
    c2 = cos_theta * cos_theta
    f = E * math.pi * p * p / c2 + xi * pdot
    f = f if f > 0.0 else 0.0
    np.multiply(n, f, out=force_out)
    k = 2.0 * math.pi * E * p**3 / (3.0 * c2 * cos_theta)
    torque_out[0] = k * (n[1] * u[2] - n[2] * u[1])
    torque_out[1] = k * (n[2] * u[0] - n[0] * u[2])
    torque_out[2] = k * (n[0] * u[1] - n[1] * u[0])
    return f, f


def energy_curvature_force(E: float, p: float, cos_theta: float, hu, force_out: np.ndarray) -> None:
    r"""Add the energy law's curvature term :math:`(\partial P/\partial c)\,H u` to ``force_out`` (docs/model.md).

    With :math:`c = -u\cdot n(O_4)` the potential :math:`P = \pi E p^3/(3c^2)` depends on O4 through
    the normal too: :math:`\partial c/\partial x_{O_4} = -H u`, so :math:`-\nabla_{O_4} P` gains
    :math:`(\partial P/\partial c)\,H u = -\tfrac{2\pi E p^3}{3c^3} H u`, a force tangential to the
    surface at O4 (:math:`n^\top H = 0`), zero on a plane. ``hu`` is :math:`H u`; p > 0.
    """
    c2 = cos_theta * cos_theta
    k = 2.0 * math.pi * E * p**3 / (3.0 * c2 * cos_theta)  # -dP/dc, the same k as the torque's
    force_out[0] = force_out[0] - k * hu[0]
    force_out[1] = force_out[1] - k * hu[1]
    force_out[2] = force_out[2] - k * hu[2]
