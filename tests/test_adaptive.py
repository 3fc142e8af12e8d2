"""Learning the contact geometry: the rolling residual, its gradient, the rate bound, and the unknown cases."""

import math

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.control.adaptive import AdaptiveController, MiFRENNController
from softtip_pin.control.contact_id import MiFRENNSettings, plane_from_angle, rolling_residual
from softtip_pin.control.controllers import NominalContact
from softtip_pin.control.factory import CONTROLLERS, make_controller
from softtip_pin.sim.scenario import PAPER, run_scenario
from softtip_pin.studies.metrics import summarize

PFF = {"gains.ki_n": 0.0, "gains.ki_t": 0.0}
N0, T10 = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])


@pytest.mark.parametrize("tilt", [-0.4, 0.0, 0.3])
def test_plane_from_angle_is_the_planar_tilt(tilt):
    sf = st.Surface.planar(tilt=tilt)
    n, t1 = plane_from_angle(N0, T10, -tilt)
    np.testing.assert_allclose(n, sf.n, atol=1e-15)
    np.testing.assert_allclose(t1, sf.t1, atol=1e-15)


@pytest.mark.parametrize("tilt,radius", [(0.3, 0.015), (-0.3, 0.018), (0.1, 0.012)])
def test_rolling_residual_is_the_plants_rolling_row(arm, rng, tilt, radius, ):
    # independent re-derivation: the plant's own rolling row A (plant.rolling_rows) applied to q_dot
    # equals the residual at the true plane and lever, for any velocity; it vanishes on A's null space
    import pinocchio as pin

    surface = st.Surface.planar(height=0.0, tilt=tilt, pivot_x=0.55)
    plant = st.Plant(arm, st.SoftTip(radius=radius), surface)
    q = st.planar_ik(0.55, radius * 0.9 / math.cos(tilt), -math.pi / 2 - 0.2, (0.4, 0.3, 0.2))
    J = pin.computeFrameJacobian(arm.model, arm.model.createData(), q, arm.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
    o4 = arm.tip_position(q)
    d = float(surface.n @ (o4 - surface.s0))
    A = plant.rolling_rows(J, d)[0]
    n_hat, t1_hat = plane_from_angle(N0, T10, -tilt)
    r_hat = 0.015
    for _ in range(5):
        v = rng.normal(size=3)
        eps, _, _ = rolling_residual(n_hat, t1_hat, r_hat, d / r_hat - 1.0, J[:3] @ v, float(J[4] @ v))
        assert eps == pytest.approx(float(A @ v), rel=1e-12, abs=1e-15)
    null = np.linalg.svd(A[None, :])[2][1:]
    for v in null:
        eps, _, _ = rolling_residual(n_hat, t1_hat, r_hat, d / r_hat - 1.0, J[:3] @ v, float(J[4] @ v))
        assert abs(eps) < 1e-14


def test_residual_derivatives_match_finite_differences(rng):
    v4, wb, r = rng.normal(size=3), float(rng.normal()), 0.015
    for psi, delta in ((0.0, 0.0), (0.3, -0.1), (-0.7, 0.2)):
        n, t1 = plane_from_angle(N0, T10, psi)
        _, s_psi, s_delta = rolling_residual(n, t1, r, delta, v4, wb)
        h = 1e-6
        ep = rolling_residual(*plane_from_angle(N0, T10, psi + h), r, delta, v4, wb)[0]
        em = rolling_residual(*plane_from_angle(N0, T10, psi - h), r, delta, v4, wb)[0]
        assert s_psi == pytest.approx((ep - em) / (2 * h), rel=1e-7)
        ep = rolling_residual(n, t1, r, delta + h, v4, wb)[0]
        em = rolling_residual(n, t1, r, delta - h, v4, wb)[0]
        assert s_delta == pytest.approx((ep - em) / (2 * h), rel=1e-7)


def test_the_rate_is_clipped_to_the_decrease_bound(arm):
    # one step with the same data: inside the bound the residual shrinks; unclipped past it, it grows
    v4, wb = np.array([0.004, 0.0, -0.003]), 0.2
    for clip, shrinks in ((True, True), (False, False)):
        ctrl = AdaptiveController(arm, MiFRENNSettings(rate=1e9, clip=clip, knowledge=0.0))
        x = np.zeros(2)
        eps0, s_psi, s_delta = rolling_residual(ctrl.n_hat, ctrl.t1_hat, 0.015, 0.0, v4, wb)
        used = ctrl.step_estimate(x, eps0, (s_psi, s_delta))
        bound = 2.0 / (s_psi**2 + s_delta**2)
        assert used == pytest.approx(0.5 * bound if clip else 1e9)
        psi, delta = ctrl.estimate(x)
        eps1 = rolling_residual(*plane_from_angle(N0, T10, psi), 0.015, delta, v4, wb)[0]
        assert (abs(eps1) < abs(eps0)) == shrinks


def test_network_descent_uses_the_same_bound(arm):
    ctrl = MiFRENNController(arm, MiFRENNSettings(rate=1e9))
    x = np.array([0.2, 0.8])
    s = (0.003, -0.002)
    phi = ctrl.network.firing(x)
    # the plane angle ignores the force (plane_inputs): its share of the bound is the angle's memberships alone,
    # sum_i abar_i^2 (abar: the angle's memberships normalised), the lever's the whole |phi|^2
    mu = ctrl.network.memberships(x)[0]
    q_psi = float(np.sum((mu / mu.sum()) ** 2))
    used = ctrl.step_estimate(x, 1e-3, s)
    assert used == pytest.approx(0.5 * 2.0 / (s[0] ** 2 * q_psi + s[1] ** 2 * float(phi @ phi)), rel=1e-12)
    # reading the force too: the plain bound 2 / (|s|^2 |phi|^2)
    ctrl = MiFRENNController(arm, MiFRENNSettings(rate=1e9, plane_inputs=("angle", "force")))
    used = ctrl.step_estimate(x, 1e-3, s)
    assert used == pytest.approx(0.5 * 2.0 / ((s[0] ** 2 + s[1] ** 2) * float(phi @ phi)), rel=1e-12)


def test_the_learned_plane_angle_does_not_depend_on_the_force(arm):
    # learning at the pressing forces (0.5-1 f_d) must carry to f_d unchanged: the plane is geometry
    ctrl = MiFRENNController(arm, MiFRENNSettings())
    for f in (0.5, 0.7, 0.9):
        ctrl.step_estimate(np.array([0.3, f]), 2e-4, (-1e-3, 0.0), fraction=0.5)
    psi = [ctrl.estimate(np.array([0.3, f]))[0] for f in (0.0, 0.6, 1.04, 2.0, 5.0)]
    assert psi[0] != 0.0 and max(psi) - min(psi) <= 1e-15 * abs(psi[0])
    beta = ctrl.network.beta[0].reshape(ctrl.network.sizes)
    assert np.all(beta == beta[:, :1])  # tied along the force's sets


def test_knowledge_is_the_inverse_of_eq_2_at_each_rule_centre():
    w, E, r, f_d = 0.7, 1.0e5, 0.015, 1.0
    net = MiFRENNSettings(knowledge=w, young_modulus=E).build(r, f_d)
    for k, c in enumerate(net.rule_centers):
        p = st.penetration_for_force(c[1], c[0], E)  # the contact module's own inverse of eq. (2)
        assert net.beta[1, k] == pytest.approx(-w * p / r, rel=1e-12, abs=1e-15)
        assert net.beta[0, k] == 0.0  # the plane prior: the assumed plane


def test_adaptive_is_a_controller_choice(arm):
    assert "adaptive" in CONTROLLERS
    c = make_controller("adaptive", arm, nominal=NominalContact())
    assert isinstance(c, AdaptiveController)
    tau = c(0.0, np.zeros(3), np.zeros(3), st.Sensors())
    assert tau.shape == (3,) and np.all(np.isfinite(tau))


@pytest.mark.parametrize("controller", ["adaptive", "mifrenn"])
def test_learning_identifies_an_unknown_tilt_without_integral_action(arm, controller):
    # P+FF on a plane tilted by 0.3 rad that the controller assumes flat: the nominal split is wrong,
    # so nominal keeps an error; the learned plane is the true one and the true forces converge
    sc = PAPER.with_(surface_tilt=0.3, duration=2.5, **PFF)
    learned = run_scenario(sc, controller, arm=arm)
    nominal = run_scenario(sc, "nominal", arm=arm)
    s, sn = summarize(learned), summarize(nominal)
    assert s["converged"] and not sn["converged"], (s, sn)
    assert learned.internals["psi_hat"][-1] == pytest.approx(-0.3, abs=0.01)
    assert s["final_e_n"] < 0.1 * sn["final_e_n"] and s["final_e_t"] < 0.1 * sn["final_e_t"]


@pytest.mark.slow
def test_a_too_large_rate_is_clipped_and_stays_stable_while_unclipped_diverges(arm):
    sc = PAPER.with_(surface_tilt=0.3, duration=2.0, **PFF, **{"mifrenn.rate": 1e8})
    clipped = run_scenario(sc, "mifrenn", arm=arm)
    unclipped = run_scenario(sc.with_(**{"mifrenn.clip": False}), "mifrenn", arm=arm)
    assert clipped.success and summarize(clipped)["converged"]
    used = clipped.internals["rate_used"]
    # the bound binds in the fast part (341 of 1474 updates when measured); the slow rest uses 1e8 as asked
    assert np.sum((used > 0) & (used < 1e8)) > 100
    bad = summarize(unclipped)
    assert not unclipped.success or not bad["converged"]


@pytest.mark.slow
@pytest.mark.parametrize("changes", [{"tip.law": "energy", "surface_tilt": 0.3},
                                     {"surface_tilt": -0.3, "tip.radius": 0.018}])
def test_the_done_when_cases_converge(arm, changes):
    r = run_scenario(PAPER.with_(**PFF, **changes), "mifrenn", arm=arm)
    s = summarize(r)
    assert r.success and s["converged"], s
    assert s["max_e_n_tail"] < 0.02 and s["max_e_t_tail"] < 0.02


@pytest.mark.parametrize("tilt,ki", [(0.6, 0.0), (-0.8, None)])
@pytest.mark.parametrize("controller", ["adaptive", "mifrenn"])
def test_the_learners_reach_the_oracles_edge(arm, controller, tilt, ki):
    # issue 18: past e* = atan((mu f_d - l_d)/(f_d + mu l_d)) = 0.49 rad the prior's command leaves the true
    # cone; held inside the worst-case prior's cone until the plane is learned, both converge, and the
    # network's plane angle (not reading the force) reaches the true one at -0.8 (it stalled 40 mrad short)
    sc = PAPER.with_(surface_tilt=tilt, duration=3.0, **({} if ki is None else {"gains.ki_n": ki, "gains.ki_t": ki}))
    r = run_scenario(sc, controller, arm=arm, backend="python")
    s = summarize(r)
    assert s["converged"], (s["final_e_n"], s["final_e_t"])
    assert abs(r.internals["psi_hat"][-1] + tilt) < 5e-3  # the assumed plane turned onto the true one
    # the hold: the regulated tangent set-point (f_t_meas + e_t) held under lambda_d early, then released
    held = r.f_t_des - (r.internals["f_t_meas"] + r.internals["e_t"])
    assert np.nanmax(held) > 0.05 and np.all(np.abs(held[-100:]) < 1e-12)


def test_the_cone_hold_in_closed_form(arm):
    # |lambda| <= f_d tan(max(0, atan(mu_hat) - u)), u = normal_prior_bound max(0, 1 - travel / learn_travel)
    st_ = MiFRENNSettings(normal_prior_bound=0.3, learn_travel=1e-3, friction=0.6)
    c = AdaptiveController(arm, st_)
    assert c.tangent_target(1.0, 0.3) == pytest.approx(math.tan(math.atan(0.6) - 0.3), rel=1e-14)
    assert c.tangent_target(1.0, -0.3) == pytest.approx(-math.tan(math.atan(0.6) - 0.3), rel=1e-14)
    assert c.tangent_target(1.0, 0.1) == 0.1  # inside: untouched
    c._travel = 5e-4  # half learned: u = 0.15
    assert c.tangent_target(2.0, 0.9) == pytest.approx(2.0 * math.tan(math.atan(0.6) - 0.15), rel=1e-14)
    c._travel = 2e-3  # learned: no hold left but the nominal cone itself
    assert c.tangent_target(1.0, 0.3) == 0.3
    assert AdaptiveController(arm, MiFRENNSettings(normal_prior_bound=0.8)).tangent_target(1.0, 0.3) == 0.0  # no margin
    assert AdaptiveController(arm, MiFRENNSettings(normal_prior_bound=0.0)).tangent_target(1.0, 0.3) == 0.3  # no hold


# --- issue 28: the slide's normal, the bound's rolling gate, normal_identified, force-velocity ----------------


def test_slide_normal_recovers_the_normal_and_the_friction_of_a_coulomb_slide():
    # f = N n - mu N v_hat with v_hat tangent: f - (f.v)v = N n exactly (docs/mifrenn.md §10), any N, mu, direction
    from softtip_pin.control.contact_id import slide_normal

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        t = np.cross(n, rng.normal(size=3))
        t /= np.linalg.norm(t)
        N, mu, speed = rng.uniform(0.1, 3.0), rng.uniform(0.05, 2.0), rng.uniform(1e-3, 0.1)
        n_m, mu_m = slide_normal(N * n - mu * N * t, speed * t)
        assert np.allclose(n_m, n, atol=1e-12) and abs(mu_m - mu) < 1e-12


def test_the_rolling_gate_follows_the_normal_prior_bound():
    # pressing with the estimate off by e: |eps| / |s| = tan|e| (docs/mifrenn.md §9); at mu = 2, e = -0.9 (inside the
    # cone, the tip sticks) the old gate of 1 (45 deg) rejected every press; tan(B) with B >= 0.9 learns it
    from softtip_pin.sim.scenario import PAPER, run_scenario
    from softtip_pin.studies.metrics import summarize

    sc = PAPER.with_(surface_tilt=-0.9, duration=3.0, **{"tip.friction": 2.0})
    r = run_scenario(sc, "adaptive")
    s = summarize(r)
    assert abs(r.internals["psi_hat"][-1] - 0.9) < 5e-3  # psi = -e
    assert s["normal_identified"] and s["converged"]
    # a bound below the error: the presses are rejected, and the summary says the normal was not identified
    r = run_scenario(sc.with_(**{"mifrenn.normal_prior_bound": 0.5}), "adaptive")
    s = summarize(r)
    assert not s["normal_identified"] and "rejected" in s["normal_identified_why"]
    assert r.internals["rejected_travel"][-1] > r.internals["learned_travel"][-1]


def test_no_learning_reports_the_normal_not_identified():
    from softtip_pin.sim.scenario import PAPER, run_scenario
    from softtip_pin.studies.metrics import summarize

    s = summarize(run_scenario(PAPER.with_(surface_tilt=0.3, duration=1.0, **{"mifrenn.learn": False}), "mifrenn"))
    assert s["normal_identified"] is False and "off" in s["normal_identified_why"]


@pytest.mark.parametrize("controller", ["force-velocity", "adaptive", "mifrenn"])
def test_slide_learning_kernel_matches_python_bit_for_bit(controller):
    # mu = 1, e = +0.985 > atan(mu): the first press slides; the slide's normal is learned on both backends alike
    from softtip_pin.sim import kernel
    from softtip_pin.sim.scenario import PAPER, run_scenario

    if not kernel.available():
        pytest.skip("compiled kernel unavailable")
    sc = PAPER.with_(surface_tilt=0.985, duration=0.45, **{"tip.friction": 1.0})
    a, b = run_scenario(sc, controller, backend="python"), run_scenario(sc, controller, backend="kernel")
    assert b.meta["controller_compiled"]
    assert np.isfinite(a.internals["slide_friction"]).sum() > 10  # it did slide, and learned from it
    for k in ("psi_hat", "learned_travel", "slide_friction", "e_n", "e_t"):
        assert np.array_equal(a.internals[k], b.internals[k], equal_nan=True), k
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
    # the slide's measured friction is the plant's mu (quasi-static Coulomb: docs/mifrenn.md §10)
    mu = a.internals["slide_friction"]
    assert abs(float(np.nanmedian(mu)) - 1.0) < 0.2
