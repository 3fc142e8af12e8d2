"""The compiled backend of :func:`~softtip_pin.simulate`: the whole closed loop in C++ over Pinocchio.

``simulate(..., backend="kernel")`` (the default when the extension is importable) runs the rollout
in ``softtip_pin.sim._kernel`` (sources in ``kernel/``: one header per concept, one binding file per
concept). The pure-Python path in :mod:`softtip_pin.sim.simulate` stays the readable reference; the tests
hold the two together (q, v and forces within 1e-9 relative; with a Python controller within 1e-12).

This module turns the project's objects into the kernel's models (the robot crosses as the
``pinocchio::Model`` behind ``arm.model``, copied in C++), allocates the log arrays once, and turns the
kernel's statuses into the project's exceptions with the Python path's messages.

* The built-in controllers (exactly :class:`~softtip_pin.control.controllers.DampingController`,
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
import weakref

import numpy as np

from .._linalg import cross3
from ..exceptions import ParameterError, SimulationError, SimulationInterrupted
from ..physics.contact import COS_THETA_MIN
from .messages import angle_message, divergence_message, final_progress, setpoint_pair, setpoints_message

__all__ = ["available", "unavailable_reason", "unsupported_reason", "kernel_plant", "simulate_kernel"]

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


# built once per Python object and rebuilt when what it was built from changed, forgotten with it
# (weak keys: nothing added to the objects' state, which stay picklable for worker processes)
_PLANTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def unsupported_reason(arm) -> str:
    """Why the kernel cannot run this arm's model ("" when it can: every joint but composite and mimic)."""
    k = _load()
    return _REASON if k is None else k.unsupported_joint(arm.model)


def _plant_numbers(plant) -> tuple:
    """What the kernel's plant is built from, besides the robot model (``make_plant``'s arguments)."""
    f64 = np.ascontiguousarray
    return (int(plant.fid), f64(plant.axis_local, float), f64(plant.n, float), f64(plant.s0, float),
            f64(plant.bend, float), f64(plant.T, float), f64(plant.TNx, float), [int(r) for r in plant.rows],
            float(plant._c0), float(plant.E), float(plant.xi), float(plant.mu), float(plant.r),
            float(plant.drift_gain), float(plant.stick_velocity), 0 if plant.law == "seed" else 1)


def _numbers_key(numbers: tuple) -> tuple:
    return tuple(x.tobytes() + str(x.shape).encode() if isinstance(x, np.ndarray) else
                 tuple(x) if isinstance(x, list) else x for x in numbers)


def kernel_plant(plant):
    """The kernel's plant for a :class:`~softtip_pin.physics.plant.Plant`, cached for it while it is current.

    The kernel copies the robot model (C++) and the plant's numbers when it builds its plant. The copy is
    reused only while both are what they were: the ``pin.Model`` equal to the copy field for field
    (``pinocchio::Model::operator==``: gravity, inertias, placements, limits, frames...) and every number the
    Python plant evaluates with (tip, surface, friction, gains of the constraint) unchanged; otherwise it is
    rebuilt, so a change to ``arm.model`` or to the plant between two ``simulate()`` calls is seen by the kernel
    exactly as by the Python backend.
    """
    numbers = _plant_numbers(plant)
    key = _numbers_key(numbers)
    hit = _PLANTS.get(plant)
    if hit is not None and hit[1] == key and hit[0].same_model(plant.model):
        return hit[0]
    k = _load()
    if k is None:
        raise ParameterError("backend", "kernel", f"'python' ({_REASON})")
    why = unsupported_reason(plant.arm)
    if why:
        raise ParameterError("backend", "kernel", f"'python' for this robot ({why})")
    kp = k.make_plant(plant.model, *numbers)
    _PLANTS[plant] = (kp, key)
    return kp




GEOMETRY_KEYS = ("psi_hat", "d_hat", "rolling_residual", "rate_used", "posture_moment")
"""What the geometry-learning controllers (adaptive, mifrenn) add to the base record()."""


def _kind(ctrl) -> int | None:
    from ..control import controllers as C
    from ..control.adaptive import AdaptiveController, MiFRENNController

    return {C.DampingController: 0, C.OracleController: 1, C.NominalController: 2, MiFRENNController: 3,
            AdaptiveController: 4}.get(type(ctrl))


def _compiled_controller(ctrl, plant, kp):
    """The compiled twin of a built-in controller (after its reset), or None (then the loop calls it back)."""
    kind = _kind(ctrl)
    if kind is None or ctrl.arm.model is not plant.arm.model or ctrl.fid != plant.fid:
        return None
    if kind == 1 and ctrl.plant is not plant:
        return None
    G, S = ctrl.gains, ctrl.setpoints
    f64 = np.ascontiguousarray
    geo: dict = {}
    n_hat, t1_hat = ctrl.n_hat, ctrl.t1_hat
    mif = ([], np.zeros(0), np.zeros(0), True, -1.0, 1.0, 0.5, np.zeros(0), 1)
    if kind in (3, 4):  # adaptive.py: the assumed plane n0, t10; the learned state after reset
        st = ctrl.settings
        n_hat, t1_hat = ctrl._n0, ctrl._t10
        theta = ctrl._theta if kind == 4 else (0.0, 0.0)
        geo = {k: getattr(st, k) for k in ("rate", "rate_safety", "psi_max", "min_speed", "learn_force", "friction",
                                           "consistency", "posture_gain", "clip", "learn")}
        geo.update(n_hat=f64(ctrl.n_hat, float), t1_hat=f64(ctrl.t1_hat, float), t1_nskew=f64(ctrl._t1_nskew, float),
                   psi=float(ctrl._psi), delta=float(ctrl._delta), d_hat=float(ctrl._d_hat), theta0=float(theta[0]),
                   theta1=float(theta[1]))
        if kind == 3:
            net = ctrl.network
            mif = ([int(x) for x in net.sizes], f64(net._c_all, float), f64(net._inv_s_all, float),
                   bool(net.normalize), float(net.beta_bounds[0]), float(net.beta_bounds[1]), float(net.rate_safety),
                   f64(net.beta.reshape(-1), float), int(net.n_outputs))
    sizes, c_all, inv_s, normalize, lo, hi, safety, beta0, n_outputs = mif
    kv = G.kv
    if not np.isscalar(kv):  # per-joint damping (softtip_pin.control.gains' floor): one Kv a joint
        geo["kv_joint"] = f64(kv, float)
        kv = 0.0
    steps = [tuple(float(x) for x in st3) for st3 in S.steps]
    gains = [float(x) for x in (kv, G.kp_n, G.ki_n, G.kp_t, G.ki_t, G.contact_threshold, G.approach_gain,
                                G.slide_gain, G.slide_integral, G.hold_gain)]
    sp = [float(x) for x in (S.f_n, S.f_t, S.ramp, S.approach_speed, S.slide_speed, S.slide_start)]
    return _load().make_controller(
        kp, kind, gains, sp, steps, f64(n_hat, float), f64(t1_hat, float), f64(ctrl.b_hat, float),
        f64(ctrl.axis_local, float), f64(ctrl._t1_nskew, float), float(ctrl.nominal.radius), geo,
        sizes, c_all, inv_s, normalize, lo, hi, safety, beta0, n_outputs)


def _internal_keys(ctrl) -> tuple[str, ...]:
    keys = ("e_n", "e_t", "f_n_meas", "f_t_meas", "F_cmd")
    if ctrl.force_loop:
        keys += ("Lam_cmd", "I_n", "I_t")
    if _kind(ctrl) in (3, 4):
        keys += GEOMETRY_KEYS
    return keys


def _sync_back(ctrl, kc, n_rules: int, internals: dict, n_logged: int) -> None:
    """Copy the compiled controller's state into the Python object (as if the Python path had run)."""
    if n_logged:
        last = {k: float(a[n_logged - 1]) for k, a in internals.items() if a.ndim == 1}
        ctrl._log = {k: val for k, val in last.items() if k not in GEOMETRY_KEYS and not math.isnan(val)}
    ctrl.I_n, ctrl.I_t = float(kc.I_n), float(kc.I_t)
    ctrl._t_last = kc.t_last
    ctrl.targets = tuple(kc.targets)
    if _kind(ctrl) in (3, 4):
        g = kc.geometry
        ctrl._psi, ctrl._delta, ctrl._d_hat = float(g["psi"]), float(g["delta"]), float(g["d_hat"])
        ctrl.n_hat, ctrl.t1_hat, ctrl._t1_nskew = g["n_hat"], g["t1_hat"], g["t1_nskew"]
        ctrl.t2_hat = cross3(ctrl.n_hat, ctrl.t1_hat)
        ctrl._eps, ctrl._eta, ctrl._m_hold, ctrl._hold = float(g["eps"]), float(g["eta"]), float(g["m_hold"]), g["hold"]
        if _kind(ctrl) == 4:
            ctrl._theta[:] = g["theta"]
    if n_rules:
        ctrl.network.beta[:] = np.asarray(kc.beta).reshape(ctrl.network.beta.shape)


def simulate_kernel(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress, meta,
                    every, log_every, sensor, sensor_state, substep_tol) -> object:
    """The kernel backend of :func:`~softtip_pin.simulate` (arguments already validated there)."""
    from ..physics.integrators import INTEGRATORS
    from ..physics.sensors import Sensors, pinned_array
    from .rollout_log import build_rollout as _build

    k = _load()
    tip, surface = plant.tip, plant.surface
    kp = kernel_plant(plant)
    n_steps = int(round(duration / dt))
    N = n_steps + 1
    rows = -(-N // log_every)
    nq, nv = arm.nq, arm.nv
    # the kernel writes every field of every row it logs, and the rollout keeps only those rows:
    # no fill pass over the arrays (np.empty)
    rec = {key: np.empty(rows) for key in ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "cone_ratio",
                                           "f_n_des", "f_t_des", "kinetic", "potential", "elastic")}
    rec.update(q=np.empty((rows, nq)), v=np.empty((rows, nv)), tau=np.empty((rows, nv)), lam=np.empty((rows, 2)),
               wrench=np.empty((rows, 6)), o4=np.empty((rows, 3)), o5=np.empty((rows, 3)), op=np.empty((rows, 3)),
               contact=np.empty(rows, bool), slip=np.empty(rows, bool))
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
            internals[key] = logs[key] = np.empty(rows)
        if _kind(controller) == 3:
            n_rules = controller.network.n_rules * controller.network.n_outputs
            internals["beta"] = logs["beta"] = np.empty((rows, n_rules))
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
                    sp = controller.targets
                else:
                    sp = setpoints(t) if setpoints is not None else (math.nan, math.nan)
                pair = setpoint_pair(sp)  # the Python path's check: a pair of real numbers, or the rollout stops
                if pair is None:
                    bad_setpoints[:] = [sp]
                return pair
    bad_setpoints: list = []
    q_ro, v_ro = pinned_array(nq), pinned_array(nv)  # the controller's read-only copies of the encoders
    wall = time.perf_counter()
    res = k.run(kp, q, v, dt, n_steps, every, log_every, INTEGRATORS[integrator], logs, target, sensors, hook,
                progress, float(ss.period), np.ascontiguousarray(ss.bias, float),
                np.ascontiguousarray(ss.noise_std, float), float(ss.alpha), noise, q_ro, v_ro, float(substep_tol))
    if kc is not None:
        _sync_back(controller, kc, n_rules, internals, int(res["n_logged"]))
    n_kept = int(res["n_logged"])
    for key in ("F_cmd", "Lam_cmd", "I_n", "I_t"):  # signals the Python path logs only once they occur
        arr = internals.get(key)
        if arr is None:
            continue
        if n_kept and arr.ndim == 1 and not math.isnan(arr[n_kept - 1]):
            continue  # a logged last value settles it without a scan
        if np.isnan(arr[:n_kept]).all():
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
        out = _build(rec, internals, n_logged, True, "ok", *args)
        out.meta["backend"] = "kernel"
        out.meta["controller_compiled"] = kc is not None  # False: the controller was called back from C++
        out.meta["extra_pieces"] = int(res["extra_pieces"])
        out.meta["wall_time"] = time.perf_counter() - wall
        out.meta["loop_time"] = float(res["loop_seconds"])  # the compiled loop alone
        out.meta["real_time_factor"] = duration / max(out.meta["wall_time"], 1e-12)
        final_progress(progress, out, duration)
        return out
    qf, vf = res["q"], res["v"]
    if status == "bad_tau":
        return fail(f"t = {t:.4f} s: the controller returned tau = {res['tau']!r}; expected {nv} finite torques")
    if status == "bad_targets":
        return fail(setpoints_message(t, bad_setpoints[0] if bad_setpoints else None))
    if status == "nonfinite":
        last = n_logged - 1
        jumped = kk > 0 and last >= 0 and bool(rec["contact"][last]) and abs(rec["theta_p"][last]) < 1.2
        p, c = res["p"], res["cos_theta"]
        why = (divergence_message(t, qf, vf, dt, tip) if jumped else
               angle_message(t, c) if p > 0 and not c > COS_THETA_MIN else
               f"t = {t:.4f} s: non-finite acceleration at q = {qf}, v = {vf}")
        return fail(why)
    if status == "through":
        t = (kk - 1) * dt
        return fail(f"t = {t:.4f} s: the tip centre went through the surface (p = {res['p'] * 1e3:.2f} mm "
                    f"> r); likely cause: stiffness too low for the push, or dt = {dt:g} s too large")
    if status == "diverged":
        t = (kk - 1) * dt
        if res["p"] > 0.0 and not res["cos_theta"] > COS_THETA_MIN and not res["in_contact"]:
            return fail(angle_message(t + dt, res["cos_theta"]))
        return fail(divergence_message(t + dt, qf, vf, dt, tip))
    # interrupted (Ctrl-C): keep what was simulated
    ki = kk if kk < N else N - 1
    part = _build(rec, internals, n_logged, False, f"interrupted at t = {ki * dt:.3f} s", *args)
    raise SimulationInterrupted(f"interrupted by the user at t = {ki * dt:.3f} s", ki * dt, part)
