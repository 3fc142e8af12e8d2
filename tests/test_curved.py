"""Curved surfaces (MODEL.md §6) against closed forms, finite differences, conservation and an independent derivation.

Every physics test runs on each backend alone (``backend`` parametrised) and compares with something
the plant does not compute: finite differences of φ, of n and of the material point, the energy, the
plane, the hand-derived arm on a circle (circle_closed_form.py). A bug planted in either backend's
curved-surface code fails a test of that backend (docs/model.md lists the bugs we planted).
"""

import functools
import math

import numpy as np
import pinocchio as pin
import pytest
from circle_closed_form import ArmOnCircle, integrate
from planar_closed_form import from_params
from plant_helpers import material_point_velocity

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, NominalContact, Setpoints
from softtip_pin.control.factory import make_controller
from softtip_pin.exceptions import ParameterError
from softtip_pin.physics.plant import SLIP, STICK, Plant
from softtip_pin.sim import kernel
from softtip_pin.sim.scenario import PAPER, run_scenario

R_TIP = 0.015
BACKENDS = ["python", pytest.param("kernel", marks=pytest.mark.skipif(
    not kernel.available(), reason="compiled kernel unavailable"))]


def _shapes():
    """(label, surface) for the four curved kinds and a generic cylinder axis."""
    c = np.array([0.1, -0.2, 0.3])
    return [("sphere", st.Surface.sphere(c, 0.07)), ("bowl", st.Surface.sphere(c, 0.07, inside=True)),
            ("cylinder", st.Surface.cylinder(c, (0.3, 1.0, -0.2), 0.06)),
            ("pipe", st.Surface.cylinder(c, (0.3, 1.0, -0.2), 0.06, inside=True))]


def _truth(surface, x):
    """φ and n of a sphere or cylinder written from their definitions (not the package's formulas)."""
    c = np.array(surface.center)
    d = np.asarray(x, float) - c
    if surface.kind == "cylinder":
        a = np.array(surface.axis)
        d = d - (d @ a) * a
    rho = np.linalg.norm(d)
    sigma = -1.0 if surface.inside else 1.0
    return sigma * (rho - surface.radius), sigma * d / rho


# --- the shapes: φ, n, ∇²φ and the tangents ---------------------------------------------------------

@pytest.mark.parametrize("label,surface", _shapes(), ids=[s[0] for s in _shapes()])
def test_phi_normal_hessian_against_finite_differences(label, surface, rng):
    c = np.array(surface.center)
    for _ in range(20):
        x = c + rng.normal(size=3) * 0.05
        phi, n, H = surface.local(x)
        phi_t, n_t = _truth(surface, x)
        assert phi == pytest.approx(phi_t, abs=1e-15) and surface.phi(x) == phi
        np.testing.assert_allclose(n, n_t, atol=1e-14)
        h = 1e-6
        grad = np.array([(surface.phi(x + h * e) - surface.phi(x - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(n, grad, atol=1e-8)  # n = ∇φ
        hess = np.column_stack([(surface.normal_at(x + h * e) - surface.normal_at(x - h * e)) / (2 * h)
                                for e in np.eye(3)])
        np.testing.assert_allclose(H, hess, atol=1e-6 * np.abs(H).max())  # H = ∇n = ∇²φ
        np.testing.assert_allclose(H, H.T, atol=1e-15)
        assert abs(np.linalg.norm(n) - 1.0) < 1e-15 and np.abs(H @ n).max() < 1e-12  # |∇φ| = 1 ⇒ H n = 0
    # the sign convention: φ > 0 in free space, the normal points into it
    out = c + (surface.radius + 0.01) * np.array(surface.normal)
    assert (surface.phi(out) < 0) == surface.inside


def test_plane_interface_and_old_constructors():
    p = st.Surface.planar(0.01, 0.2, pivot_x=0.3)
    assert st.Surface.plane(p.point, p.normal) == p == st.Surface(p.point, p.normal)
    x = np.array([0.4, 0.1, 0.2])
    assert p.phi(x) == pytest.approx(float(p.n @ (x - p.s0)), abs=1e-16)
    phi, n, H = p.local(x)
    assert H is None and np.array_equal(n, p.n) and not p.hessian(x).any()
    t1, t2, _ = p.tangents(p.n)
    np.testing.assert_allclose(t1, p.t1, atol=1e-16)
    np.testing.assert_allclose(t2, p.t2, atol=1e-16)
    from softtip_pin.physics.contact import Surface as OldPath

    assert OldPath is st.Surface
    assert p.describe() == {"kind": "plane", "point": list(p.point), "normal": list(p.normal),
                            "bend_axis": list(p.bend_axis)}


def test_tangent_basis_orthonormal_and_where_the_bend_axis_is_the_normal(rng):
    s = st.Surface.sphere((0, 0, 0), 0.05)
    for n in [*(v / np.linalg.norm(v) for v in rng.normal(size=(20, 3))), np.array([0.0, 1.0, 0.0]),
              np.array([0.0, -1.0, 0.0]), np.array([1e-8, 1.0, 0.0]) / np.hypot(1e-8, 1.0)]:
        t1, t2, e = s.tangents(n)
        B = np.array([t1, t2, n])
        np.testing.assert_allclose(B @ B.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(np.cross(t1, t2), n, atol=1e-14)  # right-handed: t1 × t2 = n
        if np.linalg.norm(np.cross([0, 1, 0], n)) >= 1e-6:
            np.testing.assert_allclose(t1, np.cross([0, 1, 0], n) / np.linalg.norm(np.cross([0, 1, 0], n)),
                                       atol=1e-15)
            assert np.array_equal(e, [0.0, 1.0, 0.0])
        else:  # the fallback axis: the world axis least aligned with n (the first of equals)
            assert np.array_equal(e, np.eye(3)[int(np.argmin(np.abs(n)))])


@pytest.mark.parametrize("bad,match", [
    (lambda: st.Surface.sphere((0, 0, 0), 0.0), "radius"), (lambda: st.Surface.sphere((0, 0, 0), -1.0), "radius"),
    (lambda: st.Surface.sphere((0, 0, math.nan), 0.1), "center"),
    (lambda: st.Surface.cylinder((0, 0, 0), (0, 0, 0), 0.1), "axis"),
    (lambda: st.Surface.cylinder((0, 0, 0), (0, 0, 1), 0.1), "normal"),  # the reference normal along the axis
    (lambda: Plant(st.load_arm(), st.SoftTip(radius=0.015), st.Surface.sphere((0, 0, 0), 0.01)), "tip radius"),
    (lambda: PAPER.with_(surface_shape="cone"), "surface"),
    (lambda: PAPER.with_(surface_shape="sphere", surface_radius=0.0), "radius"),
    (lambda: PAPER.with_(surface_shape="cylinder", surface_radius=0.01), "tip radius"),
    (lambda: PAPER.with_(z0=-0.001), "inside the surface"),
    (lambda: PAPER.with_(surface_shape="sphere", surface_inside=True, surface_radius=0.05, z0=0.06), "past its centre"),
])
def test_bad_shapes_are_one_clear_error(bad, match):
    with pytest.raises(ParameterError, match=match) as e:
        bad()
    assert "\n" not in str(e.value)


# --- the plant on curved surfaces ----------------------------------------------------------------

@functools.cache
def _ur5():
    return st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")


def _contact_cases():
    """(label, arm, tip, surface, q): the planar arm and UR5 touching each curved kind, 2 mm deep."""
    arm = st.load_arm()
    q3 = st.planar_ik(0.56, R_TIP - 0.002, -math.pi / 2 - 0.3)
    o4 = arm.tip_position(q3)
    ur5 = _ur5()
    q6 = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])
    o6 = ur5.tip_position(q6)
    out = []
    for inside in (False, True):
        s = -1.0 if inside else 1.0
        R = 0.05
        z = np.array([0, 0, 1.0])
        c3 = o4 - s * (R + s * (R_TIP - 0.002)) * z
        tilted = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])  # UR5's sphere: off the tip's axis
        c6 = o6 - s * (R + s * (R_TIP - 0.002)) * tilted
        tag = "in" if inside else "out"
        out += [(f"arm3-cyl-{tag}", arm, st.SoftTip(), st.Surface.cylinder(c3, (0, 1, 0), R, inside), q3),
                (f"arm3-sph-{tag}", arm, st.SoftTip(), st.Surface.sphere(c3 + [0, 0.003, 0], R, inside), q3),
                (f"arm3-tiltcyl-{tag}", arm, st.SoftTip(law="energy"),
                 st.Surface.cylinder(c3, (0.3, 1, 0.2), R, inside), q3),
                (f"ur5-sph-{tag}", ur5, st.SoftTip(axis=(0, 0, 1)), st.Surface.sphere(c6, R, inside), q6),
                (f"ur5-cyl-{tag}", ur5, st.SoftTip(axis=(0, 0, 1), law="energy"),
                 st.Surface.cylinder(o6 - s * (R + s * (R_TIP - 0.002)) * z, (1, 0.5, 0), R, inside), q6)]
    return out


CASES = _contact_cases()


def _evaluate(backend, plant, q, v, tau, mode):
    """(qdd, v_slip, p, n, T) of one evaluation on one backend."""
    if backend == "python":
        ev = plant.evaluate(q, v, tau, mode, np.array([1.0, 0.0]))
        return ev.qdd.copy(), ev.v_slip.copy(), ev.p, ev.n.copy(), ev.T.copy()
    d = kernel.kernel_plant(plant).evaluate(q, v, tau, mode, np.array([1.0, 0.0]), True)
    return d["qdd"], d["v_slip"], d["p"], d["n"], d["T"]


def _true_frame(plant, q):
    """O4, φ, n, the tangents and Cs at q, from the test's own closed form of the shape."""
    arm = plant.arm
    o4 = arm.tip_position(q)
    phi, n = _truth(plant.surface, o4)
    b = np.array(plant.surface.bend_axis)
    t1 = np.cross(b, n) / np.linalg.norm(np.cross(b, n))
    return o4, phi, n, np.array([t1, np.cross(n, t1)]), o4 - phi * n


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_rolling_row_is_the_material_point_at_cs(backend, case, rng):
    """A v = the tangential velocity of the tip's material point at Cs = O4 − φ n (finite differences)."""
    _, arm, tip, surface, q = case
    plant = Plant(arm, tip, surface)
    for _ in range(5):
        v = rng.standard_normal(arm.nv)
        _, vs, p, n, T = _evaluate(backend, plant, q, v, np.zeros(arm.nv), STICK)
        o4, phi, n_t, T_t, cs = _true_frame(plant, q)
        assert p == pytest.approx(tip.radius - phi, abs=1e-15)  # p = r − φ(O4)
        np.testing.assert_allclose(n, n_t, atol=1e-14)
        np.testing.assert_allclose(T, T_t, atol=1e-14)
        v_mat = material_point_velocity(arm, q, v, cs)
        np.testing.assert_allclose(vs[plant.rows], (T_t @ v_mat)[plant.rows], atol=1e-9 * max(1, np.abs(v_mat).max()))
        if len(plant.rows) == 1:  # the planar arm: the dropped row is identically zero
            assert abs(T_t[1] @ v_mat) < 1e-9


def _constraint(plant, q, v):
    """The tangential velocity of the material point at Cs, T (v_O4 + ω × (Cs − O4)), from the test's closed form."""
    arm = plant.arm
    d = arm.model.createData()
    J = pin.computeFrameJacobian(arm.model, d, q, arm.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
    o4, phi, n, T, cs = _true_frame(plant, q)
    tw = J @ v
    return (T @ (tw[:3] + np.cross(tw[3:], cs - o4)))[plant.rows]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_rolling_drift_against_finite_differences(backend, case, rng):
    """Rolling keeps d/dt (A q̇) = 0: the drift (with ṅ = ∇²φ v_O4 and the turning tangents) is exact.

    With no drift stabilisation the stick acceleration makes the material point's tangential velocity
    stationary along q(h) = q + h q̇ + h²q̈/2, q̇(h) = q̇ + h q̈: its derivative by a 5-point stencil is 0
    to O(h⁴), at any state (on the constraint or off it). What it is checked against: the size of the
    curvature's own terms, which a wrong sign or a missing term would leave behind.
    """
    _, arm, tip, surface, q = case
    plant = Plant(arm, tip, surface, drift_gain=0.0)
    flat = st.Surface.plane(surface.point, surface.normal, surface.bend_axis)
    for _ in range(4):
        v = rng.standard_normal(arm.nv)
        tau = rng.standard_normal(arm.nv)
        qdd = _evaluate(backend, plant, q, v, tau, STICK)[0]

        def g(h, qdd=qdd, v=v):
            qq = pin.integrate(arm.model, q, h * v + 0.5 * h * h * qdd)
            return _constraint(plant, qq, v + h * qdd)

        h = 1e-4
        rate = (-g(2 * h) + 8 * g(h) - 8 * g(-h) + g(-2 * h)) / (12 * h)
        # the scale the curvature brings in: the same state's acceleration on the tangent plane differs by it
        qdd_flat = Plant(arm, tip, flat, drift_gain=0.0).evaluate(q, v, tau, STICK).qdd
        scale = np.abs(_constraint(plant, q, qdd_flat - qdd)).max()
        assert scale > 1e-3, "the curvature must matter in this state"
        assert np.abs(rate).max() < 1e-6 * scale + 1e-9, (rate, scale)


def _hanging_cases():
    """Passive, frictionless, energy law: (label, surface, q0, duration) with touchdowns and lift-offs."""
    arm = st.load_arm()
    low = arm.tip_position(np.array([-math.pi / 2, 0.0, 0.0]))  # the swing's lowest reach
    z = np.array([0.0, 0.0, 1.0])
    bump = low + (0.012 - R_TIP) * z  # the top of a bump 12 mm above the lowest reach: the swing hits it
    q_bump = np.array([-math.pi / 2 + 0.2, -0.1, 0.2])
    q_bowl = np.array([-math.pi / 2 + 0.08, -0.06, 0.1])
    o4 = arm.tip_position(q_bowl)
    bottom = o4 - (R_TIP - 0.0015) * z  # a bowl whose bottom is 1.5 mm into the tip: it swings inside
    return [("sphere", st.Surface.sphere(bump - 0.05 * z, 0.05), q_bump),
            ("cylinder", st.Surface.cylinder(bump - 0.2 * z, (0, 1, 0), 0.2), q_bump),
            ("bowl", st.Surface.sphere(bottom + 0.2 * z, 0.2, inside=True), q_bowl),
            ("pipe", st.Surface.cylinder(bottom + 0.05 * z, (0, 1, 0), 0.05, inside=True), q_bowl)]


HANGING = _hanging_cases()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", HANGING, ids=[c[0] for c in HANGING])
def test_energy_conserved_passive_frictionless(arm, backend, case):
    """rk4 at 0.1 ms, energy law, μ = 0: the total energy drifts by at most 1e-8 of the peak elastic energy."""
    label, surface, q0 = case
    r = st.simulate(arm, st.SoftTip(law="energy", friction=0.0), surface, st.zero_torque, q0, duration=0.6,
                    dt=1e-4, integrator="rk4", backend=backend)
    c = r.contact.astype(int)
    assert r.success and (np.diff(c) == 1).any() or c[0], "it must touch"
    peak = float(np.nanmax(r.elastic))
    assert peak > 1e-3  # [J] a real impact
    drift = float(np.ptp(r.energy)) / peak
    print(f"\n{label} ({backend}): energy drift {drift:.1e} of the peak elastic energy {peak:.2e} J")
    assert drift < 1e-8
    if label in ("bowl", "pipe"):  # inside: the tip stays in the shape, sliding to and fro
        assert r.slip[r.contact].all() and np.ptp(r.o4[:, 0]) > 0.01


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("inside", [False, True], ids=["ball", "bowl"])
def test_energy_conserved_rolling_from_rest(arm, backend, inside):
    """μ = ∞: the rolling multiplier is workless on a curved surface too (the material point at Cs is still).

    Passive, pressed 4 mm at rest (no touchdown: a sliding touchdown is projected onto rolling, an
    inelastic event): it rolls 4 mm along the sphere without lifting off.
    """
    q0 = st.planar_ik(0.5, R_TIP - 0.004, -math.pi / 2 + 0.3)
    z = np.array([0.0, 0.0, 1.0])
    c = arm.tip_position(q0) - (R_TIP - 0.004) * z - (-0.05 if inside else 0.05) * z
    r = st.simulate(arm, st.SoftTip(law="energy", friction=math.inf), st.Surface.sphere(c, 0.05, inside),
                    st.zero_torque, q0, duration=0.25, dt=1e-4, integrator="rk4", backend=backend)
    assert r.success and r.contact.all() and not r.slip.any() and np.ptp(r.o4[:, 0]) > 0.003
    assert float(np.ptp(r.energy)) / float(np.nanmax(r.elastic)) < 1e-8  # measured 3e-12


@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_plane_recovered_as_the_radius_grows(shape):
    """The paper scenario on a sphere or cylinder of 1e3 m and 1e6 m tends to the plane, like 1/R."""
    base = run_scenario(PAPER, "oracle", duration=1.5)
    diff = {}
    for R in (1e3, 1e6):
        r = run_scenario(PAPER.with_(surface_shape=shape, surface_radius=R), "oracle", duration=1.5)
        assert r.success and r.meta["surface"]["kind"] == shape
        diff[R] = np.abs(r.f_n - base.f_n).max()
        assert np.abs(r.q - base.q).max() < 1e-8
    # the curvature's effect: the contact moves by e ~ 0.2 mm, the surface drops by e²/2R: 2e-11 m at 1e3 m
    assert 1e-9 < diff[1e3] < 1e-6
    assert diff[1e6] == pytest.approx(diff[1e3] / 1e3, rel=0.1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_ur5_sphere_is_the_planar_circle(backend):
    """UR5 with its three parallel joints (the others locked): a sphere centred in their plane is the circle."""
    ur5 = _ur5()
    q6 = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])
    lock = [ur5.model.getJointId(n) for n in ("shoulder_pan_joint", "wrist_2_joint", "wrist_3_joint")]
    arm = st.Arm(pin.buildReducedModel(ur5.model, lock, q6), ur5.urdf_path, "tool0", ur5.summary, ur5.package_dirs)
    q = q6[[1, 2, 3]]
    b = arm.tip_jacobian(q)[3:, 0]
    b = tuple(b / np.linalg.norm(b))  # the joints' common axis: the plane of motion is perpendicular to it
    c = arm.tip_position(q) - (0.08 + R_TIP) * np.array([0, 0, 1.0])
    tip = st.SoftTip(axis=(0, 0, 1))
    out = []
    for s in (st.Surface.sphere(c, 0.08, bend_axis=b), st.Surface.cylinder(c, b, 0.08, bend_axis=b)):
        plant = st.Plant(arm, tip, s)
        ctrl = make_controller("nominal", arm, plant, nominal=NominalContact(axis=(0, 0, 1), bend_axis=b),
                               setpoints=Setpoints(1.0, 0.2), gains=ForceGains(kv=2.0))
        out.append(st.simulate(arm, tip, s, ctrl, q, duration=0.6, plant=plant, backend=backend))
    sph, cyl = out
    assert sph.contact.all() and np.nanmax(sph.f_n) > 0.9 and np.ptp(sph.o5[:, 0]) > 1e-4
    for f in ("q", "v", "f_n", "f_t", "lam", "o5"):
        np.testing.assert_allclose(getattr(sph, f), getattr(cyl, f), rtol=0, atol=1e-12, err_msg=f)


# --- the planar arm on a circle against an independent derivation ---------------------------------

CF = from_params(st.DEFAULT_ARM)


def _rolling_setup(inside):
    arm = st.load_arm()
    q0 = st.planar_ik(0.55, R_TIP - 0.0015, -math.pi / 2 - 0.2)
    o4 = arm.tip_position(q0)
    R = 0.05
    cz = o4[2] - (R_TIP - 0.0015) + (R if inside else -R)
    J, u = arm.tip_jacobian(q0), arm.tip_rotation(q0)[:, 0]
    tau_c = J[:3].T @ u  # a 1 N push along the tip axis

    def ctrl(t, q, v):  # closed-form gravity, damping, the push and a wobble that rolls the tip to and fro
        return CF.g(q) - 0.2 * v + tau_c + np.array([0.0, 0.0, 1.0 * math.sin(10 * t)])

    return q0, np.zeros(3), np.array([o4[0], cz]), R, ctrl


def _pipe_setup():
    """Passive: the arm swept sideways inside a pipe of 0.1 m; it stays pressed on the wall (no lift-off)."""
    arm = st.load_arm()
    q0 = st.planar_ik(0.55, 0.0, -math.pi / 2 - 0.3)
    o4, J = arm.tip_position(q0), arm.tip_jacobian(q0)
    v0 = np.linalg.lstsq(J[[0, 2, 4]], [-0.5, 0.0, 0.0], rcond=None)[0]
    R = 0.1
    return q0, v0, np.array([o4[0], o4[2] + R - (R_TIP - 0.001)]), R, lambda t, q, v: np.zeros(3)


@functools.cache
def _reference(kind, law, inside, dt, duration):
    q0, v0, C, R, ctrl = _rolling_setup(inside) if kind == "rolling" else _pipe_setup()
    mu = math.inf if kind == "rolling" else 0.0
    model = ArmOnCircle(CF, C, R, inside, R_TIP, st.SoftTip().young_modulus, law, mu)
    return integrate(model, ctrl, q0, v0, dt, int(round(duration / dt)))


RUNS = [("rolling", "seed", False), ("rolling", "energy", False), ("rolling", "seed", True),
        ("rolling", "energy", True), ("frictionless", "seed", True), ("frictionless", "energy", True)]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("kind,law,inside", RUNS, ids=["-".join(map(str, r)) for r in RUNS])
def test_planar_arm_on_a_circle_matches_the_independent_derivation(backend, kind, law, inside):
    """N and T to 1e-8 N at rk4 0.1 ms; the default step (heun, 1 ms) within 1 % of the peak force."""
    q0, v0, C, R, ctrl = _rolling_setup(inside) if kind == "rolling" else _pipe_setup()
    surface = st.Surface.cylinder((C[0], 0.0, C[1]), (0, 1, 0), R, inside)
    tip = st.SoftTip(law=law, friction=math.inf if kind == "rolling" else 0.0)
    T = 0.15 if kind == "rolling" else 0.2
    t, qs, _, N, Tt = _reference(kind, law, inside, 1e-4, T)
    r = st.simulate(st.load_arm(), tip, surface, lambda tt, q, v, s: ctrl(tt, q, v), q0, v0, duration=T, dt=1e-4,
                    integrator="rk4", backend=backend)
    assert r.contact.all() and (not r.slip.any() if kind == "rolling" else r.slip.all())
    assert np.ptp(N) > 0.05 * N.max() and np.ptp(r.o4[:, 0]) > 5e-4  # the force changes, the contact moves
    err_n, err_t = np.abs(r.f_n - N).max(), np.abs(r.f_t - Tt).max()
    print(f"\n{kind} {law} inside={inside} ({backend}): |dN| {err_n:.1e} N, |dT| {err_t:.1e} N, "
          f"peak {N.max():.3f} N")
    assert err_n < 1e-8 and err_t < 1e-8
    np.testing.assert_allclose(r.q, qs, atol=1e-10)
    coarse = st.simulate(st.load_arm(), tip, surface, lambda tt, q, v, s: ctrl(tt, q, v), q0, v0, duration=T,
                         backend=backend)
    assert np.abs(coarse.f_n - N[::10]).max() < 0.01 * N.max()


@pytest.mark.parametrize("backend", BACKENDS)
def test_oracle_splits_along_the_local_normal(backend):
    """On a cylinder the oracle regulates the true N and T at the moving contact; nominal's split is the plane's."""
    sc = PAPER.with_(surface_shape="cylinder", surface_radius=0.05)
    r = run_scenario(sc, "oracle", duration=3.0, backend=backend)
    tail = r.t > 2.5
    assert np.abs(r.f_n[tail] - 1.0).max() < 0.01 and np.abs(r.f_t[tail] - 0.3).max() < 0.01
    # its measured split is the true one: it reads the normal at its O4 (not the tangent plane of the start)
    np.testing.assert_allclose(r.internals["f_n_meas"][tail], r.f_n[tail], atol=1e-3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_slip_on_a_sphere_obeys_coulomb(arm, backend):
    """A push harder than μN along a sphere: |T| = μN while it slides, against the material point's slip."""
    q0 = st.planar_ik(0.55, R_TIP - 0.002, -math.pi / 2)
    o4 = arm.tip_position(q0)
    surface = st.Surface.sphere(o4 - (0.05 + R_TIP - 0.002) * np.array([0, 0, 1.0]), 0.05)
    J, u = arm.tip_jacobian(q0), arm.tip_rotation(q0)[:, 0]
    tau_c = J[:3].T @ u + J[0] * 0.8
    mu = 0.3
    r = st.simulate(arm, st.SoftTip(friction=mu), surface, lambda t, q, v, s: arm.gravity(q) - 0.5 * v + tau_c, q0,
                    duration=0.3, backend=backend)
    s = r.slip & r.contact
    assert s.sum() > 20
    np.testing.assert_allclose(np.abs(r.f_t[s]), mu * r.f_n[s], rtol=1e-9)
    for k in np.flatnonzero(s)[::5]:
        plant = Plant(arm, st.SoftTip(friction=mu), surface)
        _, _, _, T, cs = _true_frame(plant, r.q[k])
        v_mat = T[0] @ material_point_velocity(arm, r.q[k], r.v[k], cs)
        if abs(v_mat) > 1e-6:
            assert r.f_t[k] * v_mat < 0.0
    assert SLIP == 2
