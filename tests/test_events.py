"""Contact events (softtip_pin.physics.events, kernel/include/softtip/events.hpp) against references built here.

* The friction cone's tolerance: a whole tangential force 1e-7 (relative) outside Coulomb's cone
  starts a slip, one 1e-11 outside it (rounding) does not, on either backend.
* The slip-stop instant: a tip sliding on the plane, decelerated by friction, stops inside a step;
  the step must locate that instant and finish rolling. The reference integrates the sliding phase
  in 2000 fine steps to find the instant, then slides exactly to it, projects onto rolling and rolls
  to the end of the step in fine steps.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from plant_helpers import push_along_link3

import softtip_pin as st
from softtip_pin.physics import events
from softtip_pin.physics.integrators import step
from softtip_pin.physics.plant import SLIP, STICK, Plant
from softtip_pin.sim import kernel

E, R, THETA = 1e5, 0.015, 0.3
DT = 1e-3
BACKENDS = ["python", pytest.param("kernel", marks=pytest.mark.skipif(
    not kernel.available(), reason="compiled kernel unavailable"))]


def _pressed(arm):
    """A tip at theta_p = 0.3 pressed by 1 N along link 3 at the depth where eq. (2) balances it (at rest)."""
    q0, tau_c = push_along_link3(arm, THETA, E, 1.0, R)
    return q0, arm.gravity(q0) + tau_c


def _constant(tau):
    return lambda t, q, v, sensors: tau


@pytest.mark.parametrize("excess,slips", [(1e-7, True), (1e-11, False), (-1e-7, False)])
def test_cone_is_left_beyond_rounding_only(excess, slips):
    mu, N = 0.3, 0.95
    ev = SimpleNamespace(tangent=np.array([0.6, 0.8]) * mu * N * (1.0 + excess), normal=N)
    d = events.cone_broken(ev, mu)
    assert (d is not None) == slips
    if slips:
        np.testing.assert_allclose(d, [-0.6, -0.8], rtol=1e-15)  # against the force the surface would supply


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("excess,slips", [(1e-7, True), (1e-11, False), (-1e-7, False)])
def test_rollout_slips_when_the_force_is_just_outside_the_cone(arm, backend, excess, slips):
    # at rest in contact the first step rolls; its whole tangential force T sets mu = |T| / (N (1 + excess))
    q0, tau = _pressed(arm)
    probe = Plant(arm, st.SoftTip(young_modulus=E), st.Surface()).evaluate(q0, np.zeros(3), tau, STICK)
    ratio = math.hypot(*probe.tangent) / probe.normal
    assert 0.2 < ratio < 0.4  # about tan(theta_p): the seed force's own tangential part
    mu = ratio / (1.0 + excess)
    r = st.simulate(arm, st.SoftTip(young_modulus=E, friction=mu), st.Surface(), _constant(tau), q0,
                    duration=DT, dt=DT, backend=backend)
    assert r.contact[0]
    assert bool(r.slip[0]) == slips
    # rolling: |T| / (mu N) is the excess itself; slipping: friction is on the cone, |T| = mu N
    assert r.cone_ratio[0] == pytest.approx(1.0 if slips else 1.0 + excess, rel=1e-12)


def _sliding(arm, fraction, mu=0.6):
    """(plant, q0, v0, tau): the pressed tip sliding along +x, friction stopping it at ``fraction`` of a step."""
    q0, tau = _pressed(arm)
    plant = Plant(arm, st.SoftTip(young_modulus=E, friction=mu), st.Surface())
    a = plant.contact_directions(q0)[1][0]  # the rolling row: v_slip = a . v
    sd = np.array([1.0, 0.0])
    v = 1e-3 * a / (a @ a)
    step(plant, "heun", q0, v, tau, SLIP, sd, None, DT)
    decel = (1e-3 - float(plant.state.v_slip @ sd)) / DT  # friction's deceleration of the slip [m/s^2]
    assert 5.0 < decel < 15.0
    return plant, q0, fraction * decel * DT * a / (a @ a), tau


def _fine_stop(plant, q, v, tau, n=2000):
    """The instant the slip velocity reaches zero, from n fine sliding steps over one step."""
    sd = np.array([1.0, 0.0])
    s_prev, h = float(plant.evaluate(q, v, tau, SLIP, sd).v_slip @ sd), DT / n
    for k in range(n):
        q, v = step(plant, "heun", q, v, tau, SLIP, sd, None, h)
        s = float(plant.state.v_slip @ sd)
        if s <= 0.0:
            return (k + s_prev / (s_prev - s)) * h
        s_prev = s
    raise AssertionError("the slip did not stop within the step")


def _fine_reference(plant, q, v, tau, t_stop, n=1000):
    """Slide to t_stop, remove the slip velocity, roll to the end of the step: n fine steps over the step."""
    sd = np.array([1.0, 0.0])
    m = max(1, round(n * t_stop / DT))
    for _ in range(m):
        q, v = step(plant, "heun", q, v, tau, SLIP, sd, None, t_stop / m)
    v = plant.project_to_rolling(q, v)
    m = max(1, round(n * (DT - t_stop) / DT))
    for _ in range(m):
        q, v = step(plant, "heun", q, v, tau, STICK, sd, None, (DT - t_stop) / m)
    return q, v


@pytest.mark.parametrize("fraction", [0.15, 0.8])
def test_slip_stop_instant_is_located_inside_the_step(arm, monkeypatch, fraction):
    plant, q0, v0, tau = _sliding(arm, fraction)
    t_stop = _fine_stop(plant, q0, v0, tau)
    assert abs(t_stop / DT - fraction) < 0.1
    used = []

    def recording_step(*args):
        used.append(args[-1])
        return step(*args)

    monkeypatch.setattr(events, "step", recording_step)
    sd = np.array([1.0, 0.0])
    ev, v, mode, sd = events.start_of_step(plant, q0, v0, tau, SLIP, sd)
    assert mode == SLIP
    q1, v1, mode, _, _ = events.step_with_events(plant, "heun", q0, v, tau, ev, mode, sd, DT, True, math.inf)
    # the whole step, then the slide to the interpolated stop, then the rolling rest of the step
    assert len(used) == 3 and used[0] == DT
    # linear interpolation of the slip velocity: exact to the curvature of v_slip(t), 0.2 % of dt here
    assert used[1] == pytest.approx(t_stop, abs=0.01 * DT)
    assert used[1] + used[2] == pytest.approx(DT, rel=1e-15)
    assert mode == STICK  # the tip rolls from the stop on (well inside the cone: tan 0.3 < 0.6)
    q_ref, _ = _fine_reference(plant, q0, v0, tau, t_stop)
    np.testing.assert_allclose(q1, q_ref, rtol=0, atol=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("fraction", [0.3, 0.8])
def test_rollout_finishes_the_step_rolling_from_the_slip_stop(arm, backend, fraction):
    # the same slide from the start of a rollout (a touchdown while sliding: it starts slipping), on either backend
    plant, q0, v0, tau = _sliding(arm, fraction)
    t_stop = _fine_stop(plant, q0, v0, tau)
    q_ref, v_ref = _fine_reference(plant, q0, v0, tau, t_stop)
    r = st.simulate(arm, plant.tip, plant.surface, _constant(tau), q0, v0, duration=DT, dt=DT, integrator="heun",
                    substep_tol=math.inf, backend=backend)
    assert r.slip[0] and not r.slip[1]
    np.testing.assert_allclose(r.q[1], q_ref, rtol=0, atol=1e-7)
    # (stopping at the right instant ends 1e-9 to 2e-8 rad from the reference; rolling from dt - t_stop on
    # instead, the bug of interpolating from the wrong end, ends 4e-6 to 1e-5 rad away)
