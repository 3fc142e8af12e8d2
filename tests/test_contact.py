"""Eq. (1), theta_p, eq. (2), the inverse, the laws' generalized forces: written independently here."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

import softtip_pin as st
from softtip_pin.physics.contact import (
    COS_THETA_MIN,
    SoftTip,
    Surface,
    contact_wrench,
    penetration_for_force,
    restitution_force,
)
from softtip_pin.physics.plant import STICK, Plant
from softtip_pin.robot.kinematics import planar_ik
from softtip_pin.sim import kernel

L = (0.4, 0.3, 0.2)


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_eq1_theta_and_points_at_random_configurations(arm, rng):
    tip = SoftTip(radius=0.015)
    plant = Plant(arm, tip, Surface())
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 3)
        q1, q12, q123 = np.cumsum(q)
        Dx = L[0] * math.cos(q1) + L[1] * math.cos(q12) + L[2] * math.cos(q123)
        Dz = L[0] * math.sin(q1) + L[1] * math.sin(q12) + L[2] * math.sin(q123)
        p_ref = 0.015 - Dz  # eq. (1)
        theta_ref = _wrap(-math.pi / 2 - q123)
        p, theta, o5, op = plant.contact_geometry(q)
        assert p == pytest.approx(p_ref, abs=1e-14)
        assert _wrap(theta - theta_ref) == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(o5, [Dx, 0, 0], atol=1e-14)
        if abs(math.cos(theta_ref)) > 0.05:
            np.testing.assert_allclose(op, [Dx - Dz * math.tan(theta_ref), 0, 0], atol=1e-11)


def test_geometry_on_raised_tilted_plane(arm):
    # a plane through (0, 0, h) rising by alpha: the distance is along its normal
    h, alpha = 0.01, 0.3
    plant = Plant(arm, SoftTip(), Surface.planar(h, alpha))
    q = planar_ik(0.55, 0.2, -1.3)
    o4 = arm.tip_position(q)
    n = np.array([-math.sin(alpha), 0, math.cos(alpha)])
    d = (o4 - [0, 0, h]) @ n
    p, _, o5, _ = plant.contact_geometry(q)
    assert p == pytest.approx(0.015 - d, abs=1e-14)
    assert (o5 - [0, 0, h]) @ n == pytest.approx(0.0, abs=1e-14)


def test_eq2_values(rng):
    for _ in range(100):
        p, th, E = rng.uniform(-1e-3, 5e-3), rng.uniform(-1.2, 1.2), rng.uniform(1e4, 1e6)
        ref = E * math.pi * p * p / math.cos(th) if p > 0 else 0.0
        assert restitution_force(p, th, E) == pytest.approx(ref, rel=1e-14)


@settings(max_examples=200, deadline=None)
@given(f=hs.floats(0.0, 100.0), th=hs.floats(-1.25, 1.25), E=hs.floats(1e3, 1e7))
def test_inverse_round_trips(f, th, E):
    p = penetration_for_force(f, th, E)
    assert restitution_force(p, th, E) == pytest.approx(f, rel=1e-12, abs=1e-300)


def test_paper_worked_example():
    # 1 N, E = 50 000 Pa, theta = 10 deg. The paper prints p ~ 0.58e-5 m ("about 6 um"); that figure
    # does not follow from its own eq. (2): sqrt(f cos(theta) / (E pi)) = 2.50 mm. The equation is the
    # contract (MODEL.md); the printed number takes the root of the numerator only.
    p = penetration_for_force(1.0, math.radians(10.0), 5e4)
    assert p == pytest.approx(math.sqrt(math.cos(math.radians(10)) / (5e4 * math.pi)), rel=1e-15)
    assert p == pytest.approx(2.504e-3, rel=1e-3)
    assert abs(p - 0.58e-5) > 1e-3


@pytest.mark.parametrize("theta", [math.radians(75.0), 1.4, -1.5, math.pi / 2, 3.0])
def test_angles_past_the_bound_are_refused(theta):
    assert math.cos(theta) <= COS_THETA_MIN + 1e-12
    with pytest.raises(st.ParameterError, match="75 deg"):
        restitution_force(1e-3, theta, 1e5)
    with pytest.raises(ValueError, match="theta_p"):
        penetration_for_force(1.0, theta, 1e5)


def test_bad_parameters_name_value_and_range():
    with pytest.raises(st.ParameterError, match=r"young_modulus = -1.0 .*Pa"):
        SoftTip(young_modulus=-1.0)
    with pytest.raises(st.ParameterError, match="radius"):
        SoftTip(radius=0.0)
    with pytest.raises(st.ParameterError, match="law"):
        SoftTip(law="hertz")
    with pytest.raises(st.ParameterError, match="normal"):
        Surface(normal=(0, 0, 0))
    with pytest.raises(st.ParameterError, match="tilt"):
        Surface.planar(tilt=2.0)
    with pytest.raises(st.ParameterError, match="f = -1"):
        penetration_for_force(-1.0, 0.0, 1e5)


def _generalized_contact_force(plant, q):
    """J^T F + Jw^T T at rest, from the plant with zero torque and no gravity or inertia effects."""
    arm = plant.arm
    J = arm.tip_jacobian(q)
    o4 = arm.tip_position(q)
    u = arm.tip_rotation(q)[:, 0]
    n = plant.n
    p = plant.r - n @ (o4 - plant.s0)
    c = -u @ n
    F, T = np.zeros(3), np.zeros(3)
    contact_wrench(plant.law, plant.E, 0.0, p, c, 0.0, u, n, F, T)
    return J[:3].T @ F + J[3:].T @ T


def _potential(q, E=2e5, r=0.015):
    # P = pi E p^3 / (3 cos^2 theta) with p, theta from the closed-form planar kinematics
    q1, q12, q123 = np.cumsum(q)
    Dz = L[0] * math.sin(q1) + L[1] * math.sin(q12) + L[2] * math.sin(q123)
    p = r - Dz
    c = math.cos(-math.pi / 2 - q123)
    return math.pi * E * p**3 / (3 * c * c) if p > 0 else 0.0


def test_energy_law_is_minus_gradient_of_potential(arm, rng):
    plant = Plant(arm, SoftTip(law="energy", young_modulus=2e5), Surface())
    h = 1e-7
    for _ in range(20):
        q = planar_ik(rng.uniform(0.4, 0.6), 0.015 - rng.uniform(1e-4, 4e-3), -math.pi / 2 + rng.uniform(-0.8, 0.8))
        tau = _generalized_contact_force(plant, q)
        grad = np.array([(_potential(q + h * e) - _potential(q - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(tau, -grad, rtol=1e-6, atol=1e-9)


def _curl_ratio(plant, q, h=1e-7):
    D = np.column_stack([(_generalized_contact_force(plant, q + h * e) - _generalized_contact_force(plant, q - h * e))
                         / (2 * h) for e in np.eye(3)])
    return np.linalg.norm(D - D.T) / 2 / np.linalg.norm(D)


def test_seed_law_has_curl_energy_law_does_not(arm):
    # MODEL.md: at p = 2 mm, theta_p = 0.3 rad on the 0.4/0.3/0.2 arm the antisymmetric part of
    # d tau / dq is "about a third of its size" for the seed law. Measured here as
    # ||D - D^T|| / (2 ||D||) (Frobenius) it is 0.10-0.15 over these postures (docs/model.md): the
    # seed law is clearly not a gradient, while the energy law's ratio is rounding-level.
    for x, th in [(0.45, 0.3), (0.45, -0.3), (0.55, 0.3), (0.55, -0.3)]:
        q = planar_ik(x, 0.015 - 0.002, -math.pi / 2 - th)
        seed = _curl_ratio(Plant(arm, SoftTip(law="seed"), Surface()), q)
        energy = _curl_ratio(Plant(arm, SoftTip(law="energy"), Surface()), q)
        assert seed > 0.08
        assert energy < 1e-5


def test_cross3_is_np_cross_to_the_bit():
    from softtip_pin._linalg import cross3

    rng = np.random.default_rng(7)
    for _ in range(2000):
        a = rng.standard_normal(3) * 10.0 ** rng.uniform(-8, 8)
        b = rng.standard_normal(3) * 10.0 ** rng.uniform(-8, 8)
        assert np.array_equal(cross3(a, b), np.cross(a, b))
    assert np.array_equal(cross3([1, 0, 0], [0, 1, 0]), [0.0, 0.0, 1.0])


def _rotated(u, axis, angle):
    """u turned by ``angle`` about the unit ``axis`` (Rodrigues)."""
    return u * math.cos(angle) + np.cross(axis, u) * math.sin(angle) + axis * (axis @ u) * (1 - math.cos(angle))


def _potential_3d(o4, u, n, r, E):
    """P = pi E p^3 / (3 cos^2 theta) of a tip centre o4 and axis u on the plane through 0 with normal n."""
    p, c = r - n @ o4, -(u @ n)
    return math.pi * E * p**3 / (3 * c * c) if p > 0 else 0.0


def test_energy_wrench_is_minus_the_spatial_gradient_of_the_potential(rng):
    # the force is -dP/dO4 and the torque -dP/dphi for a small turn phi of the tip about O4 (u -> u + phi x u),
    # by central differences of the potential written out above, on random planes, depths and angles
    r, E, h = 0.015, 2e5, 1e-7
    for _ in range(30):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        th = rng.uniform(-1.0, 1.0)
        side = np.cross(n, rng.normal(size=3))
        side /= np.linalg.norm(side)
        u = -n * math.cos(th) + side * math.sin(th)
        o4 = n * (r - rng.uniform(1e-4, 3e-3))
        p, c = r - n @ o4, -(u @ n)
        F, Tq = np.zeros(3), np.zeros(3)
        contact_wrench("energy", E, 0.0, p, c, 0.0, u, n, F, Tq)
        grad_x = [(_potential_3d(o4 + h * e, u, n, r, E) - _potential_3d(o4 - h * e, u, n, r, E)) / (2 * h)
                  for e in np.eye(3)]
        grad_phi = [(_potential_3d(o4, _rotated(u, e, h), n, r, E) - _potential_3d(o4, _rotated(u, e, -h), n, r, E))
                    / (2 * h) for e in np.eye(3)]
        np.testing.assert_allclose(F, -np.array(grad_x), rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(Tq, -np.array(grad_phi), rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("law", ["seed", "energy"])
def test_viscous_term_adds_along_the_law_and_the_tip_never_pulls(law):
    E, xi, p, th = 1e5, 20.0, 1e-3, 0.3
    c = math.cos(th)
    n = np.array([0.0, 0.0, 1.0])
    u = np.array([math.sin(th), 0.0, -c])  # link 3 pointing down, 0.3 rad from -n
    elastic = E * math.pi * p * p / (c if law == "seed" else c * c)
    direction = -u if law == "seed" else n
    normal_share = c if law == "seed" else 1.0  # the force's component along n, per newton
    torque_free = np.zeros(3)
    contact_wrench(law, E, 0.0, p, c, 0.0, u, n, np.zeros(3), torque_free)
    for pdot, f_ref in [(0.01, elastic + xi * 0.01),  # pressing in: the damper adds
                        (-0.5 * elastic / xi, 0.5 * elastic),  # leaving slowly: it takes half off
                        (-2.0 * elastic / xi, 0.0),  # leaving fast: the sum would pull; the tip lets go
                        (-1e3, 0.0)]:
        F, Tq = np.zeros(3), np.zeros(3)
        f, normal = contact_wrench(law, E, xi, p, c, pdot, u, n, F, Tq)
        assert f == pytest.approx(f_ref, rel=1e-12, abs=0.0) and f >= 0.0
        assert normal == pytest.approx(f_ref * normal_share, rel=1e-12, abs=0.0)
        np.testing.assert_allclose(F, f_ref * direction, rtol=1e-12, atol=0.0)
        np.testing.assert_array_equal(Tq, torque_free)  # the damper acts along the force only


@pytest.mark.parametrize("backend", ["python", "kernel"])
@pytest.mark.parametrize("law", ["seed", "energy"])
def test_a_tip_leaving_fast_feels_no_force_in_the_plant(arm, law, backend):
    # 0.5 mm deep, O4 moving up at 0.1 m/s: E pi p^2 / cos^k = 0.08 N against xi pdot = -2 N
    q = planar_ik(0.55, 0.015 - 5e-4, -math.pi / 2 - 0.3)
    J = arm.tip_jacobian(q)
    v = np.linalg.solve(J[[0, 2, 4]], [0.0, 0.1, 0.0])  # O4 straight up, the tip not turning
    plant = Plant(arm, SoftTip(law=law, young_modulus=1e5, damping=20.0), Surface())
    if backend == "python":
        s = plant.evaluate(q, v, arm.gravity(q), STICK)
        p, f_c, normal = s.p, s.f_c, s.normal
        np.testing.assert_array_equal(s.force, 0.0)
    elif not kernel.available():
        pytest.skip(f"compiled kernel unavailable: {kernel.unavailable_reason()}")
    else:
        s = kernel.kernel_plant(plant).evaluate(q, v, arm.gravity(q), STICK, np.zeros(2))
        p, f_c, normal = s["p"], s["f_c"], s["normal"]
    assert p == pytest.approx(5e-4, rel=1e-9)
    assert f_c == 0.0 and normal == 0.0
