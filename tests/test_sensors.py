"""The wrist force/torque sensor: what it measures, its faults, and what a controller can reach through it."""

import gc
import math

import numpy as np
import pytest
from plant_helpers import PushController

import softtip_pin as st
from softtip_pin.control.controllers import NominalController
from softtip_pin.physics.plant import STICK, Plant
from softtip_pin.physics.sensors import Sensors, SensorState, WristSensor
from softtip_pin.robot.kinematics import planar_ik
from softtip_pin.sim.scenario import PAPER, run_scenario

R = 0.015


class Spy:
    """Gravity compensation and a push; keeps what it was handed at every call."""

    def __init__(self, arm, tau_c):
        self.arm, self.tau_c, self.calls = arm, tau_c, []

    def __call__(self, t, q, v, sensors):
        self.calls.append((t, q, v, sensors, sensors.wrench.copy(), sensors.t))
        return self.arm.gravity(q) - 0.5 * v + self.tau_c


def _contact_run(arm, tilt=0.0, sensor=None, duration=0.05):
    surface = st.Surface.planar(0.0, tilt, pivot_x=0.55)
    q0 = planar_ik(0.55, R / math.cos(tilt) - 0.0015, -math.pi / 2 - 0.2)
    J = arm.tip_jacobian(q0)
    spy = Spy(arm, J[:3].T @ (1.0 * arm.tip_rotation(q0)[:, 0]) + 0.2 * J[0])
    r = st.simulate(arm, st.SoftTip(friction=2.0), surface, spy, q0, duration=duration, integrator="rk4",
                    sensor=sensor)
    return r, spy, surface


def test_ideal_reading_is_the_whole_contact_wrench_in_the_tip_frame(arm):
    r, spy, surface = _contact_run(arm)
    assert r.contact.all()
    for k in range(0, len(r) - 1, 7):
        Rt = arm.tip_rotation(r.q[k])
        u = Rt[:, 0]
        f_lam = surface.t1 * r.lam[k, 0]
        F = -u * r.f_c[k] + f_lam  # seed law: along -u through O4, plus the multiplier at O5
        tq = np.cross(r.o5[k] - r.o4[k], f_lam)
        np.testing.assert_allclose(r.wrench[k, :3], Rt.T @ F, atol=1e-12)
        np.testing.assert_allclose(r.wrench[k, 3:], Rt.T @ tq, atol=1e-12)
        # the controller at the next instant is handed exactly that sample (one step of latency)
        np.testing.assert_array_equal(spy.calls[k + 1][4], r.wrench[k])
        assert spy.calls[k + 1][5] == r.t[k]


def test_controller_cannot_reach_the_plant(arm):
    r, spy, surface = _contact_run(arm, tilt=0.3)
    t, q, v, sensors, _, _ = spy.calls[5]
    # encoders come as read-only copies: editing them raises, and cannot change the trajectory
    for a in (q, v):  # copies in buffers of their own (issue 20: bytes nobody can reallocate, pinned_array)
        assert not a.flags.writeable and isinstance(a.base, memoryview) and isinstance(a.base.obj, bytearray)
        with pytest.raises(ValueError):
            a[0] = 0.0
    with pytest.raises(ValueError):
        sensors.wrench[0] = 1.0
    # the sensor object holds a 6-vector and a time, nothing else: no surface, plant or true split
    assert type(sensors) is Sensors and Sensors.__slots__ == ("_buf", "t")
    reachable = [o for o in gc.get_referents(sensors) if not isinstance(o, (float, type))]
    assert len(reachable) == 1 and isinstance(reachable[0], np.ndarray) and reachable[0].shape == (6,)
    assert not any(isinstance(o, (st.Surface, st.Plant, st.SoftTip)) for o in gc.get_referents(sensors, q, v))


def test_the_assumed_plane_split_is_wrong_on_a_tilted_plane_by_the_tilt(arm):
    # a controller that assumes the plane flat reads the true (N, T) rotated by the unknown tilt
    tilt = 0.3
    r, spy, surface = _contact_run(arm, tilt=tilt)
    ctrl = NominalController(arm)
    for k in range(0, len(r) - 1, 9):
        sensors = Sensors()
        sensors._set(r.wrench[k], r.t[k])
        f_n, f_t, in_contact = ctrl.measure(sensors, arm.tip_rotation(r.q[k]))  # at the sample's pose
        N, T = r.f_n[k], r.f_t[k]
        # the true normal is (-sin a, 0, cos a) and t1 = (cos a, 0, sin a): in flat axes
        assert f_n == pytest.approx(math.cos(tilt) * N + math.sin(tilt) * T, rel=1e-9)
        assert f_t == pytest.approx(math.cos(tilt) * T - math.sin(tilt) * N, rel=1e-9)
        assert in_contact
        assert abs(f_n - N) > 0.01 * N  # the split is really wrong, not a rounding


def test_low_pass_step_response_is_the_exact_first_order_one():
    sensor = WristSensor(cutoff=10.0, rate=1000.0)
    state = SensorState(sensor, dt=1e-3)
    x = np.array([1.0, 0, 0, 0, 0, 0])
    ys = [state.sample(k * 1e-3, x)[0] for k in range(200)]
    k = np.arange(1, 201)
    np.testing.assert_allclose(ys, 1 - np.exp(-2 * math.pi * 10.0 * k * 1e-3), rtol=1e-12)


def test_noise_and_bias_statistics_and_seeding():
    sensor = WristSensor(noise=0.05, bias=0.2, seed=7)
    a, b = SensorState(sensor, 1e-3), SensorState(sensor, 1e-3)
    zero = np.zeros(6)
    ya = np.array([a.sample(k * 1e-3, zero).copy() for k in range(20000)])
    yb = np.array([b.sample(k * 1e-3, zero).copy() for k in range(20000)])
    np.testing.assert_array_equal(ya, yb)  # seeded: the same run twice
    mean = ya.mean(axis=0)
    assert np.linalg.norm(mean[:3]) == pytest.approx(0.2, rel=0.01)
    assert np.linalg.norm(mean[3:]) == pytest.approx(0.2 * 0.01, rel=0.01)
    np.testing.assert_allclose(ya[:, :3].std(axis=0), 0.05, rtol=0.03)
    np.testing.assert_allclose(ya[:, 3:].std(axis=0), 0.05 * 0.01, rtol=0.03)
    other = SensorState(WristSensor(noise=0.05, bias=0.2, seed=8), 1e-3)
    assert not np.allclose(other.sample(0.0, zero), ya[0])


def test_own_sample_rate_holds_between_samples(arm):
    r, _, _ = _contact_run(arm, sensor=WristSensor(rate=250.0), duration=0.04)
    changes = np.flatnonzero(np.any(np.diff(r.wrench, axis=0) != 0, axis=1)) + 1
    assert np.all(np.diff(changes) == 4)  # a new reading every 4 ms, held in between
    with pytest.raises(st.ParameterError):
        st.simulate(arm, st.SoftTip(), st.Surface(), Spy(arm, np.zeros(3)), arm.neutral(), duration=0.01, dt=1e-3,
                    sensor=WristSensor(rate=2000.0))


def test_noisy_scenario_still_regulates(arm):
    r = run_scenario(PAPER.with_(sensor=WristSensor(noise=0.01, bias=0.01, cutoff=100.0, seed=1),
                                 **{"gains.contact_threshold": 0.1}), "nominal", arm=arm, duration=3.0)
    tail = r.t > 2.5
    # the reading is noisy; the true force it regulates settles within the 2 % band (bias included)
    assert np.std(r.wrench[tail, 0]) > 0.002
    assert np.abs(r.f_n[tail] - 1.0).max() < 0.02


def test_the_reading_is_the_wrench_that_moves_the_arm_in_3d():
    # UR5 rolling under a push along both tangents: the reading in world axes, (R f, R tau) about O4, is the
    # contact's generalized force through the tip Jacobian, J_O4^T f + J_w^T tau = M qdd + nle - tau_applied
    # (M and nle from the rigid model). The plane is tilted about x and y, so O5 - O4 = -d n has all three
    # components and so has the multiplier's moment about O4
    arm = st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")
    q0 = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])
    tip = st.SoftTip(radius=R, young_modulus=1e5, axis=(0, 0, 1), friction=5.0)
    n = np.array([0.2, 0.15, 1.0]) / np.linalg.norm([0.2, 0.15, 1.0])
    surface = st.Surface(point=tuple(arm.tip_position(q0) - (R - 0.002) * n), normal=tuple(n))
    J = arm.tip_jacobian(q0)
    push = -1.0 * n + 0.3 * surface.t1 + 0.2 * surface.t2
    r = st.simulate(arm, tip, surface, PushController(arm, J[:3].T @ push, kv=6.0), q0, duration=0.02,
                    integrator="rk4")
    assert r.contact.all() and not r.slip.any()
    assert np.abs(r.lam).min() > 0.01  # the multiplier pushes along both tangents
    plant = Plant(arm, tip, surface)
    for k in range(1, len(r), 4):
        q, v, tau = r.q[k], r.v[k], r.tau[k]
        s = plant.evaluate(q, v, tau, STICK)
        Q = arm.mass_matrix(q) @ s.qdd + arm.nonlinear_effects(q, v) - tau
        Rt = arm.tip_rotation(q)
        Jk = arm.tip_jacobian(q)
        np.testing.assert_allclose(Jk[:3].T @ (Rt @ r.wrench[k, :3]) + Jk[3:].T @ (Rt @ r.wrench[k, 3:]), Q,
                                   rtol=1e-8, atol=1e-10)
