"""The gains from the model, derived here by hand and pinned (softtip_pin.control.gains).

Nothing here calls gains.py to find its expectation. For the shipped arm, M(q0) and the tip
Jacobian come from the closed-form planar model (tests/planar_closed_form.py) at a start pose
solved here by planar trigonometry; for UR5 and Panda they come from Pinocchio's own primitives
(``crba``, ``computeFrameJacobian``) called here. The formulas are the module's documented ones
(docs: gains.py's docstring), written out again:

* Kv = 0.35 λmin(M)/T, K_i = max(Kv, M_ii/0.35 s), the gains above Kv shrunk by 0.8 until the
  one-period map I − T M⁻¹ diag(K) has eigenvalues of positive real part inside the unit circle;
* m_n = (nᵀ J M⁻¹ Jᵀ n)⁻¹, d_n = m_n² nᵀ J M⁻¹ K M⁻¹ Jᵀ n (the damping force along n per unit
  normal speed when the arm moves in its effective-mass mode), k_c = ∂f/∂p of eq. (2) at f_d;
* ki = 1.5 · min(min(d_n/2m_n, k_c/d_n)/5, 4/1.5), kp = 0.5 on both loops.

The pinned numbers were computed from these derivations (not from gains.py) and are kept as
literals so that a change to any model input, or to the formulas, is seen here.
"""

import math

import numpy as np
import pinocchio as pin
import pytest
from planar_closed_form import from_params

import softtip_pin as st
from softtip_pin.control.gains import contact_stiffness, model_gains
from softtip_pin.sim.scenario import PAPER

T = 1e-3  # [s] the paper scenario's control period
E_NOM = 1e5  # [Pa] the designer's E (NominalContact.young_modulus)
F_D = 1.0  # [N]
THETA0 = 0.3  # [rad]
N_UP = np.array([0.0, 0.0, 1.0])


def _eq2(p, theta, E):
    return E * math.pi * p * p / math.cos(theta)


def _stiffness_by_hand(E, f, theta):
    """The slope of eq. (2) at the force f: by central differences of f(p) around p(f)."""
    p = math.sqrt(f * math.cos(theta) / (E * math.pi))
    h = 1e-4 * p
    return (_eq2(p + h, theta, E) - _eq2(p - h, theta, E)) / (2 * h)


def _joint_damping_by_hand(M):
    kv = 0.35 * np.linalg.eigvalsh(M)[0] / T
    K = np.maximum(kv, np.diag(M) / 0.35)
    while True:
        lam = np.linalg.eigvals(np.eye(len(K)) - T * np.linalg.solve(M, np.diag(K)))
        if lam.real.min() > 0 and np.abs(lam).max() < 1:
            return kv, K
        K = np.maximum(kv, 0.8 * K)


def _gains_by_hand(M, Jv):
    """(kv, K, m_n, d_n, k_c, pole, ki) from the documented formulas."""
    kv, K = _joint_damping_by_hand(M)
    j = Jv.T @ N_UP  # the generalized direction of a force along the normal
    Minv_j = np.linalg.solve(M, j)
    m_n = 1.0 / (j @ Minv_j)
    d_n = m_n**2 * (Minv_j @ np.diag(K) @ Minv_j)
    k_c = _stiffness_by_hand(E_NOM, F_D, THETA0)
    pole = min(d_n / (2 * m_n), k_c / d_n)
    ki = 1.5 * min(pole / 5.0, 4.0 / 1.5)
    return kv, K, m_n, d_n, k_c, pole, ki


def _arm_start_by_hand():
    """The paper start on the shipped arm: O4 = (0.55, 0.015) (touching z = 0), q123 = -pi/2 - 0.3, elbow q2 < 0."""
    l1, l2, l3 = 0.4, 0.3, 0.2
    q123 = -math.pi / 2 - THETA0
    wx, wz = 0.55 - l3 * math.cos(q123), 0.015 - l3 * math.sin(q123)  # the wrist (joint 3)
    q2 = -math.acos((wx * wx + wz * wz - l1 * l1 - l2 * l2) / (2 * l1 * l2))
    q1 = math.atan2(wz, wx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return np.array([q1, q2, q123 - q1 - q2])


@pytest.mark.parametrize("theta", [0.0, 0.3, 0.6, -0.9])
@pytest.mark.parametrize("f", [0.2, 1.0, 5.0])
def test_contact_stiffness_is_the_slope_of_eq2(theta, f):
    assert contact_stiffness(E_NOM, f, theta) == pytest.approx(_stiffness_by_hand(E_NOM, f, theta), rel=1e-7)


def test_contact_stiffness_grows_with_the_contact_angle():
    # at a fixed force the tip is shallower when tilted (p = sqrt(f cos / (E pi))), and stiffer: 1/sqrt(cos)
    ratio = contact_stiffness(E_NOM, 1.0, 1.0) / contact_stiffness(E_NOM, 1.0, 0.0)
    assert ratio == pytest.approx(1.0 / math.sqrt(math.cos(1.0)), rel=1e-12)


def test_shipped_arm_gains_by_hand():
    p = st.DEFAULT_ARM
    assert (p.l1, p.l2, p.l3) == (0.4, 0.3, 0.2)
    q0 = _arm_start_by_hand()
    sc, arm, _ = PAPER.prepared()
    np.testing.assert_allclose(sc.q0, q0, atol=1e-8)  # the IK finds the same start
    cf = from_params(p)
    kv, K, m_n, d_n, k_c, pole, ki = _gains_by_hand(cf.M(q0), cf.tip_jacobian(q0)[:3])
    # every M_ii / Kv is below 0.35 s on this arm: one damping for all joints
    assert np.all(K == kv)
    # the values of the derivation above (closed-form M and J at the hand-solved start), as literals
    assert kv == pytest.approx(0.992846, rel=1e-5)
    assert m_n == pytest.approx(0.371691, rel=1e-5)
    assert d_n == pytest.approx(73.3566, rel=1e-5)
    assert k_c == pytest.approx(1146.903, rel=1e-5)  # 2 sqrt(pi E f_d / cos 0.3)
    assert pole == pytest.approx(15.6346, rel=1e-5)  # = k_c / d_n: overdamped contact mode
    assert ki == 4.0  # pole / 5 * 1.5 = 4.69 > 4: the paper scenario's cap binds
    rep = model_gains(arm, q0, young_modulus=E_NOM, f_d=F_D, theta_p=THETA0, control_period=T)
    g = rep.gains
    assert g.kv == pytest.approx(kv, rel=1e-9)
    assert rep.mass_normal == pytest.approx(m_n, rel=1e-9)
    assert rep.damping_normal == pytest.approx(d_n, rel=1e-9)
    assert rep.stiffness == pytest.approx(k_c, rel=1e-7)
    assert rep.contact_pole == pytest.approx(pole, rel=1e-7)
    assert (g.kp_n, g.kp_t, g.ki_n, g.ki_t) == (0.5, 0.5, pytest.approx(ki, rel=1e-9), pytest.approx(ki, rel=1e-9))


def test_shipped_arm_ki_below_the_cap_follows_the_contact_pole():
    # the paper's E caps ki at 4, which would hide the effective damping: with a designer E 100x softer,
    # k_c falls 10x and the pole is k_c / d_n = 1.56 1/s (d_n / 2 m_n = 98.7 1/s rings far faster), so
    # ki = 1.5 * 1.56 / 5 = 0.469 1/s, set by d_n directly
    q0 = _arm_start_by_hand()
    cf = from_params(st.DEFAULT_ARM)
    M, Jv = cf.M(q0), cf.tip_jacobian(q0)[:3]
    _, _, m_n, d_n, _, _, _ = _gains_by_hand(M, Jv)
    k_soft = _stiffness_by_hand(E_NOM / 100, F_D, THETA0)
    assert d_n / (2 * m_n) == pytest.approx(98.68, rel=1e-3)
    assert k_soft / d_n == pytest.approx(1.5635, rel=1e-3)
    rep = model_gains(st.load_arm(), q0, young_modulus=E_NOM / 100, f_d=F_D, theta_p=THETA0, control_period=T)
    assert rep.gains.ki_n == pytest.approx(1.5 * (k_soft / d_n) / 5, rel=1e-7)
    assert rep.gains.ki_n == pytest.approx(0.46904, rel=1e-4)


def _pinocchio_terms(arm, q):
    """M(q) and the tip's world-aligned linear Jacobian from Pinocchio's primitives, called here."""
    model = arm.model
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    J = pin.computeFrameJacobian(model, data, q, arm.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
    pin.framesForwardKinematics(model, data, q)
    return M, np.array(J[:3]), data.oMf[arm.tip_frame_id]


# (robot, Kv, per-joint K, m_n [kg], d_n [N s/m], pole [1/s], ki [1/s]): from the derivation above
ROBOTS = {
    "ur5": (5.93414, (5.93414, 6.17591, 5.93414, 5.93414, 5.93414, 5.93414), 5.86249, 29.1495, 2.48610, 0.745830),
    "panda": (1.94147, (5.95920, 6.77528, 4.18207, 2.95040, 1.94147, 1.94147, 1.94147, 1.94147, 1.94147),
              6.75392, 92.1082, 6.81887, 2.04566),
}


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_3d_robot_gains_by_hand(robot):
    kv_ref, K_ref, m_ref, d_ref, pole_ref, ki_ref = ROBOTS[robot]
    sc, arm, _ = PAPER.with_(robot=robot).prepared()
    q0 = np.array(sc.q0)
    M, Jv, oMf = _pinocchio_terms(arm, q0)
    # the start is the paper's: the tip centre r above the plane z = 0, its axis 0.3 rad from -n
    u = oMf.rotation @ np.asarray(sc.tip_axis, float)
    assert oMf.translation[2] == pytest.approx(0.015, abs=1e-6)
    assert math.acos(-u @ N_UP) == pytest.approx(THETA0, abs=1e-6)
    kv, K, m_n, d_n, k_c, pole, ki = _gains_by_hand(M, Jv)
    assert kv == pytest.approx(kv_ref, rel=1e-5)
    np.testing.assert_allclose(K, K_ref, rtol=1e-5)
    assert m_n == pytest.approx(m_ref, rel=1e-5)
    assert d_n == pytest.approx(d_ref, rel=1e-5)
    assert pole == pytest.approx(pole_ref, rel=1e-5)
    assert pole == pytest.approx(d_n / (2 * m_n), rel=1e-12)  # both ring: the envelope rate sets the pole
    assert ki == pytest.approx(ki_ref, rel=1e-5)
    assert ki < 4.0  # below the cap: ki is the contact mode's, d_n enters it directly
    rep = model_gains(arm, q0, young_modulus=E_NOM, f_d=F_D, theta_p=THETA0, control_period=T)
    g = rep.gains
    np.testing.assert_allclose(np.broadcast_to(g.kv, (arm.nv,)), K, rtol=1e-9)
    assert rep.mass_normal == pytest.approx(m_n, rel=1e-9)
    assert rep.damping_normal == pytest.approx(d_n, rel=1e-9)
    assert rep.stiffness == pytest.approx(k_c, rel=1e-7)
    assert rep.contact_pole == pytest.approx(pole, rel=1e-7)
    assert g.ki_n == pytest.approx(ki, rel=1e-7) and g.ki_t == pytest.approx(ki, rel=1e-7)
    assert g.kp_n == g.kp_t == 0.5
