r"""Default gains from the model: damping from the sampled-data bound, force gains from the contact.

**Damping injection.** The controller applies :math:`-K_v\dot q` held for a control period *T*.
Over one period the joint velocities obey :math:`\dot q^+ = (I - T K_v M^{-1})\dot q`, whose
slowest-to-fastest factors are :math:`1 - K_v T/I` for the principal inertias *I* of
:math:`M(q_0)`. The smallest, :math:`I_{min} = \lambda_{min}(M(q_0))` (on a serial arm it
belongs to the joints next to the tip: UR5's wrist 3, 0.017 kg·m²), bounds the damping:
:math:`K_vT/I_{min} < 2` for stability and :math:`< 1` for no sign flip. The default takes

.. math::  K_v = \rho_v\,I_{min}/T,\qquad \rho_v = 0.35,

about a third of the no-flip bound: the fastest joint mode loses a third of its velocity per
period. That one value is too little for a heavy joint when the wrist is very light (UR10, xArm 7,
Z1: :math:`I_{min}` of 1e-4 to 5e-4 kg·m² gives Kv = 0.05–0.18 against shoulders of 1–5 kg·m²,
whose damping time constants :math:`M_{ii}/K_v` reach tens of seconds, and their runs never
settled). So each joint gets at least enough damping for a time constant of
:math:`\tau_{max}` = 0.35 s,

.. math::  K_i = \max\big(K_v,\ M_{ii}(q_0)/\tau_{max}\big),

and the joint gains above :math:`K_v` shrink by 0.8 until the one-period map
:math:`I - T M^{-1}\mathrm{diag}(K)` has eigenvalues of positive real part inside the unit circle
(the bound above, for the diagonal). On the shipped arm every :math:`M_{ii}/K_v` is already below
0.35 s, so its Kv stays one number (0.99); UR5 gets 6.2 on its shoulder and 5.9 elsewhere.

**Force gains.** The tip's stiffness at the set-point, from eq. (2),
:math:`k_c = \partial f/\partial p = 2\sqrt{\pi E f_d/\cos\theta_{p0}}` [N/m] (E the designer's
nominal value, ``NominalContact.young_modulus``, not the plant's), with the arm's effective mass
:math:`m_n = (n^\top J M^{-1}J^\top n)^{-1}` [kg] and damping
:math:`d_n = m_n^2\,n^\top J M^{-1}K_vM^{-1}J^\top n` [N·s/m] along the normal, makes the
contact mode :math:`m_n s^2 + d_n s + k_c`. Its rate is the envelope decay
:math:`d_n/2m_n` (= ζω) when it rings and the lag :math:`k_c/d_n` when it is overdamped. An
integral loop faster than that pumps the mode: on UR5 (ζ = 0.18) the rollouts with
:math:`k_i = 4` s⁻¹ oscillate slowly and never settle, with :math:`k_i \le 1` they do. So the
integral loop's rate :math:`k_i' = k_i/(1+k_p)` (with :math:`F \approx f` it is how fast the error
decays) is kept five times below the contact mode's, and capped at the paper scenario's:

.. math::  k_i = (1 + k_p)\,\min\!\big(\tfrac15\min(d_n/2m_n,\ k_c/d_n),\ 4/(1+k_p)\big),
           \qquad k_p = 0.5 .

The proportional gain is dimensionless (a fraction of the error added to the command) and stays
0.5. Both loops (normal and tangent) take the same values.

:math:`\rho_v = 0.35` is the one calibrated number: it gives the shipped arm Kv = 0.99 and
UR5 Kv = 5.9, the values chosen by hand for them before (1 and 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..robot.model import Arm
from .controllers import ForceGains

__all__ = ["GainReport", "model_gains", "joint_damping", "contact_stiffness", "KV_RATIO", "TAU_MAX", "KP", "KI_MAX"]

KV_RATIO = 0.35  # [-] rho_v = Kv T / I_min
TAU_MAX = 0.35  # [s] longest damping time constant M_ii / K_i of any joint
KP = 0.5  # [-] proportional force gain, both loops
KI_MAX = 4.0  # [1/s] largest integral gain (the paper scenario's)
SEPARATION = 5.0  # [-] the integral loop is this many times slower than the contact mode


@dataclass(frozen=True)
class GainReport:
    r"""The gains and the model numbers they came from.

    Attributes:
        gains: The :class:`~softtip_pin.control.controllers.ForceGains`.
        inertia_min: :math:`\lambda_{min}(M(q_0))` [kg·m²].
        stiffness: Contact stiffness :math:`k_c` at the set-point [N/m].
        mass_normal: Effective mass of the arm along the normal [kg].
        damping_normal: Effective damping along the normal [N·s/m].
        contact_pole: :math:`\min(d_n/2m_n, k_c/d_n)`, the contact mode's rate [1/s].

    """

    gains: ForceGains
    inertia_min: float
    stiffness: float
    mass_normal: float
    damping_normal: float
    contact_pole: float

    def describe(self) -> str:
        """One line: the gains and why."""
        g = self.gains
        kv = f"{g.kv:.3g}" if np.isscalar(g.kv) else "(" + ", ".join(f"{k:.3g}" for k in g.kv) + ")"
        return (f"Kv = {kv} N·m·s/rad (>= {KV_RATIO:g}·I_min/T, I_min = {self.inertia_min:.3g} kg·m²; "
                f"M_ii/Kv <= {TAU_MAX:g} s), "
                f"kp = {g.kp_n:g}, ki = {g.ki_n:.3g} 1/s (contact-mode rate {self.contact_pole:.3g} 1/s: "
                f"k_c = {self.stiffness:.3g} N/m, m_n = {self.mass_normal:.3g} kg)")


def joint_damping(M: np.ndarray, kv: float, control_period: float) -> np.ndarray:
    r"""Per-joint damping :math:`K_i = \max(K_v, M_{ii}/\tau_{max})` within the sampled-data bound [N·m·s/rad].

    Args:
        M: Joint-space inertia at the start (nv×nv) [kg·m²].
        kv: The scalar bound's Kv [N·m·s/rad].
        control_period: T [s].

    """
    diag = np.diag(M)
    K = np.maximum(kv, diag / TAU_MAX)
    for _ in range(60):
        eig = np.linalg.eigvals(np.eye(len(diag)) - control_period * np.linalg.solve(M, np.diag(K)))
        if eig.real.min() > 0.0 and np.abs(eig).max() < 1.0:
            break
        K = np.maximum(kv, 0.8 * K)
    return K


def contact_stiffness(young_modulus: float, f_d: float, theta_p: float) -> float:
    r""":math:`k_c = 2\sqrt{\pi E f_d/\cos\theta_p}` [N/m]: the slope of eq. (2) at the force f_d [N]."""
    return 2.0 * math.sqrt(math.pi * young_modulus * f_d / math.cos(theta_p))


def model_gains(arm: Arm, q0, *, young_modulus: float, f_d: float, theta_p: float,
                control_period: float, normal=(0.0, 0.0, 1.0)) -> GainReport:
    """Gains for ``arm`` at the start ``q0`` (the formulas are in the module docstring).

    Args:
        arm: The robot.
        q0: Start configuration (the tip touching the plane).
        young_modulus: The designer's E of the tip [Pa].
        f_d: Desired normal force [N].
        theta_p: Contact angle at the start [rad].
        control_period: T [s].
        normal: Plane normal [-].

    """
    M = arm.mass_matrix(q0)
    inertia_min = float(np.linalg.eigvalsh(M).min())
    kv = KV_RATIO * inertia_min / control_period
    K = joint_damping(M, kv, control_period)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    Jv = arm.tip_jacobian(q0)[:3]
    Minv_Jt_n = np.linalg.solve(M, Jv.T @ n)
    inv_m = float(n @ Jv @ Minv_Jt_n)
    if not 1e-12 < inv_m < math.inf:  # 1/m_n [1/kg]: an effective mass over 1e12 kg, or none
        from ..exceptions import ParameterError  # a frame the joints cannot move along the normal

        raise ParameterError("tip frame", arm.tip_frame, "a frame the joints move along the surface normal at the "
                             "start pose (the one at the tip's centre, at the end of the chain); this one does not "
                             "move along it, so it can press on nothing (choose another --tip-frame)")
    m_n = 1.0 / inv_m
    d_n = m_n * m_n * float(Minv_Jt_n @ (K * Minv_Jt_n))
    k_c = contact_stiffness(young_modulus, f_d, theta_p)
    pole = min(d_n / (2.0 * m_n), k_c / d_n) if d_n > 0 else 0.0  # [1/s]
    ki = (1.0 + KP) * min(pole / SEPARATION, KI_MAX / (1.0 + KP))
    kv_out = float(K[0]) if np.all(K == K[0]) else tuple(float(k) for k in K)  # one number when all agree
    gains = ForceGains(kv=kv_out, kp_n=KP, ki_n=ki, kp_t=KP, ki_t=ki)
    return GainReport(gains, inertia_min, k_c, m_n, d_n, pole)
