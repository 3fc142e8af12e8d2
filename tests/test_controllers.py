"""The controllers on the paper scenario: convergence, the damping baseline, determinism (learning: test_adaptive)."""

import math

import numpy as np
import pytest
from plant_helpers import material_point_velocity

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, NominalContact, NominalController, Setpoints
from softtip_pin.control.factory import make_controller
from softtip_pin.robot.kinematics import planar_ik
from softtip_pin.sim.scenario import PAPER, run_scenario
from softtip_pin.studies.metrics import summarize

SETTLE_BY = 1.5  # [s] the paper scenario settles both forces inside 2 % of f_d by then (docs/results.md)


@pytest.fixture(scope="module")
def runs(arm):
    return {c: run_scenario(PAPER, c, arm=arm, integrator="heun") for c in ("mifrenn", "oracle", "damping")}


@pytest.mark.parametrize("controller", ["mifrenn", "oracle"])
def test_paper_scenario_converges(runs, controller):
    r = runs[controller]
    s = summarize(r)
    assert r.success and s["converged"], s
    assert s["settling"] < SETTLE_BY
    after = r.t >= SETTLE_BY
    band = 0.02 * PAPER.setpoints.f_n
    assert np.all(np.abs(r.f_n_des[after] - r.f_n[after]) < band)
    assert np.all(np.abs(r.f_t_des[after] - r.f_t[after]) < band)
    assert s["cone_held"]


def test_damping_alone_does_not_regulate(runs):
    r = runs["damping"]
    s = summarize(r)
    assert not s["converged"]
    assert np.abs(r.f_n_des[-500:] - r.f_n[-500:]).min() > 0.5 * PAPER.setpoints.f_n


def test_learning_is_deterministic(arm):
    a = run_scenario(PAPER.with_(duration=1.0), "mifrenn", arm=arm, integrator="heun")
    b = run_scenario(PAPER.with_(duration=1.0), "mifrenn", arm=arm, integrator="heun")
    np.testing.assert_array_equal(a.internals["beta"], b.internals["beta"])
    np.testing.assert_array_equal(a.f_n, b.f_n)


def test_on_the_known_plane_the_rigid_prior_needs_no_learning(arm):
    # with N and T regulated along the true plane, the nominal split is right on the known plane:
    # P+FF nominal converges there, and the learning controllers keep the assumed plane (psi_hat ~ 0)
    pff = PAPER.with_(**{"gains.ki_n": 0.0, "gains.ki_t": 0.0, "duration": 3.0})
    assert summarize(run_scenario(pff, "nominal", arm=arm, integrator="heun"))["converged"]
    r = run_scenario(pff, "adaptive", arm=arm, integrator="heun")
    assert summarize(r)["converged"] and abs(r.internals["psi_hat"][-1]) < 5e-3


def test_gravity_compensation_holds_the_arm_in_free_space(arm):
    # out of contact the force terms push towards the surface; with no set-point (damping) the arm stays
    ctrl = make_controller("damping", arm)
    q0 = np.array([0.3, -0.4, -1.0])
    r = st.simulate(arm, st.SoftTip(), st.Surface.planar(height=-2.0), ctrl, q0, duration=1.0)
    np.testing.assert_allclose(r.q[-1], q0, atol=1e-9)


def test_sign_convention_static_push(arm):
    # a nominal controller on a rigid-like situation: at theta_p = 0 the nominal and true normal
    # directions coincide, so F = f_d gives f_n = f_d in steady state (sign of -j_n F)
    sc = PAPER.with_(theta_p0=0.0, **{"setpoints.f_t": 0.0, "gains.ki_n": 0.0, "gains.ki_t": 0.0, "duration": 3.0})
    r = run_scenario(sc, "nominal", arm=arm, integrator="heun")
    assert r.f_n[-1] == pytest.approx(1.0, abs=2e-3)


def test_setpoints_and_gains_validation(arm):
    with pytest.raises(st.ParameterError, match="f_n"):
        Setpoints(f_n=-1.0)
    with pytest.raises(st.ParameterError, match="kv"):
        ForceGains(kv=-1.0)
    with pytest.raises(st.ParameterError, match="oracle"):
        make_controller("oracle", arm)  # the oracle needs the true plant
    with pytest.raises(st.ParameterError, match="controller"):
        make_controller("pid", arm)
    s = Setpoints(f_n=2.0, f_t=0.5, ramp=1.0, steps=((3.0, 1.0, 0.1),))
    assert s(0.0) == (0.0, 0.0) and s(1.0) == (2.0, 0.5) and s(3.5) == (1.0, 0.1)
    assert s(0.5)[0] == pytest.approx(1.0)
    assert isinstance(make_controller("nominal", arm), NominalController)
    assert math.isfinite(make_controller("nominal", arm)(0.0, np.zeros(3), np.zeros(3), st.Sensors())[0])


def _ur5():
    return st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")


@pytest.mark.parametrize("robot", ["arm3", "ur5"])
@pytest.mark.parametrize("tilt", [0.0, 0.4])
def test_nominal_rolling_row_is_the_rigid_contact_points_velocity(arm, robot, tilt):
    # the rigid nominal tip touches the assumed plane at P = O4 - r_hat n_hat, a point of the tip link;
    # its velocity along t1_hat (by finite differences of its position along v) is the row times v
    a = arm if robot == "arm3" else _ur5()
    n_hat = np.array([-math.sin(tilt), 0.0, math.cos(tilt)])
    t1_hat = np.cross([0.0, 1.0, 0.0], n_hat)
    t1_hat /= np.linalg.norm(t1_hat)
    r_hat = 0.02
    ctrl = NominalController(a, nominal=NominalContact(radius=r_hat, normal=tuple(n_hat)))
    rng = np.random.default_rng(3)
    lever = []
    for _ in range(10):
        q = a.random_configuration(rng)
        v = rng.normal(size=a.nv)
        row = ctrl.nominal_rolling_row(a.tip_jacobian(q))
        v_p = material_point_velocity(a, q, v, a.tip_position(q) - r_hat * n_hat)
        assert row @ v == pytest.approx(t1_hat @ v_p, rel=1e-7, abs=1e-10)
        lever.append(abs(t1_hat @ (v_p - a.tip_jacobian(q)[:3] @ v)))  # P's velocity minus O4's
    assert max(lever) > 0.01  # the tip turns in these samples: the row is not O4's velocity


def _torque_after_one_period(arm, q, force_world, **gains):
    """The nominal law's torque at its second call (dt = 10 ms after the first) under a constant wrist reading."""
    g = ForceGains(kv=0.0, **{"kp_n": 0.5, "ki_n": 1.0, "kp_t": 0.5, "ki_t": 1.0, **gains})
    ctrl = NominalController(arm, gains=g, setpoints=Setpoints(f_n=1.0, f_t=0.3, ramp=0.0))
    sensors = st.Sensors()
    sensors._set(np.r_[arm.tip_rotation(q).T @ force_world, np.zeros(3)], 0.0)  # the reading in the tip frame
    v = np.zeros(arm.nv)
    ctrl(0.0, q, v, sensors)  # the first call: dt = 0, the integrals stay 0
    return ctrl(0.01, q, v, sensors)


def test_each_loop_uses_its_own_gains(arm):
    # tau = g - j_n F - a Lam with F = f_d + kp_n e_n + ki_n e_n dt and Lam = lam_d + kp_t e_t + ki_t e_t dt
    # (docs/controllers.md): changing one gain moves tau along its own loop's direction by exactly that much.
    # Measured (flat assumed plane): f_n = 0.8 N, f_t = 0.1 N, so e_n = 0.2 N and e_t = 0.2 N; dt = 0.01 s
    q = planar_ik(0.55, 0.013, -math.pi / 2 - 0.3)
    Fw = np.array([0.1, 0.0, 0.8])
    J = arm.tip_jacobian(q)
    j_n = J[:3].T @ np.array([0.0, 0.0, 1.0])
    a = NominalController(arm).nominal_rolling_row(J)  # checked against the contact point's velocity above
    e_n = e_t = 0.2
    dt = 0.01

    def diff(**change):
        return _torque_after_one_period(arm, q, Fw, **change) - _torque_after_one_period(arm, q, Fw)

    np.testing.assert_allclose(diff(ki_t=7.0), -a * (6.0 * e_t * dt), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(diff(ki_n=7.0), -j_n * (6.0 * e_n * dt), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(diff(kp_t=2.0), -a * (1.5 * e_t), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(diff(kp_n=2.0), -j_n * (1.5 * e_n), rtol=1e-9, atol=1e-14)
    tau = _torque_after_one_period(arm, q, Fw)
    F = 1.0 + 0.5 * e_n + 1.0 * e_n * dt
    Lam = 0.3 + 0.5 * e_t + 1.0 * e_t * dt
    np.testing.assert_allclose(tau, arm.gravity(q) - j_n * F - a * Lam, rtol=1e-9, atol=1e-12)


def test_integrators_run_only_in_contact(arm):
    # anti-windup: a reading below the contact threshold (here none at all) leaves both integrals at zero,
    # so the integral gains change nothing; the errors e_n = f_d and e_t = lam_d are as large as they get
    q = planar_ik(0.55, 0.013, -math.pi / 2 - 0.3)
    free = np.zeros(3)
    tau = _torque_after_one_period(arm, q, free)
    np.testing.assert_array_equal(_torque_after_one_period(arm, q, free, ki_n=9.0, ki_t=9.0), tau)
    in_contact = np.array([0.0, 0.0, 0.05])  # 50 mN: above the 20 mN threshold
    assert np.abs(_torque_after_one_period(arm, q, in_contact, ki_n=9.0) -
                  _torque_after_one_period(arm, q, in_contact)).max() > 1e-4
