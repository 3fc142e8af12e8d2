r"""``softtip bench``: the speed of the compiled kernel, measured in one run, interleaved, best of N.

(a) the paper scenario, built-in MiFRENN, the default integrator and step, on the kernel:
    ``us_per_step``, ``realtime_factor``;
(b) the same on the Python backend: ``python_us_per_step``;
(c) a cheap Python controller (gravity compensation, damping and a constant contact push
    :math:`J^\top(q_0)\,(0, -1\,\mathrm{N})`: the tip pressed on the plane with 1 N) called back from our
    kernel, against MuJoCo stepping the same arm (masses, inertias, lengths; a tip calibrated to the seed
    law, :func:`calibrate_mujoco`) with the same controller object from a Python loop:
    ``ratio_to_mujoco`` = ours / MuJoCo (``None`` when MuJoCo is not installed:
    ``pip install 'softtip-pin[bench]'``); ``contact_fraction``: the share of (c)'s samples in contact;
(c') the same law with no Python in the loop: MuJoCo's native ``mujoco.rollout`` (``gravcomp="1"``, joint
    damping, the push as a constant ``ctrl``; Euler, one thread): ``ratio_to_mujoco_native`` = (a) / (c'),
    our whole paper loop (heun, MiFRENN, the full log) against MuJoCo's cheapest law;
(d) the Pinocchio calls one step of (a) makes (the plant's evaluations, the controller's, and the
    energies of the logged sample), timed inside the kernel: ``floor_us_per_step``; ``ratio_to_floor`` = (a) / (d);
(e) (a) on a curved surface, the ``press-sphere`` scenario (the same arm, start, controller and step on a
    ball of 5 cm; φ, n, ∇²φ and the tangents evaluated at every evaluation): ``curved_us_per_step`` in the
    notes, and ``ratio_curved`` = (e) / (a), of the compiled loops (the kernel's cost; target ≤ 1.2) and of
    the wall times;
(f) (e) with its ball as a triangle mesh of 20 480 faces (an icosphere of the same centre and radius:
    coal's point query and the region's φ, n, H at every evaluation, mesh_surface.hpp):
    ``mesh_us_per_step``, ``mesh_loop_us_per_step`` and ``ratio_mesh`` = (f) / (a) of the compiled loops
    in the notes (the target is ≤ 2).

Each repetition runs (a), (e), (f), (b), (c), MuJoCo, MuJoCo native and (d) in turn (a shared machine drifts;
interleaving spreads the drift over all of them), and the best of the repetitions is kept. (a) and (d) are
sampled alike: one block of the rollout's number of steps each repetition (a best of many short
blocks would favour the floor).

**The MuJoCo tip** (docs/performance.md, "The contact laws side by side"). MuJoCo's soft contact is not
a modulus: in a static equilibrium its normal force is about linear in the penetration, with a stiffness
set by ``solref`` and ``solimp`` *and by the body's mass* (the constraint's regularisation scales with
``body_invweight0``). So a tip matched to the seed law :math:`N = \pi E p^2` is matched for one model:
:func:`calibrate_mujoco` finds, for the given arm, the direct stiffness (``solref = "-k -5"``,
``solimp = "0.9 0.9"``) whose static equilibrium presses ``p_match`` (2 mm) at the seed law's force
there, from MuJoCo's own equilibria (:func:`mujoco_static_curve`, 3 s of settling: within 0.1 % of 6 s).
For the shipped arm k = 42.9 (issue 22's 40.84 is this after 1 s of settling: 1.95 mm); another robot
gets its own.
"""

from __future__ import annotations

import inspect
import math
import time

import numpy as np

__all__ = ["run_bench", "KEYS", "TARGETS", "targets_line",
           "CheapController", "mjcf", "contact_push", "calibrate_mujoco", "mujoco_static_curve",
           "seed_force", "hydroelastic_force", "hertz_force", "calibrated_solref"]

KEYS = ("us_per_step", "realtime_factor", "python_us_per_step", "ratio_to_mujoco", "ratio_to_mujoco_native",
        "contact_fraction", "floor_us_per_step", "ratio_to_floor")

TARGETS = {"realtime_factor": (">=", 250.0), "contact_fraction": (">=", 0.95), "ratio_to_mujoco": ("<=", 1.0),
           "ratio_to_mujoco_native": ("<=", 0.8), "ratio_to_floor": ("<=", 1.3), "ratio_curved": ("<=", 1.2)}
"""The bench's targets, in one place: ``softtip bench`` prints them, docs/performance.md cites them
(``tests/test_outputs_say.py`` reads both). ratio_to_floor: issue 22's 1.3 (issue 9 asked 1.5)."""


def targets_line() -> str:
    """``targets: realtime_factor >= 250, ...`` as ``softtip bench`` prints it."""
    return "targets: " + ", ".join(f"{k} {op} {v:g}" for k, (op, v) in TARGETS.items())


CONTACT_PUSH = 1.0
"""[N] The cheap controller's push on the plane (case c): J^T(q0) (0, -1 N), the tip pressed at 1 N."""
MJ_DAMPING_REF = 5.0
"""The calibrated MuJoCo tip's direct damping (solref = "-k -5")."""
MJ_SOLIMP = (0.9, 0.9)
"""The calibrated MuJoCo tip's constant impedance (solimp = "0.9 0.9": no width, the force linear in p)."""
MJ_DEFAULT_SOLREF, MJ_DEFAULT_SOLIMP = "0.03 1", "0.5 0.9 0.005"
"""The tip the bench used before issue 22 (uncalibrated: 7x stiffer than the seed law at 1 N)."""


class CheapController:
    """Gravity compensation, damping and a constant push: what a Python controller costs at least."""

    name = "cheap"

    def __init__(self, arm, kv: float = 1.0, push=(0.0, 0.0, 0.0)) -> None:
        import pinocchio as pin

        self._g = pin.computeGeneralizedGravity
        self.model, self.data = arm.model, arm.model.createData()
        self.kv = kv
        self.push = np.zeros(arm.nv)
        self.push[: len(push)] = push[: arm.nv]

    def __call__(self, t, q, v, sensors):  # noqa: D102 - the controller signature
        return self._g(self.model, self.data, q) - self.kv * v + self.push


def contact_push(arm, q0, force: float = CONTACT_PUSH, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    r"""The joint torques :math:`J^\top(q_0)\,(-f\,n)` that press the tip centre on the plane with ``force`` [N]."""
    J = arm.tip_jacobian(q0)[:3]
    return J.T @ (-float(force) * np.asarray(normal, float))


def mjcf(params=None, r: float = 0.015, integrator: str = "Euler", solref: str = MJ_DEFAULT_SOLREF,
         solimp: str = MJ_DEFAULT_SOLIMP, gravcomp: bool = False, damping: float = 0.0) -> str:
    """The shipped 3-DoF arm as MJCF (same masses, inertias, lengths), a sphere tip, a floor plane.

    ``gravcomp``: MuJoCo compensates gravity itself (``gravcomp="1"`` on every body); ``damping``: joint
    damping [N·m·s/rad]; with both, a constant ``ctrl`` is the cheap controller's law (native rollout).
    """
    from ..robot.arm_params import DEFAULT_ARM

    p = params or DEFAULT_ARM
    gc = ' gravcomp="1"' if gravcomp else ""
    dj = f' damping="{damping!r}"' if damping else ""

    def body(i, inner):
        L, m = p.lengths[i], p.masses[i]
        inertia = p.link_inertia(i)
        pos = "0 0 0" if i == 0 else f"{p.lengths[i - 1]} 0 0"
        return (f'<body name="link{i + 1}" pos="{pos}"{gc}><joint name="j{i + 1}" type="hinge" axis="0 -1 0"{dj}/>'
                f'<inertial pos="{L / 2} 0 0" mass="{m}" diaginertia="{inertia[0, 0]} {inertia[1, 1]} '
                f'{inertia[2, 2]}"/><geom type="capsule" fromto="0 0 0 {L} 0 0" size="{p.link_radius}" '
                f'contype="0" conaffinity="0"/>{inner}</body>')

    tip = (f'<geom name="tipgeom" type="sphere" pos="{p.l3} 0 0" size="{r}" friction="1 0.005 0.0001" '
           f'solref="{solref}" solimp="{solimp}"/>')
    return (f'<mujoco><option timestep="0.001" gravity="0 0 -9.81" integrator="{integrator}"/><worldbody>'
            f'<geom name="floor" type="plane" size="2 2 0.1"/>{body(0, body(1, body(2, tip)))}</worldbody>'
            '<actuator><motor joint="j1"/><motor joint="j2"/><motor joint="j3"/></actuator></mujoco>')


def calibrated_solref(stiffness: float) -> str:
    """The calibrated tip's ``solref``: direct stiffness and damping (negative values)."""
    return f"{-float(stiffness):.10g} {-float(MJ_DAMPING_REF):.10g}"


def seed_force(p, E: float = 1.0e5):
    r"""The seed law at cos θ = 1 (eq. 2): :math:`N = \pi E p^2` [N]."""
    p = np.asarray(p, float)
    return np.where(p > 0, np.pi * E * p * p, 0.0)


def hydroelastic_force(p, E: float = 1.0e5, R: float = 0.015):
    r"""Drake's hydroelastic sphere on a rigid plane: :math:`N = \pi E p^2 (1 - 2p/3R)` [N].

    The pressure field :math:`E\,(1 - \rho/R)` (ρ the distance from the centre) integrated over the disc
    of the plane inside the ball: :math:`\int_0^a E\,(1 - \sqrt{(R-p)^2 + s^2}/R)\,2\pi s\,ds`,
    :math:`a^2 = 2Rp - p^2`, gives exactly :math:`\pi E p^2 (1 - 2p/3R)`; for p ≪ R it is the seed law.
    """
    p = np.asarray(p, float)
    return np.where(p > 0, np.pi * E * p * p * (1.0 - 2.0 * p / (3.0 * R)), 0.0)


def hertz_force(p, E: float = 1.0e5, R: float = 0.015, nu: float = 0.5):
    r"""Hertz, an elastic sphere on a rigid plane: :math:`N = \tfrac43 E^* \sqrt R\, p^{3/2}`.

    :math:`E^* = E/(1-\nu^2)`, ν = 0.5 (an incompressible rubber) by default.
    """
    p = np.asarray(p, float)
    return np.where(p > 0, 4.0 / 3.0 * E / (1.0 - nu * nu) * np.sqrt(R) * np.abs(p) ** 1.5, 0.0)


def mujoco_static_curve(arm, q0, forces, solref: str, solimp: str, settle: float = 3.0, kv: float = 1.0,
                        params=None, r: float = 0.015) -> np.ndarray:
    r"""MuJoCo's static equilibria of ``arm``'s twin pressed by :func:`contact_push` with each force.

    Each force is held ``settle`` s (gravity compensated, joint damping ``kv``, a constant ``ctrl``; one
    ``mujoco.rollout`` of all of them); at the end the contact's penetration and normal force
    (``mj_contactForce``) are read. Returns an (n, 3) array: p [m], N [N], the largest joint speed left
    [rad/s] (the equilibrium's check).
    """
    import mujoco
    import mujoco.rollout

    model = mujoco.MjModel.from_xml_string(mjcf(params, r, "Euler", solref, solimp, gravcomp=True, damping=kv))
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    forces = np.atleast_1d(np.asarray(forces, float))
    ctrl = np.array([contact_push(arm, q0, f) for f in forces])[:, None, :]
    nstep = int(round(settle / model.opt.timestep))
    states, _ = mujoco.rollout.rollout(model, data, np.tile(state0, (len(forces), 1)), ctrl, nstep=nstep)
    out = np.full((len(forces), 3), np.nan)
    f6 = np.zeros(6)
    for i, st in enumerate(states[:, -1]):
        mujoco.mj_setState(model, data, st, spec)
        data.ctrl[:] = ctrl[i, 0]  # the state holds no ctrl; the force balances the push
        mujoco.mj_forward(model, data)
        if data.ncon:
            mujoco.mj_contactForce(model, data, 0, f6)
            out[i] = (-data.contact[0].dist, f6[0], float(np.abs(data.qvel).max()))
        else:
            out[i] = (0.0, 0.0, float(np.abs(data.qvel).max()))
    return out


_CALIBRATED: dict = {}


def calibrate_mujoco(arm, q0, E: float = 1.0e5, p_match: float = 0.002, r: float = 0.015, kv: float = 1.0,
                     params=None, k0: float = 40.0, iterations: int = 4) -> float:
    r"""The direct stiffness k (``solref = "-k -5"``, ``solimp = "0.9 0.9"``) matching the seed law at ``p_match``.

    MuJoCo's equilibrium penetration at a force F is about F/k (its force is linear in p at a constant
    impedance), scaled by the body's mass through ``body_invweight0``: the stiffness is found for this arm
    (its MJCF twin, ``params``) at ``q0``, by secant steps on log k until the static equilibrium under
    the seed law's force :math:`\pi E p_{match}^2` presses ``p_match`` (to 0.1 %). Cached per arguments.
    """
    key = (id(arm), tuple(np.round(q0, 12)), E, p_match, r, kv, id(params))
    if key in _CALIBRATED:
        return _CALIBRATED[key]
    target = float(seed_force(p_match, E))
    solimp = " ".join(repr(x) for x in MJ_SOLIMP)
    k = k0
    for _ in range(iterations):
        p = mujoco_static_curve(arm, q0, [target], calibrated_solref(k), solimp, kv=kv, params=params, r=r)[0, 0]
        if not p > 0:
            break
        k *= float(p) / p_match  # p ∝ 1/k at a fixed force
        if abs(p / p_match - 1.0) < 1e-3:
            break
    _CALIBRATED[key] = k
    return k


def _mujoco_run(arm, duration: float, q0: np.ndarray, xml: str, push: np.ndarray) -> tuple[float, float]:
    """MuJoCo + the cheap Python controller from a Python loop: (µs a step, the share of steps in contact)."""
    import mujoco

    from ..physics.sensors import Sensors

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    ctrl = CheapController(arm, push=push)
    sensors = Sensors()
    n = int(round(duration / model.opt.timestep))
    step = mujoco.mj_step
    touching = 0
    t0 = time.perf_counter()
    for _ in range(n):
        data.ctrl[:] = ctrl(data.time, data.qpos.copy(), data.qvel.copy(), sensors)
        step(model, data)
        touching += data.ncon > 0
    return (time.perf_counter() - t0) / n * 1e6, touching / n


def _mujoco_native(duration: float, q0: np.ndarray, xml: str, push: np.ndarray) -> tuple[float, float]:
    """MuJoCo's own rollout of the cheap law: µs a step, and the final penetration [m].

    gravcomp, joint damping, a constant ctrl; one thread, ``mujoco.rollout``.
    """
    import mujoco
    import mujoco.rollout

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    n = int(round(duration / model.opt.timestep))
    ctrl = np.asarray(push, float)[None, None, :]
    t0 = time.perf_counter()
    states, _ = mujoco.rollout.rollout(model, data, state0[None, :], ctrl, nstep=n)
    us = (time.perf_counter() - t0) / n * 1e6
    mujoco.mj_setState(model, data, states[0, -1], spec)
    mujoco.mj_forward(model, data)
    return us, (-data.contact[0].dist if data.ncon else 0.0)


def run_bench(duration: float = 5.0, repeat: int = 5, python_duration: float | None = None,
              progress=None) -> tuple[dict, dict]:
    """Measure (a)–(e); returns ``(result, notes)``: the :data:`KEYS`, and what was run (for the table)."""
    from .._validate import check_range
    from ..control.factory import make_controller
    from ..exceptions import ParameterError

    duration = check_range("--duration", duration, 0.0, 3600.0, low_open=True, unit="s")
    if isinstance(repeat, bool) or not isinstance(repeat, int) or not 1 <= repeat <= 1000:
        raise ParameterError("--repeat", repeat, "an integer in [1, 1000]")
    if python_duration is not None:
        python_duration = check_range("python_duration", python_duration, 0.0, 3600.0, low_open=True, unit="s")
    from ..physics.plant import Plant
    from ..physics.surface import Surface
    from ..robot.model import load_arm
    from ..sim import kernel
    from ..sim.scenario import PAPER, PRESS_SPHERE
    from ..sim.simulate import DEFAULT_DT, simulate

    if not kernel.available():
        from ..exceptions import SofttipError

        raise SofttipError(f"softtip bench needs the compiled kernel: {kernel.unavailable_reason()}")
    integrator = inspect.signature(simulate).parameters["integrator"].default
    dt = DEFAULT_DT
    sc, arm, _ = PAPER.prepared(load_arm())  # gains from the model, the start pose by IK (run_scenario's)
    surface = sc.surface()
    plant = Plant(arm, sc.tip, surface)
    q0, v0 = sc.initial_state(arm)
    n_steps = int(round(duration / dt))
    py_duration = python_duration or min(duration, 2.0)
    py_steps = int(round(py_duration / dt))
    try:
        import mujoco  # noqa: F401

        mj_reason = ""
    except ImportError:
        mj_reason = "MuJoCo is not installed (pip install 'softtip-pin[bench]')"

    def paper(backend: str, dur: float) -> float:
        ctrl = make_controller("mifrenn", arm, plant, gains=sc.gains, setpoints=sc.setpoints, nominal=sc.nominal,
                               settings=sc.mifrenn)
        t0 = time.perf_counter()
        r = simulate(arm, sc.tip, surface, ctrl, q0, v0, dur, dt, integrator=integrator, plant=plant,
                     control_period=sc.control_period, sensor=sc.sensor, backend=backend)
        wall = time.perf_counter() - t0
        if not r.success:
            raise RuntimeError(r.message)
        if backend == "kernel":
            best["loop"] = min(best["loop"], r.meta["loop_time"])
        return wall

    sc_c, _, _ = PRESS_SPHERE.prepared(arm)
    surface_c = sc_c.surface()
    plant_c = Plant(arm, sc_c.tip, surface_c)
    q0c, v0c = sc_c.initial_state(arm)

    def curved() -> float:
        ctrl = make_controller("mifrenn", arm, plant_c, gains=sc_c.gains, setpoints=sc_c.setpoints,
                               nominal=sc_c.nominal, settings=sc_c.mifrenn)
        t0 = time.perf_counter()
        r = simulate(arm, sc_c.tip, surface_c, ctrl, q0c, v0c, duration, dt, integrator=integrator, plant=plant_c,
                     control_period=sc_c.control_period, sensor=sc_c.sensor, backend="kernel")
        wall = time.perf_counter() - t0
        if not r.success:
            raise RuntimeError(r.message)
        best["loop_c"] = min(best["loop_c"], r.meta["loop_time"])
        return wall / n_steps * 1e6

    # (f): (e) with its ball as a mesh of 20 480 triangles (an icosphere of the same centre and radius)
    import trimesh

    surface_m = Surface.mesh(trimesh.creation.icosphere(subdivisions=5, radius=surface_c.radius),
                             position=surface_c.center)
    plant_m = Plant(arm, sc_c.tip, surface_m)

    def meshed() -> float:
        ctrl = make_controller("mifrenn", arm, plant_m, gains=sc_c.gains, setpoints=sc_c.setpoints,
                               nominal=sc_c.nominal, settings=sc_c.mifrenn)
        t0 = time.perf_counter()
        r = simulate(arm, sc_c.tip, surface_m, ctrl, q0c, v0c, duration, dt, integrator=integrator, plant=plant_m,
                     control_period=sc_c.control_period, sensor=sc_c.sensor, backend="kernel")
        wall = time.perf_counter() - t0
        if not r.success:
            raise RuntimeError(r.message)
        best["loop_m"] = min(best["loop_m"], r.meta["loop_time"])
        return wall / n_steps * 1e6

    push = contact_push(arm, q0)  # J^T(q0) (0, -1 N): the tip pressed on the plane at 1 N
    if not mj_reason:
        k_mj = calibrate_mujoco(arm, q0, E=sc.tip.young_modulus, r=sc.tip.radius)
        solimp = " ".join(repr(x) for x in MJ_SOLIMP)
        xml_mj = mjcf(r=sc.tip.radius, solref=calibrated_solref(k_mj), solimp=solimp)
        xml_native = mjcf(r=sc.tip.radius, solref=calibrated_solref(k_mj), solimp=solimp, gravcomp=True, damping=1.0)

    def cheap_kernel() -> float:
        t0 = time.perf_counter()
        r = simulate(arm, sc.tip, surface, CheapController(arm, push=push), q0, v0, duration, dt,
                     integrator=integrator, plant=plant, backend="kernel")
        wall = (time.perf_counter() - t0) / n_steps * 1e6
        best["contact"] = float(np.mean(r.contact))
        return wall

    stages = {"euler": 1, "heun": 2, "rk4": 4}[integrator]
    kp = kernel.kernel_plant(plant)
    best = {k: math.inf for k in ("a", "b", "c", "mj", "native", "d", "loop", "e", "loop_c", "m", "loop_m")}
    for i in range(repeat):
        best["a"] = min(best["a"], paper("kernel", duration) / n_steps * 1e6)
        best["e"] = min(best["e"], curved())  # right after (a): the two see the same machine
        best["m"] = min(best["m"], meshed())
        best["b"] = min(best["b"], paper("python", py_duration) / py_steps * 1e6)
        best["c"] = min(best["c"], cheap_kernel())
        if not mj_reason:
            us_mj, best["mj_contact"] = _mujoco_run(arm, duration, q0, xml_mj, push)
            best["mj"] = min(best["mj"], us_mj)
            us_nat, best["native_p"] = _mujoco_native(duration, q0, xml_native, push)
            best["native"] = min(best["native"], us_nat)
        best["d"] = min(best["d"], kp.floor_us_per_step(q0, v0 + 0.01, stages, n_steps, True, 1))
        if progress:
            progress(i + 1, repeat)
    us = best["a"]
    result = {
        "us_per_step": us,
        "realtime_factor": dt * 1e6 / us,
        "python_us_per_step": best["b"],
        "ratio_to_mujoco": None if mj_reason else best["c"] / best["mj"],
        "ratio_to_mujoco_native": None if mj_reason else us / best["native"],
        "contact_fraction": best["contact"],
        "floor_us_per_step": best["d"],
        "ratio_to_floor": us / best["d"],
    }
    notes = {"integrator": integrator, "dt": dt, "duration": duration, "python_duration": py_duration,
             "repeat": repeat, "cheap_us_per_step": best["c"], "mujoco_us_per_step": None if mj_reason else best["mj"],
             "mujoco_reason": mj_reason, "stages": stages,
             "mujoco_native_us_per_step": None if mj_reason else best["native"],
             "mujoco_contact_fraction": None if mj_reason else best["mj_contact"],
             "mujoco_native_final_p": None if mj_reason else best["native_p"],
             "mujoco_stiffness": None if mj_reason else k_mj, "push": [float(x) for x in push],
             "loop_us_per_step": best["loop"] / n_steps * 1e6,  # (a) without the Python around the loop
             "curved_us_per_step": best["e"], "curved_loop_us_per_step": best["loop_c"] / n_steps * 1e6,
             "ratio_curved_wall": best["e"] / us, "ratio_curved": best["loop_c"] / best["loop"],
             "mesh_triangles": int(len(surface_m.faces)), "mesh_us_per_step": best["m"],
             "mesh_loop_us_per_step": best["loop_m"] / n_steps * 1e6, "ratio_mesh": best["loop_m"] / best["loop"]}
    return result, notes
