"""The controllers on the paper scenario: convergence, the damping baseline, determinism (learning: test_adaptive)."""

import math

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, NominalController, Setpoints
from softtip_pin.control.factory import make_controller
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
