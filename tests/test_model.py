"""Pinocchio's terms for the shipped arm against the hand-derived closed forms, and
cross-checks (SPD, skew, finite differences, energy rate) on more robots."""

import numpy as np
import pinocchio as pin
import pytest
from planar_closed_form import from_params

import softtip_pin as st

VARIANTS = [
    st.DEFAULT_ARM,
    st.ArmParams(l1=0.25, l2=0.35, l3=0.15, m1=0.4, m2=0.9, m3=0.2, link_radius=0.015, tip_radius=0.02),
    st.ArmParams(l1=0.6, l2=0.2, l3=0.3, m1=2.0, m2=0.3, m3=0.7, link_radius=0.03),
]
N_STATES = 50
# Closed form and Pinocchio agree to rounding; the largest deviation seen is printed by
# test_report_largest_deviation (about 1e-15 relative).
RTOL = 1e-11


def _arm_from_params(tmp_path, params):
    path = tmp_path / "variant.urdf"
    st.write_arm_urdf(path, params)
    return st.load_arm(path)


@pytest.fixture(params=range(len(VARIANTS)), ids=["shipped", "variant_b", "variant_c"])
def planar(request, tmp_path):
    params = VARIANTS[request.param]
    arm = st.load_arm() if request.param == 0 else _arm_from_params(tmp_path, params)
    return arm, from_params(params)


def _states(rng, n=N_STATES):
    for _ in range(n):
        yield rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


_worst: dict[str, float] = {}


def _record(name, err):
    _worst[name] = max(_worst.get(name, 0.0), err)
    return err


def test_mass_matrix_closed_form(planar, rng):
    arm, cf = planar
    for q, _ in _states(rng):
        assert _record("M", _rel(arm.mass_matrix(q), cf.M(q))) < RTOL


def test_coriolis_closed_form(planar, rng):
    arm, cf = planar
    for q, v in _states(rng):
        assert _record("C", _rel(arm.coriolis_matrix(q, v), cf.C(q, v))) < RTOL
        assert _record("Cv+g", _rel(arm.nonlinear_effects(q, v), cf.C(q, v) @ v + cf.g(q))) < RTOL


def test_gravity_closed_form(planar, rng):
    arm, cf = planar
    for q, _ in _states(rng):
        assert _record("g", _rel(arm.gravity(q), cf.g(q))) < RTOL


def test_tip_kinematics_closed_form(planar, rng):
    arm, cf = planar
    for q, _ in _states(rng):
        assert _record("tip", _rel(arm.tip_position(q), cf.tip(q))) < RTOL
        assert _record("J", _rel(arm.tip_jacobian(q), cf.tip_jacobian(q))) < RTOL


def test_closed_form_derivative_of_M_against_fd(rng):
    # the hand-derived dM/dq that builds C is itself checked against finite differences
    cf = from_params(st.DEFAULT_ARM)
    h = 1e-6
    for q, _ in _states(rng, 10):
        dM = cf.dM(q)
        for k in range(3):
            e = np.eye(3)[k] * h
            fd = (cf.M(q + e) - cf.M(q - e)) / (2 * h)
            np.testing.assert_allclose(dM[k], fd, atol=1e-8)


def test_report_largest_deviation(capsys):
    # runs after the closed-form tests in file order; the number goes in the closing note
    if _worst:
        with capsys.disabled():
            print("\nlargest relative deviation Pinocchio vs closed form: "
                  + ", ".join(f"{k}={v:.2e}" for k, v in sorted(_worst.items())))
        assert max(_worst.values()) < RTOL


# --- cross-checks on several robots ------------------------------------------------

ROBOTS = {
    "arm3": (None, "tip"),
    "ur5": (("ur_description", "ur5_robot.urdf"), "tool0"),
    "panda": (("panda_description", "panda.urdf"), "panda_hand"),
}


@pytest.fixture(scope="module", params=list(ROBOTS))
def robot(request):
    where, tip = ROBOTS[request.param]
    path = None if where is None else st.example_robot_urdf(*where)
    return st.load_arm(path, tip_frame=tip)


def _state(robot, rng):
    q = robot.random_configuration(rng)
    v = rng.uniform(-2, 2, robot.nv)
    return q, v


def _Mdot_fd(robot, q, v, h=1e-6):
    qp = pin.integrate(robot.model, q, v * h)
    qm = pin.integrate(robot.model, q, -v * h)
    return (robot.mass_matrix(qp) - robot.mass_matrix(qm)) / (2 * h)


def test_mass_matrix_spd(robot, rng):
    for _ in range(20):
        q, _ = _state(robot, rng)
        M = robot.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0


def test_mdot_minus_2c_skew(robot, rng):
    for _ in range(10):
        q, v = _state(robot, rng)
        N = _Mdot_fd(robot, q, v) - 2 * robot.coriolis_matrix(q, v)
        scale = max(1.0, np.abs(N).max())
        assert np.abs(N + N.T).max() / scale < 1e-7


def test_jacobian_against_fd(robot, rng):
    h = 1e-7
    for _ in range(10):
        q, _ = _state(robot, rng)
        J = robot.tip_jacobian(q)
        for k in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[k] = h
            fd = (robot.tip_position(pin.integrate(robot.model, q, dq))
                  - robot.tip_position(pin.integrate(robot.model, q, -dq))) / (2 * h)
            np.testing.assert_allclose(J[:3, k], fd, atol=1e-7)


def test_jacobian_dot_against_fd(robot, rng):
    # d/dt (J v) at fixed v equals Jdot v (the drift) along q' = v
    h = 1e-6
    for _ in range(10):
        q, v = _state(robot, rng)
        fd = (robot.tip_jacobian(pin.integrate(robot.model, q, v * h)) @ v
              - robot.tip_jacobian(pin.integrate(robot.model, q, -v * h)) @ v) / (2 * h)
        np.testing.assert_allclose(robot.tip_jacobian_dot_times_v(q, v), fd, atol=1e-6)


def test_forward_dynamics_equals_minv(robot, rng):
    for _ in range(10):
        q, v = _state(robot, rng)
        tau = rng.uniform(-5, 5, robot.nv)
        a = robot.forward_dynamics(q, v, tau)
        M = robot.mass_matrix(q)
        ref = np.linalg.solve(M, tau - robot.coriolis_matrix(q, v) @ v - robot.gravity(q))
        np.testing.assert_allclose(a, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_energy_rate_equals_power(robot, rng):
    # d/dt (T + V) = qd^T tau for the free arm: qd^T M qdd + qd^T Mdot qd / 2 + g^T qd
    for _ in range(10):
        q, v = _state(robot, rng)
        tau = rng.uniform(-5, 5, robot.nv)
        a = robot.forward_dynamics(q, v, tau)
        rate = v @ robot.mass_matrix(q) @ a + 0.5 * v @ _Mdot_fd(robot, q, v) @ v + robot.gravity(q) @ v
        assert abs(rate - v @ tau) < 1e-6 * max(1.0, abs(v @ tau))


def test_energy_rate_matches_pinocchio_energies(arm, rng):
    # the same identity with Pinocchio's own energy functions and a central difference in time
    for _ in range(5):
        q, v = _state(arm, rng)
        tau = rng.uniform(-2, 2, arm.nv)
        a = arm.forward_dynamics(q, v, tau)
        h = 1e-5

        def energy(s, q=q, v=v, a=a):
            qs = q + v * s + 0.5 * a * s * s
            vs = v + a * s
            return arm.kinetic_energy(qs, vs) + arm.potential_energy(qs)

        assert abs((energy(h) - energy(-h)) / (2 * h) - v @ tau) < 1e-5


def test_state_validation(arm):
    with pytest.raises(st.StateError, match="3 entries"):
        arm.mass_matrix([0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        arm.gravity([0.0, np.nan, 0.0])


def test_api_names(arm):
    assert arm.nq == arm.nv == 3
    assert arm.joint_names == ("joint1", "joint2", "joint3")
    assert arm.tip_frame == "tip"
    assert arm.urdf_path.endswith("softtip_arm3.urdf")
    assert arm.tip_jacobian(arm.neutral()).shape == (6, 3)
