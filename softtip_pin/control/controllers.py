r"""Force controllers for the soft-tip arm: one structure, four ways to know the contact.

All share (docs/controllers.md)

.. math::

    \tau = g(q) - K_v\dot q - \hat j_n(q)\,F - \hat a(q)\,\Lambda,\qquad
    F = f_d + k_p e_n + k_i\!\int e_n,\quad \Lambda = \lambda_d + k_{pt} e_t + k_{it}\!\int e_t

with :math:`e_n = f_d - \hat f_n`, :math:`e_t = \lambda_d - \hat f_t`: the normal and tangential
parts of the whole contact force as the controller measures them, the wrist sensor's force
split along its *assumed* plane (:meth:`ForceController.measure`), gravity compensation from
Pinocchio's rigid model and damping injection :math:`K_v`. Sign: in a static contact the
surface's generalized force :math:`j_n N + a T` balances the robot's torque, so a robot that
wants N = F applies :math:`-j_n F` (docs/controllers.md). The controllers differ in
:math:`\hat j_n` and :math:`\hat a`:

``damping``  no force loop at all (:math:`\hat j_n = \hat a = 0`).
``oracle``   the plant's true :math:`j_n` and rolling row (reads the true geometry, law and plane).
``nominal``  the rigid-tip nominal: p = 0, :math:`O_p = O_5`, the force along the assumed
             surface normal :math:`\hat n`, the rolling row with the nominal radius.
``adaptive`` the nominal structure on a *learned* plane and lever: two parameters (plane angle,
             rolling lever) identified online from the rolling constraint (:mod:`softtip_pin.control.adaptive`).
``mifrenn``  the same two quantities from a knowledge-initialised MISO MiFRENN pair, self-tuned
             by the same residual, rate and bound (:mod:`softtip_pin.control.adaptive`, docs/mifrenn.md).

The integrators run only in contact (anti-windup) and set-points ramp in smoothly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._linalg import dot, mv, skew, tmv
from .._validate import check_range
from ..exceptions import ParameterError
from ..physics.contact import Surface, signed_angle
from ..physics.plant import Plant
from ..physics.sensors import Sensors
from ..robot.model import Arm
from .contact_id import MiFRENNSettings

__all__ = ["ForceGains", "Setpoints", "NominalContact", "MiFRENNSettings", "ForceController",
           "DampingController", "OracleController", "NominalController"]
# the learning controllers (adaptive, mifrenn) build on ForceController in .adaptive; the registry of
# all five by name (CONTROLLERS, make_controller) is .factory


@dataclass(frozen=True)
class ForceGains:
    """Gains shared by the force controllers."""

    kv: float | tuple[float, ...] | None = 1.0  # [N·m·s/rad] damping injection Kv (one, or one per joint)
    kp_n: float | None = 0.5  # [-] normal force proportional gain
    ki_n: float | None = 4.0  # [1/s] normal force integral gain (0: proportional + feed-forward only)
    kp_t: float | None = 0.5  # [-] tangent force proportional gain
    ki_t: float | None = 4.0  # [1/s] tangent force integral gain
    contact_threshold: float = 0.02  # [N] the measured force above which the controller deems the tip in contact
    approach_gain: float = 20.0  # [N·s/m] approach: push per m/s of normal-speed error (Setpoints.approach_speed)
    slide_gain: float = 20.0  # [N·s/m] exploration: tangent force per m/s of tangential-speed error
    slide_integral: float = 200.0  # [N/m] exploration: integral of the speed error (the slip takes mu N)
    hold_gain: float = 0.2  # [N·m/rad] exploration: holds the tip's nominal contact angle while it slides
    # None: "from the model" (softtip_pin.control.gains.model_gains fills it in; a controller needs numbers)

    def __post_init__(self) -> None:
        if isinstance(self.kv, (tuple, list, np.ndarray)):
            object.__setattr__(self, "kv", tuple(check_range("kv", float(k), 0.0, 1e3, unit="N·m·s/rad")
                                                 for k in self.kv))
        elif self.kv is not None:
            check_range("kv", self.kv, 0.0, 1e3, unit="N·m·s/rad")
        check_range("contact_threshold", self.contact_threshold, 0.0, 1e3, unit="N")
        check_range("approach_gain", self.approach_gain, 0.0, 1e4, unit="N·s/m")
        check_range("slide_gain", self.slide_gain, 0.0, 1e5, unit="N·s/m")
        check_range("slide_integral", self.slide_integral, 0.0, 1e6, unit="N/m")
        check_range("hold_gain", self.hold_gain, 0.0, 1e3, unit="N·m/rad")
        for name in ("kp_n", "kp_t"):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), 0.0, 100.0)
        for name in ("ki_n", "ki_t"):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), 0.0, 1e3, unit="1/s")


@dataclass(frozen=True)
class Setpoints:
    """What the controller is asked to do: forces, ramped in with a smoothstep over ``ramp`` seconds.

    ``steps`` adds set-point changes: ``((t0, f_n, f_t), ...)`` from time t0 on [s, N, N].
    ``approach_speed`` > 0: the tip starts off the surface and moves towards it along the assumed
    normal at that speed until it measures contact; the force set-points (ramp and steps) then
    count time from that touchdown. ``slide_speed`` ≠ 0: from ``slide_start`` on, tactile
    exploration: the tangent loop regulates the tip's tangential speed along the assumed t1 (it
    rolls, then slides once the cone gives) while the normal force stays regulated.
    """

    f_n: float = 1.0  # [N] desired normal force f_d
    f_t: float = 0.3  # [N] desired tangent force lambda_d (along the surface's t1)
    ramp: float = 0.5  # [s]
    steps: tuple[tuple[float, float, float], ...] = ()
    approach_speed: float = 0.0  # [m/s] speed towards the surface before touchdown (0: start in contact)
    slide_speed: float = 0.0  # [m/s] tangential speed commanded from slide_start on (0: force regulation only)
    slide_start: float = math.inf  # [s] when exploration starts (time since touchdown with an approach)
    slide_period: float = math.inf  # [s] the commanded speed reverses every period (there and back; inf: never)

    def __post_init__(self) -> None:
        check_range("f_n", self.f_n, 0.0, 1e3, low_open=True, unit="N")
        check_range("f_t", self.f_t, -1e3, 1e3, unit="N")
        check_range("ramp", self.ramp, 0.0, 1e3, unit="s")
        check_range("approach_speed", self.approach_speed, 0.0, 10.0, unit="m/s")
        check_range("slide_speed", self.slide_speed, -10.0, 10.0, unit="m/s")
        if not (self.slide_start >= 0.0):
            raise ParameterError("slide_start", self.slide_start, "a time >= 0 [s] (inf: never)")
        if not (self.slide_period > 0.0):
            raise ParameterError("slide_period", self.slide_period, "a time > 0 [s] (inf: never reverse)")
        for st in self.steps:
            try:
                t0, fn_k, ft_k = (float(x) for x in st)
            except (TypeError, ValueError):
                raise ParameterError("steps", self.steps, "tuples (t0 [s], f_n > 0 [N], f_t [N])") from None
            # a NaN t0 would never start (t >= nan is False): refused like any other non-finite number
            if not (math.isfinite(t0) and t0 >= 0.0 and math.isfinite(fn_k) and fn_k > 0 and math.isfinite(ft_k)):
                raise ParameterError("steps", self.steps,
                                     "tuples (t0 >= 0 [s], f_n > 0 [N], f_t [N]) of finite numbers")

    def slide_velocity(self, t: float) -> float:
        """The commanded tangential speed at ``t`` [s] while exploring [m/s]: reversed every ``slide_period``."""
        legs = math.floor((t - self.slide_start) / self.slide_period)
        return -self.slide_speed if legs % 2 else self.slide_speed

    def __call__(self, t: float) -> tuple[float, float]:
        """``(f_n, f_t)`` at time ``t`` [s] (since touchdown with an approach) [N]; f_t is NaN while exploring."""
        fn, ft = self.f_n, self.f_t
        for t0, fn_k, ft_k in self.steps:
            if t >= t0:
                fn, ft = fn_k, ft_k
        if self.slide_speed != 0.0 and t >= self.slide_start:
            ft = math.nan  # exploring: the tangent loop regulates a speed, not a force
        if self.ramp > 0.0 and t < self.ramp:
            s = t / self.ramp
            w = s * s * (3.0 - 2.0 * s)
            return fn * w, ft * w
        return fn, ft


@dataclass(frozen=True)
class NominalContact:
    """What the non-oracle controllers assume: a rigid tip of the nominal radius on the nominal plane."""

    radius: float = 0.015  # [m] nominal tip radius
    young_modulus: float = 1.0e5  # [Pa] the designer's E: only for default gains (softtip_pin.control.gains)
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)  # [-] assumed surface normal
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)  # [-] tip axis in the tip frame (link 3's role)
    bend_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)  # [-] signs the contact angle

    def __post_init__(self) -> None:
        check_range("radius", self.radius, 1e-4, 0.5, unit="m")
        n = np.asarray(self.normal, float)
        if n.shape != (3,) or np.linalg.norm(n) < 1e-9:
            raise ParameterError("normal", self.normal, "a non-zero 3-vector")


class ForceController:
    """The shared structure; subclasses give the directions :meth:`directions`.

    Args:
        arm: The rigid-body model (gravity, Jacobians).
        gains: :class:`ForceGains`.
        setpoints: :class:`Setpoints`.
        nominal: :class:`NominalContact` (the assumed contact).

    """

    name = "force"
    force_loop = True

    def __init__(self, arm: Arm, gains: ForceGains = ForceGains(), setpoints: Setpoints = Setpoints(),
                 nominal: NominalContact = NominalContact()) -> None:
        import pinocchio as pin

        self._pin = pin
        if any(x is None for x in (gains.kv, gains.kp_n, gains.ki_n, gains.kp_t, gains.ki_t)):
            raise ParameterError("gains", gains, "numbers (None means 'from the model': fill it with "
                                 "softtip_pin.control.gains.model_gains, or run through run_scenario)")
        self.arm, self.gains, self.setpoints, self.nominal = arm, gains, setpoints, nominal
        if not np.isscalar(gains.kv) and len(gains.kv) != arm.nv:
            raise ParameterError("gains.kv", gains.kv, f"one number or {arm.nv} (one per joint)")
        self.data = arm.model.createData()
        self.fid = arm.tip_frame_id
        # the assumed plane: the same tangent basis as the true one (t1 = b x n, t2 = n x t1)
        assumed = Surface(normal=nominal.normal, bend_axis=nominal.bend_axis)
        self.n_hat, self.t1_hat, self.t2_hat = assumed.n, assumed.t1, assumed.t2
        b = np.asarray(nominal.bend_axis, float)
        self.b_hat = b / np.linalg.norm(b)
        self.axis_local = np.asarray(nominal.axis, float) / np.linalg.norm(nominal.axis)
        self._t1_nskew = tmv(skew(self.n_hat), self.t1_hat)  # t1^T [n]x, so the rolling row needs no np.cross
        self.reset(arm, None, None)

    def reset(self, arm: Arm, q0, v0) -> None:
        """Clear the integrators (called by :func:`~softtip_pin.simulate` at the start)."""
        self.I_n = 0.0
        self.I_t = 0.0
        self._t_last: float | None = None
        self._log: dict[str, float] = {}
        self.targets = (math.nan, math.nan)  # the force set-points of the last call (logged by simulate)
        self._t_touch = None if self.setpoints.approach_speed > 0.0 else 0.0
        self._theta_hold = None
        self.f_n_meas, self.f_t_meas, self.in_contact = 0.0, 0.0, False  # the last reading (measure)

    # --- rigid-body quantities the controllers may use -------------------------------------
    def _rigid(self, q: np.ndarray):
        pin = self._pin
        J = pin.computeFrameJacobian(self.arm.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        R = self.data.oMf[self.fid].rotation
        return J, mv(R, self.axis_local), R

    def measure(self, sensors: Sensors, R: np.ndarray) -> tuple[float, float, bool]:
        r"""Split the wrist sensor's force with the *assumed* plane: ``(f_n_hat, f_t_hat, in_contact)``.

        :math:`F = R\,f_{	ext{wrist}}` in world axes (R from the encoders' kinematics), then
        :math:`\hat f_n = \hat n\cdot F`, :math:`\hat f_t = \hat t_1\cdot F`; in contact when
        :math:`\|F\|` exceeds ``gains.contact_threshold``. On a plane other than the assumed one
        this split is wrong, which is part of what the controller does not know.
        """
        F = mv(R, sensors.force)
        n, t1 = self.n_hat, self.t1_hat
        f_n = n[0] * F[0] + n[1] * F[1] + n[2] * F[2]
        f_t = t1[0] * F[0] + t1[1] * F[1] + t1[2] * F[2]
        return f_n, f_t, math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2]) > self.gains.contact_threshold

    def nominal_rolling_row(self, J: np.ndarray) -> np.ndarray:
        r"""Rolling row of the rigid nominal tip: :math:`\hat t_1^\top(J_{O_4} + \hat r[\hat n]_\times J_\omega)`."""
        return tmv(J[:3], self.t1_hat) + self.nominal.radius * tmv(J[3:], self._t1_nskew)

    def nominal_angle(self, u: np.ndarray) -> float:
        """Contact angle of the tip axis against the assumed normal, signed about the bend axis."""
        return signed_angle(u, self.n_hat, self.b_hat)

    def directions(self, t: float, q: np.ndarray, v: np.ndarray, sensors: Sensors,
                   J: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(j_n_hat, a_hat)``: estimated generalized directions of the normal and tangent forces."""
        raise NotImplementedError

    def tangent_target(self, f_d: float, l_d: float) -> float:
        """The tangential set-point the loop regulates at this instant [N]: ``l_d`` itself by default."""
        return l_d

    def learn(self, t, q, sensors, e_n, e_t, F, Lam, j_n, a, J, u, dt) -> None:
        """Online adaptation hook (MiFRENN); nothing by default."""

    def learn_sliding(self, t, q, sensors, e_n, F, Lam, J, u, dt) -> None:
        """Online adaptation while exploring (sliding on purpose); nothing by default."""

    # --- the control law ----------------------------------------------------------------
    def __call__(self, t: float, q: np.ndarray, v: np.ndarray, sensors: Sensors) -> np.ndarray:
        """The torque ``tau`` [N·m] at time ``t`` from the encoders and the wrist sensor (module docstring)."""
        g = self._pin.computeGeneralizedGravity(self.arm.model, self.data, q)
        kv = self.gains.kv  # read each call: the stability study swaps the gains of a built controller
        tau = g - (kv * v if isinstance(kv, float) else np.asarray(kv, float) * v)
        dt = self._dt = 0.0 if self._t_last is None else t - self._t_last
        self._t_last = t
        J, u, R = self._rigid(q)
        f_n, f_t, in_contact = self.measure(sensors, R)
        self.f_n_meas, self.f_t_meas, self.in_contact = f_n, f_t, in_contact
        G, sp = self.gains, self.setpoints
        if self._t_touch is None:
            if not in_contact:
                # approach: move towards the assumed plane at the commanded speed (a velocity loop)
                v_n = dot(self.n_hat, mv(J[:3], v))  # < 0 when moving towards the plane
                push = G.approach_gain * (sp.approach_speed + v_n)
                self.targets = (math.nan, math.nan)
                self._log = {"e_n": math.nan, "e_t": math.nan, "f_n_meas": f_n, "f_t_meas": f_t, "F_cmd": push}
                return tau - tmv(J[:3], self.n_hat) * push
            self._t_touch = t  # touchdown: the force set-points count from here
        ts = t - self._t_touch
        f_d, l_d = sp(ts)
        self.targets = (f_d, l_d)
        exploring = math.isnan(l_d)
        if not exploring:
            l_d = self.tangent_target(f_d, l_d)  # the learners hold it inside the prior's cone until they know
        e_n = f_d - f_n
        e_t = 0.0 if exploring else l_d - f_t
        if not self.force_loop:
            self._log = {"e_n": e_n, "e_t": e_t, "f_n_meas": f_n, "f_t_meas": f_t}
            return np.array(tau)
        if in_contact:
            self.I_n += e_n * dt
            self.I_t += e_t * dt
        F = f_d + G.kp_n * e_n + G.ki_n * self.I_n
        if exploring:
            # tangential speed of O4 along the assumed t1 (that of the contact point O5 below it)
            v_t = dot(self.t1_hat, mv(J[:3], v))
            e_v = sp.slide_velocity(ts) - v_t
            theta = self.nominal_angle(u)
            if self._theta_hold is None:
                # bumpless switch: the speed loop's integral starts where the tangent force command was
                self._theta_hold = theta
                lam_before = self._log.get("Lam_cmd", 0.0)
                self.I_t = (-lam_before - G.slide_gain * e_v) / G.slide_integral if G.slide_integral > 0 else 0.0
            elif in_contact:
                self.I_t += e_v * dt  # the integral of the speed error: a position lag [m]
            # to move along +t1 the tip must push the surface that way: the surface's force on it is -t1
            Lam = -(G.slide_gain * e_v + G.slide_integral * self.I_t)
            # hold the tip's angle: resists rolling, so the tip rolls a little, then slides
            tau = tau + tmv(J[3:], self.b_hat) * (G.hold_gain * (self._theta_hold - theta))
        else:
            Lam = l_d + G.kp_t * e_t + G.ki_t * self.I_t
        j_n, a = self.directions(t, q, v, sensors, J, u)
        if in_contact and not exploring:
            self.learn(t, q, sensors, e_n, e_t, F, Lam, j_n, a, J, u, dt)
        elif in_contact:
            self.learn_sliding(t, q, sensors, e_n, F, Lam, J, u, dt)
        tau = tau - j_n * F - a * Lam
        self._log = {"e_n": e_n, "e_t": e_t, "f_n_meas": f_n, "f_t_meas": f_t, "F_cmd": F, "Lam_cmd": Lam,
                     "I_n": self.I_n, "I_t": self.I_t}
        return tau

    def record(self) -> dict[str, float]:
        """Signals logged every sample into ``Rollout.internals``."""
        return dict(self._log)


class DampingController(ForceController):
    """Gravity compensation and damping injection only: no force regulation (the baseline)."""

    name = "damping"
    force_loop = False


class OracleController(ForceController):
    """The known-Jacobian regulator: the true normal and rolling directions from the plant."""

    name = "oracle"

    def __init__(self, arm: Arm, plant: Plant, **kw) -> None:
        self.plant = plant
        super().__init__(arm, **kw)
        self.use_plant(plant)

    def use_plant(self, plant: Plant) -> None:
        """Know ``plant`` from now on (a live session changed the truth): its directions and its surface."""
        self.plant = plant
        # the oracle knows the true surface: it splits the wrist reading along it (on a curved one, along the
        # normal and tangent at its current O4: _rigid)
        self.n_hat, self.t1_hat, self.t2_hat = plant.n, plant.surface.t1, plant.surface.t2
        self._t1_nskew = tmv(skew(self.n_hat), self.t1_hat)

    def _rigid(self, q: np.ndarray):
        """The rigid kinematics, and on a curved surface the true normal and tangents at O4 (the local plane)."""
        J, u, R = super()._rigid(q)
        surface = self.plant.surface
        if surface.curved:
            n = surface.local(self.data.oMf[self.fid].translation)[1]
            t1, t2, _ = surface.tangents(n)
            self.n_hat, self.t1_hat, self.t2_hat = n, t1, t2
        return J, u, R

    def directions(self, t, q, v, sensors, J, u):
        """The plant's true normal direction and first rolling row."""
        j_n, A = self.plant.contact_directions(q)
        return j_n, A[0]


class NominalController(ForceController):
    """Rigid-tip nominal directions (p = 0, Op = O5, force along the assumed normal), no learning."""

    name = "nominal"

    def directions(self, t, q, v, sensors, J, u):
        """The assumed normal and the rigid nominal tip's rolling row."""
        return tmv(J[:3], self.n_hat), self.nominal_rolling_row(J)
