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

__all__ = ["available", "unavailable_reason", "unsupported_reason", "kernel_plant", "simulate_kernel", "KernelLoop",
           "LoopChunk"]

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


_KINDS = {"plane": 0, "sphere": 1, "cylinder": 2, "mesh": 3, "heightmap": 3}  # the surfaces the kernel has


def _plant_numbers(plant) -> tuple:
    """What the kernel's plant is built from, besides the robot model (``make_plant``'s arguments)."""
    f64 = np.ascontiguousarray
    sf = plant.surface
    kind = _KINDS.get(sf.kind, -1)
    curved = kind in (1, 2)
    return (int(plant.fid), f64(plant.axis_local, float), f64(plant.n, float), f64(plant.s0, float),
            f64(plant.bend, float), f64(plant.T, float), f64(plant.TNx, float), [int(r) for r in plant.rows],
            float(plant._c0), float(plant.E), float(plant.xi), float(plant.mu), float(plant.r),
            float(plant.drift_gain), float(plant.stick_velocity), 0 if plant.law == "seed" else 1, kind,
            f64(sf.center if curved else (0.0, 0.0, 0.0), float), f64(getattr(sf, "axis", (0.0, 1.0, 0.0)), float),
            float(sf.radius) if curved else 0.0, bool(sf.inside) if curved else False)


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
    _check_kernel_plant(plant)  # a surface or a robot the kernel cannot run: refused before anything is read
    numbers = _plant_numbers(plant)
    key = _numbers_key(numbers) + (_mesh_key(plant.surface),)
    hit = _PLANTS.get(plant)
    if hit is not None and hit[1] == key and hit[0].same_model(plant.model):
        return hit[0]
    kp = _make_kernel_plant(plant, numbers)
    _PLANTS[plant] = (kp, key)
    return kp


def _check_kernel_plant(plant) -> None:
    """Refuse, in one sentence, a plant the kernel cannot run (no kernel, a surface without a closed form, a joint)."""
    if _load() is None:
        raise ParameterError("backend", "kernel", f"'python' ({_REASON})")
    sf = plant.surface
    if sf.kind not in _KINDS:
        raise ParameterError("backend", "kernel", f"'python' for a {sf.kind!r} surface (the kernel has the closed "
                             "forms of a plane, a sphere and a cylinder)")
    why = unsupported_reason(plant.arm)
    if why:
        raise ParameterError("backend", "kernel", f"'python' for this robot ({why})")


def _mesh_key(sf):
    """A mesh surface's identity in the cache key: its content hash (the triangles; None for a closed form)."""
    return sf.content_hash if hasattr(sf, "kernel_arrays") else None


def _make_kernel_plant(plant, numbers: tuple | None = None):
    """A new kernel plant for a :class:`~softtip_pin.physics.plant.Plant` (not cached)."""
    _check_kernel_plant(plant)
    sf = plant.surface
    mesh = sf.kernel_arrays() if hasattr(sf, "kernel_arrays") else None
    return _load().make_plant(plant.model, *(numbers if numbers is not None else _plant_numbers(plant)),
                              mesh_arrays=mesh)


GEOMETRY_KEYS = ("psi_hat", "d_hat", "rolling_residual", "rate_used", "posture_moment", "learned_travel",
                 "rejected_travel", "slide_friction")
"""What the geometry-learning controllers (adaptive, mifrenn) add to the base record()."""


def _kind(ctrl) -> int | None:
    from ..control import controllers as C
    from ..control.adaptive import AdaptiveController, ForceVelocityController, MiFRENNController

    return {C.DampingController: 0, C.OracleController: 1, C.NominalController: 2, MiFRENNController: 3,
            AdaptiveController: 4, ForceVelocityController: 5}.get(type(ctrl))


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
    if kind in (3, 4, 5):  # adaptive.py: the assumed plane n0, t10; the learned state after reset
        st = ctrl.settings
        n_hat, t1_hat = ctrl._n0, ctrl._t10
        theta = ctrl._theta if kind in (4, 5) else (0.0, 0.0)
        geo = {k: getattr(st, k) for k in ("rate", "rate_safety", "psi_max", "min_speed", "learn_force", "friction",
                                           "consistency", "posture_gain", "clip", "learn", "slide_learning",
                                           "slide_time", "young_modulus", "normal_prior_bound", "learn_travel",
                                           "slide_identify", "slide_speed", "slide_ratio")}
        geo["inputs"] = [{"angle": 0, "force": 1, "path": 2}[name] for name in st.inputs]
        geo["path"] = float(ctrl._path)
        geo["travel"] = float(ctrl._travel)
        geo["rejected"] = float(ctrl._rejected)
        geo.update(n_hat=f64(ctrl.n_hat, float), t1_hat=f64(ctrl.t1_hat, float), t1_nskew=f64(ctrl._t1_nskew, float),
                   psi=float(ctrl._psi), delta=float(ctrl._delta), d_hat=float(ctrl._d_hat), theta0=float(theta[0]),
                   theta1=float(theta[1]))
        if kind == 3:
            net = ctrl.network
            if net.groups is not None:  # an output that ignores inputs (MiFRENN.ignores)
                geo["groups"] = [int(g) for g in net.groups.reshape(-1)]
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
    sp = [float(x) for x in (S.f_n, S.f_t, S.ramp, S.approach_speed, S.slide_speed, S.slide_start, S.slide_period)]
    return _load().make_controller(
        kp, kind, gains, sp, steps, f64(n_hat, float), f64(t1_hat, float), f64(ctrl.b_hat, float),
        f64(ctrl.axis_local, float), f64(ctrl._t1_nskew, float), float(ctrl.nominal.radius), geo,
        sizes, c_all, inv_s, normalize, lo, hi, safety, beta0, n_outputs)


def _internal_keys(ctrl) -> tuple[str, ...]:
    keys = ("e_n", "e_t", "f_n_meas", "f_t_meas", "F_cmd")
    if ctrl.force_loop:
        keys += ("Lam_cmd", "I_n", "I_t")
    if _kind(ctrl) in (3, 4, 5):
        keys += GEOMETRY_KEYS
    return keys


def _sync_back(ctrl, kc, n_rules: int, internals: dict, n_logged: int) -> None:
    """Copy the compiled controller's state into the Python object (as if the Python path had run)."""
    if n_logged:
        last = {k: float(a[n_logged - 1]) for k, a in internals.items() if a.ndim == 1}
        ctrl._log = {k: val for k, val in last.items() if k not in GEOMETRY_KEYS and not math.isnan(val)}
    ctrl.I_n, ctrl.I_t = float(kc.I_n), float(kc.I_t)
    ctrl._t_last = kc.t_last
    ctrl._t_touch = kc.t_touch  # the touchdown (None while approaching)
    ctrl.targets = tuple(kc.targets)
    if _kind(ctrl) in (3, 4, 5):
        g = kc.geometry
        ctrl._psi, ctrl._delta, ctrl._d_hat = float(g["psi"]), float(g["delta"]), float(g["d_hat"])
        ctrl.n_hat, ctrl.t1_hat, ctrl._t1_nskew = g["n_hat"], g["t1_hat"], g["t1_nskew"]
        ctrl.t2_hat = cross3(ctrl.n_hat, ctrl.t1_hat)
        ctrl._eps, ctrl._eta, ctrl._m_hold, ctrl._hold = float(g["eps"]), float(g["eta"]), float(g["m_hold"]), g["hold"]
        ctrl._path, ctrl._p_hat = float(g["path"]), g["p_hat"]
        ctrl._travel, ctrl._rejected, ctrl._p_roll = float(g["travel"]), float(g["rejected"]), g["p_roll"]
        ctrl._slide_mu, ctrl._omega, ctrl._F = float(g["slide_mu"]), np.asarray(g["omega"]), np.asarray(g["F_world"])
        if _kind(ctrl) in (4, 5):
            ctrl._theta[:] = g["theta"]
    if n_rules:
        ctrl.network.beta[:] = np.asarray(kc.beta).reshape(ctrl.network.beta.shape)


class LoopChunk:
    """What one :meth:`KernelLoop.advance` (or the Python twin's) logged and how it ended.

    Attributes:
        status: ``"ok"``, ``"bad_tau"``, ``"bad_targets"``, ``"nonfinite"``, ``"through"``, ``"diverged"`` or
            ``"interrupted"``.
        message: Why it stopped ("ok" when it did not), the words :func:`~softtip_pin.simulate` uses.
        rec: The logged arrays (the rollout's fields), ``n_logged`` rows of them valid.
        internals: The controller's logged signals (``Rollout.internals``), the same rows.
        n_logged: Rows written.
        k: The global sample index where it stopped (simulate's ``k``; the next sample when it is "ok").
        t: [s] the time of the failure the message names (the interruption's, or the last sample's).
        loop_seconds: [s] the compiled loop alone (0 on the Python backend).

    """

    __slots__ = ("status", "message", "rec", "internals", "n_logged", "k", "t", "loop_seconds")

    def __init__(self, status, message, rec, internals, n_logged, k, t, loop_seconds=0.0) -> None:
        self.status, self.message, self.rec, self.internals = status, message, rec, internals
        self.n_logged, self.k, self.t, self.loop_seconds = n_logged, k, t, loop_seconds

    @property
    def ok(self) -> bool:
        """True when the call ran all its steps."""
        return self.status == "ok"


def log_arrays(rows: int, nq: int, nv: int) -> dict[str, np.ndarray]:
    """The rollout's logged arrays for ``rows`` samples (uninitialised: the loop writes every field it logs)."""
    rec = {key: np.empty(rows) for key in ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "cone_ratio",
                                           "f_n_des", "f_t_des", "kinetic", "potential", "elastic")}
    rec.update(q=np.empty((rows, nq)), v=np.empty((rows, nv)), tau=np.empty((rows, nv)), lam=np.empty((rows, 2)),
               wrench=np.empty((rows, 6)), o4=np.empty((rows, 3)), o5=np.empty((rows, 3)), op=np.empty((rows, 3)),
               contact=np.empty(rows, bool), slip=np.empty(rows, bool))
    return rec


class KernelLoop:
    """The compiled closed loop, resumable: :meth:`advance` steps it on from where it stopped.

    ``advance(k)`` called N times gives the same bits as one ``advance(N k)`` (the loop's state, the
    sensor's filter, clock and noise stream, the controller's integrators and network carry over;
    ``tests/test_live.py`` checks it on both backends). :func:`simulate_kernel` is one call of it with
    the final sample. A live session (:mod:`softtip_pin.sim.live`) changes the plant, the gains or the
    set-points between calls (:meth:`set_plant`, :meth:`apply_gains`, :meth:`apply_setpoints`).

    Args:
        arm, plant, controller, q, v, dt: As :func:`~softtip_pin.simulate`'s (validated there).
        every: The control period in steps.
        integrator: ``"heun"``, ``"rk4"`` or ``"euler"``.
        sensor, sensor_state: The wrist sensor and its running state.
        substep_tol: See :func:`~softtip_pin.simulate`.
        log_every: Keep every N-th sample (by its global index).
        progress: Called with the fraction of one call done.
        private_plant: Build a kernel plant of the loop's own (one that :meth:`set_plant` may change),
            instead of the one cached for ``plant``.
        reset: Call ``controller.reset(arm, q, v)`` first (as simulate does).

    """

    def __init__(self, arm, plant, controller, q, v, dt, *, every=1, integrator="heun", sensor, sensor_state,
                 substep_tol, log_every=1, progress=None, private_plant=False, reset=True) -> None:
        from ..physics.integrators import INTEGRATORS
        from ..physics.sensors import Sensors, pinned_array

        self._k = _load()
        self.arm, self.plant, self.controller = arm, plant, controller
        self.dt, self.every, self.log_every = float(dt), int(every), int(log_every)
        self.integrator, self._integrator = integrator, INTEGRATORS[integrator]
        self.sensor, self.sensor_state, self.substep_tol = sensor, sensor_state, float(substep_tol)
        self.progress = progress
        self.reuse_buffers = False  # a live session sets it: its chunks' arrays are reused (valid until the next)
        self.kp = _make_kernel_plant(plant) if private_plant else kernel_plant(plant)
        self.state = self._k.LoopState(np.asarray(q, float), np.asarray(v, float))
        ss = sensor_state
        self._sensor_args = (float(ss.period), np.ascontiguousarray(ss.bias, float),
                             np.ascontiguousarray(ss.noise_std, float), float(ss.alpha))
        self._noise = np.zeros((0, 6))  # the noise stream's rows drawn and not yet used
        self._last_contact, self._last_theta = False, math.nan  # the last logged row (the failure messages)
        self._last_record: dict | None = None  # a Python controller's signals held from its last instant
        self.sensors = Sensors()  # a Python controller's reading (the kernel writes its buffer)
        # its read-only copies of the encoders, in buffers it cannot reallocate (the kernel writes them)
        self._q_ro, self._v_ro = pinned_array(arm.nq), pinned_array(arm.nv)
        self._bad_setpoints: list = []  # what a controller gave for set-points when it was not a pair of numbers
        self._bind_controller(controller, reset=reset, q=q, v=v)

    # --- the controller ---------------------------------------------------------------------------
    def _bind_controller(self, controller, *, reset: bool, q, v) -> None:
        if reset and hasattr(controller, "reset"):
            controller.reset(self.arm, np.array(q, float), np.array(v, float))
        self.controller = controller
        self.kc = _compiled_controller(controller, self.plant, self.kp)
        self.n_rules = 0
        self._keys: tuple[str, ...] = ()
        if self.kc is not None:
            self._keys = _internal_keys(controller)
            if _kind(controller) == 3:
                self.n_rules = controller.network.n_rules * controller.network.n_outputs
        self._buffers: dict[int, tuple] = {}  # reused log arrays by row count (reuse_buffers)
        self._last_record = None
        self._last_internals: dict[str, np.ndarray] = {}
        self._last_n = 0

    def use_controller(self, controller, *, reset: bool = True) -> None:
        """Run ``controller`` from the next step on (its compiled twin built now, after its reset)."""
        self._bind_controller(controller, reset=reset, q=self.state.q, v=self.state.v)

    @property
    def compiled(self) -> bool:
        """True when the controller runs compiled (a built-in), False when it is called back."""
        return self.kc is not None

    def sync_controller(self) -> None:
        """Copy the compiled controller's state into the Python object (as if the Python path had run)."""
        if self.kc is not None:
            _sync_back(self.controller, self.kc, self.n_rules, self._last_internals, self._last_n)

    def apply_gains(self) -> None:
        """Hand the Python controller's ``gains`` (changed by the caller) to its compiled twin."""
        if self.kc is None:
            return
        G = self.controller.gains
        kv, kv_joint = (float(G.kv), np.zeros(0)) if np.isscalar(G.kv) else (0.0, np.asarray(G.kv, float))
        self.kc.set_gains(kv, kv_joint, float(G.kp_n), float(G.ki_n), float(G.kp_t), float(G.ki_t))

    def apply_setpoints(self) -> None:
        """Hand the Python controller's ``setpoints`` (changed by the caller) to its compiled twin."""
        if self.kc is None:
            return
        S = self.controller.setpoints
        self.kc.set_setpoints(float(S.f_n), float(S.f_t), float(S.ramp),
                              [tuple(float(x) for x in st3) for st3 in S.steps])

    def apply_force_state(self) -> None:
        """Hand the Python controller's integrators and touchdown time to its compiled twin."""
        if self.kc is not None:
            c = self.controller
            self.kc.set_force_state(float(c.I_n), float(c.I_t), c._t_touch)

    def set_plant(self, plant) -> None:
        """Integrate ``plant`` (the same robot and tip frame; another E, law or surface) from the next step on.

        The loop's own kernel plant takes the new model in place, so a compiled controller built on it
        stays valid (an oracle reads the new truth through it; its plane is handed over too).
        """
        self.kp.assign(_make_kernel_plant(plant))
        self.plant = plant
        c = self.controller
        if self.kc is not None and _kind(c) == 1:
            self.kc.set_plane(np.ascontiguousarray(c.n_hat, float), np.ascontiguousarray(c.t1_hat, float),
                              np.ascontiguousarray(c._t1_nskew, float))

    # --- the state ----------------------------------------------------------------------------------
    @property
    def k(self) -> int:
        """The next sample's index (its time is ``k * dt``)."""
        return int(self.state.k)

    @property
    def t(self) -> float:
        """[s] the next sample's time."""
        return self.state.k * self.dt

    @property
    def q(self) -> np.ndarray:
        """The configuration at the next sample (a copy)."""
        return np.asarray(self.state.q)

    @property
    def v(self) -> np.ndarray:
        """The velocity at the next sample (a copy)."""
        return np.asarray(self.state.v)

    @property
    def wrench(self) -> np.ndarray:
        """The wrist sensor's latest reading (6,) (a copy)."""
        return np.asarray(self.state.wrench)

    @property
    def held_tau(self) -> np.ndarray:
        """The torque the controller applies until its next instant (a copy) [N·m]."""
        return np.array(self.state.tau if hasattr(self, "state") else self.tau, float)

    def set_external(self, tau_ext) -> None:
        """An external generalized force [N·m] added for the plant from the next step on (None: none)."""
        self.state.set_external(None if tau_ext is None else np.ascontiguousarray(tau_ext, float))

    # --- stepping -----------------------------------------------------------------------------------
    def _draw_noise(self, n_steps: int) -> np.ndarray:
        """The noise rows this call may draw: the ones left from the last call, then fresh ones (one stream)."""
        ss = self.sensor_state
        if self.sensor.noise <= 0.0:
            return self._noise
        need = int(math.floor(n_steps * self.dt / ss.period + 1e-9)) + 2
        if len(self._noise) < need:
            self._noise = np.vstack([self._noise, ss.rng.standard_normal((need - len(self._noise), 6))])
        return self._noise

    def advance(self, n_steps: int, *, final: bool = False) -> LoopChunk:
        """Step the loop ``n_steps`` steps on (then, with ``final``, take the sample after the last step).

        Returns the :class:`LoopChunk` of what was logged; a failure (divergence, a bad torque) leaves the
        loop where it stopped (its message says why); Ctrl-C is the status ``"interrupted"``.
        """
        from .rollout_log import check_advance

        n_steps = check_advance(n_steps, self.arm, self.controller, self.log_every, self.dt)
        k, st = self._k, self.state
        k0, le, every = int(st.k), self.log_every, self.every
        rows = int(k.log_rows(k0, n_steps, final, le))
        nq, nv = self.arm.nq, self.arm.nv
        first_row = -(-k0 // le)  # the global index (k / log_every) of this call's first row
        hook = None
        controller = self.controller
        if self.kc is not None:
            bufs = self._buffers.get(rows) if self.reuse_buffers else None
            if bufs is None:
                rec = log_arrays(rows, nq, nv)
                logs = dict(rec)
                internals: dict[str, np.ndarray] = {}
                for key in self._keys:
                    internals[key] = logs[key] = np.empty(rows)
                if self.n_rules:
                    internals["beta"] = logs["beta"] = np.empty((rows, self.n_rules))
                bufs = (rec, logs, internals)
                if self.reuse_buffers and rows <= 256:
                    self._buffers[rows] = bufs
            rec, logs, internals = bufs
            target = self.kc
        else:
            rec = log_arrays(rows, nq, nv)
            logs = dict(rec)
            internals = {}
            target = controller
            record = getattr(controller, "record", None)
            setpoints = getattr(controller, "setpoints", None)
            has_targets = hasattr(controller, "targets")
            last_row = first_row + rows - 1

            def put(key, val, lo, hi):
                arr = internals.get(key)
                if arr is None:
                    arr = internals[key] = np.full((rows,) + np.shape(val), np.nan)
                arr[lo:hi + 1] = val

            if record is not None and self._last_record is not None and k0 % every:
                # the signals of the last instant (an earlier call's) held over this call's first samples
                hi = min((k0 + (every - k0 % every) - 1) // le, last_row) - first_row
                for key, val in self._last_record.items():
                    put(key, val, 0, hi)
            if record is not None or setpoints is not None or has_targets:
                def hook(kk: int, t: float):
                    # the values a control instant logs, held over the samples up to the next instant
                    lo, hi = -(-kk // le) - first_row, min((kk + every - 1) // le, last_row) - first_row
                    if record is not None:
                        rv = record()
                        self._last_record = rv
                        for key, val in rv.items():
                            put(key, val, lo, hi)
                    if has_targets:
                        sp = controller.targets
                    else:
                        sp = setpoints(t) if setpoints is not None else (math.nan, math.nan)
                    pair = setpoint_pair(sp)  # the Python path's check: a pair of real numbers, or the rollout stops
                    if pair is None:
                        self._bad_setpoints[:] = [sp]
                    return pair
        noise = self._draw_noise(n_steps)
        res = k.run(self.kp, st, int(n_steps), bool(final), self.dt, every, le, self._integrator, logs, target,
                    self.sensors, hook, self.progress, *self._sensor_args, noise, self._q_ro, self._v_ro,
                    self.substep_tol)
        used = int(res["noise_used"])
        if len(self._noise):
            self._noise = self._noise[used:]
        n_logged = int(res["n_logged"])
        if self.kc is not None:
            self._last_internals, self._last_n = internals, n_logged
        status = k.STATUS[res["status"]]
        kk = int(res["k"])
        message, t_fail = self._message(status, res, rec, n_logged, kk)
        if n_logged:
            last = n_logged - 1
            self._last_contact, self._last_theta = bool(rec["contact"][last]), float(rec["theta_p"][last])
        return LoopChunk(status, message, rec, internals, n_logged, kk, t_fail, float(res["loop_seconds"]))

    def _message(self, status: str, res: dict, rec: dict, n_logged: int, kk: int) -> tuple[str, float]:
        """Simulate's words for how a call stopped, and the time they name."""
        dt, nv, tip = self.dt, self.arm.nv, self.plant.tip
        t = kk * dt
        if status == "ok":
            return "ok", t
        qf, vf = res["q"], res["v"]
        if status == "bad_tau":
            return f"t = {t:.4f} s: the controller returned tau = {res['tau']!r}; expected {nv} finite torques", t
        if status == "bad_targets":
            return setpoints_message(t, self._bad_setpoints[0] if self._bad_setpoints else None), t
        if status == "nonfinite":
            if n_logged:
                contact, theta = bool(rec["contact"][n_logged - 1]), float(rec["theta_p"][n_logged - 1])
            else:
                contact, theta = self._last_contact, self._last_theta
            jumped = kk > 0 and contact and abs(theta) < 1.2
            p, c = res["p"], res["cos_theta"]
            why = (divergence_message(t, qf, vf, dt, tip) if jumped else
                   angle_message(t, c) if p > 0 and not c > COS_THETA_MIN else
                   f"t = {t:.4f} s: non-finite acceleration at q = {qf}, v = {vf}")
            return why, t
        if status == "through":
            t = (kk - 1) * dt
            return (f"t = {t:.4f} s: the tip centre went through the surface (p = {res['p'] * 1e3:.2f} mm "
                    f"> r); likely cause: stiffness too low for the push, or dt = {dt:g} s too large"), t
        if status == "diverged":
            t = (kk - 1) * dt
            if res["p"] > 0.0 and not res["cos_theta"] > COS_THETA_MIN and not res["in_contact"]:
                return angle_message(t + dt, res["cos_theta"]), t
            return divergence_message(t + dt, qf, vf, dt, tip), t
        return "interrupted", t


def simulate_kernel(arm, plant, controller, q, v, duration, dt, integrator, raise_on_error, progress, meta,
                    every, log_every, sensor, sensor_state, substep_tol) -> object:
    """The kernel backend of :func:`~softtip_pin.simulate` (arguments already validated there).

    One :meth:`KernelLoop.advance` of the whole rollout with its final sample.
    """
    from .rollout_log import build_rollout as _build

    tip, surface = plant.tip, plant.surface
    n_steps = int(round(duration / dt))
    N = n_steps + 1
    loop = KernelLoop(arm, plant, controller, q, v, dt, every=every, integrator=integrator, sensor=sensor,
                      sensor_state=sensor_state, substep_tol=substep_tol, log_every=log_every, progress=progress)
    wall = time.perf_counter()
    ch = loop.advance(n_steps, final=True)
    loop.sync_controller()
    rec, internals, n_kept = ch.rec, ch.internals, ch.n_logged
    for key in ("F_cmd", "Lam_cmd", "I_n", "I_t"):  # signals the Python path logs only once they occur
        arr = internals.get(key)
        if arr is None:
            continue
        if n_kept and arr.ndim == 1 and not math.isnan(arr[n_kept - 1]):
            continue  # a logged last value settles it without a scan
        if np.isnan(arr[:n_kept]).all():
            del internals[key]
    args = (arm, tip, surface, dt, integrator, meta, controller, every, sensor)

    if ch.status == "ok":
        out = _build(rec, internals, n_kept, True, "ok", *args)
        out.meta["backend"] = "kernel"
        out.meta["controller_compiled"] = loop.compiled  # False: the controller was called back from C++
        out.meta["extra_pieces"] = int(loop.state.extra_pieces)
        out.meta["wall_time"] = time.perf_counter() - wall
        out.meta["loop_time"] = ch.loop_seconds  # the compiled loop alone
        out.meta["real_time_factor"] = duration / max(out.meta["wall_time"], 1e-12)
        final_progress(progress, out, duration)
        return out
    if ch.status != "interrupted":
        part = _build(rec, internals, n_kept, False, ch.message, *args)
        if raise_on_error:
            t_last = float(part.t[-1]) if len(part.t) else 0.0
            raise SimulationError(ch.message, t_last, part)
        return part
    # interrupted (Ctrl-C): keep what was simulated
    kk = ch.k
    ki = kk if kk < N else N - 1
    part = _build(rec, internals, n_kept, False, f"interrupted at t = {ki * dt:.3f} s", *args)
    raise SimulationInterrupted(f"interrupted by the user at t = {ki * dt:.3f} s", ki * dt, part)
