r"""A live session: the closed loop stepped in chunks while a person changes it (``softtip live``).

:class:`LiveSession` holds one resumable loop (:func:`~softtip_pin.sim.simulate.start_loop`, the
kernel's by default) and advances it by :meth:`LiveSession.step`. Changes arrive from another thread
(:meth:`LiveSession.request`): each request is checked whole against :data:`FIELDS` (a bad field or
value raises :class:`~softtip_pin.exceptions.ParameterError` naming it, and nothing of the request is
kept), then queued; the next :meth:`~LiveSession.step` applies the queue at its step boundary, before
its first step, so every change takes effect at one instant and all of a request at the same one.

What a change does (docs/live.md):

* ``f_n_des``, ``f_t_des`` [N]: the controller's set-points from now on (the scenario's steps are
  dropped, the start ramp still applies before it ends).
* ``surface_tilt`` [rad], ``surface_height`` [m], ``young_modulus`` [Pa]: the true plant (the
  controllers are not told; the oracle is, it knows the truth).
* ``kv`` [N·m·s/rad] (every joint), ``ki`` [1/s] (both force loops): the controller's gains.
* ``controller``: a new controller of that kind, switched **bumplessly**: its force-loop integrators
  are set so that its first torque is the old controller's, as near as its own directions allow
  (:meth:`LiveSession.switch_controller`). Switching *to* ``damping`` drops the force command: that
  controller has none. Off the surface nothing is carried: the integrators start at zero.
* ``push`` [N]: a force on the tip centre O4, in world axes, for :data:`PUSH_DURATION` seconds
  (:math:`\tau_{ext} = J_{O_4}(q)^\top f`, the Jacobian updated at each chunk).
* ``pause``, ``reset`` (back to t = 0 with the current settings), ``speed`` (× real time; read by the
  pacing thread, :mod:`softtip_pin.sim.realtime`).
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass, replace

import numpy as np

from ..control.factory import CONTROLLERS, LEARNERS, make_controller
from ..exceptions import ParameterError
from ..physics.plant import Plant
from ..physics.sensors import Sensors
from .simulate import start_loop

__all__ = ["LiveSession", "FIELDS", "Field", "RequestError", "check_request", "PUSH_DURATION", "CHART_PERIOD",
           "CHART_SPAN"]

PUSH_DURATION = 0.2
"""[s] how long a ``push`` lasts."""

MAX_PUSH = 20.0
"""[N] the largest push."""

CHART_PERIOD = 0.01
"""[s] of simulated time between two points of the strip charts."""

CHART_SPAN = 10.0
"""[s] of simulated time the strip charts keep."""



@dataclass(frozen=True)
class Field:
    """One control of the panel and of ``POST /control``: its kind, unit, range and words."""

    name: str
    kind: str  # "number", "choice", "bool", "trigger", "vector"
    label: str
    unit: str = ""
    low: float = 0.0
    high: float = 0.0
    step: float = 0.0
    log: bool = False  # a slider on a log scale
    choices: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        """The JSON the page builds its control from."""
        return {k: v for k, v in self.__dict__.items() if v not in ((), "")} | {"low": self.low, "high": self.high}


def _fields(kv0: float, ki0: float) -> dict[str, Field]:
    kv_high = float(max(5.0, 4.0 * kv0))
    ki_high = float(max(20.0, 5.0 * ki0))
    fs = [
        Field("f_n_des", "number", "normal set-point f_d", "N", 0.1, 3.0, 0.05),
        Field("f_t_des", "number", "tangent set-point λ_d", "N", -1.5, 1.5, 0.05),
        Field("surface_tilt", "number", "surface tilt", "rad", -0.35, 0.35, 0.01),
        Field("surface_height", "number", "surface height", "m", -0.005, 0.005, 0.0005),
        Field("young_modulus", "number", "Young modulus E", "Pa", 2e4, 1e6, 0.0, log=True),
        Field("kv", "number", "damping Kv", "N·m·s/rad", 0.0, kv_high, kv_high / 200),
        Field("ki", "number", "force integral gain ki", "1/s", 0.0, ki_high, ki_high / 200),
        Field("speed", "number", "speed", "× real time", 0.1, 10.0, 0.0, log=True),
        Field("controller", "choice", "controller", choices=CONTROLLERS),
        Field("pause", "bool", "paused"),
        Field("reset", "trigger", "reset"),
        Field("push", "vector", "push", "N", -MAX_PUSH, MAX_PUSH),
    ]
    return {f.name: f for f in fs}


FIELDS = tuple(_fields(1.0, 4.0))
"""The names ``POST /control`` accepts (their ranges depend on the robot: :meth:`LiveSession.schema`)."""


class RequestError(ParameterError):
    """A bad ``POST /control`` request: the field it names (:attr:`name`) and one sentence that says what to send.

    A :class:`~softtip_pin.exceptions.ParameterError` (the same catch, the same ``name``), with its own
    words: "unknown field 'bogus'; known: …", "f_n_des must be a number in [0.1, 3] N", and for a value
    out of its range the usual "f_n_des = 9 is out of range: expected [0.1, 3] N".
    """

    def __init__(self, name: str, value: object, message: str) -> None:
        self.name, self.value, self.allowed = name, value, message
        Exception.__init__(self, message)

    def __reduce__(self):
        return (RequestError, (self.name, self.value, self.args[0]))


MAX_SHOWN = 40
"""[characters] of a refused value a message shows."""


def shown(value) -> str:
    """A refused value as a message shows it: a long integer by its digits' count, anything else cut short."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 15:
        if abs(value) >= 10 ** 4000:  # str() refuses beyond 4300 digits
            return "an integer of over 4000 digits"
        return f"a {len(str(abs(value)))}-digit integer"
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # a value nested beyond the recursion limit; an int beyond str()'s
        text = f"a {type(value).__name__}"
    return text if len(text) <= MAX_SHOWN else text[:MAX_SHOWN - 1] + "…"


def _is_number(x) -> bool:
    """A JSON number: an int or a float, not a bool (Python's ``True`` is an ``int``)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _in_range(x, low: float, high: float) -> bool:
    """``low <= x <= high`` for a finite float or an int of any size (no conversion: 10**400 cannot overflow)."""
    return (isinstance(x, int) or math.isfinite(x)) and low <= x <= high


def _range(field: Field) -> str:
    return f"[{field.low:g}, {field.high:g}] {field.unit}".rstrip()


def _number(field: Field, value) -> float:
    if not _is_number(value):
        raise RequestError(field.name, value, f"{field.name} must be a number in {_range(field)} "
                           f"(got {shown(value)})")
    if isinstance(value, float) and not math.isfinite(value):
        raise RequestError(field.name, value, f"{field.name} must be a finite number in {_range(field)} "
                           f"(got {shown(value)})")
    if not _in_range(value, field.low, field.high):
        raise RequestError(field.name, value, f"{field.name} = {shown(value)} is out of range: expected "
                           f"{_range(field)}")
    return float(value)


def check_request(body, fields: dict[str, Field]) -> dict:
    """The request checked whole: the changes it asks for, or :class:`RequestError` naming the bad field.

    Every value is checked for its type and its range before anything converts it (an integer of 400
    digits is out of range, not an OverflowError).
    """
    if not isinstance(body, dict) or not body:
        raise RequestError("body", {} if isinstance(body, dict) else type(body).__name__,
                           f"the body must be a JSON object with one or more of {', '.join(fields)}")
    out = {}
    for name, value in body.items():
        f = fields.get(name) if isinstance(name, str) else None
        if f is None:
            key = shown(str(name))
            raise RequestError(str(name)[:MAX_SHOWN], "(unknown field)",
                               f"unknown field {key}; known: {', '.join(fields)}")
        if f.kind == "number":
            out[name] = _number(f, value)
        elif f.kind == "choice":
            if not isinstance(value, str) or value not in f.choices:
                raise RequestError(name, value, f"{name} must be one of {', '.join(f.choices)} (got {shown(value)})")
            out[name] = value
        elif f.kind in ("bool", "trigger"):
            if not isinstance(value, bool) or (f.kind == "trigger" and not value):
                raise RequestError(name, value, f"{name} must be true" if f.kind == "trigger" else
                                   f"{name} must be true or false (got {shown(value)})")
            out[name] = value
        else:  # vector: a force in world axes
            if (not isinstance(value, (list, tuple)) or len(value) != 3 or
                    not all(_is_number(x) and (isinstance(x, int) or math.isfinite(x)) for x in value)):
                raise RequestError(name, value, f"{name} must be [fx, fy, fz], three numbers in N (world axes); "
                                   f"got {shown(value)}")
            if not all(_in_range(x, -MAX_PUSH, MAX_PUSH) for x in value):
                raise RequestError(name, value, f"{name} = {shown(value)} is out of range: expected a force of "
                                   f"at most {MAX_PUSH:g} N")
            vec = [float(x) for x in value]
            if math.hypot(*vec) > MAX_PUSH:
                raise RequestError(name, value, f"{name} = {shown(value)} is out of range: expected a force of "
                                   f"at most {MAX_PUSH:g} N")
            out[name] = vec
    return out


class LiveSession:
    """The closed loop of one scenario, stepped in chunks, changed between them (module docstring).

    Args:
        scenario: A :class:`~softtip_pin.sim.scenario.Scenario` (fitted to its robot here).
        controller: The controller's name to start with.
        arm: The robot (default: the scenario's).
        backend: ``"kernel"`` (default when installed) or ``"python"``.
        integrator: ``"heun"``, ``"rk4"`` or ``"euler"``.
        speed: × real time, for the pacing thread.

    Thread use: :meth:`step` from one thread (the pacing thread), :meth:`request`, :meth:`snapshot`,
    :meth:`chart_since` from any.

    """

    def __init__(self, scenario, controller: str = "mifrenn", *, arm=None, backend: str | None = None,
                 integrator: str = "heun", speed: float = 1.0) -> None:
        if controller not in CONTROLLERS:
            raise ParameterError("controller", controller, f"one of {CONTROLLERS}")
        self.scenario, self.arm, self.notes = scenario.prepared(arm)
        sc = self.scenario
        self.backend, self.integrator = backend, integrator
        kv0 = sc.gains.kv if np.isscalar(sc.gains.kv) else float(np.mean(sc.gains.kv))
        self.fields = _fields(float(kv0), float(sc.gains.ki_n))
        speed = _number(self.fields["speed"], speed)
        self._lock = threading.Lock()
        self._pending: list[dict] = []
        self.params = {"f_n_des": sc.setpoints.f_n, "f_t_des": sc.setpoints.f_t, "surface_tilt": sc.surface_tilt,
                       "surface_height": sc.surface_height, "young_modulus": sc.tip.young_modulus,
                       "kv": sc.gains.kv if np.isscalar(sc.gains.kv) else list(sc.gains.kv), "ki": sc.gains.ki_n,
                       "controller": controller, "speed": speed, "pause": False}
        self._chart: collections.deque = collections.deque(maxlen=int(round(1.5 * CHART_SPAN / CHART_PERIOD)))
        self._chart_seq = 0  # the sequence number of the next chart point
        self.epoch = 0  # counts resets: a page clears its charts when it changes
        self.stop_at: float | None = None  # [s] the simulated time the session stops at (softtip live --duration)
        self.changes = 0  # requests applied
        self._start()

    # --- building -----------------------------------------------------------------------------------
    def _scenario_now(self):
        p = self.params
        return self.scenario.with_(surface_tilt=p["surface_tilt"], surface_height=p["surface_height"],
                                   **{"tip.young_modulus": p["young_modulus"]})

    def _plant_now(self) -> Plant:
        sc = self._scenario_now()
        return Plant(self.arm, sc.tip, sc.surface())

    def _gains_now(self):
        kv = self.params["kv"]
        ki = float(self.params["ki"])
        return replace(self.scenario.gains, kv=tuple(kv) if isinstance(kv, list) else float(kv), ki_n=ki, ki_t=ki)

    def _setpoints_now(self, keep_steps: bool):
        p = self.params
        sp = self.scenario.setpoints
        return replace(sp, f_n=float(p["f_n_des"]), f_t=float(p["f_t_des"]), steps=sp.steps if keep_steps else ())

    def _make_controller(self, name: str):
        sc = self.scenario
        kw = dict(gains=self._gains_now(), setpoints=self._setpoints_now(not self._changed_setpoints),
                  nominal=sc.nominal)
        if name in LEARNERS:
            kw["settings"] = sc.mifrenn
        return make_controller(name, self.arm, self.plant, **kw)

    def _start(self) -> None:
        """A new loop at t = 0 from the scenario's start, with the current settings."""
        sc = self.scenario
        self._changed_setpoints = getattr(self, "_changed_setpoints", False)
        self.plant = self._plant_now()
        self.controller = self._make_controller(self.params["controller"])
        q0, v0 = sc.initial_state(self.arm)
        self.loop = start_loop(self.arm, self.plant, self.controller, q0, v0, sc.dt, integrator=self.integrator,
                               control_period=sc.control_period, sensor=sc.sensor, backend=self.backend,
                               private_plant=True)
        self.loop.reuse_buffers = True  # the chunks' arrays are read (copied) before the next step
        self.error: str | None = None
        self._push_until = -math.inf
        self._push_force = np.zeros(3)
        self._pin_data = self.arm.model.createData()
        self._last = None  # the last logged row, as a dict (the snapshot's)
        self.steps = 0
        with self._lock:
            self._chart.clear()
        self.epoch += 1
        self._next_chart_t = 0.0
        self._t_done = self.loop.t  # the time of the state the snapshot shows

    # --- requests (any thread) ------------------------------------------------------------------------
    def schema(self) -> list[dict]:
        """The controls, their units and ranges, for the page."""
        return [f.as_dict() for f in self.fields.values()]

    def request(self, body) -> dict:
        """Check a request whole and queue it for the next step boundary; returns what it asked for.

        Raises:
            ParameterError: A field that does not exist or a value outside its range (nothing is queued).

        """
        changes = check_request(body, self.fields)
        with self._lock:
            self._pending.append(changes)
        return changes

    @property
    def speed(self) -> float:
        """× real time (the pacing thread's)."""
        return float(self.params["speed"])

    @property
    def paused(self) -> bool:
        """True while paused (the pacing thread does not step)."""
        return bool(self.params["pause"])

    @property
    def t(self) -> float:
        """[s] the loop's time."""
        return self.loop.t

    @property
    def dt(self) -> float:
        """[s] the step."""
        return self.loop.dt

    # --- the step boundary (the pacing thread) -----------------------------------------------------
    def apply_pending(self) -> int:
        """Apply the queued requests now (a step boundary); returns how many."""
        with self._lock:
            queue, self._pending = self._pending, []
        for changes in queue:
            self._apply(changes)
        if queue:
            self._t_done = self.loop.t
        return len(queue)

    def _apply(self, ch: dict) -> None:
        p = self.params
        p.update({k: v for k, v in ch.items() if k not in ("reset", "push")})
        self.changes += 1
        if ch.get("reset"):
            self._start()
            return
        if {"surface_tilt", "surface_height", "young_modulus"} & set(ch):
            self.plant = self._plant_now()
            if hasattr(self.controller, "use_plant"):  # the oracle knows the truth
                self.controller.use_plant(self.plant)
            self.loop.set_plant(self.plant)
        if {"kv", "ki"} & set(ch):
            self.controller.gains = self._gains_now()
            self.loop.apply_gains()
        if {"f_n_des", "f_t_des"} & set(ch):
            self._changed_setpoints = True
            self.controller.setpoints = self._setpoints_now(False)
            self.loop.apply_setpoints()
        if "controller" in ch:
            self.switch_controller(ch["controller"])
        if "push" in ch:
            self._push_force = np.array(ch["push"], float)
            self._push_until = self.loop.t + PUSH_DURATION

    def switch_controller(self, name: str) -> None:
        r"""Run a new controller of kind ``name`` from the next step on, bumplessly.

        At the switch the new controller's force commands (F, Λ) are the least-squares fit of the torque
        the old one applies, :math:`\min \lVert g - K_v\dot q - \hat j_n F - \hat a \Lambda - \tau_{old}\rVert`
        with the new controller's own directions :math:`\hat j_n, \hat a`; its integrators are set so
        its first call commands them, :math:`I_n = (F - f_d - k_p e_n)/k_i` (the same for the tangent
        loop). The torque then steps only by what the new directions cannot express (a learner's posture
        moment, a direction outside their span). Nothing is carried off the surface (the integrators run
        only in contact, so a command carried there would be held for ever) nor to ``damping``, which has
        no force loop.
        """
        loop = self.loop
        loop.sync_controller()
        old = self.controller
        touched = getattr(old, "_t_touch", 0.0) is not None
        tau_old = loop.held_tau
        new = self._make_controller(name)
        loop.use_controller(new, reset=True)
        new._t_touch = getattr(old, "_t_touch", new._t_touch)
        if new.force_loop and touched:
            self._carry(new, tau_old)
        loop.apply_force_state()
        self.controller = new

    def _carry(self, new, tau_old: np.ndarray) -> None:
        """Set ``new``'s integrators so that its first torque is the old one's (least squares)."""
        import pinocchio as pin

        loop = self.loop
        q, v, t = loop.q, loop.v, loop.t
        sensors = Sensors()
        sensors._set(loop.wrench, t)
        J, u, R = new._rigid(q)
        f_n, f_t, in_contact = new.measure(sensors, R)
        if not in_contact:
            return
        f_d, l_d = new.setpoints(t - new._t_touch)
        if math.isnan(l_d):  # exploring: the tangent loop regulates a speed; carry the normal one only
            return
        l_d = new.tangent_target(f_d, l_d)  # what its tangent loop regulates (a learner's cone hold: issue 18)
        j_n, a = new.directions(t, q, v, sensors, J, u)
        G = new.gains
        kv = G.kv if np.isscalar(G.kv) else np.asarray(G.kv, float)
        g = pin.computeGeneralizedGravity(self.arm.model, self._pin_data, q)
        r = tau_old - (g - kv * v)  # what -j_n F - a Lam must make up
        A = -np.column_stack([j_n, a])
        (F, Lam), *_ = np.linalg.lstsq(A, r, rcond=None)
        if not (math.isfinite(F) and math.isfinite(Lam)):
            return
        if G.ki_n > 0:
            new.I_n = (F - f_d - G.kp_n * (f_d - f_n)) / G.ki_n
        if G.ki_t > 0:
            new.I_t = (Lam - l_d - G.kp_t * (l_d - f_t)) / G.ki_t

    def _push_torque(self) -> None:
        if self.loop.t < self._push_until:
            import pinocchio as pin

            J = pin.computeFrameJacobian(self.arm.model, self._pin_data, self.loop.q, self.arm.tip_frame_id,
                                         pin.LOCAL_WORLD_ALIGNED)
            self.loop.set_external(J[:3].T @ self._push_force)
        elif self._push_until > -math.inf:
            self._push_until = -math.inf
            self.loop.set_external(None)

    def step(self, n_steps: int):
        """Apply the queued changes, then advance ``n_steps`` steps; returns the loop's chunk (None: idle).

        A failure (the tip through the surface, a divergence) stops the session: :attr:`error` says why,
        and only a ``reset`` starts it again.
        """
        self.apply_pending()
        if self.stop_at is not None:  # softtip live --duration: never past it, however late the pacing wakes
            n_steps = min(int(n_steps), max(0, int(round((self.stop_at - self.loop.t) / self.dt))))
        if self.error is not None or n_steps <= 0:
            return None
        self._push_torque()
        ch = self.loop.advance(int(n_steps))
        self.steps += int(n_steps)
        if ch.n_logged:
            self._take(ch)
        if not ch.ok:
            self.error = ch.message
        self._t_done = self.loop.t
        return ch

    # --- what the page reads -------------------------------------------------------------------------
    def _take(self, ch) -> None:
        """The chunk's last row for the snapshot and its chart points."""
        rec, internals, n = ch.rec, ch.internals, ch.n_logged
        nan = math.nan

        def col(key, i):
            arr = internals.get(key)
            return float(arr[i]) if arr is not None else nan

        i = n - 1
        self._last = {
            "q": rec["q"][i].tolist(), "o4": rec["o4"][i].tolist(), "o5": rec["o5"][i].tolist(),
            "op": rec["op"][i].tolist(), "contact": bool(rec["contact"][i]), "slip": bool(rec["slip"][i]),
            "f_n": float(rec["f_n"][i]), "f_t": float(rec["f_t"][i]), "f_t2": float(rec["f_t2"][i]),
            "f_n_des": float(rec["f_n_des"][i]), "f_t_des": float(rec["f_t_des"][i]),
            "f_n_meas": col("f_n_meas", i), "f_t_meas": col("f_t_meas", i), "p": float(rec["p"][i]),
            "theta_p": float(rec["theta_p"][i]), "tau": rec["tau"][i].tolist(),
        }
        t = rec["t"]
        points = []
        for j in range(n):
            if t[j] + 1e-9 >= self._next_chart_t:
                points.append((float(t[j]), float(rec["f_n"][j]), float(rec["f_t"][j]), col("f_n_meas", j),
                               col("f_t_meas", j), float(rec["f_n_des"][j]), float(rec["f_t_des"][j])))
                self._next_chart_t = t[j] + CHART_PERIOD - 1e-9
        if points:
            with self._lock:
                for pt in points:
                    self._chart.append((self._chart_seq, pt))
                    self._chart_seq += 1

    def snapshot(self) -> dict:
        """The latest state (``GET /state``'s fields), built now from the last chunk (a new dict)."""
        last = self._last or {}
        state = "free"
        if last.get("contact"):
            state = "slip" if last.get("slip") else "stick"
        surf = self.plant.surface
        p = dict(self.params)
        t = self._t_done
        return {
            "t": t, "controller": p["controller"], "paused": bool(p["pause"]),
            "in_contact": bool(last.get("contact", False)), "contact_state": state,
            "error": self.error, "epoch": self.epoch, "steps": self.steps, "changes": self.changes,
            "pushing": t < self._push_until,
            "surface": {"point": list(surf.point), "normal": list(surf.normal), "bend_axis": list(surf.bend_axis)},
            "tip_axis": list(self.scenario.tip.axis), "tip_radius": self.scenario.tip.radius,
            **{k: p[k] for k in ("surface_tilt", "surface_height", "young_modulus", "kv", "ki", "speed")},
            **{k: last.get(k, math.nan) for k in ("f_n", "f_t", "f_t2", "f_n_meas", "f_t_meas", "p", "theta_p")},
            "f_n_des": last.get("f_n_des", math.nan), "f_t_des": last.get("f_t_des", math.nan),
            "f_n_des_set": p["f_n_des"], "f_t_des_set": p["f_t_des"],
            "q": last.get("q"), "o4": last.get("o4"), "o5": last.get("o5"), "op": last.get("op"),
        }

    def chart_since(self, seq: int) -> tuple[int, list]:
        """Chart points newer than sequence number ``seq``: ``(next seq, [(t, N, T, N meas, T meas, f_d, λ_d)])``."""
        with self._lock:
            pts = [pt for s, pt in self._chart if s >= seq]
            return self._chart_seq, pts
