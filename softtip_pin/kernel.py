"""The compiled backend of :func:`~softtip_pin.simulate`: the whole closed loop in C++ over Pinocchio.

``simulate(..., backend="kernel")`` (the default when the extension is importable) runs the rollout
in ``softtip_pin._kernel`` (sources in ``kernel/``: one header per concept, the bindings in one
file). The pure-Python path in :mod:`softtip_pin.simulate` stays the readable reference; the tests
hold the two together (q, v and forces within 1e-9 relative; with a Python controller within 1e-12).

This module turns the project's objects into the kernel's models (the robot crosses as
``model.saveToString()``), allocates the log arrays once, and turns the kernel's statuses into the
project's exceptions with the Python path's messages.

* The built-in controllers (exactly :class:`~softtip_pin.controllers.DampingController`,
  ``OracleController``, ``NominalController``, ``MiFRENNController``) run compiled; their state
  (integrators, tuned network) is copied back into the Python object after the rollout.
* Any other controller is called back from the C++ loop at each control instant, with the same
  ``(t, q, v, sensors)`` it gets from the Python path.

The extension is checked at import: it must have been built against the Pinocchio version that is
loaded (its library has an unversioned SONAME, so the loader would not notice). On a mismatch, or
when the package was installed without the kernel (``SOFTTIP_PURE_PYTHON=1``), :func:`available`
is False and ``simulate`` uses the Python path (one warning for a mismatch).
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from .contact import COS_THETA_MIN
from .exceptions import ParameterError, SimulationError, SimulationInterrupted

__all__ = ["available", "unavailable_reason", "kernel_plant", "simulate_kernel"]

_MODULE = None
_REASON = ""


def _load():
    global _MODULE, _REASON
    if _MODULE is not None or _REASON:
        return _MODULE
    import pinocchio

    try:
        from . import _kernel
    except ImportError as e:
        _REASON = f"the compiled kernel is not installed ({e}); reinstall with a C++ compiler to get it"
        return None
    built, loaded = _kernel.PINOCCHIO_VERSION, pinocchio.__version__
    if built != loaded:
        _REASON = (f"the compiled kernel was built against Pinocchio {built} but Pinocchio {loaded} is loaded; "
                   "using the Python backend (reinstall softtip-pin to rebuild the kernel)")
        warnings.warn(_REASON, RuntimeWarning, stacklevel=3)
        return None
    _MODULE = _kernel
    return _MODULE


def available() -> bool:
    """True when the compiled kernel is importable and matches the loaded Pinocchio."""
    return _load() is not None


def unavailable_reason() -> str:
    """Why :func:`available` is False ("" when it is True)."""
    _load()
    return _REASON


def _model_text(arm) -> str:
    text = getattr(arm, "_kernel_model_text", None)
    if text is None:
        text = arm.model.saveToString()
        arm._kernel_model_text = text
    return text


def kernel_plant(plant):
    """The kernel's plant for a :class:`~softtip_pin.plant.Plant` (built once, cached on it)."""
    kp = getattr(plant, "_kernel_plant", None)
    if kp is not None:
        return kp
    k = _load()
    if k is None:
        raise ParameterError("backend", "kernel", f"'python' ({_REASON})")
    f64 = np.ascontiguousarray
    kp = k.make_plant(_model_text(plant.arm), int(plant.fid), f64(plant.axis_local, float), f64(plant.n, float),
                      f64(plant.s0, float), f64(plant.bend, float), f64(plant.T, float), f64(plant.TNx, float),
                      [int(r) for r in plant.rows], float(plant._c0), float(plant.E), float(plant.xi),
                      float(plant.mu), float(plant.r), float(plant.drift_gain), float(plant.stick_velocity),
                      0 if plant.law == "seed" else 1)
    plant._kernel_plant = kp
    return kp




def _compiled_controller(ctrl, plant, kp):
    """The compiled twin of a built-in controller, or None (then the loop calls the object back)."""
    from . import controllers as C

    # The redesigned MiFRENN and the adaptive baseline (softtip_pin/adaptive.py, docs/mifrenn.md §7) are
    # called back from the loop until their compiled twins exist: the kernel's kind 3 is the earlier design.
    kind = {C.DampingController: 0, C.OracleController: 1, C.NominalController: 2}.get(type(ctrl))
    if kind is None or ctrl.arm.model is not plant.arm.model or ctrl.fid != plant.fid:
        return None
    if kind == 1 and ctrl.plant is not plant:
        return None
    G, S = ctrl.gains, ctrl.setpoints
    f64 = np.ascontiguousarray
    if kind == 3:
        net, st = ctrl.network, ctrl.settings
        if net.n_outputs != 1:
            return None
        mif = ([int(s) for s in net.sizes], f64(net._c_all, float), f64(net._inv_s_all, float), bool(net.normalize),
               float(net.beta_bounds[0]), float(net.beta_bounds[1]), float(net.rate_safety),
               f64(net.beta[0], float), float(st.rate), float(st.dead_zone), bool(st.learn))
    else:
        mif = ([], np.zeros(0), np.zeros(0), True, -1.0, 1.0, 0.5, np.zeros(0), 0.0, 0.0, False)
    sizes, c_all, inv_s, normalize, lo, hi, safety, beta0, rate, dead_zone, learn = mif
    steps = [tuple(float(x) for x in st3) for st3 in S.steps]
    gains = [float(x) for x in (G.kv, G.kp_n, G.ki_n, G.kp_t, G.ki_t, G.contact_threshold, G.approach_gain,
                                G.slide_gain, G.slide_integral, G.hold_gain)]
    sp = [float(x) for x in (S.f_n, S.f_t, S.ramp, S.approach_speed, S.slide_speed, S.slide_start)]
    return _load().make_controller(
        kp, kind, gains, sp, steps, f64(ctrl.n_hat, float), f64(ctrl.t1_hat, float), f64(ctrl.b_hat, float),
        f64(ctrl.axis_local, float), f64(ctrl._t1_nskew, float), float(ctrl.nominal.radius), rate, dead_zone, learn,
        sizes, c_all, inv_s, normalize, lo, hi, safety, beta0)


def _internal_keys(ctrl) -> tuple[str, ...]:
    keys = ("e_n", "e_t", "f_n_meas", "f_t_meas", "F_cmd")
    if ctrl.force_loop:
        keys += ("Lam_cmd", "I_n", "I_t")
    if type(ctrl).__name__ == "MiFRENNController":
        keys += ("psi_hat",)
    return keys


def _sync_back(ctrl, kc, n_rules: int) -> None:
    """Copy the compiled controller's state into the Python object (as if the Python path had run)."""
    ctrl.I_n, ctrl.I_t = float(kc.I_n), float(kc.I_t)
    ctrl._t_last = kc.t_last
    ctrl.targets = tuple(kc.targets)
    if n_rules:
        ctrl.network.beta[0] = kc.beta
        ctrl._psi = float(kc.psi)


def simulate_kernel(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress, meta,
                    every, log_every, sensor, sensor_state, substep_tol) -> object:
    """The kernel backend of :func:`~softtip_pin.simulate` (arguments already validated there)."""
    from .sensors import Sensors
    from .simulate import INTEGRATORS, _angle_message, _build, _divergence_message

    k = _load()
    tip, surface = plant.tip, plant.surface
    kp = kernel_plant(plant)
    n_steps = int(round(duration / dt))
    N = n_steps + 1
    rows = -(-N // log_every)
    nq, nv = arm.nq, arm.nv
    rec = {key: np.full(rows, np.nan) for key in ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "cone_ratio",
                                                  "f_n_des", "f_t_des", "kinetic", "potential", "elastic")}
    rec.update(q=np.zeros((rows, nq)), v=np.zeros((rows, nv)), tau=np.zeros((rows, nv)), lam=np.zeros((rows, 2)),
               wrench=np.zeros((rows, 6)), o4=np.zeros((rows, 3)), o5=np.zeros((rows, 3)), op=np.zeros((rows, 3)),
               contact=np.zeros(rows, bool), slip=np.zeros(rows, bool))
    # the sensor's noise: the same numpy stream the Python path draws sample by sample
    ss = sensor_state
    n_samples = int(math.floor(duration / ss.period + 1e-9)) + 2 if sensor.noise > 0.0 else 0
    noise = ss.rng.standard_normal((n_samples, 6)) if n_samples else np.zeros((0, 6))
    if hasattr(controller, "reset"):
        controller.reset(arm, q.copy(), v.copy())
    kc = _compiled_controller(controller, plant, kp)
    internals: dict[str, np.ndarray] = {}
    logs = dict(rec)
    hook = None
    sensors = Sensors()
    n_rules = 0
    if kc is not None:
        for key in _internal_keys(controller):
            internals[key] = logs[key] = np.full(rows, np.nan)
        if type(controller).__name__ == "MiFRENNController":
            n_rules = controller.network.n_rules
            internals["beta"] = logs["beta"] = np.full((rows, n_rules), np.nan)
        target = kc
    else:
        target = controller
        record = getattr(controller, "record", None)
        setpoints = getattr(controller, "setpoints", None)
        has_targets = hasattr(controller, "targets")
        if record is not None or setpoints is not None or has_targets:
            def hook(kk: int, t: float):
                # the values a control instant logs, held over the samples up to the next instant
                lo, hi = -(-kk // log_every), min((kk + every - 1) // log_every, rows - 1)
                if record is not None:
                    for key, val in record().items():
                        arr = internals.get(key)
                        if arr is None:
                            arr = internals[key] = np.full((rows,) + np.shape(val), np.nan)
                        arr[lo:hi + 1] = val
                if has_targets:
                    return controller.targets
                return setpoints(t) if setpoints is not None else (math.nan, math.nan)
    q_ro, v_ro = np.empty(nq), np.empty(nv)  # the controller's read-only copies of the encoders
    q_ro.setflags(write=False)
    v_ro.setflags(write=False)
    wall = time.perf_counter()
    res = k.run(kp, q, v, dt, n_steps, every, log_every, INTEGRATORS[integrator], logs, target, sensors, hook,
                progress, float(ss.period), np.ascontiguousarray(ss.bias, float),
                np.ascontiguousarray(ss.noise_std, float), float(ss.alpha), noise, q_ro, v_ro, float(substep_tol))
    if kc is not None:
        _sync_back(controller, kc, n_rules)
    for key in ("F_cmd", "Lam_cmd", "I_n", "I_t"):  # signals the Python path logs only once they occur
        if key in internals and np.all(np.isnan(internals[key][:int(res["n_logged"])])):
            del internals[key]
    status = k.STATUS[res["status"]]
    kk, n_logged = int(res["k"]), int(res["n_logged"])
    args = (arm, tip, surface, dt, integrator, meta, controller, every, sensor)

    def fail(why: str):
        part = _build(rec, internals, n_logged, False, why, *args)
        if raise_on_error:
            t_last = float(part.t[-1]) if len(part.t) else 0.0
            raise SimulationError(why, t_last, part)
        return part

    t = kk * dt
    if status == "ok":
        if progress is not None:
            progress(1.0)
        out = _build(rec, internals, n_logged, True, "ok", *args)
        out.meta["backend"] = "kernel"
        out.meta["extra_pieces"] = int(res["extra_pieces"])
        out.meta["wall_time"] = time.perf_counter() - wall
        out.meta["real_time_factor"] = duration / max(out.meta["wall_time"], 1e-12)
        return out
    qf, vf = res["q"], res["v"]
    if status == "bad_tau":
        return fail(f"t = {t:.4f} s: the controller returned tau = {res['tau']!r}; expected {nv} finite torques")
    if status == "nonfinite":
        last = n_logged - 1
        jumped = kk > 0 and last >= 0 and bool(rec["contact"][last]) and abs(rec["theta_p"][last]) < 1.2
        p, c = res["p"], res["cos_theta"]
        why = (_divergence_message(t, qf, vf, dt, tip) if jumped else
               _angle_message(t, c) if p > 0 and not c > COS_THETA_MIN else
               f"t = {t:.4f} s: non-finite acceleration at q = {qf}, v = {vf}")
        return fail(why)
    if status == "through":
        t = (kk - 1) * dt
        return fail(f"t = {t:.4f} s: the tip centre went through the surface (p = {res['p'] * 1e3:.2f} mm "
                    f"> r); likely cause: stiffness too low for the push, or dt = {dt:g} s too large")
    if status == "diverged":
        t = (kk - 1) * dt
        if res["p"] > 0.0 and not res["cos_theta"] > COS_THETA_MIN and not res["in_contact"]:
            return fail(_angle_message(t + dt, res["cos_theta"]))
        return fail(_divergence_message(t + dt, qf, vf, dt, tip))
    # interrupted (Ctrl-C): keep what was simulated
    ki = kk if kk < N else N - 1
    part = _build(rec, internals, n_logged, False, f"interrupted at t = {ki * dt:.3f} s", *args)
    raise SimulationInterrupted(f"interrupted by the user at t = {ki * dt:.3f} s", ki * dt, part)
