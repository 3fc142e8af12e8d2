"""The constrained plant against statics, conservation laws and its own constraint."""

import json
import math

import numpy as np
import pytest
from plant_helpers import PushController, material_point_velocity
from scipy.optimize import fsolve

import softtip_pin as st
from softtip_pin.physics.contact import SoftTip, Surface
from softtip_pin.physics.plant import STICK, Plant
from softtip_pin.robot.kinematics import planar_ik
from softtip_pin.sim.simulate import simulate, zero_torque

L = np.array([0.4, 0.3, 0.2])
R = 0.015


def _closed_form_contact(q, E):
    """(f_c, N, s, Jn, a) of the seed law on the plane z = 0, from closed-form planar kinematics.

    N = f_c cos(theta_p) is the normal part, f_c * s (s = -u_x) the law's own tangential part along +x.
    """
    th = np.cumsum(q)
    Dz = L @ np.sin(th)
    dDx = np.array([-(L[k:] @ np.sin(th[k:])) for k in range(3)])
    dDz = np.array([L[k:] @ np.cos(th[k:]) for k in range(3)])
    u = np.array([math.cos(th[2]), math.sin(th[2])])
    theta = -math.pi / 2 - th[2]
    p = R - Dz
    fc = E * math.pi * p * p / math.cos(theta) if p > 0 else 0.0
    Jn = -(dDx * u[0] + dDz * u[1])  # generalized force of a unit force along -u at O4
    a = dDx + Dz * np.ones(3)  # rolling row: Dx' + (r - p) q123'
    return fc, fc * math.cos(theta), -u[0], Jn, a


def _closed_form_statics(q, T, tau_c, E):
    """tau_c + J_O4^T (-u) f_c(q) + a(q) lam with lam = T - f_c s: the whole tangential force is T."""
    fc, _, s, Jn, a = _closed_form_contact(q, E)
    return tau_c + Jn * fc + a * (T - fc * s)


def test_static_equilibrium_matches_root_find(arm):
    # frictionless plane: the surface transmits only the normal part N of the seed force (its tangential
    # part f_c sin(theta_p) is cancelled, MODEL.md §2); N acts where link 3's line meets the plane (Op),
    # so it also turns the tip. A push that balances the closed-form contact at a target pose: the
    # rollout must come to rest at the root of the closed-form balance found from another guess.
    # Off-centre N tips the tip over and nothing resists sliding, so weak joint springs hold the pose.
    E, k = 2e5, 5.0
    target = planar_ik(0.55, R - 0.0015, -math.pi / 2 - 0.2)
    fc, _, s_t, Jn, a = _closed_form_contact(target, E)
    tau_c = -(Jn * fc - a * fc * s_t)  # minus the frictionless contact's generalized force at the target

    class Held(PushController):
        def __call__(self, t, q, v, sensors):
            return super().__call__(t, q, v, sensors) + k * (target - q)

    def balance(q):
        return _closed_form_statics(q, 0.0, tau_c, E) + k * (target - q)

    q0 = planar_ik(0.55, R, -math.pi / 2 - 0.1)
    r = simulate(arm, SoftTip(young_modulus=E, friction=0.0), Surface(), Held(arm, tau_c, kv=2.0), q0,
                 duration=8.0, integrator="rk4")
    assert r.success and r.contact[-200:].all()
    assert np.abs(r.v[-1]).max() < 1e-7, "did not settle"
    assert np.all(r.f_t[r.contact] == 0.0), "a frictionless plane transmits no tangential force"
    guess = planar_ik(0.55, R - 0.002, -math.pi / 2 - 0.2)  # not at p = 0, where f_c' = 0 is singular
    sol = fsolve(balance, x0=guess, xtol=1e-14)
    assert np.abs(balance(sol)).max() < 1e-10
    np.testing.assert_allclose(r.q[-1], sol, atol=1e-7)
    fc_sol, N, _, _, _ = _closed_form_contact(sol, E)
    assert r.f_n[-1] == pytest.approx(N, rel=1e-6) and r.f_c[-1] == pytest.approx(fc_sol, rel=1e-6)
    assert fc_sol > N * 1.01  # f_c = N / cos(theta_p)


def test_rolling_statics_forces_balance_the_push(arm):
    # on a rough plane the rolling direction is neutral (a family of equilibria, a slow creep), but the
    # law's force and the rolling multiplier settle to what the push asks for (f_c = 1.5 N, lam = 0.3 N),
    # and the logged split of the whole force along the surface follows from the closed form
    E = 2e5
    q0 = planar_ik(0.55, R, -math.pi / 2 - 0.2)
    J = arm.tip_jacobian(q0)
    tau_c = J[:3].T @ (1.5 * arm.tip_rotation(q0)[:, 0]) - 0.3 * (J[0] + R * np.ones(3))
    r = simulate(arm, SoftTip(young_modulus=E, friction=math.inf), Surface(), PushController(arm, tau_c, kv=3.0),
                 q0, duration=4.0)
    assert np.abs(r.v[-1]).max() < 1e-4
    assert r.f_c[-1] == pytest.approx(1.5, rel=2e-3)
    assert r.lam[-1, 0] == pytest.approx(0.3, rel=1e-2)
    fc, N, s, _, _ = _closed_form_contact(r.q[-1], E)
    assert r.f_n[-1] == pytest.approx(N, rel=1e-9)
    assert r.f_t[-1] == pytest.approx(r.lam[-1, 0] + fc * s, rel=1e-9)
    # the closed-form statics hold at the final state up to the damping of the creep
    assert np.abs(_closed_form_statics(r.q[-1], r.f_t[-1], tau_c, E)).max() < 3.0 * np.abs(r.v[-1]).max() + 1e-9


def _rolling_start(arm, dz=-0.002, tilt=-0.25):
    return planar_ik(0.55, R + dz, -math.pi / 2 + tilt)


def test_rolling_keeps_o5_still_and_lambda_workless(arm):
    # gravity compensation, a push, and a sinusoidal joint-3 torque make the tip roll back and forth
    class Wobble(PushController):
        def __call__(self, t, q, v, sensors):
            return super().__call__(t, q, v, sensors) + np.array([0.0, 0.0, 0.3 * math.sin(4 * t)])

    q0 = _rolling_start(arm)
    J = arm.tip_jacobian(q0)
    tau_c = J[:3].T @ (1.0 * arm.tip_rotation(q0)[:, 0])
    plant = Plant(arm, SoftTip(friction=math.inf), Surface())
    # rk4: the tight constraint check; the default heun keeps it to 5e-8 m/s (docs/model.md)
    r = simulate(arm, plant.tip, plant.surface, Wobble(arm, tau_c, kv=0.2), q0, duration=3.0, plant=plant,
                 integrator="rk4")
    assert r.success and r.contact.all() and not r.slip.any()
    # the material point at O5, by finite differences of its position (not the plant's constraint row)
    v_mat = np.array([material_point_velocity(arm, q, v, o5) for q, v, o5 in zip(r.q, r.v, r.o5, strict=True)])
    slip_speed = np.abs(v_mat[:, 0])
    print(f"\nrolling: max material-point tangential speed {slip_speed.max():.2e} m/s")
    assert slip_speed.max() < 1e-8  # [m/s]
    power = r.f_t * slip_speed
    assert np.trapezoid(np.abs(power), r.t) < 1e-8  # [J] the tangential force does no work
    assert np.ptp(r.o4[:, 0]) > 0.002  # [m] it really rolled


def _hanging(arm, lift=0.004):
    q0 = np.array([-math.pi / 2 + 0.35, -0.1, -0.1])
    h = arm.tip_position(q0)[2] - R + lift  # plane `lift` above the lowest reach: bounce on the swing
    return q0, h


def test_energy_drift_frictionless_default_integrator(arm):
    # the same bouncing rollout with the default integrator (heun): its drift, stated in docs/model.md
    q0, h = _hanging(arm, lift=0.004)
    r = simulate(arm, SoftTip(law="energy", friction=0.0), Surface.planar(height=h), zero_torque, q0, duration=5.0)
    E = r.energy
    drift = np.ptp(E) / np.abs(E).max()
    print(f"\nfrictionless bouncing, 5 s at dt=1 ms, heun: relative energy drift {drift:.2e}")
    assert drift < 3e-5  # measured 3.0e-6


def test_energy_conserved_frictionless_bounces(arm):
    q0, h = _hanging(arm, lift=0.004)
    tip = SoftTip(law="energy", friction=0.0)
    r = simulate(arm, tip, Surface.planar(height=h - 0.0), zero_torque, q0, duration=5.0, integrator="rk4")
    c = r.contact.astype(int)
    assert np.sum(np.diff(c) == 1) >= 5 and np.sum(np.diff(c) == -1) >= 5
    E = r.energy
    drift = np.ptp(E) / np.abs(E).max()
    print(f"\nfrictionless bouncing, 5 s at dt=1 ms: relative energy drift {drift:.2e}")
    assert drift < 2e-8  # measured 2.2e-9


def test_energy_conserved_rolling_from_rest(arm):
    # start at rest in contact: rolling from the first instant, no touchdown impact
    q0 = planar_ik(0.5, R - 0.004, -math.pi / 2 + 0.3)
    tip = SoftTip(law="energy", friction=math.inf)
    r = simulate(arm, tip, Surface(), zero_torque, q0, duration=0.25, raise_on_error=False, integrator="rk4")
    assert r.contact.all() and not r.slip.any()
    E = r.energy
    drift = np.ptp(E) / np.abs(E).max()
    assert drift < 6e-10  # measured 6.3e-11


def test_touchdown_rolling_liftoff_conserves_energy(arm):
    """A touchdown with no slip velocity, built by running the free flight backwards in time."""
    q_td = planar_ik(0.55, R, -math.pi / 2 + 0.1)
    J = arm.tip_jacobian(q_td)
    a = J[0] + R * np.ones(3)  # rolling row at p = 0: Dx' + r q123' (closed form)
    # a velocity that rolls (a . v = 0) and moves the tip down into the plane
    basis = np.linalg.svd(a[None, :])[2][1:]
    v_td = basis.T @ np.linalg.lstsq(J[[2]] @ basis.T, [-0.15], rcond=None)[0]
    assert abs(a @ v_td) < 1e-12 and (J[2] @ v_td) < 0
    # backwards free flight: simulate the time-reversed system (v -> -v) until the tip is 3 mm up
    tip = SoftTip(law="energy", friction=math.inf)
    back = simulate(arm, tip, Surface.planar(height=-1.0), zero_torque, q_td, -v_td, duration=0.02, integrator="rk4")
    k = np.argmax(back.o4[:, 2] > R + 0.003) if (back.o4[:, 2] > R + 0.003).any() else -1
    q_start, v_start = back.q[k], -back.v[k]
    r = simulate(arm, tip, Surface(), zero_torque, q_start, v_start, duration=0.6, raise_on_error=False,
                 integrator="rk4")
    c = r.contact.astype(int)
    first_td = np.argmax(c)
    assert first_td > 0 and (np.diff(c) == -1).any(), "expected touchdown then lift-off"
    liftoff = first_td + np.argmax(np.diff(c[first_td:]) == -1)
    window = slice(0, liftoff + 20)
    assert not r.slip[window].any()
    E = r.energy[window]
    drift = np.ptp(E) / np.abs(E).max()
    print(f"\ntouchdown -> rolling -> lift-off: relative energy drift {drift:.2e}")
    assert drift < 4e-8  # measured 4.6e-9


@pytest.mark.parametrize("law,mu,xi", [("seed", 0.6, 0.0), ("energy", 0.6, 0.0), ("seed", 1.0, 5.0),
                                       ("energy", math.inf, 0.0)])
def test_drop_onto_surface_no_nan_no_energy_injection(arm, law, mu, xi):
    # the arm falls under gravity and lands on its tip: bounce or settle, never gain energy
    q0, h = _hanging(arm, lift=0.004)
    # rk4, the conservation-grade integrator: energy checks need its accuracy (heun drifts ~1e-4 / 5 s)
    r = simulate(arm, SoftTip(law=law, friction=mu, damping=xi), Surface.planar(height=h), zero_torque,
                 q0, duration=3.0, integrator="rk4")
    assert r.success and np.isfinite(r.q).all() and r.contact.any()
    # Coulomb on the whole force: inside the cone while rolling, on it while slipping
    T = np.hypot(r.f_t, r.f_t2)
    rolling, slipping = r.contact & ~r.slip, r.contact & r.slip
    assert np.all(T[rolling] <= mu * r.f_n[rolling] * (1 + 1e-9) + 1e-12)
    if math.isfinite(mu):
        np.testing.assert_allclose(T[slipping], mu * r.f_n[slipping], rtol=1e-9)
    # and friction opposes the slip of the material point (finite differences of its position)
    for k in np.flatnonzero(slipping)[::7]:
        v_mat = material_point_velocity(arm, r.q[k], r.v[k], r.o5[k])
        # at a slip reversal the direction is not defined; with N = 0 (the viscous term clamps the force
        # at zero while the tip leaves fast) there is no friction at all
        if abs(v_mat[0]) > 1e-6 and r.f_n[k] > 0.0:
            assert r.f_t[k] * v_mat[0] < 0.0
    if law == "energy":
        E = r.energy
        assert np.max(E - E[0]) < 1e-9  # [J] dissipation only (slip, impacts); measured rise <= 1e-10 J
        # between consecutive samples energy may only drop by friction or stay (up to integration error)
        assert np.max(np.diff(E)) < 1e-5


def test_slip_under_large_tangential_push_obeys_coulomb(arm):
    q0 = planar_ik(0.55, R - 0.002, -math.pi / 2)
    J = arm.tip_jacobian(q0)
    u = arm.tip_rotation(q0)[:, 0]
    mu = 0.3
    tau_c = J[:3].T @ (1.0 * u) + J[0] * 0.8  # push along x harder than mu * N allows
    r = simulate(arm, SoftTip(friction=mu), Surface(), PushController(arm, tau_c, kv=0.5), q0, duration=0.5)
    s = r.slip & r.contact
    assert s.any()
    np.testing.assert_allclose(np.abs(r.f_t[s]), mu * r.f_n[s], rtol=1e-9)
    assert np.all(r.cone_ratio[r.contact & ~r.slip] <= 1 + 1e-9)


def test_touchdown_while_sliding_slips_then_rolls(arm):
    # come down with a sideways tip velocity: Coulomb slip first, rolling once the slip stops
    q0 = planar_ik(0.55, R + 0.002, -math.pi / 2)
    J = arm.tip_jacobian(q0)
    v0 = np.linalg.lstsq(J[[0, 2, 4]], [0.05, -0.02, 0.0], rcond=None)[0]
    tau_c = J[:3].T @ (1.0 * arm.tip_rotation(q0)[:, 0])
    r = simulate(arm, SoftTip(friction=0.8, law="energy"), Surface(), PushController(arm, tau_c, kv=0.5), q0, v0,
                 duration=1.0)
    k_td = np.argmax(r.contact)
    assert r.slip[k_td + 1], "touchdown with a sliding velocity must slip"
    assert (r.contact & ~r.slip)[k_td:].any(), "the slip must end in rolling"
    k_roll = k_td + np.argmax((r.contact & ~r.slip)[k_td:])
    # during the slip phase the total energy, less the work of the controller, never rises
    work = np.concatenate([[0], np.cumsum(np.einsum("ij,ij->i", r.tau[:-1], r.v[:-1] + r.v[1:]) / 2 * np.diff(r.t))])
    E = r.energy - work
    assert np.max(np.diff(E[k_td:k_roll + 1])) < 1e-6


@pytest.mark.parametrize("integrator,order", [("euler", 1), ("heun", 2), ("rk4", 4)])
def test_integrator_convergence_order(arm, integrator, order):
    # smooth case: rolling contact throughout (energy law, no mode switch), error at T against a fine rk4;
    # the base scheme's order, without the error-estimate pieces the default adds in stiff contact
    q0 = planar_ik(0.5, R - 0.004, -math.pi / 2 + 0.3)
    tip = SoftTip(law="energy", friction=math.inf, young_modulus=5e4)
    T = 0.2
    ref = simulate(arm, tip, Surface(), zero_torque, q0, duration=T, dt=T / 3200, integrator="rk4")
    errs = []
    dts = [T / 100, T / 200, T / 400] if order < 4 else [T / 50, T / 100, T / 200]
    for dt in dts:
        r = simulate(arm, tip, Surface(), zero_torque, q0, duration=T, dt=dt, integrator=integrator,
                     substep_tol=math.inf)  # the base scheme: no impact pieces
        errs.append(np.abs(r.q[-1] - ref.q[-1]).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print(f"\n{integrator}: errors {errs}, observed orders {rates}")
    assert np.all(rates > order - 0.35)


def test_rollout_save_load_identical(arm, tmp_path):
    q0 = _rolling_start(arm)
    r = simulate(arm, SoftTip(), Surface(), zero_torque, q0, duration=0.05, meta={"note": "x"})
    r.internals["beta"] = np.ones((len(r), 2))
    path = r.save(tmp_path / "r.npz")
    back = st.Rollout.load(path)
    assert back.meta == json.loads(json.dumps(r.meta, default=str))
    assert back.equals(r)
    assert not list(tmp_path.glob("*.tmp"))


def test_save_interrupted_leaves_no_file(arm, tmp_path, monkeypatch):
    r = simulate(arm, SoftTip(), Surface(), zero_torque, _rolling_start(arm), duration=0.01)

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(np.lib.format, "write_array", boom)  # interrupted while writing an array
    with pytest.raises(KeyboardInterrupt):
        r.save(tmp_path / "r.npz")
    assert list(tmp_path.iterdir()) == []


def test_bad_state_and_divergence(arm):
    with pytest.raises(st.StateError, match="non-finite"):
        simulate(arm, SoftTip(), Surface(), zero_torque, [0, np.nan, 0], duration=0.1)
    with pytest.raises(st.ParameterError, match="dt"):
        simulate(arm, SoftTip(), Surface(), zero_torque, [0, 0, 0], duration=0.1, dt=1.0)
    # a very stiff tip pushed hard at a coarse step diverges: a SimulationError with the partial rollout
    q0 = planar_ik(0.55, R - 0.001, -math.pi / 2)
    J = arm.tip_jacobian(q0)
    tau_c = J[:3].T @ (200.0 * arm.tip_rotation(q0)[:, 0])
    with pytest.raises(st.SimulationError) as info:
        simulate(arm, SoftTip(young_modulus=1e9), Surface(), PushController(arm, tau_c, 0.0), q0, duration=1.0,
                 dt=0.02)
    err = info.value
    assert "t = " in str(err) and ("step" in str(err) or "stiff" in str(err))
    assert err.rollout is not None and not err.rollout.success and len(err.rollout) >= 1
    assert np.isfinite(err.rollout.q).all()


def test_controller_returning_nan_stops_cleanly(arm):
    r = simulate(arm, SoftTip(), Surface(), lambda t, q, v, s: np.full(3, np.nan), [0, 0, 0], duration=0.1,
                 raise_on_error=False)
    assert not r.success and "controller" in r.message


def _ur5_tilted(law):
    """UR5 pressing 2 mm into a plane tilted 0.3 rad (tool0's z axis down: theta_p = 0.3)."""
    arm = st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")
    q = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])
    n = np.array([math.sin(0.3), 0.0, math.cos(0.3)])
    u = arm.tip_rotation(q)[:, 2]
    assert -u @ n == pytest.approx(math.cos(0.3), abs=1e-3)
    surface = Surface(point=tuple(arm.tip_position(q) - (R - 0.002) * n), normal=tuple(n))
    return arm, q, Plant(arm, SoftTip(law=law, young_modulus=1e5, axis=(0, 0, 1)), surface)


@pytest.mark.parametrize("law", ["seed", "energy"])
@pytest.mark.parametrize("robot", ["arm3", "ur5"])
def test_contact_directions_split_the_generalized_contact_force(arm, law, robot):
    # what the oracle pushes along: Q = g_n N + A^T T (Plant.contact_directions). Q is measured from the
    # dynamics, M qdd + nle - tau with M and nle from the rigid model; A from the finite-difference velocity
    # of the material point at O5 along the true tangents; N and T the plant's split of the contact force
    if robot == "arm3":
        q = planar_ik(0.55, R - 0.002, -math.pi / 2 - 0.3)
        plant = Plant(arm, SoftTip(law=law, young_modulus=1e5), Surface())
    else:
        arm, q, plant = _ur5_tilted(law)
    tau = arm.gravity(q) + 0.1 * np.arange(1, arm.nv + 1) / arm.nv  # any torque: the tip rolls under it
    v = np.zeros(arm.nv)
    s = plant.evaluate(q, v, tau, STICK)
    assert s.mode == STICK and s.p == pytest.approx(0.002, rel=1e-6)
    Q = arm.mass_matrix(q) @ s.qdd + arm.nonlinear_effects(q, v) - tau
    o5 = s.o4 - (R - s.p) * plant.n
    rows = plant.rows
    V = np.column_stack([material_point_velocity(arm, q, e, o5) for e in np.eye(arm.nv)])  # d v_O5 / d qdot
    A = plant.T[rows] @ V
    g_n, A_plant = plant.contact_directions(q)
    np.testing.assert_allclose(A_plant, A, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(g_n * s.normal + A.T @ s.tangent[rows], Q, rtol=1e-7, atol=1e-9)
    # the law's own torque (energy: a lever 2p / 3cos = 1.4 mm) or its line off the normal (seed) is in g_n
    J = arm.tip_jacobian(q)
    assert np.abs(g_n - J[:3].T @ plant.n).max() > 5e-4 * np.abs(g_n).max()
