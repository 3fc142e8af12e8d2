r"""Fixed-step simulation of the soft-tip plant under a controller.

**The controller callback** (one signature everywhere)::

    tau = controller(t, q, v, sensors)

with ``t`` [s], ``q`` (nq,), ``v`` (nv,) and ``sensors`` a :class:`Sensors` holding the
measured normal force ``f_n`` [N] and tangent forces ``f_t``, ``f_t2`` [N] of the
previous sample (a force sensor's sample-and-hold: one step of delay) and the contact
flag. It returns the joint torque (nv,) [N·m], held constant over the step.
A controller may also define ``reset(arm, q0, v0)``, ``setpoints(t) -> (f_n_des, f_t_des)``
and ``record() -> dict`` (signals logged every sample into ``Rollout.internals``).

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
from dataclasses import dataclass

import numpy as np

from ._validate import as_vector, check_range
from .contact import COS_THETA_MIN, SoftTip, Surface, contact_points, signed_angle
from .exceptions import ParameterError, SimulationError, SimulationInterrupted
from .model import Arm
from .plant import FREE, SLIP, STICK, Plant
from .rollout import Rollout

__all__ = ["Sensors", "simulate", "INTEGRATORS", "BACKENDS", "DEFAULT_DT", "zero_torque", "resolve_backend"]

INTEGRATORS = {"euler": 1, "heun": 2, "rk4": 4}
BACKENDS = ("kernel", "python")
"""Available integrators and their order (semi-implicit Euler, Heun's RK2, classical RK4)."""

DEFAULT_DT = 1e-3
"""Default step [s]: keeps the paper scenario's force trajectory within 1 % of a 10× finer
reference with every integrator (heun: 1.8e-4 of f_d; docs/integrator.md)."""

V_MAX = 1e3  # [rad/s] a joint faster than this means the integration diverged
SUBSTEPS = 10  # steps in which contact is made or broken are redone in this many pieces


@dataclass
class Sensors:
    """What the controller measures at a sample (reused object: copy what you keep)."""

    f_n: float = 0.0  # [N] normal force magnitude
    f_t: float = 0.0  # [N] tangent force along the surface's t1
    f_t2: float = 0.0  # [N] tangent force along t2
    in_contact: bool = False


def zero_torque(t: float, q: np.ndarray, v: np.ndarray, sensors: Sensors) -> np.ndarray:
    """The passive controller: no torque at all."""
    return np.zeros_like(v)


def simulate(arm: Arm, tip: SoftTip, surface: Surface, controller: Callable, q0, v0=None,
             duration: float = 1.0, dt: float = DEFAULT_DT, *, integrator: str = "heun",
             raise_on_error: bool = True, progress: Callable[[float], None] | None = None,
             meta: dict | None = None, plant: Plant | None = None,
             control_period: float | None = None, backend: str | None = None, log_every: int = 1) -> Rollout:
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
        control_period: [s] the controller runs every this many seconds (a whole multiple of dt).
        backend: ``"kernel"`` (the compiled loop, :mod:`softtip_pin.kernel`; the default when it is
            installed) or ``"python"`` (this module's loop, the readable reference).
        log_every: Keep every N-th sample in the rollout (long runs: less memory); 1 keeps all.

    """
    duration = check_range("duration", duration, 0.0, 1e5, low_open=True, unit="s")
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
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or not 1 <= log_every <= 10**9:
        raise ParameterError("log_every", log_every, "an integer >= 1")
    log_every = int(log_every)
    if resolve_backend(backend) == "kernel":
        from .kernel import simulate_kernel

        out = simulate_kernel(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress,
                              meta, every, log_every)
        out.meta["backend"] = "kernel"
        return out
    import pinocchio as pin

    model = arm.model
    n_steps = int(round(duration / dt))
    N = n_steps + 1
    rows = -(-N // log_every)  # logged samples: k = 0, log_every, 2 log_every, ...
    nq, nv = arm.nq, arm.nv
    rec = {k: np.full(rows, np.nan) for k in ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "normal", "cone_margin",
                                           "f_n_des", "f_t_des", "kinetic", "potential", "elastic")}
    rec.update(q=np.zeros((rows, nq)), v=np.zeros((rows, nv)), tau=np.zeros((rows, nv)),
               o4=np.zeros((rows, 3)), o5=np.zeros((rows, 3)), op=np.zeros((rows, 3)),
               contact=np.zeros(rows, bool), slip=np.zeros(rows, bool))
    internals: dict[str, np.ndarray] = {}
    record = getattr(controller, "record", None)
    setpoints = getattr(controller, "setpoints", None)
    if hasattr(controller, "reset"):
        controller.reset(arm, q.copy(), v.copy())
    sensors = Sensors()
    mode, slip_dir = FREE, np.zeros(2)
    vector_space = plant.vector_space
    mu = tip.friction

    def advance(qa, dq, h):
        return qa + h * dq if vector_space else pin.integrate(model, qa, h * dq)

    def stage(qs, vs, tau):
        return plant.evaluate(qs, vs, tau, mode, slip_dir).qdd.copy()

    def fail(k, why):
        n = -(-k // log_every)
        part = _build(rec, internals, n, False, why, arm, tip, surface, dt, integrator, meta, controller, every)
        if raise_on_error:
            raise SimulationError(why, float(rec["t"][n - 1]) if n else 0.0, part)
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
    wall = time.perf_counter()
    next_report = 0
    k = 0
    prev_contact, prev_theta = False, 0.0  # the previous sample's (logged or not)
    try:
        for k in range(N):
            t = k * dt
            control_instant = k % every == 0
            if control_instant:
                tau = np.asarray(controller(t, q, v, sensors), dtype=float)
                if tau.shape != (nv,) or not math.isfinite(float(tau @ tau)):
                    return fail(k, f"t = {t:.4f} s: the controller returned tau = {tau!r}; expected {nv} finite torques")
                controls = record() if record is not None else None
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
                    lam_norm = math.hypot(ev.lam[0], ev.lam[1])
                    if lam_norm > mu * ev.normal * (1.0 + 1e-9) + 1e-12:
                        mode, slip_dir = SLIP, -ev.lam / lam_norm
                        ev = plant.evaluate(q, v, tau, mode, slip_dir)
            if not math.isfinite(float(ev.qdd @ ev.qdd)):
                jumped = k > 0 and prev_contact and abs(prev_theta) < 1.2
                why = (_divergence_message(t, q, v, dt, tip) if jumped else
                       _angle_message(t, ev.cos_theta) if ev.p > 0 and not ev.cos_theta > COS_THETA_MIN else
                       f"t = {t:.4f} s: non-finite acceleration at q = {q}, v = {v}")
                return fail(k, why)
            # --- record the sample ---------------------------------------------------------
            in_contact = ev.p > 0.0
            prev_contact, prev_theta = in_contact, signed_angle(ev.u, plant.n, plant.bend)
            if k % log_every == 0:
                _record(rec, internals, k // log_every, rows, t, q, v, tau, ev, mode, plant, mu, set_fn, set_ft,
                        controls, prev_theta)
            if control_instant:  # the sensor sample the controller reads at its next instant
                sensors.f_n, sensors.f_t, sensors.f_t2, sensors.in_contact = ev.f_n, ev.lam[0], ev.lam[1], in_contact
            if ev.p > plant.r:
                return fail(k + 1, f"t = {t:.4f} s: the tip centre went through the surface (p = {ev.p * 1e3:.2f} mm "
                            f"> r); likely cause: stiffness too low for the push, or dt = {dt:g} s too large")
            if k == n_steps:
                break
            # --- one step with the mode frozen ----------------------------------------------
            vs_start = float(ev.v_slip @ slip_dir) if mode == SLIP else 0.0
            q_new, v_new = step(q, v, tau, a1=ev.qdd.copy(), h=dt)
            if mode == SLIP and integrator != "euler":
                vs_end = float(plant.state.v_slip @ slip_dir)  # last stage: the end of the step
                if vs_start > 0.0 and vs_end <= 0.0:
                    # the slip stops inside the step: integrate to the (linearly interpolated) instant,
                    # switch to rolling there, and finish the step in the new mode
                    h1 = dt * vs_start / (vs_start - vs_end)
                    q1, v1 = step(q, v, tau, a1=None, h=h1)
                    v1 = plant.project_to_rolling(q1, v1)
                    mode = STICK
                    ev1 = plant.evaluate(q1, v1, tau, mode, slip_dir)
                    lam_norm = math.hypot(ev1.lam[0], ev1.lam[1])
                    if math.isfinite(mu) and lam_norm > mu * ev1.normal * (1.0 + 1e-9) + 1e-12:
                        mode, slip_dir = SLIP, -ev1.lam / lam_norm
                    q_new, v_new = step(q1, v1, tau, a1=None, h=dt - h1)
            p_new = plant.r - float(plant.n @ (plant.state.o4 - plant.s0)) if integrator != "euler" else None
            if p_new is not None and (p_new > 0.0) != in_contact:
                # contact made or broken inside the step: the force law is only C1 at p = 0, so redo
                # this step in SUBSTEPS pieces (the mode stays frozen) to keep the crossing accurate
                qs, vs = q, v
                hs = dt / SUBSTEPS
                for _ in range(SUBSTEPS):
                    qs, vs = step(qs, vs, tau, a1=None, h=hs)
                q_new, v_new = qs, vs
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
        part = _build(rec, internals, -(-k // log_every), False, f"interrupted at t = {k * dt:.3f} s", arm, tip, surface, dt,
                      integrator, meta, controller, every)
        raise SimulationInterrupted(f"interrupted by the user at t = {k * dt:.3f} s", k * dt, part) from None
    if progress is not None:
        progress(1.0)
    out = _build(rec, internals, rows, True, "ok", arm, tip, surface, dt, integrator, meta, controller, every)
    out.meta["wall_time"] = time.perf_counter() - wall
    out.meta["real_time_factor"] = duration / max(out.meta["wall_time"], 1e-12)
    return out


def resolve_backend(backend: str | None) -> str:
    """``"kernel"`` or ``"python"``: None picks the kernel when it is installed and usable."""
    if backend is None:
        from .kernel import available

        return "kernel" if available() else "python"
    if backend not in BACKENDS:
        raise ParameterError("backend", backend, f"one of {BACKENDS}")
    if backend == "kernel":
        from .kernel import available, unavailable_reason

        if not available():
            raise ParameterError("backend", "kernel", f"'python' here: {unavailable_reason()}")
    return backend


def _record(rec, internals, row, rows, t, q, v, tau, ev, mode, plant, mu, set_fn, set_ft, controls, theta) -> None:
    """Write one logged sample (row ``row`` of arrays of ``rows`` rows)."""
    rec["t"][row] = t
    rec["q"][row] = q
    rec["v"][row] = v
    rec["tau"][row] = tau
    rec["p"][row] = ev.p
    rec["f_n"][row] = ev.f_n
    rec["f_t"][row] = ev.lam[0]
    rec["f_t2"][row] = ev.lam[1]
    rec["normal"][row] = ev.normal
    in_contact = ev.p > 0.0
    rec["contact"][row] = in_contact
    rec["slip"][row] = in_contact and mode == SLIP
    rec["cone_margin"][row] = (mu * ev.normal - math.hypot(ev.lam[0], ev.lam[1])) if in_contact else np.nan
    o4, u = ev.o4, ev.u
    rec["o4"][row] = o4
    dist = plant.r - ev.p
    rec["o5"][row], rec["op"][row] = contact_points(o4, u, plant.n, dist, ev.cos_theta)
    rec["theta_p"][row] = theta
    rec["kinetic"][row] = plant.data.kinetic_energy  # computeAllTerms of this very evaluation
    rec["potential"][row] = plant.data.potential_energy
    rec["elastic"][row] = plant.elastic_energy()
    rec["f_n_des"][row], rec["f_t_des"][row] = set_fn, set_ft
    if controls is not None:
        for key, val in controls.items():
            arr = internals.get(key)
            if arr is None:
                arr = internals[key] = np.full((rows,) + np.shape(val), np.nan)
            arr[row] = val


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
           every=1) -> Rollout:
    from dataclasses import asdict

    kw = {k: val[:n] for k, val in rec.items()}
    info = {
        "urdf": arm.urdf_path, "tip_frame": arm.tip_frame, "joint_names": list(arm.joint_names),
        "tip": asdict(tip), "surface": {"point": surface.point, "normal": surface.normal,
                                        "bend_axis": surface.bend_axis},
        "dt": dt, "integrator": integrator, "control_period": dt * every,
        "controller": getattr(controller, "name", getattr(controller, "__name__", type(controller).__name__)),
    }
    info.update(meta or {})
    return Rollout(**kw, internals={k: v[:n] for k, v in internals.items()}, success=success,
                   message=message, meta=info)
