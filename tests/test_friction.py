"""Coulomb's law on the whole contact force (MODEL.md §2), planar and 3-D, both laws.

Every expectation comes from closed forms (the penetration from planar kinematics, N = E pi p^2 for
the seed law) or from finite differences of positions, never from the plant's own rows.
"""

import math

import numpy as np
import pytest
from plant_helpers import PushController as Push
from plant_helpers import material_point_velocity, push_along_link3

import softtip_pin as st
from softtip_pin.robot.kinematics import planar_ik

L = np.array([0.4, 0.3, 0.2])
R = 0.015
E = 1e5


def _closed_form_p(q):
    return R - float(L @ np.sin(np.cumsum(q)))


def _material_point_velocity(arm, r, k):
    """Velocity of the tip's material point that sits at O5 at sample k (finite differences of positions)."""
    return material_point_velocity(arm, r.q[k], r.v[k], r.o5[k])


@pytest.mark.parametrize("theta", [0.3, 0.6])
def test_seed_law_slips_when_the_whole_force_leaves_the_cone(arm, theta):
    # pushed along link 3, the seed force balances the push and the rolling multiplier is small: the old
    # rule (|lam| <= mu N) would roll. But the surface also carries f_c sin(theta): |T|/N = tan(theta) > mu.
    mu = 0.8 * math.tan(theta)
    q0, tau_c = push_along_link3(arm, theta, E, radius=R)
    r = st.simulate(arm, st.SoftTip(young_modulus=E, friction=mu), st.Surface(), Push(arm, tau_c), q0,
                    duration=0.05, integrator="rk4")
    assert r.success and r.contact.all()
    N0 = E * math.pi * _closed_form_p(q0) ** 2  # seed law: N = f_c cos(theta) = E pi p^2
    assert r.f_n[0] == pytest.approx(N0, rel=1e-12)
    assert abs(r.lam[0, 0]) <= mu * N0, "the old rule, on lambda alone, would have kept rolling here"
    assert r.slip.all(), "the whole tangential force exceeds mu N: the tip must slip"
    p = np.array([_closed_form_p(q) for q in r.q])
    np.testing.assert_allclose(r.f_n, E * math.pi * p**2, rtol=1e-9)  # N, not f_c, is the normal load
    np.testing.assert_allclose(np.abs(r.f_t), mu * r.f_n, rtol=1e-9)
    np.testing.assert_allclose(r.cone_ratio, 1.0, rtol=1e-9)
    # friction opposes the material point's slip: negative power, seen through positions alone
    for k in range(5, len(r) - 5, 5):
        v_mat = _material_point_velocity(arm, r, k)
        assert r.f_t[k] * v_mat[0] < 0.0


@pytest.mark.parametrize("theta", [0.3, 0.6])
def test_seed_law_rolls_inside_the_cone(arm, theta):
    mu = 1.25 * math.tan(theta)
    q0, tau_c = push_along_link3(arm, theta, E, radius=R)
    r = st.simulate(arm, st.SoftTip(young_modulus=E, friction=mu), st.Surface(), Push(arm, tau_c), q0,
                    duration=0.05, integrator="rk4")
    assert r.success and r.contact.all() and not r.slip.any()
    assert np.all(r.cone_ratio <= 1.0)
    # |T| / N = tan(theta_p) plus the small rolling multiplier
    ratio = np.abs(r.f_t) / r.f_n
    assert abs(ratio[0] - math.tan(theta)) < 0.05 * math.tan(theta)
    # (the tip hardly moves here; test_plant's rolling test checks the still material point on a real roll)


def test_frictionless_plane_transmits_no_tangential_force(arm):
    q0, tau_c = push_along_link3(arm, 0.4, E, radius=R)
    r = st.simulate(arm, st.SoftTip(young_modulus=E, friction=0.0), st.Surface(), Push(arm, tau_c), q0,
                    duration=0.05, integrator="rk4")
    assert r.success and r.contact.all()
    assert np.all(r.f_t == 0.0) and np.all(r.f_t2 == 0.0)
    p = np.array([_closed_form_p(q) for q in r.q])
    np.testing.assert_allclose(r.f_n, E * math.pi * p**2, rtol=1e-9)
    # the multiplier cancels the seed force's own tangential part: lam = -f_c sin(theta) along t1
    s = -np.cos(np.cumsum(r.q, axis=1)[:, 2])  # t1 . (-u)
    np.testing.assert_allclose(r.lam[:, 0], -r.f_c * s, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("law", ["seed", "energy"])
def test_slip_power_is_negative_for_both_laws(arm, law):
    # a hard sideways push at theta = 0.3: the tip slides; the friction power T . v_slip < 0 throughout
    mu = 0.3
    q0 = planar_ik(0.55, R - 0.002, -math.pi / 2 - 0.3)
    J = arm.tip_jacobian(q0)
    tau_c = J[:3].T @ (1.0 * arm.tip_rotation(q0)[:, 0]) + J[0] * 0.8
    r = st.simulate(arm, st.SoftTip(young_modulus=E, friction=mu, law=law), st.Surface(), Push(arm, tau_c), q0,
                    duration=0.3, integrator="rk4")
    s = np.flatnonzero(r.slip & r.contact)
    assert s.size > 100
    np.testing.assert_allclose(np.hypot(r.f_t[s], r.f_t2[s]), mu * r.f_n[s], rtol=1e-9)
    for k in s[5:-5:10]:
        v_mat = _material_point_velocity(arm, r, k)
        assert r.f_t[k] * v_mat[0] < 0.0
    assert np.all(r.cone_ratio[r.contact & ~r.slip] <= 1 + 1e-9)


def test_tilted_plane_cone_uses_the_true_surface(arm):
    # on a plane tilted by 0.5 rad the true split of the whole force decides the cone
    tilt = 0.5
    surface = st.Surface.planar(0.0, tilt, pivot_x=0.55)
    n, t1 = surface.n, surface.t1
    q0 = planar_ik(0.55, R / math.cos(tilt) - 0.001, -math.pi / 2 - 0.1)
    J = arm.tip_jacobian(q0)
    tau_c = J[:3].T @ (1.0 * arm.tip_rotation(q0)[:, 0])
    r = st.simulate(arm, st.SoftTip(young_modulus=E, friction=0.5), surface, Push(arm, tau_c), q0, duration=0.05,
                    integrator="rk4")
    assert r.contact.all()
    for k in range(0, len(r), 10):
        # the whole force in world axes, from the wrist reading of the next sample and the tip rotation
        u = arm.tip_rotation(r.q[k])[:, 0]
        F = -u * r.f_c[k] + t1 * r.lam[k, 0]
        assert F @ n == pytest.approx(r.f_n[k], rel=1e-12)
        assert F @ t1 == pytest.approx(r.f_t[k], rel=1e-12, abs=1e-14)
        assert abs(r.f_t[k]) <= 0.5 * r.f_n[k] * (1 + 1e-9)
    assert r.slip.any()  # link 3 is 0.6 rad from the tilted normal: tan 0.6 = 0.68 > 0.5


def test_ur5_slip_in_3d_obeys_coulomb_on_both_tangents():
    arm = st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")
    q0 = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])  # tool0's z axis points down
    tip = st.SoftTip(radius=R, young_modulus=E, axis=(0, 0, 1), friction=0.4)
    o4 = arm.tip_position(q0)
    surface = st.Surface(point=(0, 0, o4[2] - R + 0.002), normal=(0, 0, 1))
    J = arm.tip_jacobian(q0)
    tau_c = J[:3].T @ np.array([0.6, 0.5, -1.0])  # down and sideways along both tangents
    r = st.simulate(arm, tip, surface, Push(arm, tau_c, kv=6.0), q0, duration=0.2, integrator="rk4")
    s = np.flatnonzero(r.slip & r.contact)
    assert s.size > 50
    T = np.column_stack([r.f_t, r.f_t2])
    np.testing.assert_allclose(np.linalg.norm(T[s], axis=1), 0.4 * r.f_n[s], rtol=1e-9)
    for k in s[5:-5:10]:
        v_mat = _material_point_velocity(arm, r, k)[:2]  # t1 = +x, t2 = +y for this plane
        c = T[k] @ v_mat / (np.linalg.norm(T[k]) * np.linalg.norm(v_mat))
        assert c < -0.99, "friction must oppose the slip velocity"
