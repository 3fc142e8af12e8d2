r"""Fixed-step simulation of the soft-tip plant under a controller.

**The controller callback** (one signature everywhere)::

    tau = controller(t, q, v, sensors)

with ``t`` [s], ``q`` (nq,) and ``v`` (nv,) the encoders (read-only copies) and ``sensors``
a :class:`~softtip_pin.sensors.Sensors`: the wrist force/torque sensor's latest reading
(``sensors.wrench``, 6 values in the tip frame, sampled before ``t``: one step of delay).
Nothing else of the plant reaches the controller: it splits the reading into normal and
tangent forces with its own assumed surface. It returns the joint torque (nv,) [N·m], held
constant until its next instant.
A controller may also define ``reset(arm, q0, v0)``, ``targets`` (the ``(f_n_des, f_t_des)``
set-points of its last call, or a method ``setpoints(t)`` returning them) and ``record() -> dict``
(signals logged every sample into ``Rollout.internals``).

**The integrator** is explicit and fixed-step; the tangential contact mode (free, stick,
slip) is decided at the start of each step and frozen over it, the normal force follows
the state within the step. ``heun`` (RK2) is the default: the cheapest integrator that meets the
1 % force criterion at 1 ms with a wide (50×) margin; ``rk4`` for conservation-sensitive work.
docs/integrator.md has the measured error-versus-step curves that chose them and the step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ._validate import as_vector, check_range
from .contact import COS_THETA_MIN, SoftTip, Surface, contact_points, signed_angle
from .exceptions import ParameterError, SimulationError, SimulationInterrupted
from .model import Arm
from .plant import FREE, SLIP, STICK, Plant
from .rollout import Rollout
from .sensors import Sensors, SensorState, WristSensor, true_wrench

__all__ = ["Sensors", "simulate", "INTEGRATORS", "BACKENDS", "DEFAULT_DT", "zero_torque", "resolve_backend"]

INTEGRATORS = {"euler": 1, "heun": 2, "rk4": 4}
BACKENDS = ("kernel", "python")
"""Available integrators and their order (semi-implicit Euler, Heun's RK2, classical RK4)."""

DEFAULT_DT = 1e-3
"""Default step [s]: keeps the paper scenario's force trajectory within 1 % of a 10× finer
reference with every integrator (heun: 1.8e-4 of f_d; docs/integrator.md)."""

V_MAX = 1e3  # [rad/s] a joint faster than this means the integration diverged
SUBSTEPS = 10  # steps in which contact is made or broken are redone in this many pieces
SUBSTEP_TOL = 3e-4  # [rad/s] a contact step whose error estimate 0.5 dt |a_end - a_start| exceeds it is split
MAX_PIECES = 64  # at most this many pieces of one step


def zero_torque(t: float, q: np.ndarray, v: np.ndarray, sensors: Sensors) -> np.ndarray:
    """The passive controller: no torque at all."""
    return np.zeros_like(v)


def simulate(arm: Arm, tip: SoftTip, surface: Surface, controller: Callable, q0, v0=None,
             duration: float = 1.0, dt: float = DEFAULT_DT, *, integrator: str = "heun",
             raise_on_error: bool = True, progress: Callable[[float], None] | None = None,
             meta: dict | None = None, plant: Plant | None = None,
             control_period: float | None = None, sensor: WristSensor | None = None,
             substep_tol: float = SUBSTEP_TOL, backend: str | None = None, log_every: int = 1) -> Rollout:
    """Simulate ``duration`` seconds from (q0, v0) and return a :class:`~softtip_pin.Rollout`.

    Args:
        arm, tip, surface: The plant.
        controller: The callback ``tau = controller(t, q, v, sensors)``.
        q0, v0: Initial state (v0 defaults to zero).
        duration: [s] > 0. dt: [s] step, in (0, 0.05].
        integrator: ``"heun"`` (default), ``"rk4"`` or ``"euler"``.
        raise_on_error: Raise :class:`SimulationError` (carrying the partial rollout) when the
            state turns non-finite or diverges; otherwise return the partial rollout with
            ``success=False``.
        progress: Called with the fraction done, about 100 times in a rollout.
        meta: Extra JSON-serialisable entries for ``Rollout.meta``.
        plant: A prebuilt :class:`Plant` (its tip and surface are used).
        control_period: [s] the controller's period, a whole multiple of dt (default: dt).
        sensor: The wrist :class:`~softtip_pin.sensors.WristSensor` (default: ideal, at 1 kHz or 1/dt if slower).
        substep_tol: [rad/s] a step in contact whose error estimate exceeds it is redone in pieces
            (``math.inf``: never; docs/integrator.md).
        backend: ``"kernel"`` (the compiled loop, :mod:`softtip_pin.kernel`; the default when it is
            installed) or ``"python"`` (this module's loop, the readable reference).
        log_every: Keep every N-th sample in the rollout (long runs). The kernel allocates only the
            kept samples; the Python path thins at the end.

    """
    duration = check_range("duration", duration, 0.0, 1e5, low_open=True, unit="s")
    if not substep_tol > 0.0:
        raise ParameterError("substep_tol", substep_tol, "a tolerance > 0 [rad/s] (math.inf: no pieces)")
    dt = check_range("dt", dt, 0.0, 0.05, low_open=True, unit="s")
    if integrator not in INTEGRATORS:
        raise ParameterError("integrator", integrator, f"one of {tuple(INTEGRATORS)}")
    if control_period is None:
        every = 1
    else:
        control_period = check_range("control_period", control_period, dt, 1.0, unit="s")
        every = int(round(control_period / dt))
        if abs(every * dt - control_period) > 1e-9 * control_period:
            raise ParameterError("control_period", control_period, f"a whole multiple of dt = {dt:g} s")
    q = as_vector("q0", q0, arm.nq)
    v = np.zeros(arm.nv) if v0 is None else as_vector("v0", v0, arm.nv)
    plant = plant or Plant(arm, tip, surface)
    tip, surface = plant.tip, plant.surface
    import pinocchio as pin

    model = arm.model
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or not 1 <= log_every <= 10**9:
        raise ParameterError("log_every", log_every, "an integer >= 1")
    if resolve_backend(backend) == "kernel":  # the compiled loop (softtip_pin/kernel.py, kernel/)
        from .kernel import simulate_kernel

        sensor_k = sensor if sensor is not None else WristSensor(rate=min(1000.0, 1.0 / dt))
        return simulate_kernel(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress,
                               meta, every, int(log_every), sensor_k, SensorState(sensor_k, dt), substep_tol)
    n_steps = int(round(duration / dt))
    N = n_steps + 1
    nq, nv = arm.nq, arm.nv
    rec = {k: np.full(N, np.nan) for k in ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "cone_ratio",
                                           "f_n_des", "f_t_des", "kinetic", "potential", "elastic")}
    rec.update(q=np.zeros((N, nq)), v=np.zeros((N, nv)), tau=np.zeros((N, nv)), lam=np.zeros((N, 2)),
               wrench=np.zeros((N, 6)), o4=np.zeros((N, 3)), o5=np.zeros((N, 3)), op=np.zeros((N, 3)),
               contact=np.zeros(N, bool), slip=np.zeros(N, bool))
    internals: dict[str, np.ndarray] = {}
    record = getattr(controller, "record", None)
    setpoints = getattr(controller, "setpoints", None)
    if hasattr(controller, "reset"):
        controller.reset(arm, q.copy(), v.copy())
    if sensor is None:
        sensor = WristSensor(rate=min(1000.0, 1.0 / dt))
    sensor_state = SensorState(sensor, dt)
    sensors = Sensors()
    w_true = np.zeros(6)
    q_ro, v_ro = np.empty(nq), np.empty(nv)  # the controller's read-only copies of the encoders
    mode, slip_dir = FREE, np.zeros(2)
    vector_space = plant.vector_space
    mu = tip.friction

    def advance(qa, dq, h):
        return qa + h * dq if vector_space else pin.integrate(model, qa, h * dq)

    def stage(qs, vs, tau):
        return plant.evaluate(qs, vs, tau, mode, slip_dir).qdd.copy()

    def fail(k, why):
        part = _build(rec, internals, k, False, why, arm, tip, surface, dt, integrator, meta, controller, every, sensor)
        if raise_on_error:
            raise SimulationError(why, float(rec["t"][k - 1]) if k else 0.0, part)
        return part

    def step(q, v, tau, a1, h):
        if a1 is None:
            a1 = stage(q, v, tau)
        if integrator == "rk4":
            h2 = 0.5 * h
            q2, v2 = advance(q, v, h2), v + h2 * a1
            a2 = stage(q2, v2, tau)
            q3, v3 = advance(q, v2, h2), v + h2 * a2
            a3 = stage(q3, v3, tau)
            q4, v4 = advance(q, v3, h), v + h * a3
            a4 = stage(q4, v4, tau)
            return advance(q, (v + 2 * v2 + 2 * v3 + v4) / 6.0, h), v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
        if integrator == "heun":
            q2, v2 = advance(q, v, h), v + h * a1
            a2 = stage(q2, v2, tau)
            return advance(q, 0.5 * (v + v2), h), v + 0.5 * h * (a1 + a2)
        v_new = v + h * a1  # semi-implicit (symplectic) Euler
        return advance(q, v_new, h), v_new

    t = 0.0
    n_pieces = 0  # extra pieces the impacts asked for (logged in meta)
    wall = time.perf_counter()
    next_report = 0
    k = 0
    try:
        for k in range(N):
            t = k * dt
            control_instant = k % every == 0
            if control_instant:
                q_ro.setflags(write=True)
                v_ro.setflags(write=True)
                q_ro[:], v_ro[:] = q, v
                q_ro.setflags(write=False)
                v_ro.setflags(write=False)
                tau = np.array(controller(t, q_ro, v_ro, sensors), dtype=float)
                if tau.shape != (nv,) or not math.isfinite(float(tau @ tau)):
                    return fail(k, f"t = {t:.4f} s: the controller returned tau = {tau!r}; "
                                   f"expected {nv} finite torques")
                controls = record() if record is not None else None
                if hasattr(controller, "targets"):
                    set_fn, set_ft = controller.targets
                else:
                    set_fn, set_ft = setpoints(t) if setpoints is not None else (np.nan, np.nan)
            # --- tangential mode at the start of the step ---------------------------------
            ev = plant.evaluate(q, v, tau, mode, slip_dir)
            if ev.p <= 0.0:
                mode = FREE
            else:
                if mode == FREE or mode == SLIP:
                    vs = ev.v_slip
                    speed = math.hypot(vs[0], vs[1])
                    # touchdown rolls at once when it is (nearly) not sliding; a slip ends only when
                    # the slip velocity reverses (never by a speed threshold: that would be stiction)
                    if mode == FREE:
                        to_stick = speed <= plant.stick_velocity or mu == math.inf
                    else:
                        to_stick = float(vs @ slip_dir) <= 0.0
                    if mu > 0.0 and to_stick:
                        v = plant.project_to_rolling(q, v)
                        mode = STICK
                    elif mode == FREE:
                        mode, slip_dir = SLIP, vs / speed if speed > 0.0 else np.array([1.0, 0.0])
                    ev = plant.evaluate(q, v, tau, mode, slip_dir)
                if mode == STICK and math.isfinite(mu):
                    new_dir = _cone_broken(ev, mu)
                    if new_dir is not None:
                        mode, slip_dir = SLIP, new_dir
                        ev = plant.evaluate(q, v, tau, mode, slip_dir)
            if not math.isfinite(float(ev.qdd @ ev.qdd)):
                jumped = k > 0 and rec["contact"][k - 1] and abs(rec["theta_p"][k - 1]) < 1.2
                why = (_divergence_message(t, q, v, dt, tip) if jumped else
                       _angle_message(t, ev.cos_theta) if ev.p > 0 and not ev.cos_theta > COS_THETA_MIN else
                       f"t = {t:.4f} s: non-finite acceleration at q = {q}, v = {v}")
                return fail(k, why)
            # --- record the sample ---------------------------------------------------------
            rec["t"][k] = t
            rec["q"][k] = q
            rec["v"][k] = v
            rec["tau"][k] = tau
            rec["p"][k] = ev.p
            in_contact = ev.p > 0.0
            # the true split of the whole contact force along the true surface (evaluation only)
            rec["f_n"][k] = ev.normal
            rec["f_t"][k] = ev.tangent[0]
            rec["f_t2"][k] = ev.tangent[1]
            rec["f_c"][k] = ev.f_c
            rec["lam"][k] = ev.lam
            rec["contact"][k] = in_contact
            rec["slip"][k] = in_contact and mode == SLIP
            rec["cone_ratio"][k] = _cone_ratio(ev, mu) if in_contact else np.nan
            o4, u = ev.o4, ev.u
            rec["o4"][k] = o4
            dist = plant.r - ev.p
            o5, rec["op"][k] = contact_points(o4, u, plant.n, dist, ev.cos_theta)
            rec["o5"][k] = o5
            if sensor_state.due(t):  # the wrist sensor samples the true wrench; the controller reads it next
                if in_contact:
                    true_wrench(plant.data.oMf[plant.fid].rotation, ev.force, ev.torque, plant.T, ev.lam,
                                o5 - o4, w_true)
                else:
                    w_true.fill(0.0)
                sensors._set(sensor_state.sample(t, w_true), t)
            rec["wrench"][k] = sensors.wrench
            rec["theta_p"][k] = signed_angle(u, plant.n, plant.bend)
            rec["kinetic"][k] = plant.data.kinetic_energy  # computeAllTerms of this very evaluation
            rec["potential"][k] = plant.data.potential_energy
            rec["elastic"][k] = plant.elastic_energy()
            rec["f_n_des"][k], rec["f_t_des"][k] = set_fn, set_ft
            if controls is not None:
                for key, val in controls.items():
                    arr = internals.get(key)
                    if arr is None:
                        shape = (N,) + np.shape(val)
                        arr = internals[key] = np.full(shape, np.nan)
                    arr[k] = val
            if ev.p > plant.r:
                return fail(k + 1, f"t = {t:.4f} s: the tip centre went through the surface (p = {ev.p * 1e3:.2f} mm "
                            f"> r); likely cause: stiffness too low for the push, or dt = {dt:g} s too large")
            if k == n_steps:
                break
            # --- one step with the mode frozen ----------------------------------------------
            vs_start = float(ev.v_slip @ slip_dir) if mode == SLIP else 0.0
            ev_qdd = ev.qdd.copy()
            q_new, v_new = step(q, v, tau, a1=ev_qdd, h=dt)
            split = False  # the slip stopped inside the step, which was split there
            if mode == SLIP and integrator != "euler" and mu > 0.0:  # frictionless: the tip never sticks
                vs_end = float(plant.state.v_slip @ slip_dir)  # last stage: the end of the step
                if vs_start > 0.0 and vs_end <= 0.0:
                    # the slip stops inside the step: integrate to the (linearly interpolated) instant,
                    # switch to rolling there, and finish the step in the new mode
                    h1 = dt * vs_start / (vs_start - vs_end)
                    q1, v1 = step(q, v, tau, a1=None, h=h1)
                    v1 = plant.project_to_rolling(q1, v1)
                    mode = STICK
                    split = True
                    ev1 = plant.evaluate(q1, v1, tau, mode, slip_dir)
                    new_dir = _cone_broken(ev1, mu) if math.isfinite(mu) else None
                    if new_dir is not None:
                        mode, slip_dir = SLIP, new_dir
                    q_new, v_new = step(q1, v1, tau, a1=None, h=dt - h1)
            p_new = plant.r - float(plant.n @ (plant.state.o4 - plant.s0)) if integrator != "euler" else None
            pieces = 1
            if p_new is not None and not split:
                if (p_new > 0.0) != in_contact:
                    # contact made or broken inside the step: the force law is only C1 at p = 0, so redo
                    # this step in SUBSTEPS pieces (the mode stays frozen) to keep the crossing accurate
                    pieces = SUBSTEPS
                if in_contact or p_new > 0.0:
                    # a stiff moment of contact (an impact): the step's own error estimate, the velocity
                    # change between its first and last stage, asks for pieces of the step (docs/integrator.md)
                    da = plant.state.qdd - ev_qdd
                    est = 0.5 * dt * math.sqrt(float(da @ da))
                    if est > substep_tol:
                        pieces = max(pieces, min(MAX_PIECES, math.ceil(math.sqrt(est / substep_tol))))
            if pieces > 1:
                qs, vs = q, v
                hs = dt / pieces
                for _ in range(pieces):
                    qs, vs = step(qs, vs, tau, a1=None, h=hs)
                q_new, v_new = qs, vs
                n_pieces += pieces - 1
            # one dot product each: NaN and inf propagate, and NaN fails the comparison
            if not (math.isfinite(float(q_new @ q_new)) and float(v_new @ v_new) <= V_MAX * V_MAX):
                last = plant.state
                if last.p > 0.0 and not last.cos_theta > COS_THETA_MIN and not in_contact:
                    return fail(k + 1, _angle_message(t + dt, last.cos_theta))
                return fail(k + 1, _divergence_message(t + dt, q, v, dt, tip))
            q, v = q_new, v_new
            if progress is not None and k >= next_report:
                progress(k / n_steps)
                next_report += max(1, n_steps // 100)
    except KeyboardInterrupt:
        # Ctrl-C: keep what was simulated; the caller decides whether to save it
        part = _build(rec, internals, k, False, f"interrupted at t = {k * dt:.3f} s", arm, tip, surface, dt,
                      integrator, meta, controller, every, sensor)
        raise SimulationInterrupted(f"interrupted by the user at t = {k * dt:.3f} s", k * dt, part) from None
    if progress is not None:
        progress(1.0)
    out = _build(rec, internals, N, True, "ok", arm, tip, surface, dt, integrator, meta, controller, every, sensor)
    if log_every > 1:
        out = _thinned(out, int(log_every))
    out.meta["backend"] = "python"
    out.meta["wall_time"] = time.perf_counter() - wall
    out.meta["extra_pieces"] = n_pieces
    out.meta["real_time_factor"] = duration / max(out.meta["wall_time"], 1e-12)
    return out


def resolve_backend(backend: str | None) -> str:
    """``"kernel"`` or ``"python"``: None picks the kernel when it is installed and usable."""
    from . import kernel

    if backend is None:
        return "kernel" if kernel.available() else "python"
    if backend not in BACKENDS:
        raise ParameterError("backend", backend, f"one of {BACKENDS}")
    if backend == "kernel" and not kernel.available():
        raise ParameterError("backend", "kernel", f"'python' here: {kernel.unavailable_reason()}")
    return backend


def _thinned(r: Rollout, every: int) -> Rollout:
    from .rollout import ARRAY_FIELDS

    kw = {f: getattr(r, f)[::every] for f in ARRAY_FIELDS}
    return Rollout(**kw, internals={k: v[::every] for k, v in r.internals.items()}, success=r.success,
                   message=r.message, meta=r.meta)


def _cone_broken(ev, mu: float) -> np.ndarray | None:
    """The slip direction when the whole tangential force leaves Coulomb's cone |T| <= mu N, else None."""
    T = ev.tangent
    T_norm = math.hypot(T[0], T[1])
    if T_norm > mu * ev.normal * (1.0 + 1e-9) + 1e-12:
        return -T / T_norm  # the tip slips against the force the surface would have to supply
    return None


def _cone_ratio(ev, mu: float) -> float:
    """|T| / (mu N): at most 1 while Coulomb's law holds (0/0 counts as 0: nothing to transmit)."""
    T_norm = math.hypot(ev.tangent[0], ev.tangent[1])
    if T_norm <= 1e-12 or mu == math.inf:
        return 0.0
    return T_norm / (mu * ev.normal) if mu * ev.normal > 0.0 else math.inf


def _divergence_message(t: float, q, v, dt: float, tip: SoftTip) -> str:
    return (f"t = {t:.4f} s: the state diverged (non-finite, |v| > {V_MAX:g} rad/s, or the contact angle jumped "
            f"past the model in one step) from q = {np.round(q, 4)}, v = {np.round(v, 3)}; likely cause: the step "
            f"dt = {dt:g} s is too large for the contact stiffness (E = {tip.young_modulus:g} Pa); try dt = {dt / 4:g}")


def _angle_message(t: float, cos_theta: float) -> str:
    ang = math.degrees(math.acos(max(-1.0, min(1.0, cos_theta))))
    return (f"t = {t:.4f} s: the tip met the surface at |theta_p| = {ang:.0f} deg, beyond the hemispherical "
            "tip model's 75 deg (the side or back of the tip, or link 3, touched); the rollout stops here. "
            "Keep the tip axis within 75 deg of the surface normal (e.g. hold the arm with a controller).")


def _build(rec, internals, n, success, message, arm, tip, surface, dt, integrator, meta, controller,
           every, sensor) -> Rollout:
    from dataclasses import asdict

    kw = {k: val[:n] for k, val in rec.items()}
    info = {
        "urdf": arm.urdf_path, "tip_frame": arm.tip_frame, "joint_names": list(arm.joint_names),
        "tip": asdict(tip), "surface": {"point": surface.point, "normal": surface.normal,
                                        "bend_axis": surface.bend_axis},
        "dt": dt, "integrator": integrator, "control_period": dt * every, "sensor": asdict(sensor),
        "controller": getattr(controller, "name", getattr(controller, "__name__", type(controller).__name__)),
    }
    info.update(meta or {})
    return Rollout(**kw, internals={k: v[:n] for k, v in internals.items()}, success=success,
                   message=message, meta=info)
