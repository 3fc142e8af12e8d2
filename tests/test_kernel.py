"""The compiled kernel against the Python reference: every integrator, law, mode, controller, both arms.

Agreement: q, v and the forces within 1e-9 relative (built-in controllers, compiled; MiFRENN calls
libm's exp where numpy uses its SIMD exp); with a Python controller called back, within 1e-12
(bit-identical where the arithmetic is ordered the same: the tests below say which).
"""

import math
import warnings

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, NominalContact, Setpoints
from softtip_pin.control.factory import make_controller
from softtip_pin.exceptions import ParameterError, SimulationError
from softtip_pin.sim import kernel
from softtip_pin.sim.rollout import ARRAY_FIELDS
from softtip_pin.sim.scenario import PAPER, SCENARIOS, run_scenario

pytestmark = pytest.mark.skipif(not kernel.available(), reason=f"compiled kernel unavailable: "
                                f"{kernel.unavailable_reason()} (pip install . with a C++ compiler)")

Q_UP = st.planar_ik(0.55, 0.1, -math.pi / 2 - 0.3)  # the planar arm's tip 8.5 cm above the plane
FORCES = ("f_n", "f_t", "f_t2", "f_c", "lam", "wrench", "cone_ratio")


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    both = np.isnan(a) & np.isnan(b)
    assert not (np.isnan(a) ^ np.isnan(b)).any(), "NaN pattern differs"
    if both.all():
        return 0.0
    scale = max(float(np.max(np.abs(b[~both]))), 1e-300)
    return float(np.max(np.abs(np.where(both, 0.0, a - b)))) / scale


def assert_agree(a, b, tol):
    assert a.success == b.success and a.message == b.message
    assert a.meta.get("extra_pieces") == b.meta.get("extra_pieces")  # the impact pieces, step by step
    assert np.array_equal(a.contact, b.contact) and np.array_equal(a.slip, b.slip)
    worst = {f: _rel(getattr(a, f), getattr(b, f)) for f in ARRAY_FIELDS if f not in ("contact", "slip")}
    assert max(worst.values()) <= tol, worst
    assert sorted(a.internals) == sorted(b.internals)
    for key in b.internals:
        assert _rel(a.internals[key], b.internals[key]) <= tol, key
    return worst


def both(monkeypatch, scenario, controller, **kw):
    """The scenario under both backends."""
    out = {bk: run_scenario(scenario, controller, backend=bk, **kw) for bk in ("kernel", "python")}
    assert out["kernel"].meta["backend"] == "kernel" and out["python"].meta["backend"] == "python"
    return out["kernel"], out["python"]


@pytest.mark.parametrize("integrator", ["euler", "heun", "rk4"])
@pytest.mark.parametrize("controller", ["mifrenn", "adaptive", "oracle", "nominal", "damping"])
def test_paper_every_integrator_and_controller(monkeypatch, integrator, controller):
    a, b = both(monkeypatch, PAPER, controller, duration=1.0, integrator=integrator)
    if controller == "damping":  # gravity compensation holds the tip where IK put it, touching: no force
        assert np.nanmax(b.f_n) < 1e-9
    else:  # touching at rest, then rolling
        assert b.contact.mean() > 0.95 and (b.contact & ~b.slip).sum() > 500
    assert_agree(a, b, 1e-9)


@pytest.mark.parametrize("controller", ["mifrenn", "adaptive"])
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_scenario_library(monkeypatch, name, controller):
    """touchdown (free, then contact), tilt, energy law, explore (rolling then sliding), noisy sensor."""
    sc = SCENARIOS[name]
    a, b = both(monkeypatch, sc, controller, duration=min(sc.duration, 2.5))
    # sliding over a curved surface while learning its normal amplifies the backends' last-bit differences
    # (the same as the plane's at 0.1 s, 1e-20 m/s) to 1e-10 m/s in a second: a looser bound there only
    assert_agree(a, b, 1e-7 if name in ("contour", "contour-repeat") else 1e-9)
    if name == "touchdown":
        assert not b.contact[0] and b.contact[-1]
    if name == "explore":
        assert b.slip[b.t > 1.6].mean() > 0.5


@pytest.mark.parametrize("law", ["seed", "energy"])
@pytest.mark.parametrize("integrator", ["euler", "heun", "rk4"])
def test_passive_bounce_free_touchdown_liftoff_slip(arm, law, integrator):
    """A passive arm dropped on the plane: free flight, touchdowns, lift-offs, slips (μ = 0.3)."""
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, friction=0.3, law=law, damping=2.0)
    surface = st.Surface()
    q0 = st.planar_ik(0.55, 0.03, -math.pi / 2 - 0.3)
    runs = [st.simulate(arm, tip, surface, st.zero_torque, q0, duration=0.6, dt=5e-4, integrator=integrator,
                        backend=bk, raise_on_error=False) for bk in ("kernel", "python")]
    b = runs[1]
    assert not b.contact[0] and b.contact.any()
    assert (np.diff(b.contact.astype(int)) == -1).any() or b.slip.any()
    worst = assert_agree(runs[0], b, 1e-12)  # a Python controller: the same arithmetic, call for call
    assert max(worst[f] for f in ("q", "v") + FORCES) <= 1e-12


def test_python_controller_bit_identical(arm):
    """A user's controller (reads the wrist reading, logs internals, has set-points) called from C++."""

    class Push:
        name = "push"

        def __init__(self):
            self.seen = []

        def reset(self, arm_, q0, v0):
            self.seen.clear()

        def setpoints(self, t):
            return 1.0, 0.0

        def record(self):
            # a vector under a name the built-in controllers log as a scalar (F_cmd) is the user's choice
            return {"wz": self.w, "pair": np.array([self.w, -self.w]), "F_cmd": np.array([self.w, 1.0])}

        def __call__(self, t, q, v, sensors):
            self.w = float(sensors.wrench[2])
            self.seen.append(sensors.t)
            return arm.gravity(q) - 0.8 * v + np.array([0.0, 0.0, -0.05])

    sc = PAPER
    q0, v0 = sc.initial_state(arm)
    r = [st.simulate(arm, sc.tip, sc.surface(), Push(), q0, v0, duration=0.5, backend=bk, control_period=2e-3)
         for bk in ("kernel", "python")]
    for f in ARRAY_FIELDS:
        assert np.array_equal(getattr(r[0], f), getattr(r[1], f), equal_nan=True), f
    for key in ("wz", "pair", "F_cmd"):
        assert np.array_equal(r[0].internals[key], r[1].internals[key], equal_nan=True)


@pytest.fixture(scope="module")
def ur5():
    arm = st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, axis=(0, 0, 1))
    q0 = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])
    o4 = arm.tip_position(q0)
    surface = st.Surface(point=(0, 0, o4[2] - 0.015), normal=(0, 0, 1))
    return arm, tip, surface, st.Plant(arm, tip, surface), q0


@pytest.mark.parametrize("controller", ["mifrenn", "adaptive", "oracle", "nominal", "damping"])
@pytest.mark.parametrize("integrator", ["heun", "rk4"])
def test_ur5_two_rolling_rows(ur5, controller, integrator):
    arm, tip, surface, plant, q0 = ur5
    out = []
    for bk in ("kernel", "python"):
        ctrl = make_controller(controller, arm, plant, nominal=NominalContact(axis=(0, 0, 1)),
                               setpoints=Setpoints(1.0, 0.2), gains=ForceGains(kv=6.0))
        out.append(st.simulate(arm, tip, surface, ctrl, q0, duration=0.6, plant=plant, integrator=integrator,
                               backend=bk))
    assert (not out[1].contact.any()) if controller == "damping" else out[1].contact.mean() > 0.95
    assert_agree(out[0], out[1], 1e-9)


def test_ur5_slip_in_3d(ur5):
    arm, _, _, _, q0 = ur5
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, axis=(0, 0, 1), friction=0.1)
    o4 = arm.tip_position(q0)
    surface = st.Surface(point=(0, 0, o4[2] - 0.015), normal=(0, 0, 1))
    plant = st.Plant(arm, tip, surface)
    out = []
    for bk in ("kernel", "python"):
        ctrl = make_controller("nominal", arm, plant, nominal=NominalContact(axis=(0, 0, 1)),
                               setpoints=Setpoints(1.0, 0.5), gains=ForceGains(kv=6.0))
        out.append(st.simulate(arm, tip, surface, ctrl, q0, duration=0.6, plant=plant, backend=bk))
    assert out[1].slip.any()
    assert_agree(out[0], out[1], 1e-9)


@pytest.mark.parametrize("ki", [None, 0.0])
@pytest.mark.parametrize("tilt", [-0.8, 0.7])
@pytest.mark.parametrize("controller", ["mifrenn", "adaptive"])
def test_the_learners_at_the_oracles_edge(monkeypatch, controller, tilt, ki):
    """The cone hold (tangent_target) and the plane angle tied along the force, compiled as in Python."""
    sc = PAPER.with_(surface_tilt=tilt)
    if ki is not None:
        sc = sc.with_(**{"gains.ki_n": ki, "gains.ki_t": ki})
    a, b = both(monkeypatch, sc, controller, duration=1.5)
    assert_agree(a, b, 1e-9)
    # the hold was active (the regulated tangent set-point, f_t_meas + e_t, below the scenario's) and released
    for r in (a, b):
        held = r.f_t_des - (r.internals["f_t_meas"] + r.internals["e_t"])
        assert np.nanmax(held) > 0.05 and np.all(np.abs(held[-100:]) < 1e-12)
    for bk in ("kernel", "python"):  # the plane is learned: psi_hat near -tilt (the assumed plane turned onto the true)
        r = a if bk == "kernel" else b
        assert abs(r.internals["psi_hat"][-1] + tilt) < 0.01, bk


def test_controller_state_copied_back(monkeypatch):
    a, b = both(monkeypatch, PAPER, "mifrenn", duration=0.3)
    sc, arm, _ = PAPER.prepared(st.load_arm())  # gains from the model, start pose by IK
    ctrl_k = make_controller("mifrenn", arm, gains=sc.gains, setpoints=sc.setpoints,
                             nominal=sc.nominal, settings=sc.mifrenn)
    q0, v0 = sc.initial_state(arm)
    ctrl_p = make_controller("mifrenn", arm, gains=sc.gains, setpoints=sc.setpoints,
                             nominal=sc.nominal, settings=sc.mifrenn)
    for c, bk in ((ctrl_k, "kernel"), (ctrl_p, "python")):
        st.simulate(arm, sc.tip, sc.surface(), c, q0, v0, duration=0.3, backend=bk)
    assert np.allclose(ctrl_k.network.beta, ctrl_p.network.beta, rtol=0, atol=1e-12)
    assert ctrl_k.I_n == pytest.approx(ctrl_p.I_n, rel=1e-9) and ctrl_k._t_last == ctrl_p._t_last
    assert ctrl_p._travel > 0 and ctrl_k._travel == pytest.approx(ctrl_p._travel, rel=1e-9)  # the cone hold's state
    assert ctrl_k.targets == pytest.approx(ctrl_p.targets)
    rk, rp = ctrl_k.record(), ctrl_p.record()
    assert sorted(rk) == sorted(rp)
    for key in rp:
        assert np.allclose(rk[key], rp[key], rtol=1e-9, atol=0, equal_nan=True), key  # slide_friction: NaN, no slide


def test_kernel_plant_built_once_and_kept_off_the_python_objects(arm):
    plant = st.Plant(arm, PAPER.tip, PAPER.surface())
    before = set(vars(plant)) | {"arm:" + k for k in vars(arm)}
    q0, v0 = PAPER.initial_state(arm)
    st.simulate(arm, PAPER.tip, PAPER.surface(), st.zero_torque, q0, v0, duration=0.01, plant=plant)
    assert kernel.kernel_plant(plant) is kernel.kernel_plant(plant)  # built once for this plant
    assert set(vars(plant)) | {"arm:" + k for k in vars(arm)} == before  # no state added to them


@pytest.mark.parametrize("backend", ["kernel", "python"])
def test_log_every_thins_the_same_samples(arm, backend):
    sc, arm, _ = PAPER.prepared(arm)
    q0, v0 = sc.initial_state(arm)
    ctrl = make_controller("nominal", arm, gains=sc.gains, setpoints=sc.setpoints, nominal=sc.nominal)
    full = st.simulate(arm, sc.tip, sc.surface(), ctrl, q0, v0, duration=0.3, backend=backend)
    thin = st.simulate(arm, sc.tip, sc.surface(), ctrl, q0, v0, duration=0.3, backend=backend, log_every=7)
    assert len(thin) == -(-len(full) // 7)
    for f in ARRAY_FIELDS:
        assert np.array_equal(getattr(thin, f), getattr(full, f)[::7], equal_nan=True), f
    for key, val in full.internals.items():
        assert np.array_equal(thin.internals[key], val[::7], equal_nan=True), key


@pytest.mark.parametrize("bad", [lambda t, q, v, s: np.array([1.0, np.nan, 0.0]), lambda t, q, v, s: [1.0, 2.0]])
def test_bad_torque_same_error(arm, bad):
    sc = PAPER
    q0, v0 = sc.initial_state(arm)
    errs = []
    for bk in ("kernel", "python"):
        with pytest.raises(SimulationError) as e:
            st.simulate(arm, sc.tip, sc.surface(), bad, q0, v0, duration=0.1, backend=bk)
        errs.append(e.value)
    assert str(errs[0]) == str(errs[1]) and errs[0].time == errs[1].time
    assert len(errs[0].rollout) == len(errs[1].rollout)


def test_divergence_same_error(arm):
    """Too soft a tip for a strong push: the tip centre goes through the surface, same message."""
    tip = st.SoftTip(radius=0.015, young_modulus=1e3)
    q0 = st.planar_ik(0.55, 0.015, -math.pi / 2 - 0.3)

    def shove(t, q, v, s):
        return arm.gravity(q) + np.array([-20.0, 0.0, 0.0])

    rs = [st.simulate(arm, tip, st.Surface(), shove, q0, duration=1.0, backend=bk, raise_on_error=False)
          for bk in ("kernel", "python")]
    assert not rs[1].success
    assert rs[0].message == rs[1].message
    assert_agree(rs[0], rs[1], 1e-12)


def test_unknown_backend_is_a_parameter_error(arm):
    with pytest.raises(ParameterError, match="backend"):
        st.simulate(arm, st.SoftTip(), st.Surface(), st.zero_torque, Q_UP, backend="fortran")


def test_default_backend_is_the_kernel(arm):
    r = st.simulate(arm, st.SoftTip(), st.Surface(), st.zero_torque, Q_UP, duration=0.01)
    assert r.meta["backend"] == "kernel"


def test_pinocchio_version_mismatch_falls_back_with_one_warning(monkeypatch, arm):
    import pinocchio

    monkeypatch.setattr(kernel, "_MODULE", None)
    monkeypatch.setattr(kernel, "_REASON", "")
    monkeypatch.setattr(pinocchio, "__version__", "0.0.1")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert not kernel.available()
        assert not kernel.available()  # decided once: one warning
    assert len([x for x in w if "built against Pinocchio" in str(x.message)]) == 1
    r = st.simulate(arm, st.SoftTip(), st.Surface(), st.zero_torque, Q_UP, duration=0.01)
    assert r.meta["backend"] == "python"
    with pytest.raises(ParameterError, match="built against"):
        st.simulate(arm, st.SoftTip(), st.Surface(), st.zero_torque, Q_UP, duration=0.01,
                    backend="kernel")


def test_encoders_are_read_only_copies_in_both_backends(arm):
    sc = PAPER
    q0, v0 = sc.initial_state(arm)

    def writer(t, q, v, s):
        q[0] = 0.0  # a controller may not move the robot by writing its encoders


    for bk in ("kernel", "python"):
        with pytest.raises(ValueError, match="read-only"):
            st.simulate(arm, sc.tip, sc.surface(), writer, q0, v0, duration=0.01, backend=bk)
    r = st.simulate(arm, sc.tip, sc.surface(), lambda t, q, v, s: np.zeros((arm.nv, 2))[:, 0], q0, v0,
                    duration=0.01, backend="kernel")  # a strided float64 vector is a valid torque
    assert r.success


@pytest.mark.parametrize("backend", ["kernel", "python"])
def test_ctrl_c_in_a_python_controller_keeps_the_partial_rollout(arm, backend, capfd):
    sc = PAPER
    q0, v0 = sc.initial_state(arm)

    def interrupted(t, q, v, s):
        if t >= 0.05:
            raise KeyboardInterrupt
        return arm.gravity(q)

    with pytest.raises(st.SimulationInterrupted) as e:
        st.simulate(arm, sc.tip, sc.surface(), interrupted, q0, v0, duration=1.0, backend=backend)
    assert e.value.time == pytest.approx(0.05) and len(e.value.rollout) == 50
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.parametrize("controller", ["mifrenn", "adaptive", "oracle", "nominal", "damping"])
def test_built_in_controllers_run_compiled(arm, controller):
    """No built-in controller is called back through Python: each has its compiled twin."""
    sc, arm, _ = PAPER.prepared(arm)
    plant = st.Plant(arm, sc.tip, sc.surface())
    ctrl = make_controller(controller, arm, plant, gains=sc.gains, setpoints=sc.setpoints, nominal=sc.nominal,
                           **({"settings": sc.mifrenn} if controller in ("mifrenn", "adaptive") else {}))
    q0, v0 = sc.initial_state(arm)
    ctrl.reset(arm, q0, v0)
    assert kernel._compiled_controller(ctrl, plant, kernel.kernel_plant(plant)) is not None


@pytest.mark.parametrize("controller", ["mifrenn", "nominal"])
def test_per_joint_damping_runs_compiled_and_agrees(monkeypatch, controller):
    # UR5's model gains give one Kv a joint (the damping floor of softtip_pin.control.gains): still compiled
    sc = PAPER.with_(robot="ur5")
    a, b = both(monkeypatch, sc, controller, duration=0.5)
    assert not np.isscalar(b.meta["scenario"]["gains"]["kv"])
    assert a.meta["controller_compiled"]
    assert_agree(a, b, 1e-9)


@pytest.mark.parametrize("robot", ["arm3", "ur5", "panda", "continuous"])
def test_lean_dynamics_pass_is_computeAllTerms_to_the_bit(robot):
    """kernel/include/softtip/dynamics.hpp against pinocchio.computeAllTerms: M (upper), nle, J, energies.

    Unaligned revolutes (arm3), aligned revolutes (UR5), prismatic fingers (Panda), continuous
    joints with nq = 2 (the double pendulum), at random states.
    """
    import pinocchio as pin

    from softtip_pin.physics.plant import Plant
    from softtip_pin.robot.robots import load_robot

    if robot == "continuous":
        arm = st.load_arm(st.example_robot_urdf("double_pendulum_description", "double_pendulum_continuous.urdf"),
                          tip_frame="link2")
    else:
        arm = load_robot(robot)[0]
    kp = kernel.kernel_plant(Plant(arm, PAPER.tip, PAPER.surface()))
    model, data = arm.model, arm.model.createData()
    rng = np.random.default_rng(3)
    for _ in range(25):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        v = rng.standard_normal(model.nv) * 2.0
        M, nle, J, kinetic, potential = kp.rigid_terms(q, v)
        pin.computeAllTerms(model, data, q, v)
        assert np.array_equal(M, np.triu(data.M))
        assert np.array_equal(nle, data.nle)
        assert np.array_equal(J, data.J)
        assert kinetic == data.kinetic_energy and potential == data.potential_energy


# --- curved surfaces (MODEL.md §6): the same agreement on every kind ------------------------------

CURVED = [("sphere", False), ("sphere", True), ("cylinder", False), ("cylinder", True)]
CURVED_IDS = [f"{k}-{'in' if i else 'out'}" for k, i in CURVED]


def _curved(scenario, shape, inside, radius=0.05):
    return scenario.with_(surface_shape=shape, surface_inside=inside, surface_radius=radius)


@pytest.mark.parametrize("integrator", ["euler", "heun", "rk4"])
@pytest.mark.parametrize("controller", ["mifrenn", "adaptive", "oracle", "nominal", "damping"])
@pytest.mark.parametrize("shape,inside", CURVED, ids=CURVED_IDS)
def test_curved_paper_every_integrator_and_controller(monkeypatch, shape, inside, integrator, controller):
    a, b = both(monkeypatch, _curved(PAPER, shape, inside), controller, duration=0.8, integrator=integrator)
    assert a.meta["surface"]["kind"] == shape and a.meta["controller_compiled"]
    if controller != "damping":
        assert b.contact.mean() > 0.95
    assert_agree(a, b, 1e-9)


@pytest.mark.parametrize("law", ["seed", "energy"])
@pytest.mark.parametrize("integrator", ["euler", "heun", "rk4"])
@pytest.mark.parametrize("shape,inside", CURVED, ids=CURVED_IDS)
def test_curved_passive_bounce_free_touchdown_liftoff_slip(arm, shape, inside, law, integrator):
    """A passive arm dropped on a ball or into a bowl (pipe): free flight, touchdowns, lift-offs, slips (μ = 0.3)."""
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, friction=0.3, law=law, damping=2.0)
    q0 = st.planar_ik(0.55, 0.03, -math.pi / 2 - 0.3)
    z = np.array([0.0, 0.0, 1.0])
    c = np.array([0.55, 0.0, 0.0]) + (0.08 if inside else -0.08) * z
    surface = st.Surface.sphere(c, 0.08, inside) if shape == "sphere" else st.Surface.cylinder(c, (0, 1, 0), 0.08,
                                                                                               inside)
    runs = [st.simulate(arm, tip, surface, st.zero_torque, q0, duration=0.5, dt=5e-4, integrator=integrator,
                        backend=bk, raise_on_error=False) for bk in ("kernel", "python")]
    b = runs[1]
    assert not b.contact[0] and b.contact.any() and b.slip.any()
    worst = assert_agree(runs[0], b, 1e-12)  # a Python controller: the same arithmetic, call for call
    assert max(worst[f] for f in ("q", "v") + FORCES) <= 1e-12


@pytest.mark.parametrize("controller", ["mifrenn", "adaptive", "oracle", "nominal"])
@pytest.mark.parametrize("shape,inside", CURVED, ids=CURVED_IDS)
def test_curved_ur5_two_rolling_rows(ur5, controller, shape, inside):
    arm, tip, _, _, q0 = ur5
    o4 = arm.tip_position(q0)
    d = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])  # the centre off the tip's axis
    R, s = 0.06, (-1.0 if inside else 1.0)
    if shape == "sphere":
        surface = st.Surface.sphere(o4 - s * (R + s * 0.015) * d, R, inside)
    else:  # a horizontal axis, under (or over) the tip
        surface = st.Surface.cylinder(o4 - s * (R + s * 0.015) * np.array([0, 0, 1.0]), (1, 0.5, 0), R, inside)
    plant = st.Plant(arm, tip, surface)
    assert len(plant.rows) == 2
    out = []
    for bk in ("kernel", "python"):
        ctrl = make_controller(controller, arm, plant, nominal=NominalContact(axis=(0, 0, 1)),
                               setpoints=Setpoints(1.0, 0.2), gains=ForceGains(kv=6.0))
        out.append(st.simulate(arm, tip, surface, ctrl, q0, duration=0.6, plant=plant, backend=bk))
    assert out[1].contact.mean() > 0.9
    assert_agree(out[0], out[1], 1e-9)


@pytest.mark.parametrize("shape,inside", CURVED, ids=CURVED_IDS)
def test_curved_surface_quantities_bit_identical(arm, shape, inside):
    """Where the operations are the same (φ, n, the tangents, p) the two backends agree to the bit."""
    from softtip_pin.physics.plant import STICK

    rng = np.random.default_rng(5)
    c = np.array([0.55, 0.01, 0.0]) + (0.05 if inside else -0.05) * np.array([0, 0, 1.0])
    surface = st.Surface.sphere(c, 0.05, inside) if shape == "sphere" else st.Surface.cylinder(
        c, (0.2, 1, 0.1), 0.05, inside)
    plant = st.Plant(arm, st.SoftTip(law="energy"), surface)
    kp = kernel.kernel_plant(plant)
    for _ in range(30):
        q = st.planar_ik(0.55 + rng.uniform(-0.01, 0.01), 0.013, -math.pi / 2 - rng.uniform(-0.4, 0.4))
        v, tau = rng.standard_normal(3), rng.standard_normal(3)
        ev = plant.evaluate(q, v, tau, STICK)
        k = kp.evaluate(q, v, tau, STICK, np.array([1.0, 0.0]), True)
        assert k["p"] == ev.p and k["cos_theta"] == ev.cos_theta
        assert np.array_equal(k["n"], ev.n) and np.array_equal(k["T"], ev.T)


def test_curved_touchdown_scenario_and_mesh_refused(monkeypatch):
    """The touchdown scenario (free, then contact) on a ball; a shape the kernel has no closed form for is refused."""
    a, b = both(monkeypatch, _curved(SCENARIOS["touchdown"], "sphere", False), "mifrenn", duration=1.5)
    assert not b.contact[0] and b.contact[-1]
    assert_agree(a, b, 1e-9)

    class Wavy(st.Surface):
        kind = "wavy"
        curved = True

    plant = st.Plant.__new__(st.Plant)
    plant.surface = Wavy()
    with pytest.raises(ParameterError, match="closed forms"):
        kernel.kernel_plant(plant)


@pytest.mark.parametrize("law", ["seed", "energy"])
@pytest.mark.parametrize("integrator", ["euler", "heun", "rk4"])
@pytest.mark.parametrize("shape,inside", CURVED, ids=CURVED_IDS)
def test_curved_ur5_every_law_and_integrator_python_controller(ur5, shape, inside, law, integrator):
    """UR5 pushed along its tool axis and sideways past μN on each kind (it slips in 3-D), a Python controller."""
    arm, _, _, _, q0 = ur5
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, axis=(0, 0, 1), friction=0.3, law=law)
    o4 = arm.tip_position(q0)
    R, s = 0.06, (-1.0 if inside else 1.0)
    d = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
    if shape == "sphere":
        surface = st.Surface.sphere(o4 - s * (R + s * 0.014) * d, R, inside)
    else:
        surface = st.Surface.cylinder(o4 - s * (R + s * 0.014) * np.array([0, 0, 1.0]), (1, 0.5, 0), R, inside)
    J, Rt = arm.tip_jacobian(q0), arm.tip_rotation(q0)
    tau_c = J[:3].T @ (1.0 * Rt[:, 2] + 0.6 * Rt[:, 0])  # into the surface and sideways past μN

    def push(t, q, v, sensors):
        return arm.gravity(q) - 6.0 * v + tau_c

    runs = [st.simulate(arm, tip, surface, push, q0, duration=0.3, integrator=integrator, backend=bk,
                        raise_on_error=False) for bk in ("kernel", "python")]
    b = runs[1]
    assert b.contact.mean() > 0.9 and b.slip.any()  # rolling on UR5's curved kinds: the controller tests above
    worst = assert_agree(runs[0], b, 1e-12)
    assert max(worst[f] for f in ("q", "v") + FORCES) <= 1e-12
