"""Behaviours pinned from their derivations on either backend alone (issue 28, item 8).

Each of these was caught before only by a kernel-vs-Python comparison, so a bug written into both
backends alike, or a pure-Python install, would have passed. Here each backend is checked against an
independent derivation, not against the other.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, Setpoints
from softtip_pin.control.factory import make_controller
from softtip_pin.physics.sensors import Sensors
from softtip_pin.sim import kernel

BACKENDS = ["python", pytest.param("kernel", marks=pytest.mark.skipif(not kernel.available(),
                                                                      reason="compiled kernel unavailable"))]


def _energy_potential(arm, tip, center, R, inside, q):
    """P(q) = π E p³ / (3 cos² θp) written out from MODEL.md §2/§6 for a sphere (no project code)."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    oMf = data.oMf[arm.tip_frame_id]
    o4 = np.array(oMf.translation)
    u = np.array(oMf.rotation) @ np.asarray(tip.axis, float)
    d = o4 - np.asarray(center, float)
    rho = np.linalg.norm(d)
    phi = (R - rho) if inside else (rho - R)
    n = (-d if inside else d) / rho
    p = tip.radius - phi
    c = -u @ n
    return math.pi * tip.young_modulus * p**3 / (3.0 * c * c), p, c


def _oracle_torque(backend, ctrl, plant, t, q, wrench):
    if backend == "python":
        s = Sensors()
        s._set(np.asarray(wrench, float), t)
        return np.array(ctrl(t, q.copy(), np.zeros_like(q), s))
    kc = kernel._compiled_controller(ctrl, plant, kernel.kernel_plant(plant))
    assert kc is not None
    return np.array(kc(t, q, np.zeros_like(q), np.asarray(wrench, float)))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("inside", [False, True])
def test_energy_oracle_curvature_force_is_minus_grad_P(arm, backend, inside):
    r"""The energy-law oracle's normal direction on a sphere is :math:`g_n = -\nabla_q P / f`.

    With F̂ = n the tangential part s = T n vanishes, so the oracle's τ at q̇ = 0, kp = ki = 0 and the
    set-points (f_d, 0) is g(q) − g_n f_d. The potential's gradient carries the term of ∂n/∂q,
    −(2p/3c) J_O4ᵀ H u (MODEL.md §6): a sphere of radius 6 cm makes it a few per cent of the whole, far
    above the finite-difference error, so dropping it (the held-out kernel bug) fails here.
    """
    tip = st.SoftTip(law="energy")
    R = 0.06
    # a posture that presses: the shipped arm's tip near (0.55, 0, ~0.01); the sphere below it (or around it)
    q = np.array([0.674833089755593, -0.8214899200138319, -1.7241394965366579])
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    o4 = np.array(data.oMf[arm.tip_frame_id].translation)
    p_target = 0.002
    if inside:  # the tip inside a bowl: its wall at distance r - p below O4
        center = o4 + np.array([0.0, 0.0, R - (tip.radius - p_target)])
    else:
        center = o4 - np.array([0.0, 0.0, R + tip.radius - p_target])
    center = center + np.array([0.01, 0.0, 0.0])  # off the vertical: n tilted, H u not along n
    surface = st.Surface.sphere(center, R, inside=inside)
    plant = st.Plant(arm, tip, surface)
    P0, p, c = _energy_potential(arm, tip, center, R, inside, q)
    assert 0.0005 < p < 0.004 and 0.5 < c <= 1.0
    f = math.pi * tip.young_modulus * p * p / (c * c)  # ∂P/∂p: the law's normal force N
    h = 1e-7
    grad = np.array([(_energy_potential(arm, tip, center, R, inside, q + h * e)[0]
                      - _energy_potential(arm, tip, center, R, inside, q - h * e)[0]) / (2 * h) for e in np.eye(3)])
    g_n_expected = -grad / f
    f_d = 1.0
    gains = ForceGains(kv=0.0, kp_n=0.0, ki_n=0.0, kp_t=0.0, ki_t=0.0)
    ctrl = make_controller("oracle", arm, plant, gains=gains, setpoints=Setpoints(f_n=f_d, f_t=0.0, ramp=0.0))
    ctrl.reset(arm, q, np.zeros(3))
    wrench = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])  # a reading above the contact threshold (kp = 0: unused)
    tau = _oracle_torque(backend, ctrl, plant, 0.1, q, wrench)
    g = np.array(pin.computeGeneralizedGravity(arm.model, arm.model.createData(), q))
    g_n = (g - tau) / f_d
    np.testing.assert_allclose(g_n, g_n_expected, rtol=1e-5, atol=1e-7)
    # and the curvature term is what makes the difference here: without it the same check fails
    pin.computeJointJacobians(arm.model, data, q)
    J = np.array(pin.getFrameJacobian(arm.model, data, arm.tip_frame_id, pin.LOCAL_WORLD_ALIGNED))
    n = surface.normal_at(o4)
    u = np.array(data.oMf[arm.tip_frame_id].rotation) @ np.array(tip.axis)
    H = surface.hessian(o4)
    k = 2 * p / (3 * c)
    curvature = -k * J[:3].T @ (H @ u)
    assert np.linalg.norm(curvature) > 1e3 * 1e-7 + 1e-5 * np.linalg.norm(g_n_expected)
    assert not np.allclose(g_n - curvature, g_n_expected, rtol=1e-5, atol=1e-7)
    del n
