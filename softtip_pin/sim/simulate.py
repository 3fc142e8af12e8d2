r"""Fixed-step simulation of the soft-tip plant under a controller.

**The controller callback** (one signature everywhere)::

    tau = controller(t, q, v, sensors)

with ``t`` [s], ``q`` (nq,) and ``v`` (nv,) the encoders (read-only copies) and ``sensors``
a :class:`~softtip_pin.physics.sensors.Sensors`: the wrist force/torque sensor's latest reading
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
import warnings
from collections.abc import Callable

import numpy as np

from .._validate import as_vector, check_range
from ..exceptions import ParameterError, SimulationError, SimulationInterrupted
from ..physics.contact import COS_THETA_MIN, SoftTip, Surface, contact_points
from ..physics.events import MAX_PIECES, SUBSTEP_TOL, SUBSTEPS, start_of_step, step_with_events
from ..physics.integrators import INTEGRATORS
from ..physics.plant import FREE, Plant, claimed
from ..physics.sensors import Sensors, SensorState, WristSensor, pinned_array, true_wrench
from ..robot.model import Arm
from .messages import V_MAX, angle_message, divergence_message, final_progress, setpoint_pair, setpoints_message
from .rollout import Rollout
from .rollout_log import RolloutLog, _logged_width, check_advance, thinned  # the last two: below both loops

__all__ = ["Sensors", "simulate", "start_loop", "PythonLoop", "INTEGRATORS", "BACKENDS", "DEFAULT_DT", "zero_torque",
           "resolve_backend",
           "SUBSTEPS", "SUBSTEP_TOL", "MAX_PIECES", "V_MAX"]

BACKENDS = ("kernel", "python")
"""``simulate(..., backend=)``: the compiled loop (:mod:`softtip_pin.sim.kernel`) or this module's."""

DEFAULT_DT = 1e-3
"""Default step [s]: keeps the paper scenario's force trajectory within 1 % of a 10× finer
reference with every integrator (heun: 1.8e-4 of f_d; docs/integrator.md)."""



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
        arm: The robot model.
        tip: The soft tip.
        surface: The rigid surface.
        controller: The callback ``tau = controller(t, q, v, sensors)``.
        q0: Initial configuration (nq,).
        v0: Initial velocity (nv,), zero by default.
        duration: [s] > 0.
        dt: [s] step, in (0, 0.05].
        integrator: ``"heun"`` (default), ``"rk4"`` or ``"euler"``.
        raise_on_error: Raise :class:`SimulationError` (carrying the partial rollout) when the
            state turns non-finite or diverges; otherwise return the partial rollout with
            ``success=False``.
        progress: Called with the fraction done, about 100 times in a rollout.
        meta: Extra JSON-serialisable entries for ``Rollout.meta``.
        plant: A prebuilt :class:`Plant` (its tip and surface are used).
        control_period: [s] the controller's period, a whole multiple of dt (default: dt).
        sensor: The wrist :class:`~softtip_pin.physics.sensors.WristSensor` (default: ideal, at 1 kHz or
            1/dt if slower).
        substep_tol: [rad/s] a step in contact whose error estimate exceeds it is redone in pieces
            (``math.inf``: never; docs/integrator.md).
        backend: ``"kernel"`` (the compiled loop, :mod:`softtip_pin.sim.kernel`; the default when it is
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
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or not 1 <= log_every <= 10**9:
        raise ParameterError("log_every", log_every, "an integer >= 1")
    backend = resolve_backend(backend, arm)
    _check_memory(arm, controller, duration, dt, int(log_every), backend, sensor)
    with claimed(plant):  # one thread's for the whole rollout: another thread is refused (PlantBusyError)
        return _rollout(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress, meta,
                        every, int(log_every), sensor, substep_tol, backend)


def _check_memory(arm, controller, duration, dt, log_every, backend, sensor) -> None:
    """Refuse a rollout whose log would not fit in memory, before anything is allocated (one sentence, a remedy)."""
    from .rollout_log import MAX_ROLLOUT_MEMORY, rollout_budget, rollout_memory

    samples = int(round(duration / dt)) + 1
    kept = -(-samples // log_every)
    width = _logged_width(controller)
    if backend == "kernel":  # only the kept samples are allocated; a noisy sensor's noise is drawn up front
        need = rollout_memory(kept, arm.nq, arm.nv, width)
        if sensor is not None and sensor.noise > 0.0:
            need += (duration * min(sensor.rate, 1.0 / dt) + 2) * 6 * 8
    else:  # every step is logged, then thinned
        need = rollout_memory(samples, arm.nq, arm.nv, width, copies=1.0) + rollout_memory(kept, arm.nq, arm.nv,
                                                                                               width, copies=1.0)
    budget = rollout_budget()
    if need <= budget:
        return
    per = rollout_memory(1, arm.nq, arm.nv, width)
    if backend == "kernel":
        every = int(-(-need // budget)) * log_every
        remedy = (f"keep fewer samples with log_every={every} or more (the kernel allocates only the kept ones), "
                  "or shorten the duration / raise dt")
    else:
        remedy = ("the Python backend logs every step before thinning: use backend='kernel' with log_every, or "
                  "shorten the duration / raise dt")
    raise ParameterError("duration", duration,
                         f"a rollout that fits in memory: {duration:g} s at dt = {dt:g} s logs {kept:.3g} samples of "
                         f"about {per:.0f} bytes (nq = {arm.nq}, nv = {arm.nv}), about {need / 1e9:.3g} GB, over the "
                         f"{budget / 1e9:.2g} GB budget (min of {MAX_ROLLOUT_MEMORY / 1e9:.2g} GB and half the free "
                         f"memory); {remedy}")


def _rollout(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress, meta, every,
             log_every, sensor, substep_tol, backend) -> Rollout:
    """The rollout of :func:`simulate` (arguments checked there), on ``backend``."""
    tip, surface = plant.tip, plant.surface
    if backend == "kernel":  # the compiled loop (softtip_pin/kernel.py, kernel/)
        from .kernel import simulate_kernel

        sensor_k = sensor if sensor is not None else WristSensor(rate=min(1000.0, 1.0 / dt))
        return simulate_kernel(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress,
                               meta, every, int(log_every), sensor_k, SensorState(sensor_k, dt), substep_tol)
    n_steps = int(round(duration / dt))
    N = n_steps + 1
    if sensor is None:
        sensor = WristSensor(rate=min(1000.0, 1.0 / dt))
    loop = PythonLoop(arm, plant, controller, q, v, dt, every=every, integrator=integrator, sensor=sensor,
                      substep_tol=substep_tol, progress=progress)
    build_args = (arm, tip, surface, dt, integrator, meta, controller, every, sensor)
    wall = time.perf_counter()
    ch = loop.advance(n_steps, final=True)
    log = loop.last_log
    if ch.status == "interrupted":  # Ctrl-C: keep what was simulated; the caller decides whether to save it
        k = ch.k
        part = log.rollout(ch.n_logged, False, f"interrupted at t = {k * dt:.3f} s", *build_args)
        raise SimulationInterrupted(f"interrupted by the user at t = {k * dt:.3f} s", k * dt, part) from None
    if not ch.ok:
        part = log.rollout(ch.n_logged, False, ch.message, *build_args)
        if raise_on_error:
            raise SimulationError(ch.message, float(log.rec["t"][ch.n_logged - 1]) if ch.n_logged else 0.0, part)
        return part
    out = log.rollout(N, True, "ok", *build_args)
    if log_every > 1:
        out = thinned(out, int(log_every))
    out.meta["backend"] = "python"
    out.meta["wall_time"] = time.perf_counter() - wall
    out.meta["extra_pieces"] = loop.extra_pieces
    out.meta["real_time_factor"] = duration / max(out.meta["wall_time"], 1e-12)
    final_progress(progress, out, duration)
    return out


class PythonLoop:
    """The readable closed loop, resumable: :meth:`advance` steps it on from where it stopped.

    The state it carries between calls is the kernel's ``LoopState`` (loop.hpp): the sample index k,
    (q, v), the held torque and set-points, the tangential mode and slip direction, the sensor's
    reading, filter, clock and random stream, and the controller's logged signals; the controller
    object carries its own. So N calls of k steps give the same bits as one call of N k steps
    (``tests/test_live.py``). :func:`simulate` is one call with the final sample. The methods a live
    session uses (:meth:`set_plant`, :meth:`use_controller`, ...) mirror
    :class:`softtip_pin.sim.kernel.KernelLoop`'s; a Python controller reads its ``gains`` and
    ``setpoints`` at every call, so handing them over is nothing to do here.

    Args:
        arm, plant, controller, q, v, dt: As :func:`simulate`'s (validated there).
        every: The control period in steps.
        integrator: ``"heun"``, ``"rk4"`` or ``"euler"``.
        sensor: The wrist sensor.
        substep_tol: See :func:`simulate`.
        log_every: Keep every N-th sample (by its global index).
        progress: Called with the fraction of one call done.
        reset: Call ``controller.reset(arm, q, v)`` first (as simulate does).

    """

    def __init__(self, arm: Arm, plant: Plant, controller: Callable, q, v, dt: float, *, every: int = 1,
                 integrator: str = "heun", sensor: WristSensor, substep_tol: float = SUBSTEP_TOL,
                 log_every: int = 1, progress: Callable[[float], None] | None = None, reset: bool = True) -> None:
        self.arm, self.plant = arm, plant
        self.dt, self.every, self.log_every = float(dt), int(every), int(log_every)
        self.integrator, self.substep_tol, self.progress = integrator, substep_tol, progress
        self.sensor = sensor
        self.sensor_state = SensorState(sensor, dt)
        self.sensors = Sensors()
        self.k = 0
        self._q, self._v = np.array(q, float), np.array(v, float)
        self.tau = np.zeros(arm.nv)
        self.tau_ext: np.ndarray | None = None
        self.mode, self.slip_dir = FREE, np.zeros(2)
        self.set_fn = self.set_ft = math.nan
        self.controls: dict | None = None
        self.extra_pieces = 0
        self._last_contact, self._last_theta = False, math.nan
        self.last_log: RolloutLog | None = None
        # the controller's read-only encoders, in buffers it cannot reallocate (physics.sensors.pinned_array)
        self._q_ro, self._v_ro = pinned_array(arm.nq), pinned_array(arm.nv)
        self._q_ro.setflags(write=False)
        self._v_ro.setflags(write=False)
        self.controller = controller
        self.use_controller(controller, reset=reset)

    # --- what a live session changes between calls (KernelLoop's names) ---------------------------
    def use_controller(self, controller: Callable, *, reset: bool = True) -> None:
        """Run ``controller`` from the next step on (reset first)."""
        if reset and hasattr(controller, "reset"):
            controller.reset(self.arm, self._q.copy(), self._v.copy())
        self.controller = controller
        self.controls = None

    compiled = False  # the controller runs in Python (KernelLoop: True for a built-in's compiled twin)

    def sync_controller(self) -> None:
        """Nothing to copy: the Python controller is the one that ran."""

    def apply_gains(self) -> None:
        """Nothing to hand over: a Python controller reads its ``gains`` at each call."""

    def apply_setpoints(self) -> None:
        """Nothing to hand over: a Python controller reads its ``setpoints`` at each call."""

    def apply_force_state(self) -> None:
        """Nothing to hand over: the integrators live in the Python controller."""

    def set_plant(self, plant: Plant) -> None:
        """Integrate ``plant`` (the same robot; another E, law or surface) from the next step on."""
        self.plant = plant

    def set_external(self, tau_ext) -> None:
        """An external generalized force [N·m] added for the plant from the next step on (None: none)."""
        self.tau_ext = None if tau_ext is None else np.array(tau_ext, float)

    @property
    def t(self) -> float:
        """[s] the next sample's time."""
        return self.k * self.dt

    @property
    def q(self) -> np.ndarray:
        """The configuration at the next sample (a copy)."""
        return self._q.copy()

    @property
    def v(self) -> np.ndarray:
        """The velocity at the next sample (a copy)."""
        return self._v.copy()

    @property
    def wrench(self) -> np.ndarray:
        """The wrist sensor's latest reading (6,) (a copy)."""
        return np.array(self.sensors.wrench)

    @property
    def held_tau(self) -> np.ndarray:
        """The torque the controller applies until its next instant (a copy) [N·m]."""
        return np.array(self.state.tau if hasattr(self, "state") else self.tau, float)

    # --- stepping -----------------------------------------------------------------------------------
    def advance(self, n_steps: int, *, final: bool = False):
        """Step the loop ``n_steps`` steps on (then, with ``final``, take the sample after the last step).

        Returns a :class:`~softtip_pin.sim.kernel.LoopChunk`; a failure leaves the loop where it stopped.
        """
        from .kernel import LoopChunk

        arm, plant, controller, dt, every, le = self.arm, self.plant, self.controller, self.dt, self.every, \
            self.log_every
        n_steps = check_advance(n_steps, arm, controller, le, dt)
        nq, nv = arm.nq, arm.nv
        k0 = self.k
        k_end = k0 + n_steps
        last = k_end if final else k_end - 1
        first_row = -(-k0 // le)
        rows = max(0, last // le - first_row + 1) if last >= k0 else 0
        log = self.last_log = RolloutLog(rows, nq, nv)
        record = getattr(controller, "record", None)
        setpoints = getattr(controller, "setpoints", None)
        has_targets = hasattr(controller, "targets")
        sensor_state, sensors = self.sensor_state, self.sensors
        tip = plant.tip
        w_true = np.zeros(6)
        q_ro, v_ro = self._q_ro, self._v_ro
        q, v, tau, tau_ext = self._q, self._v, self.tau, self.tau_ext
        mode, slip_dir = self.mode, self.slip_dir
        set_fn, set_ft, controls = self.set_fn, self.set_ft, self.controls
        row = 0
        next_report = 0
        status, why, k_stop = "ok", "ok", (k_end + 1 if final else k_end)
        k = k0
        try:
            for k in range(k0, k_end + 1):
                if k == k_end and not final:
                    break
                t = k * dt
                # --- the controller, at its instants ----------------------------------------------
                if k % every == 0:
                    q_ro.setflags(write=True)
                    v_ro.setflags(write=True)
                    q_ro[:], v_ro[:] = q, v
                    q_ro.setflags(write=False)
                    v_ro.setflags(write=False)
                    tau = np.array(controller(t, q_ro, v_ro, sensors), dtype=float)
                    if tau.shape != (nv,) or not math.isfinite(float(tau @ tau)):
                        status, k_stop = "bad_tau", k
                        why = f"t = {t:.4f} s: the controller returned tau = {tau!r}; expected {nv} finite torques"
                        break
                    controls = record() if record is not None else None
                    if has_targets:
                        sp = controller.targets
                    else:
                        sp = setpoints(t) if setpoints is not None else (np.nan, np.nan)
                    pair = setpoint_pair(sp)  # two real numbers, the same check as the kernel's
                    if pair is None:
                        status, k_stop = "bad_targets", k
                        why = setpoints_message(t, sp)
                        break
                    set_fn, set_ft = pair
                tau_p = tau if tau_ext is None else tau + tau_ext
                # --- tangential mode at the start of the step (events.py) -------------------------
                ev, v, mode, slip_dir = start_of_step(plant, q, v, tau_p, mode, slip_dir)
                if not math.isfinite(float(ev.qdd @ ev.qdd)):
                    if row:
                        contact, theta = bool(log.rec["contact"][row - 1]), float(log.rec["theta_p"][row - 1])
                    else:
                        contact, theta = self._last_contact, self._last_theta
                    jumped = k > 0 and contact and abs(theta) < 1.2
                    why = (divergence_message(t, q, v, dt, tip) if jumped else
                           angle_message(t, ev.cos_theta) if ev.p > 0 and not ev.cos_theta > COS_THETA_MIN else
                           f"t = {t:.4f} s: non-finite acceleration at q = {q}, v = {v}")
                    status, k_stop = "nonfinite", k
                    break
                # --- the wrist sensor samples the true wrench; the controller reads it next --------
                in_contact = ev.p > 0.0
                o4 = ev.o4
                o5, op = contact_points(o4, ev.u, ev.n, plant.r - ev.p, ev.cos_theta)
                if sensor_state.due(t):
                    if in_contact:
                        true_wrench(plant.data.oMf[plant.fid].rotation, ev.force, ev.torque, ev.T, ev.lam,
                                    o5 - o4, w_true)
                    else:
                        w_true.fill(0.0)
                    sensors._set(sensor_state.sample(t, w_true), t)
                # --- the sample (rollout_log.py) --------------------------------------------------
                if k % le == 0:
                    log.record(row, t, q, v, tau, ev, mode, plant, o5, op, sensors.wrench, set_fn, set_ft, controls)
                    row += 1
                if ev.p > plant.r:
                    status, k_stop = "through", k + 1
                    why = (f"t = {t:.4f} s: the tip centre went through the surface (p = {ev.p * 1e3:.2f} mm "
                           f"> r); likely cause: stiffness too low for the push, or dt = {dt:g} s too large")
                    break
                if k == k_end:
                    break  # the final sample: not stepped
                # --- one step with the mode frozen, its events located (events.py) -----------------
                q_new, v_new, mode, slip_dir, extra = step_with_events(plant, self.integrator, q, v, tau_p, ev, mode,
                                                                       slip_dir, dt, in_contact, self.substep_tol)
                self.extra_pieces += extra
                # one dot product each: NaN and inf propagate, and NaN fails the comparison
                if not (math.isfinite(float(q_new @ q_new)) and float(v_new @ v_new) <= V_MAX * V_MAX):
                    last_state = plant.state
                    status, k_stop = "diverged", k + 1
                    if last_state.p > 0.0 and not last_state.cos_theta > COS_THETA_MIN and not in_contact:
                        why = angle_message(t + dt, last_state.cos_theta)
                    else:
                        why = divergence_message(t + dt, q, v, dt, tip)
                    break
                q, v = q_new, v_new
                if self.progress is not None and k - k0 >= next_report:
                    self.progress((k - k0) / n_steps)
                    next_report += max(1, n_steps // 100)
        except KeyboardInterrupt:
            status, why, k_stop = "interrupted", "interrupted", k
        finally:
            self._q, self._v, self.tau = q, v, tau
            self.mode, self.slip_dir = mode, slip_dir
            self.set_fn, self.set_ft, self.controls = set_fn, set_ft, controls
            self.k = k_end if status == "ok" else k  # a failure leaves the loop at the sample where it stopped
        if row:
            self._last_contact, self._last_theta = bool(log.rec["contact"][row - 1]), float(log.rec["theta_p"][row - 1])
        t_fail = (k_stop - 1) * dt if status in ("through", "diverged") else k_stop * dt
        return LoopChunk(status, why, log.rec, log.internals, row, k_stop, t_fail)


def start_loop(arm: Arm, plant: Plant, controller: Callable, q0, v0=None, dt: float = DEFAULT_DT, *,
               integrator: str = "heun", control_period: float | None = None, sensor: WristSensor | None = None,
               substep_tol: float = SUBSTEP_TOL, backend: str | None = None, log_every: int = 1,
               private_plant: bool = False):
    """A resumable closed loop at (q0, v0), t = 0: :meth:`advance` it step by step (a live session's).

    The arguments are :func:`simulate`'s (checked the same way); the loop is a
    :class:`~softtip_pin.sim.kernel.KernelLoop` on the kernel backend, a :class:`PythonLoop` on the Python
    one. ``private_plant``: the kernel loop builds a plant of its own, which its ``set_plant`` may change.
    """
    dt = check_range("dt", dt, 0.0, 0.05, low_open=True, unit="s")
    if integrator not in INTEGRATORS:
        raise ParameterError("integrator", integrator, f"one of {tuple(INTEGRATORS)}")
    every = 1
    if control_period is not None:
        control_period = check_range("control_period", control_period, dt, 1.0, unit="s")
        every = int(round(control_period / dt))
        if abs(every * dt - control_period) > 1e-9 * control_period:
            raise ParameterError("control_period", control_period, f"a whole multiple of dt = {dt:g} s")
    if not substep_tol > 0.0:
        raise ParameterError("substep_tol", substep_tol, "a tolerance > 0 [rad/s] (math.inf: no pieces)")
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or not 1 <= log_every <= 10**9:
        raise ParameterError("log_every", log_every, "an integer >= 1")
    q = as_vector("q0", q0, arm.nq)
    v = np.zeros(arm.nv) if v0 is None else as_vector("v0", v0, arm.nv)
    sensor = sensor if sensor is not None else WristSensor(rate=min(1000.0, 1.0 / dt))
    if resolve_backend(backend, arm) == "kernel":
        from .kernel import KernelLoop

        return KernelLoop(arm, plant, controller, q, v, dt, every=every, integrator=integrator, sensor=sensor,
                          sensor_state=SensorState(sensor, dt), substep_tol=substep_tol, log_every=int(log_every),
                          private_plant=private_plant)
    return PythonLoop(arm, plant, controller, q, v, dt, every=every, integrator=integrator, sensor=sensor,
                      substep_tol=substep_tol, log_every=int(log_every))


def resolve_backend(backend: str | None, arm: Arm | None = None) -> str:
    """``"kernel"`` or ``"python"``: None picks the kernel when it is installed and usable (for ``arm``)."""
    from . import kernel

    if backend is None:
        if not kernel.available():
            return "python"
        why = kernel.unsupported_reason(arm) if arm is not None else ""
        if why:  # a composite or mimic joint: the Python path runs it
            warnings.warn(f"{why}: simulating on the Python backend", RuntimeWarning, stacklevel=3)
            return "python"
        return "kernel"
    if backend not in BACKENDS:
        raise ParameterError("backend", backend, f"one of {BACKENDS}")
    if backend == "kernel" and not kernel.available():
        raise ParameterError("backend", "kernel", f"'python' here: {kernel.unavailable_reason()}")
    if backend == "kernel" and arm is not None and (why := kernel.unsupported_reason(arm)):
        raise ParameterError("backend", "kernel", f"'python' for this robot ({why})")
    return backend
